"""Play a bag's messages over DDS, as ``ros2 bag play`` does, lock-stepped with a detector.

Every topic of the bag whose type `experiments.ros.idl` defines is published on its DDS topic
(LaserScan, odometry and /tf with the sensor-data QoS, /tf_static latched, the rest with the
default QoS, `experiments.ros.dds`), message for message in bag order, each message's bag-time
group (the messages sharing a bag time) at once. ``play(after=...)`` calls ``after(group)`` after
each group, which can wait for a node's answer (`DetectionListener.wait_for_scans`) so that no
best-effort message is overwritten before it is read.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from rosbags.highlevel import AnyReader

from experiments.ros import idl
from experiments.ros import messages as m
from experiments.ros.dds import DEFAULT, LATCHED, SENSOR_DATA, Node

Group = list[tuple[str, object]]  # (topic, IDL sample) of one bag time
_SENSOR_TYPES = (m.LASER_SCAN, m.ODOMETRY, m.TF_MESSAGE)


class BagPlayer:
    """Writers for ``bag``'s topics on ``node`` (``topics``: only these); ``play`` publishes them."""

    def __init__(self, node: Node, bag: str | Path, topics: list[str] | None = None):
        self.node, self.bag = node, Path(bag)
        with self._reader() as reader:
            kinds = {c.topic: c.msgtype for c in reader.connections
                     if c.msgtype in idl.TYPES and (topics is None or c.topic in topics)}
        missing = sorted(set(topics or ()) - set(kinds))
        if missing:
            raise ValueError(f"{bag} has no topic {', '.join(missing)} of a type the DDS nodes know")
        self.writers = {topic: node.writer(topic, idl.TYPES[kind], LATCHED if topic == "/tf_static" else
                                           SENSOR_DATA if kind in _SENSOR_TYPES else DEFAULT)
                        for topic, kind in kinds.items()}

    @contextmanager
    def _reader(self) -> Iterator[AnyReader]:
        with AnyReader([self.bag], default_typestore=m.TYPESTORE) as reader:
            yield reader

    def groups(self) -> Iterator[tuple[int, Group]]:
        """(bag time ns, its messages as IDL samples), in bag order."""
        with self._reader() as reader:
            connections = [c for c in reader.connections if c.topic in self.writers]
            for t_ns, items in itertools.groupby(reader.messages(connections), key=lambda item: item[1]):
                yield t_ns, [(c.topic, idl.to_idl(reader.deserialize(raw, c.msgtype))) for c, _, raw in items]

    def play(self, after: Callable[[Group], None] = lambda group: None) -> int:
        """Publish every group, each as soon as ``after`` returns for the one before; returns the
        number of messages published."""
        count = 0
        for _, group in self.groups():
            for topic, sample in group:
                self.writers[topic].write(sample)
            count += len(group)
            after(group)
        return count
