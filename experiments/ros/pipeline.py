"""Laser scans, odometry and /tf_static in; estimates and beliefs of the cart out: the one path that
`experiments.ros.replay` (offline, a bag) and `experiments.ros.detect` (live, over DDS) both run.

Messages are read by their ROS field names only (``header.stamp``, ``ranges``, ``twist.twist``,
``transforms``, ...), so a ``rosbags`` message from a bag and a `experiments.ros.idl` sample from
DDS go through the same code. The caller delivers them in time order; messages sharing a time are
taken odometry twist first, then scans, then belief updates (`ScanPipeline` documents each step):

1. ``twist(odom)``: the twist (v, omega) of the newest odometry, used to de-skew scans.
2. ``scan(topic, msg, t_ns)``: each scan topic keeps its newest message; when every topic has a new
   one they are merged into ``frame`` (`experiments.ros.scans.merge_scans`: extrinsics given or from
   /tf_static; de-skewed when a twist is known, ``deskew`` holds and a unit has time_increment > 0)
   and localized; the estimate is stamped with the merged scan's stamp.
3. ``odometry(odom, t_ns)``: a `controllers.BeliefStage` update (``filter``: None, "ekf", "ukf") with
   its twist, dt from the odometry stamps (the first message takes the second's) and the newest
   estimate since the last update, carried over its age (odometry stamp minus estimate stamp).
4. ``prior(msg)`` (live only, optional): a geometry_msgs/PoseWithCovarianceStamped of C in ``frame``
   (e.g. from the navigation stack), handed as a `dock_env.localization.PosePrior` to a localizer
   whose ``estimate`` takes a ``prior`` (GR: to choose among candidate carts) on every merged scan
   until the next one. It is taken as valid at the scans that follow: a publisher keeps it current
   as the robot moves.
5. A gap of more than ``RESTART_GAP`` s between merged scans (in the caller's time ``t_ns``) resets
   the localizer, one between odometry stamps starts a new belief stage: a new episode
   (`experiments.ros.record` leaves a longer gap between episodes) or a new recording.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from controllers.belief import BeliefStage, Pose
from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate, PosePrior, make_localizer, takes_lidar
from dock_env.specs import CartSpec, LidarSpec
from experiments.ros.scans import (
    NS,
    Extrinsic,
    ScanMessage,
    lidar_spec_from_scans,
    merge_scans,
    quaternion_yaw,
    scan_message,
    stamp_ns,
    yaw_quaternion,
)

RESTART_GAP = 1.0  # s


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


class MissingTransformError(ValueError):
    """No /tf_static chain (nor a given extrinsic) from the merge frame to a scan's frame."""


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
        link is taken as it is recorded); `MissingTransformError` when there is no chain."""
        if frame in self.parents and self.parents[frame][0] == base:
            _, t, q = self.parents[frame]
            return Extrinsic.from_transform(t, q)
        rotation, translation, node, visited = Rotation.identity(), np.zeros(3), frame, {frame}
        while node != base:
            if node not in self.parents:
                raise MissingTransformError(f"no /tf_static path from {base!r} to {frame!r} (known frames: "
                                       f"{', '.join(sorted(self.parents)) or 'none'}); pass --extrinsic "
                                       f"{frame}=x,y,yaw")
            parent, t, q = self.parents[node]
            if parent in visited:
                raise ValueError(f"/tf_static has a cycle through {parent!r} above {frame!r}")
            visited.add(parent)
            step = Rotation.from_quat(q)
            rotation, translation = step * rotation, step.apply(translation) + np.asarray(t, dtype=float)
            node = parent
        return Extrinsic.from_transform(translation, rotation.as_quat())


LocalizerFactory = Callable[[LidarSpec | None], Any]


def scan_localizer(name: str, cart: CartSpec | None = None) -> LocalizerFactory:
    """A factory of the registered scan localizer ``name``: given the units' `LidarSpec` (or None) it
    makes the localizer, told that spec when its factory takes one (GR), as in the env.
    ValueError for an unknown name (listing the valid ones) or one that reads the truth."""
    if getattr(make_localizer(name, cart), "uses_truth", False):
        raise ValueError(f"localizer {name!r} reads the truth, not scans; a scan localizer is needed")

    def make(spec: LidarSpec | None):
        return make_localizer(name, cart, spec if spec is not None and takes_lidar(name) else None)
    return make


@dataclass(frozen=True)
class Localized:
    """One merged scan localized: the caller's time ``t_ns``, the merged scan's ``stamp`` (s) and
    point count, the estimate (stamped, or None) and the localizer's wall time (ms)."""

    t_ns: int
    stamp: float
    n_points: int
    estimate: CartEstimate | None
    ms: float


@dataclass(frozen=True)
class BeliefUpdate:
    """One belief-stage update at odometry stamp ``stamp_ns`` (caller's time ``t_ns``): the belief of C
    in R (None before the first estimate), the filter's 3x3 covariance (None when raw), fresh, lost."""

    stamp_ns: int
    t_ns: int
    pose: Pose | None
    covariance: np.ndarray | None
    fresh: bool
    lost: bool


_OdometryStep = tuple[int, int, float, float, CartEstimate | None]  # stamp, caller's time (ns), v, omega, estimate


class ScanPipeline:
    """Scans -> merged cloud -> localizer -> estimate; odometry -> belief (see the module docstring).

    ``make`` builds the localizer from the units' `LidarSpec` as read from the first complete set
    of scans (`lidar_spec_from_scans`, noise from ``lidar``), or from None when the units differ;
    ``lidar_info`` says which. A scan whose beam count differs from its topic's first is a
    ValueError: the localizer was built for the first lidar.
    """

    def __init__(self, make: LocalizerFactory, scan_topics: list[str], frame: str = "base_link",
                 extrinsics: dict[str, Extrinsic] | None = None, deskew: bool = True, filter: str | None = None,
                 lidar: LidarSpec | None = None):
        if not scan_topics:
            raise ValueError("scan_topics: need at least one LaserScan topic")
        self.make, self.lidar_base = make, lidar
        self.scan_topics, self.frame, self.deskew, self.filter = list(scan_topics), frame, deskew, filter
        self.extrinsics, self.static = dict(extrinsics or {}), StaticTree()
        self.localizer: Any = None
        self.lidar_info: dict[str, Any] = {}  # what the localizer was told of the lidar
        self.beams: dict[str, int] = {}  # each topic's beam count, fixed by its first scan
        self.belief = BeliefStage(filter)
        self.current_twist: tuple[float, float] | None = None
        self.deskewed = 0  # merged scans de-skewed
        self.newest: dict[str, ScanMessage] = {}
        self.last_scan: int | None = None
        self.pending: CartEstimate | None = None
        self.last_odom: int | None = None
        self.first: _OdometryStep | None = None  # the first odometry step of a belief, waiting for its dt
        self.current_prior: PosePrior | None = None
        self._takes_prior = False  # the localizer's estimate takes a prior (known once it is made)

    def add_static(self, message) -> None:
        """A /tf_static message (tf2_msgs/TFMessage)."""
        self.static.add(message)

    def prior(self, msg) -> None:
        """A PoseWithCovarianceStamped of C in ``frame`` becomes the prior of the scans that follow
        (its (x, y, yaw) block of the 6x6 covariance, rows and columns 0, 1, 5). ValueError for
        another frame or a covariance that is unknown (element 0 < 0) or not positive definite."""
        frame = str(msg.header.frame_id).lstrip("/")
        if frame != self.frame:
            raise ValueError(f"prior: a pose in {frame!r}; the scans are merged into {self.frame!r}")
        covariance = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
        if covariance[0, 0] < 0:
            raise ValueError("prior: the covariance is unknown (element 0 is negative); a prior needs one")
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.current_prior = PosePrior(Pose2D(float(p.x), float(p.y), quaternion_yaw(q.x, q.y, q.z, q.w)),
                                       covariance)

    def twist(self, odom) -> None:
        """The twist of an odometry message (nav_msgs/Odometry) becomes the de-skew twist."""
        twist = odom.twist.twist
        self.current_twist = (float(twist.linear.x), float(twist.angular.z))

    def extrinsic(self, frame_id: str) -> Extrinsic:
        """T_frame_laser of ``frame_id``: given, or from /tf_static (`MissingTransformError` when neither)."""
        if frame_id not in self.extrinsics:
            self.extrinsics[frame_id] = self.static.extrinsic(self.frame, frame_id)
        return self.extrinsics[frame_id]

    def scan(self, topic: str, msg, t_ns: int) -> Localized | None:
        """A LaserScan on ``topic`` at the caller's time ``t_ns``: the localized merged scan when every
        topic now has a new scan, else None."""
        scan = scan_message(msg)
        beams = self.beams.setdefault(topic, len(scan.ranges))
        if len(scan.ranges) != beams:
            raise ValueError(f"{topic}: a LaserScan of {len(scan.ranges)} beams after scans of {beams}; the "
                             f"localizer was set up for the first scans' lidar (restart to change it)")
        self.newest[topic] = scan
        return self.merge(t_ns)

    def merge(self, t_ns: int) -> Localized | None:
        """The newest scans merged and localized, when every topic has a new one (else None). Without
        a transform for one of their frames (`MissingTransformError`) they stay pending: a merge once
        /tf_static has come takes them."""
        if len(self.newest) < len(self.scan_topics):
            return None
        scans = [self.newest[t] for t in self.scan_topics]
        extrinsics = [self.extrinsic(s.frame_id) for s in scans]
        self.newest = {}
        if self.last_scan is not None and (t_ns - self.last_scan) / NS > RESTART_GAP and \
                hasattr(self.localizer, "reset"):
            self.localizer.reset()
        self.last_scan = t_ns
        timed = any(s.time_increment > 0 for s in scans)
        twist = self.current_twist if self.deskew and timed else None
        self.deskewed += twist is not None
        if self.localizer is None:
            self.localizer = self._localizer(scans, extrinsics)
            estimate_fn = getattr(self.localizer, "estimate", None)
            self._takes_prior = estimate_fn is not None and "prior" in inspect.signature(estimate_fn).parameters
        merged = merge_scans(scans, extrinsics, twist)
        start = time.perf_counter()
        if self.current_prior is not None and self._takes_prior:
            estimate = self.localizer.estimate(merged.points, prior=self.current_prior)
        else:
            estimate = self.localizer.estimate(merged.points)
        ms = (time.perf_counter() - start) * 1000.0
        if isinstance(estimate, CartEstimate):
            estimate = CartEstimate(estimate.pose, estimate.covariance, estimate.debug, merged.stamp)
            self.pending = estimate
        else:
            estimate = None
        return Localized(t_ns, merged.stamp, len(merged.points), estimate, ms)

    def _localizer(self, scans: list[ScanMessage], extrinsics: list[Extrinsic]):
        """The localizer for these units: told their `LidarSpec` (read from the scans and extrinsics,
        `lidar_spec_from_scans`; noise from ``lidar``) when its factory takes one, as in the env."""
        try:
            spec = lidar_spec_from_scans(scans, extrinsics, self.lidar_base)
        except ValueError as error:  # units that differ: the localizer keeps its defaults, and says so
            self.lidar_info = {"derived": False, "why": str(error)}
            return self.make(None)
        self.lidar_info = {"derived": True, "n_beams": spec.n_beams,
                           "angle_increment_deg": math.degrees(spec.angle_increment), "scan_period_s": spec.scan_period,
                           "range_sigma_m": spec.range_sigma, "range_sigma_per_m": spec.range_sigma_per_m,
                           "mounts": [[m.x, m.y, m.yaw] for m in spec.mounts]}
        return self.make(spec)

    def odometry(self, odom, t_ns: int) -> list[BeliefUpdate]:
        """An odometry message: a belief update over the time since the previous one (the first waits
        for the second, which tells its period, and then both are returned)."""
        stamp, twist = stamp_ns(odom.header), odom.twist.twist
        step = (stamp, t_ns, float(twist.linear.x), float(twist.angular.z), self.pending)
        self.pending = None
        previous, self.last_odom = self.last_odom, stamp
        if previous is not None and (stamp - previous) / NS > RESTART_GAP:
            self.belief, previous = BeliefStage(self.filter), None
        if previous is None:
            self.first = step
            return []
        if stamp <= previous:
            self.pending = step[-1]
            return []
        dt = (stamp - previous) / NS
        updates = []
        if self.first is not None:
            updates.append(self._update(*self.first, dt))
            self.first = None
        updates.append(self._update(*step, dt))
        return updates

    def _update(self, stamp: int, t_ns: int, v: float, omega: float, estimate: CartEstimate | None,
                dt: float) -> BeliefUpdate:
        measurement = None if estimate is None else (estimate.pose.x, estimate.pose.y, estimate.pose.yaw)
        age = 0.0 if estimate is None or estimate.stamp is None else max(stamp / NS - estimate.stamp, 0.0)
        self.belief.update(measurement, v, omega, dt, age)
        covariance = None if self.belief.filter is None else self.belief.filter.covariance
        return BeliefUpdate(stamp, t_ns, self.belief.pose, covariance, self.belief.fresh, self.belief.lost)
