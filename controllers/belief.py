"""The belief stage every controller holds (`BeliefStage`) and its float geometry: frame C in frame R
as a plain (x, y, yaw) tuple.

The helpers run once per control step in every trial and every training step, so they work on floats
rather than `Pose2D` objects; `controllers.pid` wraps them for Pose2D callers.

    measurement(obs)              the estimate of an 'estimate' observation, None if invalid
    measurement_age(obs)          its est_age (CartDock-v1), 0 for v0
    robot_in_stop(cart, d)        T_S_R = (T_R_C T_C_S)^-1 with T_C_S = (-d, 0, 0)
    carry_forward(cart, v, w, dt) inverse(Delta) T_R_C, Delta = dock_env.robot.odometry_displacement
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from controllers.filter_registry import make_filter
from controllers.lidar_view import LidarView
from dock_env.geometry import wrap_angle
from dock_env.robot import odometry_displacement

RAW = "raw"  # the belief name of the unfiltered stage (as filter=None), for forcing it where None means a default

Pose = tuple[float, float, float]


def measurement(obs: np.ndarray) -> Pose | None:
    """(x, y, yaw) of obs[1:5] if obs[0] flags an estimate with a direction (cos, sin) != (0, 0), else None
    (``obs``: a checked 'estimate' vector, `controllers.base.checked_observation`)."""
    if obs[0] < 0.5 or math.hypot(obs[3], obs[4]) < 1e-6:
        return None
    return float(obs[1]), float(obs[2]), math.atan2(obs[4], obs[3])


def measurement_age(obs: np.ndarray) -> float:
    """est_age (s) of a CartDock-v1 'estimate' observation (index 7); 0 for v0's 7 fields."""
    return float(obs[7]) if len(obs) > 7 else 0.0


def robot_in_stop(cart: Pose, stop_distance: float) -> Pose:
    """The robot in S: S is at (x_C - c d, y_C - s d) in R with C's yaw, and T_S_R = T_R_S^-1."""
    cx, cy, cyaw = cart
    c, s = math.cos(cyaw), math.sin(cyaw)
    sx, sy = cx - c * stop_distance, cy - s * stop_distance
    return -c * sx - s * sy, s * sx - c * sy, wrap_angle(-cyaw)


def carry_forward(cart: Pose, v: float, omega: float, dt: float) -> Pose:
    """The cart in the robot's next frame: p' = Rot(-theta) (p - d), yaw' = yaw - theta."""
    step = odometry_displacement(v, omega, dt)
    c, s = math.cos(step.yaw), math.sin(step.yaw)
    px, py = cart[0] - step.x, cart[1] - step.y
    return c * px + s * py, -s * px + c * py, wrap_angle(cart[2] - step.yaw)


class BeliefStage:
    """One episode's belief of C in R, shared by every controller: raw, EKF or UKF.

    Each control step: ``update(measurement, v, omega, dt, age)`` with the estimate delivered this
    step (or None), the odometry (v, omega) measured over the step just taken, and the estimate's
    age: how long before now the scan it came from was taken (a localizer's latency, or a
    rotating scan's span; 0 for a current estimate). Then

    - ``pose``: the belief, (x, y, yaw) of C in the current R, None before the first estimate;
      raw: the latest estimate, carried forward by odometry (`carry_forward`) over its age and
      then through dropouts; filtered (``filter=`` a name of `controllers.filter_registry.FILTERS`): the pose
      filter's state (predict by odometry, then update, with chi-square gating and re-locking after
      consecutive rejections, with the estimate extrapolated over its age; ``view``, where the env's
      lidars and the cart's mouth are, goes to the filters that use it: ``ekf_far_end``);
    - ``fresh``: an estimate arrived this step; ``age``: s since the last one arrived (0 when fresh);
    - ``lost``: no estimate for more than ``lost_after`` s (a controller then stops).

    The odometry of the last ``HISTORY`` s is kept to carry estimates over their age; an older
    estimate is carried over what is kept. Odometry only (no estimate ever again, as in the paper's
    "odometry mode"): pass None.
    """

    HISTORY = 2.0  # s of odometry kept

    def __init__(self, filter: str | None = None, lost_after: float = 1.0, view: LidarView | None = None,
                 **filter_params):
        if not (isinstance(lost_after, int | float) and math.isfinite(lost_after) and lost_after > 0):
            raise ValueError(f"BeliefStage.lost_after must be a number > 0, got {lost_after!r}")
        filter = None if filter == RAW else filter
        self.filter_name, self.lost_after = filter, float(lost_after)
        self.filter = None if filter is None else make_filter(filter, view=view, **filter_params)
        self.pose: Pose | None = None
        self.fresh = False
        self._misses = 0
        self.age = 0.0
        self._odometry: deque[tuple[float, float, float]] = deque()

    def update(self, measurement: Pose | None, v: float, omega: float, dt: float, age: float = 0.0) -> None:
        if not (math.isfinite(age) and age >= 0):
            age = 0.0  # a corrupt age: treat the estimate as current
        self._remember(v, omega, dt)
        since = self.odometry_since(age) if measurement is not None and age > 0 else ()
        if self.filter is not None:
            self.filter.predict(v, omega, dt)
            self.filter.update(measurement, since=since)
            pose = self.filter.pose
            self.pose = None if pose is None else (pose.x, pose.y, pose.yaw)
        elif measurement is not None:
            self.pose = measurement
            for step in since:
                self.pose = carry_forward(self.pose, *step)
        elif self.pose is not None:
            self.pose = carry_forward(self.pose, v, omega, dt)
        self.fresh = measurement is not None
        self._misses = 0 if self.fresh else self._misses + 1
        self.age = self._misses * dt

    def _remember(self, v: float, omega: float, dt: float) -> None:
        self._odometry.append((float(v), float(omega), float(dt)))
        if len(self._odometry) > math.ceil(self.HISTORY / dt) + 1:
            self._odometry.popleft()

    def odometry_since(self, age: float) -> list[tuple[float, float, float]]:
        """The odometry steps (v, omega, dt) of the last ``age`` seconds, oldest first; the oldest is cut
        to the part of its step after that time (odometry is taken constant over a step)."""
        steps: list[tuple[float, float, float]] = []
        left = age
        for v, omega, dt in reversed(self._odometry):
            if left <= 1e-12:
                break
            steps.append((v, omega, min(dt, left)))
            left -= dt
        return steps[::-1]

    @property
    def lost(self) -> bool:
        return self.age > self.lost_after + 1e-9
