"""Laser scans as a robot publishes them (``sensor_msgs/LaserScan``), and their merge into one cloud.

This module needs no ROS library: `ScanMessage` holds a LaserScan's fields with their wire types
(float32 angles, times and ranges, an integer stamp in ns), so what is computed from it here is
what a replay computes from the bytes in a bag.

LaserScan (one per unit, frame ``laser_j``, x forward, y left, z up: REP 103). Beam k, in firing
order, points at a_k = angle_min + k angle_increment (negative increment: a clockwise unit) and
was measured at header.stamp + k time_increment; ``scan_time`` is the period between scans.
Ranges follow REP 117: a value in [range_min, range_max] is a return, +inf means no return within
range; NaN (an invalid measurement) and -inf (too close) are never returns either. A CartDock
scan converts with the LidarSpec's geometry: angle_min = start_angle, angle_increment = +-dtheta,
time_increment = dt, scan_time = T, and header.stamp = the unit's first beam, t_s + (phi_j -
min phi) (`dock_env.lidar`); an instantaneous scan is stamped with the step's time.

Merge into frame B (``base_link``). A unit's extrinsic T_B_L (translation t, rotation R, from
/tf_static) maps its point r (cos a_k, sin a_k, 0) to the plane of B as

    p = R[:2, :2] (r cos a_k, r sin a_k) + t[:2],

which also holds for units mounted upside down (roll pi flips the sweep). Points are stacked unit
after unit in firing order, stamped with the earliest unit's stamp t_0, each measured
tau = (stamp_j - t_0) + k time_increment after it. With a twist (v, omega) the cloud is de-skewed
into B at its last beam's time (`dock_env.deskew`) and stamped with that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from dock_env.deskew import deskew
from dock_env.geometry import Pose2D, wrap_angle
from dock_env.lidar import LidarScan
from dock_env.specs import LidarSpec

NS = 1_000_000_000


def to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (a ROS ``builtin_interfaces/Time``), rounded."""
    return int(round(t * NS))


@dataclass(frozen=True, eq=False)
class ScanMessage:
    """The fields of one ``sensor_msgs/LaserScan`` with their wire types (angles, times, ranges float32)."""

    frame_id: str
    stamp_ns: int
    angle_min: np.float32
    angle_max: np.float32
    angle_increment: np.float32
    time_increment: np.float32
    scan_time: np.float32
    range_min: np.float32
    range_max: np.float32
    ranges: np.ndarray  # (n,) float32

    def __post_init__(self) -> None:
        if not (np.isfinite(self.angle_min) and np.isfinite(self.angle_increment) and self.angle_increment != 0):
            raise ValueError(f"LaserScan on {self.frame_id!r}: angle_min and a non-zero angle_increment must be "
                             f"finite, got {self.angle_min}, {self.angle_increment}")
        if not (np.isfinite(self.time_increment) and self.time_increment >= 0):
            raise ValueError(f"LaserScan on {self.frame_id!r}: time_increment must be >= 0, got {self.time_increment}")
        if not (np.isfinite(self.range_min) and np.isfinite(self.range_max) and 0 <= self.range_min < self.range_max):
            raise ValueError(f"LaserScan on {self.frame_id!r}: need 0 <= range_min < range_max, got "
                             f"{self.range_min}, {self.range_max}")

    @property
    def angles(self) -> np.ndarray:
        """a_k = angle_min + k angle_increment, float64 from the float32 fields."""
        return float(self.angle_min) + np.arange(len(self.ranges)) * float(self.angle_increment)

    @property
    def valid(self) -> np.ndarray:
        """The returns (REP 117): finite and within [range_min, range_max]."""
        r = self.ranges
        return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)

    @property
    def span(self) -> float:
        """Seconds from the first beam to the last."""
        return (len(self.ranges) - 1) * float(self.time_increment)


def stamp_ns(header) -> int:
    """A message header's stamp in ns (ROS 1 and ROS 2 headers alike)."""
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def scan_message(msg) -> ScanMessage:
    """A LaserScan message (ROS 1 or 2, from a bag or DDS) as a `ScanMessage` (ValueError for
    inconsistent fields)."""
    return ScanMessage(str(msg.header.frame_id).lstrip("/"), stamp_ns(msg.header), np.float32(msg.angle_min),
                       np.float32(msg.angle_max), np.float32(msg.angle_increment), np.float32(msg.time_increment),
                       np.float32(msg.scan_time), np.float32(msg.range_min), np.float32(msg.range_max),
                       np.asarray(msg.ranges, dtype=np.float32))


def laser_frame(unit: int) -> str:
    return f"laser_{unit}"


def scan_messages(scan: LidarScan, spec: LidarSpec, now: float, offset: float = 0.0) -> list[ScanMessage]:
    """One `ScanMessage` per unit of ``scan`` (taken with ``spec`` and delivered at sim time ``now``),
    stamped on a clock that reads sim time plus ``offset`` s."""
    sign = 1.0 if spec.rotation == "ccw" else -1.0
    increment = sign * spec.angle_increment
    phases = np.array(spec.unit_phases)
    starts = scan.stamp + (phases - phases.min()) if scan.scan_time > 0 else np.full(len(phases), now)
    return [ScanMessage(laser_frame(j), to_ns(offset + float(starts[j])), np.float32(spec.start_angle),
                        np.float32(spec.start_angle + (spec.n_beams - 1) * increment), np.float32(increment),
                        np.float32(spec.time_increment), np.float32(spec.scan_period), np.float32(spec.range_min),
                        np.float32(spec.range_max), scan.ranges[j].astype(np.float32))
            for j in range(len(spec.mounts))]


@dataclass(frozen=True)
class Extrinsic:
    """A unit's pose T_B_L in frame B projected on B's plane: p_B = rotation @ p_L + translation."""

    rotation: np.ndarray  # (2, 2)
    translation: np.ndarray  # (2,)

    @classmethod
    def from_transform(cls, translation, quaternion) -> Extrinsic:
        """From a 3D transform: translation (x, y, z) and unit quaternion (x, y, z, w), as in TF."""
        matrix = Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()
        return cls(matrix[:2, :2], np.asarray(translation, dtype=float)[:2])


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw (about z) of a unit quaternion: atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))."""
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True, eq=False)
class MergedScan:
    """Every unit's returns in frame B: points (N, 2), measured ``point_times`` (N,) s after ``stamp``
    (sim or bag time, s), or de-skewed into B at ``stamp`` (then point_times are all 0)."""

    points: np.ndarray
    point_times: np.ndarray
    stamp: float


def merge_scans(messages: list[ScanMessage], extrinsics: list[Extrinsic],
                twist: tuple[float, float] | None = None) -> MergedScan:
    """The units' returns in frame B (see the module docstring); de-skewed with ``twist`` (v m/s,
    omega rad/s) when given and some unit has time_increment > 0."""
    if len(messages) != len(extrinsics) or not messages:
        raise ValueError(f"need one extrinsic per scan, got {len(messages)} scans and {len(extrinsics)} extrinsics")
    t0 = min(m.stamp_ns for m in messages)
    points, times, end = [], [], 0.0
    for message, extrinsic in zip(messages, extrinsics, strict=True):
        keep = message.valid
        r, a = message.ranges[keep].astype(np.float64), message.angles[keep]
        local = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        points.append(local @ extrinsic.rotation.T + extrinsic.translation)
        offset = (message.stamp_ns - t0) / NS
        times.append(offset + np.flatnonzero(keep) * float(message.time_increment))
        end = max(end, offset + message.span)
    cloud, point_times = np.concatenate(points), np.concatenate(times)
    if twist is not None and end > 0 and len(cloud):
        return MergedScan(deskew(cloud, point_times, twist, reference_time=end), np.zeros(len(cloud)), t0 / NS + end)
    return MergedScan(cloud, point_times, t0 / NS)


class LaserScanFrontEnd:
    """The localization stage's front end (`dock_env.localization_stage`) that feeds the localizer
    what a replay of the recorded bag feeds it: the scan as float32 LaserScan messages, merged with
    the extrinsics as /tf_static carries them (yaw through its quaternion). The bag's clock reads sim
    time plus ``offset`` s (`scan_messages`); the stamps it returns are sim time again."""

    def __init__(self, spec: LidarSpec, offset: float = 0.0):
        self.spec, self.offset = spec, offset
        self.extrinsics = [Extrinsic.from_transform((m.x, m.y, 0.0), yaw_quaternion(m.yaw)) for m in spec.mounts]

    def __call__(self, scan: LidarScan, odometry: tuple[float, float], now: float,
                 deskew: bool) -> tuple[np.ndarray, float]:
        merged = merge_scans(scan_messages(scan, self.spec, now, self.offset), self.extrinsics,
                             odometry if deskew else None)
        return merged.points, merged.stamp - self.offset


def lidar_spec_from_scans(scans: list[ScanMessage], extrinsics: list[Extrinsic], base: LidarSpec | None = None
                          ) -> LidarSpec:
    """The `LidarSpec` whose `scan_messages` these are: one scan per unit with its extrinsic T_B_L.

    The inverse of `scan_messages` for what a LaserScan carries: n_beams = len(ranges); a full
    circle when n |angle_increment| is 2 pi to within half a step (float32 fields), else
    field_of_view = (n - 1) |angle_increment|; rotation "ccw" for a positive increment;
    start_angle = angle_min; scan_period = scan_time when time_increment > 0 (n time_increment if a
    driver leaves scan_time 0; a time_increment of 0 means instantaneous scans: 0);
    phase_offsets = stamp_j - min stamp (so the earliest unit is at phase 0); range_min / range_max;
    mounts (x, y, yaw) from T_B_L. A unit mounted upside down (det R = -1, R = Rot(mu) diag(1, -1))
    sees beam a at mu - a: it is a unit at yaw mu sweeping the other way from -angle_min. What a
    LaserScan does not carry (range noise, dropout, incidence limit, sensor effects) is ``base``'s
    (default `LidarSpec()`). ValueError when the units differ in any beam field (a LidarSpec
    describes identical units), naming the field.
    """
    if not scans or len(scans) != len(extrinsics):
        raise ValueError(f"need one extrinsic per scan and at least one scan, got {len(scans)} scans and "
                         f"{len(extrinsics)} extrinsics")
    units, mounts = [], []
    for scan, ext in zip(scans, extrinsics, strict=True):
        n, step = len(scan.ranges), float(scan.angle_increment)
        mirrored = float(np.linalg.det(ext.rotation)) < 0
        full = abs(n * abs(step) - 2 * math.pi) < 0.5 * abs(step)
        ccw = (step > 0) != mirrored
        units.append({"n_beams": n, "field_of_view": 2 * math.pi if full else (n - 1) * abs(step),
                      "rotation": "ccw" if ccw else "cw",
                      "start_angle": wrap_angle(-float(scan.angle_min) if mirrored else float(scan.angle_min)),
                      "scan_period": (float(scan.scan_time) or n * float(scan.time_increment))
                      if scan.time_increment > 0 else 0.0,
                      "range_min": float(scan.range_min), "range_max": float(scan.range_max)})
        yaw = math.atan2(ext.rotation[1, 0], ext.rotation[0, 0])
        mounts.append(Pose2D(float(ext.translation[0]), float(ext.translation[1]), yaw))
    for key in units[0]:
        values = [u[key] for u in units]
        same = len(set(values)) == 1 if key == "rotation" else np.allclose(values, values[0], rtol=1e-5, atol=1e-6)
        if not same:
            raise ValueError(f"the lidar units differ in {key} ({values}): a LidarSpec describes identical units")
    fields = units[0]
    period = fields["scan_period"]
    stamps = np.array([scan.stamp_ns for scan in scans], dtype=float) / NS
    phases = tuple(float(p) % period for p in stamps - stamps.min()) if period > 0 else ()
    return replace(base or LidarSpec(), **fields, mounts=tuple(mounts), phase_offsets=phases)
