"""Graceful docking: the smooth control law of Park & Kuipers (2011) as Nav2 docks with it.

Reference of the maths: J. J. Park and B. Kuipers, "A smooth control law for graceful motion of
differential wheeled mobile robots in 2D environment", ICRA 2011, as implemented by Nav2 in
``nav2_graceful_controller/src/smooth_control_law.cpp`` (``calculateCurvature``,
``calculateRegularVelocity``) and ``nav2_graceful_controller/include/nav2_graceful_controller/
ego_polar_coords.hpp``, driven for docking by ``nav2_docking/opennav_docking/src/controller.cpp``
(the defaults below) and ``docking_server.cpp`` (``approachDock``: the target projected past the dock).

Egocentric polar coordinates of a target pose T = (x_T, y_T, theta_T) in frame R (Nav2's signs: the
line of sight enters with a minus, los = atan2(-y_T, x_T)):

    r = sqrt(x_T^2 + y_T^2),   phi = wrap(theta_T + los),   delta = wrap(los)

(delta is the robot's heading relative to the line of sight to T, phi the target's orientation
relative to it; both are 0 when T lies straight ahead and points the same way as the robot).

Curvature of the path to T:

    kappa = -1/r [ k_delta (delta - atan(-k_phi phi)) + (1 + k_phi / (1 + (k_phi phi)^2)) sin(delta) ]

Speed, each bound in Nav2's order, then the turn rate with the curvature kept:

    v = v_max / (1 + beta |kappa|^lambda)          slower on sharp curves
    v = min(v, v_max d / slowdown_radius)          slow down near the goal
    v = min(v, sqrt(2 d deceleration_max))         decelerate in time
    v = clamp(v, v_min, v_max)
    v = min(v, v_cap)                              (CartDock: v_cap = d / dt, see below)
    omega = clamp(kappa v, -omega_max, omega_max),  v = omega / kappa if kappa != 0

so a saturated turn rate slows the robot to v = omega_max / |kappa| instead of bending the path.
v_max and omega_max are ``v_linear_max`` and ``v_angular_max``, each capped by the bound env's drive
limits; commands are normalised to the env's action space [-1, 1]^2 by those limits.

How CartDock maps Nav2's docking: Nav2's staging pose (where the approach begins) is the env's start
pose in front of the cart mouth; its dock pose (where the approach ends) is the stop frame S, C
shifted by the env's ``stop_distance`` along -x. As in ``approachDock``, the law steers to a target
``projection`` m past the dock pose along its x axis, here T = S + (projection, 0, 0) in S: a point on
the rail axis inside the cart, pointing along the rails, so r never reaches the law's singularity at
r = 0 before the robot is at S. Nav2's approach ends on contact with the dock (the dock plugin's
``isDocked``); a cart gives no contact, so the robot must come to rest at S on its own: the speed
terms take d = -x_s, the distance left to S along the rails (the robot at (x_s, y_s, yaw_s) in S),
instead of r, the speed is capped by d / dt (S is not passed within one control period), and at
d <= ``stop_tolerance`` (or with S passed) the command is zero, latched until the next episode
(phase "stop"). Before the first estimate the command is zero; without an estimate for longer than
``estimate_timeout`` the robot stops (phase "lost"). The belief of C in R is the shared belief stage
(`controllers.belief.BeliefStage`: raw, or ``filter="ekf"|"ukf"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from controllers import belief
from controllers.base import BeliefController
from dock_env.factories import ParamsFactory
from dock_env.geometry import wrap_angle
from dock_env.validation import bounded, build, require, validate


@dataclass(frozen=True)
class GracefulParams:
    """The law's parameters: Nav2's docking controller names and defaults (``lambda_`` is Nav2's
    ``lambda``), plus Nav2's target projection and CartDock's stop and lost rules."""

    k_phi: float = bounded(3.0, ge=0)  # weight of the target orientation phi
    k_delta: float = bounded(2.0, gt=0)  # rate of convergence of the heading delta to its virtual control
    beta: float = bounded(0.4, ge=0)  # how strongly curvature slows the robot
    lambda_: float = bounded(2.0, gt=0)  # sharpness of that slow-down (Nav2: lambda)
    v_linear_min: float = bounded(0.1, ge=0)  # m/s floor of the speed profile
    v_linear_max: float = bounded(0.25, gt=0)  # m/s
    v_angular_max: float = bounded(0.75, gt=0)  # rad/s
    slowdown_radius: float = bounded(0.25, gt=0)  # m: linear slow-down within this distance of the goal
    deceleration_max: float = bounded(2.5, gt=0)  # m/s^2
    projection: float = bounded(0.25, ge=0)  # m: the target lies this far past S along the rails
    stop_tolerance: float = bounded(0.002, ge=0)  # m: stop this close to S
    estimate_timeout: float = bounded(1.0, gt=0)  # s without any estimate -> stop

    def __post_init__(self) -> None:
        validate(self)
        require(self, "v_linear_min", self.v_linear_min <= self.v_linear_max, f"<= v_linear_max ({self.v_linear_max})")


def ego_polar(target: tuple[float, float, float]) -> tuple[float, float, float]:
    """(r, phi, delta) of ``target`` = (x, y, yaw) in frame R (the robot at the origin, heading 0)."""
    x, y, yaw = target
    line_of_sight = math.atan2(-y, x)
    return math.hypot(x, y), wrap_angle(yaw + line_of_sight), wrap_angle(line_of_sight)


def curvature(r: float, phi: float, delta: float, k_phi: float, k_delta: float) -> float:
    """kappa = -1/r [k_delta (delta - atan(-k_phi phi)) + (1 + k_phi / (1 + (k_phi phi)^2)) sin(delta)]."""
    proportional = k_delta * (delta - math.atan(-k_phi * phi))
    feedback = (1.0 + k_phi / (1.0 + (k_phi * phi) ** 2)) * math.sin(delta)
    return -(proportional + feedback) / max(r, 1e-9)


def smooth_control_law(r: float, phi: float, delta: float, params: GracefulParams, distance: float | None = None,
                       v_max: float = math.inf, omega_max: float = math.inf,
                       v_cap: float = math.inf) -> tuple[float, float]:
    """(v, omega) toward the target at (r, phi, delta), the module's speed rules in Nav2's order.

    ``distance``: d of the slow-down and deceleration terms (default r, as Nav2); ``v_max`` and
    ``omega_max``: the drive's limits on top of the params' ``v_linear_max`` and ``v_angular_max``;
    ``v_cap``: a last speed bound before the turn rate is computed."""
    p = params
    d = r if distance is None else max(distance, 0.0)
    v_top, omega_top = min(p.v_linear_max, v_max), min(p.v_angular_max, omega_max)
    kappa = curvature(r, phi, delta, p.k_phi, p.k_delta)
    v = v_top / (1.0 + p.beta * abs(kappa) ** p.lambda_)
    v = min(v, v_top * d / p.slowdown_radius)
    v = min(v, math.sqrt(2.0 * d * p.deceleration_max))
    v = min(max(v, min(p.v_linear_min, v_top)), v_top)
    v = min(v, max(v_cap, 0.0))
    omega = min(max(kappa * v, -omega_top), omega_top)
    if kappa != 0.0:
        v = omega / kappa
    return v, omega


class _Episode:
    """One environment's state around its belief stage."""

    def __init__(self, belief_stage: belief.BeliefStage) -> None:
        self.belief = belief_stage
        self.phase = "approach"


class GracefulDockingController(BeliefController):
    """Park & Kuipers' smooth control law to the stop point S, with SB3's ``predict`` shape.

    ``filter``: None (raw estimates, held by odometry through dropouts), "ekf" or "ukf": the belief
    stage every slot holds. Bind it to its env first (``bind(env)``, as ``run_trial`` does): the stop
    distance, control period and drive limits are that env's.
    """

    episode = _Episode

    def __init__(self, params: GracefulParams | None = None, filter: str | None = None, **filter_params):
        super().__init__(params or GracefulParams(), filter, **filter_params)

    def _act_one(self, ep: _Episode, obs: np.ndarray) -> np.ndarray:
        p, env = self.params, self.bound
        ep.belief.update(belief.measurement(obs), obs[5], obs[6], env.dt, belief.measurement_age(obs))
        if ep.phase == "stop" or ep.belief.pose is None:
            return np.zeros(2)
        if ep.belief.lost:
            ep.phase = "lost"
            return np.zeros(2)
        ep.phase = "approach"
        # the distance left to S along the rails: -x of the robot in S
        distance = -belief.robot_in_stop(ep.belief.pose, env.stop_distance)[0]
        if distance <= p.stop_tolerance:
            ep.phase = "stop"
            return np.zeros(2)
        # the target T = S + (projection, 0, 0), expressed in R
        cx, cy, cyaw = ep.belief.pose
        back = env.stop_distance - p.projection
        r, phi, delta = ego_polar((cx - math.cos(cyaw) * back, cy - math.sin(cyaw) * back, cyaw))
        v, omega = smooth_control_law(r, phi, delta, p, distance=distance, v_max=env.v_max,
                                      omega_max=env.omega_max, v_cap=distance / env.dt)
        return np.clip([v / env.v_max, omega / env.omega_max], -1.0, 1.0)



def make_graceful(filter: str | None = None, filter_params: dict | None = None,
                  **params) -> GracefulDockingController:
    """The smooth control law; keywords are `GracefulParams` fields, plus the belief ``filter`` and its
    ``filter_params``."""
    graceful = build(GracefulParams, params, owner="GracefulParams (controller 'graceful'; also filter, filter_params)")
    return GracefulDockingController(graceful, filter=filter, **(filter_params or {}))


cast(ParamsFactory, make_graceful).params_type = GracefulParams  # the keys of parse_params
