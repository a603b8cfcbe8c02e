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

Commands are normalised to the env's action space [-1, 1]^2 by the robot's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from controllers import belief
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.specs import RobotSpec, TaskSpec


@dataclass(frozen=True)
class PIDParams:
    v_max: float = 0.30  # m/s cruise speed (below RobotSpec.v_max)
    v_min: float = 0.02  # m/s floor of the speed profile before the stop
    slow_distance: float = 0.40  # m: full speed beyond this distance from the stop point
    lookahead: float = 0.45  # m
    align_lookahead: float = 0.20  # m, once within align_distance
    align_distance: float = 0.50  # m
    stop_tolerance: float = 0.002  # m
    kp: float = 1.5  # rad/s per m of lateral error
    ki: float = 0.05
    kd: float = 0.0
    integral_limit: float = 0.2  # m s
    estimate_timeout: float = 1.0  # s without any estimate -> stop
    dt: float = 0.1  # s between calls (the env's control_dt)
    to_pin: bool = False  # after the stop point, drive on to the pin on odometry alone (TaskSpec.dock_to_pin)
    pin_settle: float = 0.3  # s at rest at the stop point before the odometry phase
    stop_distance: float = TaskSpec().stop_distance
    robot_v_max: float = RobotSpec().v_max  # action scaling
    robot_omega_max: float = RobotSpec().omega_max

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "to_pin":
                if not isinstance(value, bool):
                    raise ValueError(f"PIDParams.to_pin must be a bool, got {value!r}")
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"PIDParams.{f.name} must be a finite number, got {value!r}")
            allowed_zero = f.name in ("ki", "kd", "kp", "stop_tolerance", "v_min")
            if value < 0 or (value == 0 and not allowed_zero):
                raise ValueError(f"PIDParams.{f.name} must be {'>= 0' if allowed_zero else '> 0'}, got {value!r}")
        if self.v_min > self.v_max:
            raise ValueError(f"PIDParams.v_min must be <= v_max, got {self.v_min!r} > {self.v_max!r}")


def robot_in_stop(cart_in_robot: Pose2D, stop_distance: float) -> Pose2D:
    """T_S_R = (T_R_C T_C_S)^-1 with T_C_S = (-stop_distance, 0, 0) (`controllers.belief`)."""
    return Pose2D(*belief.robot_in_stop((cart_in_robot.x, cart_in_robot.y, cart_in_robot.yaw), stop_distance))


def pursuit_curvature(robot_in_s: Pose2D, lookahead: float) -> float:
    """kappa = 2 g_y / |g|^2 for the axis point g = (x_s + L, 0) of S expressed in R."""
    goal_in_robot = compose(inverse(robot_in_s), Pose2D(robot_in_s.x + lookahead, 0.0, 0.0))
    gx, gy = goal_in_robot.x, goal_in_robot.y
    return 2.0 * gy / max(gx * gx + gy * gy, 1e-9)


def speed_profile(distance: float, yaw_error: float, params: PIDParams) -> float:
    """v = max(v_min, v_max min(1, dist / slow_distance)) max(cos(yaw), 0)."""
    v = max(params.v_min, params.v_max * min(1.0, distance / params.slow_distance))
    return v * max(math.cos(yaw_error), 0.0)


def carry_forward(cart_in_robot: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """The cart in the robot's new frame after an odometry step: inverse(Delta) * T_R_C."""
    return Pose2D(*belief.carry_forward((cart_in_robot.x, cart_in_robot.y, cart_in_robot.yaw), v, omega, dt))


class _Episode:
    """Per-environment controller state."""

    def __init__(self, pose_filter, dt: float) -> None:
        self.dt = dt
        self.settled = 0.0  # s spent in the stop phase (pin mode waits pin_settle before moving on)
        self.belief: Pose2D | None = None
        self.since_estimate = 0.0
        self.integral = 0.0
        self.last_error: float | None = None
        self.phase = "approach"
        self.filter = pose_filter
        if pose_filter is not None:
            pose_filter.reset()


class PIDDockingController:
    """PID pure-pursuit docking with SB3's ``predict`` shape.

    ``filter``: None (raw estimates, held by odometry through dropouts), "ekf" or "ukf".
    State lives inside the controller, one slot per environment of a batch; it is cleared by
    ``reset()`` or by ``episode_start`` flags, so ``predict(..., state=None)`` is always valid.
    """

    def __init__(self, params: PIDParams | None = None, filter: str | None = None, **filter_params):
        self.params = params or PIDParams()
        if filter is not None:
            from controllers.filters import make_filter

            make_filter(filter, **filter_params)  # validate now, not at the first step
        self.filter_name = filter
        self._filter_params = filter_params
        self._episodes: list[_Episode] = []

    def _new_episode(self) -> _Episode:
        if self.filter_name is None:
            return _Episode(None, self.params.dt)
        from controllers.filters import make_filter

        return _Episode(make_filter(self.filter_name, **self._filter_params), self.params.dt)

    def reset(self) -> None:
        self._episodes = []

    @property
    def phase(self) -> str:
        return self._episodes[0].phase if self._episodes else "approach"

    @property
    def belief(self) -> Pose2D | None:
        """The C-in-R pose the last command was computed from (first environment)."""
        return self._episodes[0].belief if self._episodes else None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if batch.ndim != 2 or batch.shape[1] != 7:
            raise ValueError(f"observation must have shape (7,) or (n, 7) (the 'estimate' layout), got {obs.shape}")
        if len(self._episodes) != len(batch):
            self._episodes = [self._new_episode() for _ in batch]
        starts = np.zeros(len(batch), bool) if episode_start is None else np.asarray(episode_start, bool)
        starts = np.broadcast_to(starts.reshape(-1), (len(batch),))
        actions = np.zeros((len(batch), 2), dtype=np.float32)
        for i, row in enumerate(batch):
            if starts[i]:
                self._episodes[i] = self._new_episode()
            actions[i] = self._act(self._episodes[i], row)
        return (actions[0] if single else actions), state

    def _act(self, ep: _Episode, obs: np.ndarray) -> np.ndarray:
        p = self.params
        measurement = _measurement(obs)
        v_odom, w_odom = (obs[5], obs[6]) if np.all(np.isfinite(obs[5:7])) else (0.0, 0.0)
        ep.since_estimate = 0.0 if measurement is not None else ep.since_estimate + p.dt
        odometry_mode = ep.phase in ("odometry", "done")
        self._update_belief(ep, None if odometry_mode else measurement, v_odom, w_odom)
        if ep.phase == "stop" and p.to_pin:
            ep.settled += p.dt
            if ep.settled >= p.pin_settle - 1e-9:
                ep.phase = odometry_mode = "odometry"
        if ep.phase in ("stop", "done") or ep.belief is None:
            return np.zeros(2)
        if not odometry_mode and ep.since_estimate > p.estimate_timeout:
            ep.phase = "lost"
            return np.zeros(2)
        in_s = robot_in_stop(ep.belief, 0.0 if odometry_mode else p.stop_distance)
        distance = -in_s.x
        if distance <= p.stop_tolerance:
            ep.phase = "done" if odometry_mode else "stop"
            return np.zeros(2)
        if not odometry_mode:
            ep.phase = "align" if distance <= p.align_distance else "approach"
        lookahead = p.align_lookahead if ep.phase in ("align", "odometry") else p.lookahead
        v = min(speed_profile(distance, in_s.yaw, p), distance / p.dt)
        error = in_s.y
        ep.integral = float(np.clip(ep.integral + error * p.dt, -p.integral_limit, p.integral_limit))
        derivative = 0.0 if ep.last_error is None else (error - ep.last_error) / p.dt
        ep.last_error = error
        omega = v * pursuit_curvature(in_s, lookahead) - (p.kp * error + p.ki * ep.integral + p.kd * derivative)
        return np.clip([v / p.robot_v_max, omega / p.robot_omega_max], -1.0, 1.0)


    @staticmethod
    def _update_belief(ep: _Episode, measurement: Pose2D | None, v_odom: float, w_odom: float) -> None:
        dt = ep.dt
        if ep.filter is not None:
            ep.filter.predict(v_odom, w_odom, dt)
            ep.filter.update(measurement)
            ep.belief = ep.filter.pose
        elif measurement is not None:
            ep.belief = measurement
        elif ep.belief is not None:
            ep.belief = carry_forward(ep.belief, v_odom, w_odom, dt)


def _measurement(obs: np.ndarray) -> Pose2D | None:
    """The cart estimate of an 'estimate' observation, None if invalid or non-finite."""
    pose = belief.measurement(obs)
    return None if pose is None else Pose2D(*pose)
