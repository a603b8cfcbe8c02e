"""The cart belief every controller holds: frame C in frame R as a plain (x, y, yaw) float tuple.

These run once per control step in every trial and every training step, so they work on floats
rather than `Pose2D` objects; `controllers.pid` wraps them for Pose2D callers.

    measurement(obs)              the estimate of an 'estimate' observation, None if invalid
    robot_in_stop(cart, d)        T_S_R = (T_R_C T_C_S)^-1 with T_C_S = (-d, 0, 0)
    carry_forward(cart, v, w, dt) inverse(Delta) T_R_C, Delta = dock_env.robot.odometry_displacement
"""

from __future__ import annotations

import math

import numpy as np

from dock_env.geometry import wrap_angle
from dock_env.robot import odometry_displacement

Pose = tuple[float, float, float]


def measurement(obs: np.ndarray) -> Pose | None:
    """(x, y, yaw) of obs[1:5] if obs[0] flags an estimate and the values are finite, else None."""
    if obs[0] < 0.5 or not np.all(np.isfinite(obs[1:5])) or math.hypot(obs[3], obs[4]) < 1e-6:
        return None
    return float(obs[1]), float(obs[2]), math.atan2(obs[4], obs[3])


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
