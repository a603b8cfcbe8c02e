"""A ROS 2 node without ROS: one Cyclone DDS participant on the domain ``ROS_DOMAIN_ID``, its
readers and writers of ROS topics (`experiments.ros.idl` types) with ROS 2's QoS profiles, and a
wait on every reader at once.

QoS (``rclcpp``'s named profiles; every writer offers plain CDR, XCDR1, as ROS 2 does):

| profile       | reliability | history      | durability      | used for                            |
|---------------|-------------|--------------|-----------------|-------------------------------------|
| `SENSOR_DATA` | best effort | keep last 5  | volatile        | LaserScan, odometry, /tf, /clock    |
| `DEFAULT`     | reliable    | keep last 10 | volatile        | poses, beliefs, diagnostics, cmd_vel |
| `LATCHED`     | reliable    | keep last 1  | transient local | /tf_static (a late reader gets it)  |

A best-effort reader matches a reliable writer, not the other way round: Nav2's dock plugin
subscribes to ``detected_dock_pose`` with the default profile, so the pose goes out reliable.
"""

from __future__ import annotations

import os
import time
from collections.abc import Collection, Mapping
from typing import Any

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
from cyclonedds.core import Qos, ReadCondition, SampleState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from experiments.ros.idl import dds_topic

_XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
SENSOR_DATA = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile, _XCDR1)
DEFAULT = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(10),
              Policy.Durability.Volatile, _XCDR1)
LATCHED = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(1),
              Policy.Durability.TransientLocal, _XCDR1)
MAX_DOMAIN_ID = 232  # the highest domain id DDS's port mapping allows


def take_samples(reader: DataReader, n: int = 256, condition: Any = None) -> list:
    """Up to ``n`` samples from ``reader``, without the data-less ones DDS hands out when a writer
    goes away (``InvalidSample``: an instance's state change)."""
    return [s for s in reader.take(N=n, condition=condition) if not isinstance(s, InvalidSample)]


def domain_id(environ: Mapping[str, str] = os.environ) -> int:
    """The DDS domain of a ROS 2 node: ``ROS_DOMAIN_ID`` (0 when unset or empty), an integer in
    [0, 232]; ValueError naming the variable otherwise."""
    text = environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer in [0, {MAX_DOMAIN_ID}], got {text!r}")
    return int(text)


class Node:
    """A participant on ``domain`` (default: `domain_id`) with named readers and writers.

    ``take(timeout)`` waits up to ``timeout`` s for data on any reader and returns every sample
    taken, reader by reader in the order the readers were made (so a caller that makes the
    odometry reader first handles a step's odometry before its scans)."""

    def __init__(self, domain: int | None = None):
        self.domain = domain_id() if domain is None else domain
        self.participant = DomainParticipant(self.domain)
        self.readers: dict[str, DataReader] = {}
        self.waitset = WaitSet(self.participant)
        self._conditions: list[tuple[str, DataReader, ReadCondition]] = []

    def writer(self, topic: str, cls: type, qos: Qos = DEFAULT) -> DataWriter:
        return DataWriter(self.participant, Topic(self.participant, dds_topic(topic), cls), qos=qos)

    def reader(self, topic: str, cls: type, qos: Qos = DEFAULT) -> DataReader:
        reader: DataReader = DataReader(self.participant, Topic(self.participant, dds_topic(topic), cls), qos=qos)
        condition = ReadCondition(reader, SampleState.Any)
        self.waitset.attach(condition)
        self.readers[topic] = reader
        self._conditions.append((topic, reader, condition))
        return reader

    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for data on any reader."""
        self.waitset.wait(duration(seconds=max(timeout, 0.0)))

    def take(self, timeout: float, topics: Collection[str] | None = None) -> list[tuple[str, Any]]:
        """(topic, sample) pairs of everything that arrived (on ``topics`` only, when given), after
        waiting up to ``timeout`` s for data on any reader."""
        self.wait(timeout)
        return [(topic, sample) for topic, reader, condition in self._conditions
                if topics is None or topic in topics for sample in take_samples(reader, 256, condition)]

    def published_topics(self) -> list[str]:
        """The ROS topics (``/name``) other participants on the domain publish, as discovered so far."""
        reader = BuiltinDataReader(self.participant, BuiltinTopicDcpsPublication)
        names = {p.topic_name for p in reader.take(N=1000) if p.participant_key != self.participant.guid}
        return sorted("/" + n[3:] for n in names if n.startswith("rt/"))

    def wait_for_writers(self, timeout: float) -> None:
        """Wait until every reader of this node has matched a writer (ValueError after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while not all(r.get_matched_publications() for r in self.readers.values()):
            if time.monotonic() > deadline:
                missing = [t for t, r in self.readers.items() if not r.get_matched_publications()]
                raise ValueError(f"no publisher of {', '.join(missing)} within {timeout:g} s (DDS domain "
                                 f"{self.domain})")
            time.sleep(0.01)

    def wait_for_readers(self, writers: list[DataWriter], timeout: float) -> None:
        """Wait until every writer has matched a reader (ValueError after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while not all(w.get_matched_subscriptions() for w in writers):
            if time.monotonic() > deadline:
                missing = [w.topic.name for w in writers if not w.get_matched_subscriptions()]
                raise ValueError(f"no subscriber on {', '.join(missing)} within {timeout:g} s "
                                   f"(DDS domain {self.domain})")
            time.sleep(0.01)
