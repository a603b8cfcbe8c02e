"""Replay a bag's laser scans through a localizer (and a belief stage) offline.

Any bag ``rosbags.highlevel.AnyReader`` reads: ROS 1 (``.bag``) or ROS 2 (a directory, sqlite3 or
MCAP storage). Time runs on the bag's clock; the bag's messages go through
`experiments.ros.pipeline.ScanPipeline` (the path the live `experiments.ros.detect` runs too) in bag
time order, messages sharing a bag time odometry twist first, then scans, then belief updates, so a
recorded sim step replays as it ran.

Outputs (in ``out``, written to a temporary folder and moved in when complete): ``estimates.csv``
(one row per merged scan), ``beliefs.csv`` (one row per odometry update), ``replay.png`` (x, y,
yaw against time), ``replay.json`` (configuration, counts, speed) and ``bag/``, a rosbag2 MCAP
copy of the input (a ROS 1 bag converted) with /replay/estimate and /replay/belief added.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import os
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rosbags.convert import ConverterError, convert
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError
from rosbags.serde import SerdeError

from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate
from dock_env.specs import CartSpec, LidarSpec
from experiments.ros import messages as m
from experiments.ros.pipeline import RESTART_GAP, BeliefUpdate, Localized, ScanPipeline, parse_extrinsic, scan_localizer
from experiments.ros.scans import NS
from experiments.runner.files import write_json
from experiments.runner.provenance import manifest

ESTIMATE_TOPIC, BELIEF_TOPIC = "/replay/estimate", "/replay/belief"
OUTPUTS = ("estimates.csv", "beliefs.csv", "replay.png", "replay.json", "bag")
ESTIMATE_COLUMNS = ["t_s", "stamp_s", "n_points", "valid", "x_m", "y_m", "yaw_rad", "loc_ms"]
BELIEF_COLUMNS = ["t_s", "valid", "x_m", "y_m", "yaw_rad", "fresh", "lost"]
_BAG_ERRORS = (AnyReaderError, ReaderError, Reader1Error, SerdeError, ConverterError)  # what rosbags raises


@contextlib.contextmanager
def _open(path: Path) -> Iterator[AnyReader]:
    """An open reader of ``path``; ValueError when it cannot be opened."""
    try:
        reader = AnyReader([path], default_typestore=m.TYPESTORE)
        reader.open()
    except _BAG_ERRORS as error:
        raise ValueError(f"cannot read bag {path}: {error}") from None
    try:
        yield reader
    finally:
        reader.close()


def _scan_topics(reader: AnyReader, requested: list[str] | None) -> list[str]:
    scans = sorted(t for t, info in reader.topics.items() if info.msgtype == m.LASER_SCAN)
    if not requested:
        if not scans:
            raise ValueError(f"{reader.paths[0]} has no {m.LASER_SCAN} topic (topics: "
                             f"{', '.join(sorted(reader.topics)) or 'none'})")
        return scans
    for topic in requested:
        if topic not in reader.topics:
            raise ValueError(f"{reader.paths[0]} has no topic {topic!r}; LaserScan topics: "
                             f"{', '.join(scans) or 'none'}")
        if reader.topics[topic].msgtype != m.LASER_SCAN:
            raise ValueError(f"topic {topic!r} is {reader.topics[topic].msgtype}, not {m.LASER_SCAN}")
    return list(requested)


def _estimate_row(t: float, stamp: float, n: int, estimate: CartEstimate | None, ms: float) -> dict:
    x, y, yaw = (estimate.pose.x, estimate.pose.y, estimate.pose.yaw) if estimate is not None else (math.nan,) * 3
    return {"t_s": t, "stamp_s": stamp, "n_points": n, "valid": estimate is not None, "x_m": x, "y_m": y,
            "yaw_rad": yaw, "loc_ms": ms}


class _Replayer:
    """One pass over a bag through a `ScanPipeline`, writing the output bag as it goes."""

    def __init__(self, reader: AnyReader, writer: Writer, pipeline: ScanPipeline, odom_topic: str):
        self.reader, self.writer, self.pipeline, self.odom_topic = reader, writer, pipeline, odom_topic
        self.estimates: list[dict] = []
        self.beliefs: list[dict] = []
        self.out_connections: dict = {}

    def run(self) -> None:
        reader, pipeline = self.reader, self.pipeline
        copies = {}
        for connection in reader.connections:
            if connection.topic in (ESTIMATE_TOPIC, BELIEF_TOPIC):
                continue  # replaced by this replay's
            ext: Any = connection.ext
            if connection.msgdef.data and connection.digest:
                copies[connection.id] = self.writer.add_connection(
                    connection.topic, connection.msgtype, msgdef=connection.msgdef.data, rihs01=connection.digest,
                    serialization_format=ext.serialization_format, offered_qos_profiles=ext.offered_qos_profiles)
            else:
                copies[connection.id] = self.writer.add_connection(
                    connection.topic, connection.msgtype, typestore=reader.typestore,
                    serialization_format=ext.serialization_format, offered_qos_profiles=ext.offered_qos_profiles)
        for connection, _, raw in reader.messages([c for c in reader.connections if c.topic == "/tf_static"]):
            pipeline.add_static(reader.deserialize(raw, connection.msgtype))
        for t_ns, group in itertools.groupby(reader.messages(), key=lambda item: item[1]):
            items = list(group)
            for connection, _, raw in items:
                if connection.id in copies:
                    self.writer.write(copies[connection.id], t_ns, raw)
            odoms: list[Any] = [reader.deserialize(raw, c.msgtype) for c, _, raw in items if c.topic == self.odom_topic]
            if odoms:
                pipeline.twist(odoms[-1])
            for connection, _, raw in items:
                if connection.topic in pipeline.scan_topics:
                    localized = pipeline.scan(connection.topic, reader.deserialize(raw, connection.msgtype), t_ns)
                    if localized is not None:
                        self._estimate(localized)
            for odom in odoms:
                for update in pipeline.odometry(odom, t_ns):
                    self._belief(update)

    def _estimate(self, localized: Localized) -> None:
        estimate, t_ns = localized.estimate, localized.t_ns
        if estimate is not None:
            self._write(ESTIMATE_TOPIC, t_ns, m.pose_with_covariance(round(localized.stamp * NS), self.pipeline.frame,
                                                                     estimate.pose, estimate.covariance))
        self.estimates.append(_estimate_row(t_ns / NS, localized.stamp, localized.n_points, estimate, localized.ms))

    def _belief(self, update: BeliefUpdate) -> None:
        if update.pose is not None:
            self._write(BELIEF_TOPIC, update.t_ns, m.pose_with_covariance(update.stamp_ns, self.pipeline.frame,
                                                                          Pose2D(*update.pose), update.covariance))
        x, y, yaw = update.pose if update.pose is not None else (math.nan,) * 3
        self.beliefs.append({"t_s": update.t_ns / NS, "valid": update.pose is not None, "x_m": x, "y_m": y,
                             "yaw_rad": yaw, "fresh": update.fresh, "lost": update.lost})

    def _write(self, topic: str, t_ns: int, message) -> None:
        if topic not in self.out_connections:
            self.out_connections[topic] = self.writer.add_connection(topic, m.POSE_COV, typestore=m.TYPESTORE)
        self.writer.write(self.out_connections[topic], t_ns, m.serialize(message, m.POSE_COV))


def _plot(estimates: pd.DataFrame, beliefs: pd.DataFrame, title: str) -> bytes:
    """x, y (m) and yaw (deg) of the cart in the robot frame against bag time: estimates as dots,
    beliefs as a line, broken where the belief restarts."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9, 7), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(3, 1, sharex=True)
    for ax, column, label, scale in zip(axes, ("x_m", "y_m", "yaw_rad"), ("x (m)", "y (m)", "yaw (deg)"),
                                        (1.0, 1.0, 180 / math.pi), strict=True):
        if len(beliefs):
            t = beliefs["t_s"].to_numpy()
            breaks = np.flatnonzero(np.diff(t) > RESTART_GAP) + 1  # no line across a restart
            ax.plot(np.insert(t, breaks, np.nan), np.insert(beliefs[column].to_numpy() * scale, breaks, np.nan), "-",
                    color="tab:orange", lw=1.2, label="belief")
        ax.plot(estimates["t_s"], estimates[column] * scale, ".", color="tab:blue", ms=3, label="estimate")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("bag time (s)")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(p.name not in OUTPUTS for p in out.iterdir())):
        raise FileExistsError(f"{out} exists and holds other files than a replay's ({', '.join(OUTPUTS)})")


def _install(tmp: Path, out: Path) -> None:
    """Move the finished outputs from ``tmp`` into ``out``, replacing a previous replay's."""
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)
        if (tmp / name).exists():
            os.replace(tmp / name, target)


def replay(bag: str | os.PathLike, out: str | os.PathLike, localizer: str = "gr", filter: str | None = None,
           scan_topics: list[str] | None = None, frame: str = "base_link", extrinsics: Sequence[str] = (),
           deskew: bool = True, odom_topic: str = "/odom", cart: CartSpec | None = None,
           lidar: LidarSpec | None = None) -> dict:
    """Replay ``bag`` into ``out`` (see the module docstring); returns the summary written to replay.json
    (there with the git commit and package versions).

    ``localizer``: a registered scan localizer; ``extrinsics``: ``FRAME=x,y,yaw`` overrides of /tf_static.
    A localizer whose factory takes the lidar (GR: `localizers.gr.sensor`) is told the units' `LidarSpec`
    as read from the first complete set of scans (beams, field of view, sweep, timing, mounts), with
    the noise, dropout and incidence limit of ``lidar`` (default `LidarSpec()`'s: a LaserScan does
    not carry them); replay.json's ``lidar`` says what it was told.
    Bad input (an unreadable bag, a missing topic, frame or transform) raises ValueError (or
    FileNotFoundError / FileExistsError) before anything is written to ``out``.
    """
    bag, out = Path(bag), Path(out)
    if not bag.exists():
        raise FileNotFoundError(f"no such bag: {bag}")
    _check_out(out)
    make = scan_localizer(localizer, cart)
    given = dict(parse_extrinsic(text) for text in extrinsics)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        source = bag
        with _open(bag) as probe:
            is_ros1 = not probe.is2
        if is_ros1:  # a ROS 2 copy to read and extend
            source = tmp / "source"
            try:
                convert([bag], source, "mcap", 8, None, "file", m.TYPESTORE, None, [], [], [], [])
            except ConverterError as error:
                raise ValueError(f"cannot read bag {bag}: {error}") from None
        started = time.perf_counter()
        with _open(source) as reader:
            topics = _scan_topics(reader, scan_topics)
            odom_type = reader.topics[odom_topic].msgtype if odom_topic in reader.topics else m.ODOMETRY
            if odom_type != m.ODOMETRY:
                raise ValueError(f"odometry topic {odom_topic!r} is {odom_type}, not {m.ODOMETRY}")
            writer = Writer(tmp / "bag", version=8, storage_plugin=StoragePlugin.MCAP)
            with writer:
                pipeline = ScanPipeline(make, topics, frame, given, deskew, filter, lidar)
                replayer = _Replayer(reader, writer, pipeline, odom_topic)
                try:
                    replayer.run()
                except _BAG_ERRORS as error:
                    raise ValueError(f"cannot read bag {bag} (corrupt or truncated?): {error!r}") from None
        wall = time.perf_counter() - started
        if not replayer.estimates:
            raise ValueError(f"{bag}: no complete set of scans on {', '.join(topics)}")
        estimates = pd.DataFrame(replayer.estimates, columns=ESTIMATE_COLUMNS)
        beliefs = pd.DataFrame(replayer.beliefs, columns=BELIEF_COLUMNS)
        estimates.to_csv(tmp / "estimates.csv", index=False)
        if len(beliefs):
            beliefs.to_csv(tmp / "beliefs.csv", index=False)
        (tmp / "replay.png").write_bytes(_plot(estimates, beliefs, f"{bag.name}: {localizer}"
                                                                   f"{'+' + filter if filter else ''}"))
        summary = {"bag": str(bag), "ros1": is_ros1, "localizer": localizer, "filter": filter, "frame": frame,
                   "scan_topics": topics, "lidar": pipeline.lidar_info, "deskewed_scans": pipeline.deskewed,
                   "scans": len(estimates),
                   "estimates": int(estimates["valid"].sum()), "beliefs": len(beliefs), "wall_s": wall,
                   "scans_per_s": len(estimates) / wall, "loc_ms_median": float(estimates["loc_ms"].median())}
        write_json(tmp / "replay.json", manifest(**summary))
        if is_ros1:
            shutil.rmtree(source)
        _install(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summary
