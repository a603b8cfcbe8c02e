"""PID pure-pursuit docking (the paper's controller, its ref. [4]) from cart estimates.

Every step the controller holds a belief of frame C in frame R: the latest estimate, or, when
the localizer returns nothing, the previous belief carried forward by odometry,

    T_R'C = inverse(Delta) * T_RC,   Delta = `odometry_displacement` of (v_odom, omega_odom) over dt,

or, with ``filter="ekf"|"ukf"``, a Kalman filter's estimate (controllers.filters). From the
belief it computes the robot's pose in the stop frame S, (x_s, y_s, yaw_s) with x_s < 0 before
the stop point, and the remaining distance along the cart axis, dist = -x_s.

Steering, pure pursuit toward a point on the cart axis (the x axis of S) a look-ahead L ahead:
the goal point g = (x_s + L, 0) in S is expressed in R as (g_x, g_y), and the arc through it
has curvature kappa = 2 g_y / (g_x^2 + g_y^2). A PID on the lateral error y_s trims it:

    omega = v kappa - (k_p y_s + k_i integral(y_s) dt + k_d d(y_s)/dt).

Speed profile: v = v_max min(1, dist / slow_distance), floored at v_min, times cos(yaw_s) to slow
down while badly misaligned; phases approach (dist > align_distance) -> align (look-ahead shrinks
to ``align_lookahead``) -> stop (dist <= stop_tolerance, or the stop point passed: command zero,
latched until the next episode). With ``to_pin`` (the paper's "odometry mode", for
``TaskSpec(dock_to_pin=True)``), after ``pin_settle`` s at rest the robot ignores the localizer,
carries its belief by odometry alone and drives on to the pin (frame C, the same law with the
target offset 0), phase "odometry" -> "done". Without an estimate for longer than ``estimate_timeout`` the
robot stops safely (phase "lost").

Commands are normalised to the env's action space [-1, 1]^2 by the limits of the robot of the env
the controller is bound to, and S is that env's stop frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import belief
from controllers.base import BeliefController
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.validation import bounded, require, validate


@dataclass(frozen=True)
class PIDParams:
    v_max: float = bounded(0.30, gt=0)  # m/s cruise speed (below RobotSpec.v_max)
    v_min: float = bounded(0.02, ge=0)  # m/s floor of the speed profile before the stop
    slow_distance: float = bounded(0.40, gt=0)  # m: full speed beyond this distance from the stop point
    lookahead: float = bounded(0.45, gt=0)  # m
    align_lookahead: float = bounded(0.20, gt=0)  # m, once within align_distance
    align_distance: float = bounded(0.50, gt=0)  # m
    stop_tolerance: float = bounded(0.002, ge=0)  # m
    kp: float = bounded(1.5, ge=0)  # rad/s per m of lateral error
    ki: float = bounded(0.05, ge=0)
    kd: float = bounded(0.0, ge=0)
    integral_limit: float = bounded(0.2, gt=0)  # m s
    estimate_timeout: float = bounded(1.0, gt=0)  # s without any estimate -> stop
    to_pin: bool = bounded(False)  # after the stop point, drive on to the pin on odometry alone (TaskSpec.dock_to_pin)
    pin_settle: float = bounded(0.3, gt=0)  # s at rest at the stop point before the odometry phase

    def __post_init__(self) -> None:
        validate(self)
        require(self, "v_min", self.v_min <= self.v_max, f"<= v_max ({self.v_max})")


def pursuit_curvature(robot_in_s: Pose2D, lookahead: float) -> float:
    """kappa = 2 g_y / |g|^2 for the axis point g = (x_s + L, 0) of S expressed in R."""
    goal_in_robot = compose(inverse(robot_in_s), Pose2D(robot_in_s.x + lookahead, 0.0, 0.0))
    gx, gy = goal_in_robot.x, goal_in_robot.y
    return 2.0 * gy / max(gx * gx + gy * gy, 1e-9)


def speed_profile(distance: float, yaw_error: float, params: PIDParams) -> float:
    """v = max(v_min, v_max min(1, dist / slow_distance)) max(cos(yaw), 0)."""
    v = max(params.v_min, params.v_max * min(1.0, distance / params.slow_distance))
    return v * max(math.cos(yaw_error), 0.0)


class _Episode:
    """One environment's PID state around its belief stage."""

    def __init__(self, belief_stage: belief.BeliefStage) -> None:
        self.belief = belief_stage
        self.settled = 0.0  # s spent in the stop phase (pin mode waits pin_settle before moving on)
        self.integral = 0.0
        self.last_error: float | None = None
        self.phase = "approach"


class PIDDockingController(BeliefController):
    """PID pure-pursuit docking with SB3's ``predict`` shape (`controllers.base`).

    ``filter``: None (raw estimates, held by odometry through dropouts), "ekf" or "ukf": the belief
    stage (`controllers.belief.BeliefStage`) every slot holds. Bind it to its env first
    (``bind(env)``, as ``run_trial`` does): the stop distance, control period and drive limits are
    that env's.
    """

    episode = _Episode

    def __init__(self, params: PIDParams | None = None, filter: str | None = None, **filter_params):
        super().__init__(params or PIDParams(), filter, **filter_params)

    def _act_one(self, ep: _Episode, obs: np.ndarray) -> np.ndarray:
        p, env = self.params, self.bound
        dt = env.dt
        measurement = belief.measurement(obs)
        v_odom, w_odom = obs[5], obs[6]
        odometry_mode = ep.phase in ("odometry", "done")
        ep.belief.update(None if odometry_mode else measurement, v_odom, w_odom, dt, belief.measurement_age(obs))
        if ep.phase == "stop" and p.to_pin:
            ep.settled += dt
            if ep.settled >= p.pin_settle - 1e-9:
                ep.phase, odometry_mode = "odometry", True
        if ep.phase in ("stop", "done") or ep.belief.pose is None:
            return np.zeros(2)
        if not odometry_mode and ep.belief.lost:
            ep.phase = "lost"
            return np.zeros(2)
        in_s = Pose2D(*belief.robot_in_stop(ep.belief.pose, 0.0 if odometry_mode else env.stop_distance))
        distance = -in_s.x
        if distance <= p.stop_tolerance:
            ep.phase = "done" if odometry_mode else "stop"
            return np.zeros(2)
        if not odometry_mode:
            ep.phase = "align" if distance <= p.align_distance else "approach"
        lookahead = p.align_lookahead if ep.phase in ("align", "odometry") else p.lookahead
        v = min(speed_profile(distance, in_s.yaw, p), distance / dt)
        error = in_s.y
        ep.integral = float(np.clip(ep.integral + error * dt, -p.integral_limit, p.integral_limit))
        derivative = 0.0 if ep.last_error is None else (error - ep.last_error) / dt
        ep.last_error = error
        omega = v * pursuit_curvature(in_s, lookahead) - (p.kp * error + p.ki * ep.integral + p.kd * derivative)
        return np.clip([v / env.v_max, omega / env.omega_max], -1.0, 1.0)
