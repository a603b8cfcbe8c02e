"""Replay a bag's laser scans through a localizer (and a belief stage) offline.

Any bag ``rosbags.highlevel.AnyReader`` reads: ROS 1 (``.bag``) or ROS 2 (a directory, sqlite3 or
MCAP storage). Time runs on the bag's clock; messages sharing a bag time are taken odometry
first, then scans, then belief updates, so a recorded sim step replays as it ran:

1. ``/odom`` (nav_msgs/Odometry) sets the twist (v, omega) used to de-skew scans.
2. Each LaserScan topic keeps its newest message; when every requested topic has a new one they
   are merged into ``frame`` (`experiments.ros.scans.merge_scans`: extrinsics from /tf_static, or
   given; de-skewed when /odom is present, ``deskew`` holds and a unit has time_increment > 0) and
   localized; the estimate is stamped with the merged scan's stamp.
3. Each ``/odom`` message updates a `controllers.BeliefStage` (``filter``: None, "ekf", "ukf") with
   its twist, dt from the odometry stamps (the first message takes the second's) and the newest
   estimate since the last update, carried over its age (odometry stamp minus estimate stamp).
4. A gap of more than ``RESTART_GAP`` s between merged scans resets the localizer, one between
   odometry messages starts a new belief stage: a new episode (`experiments.ros.record` leaves
   a longer gap between episodes) or a new recording.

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
from collections.abc import Callable, Iterator, Sequence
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
from scipy.spatial.transform import Rotation

from controllers.belief import BeliefStage
from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate, make_localizer, takes_lidar
from dock_env.specs import CartSpec, LidarSpec
from experiments.ros import messages as m
from experiments.ros.scans import NS, Extrinsic, ScanMessage, lidar_spec_from_scans, merge_scans, yaw_quaternion
from experiments.runner.files import write_json
from experiments.runner.provenance import manifest

ESTIMATE_TOPIC, BELIEF_TOPIC = "/replay/estimate", "/replay/belief"
RESTART_GAP = 1.0  # s
OUTPUTS = ("estimates.csv", "beliefs.csv", "replay.png", "replay.json", "bag")
ESTIMATE_COLUMNS = ["t_s", "stamp_s", "n_points", "valid", "x_m", "y_m", "yaw_rad", "loc_ms"]
BELIEF_COLUMNS = ["t_s", "valid", "x_m", "y_m", "yaw_rad", "fresh", "lost"]
_BAG_ERRORS = (AnyReaderError, ReaderError, Reader1Error, SerdeError, ConverterError)  # what rosbags raises


def parse_extrinsic(text: str) -> tuple[str, Extrinsic]:
    """``FRAME=x,y,yaw`` (m, m, rad) -> (FRAME, its planar extrinsic)."""
    frame, _, values = text.partition("=")
    try:
        x, y, yaw = (float(v) for v in values.split(","))
    except ValueError:
        raise ValueError(f"extrinsic must be FRAME=x,y,yaw (m, m, rad), got {text!r}") from None
    if not frame or not all(map(math.isfinite, (x, y, yaw))):
        raise ValueError(f"extrinsic must be FRAME=x,y,yaw with finite numbers, got {text!r}")
    return frame, Extrinsic.from_transform((x, y, 0.0), yaw_quaternion(yaw))


class StaticTree:
    """The /tf_static transforms: child frame -> (parent, translation, quaternion)."""

    def __init__(self):
        self.parents: dict[str, tuple[str, tuple, tuple]] = {}

    def add(self, message) -> None:
        for tf in message.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            self.parents[tf.child_frame_id.lstrip("/")] = (tf.header.frame_id.lstrip("/"), (t.x, t.y, t.z),
                                                            (q.x, q.y, q.z, q.w))

    def extrinsic(self, base: str, frame: str) -> Extrinsic:
        """T_base_frame composed along the chain frame -> ... -> base, projected on base's plane (a single
        link is taken as it is recorded)."""
        if frame in self.parents and self.parents[frame][0] == base:
            _, t, q = self.parents[frame]
            return Extrinsic.from_transform(t, q)
        rotation, translation, node = Rotation.identity(), np.zeros(3), frame
        while node != base:
            if node not in self.parents:
                raise ValueError(f"no /tf_static path from {base!r} to {frame!r} (known frames: "
                                 f"{', '.join(sorted(self.parents)) or 'none'}); pass --extrinsic {frame}=x,y,yaw")
            parent, t, q = self.parents[node]
            step = Rotation.from_quat(q)
            rotation, translation = step * rotation, step.apply(translation) + np.asarray(t, dtype=float)
            node = parent
        return Extrinsic.from_transform(translation, rotation.as_quat())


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


_OdometryStep = tuple[int, int, float, float, CartEstimate | None]  # stamp, bag time (ns), v, omega, estimate


class _Replayer:
    """One pass over a bag (see the module docstring), writing the output bag as it goes."""

    def __init__(self, reader: AnyReader, writer: Writer, make: Callable[[LidarSpec | None], Any],
                 scan_topics: list[str], frame: str, extrinsics: dict[str, Extrinsic], deskew: bool, odom_topic: str,
                 filter: str | None, lidar: LidarSpec | None):
        self.reader, self.writer, self.make, self.lidar_base = reader, writer, make, lidar
        self.localizer: Any = None  # made from the first complete set of scans (`_localizer`)
        self.lidar: dict[str, Any] = {}  # what the localizer was told of the lidar, for replay.json
        self.scan_topics, self.frame, self.deskew, self.odom_topic = scan_topics, frame, deskew, odom_topic
        self.extrinsics, self.static = dict(extrinsics), StaticTree()
        self.filter = filter
        self.belief = BeliefStage(filter)
        self.last_scan: int | None = None
        self.twist: tuple[float, float] | None = None
        self.deskewed = 0  # merged scans de-skewed
        self.newest: dict[str, ScanMessage] = {}
        self.pending: CartEstimate | None = None
        self.last_odom: int | None = None
        self.first: _OdometryStep | None = None  # the first odometry step of a belief, waiting for its dt
        self.estimates: list[dict] = []
        self.beliefs: list[dict] = []
        self.out_connections: dict = {}

    def run(self) -> None:
        reader = self.reader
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
            self.static.add(reader.deserialize(raw, connection.msgtype))
        for t_ns, group in itertools.groupby(reader.messages(), key=lambda item: item[1]):
            items = list(group)
            for connection, _, raw in items:
                if connection.id in copies:
                    self.writer.write(copies[connection.id], t_ns, raw)
            odoms: list[Any] = [reader.deserialize(raw, c.msgtype) for c, _, raw in items if c.topic == self.odom_topic]
            if odoms:
                twist = odoms[-1].twist.twist
                self.twist = (float(twist.linear.x), float(twist.angular.z))
            for connection, _, raw in items:
                if connection.topic in self.scan_topics:
                    self._scan(connection.topic, m.scan_message(reader.deserialize(raw, connection.msgtype)), t_ns)
            for odom in odoms:
                self._odometry(odom, t_ns)

    def _extrinsic(self, frame_id: str) -> Extrinsic:
        if frame_id not in self.extrinsics:
            self.extrinsics[frame_id] = self.static.extrinsic(self.frame, frame_id)
        return self.extrinsics[frame_id]

    def _scan(self, topic: str, scan: ScanMessage, t_ns: int) -> None:
        self.newest[topic] = scan
        if len(self.newest) < len(self.scan_topics):
            return
        scans = [self.newest[t] for t in self.scan_topics]
        self.newest = {}
        restart = self.last_scan is not None and (t_ns - self.last_scan) / NS > RESTART_GAP
        if restart and hasattr(self.localizer, "reset"):
            self.localizer.reset()
        self.last_scan = t_ns
        timed = any(s.time_increment > 0 for s in scans)
        twist = self.twist if self.deskew and timed else None
        self.deskewed += twist is not None
        extrinsics = [self._extrinsic(s.frame_id) for s in scans]
        if self.localizer is None:
            self.localizer = self._localizer(scans, extrinsics)
        merged = merge_scans(scans, extrinsics, twist)
        start = time.perf_counter()
        estimate = self.localizer.estimate(merged.points)
        ms = (time.perf_counter() - start) * 1000.0
        estimate = estimate if isinstance(estimate, CartEstimate) else None
        if estimate is not None:
            estimate = CartEstimate(estimate.pose, estimate.covariance, estimate.debug, merged.stamp)
            self.pending = estimate
            self._write(ESTIMATE_TOPIC, t_ns, m.pose_with_covariance(round(merged.stamp * NS), self.frame,
                                                                     estimate.pose, estimate.covariance))
        self.estimates.append(_estimate_row(t_ns / NS, merged.stamp, len(merged.points), estimate, ms))

    def _localizer(self, scans: list[ScanMessage], extrinsics: list[Extrinsic]):
        """The localizer for these units: told their `LidarSpec` (read from the scans and extrinsics,
        `lidar_spec_from_scans`; noise from ``lidar``) when its factory takes one, as in the env."""
        try:
            spec = lidar_spec_from_scans(scans, extrinsics, self.lidar_base)
        except ValueError as error:  # units that differ: the localizer keeps its defaults, and says so
            self.lidar = {"derived": False, "why": str(error)}
            return self.make(None)
        self.lidar = {"derived": True, "n_beams": spec.n_beams,
                      "angle_increment_deg": math.degrees(spec.angle_increment), "scan_period_s": spec.scan_period,
                      "range_sigma_m": spec.range_sigma, "range_sigma_per_m": spec.range_sigma_per_m,
                      "mounts": [[m.x, m.y, m.yaw] for m in spec.mounts]}
        return self.make(spec)

    def _odometry(self, odom, t_ns: int) -> None:
        """One odometry message: a belief update over the time since the previous one (the first
        waits for the second, which tells its period)."""
        stamp, twist = m.stamp_ns(odom.header), odom.twist.twist
        step = (stamp, t_ns, float(twist.linear.x), float(twist.angular.z), self.pending)
        self.pending = None
        previous, self.last_odom = self.last_odom, stamp
        if previous is not None and (stamp - previous) / NS > RESTART_GAP:
            self.belief, previous = BeliefStage(self.filter), None
        if previous is None:
            self.first = step
            return
        if stamp <= previous:
            self.pending = step[-1]
            return
        dt = (stamp - previous) / NS
        if self.first is not None:
            self._update(*self.first, dt)
            self.first = None
        self._update(*step, dt)

    def _update(self, stamp: int, t_ns: int, v: float, omega: float, estimate: CartEstimate | None, dt: float) -> None:
        measurement = None if estimate is None else (estimate.pose.x, estimate.pose.y, estimate.pose.yaw)
        age = 0.0 if estimate is None or estimate.stamp is None else max(stamp / NS - estimate.stamp, 0.0)
        self.belief.update(measurement, v, omega, dt, age)
        pose = self.belief.pose
        if pose is not None:
            covariance = None if self.belief.filter is None else self.belief.filter.covariance
            self._write(BELIEF_TOPIC, t_ns, m.pose_with_covariance(stamp, self.frame, Pose2D(*pose), covariance))
        x, y, yaw = pose if pose is not None else (math.nan,) * 3
        self.beliefs.append({"t_s": t_ns / NS, "valid": pose is not None, "x_m": x, "y_m": y, "yaw_rad": yaw,
                             "fresh": self.belief.fresh, "lost": self.belief.lost})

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
    if getattr(make_localizer(localizer, cart), "uses_truth", False):
        raise ValueError(f"localizer {localizer!r} reads the truth, not scans; replay needs a scan localizer")
    given = dict(parse_extrinsic(text) for text in extrinsics)

    def make(spec: LidarSpec | None):
        return make_localizer(localizer, cart, spec if spec is not None and takes_lidar(localizer) else None)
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
                replayer = _Replayer(reader, writer, make, topics, frame, given, deskew, odom_topic, filter, lidar)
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
                   "scan_topics": topics, "lidar": replayer.lidar, "deskewed_scans": replayer.deskewed,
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
