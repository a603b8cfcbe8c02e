"""Differential-drive actuation and odometry: small pure functions.

Drive: the commanded body velocity (v, omega) is clipped to the robot's limits, passed through a
first-order motor lag with time constant tau, and rate-limited by the acceleration limits:

    dv = clip((v_cmd - v) * (1 - exp(-dt / tau)), -a_max dt, a_max dt)

(the same for omega with alpha_max). With tau = 0 the lag is a pass-through.

Odometry reports, for a step of dt, v = dx / dt (the forward component of the displacement,
in the robot frame at the step's start) and omega = dyaw / dt. Over one step the robot moves on
an arc (constant body velocity); an arc with forward component dx and heading change
theta has the lateral component dx tan(theta / 2), so the reported (v, omega) give back

    (dx, dy, dyaw) = (v dt, v dt tan(omega dt / 2), omega dt)         (`odometry_displacement`).

Odometry: the true displacement over a step, expressed in the robot frame at the step's start,
(dx, dyaw), gives v = dx / dt and omega = dyaw / dt; the measurement multiplies them by a
per-episode scale error (1 + b + s), b = odom_scale_bias (fixed, e.g. a worn wheel), s ~ N(0,
odom_scale_sigma^2), and adds white noise.
"""

from __future__ import annotations

import math

import numpy as np

from dock_env.geometry import Pose2D, relative
from dock_env.specs import RobotSpec


class Drive:
    """The drive model of the module docstring for a fixed physics step ``dt``."""

    def __init__(self, robot: RobotSpec, dt: float):
        self.robot = robot
        self.gain = 1.0 if robot.motor_lag == 0 else 1.0 - math.exp(-dt / robot.motor_lag)
        self.dv_max, self.dw_max = robot.accel_max * dt, robot.alpha_max * dt

    def limit(self, v_cmd: float, omega_cmd: float) -> tuple[float, float]:
        """Clip a command to the velocity limits."""
        r = self.robot
        return min(max(v_cmd, -r.v_max), r.v_max), min(max(omega_cmd, -r.omega_max), r.omega_max)

    def respond(self, v: float, omega: float, v_cmd: float, omega_cmd: float) -> tuple[float, float]:
        """Body velocity after one ``dt`` of tracking a command already within the limits."""
        dv = min(max((v_cmd - v) * self.gain, -self.dv_max), self.dv_max)
        dw = min(max((omega_cmd - omega) * self.gain, -self.dw_max), self.dw_max)
        return v + dv, omega + dw


def odometry_displacement(v: float, omega: float, dt: float) -> Pose2D:
    """The robot's pose after a step, in its pose at the step's start, from odometry's (v, omega)."""
    turn = omega * dt
    return Pose2D(v * dt, v * dt * math.tan(0.5 * turn), turn)


class Odometry:
    """Noisy wheel odometry: measured (v, omega) from consecutive true poses."""

    def __init__(self, robot: RobotSpec, rng: np.random.Generator):
        self.robot = robot
        self.scale = (1.0 + robot.odom_scale_bias) + robot.odom_scale_sigma * float(rng.standard_normal())

    def measure(self, before: Pose2D, after: Pose2D, dt: float,
                rng: np.random.Generator) -> tuple[float, float]:
        step = relative(before, after)
        noise_v, noise_w = rng.standard_normal(2)
        v = self.scale * step.x / dt + self.robot.odom_v_sigma * noise_v
        omega = self.scale * step.yaw / dt + self.robot.odom_omega_sigma * noise_w
        return float(v), float(omega)
