"""What a rotating lidar's sweep adds to a cart estimate's covariance, before and after de-skew.

A timed scan's points are measured over its sweep: point k at tau_k seconds after the stamp, from
frame R(tau_k) (`dock_env.lidar`, `dock_env.deskew`). Points moved to one reference time tau_ref
by a twist u = (v, omega) that is off by du carry, to first order, the displacement
(tau_k - tau_ref) du: a robot frame moved by (dt v, 0, dt omega) sees C at c = (c_x, c_y) (its
origin in R) at

    inverse(Delta) C  ~  C + dt G u,   G = [[-1, c_y], [0, -c_x], [0, -1]]   over (x, y, yaw).

Every point of one scan shares du, so a cart fitted to points taken at dt_k = tau_k - tau_ref is
off by about dt_bar G du, dt_bar a weighted mean of the dt_k of the points it was fitted to. Its
second moment is bounded by m2 = mean(dt_k^2) over those points (equal when they share one time,
as a leg's few points nearly do), taken here over the scan's points on the estimated cart's
footprint (within ``margin`` of its rails, legs and ends), so

    Sigma_sweep = m2 G Sigma_u G^T.

- Without de-skew the points stay in R at the stamp (tau_ref = 0) and the whole twist is the
  error: Sigma_u = u u^T (0.3 m/s over a 0.1 s sweep: up to 30 mm along the rails).
- De-skewed with the step's odometry (tau_ref = now - stamp), what is left is odometry's error in
  u: Sigma_u = diag(s_v^2 + (s_s v)^2, s_w^2 + (s_s omega)^2) with the drive's white noise s_v,
  s_w and scale error s_s (`dock_env.specs.RobotSpec` ``odom_v_sigma``, ``odom_omega_sigma``,
  ``odom_scale_sigma``; at 5 mm/s and 5 mrad/s over 0.1 s, 0.75 mm across the rails 1.5 m
  ahead). Changes of speed within the sweep (the drive accelerating) are left out.

These are the stage's assumptions (`dock_env.localization_stage`), stated for the simulated drive;
a real robot's odometry noise goes into the `RobotSpec` it runs with.
"""

from __future__ import annotations

import math

import numpy as np

from dock_env.geometry import Pose2D
from dock_env.specs import CartSpec, RobotSpec


def twist_covariance(v: float, omega: float, deskewed: bool, robot: RobotSpec) -> np.ndarray:
    """Sigma_u (2x2 over v, omega) of the twist error that moves a sweep's points (module docstring)."""
    if not deskewed:
        u = np.array([v, omega], dtype=float)
        return np.outer(u, u)
    s = robot.odom_scale_sigma
    return np.diag([robot.odom_v_sigma**2 + (s * v) ** 2, robot.odom_omega_sigma**2 + (s * omega) ** 2])


def sweep_covariance(points: np.ndarray, point_times: np.ndarray, reference_time: float, cart_pose: Pose2D,
                     cart: CartSpec, twist_cov: np.ndarray, margin: float = 0.1) -> np.ndarray:
    """Sigma_sweep (3x3 over x, y, yaw of C in R) for an estimate at ``cart_pose`` from a scan's
    ``points`` (N, 2, frame R) measured at ``point_times`` (N,) after its stamp and moved to
    ``reference_time`` with a twist of error covariance ``twist_cov`` (module docstring); zero when
    no point lies within ``margin`` of the cart."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    times = np.asarray(point_times, dtype=float).reshape(-1)
    if len(points) != len(times):
        raise ValueError(f"sweep_covariance: {len(points)} points but {len(times)} point times")
    c, s = math.cos(cart_pose.yaw), math.sin(cart_pose.yaw)
    dx, dy = points[:, 0] - cart_pose.x, points[:, 1] - cart_pose.y
    centre = cart.rail_centre  # the points about the rail centre, in C's axes
    u, w = c * dx + s * dy - centre.x, -s * dx + c * dy - centre.y
    on_cart = (np.abs(u) <= cart.rail_length / 2 + margin) & (np.abs(w) <= cart.half_width + margin)
    if not on_cart.any():
        return np.zeros((3, 3))
    m2 = float(np.mean((times[on_cart] - reference_time) ** 2))
    G = np.array([[-1.0, cart_pose.y], [0.0, -cart_pose.x], [0.0, -1.0]])
    return m2 * (G @ np.asarray(twist_cov, dtype=float) @ G.T)
