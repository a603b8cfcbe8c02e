"""CartDock (v0, v1, v2): dock a differential-drive robot under a passive cart from 2D lidar scans.

## Description
The robot starts ``TaskSpec.start_distance`` (1.36 m) in front of the mouth of a cart with two
L-shaped rails (paper Fig. 3) and must stop at the stop point S, 0.70 m before the pin, within
+-35 mm and +-4 deg, without touching anything (paper V-A). Walls, pallets and a second
identical cart surround it depending on the scenario (`dock_env.scenarios`). Each step is one
lidar scan (10 Hz); the pymunk world runs ``physics_substeps`` sub-steps per step.

Frames: world = frame C of the target cart (pin at the origin, x into the cart); R = robot
(x forward, y left); S = C shifted by -stop_distance along x.

## Sensing and localization
This class senses and never localizes: each step it casts the lidar scan (``env.scan``, a
`LidarScan` in frame R, computed on first read), measures odometry and reports the truth and the
sim time. ``gym.make("CartDock-v0", localizer=...)`` wraps it in the localization stage
(`dock_env.localization_stage.LocalizationStage`), which runs the localizer on the scan and fills
the estimate fields below; ``env.unwrapped`` is this class.

## Action space
``Box(-1, 1, (2,), float32)``: (v, omega) as fractions of ``RobotSpec.v_max`` and
``omega_max``. Out-of-range actions are clipped; NaN, inf or a wrong shape raise ValueError.

## Observation space (``observation=``)
``"estimate"`` (default), ``Box((7,), float32)``:

| index | field          | unit  | meaning                                                      |
|-------|----------------|-------|--------------------------------------------------------------|
| 0     | est_valid      | 0/1   | 1 if the localizer returned an estimate this step (stage)    |
| 1     | cart_x         | m     | x of frame C in frame R (0 when est_valid = 0)               |
| 2     | cart_y         | m     | y of frame C in frame R                                      |
| 3     | cart_cos_yaw   |       | cos of the yaw of C in R (0 when est_valid = 0)              |
| 4     | cart_sin_yaw   |       | sin of the yaw of C in R                                     |
| 5     | odom_v         | m/s   | measured forward speed over the last step (noisy odometry)   |
| 6     | odom_omega     | rad/s | measured yaw rate over the last step                         |
| 7     | est_age        | s     | CartDock-v1 only: how long before this step the estimate's   |
|       |                |       | scan was taken (its latency and scan span; 0 with no estimate)|

``"scan"``, ``Box(0, range_max, (n_units * n_beams,), float32)``: the ranges of every lidar
beam, unit after unit; no return (out of range, dropout, self-occlusion) reads ``range_max``.

``"goal"``, ``Dict(observation, achieved_goal, desired_goal)`` for HER: ``observation`` is the
estimate vector above; ``achieved_goal`` = (x, y, cos yaw, sin yaw) of the TRUE robot pose in
S (privileged, as in Gymnasium-Robotics' Fetch tasks); ``desired_goal`` = (0, 0, 1, 0).

## Rewards
Let d = |(x, y)| + yaw_weight |yaw| be the distance of the true pose of R in S.
Dense (``"estimate"``, ``"scan"``): ``progress_weight * (d_prev - d) - time_penalty`` per step,
``+ success_bonus`` on success, ``- collision_penalty`` on a collision, ``- failure_penalty`` on a
stop outside tolerance or leaving the area. Goal mode: ``compute_reward`` =
``-d * control_dt + success_bonus * [within tolerance] - collision_penalty * [collision]``,
vectorised, and exactly the step reward. ``info["reward_terms"]`` itemises every step's reward.

CartDock-v2 (``reward_v2=True``) adds an accuracy bonus inside the tolerance (B_a q, q = 1 at a
perfect stop, 0 at the tolerance's corner), a smoothness charge on action changes and the failure
penalty on the timeout, so hovering and oscillating cost and a more accurate stop scores more;
its goal mode keeps -d dt for progress, and ``compute_reward`` reads the goal-independent inputs
from ``info["reward_context"]`` (collision, stopped, left_area, timeout, action_change). The
formulas, the weights and why a hover until the timeout never beats a dock: `RewardSpec`.

## Episode end
A stop is the end of a motion: once the robot has travelled ``TaskSpec.min_travel``, commanded
and measured speeds below ``stop_speed``/``stop_omega`` mean it stopped (before that, a
controller may wait for its first estimate). Terminated on: success (stopped with the pose in S
within tolerance); a collision with any solid or person; a stop outside tolerance (the paper's
"misrecognition" failure); leaving ``area_radius`` around S. Truncated after ``max_steps``.

With ``TaskSpec(dock_to_pin=True)`` (the paper's "odometry mode"), a successful stop at S does not
end the episode: the robot must then drive on and stop at the pin (frame C) within the same
tolerances; the dense reward then measures d toward C, and success needs both stops.

## Info
Every step's ``info`` (and reset's, where a value exists before the first step):

| key              | value                                                                     |
|------------------|---------------------------------------------------------------------------|
| time             | s: sim time of this step's scan and odometry                              |
| truth            | Pose2D of R in S, true                                                    |
| truth_cart       | Pose2D of C in R, true                                                    |
| odometry         | (v m/s, omega rad/s) measured over the last step                          |
| errors           | (x m, y m, yaw rad) of R in S, the tuple of ``truth``                     |
| stop_errors      | Pose2D of R in S where the drive to S ended (the paper's accuracy): on    |
|                  | the step the robot stops at S, or, when the episode ends before a stop at |
|                  | S (collision, leaving the area, the env's own timeout), on that last      |
|                  | step; None until then. In pin mode the stop at S does not end the         |
|                  | episode; ``stop_errors`` keeps that stop's pose to the end                |
| pin_errors       | Pose2D of R in C                                                          |
| phase            | "approach" until the robot's front passes the mouth, then "entering",     |
|                  | "to_pin" in pin mode, finally "docked" or "failed"                        |
| is_success       | the episode ended in success                                              |
| collision        | the robot touches a solid or a person                                     |
| reward_terms     | this step's reward by term (empty at reset)                               |
| reward_context   | after a step: the goal-independent reward inputs (`REWARD_CONTEXT`)       |
| navigation_prior | at reset only: a `PosePrior` of C in R, the truth plus the navigation     |
|                  | stack's error (`TaskSpec.prior_sigma_xy`/``prior_sigma_yaw``)             |

The localization stage adds ``estimate`` (CartEstimate | None) and, with ``prior=True``,
``prior`` (`dock_env.localization_stage`). Every value follows from the seed and the actions, so
a seeded run reproduces ``info`` exactly; the localizer's measured wall time is not in it but on
the stage, ``last_loc_ms``.

## Arguments
``gym.make("CartDock-v0", scenario="SC", localizer="oracle", observation="estimate",
render_mode=None, cart=CartSpec(), robot=RobotSpec(), lidar=LidarSpec(), task=TaskSpec(),
reward=RewardSpec(), scenario_params=None)``. ``localizer`` is a registered name
(`dock_env.localization.localizer_names()`: "oracle", "gr", "gr_faithful", "cl", ...), an object
with ``estimate(points)``, or None; it goes to the localization stage, every other argument to
this class. ``scenario_params`` composes the scene (gaps to walls and to neighbour carts,
neighbours on either side, shifted, turned or of other dimensions, pallets and totes placed by
the user, people walking through it): the keys are tabled in `dock_env.scenarios`.

``reset(options=...)``, each for that episode only:

| option            | meaning                                                                   |
|-------------------|---------------------------------------------------------------------------|
| `start_distance`  | m: the along-axis start, robot centre to the mouth plane (world x of the  |
|                   | start = mouth_x - start_distance); also scales the navigation prior's     |
|                   | sigma (``env.unwrapped.episode_task.start_distance``)                     |
| `start_offset`    | (y m, yaw rad): lateral offset from the rails' centre line and heading    |
|                   | from the cart axis; unset, the scenario draws one from the seed           |
| `tolerance_scale` | multiplies tol_x, tol_y, tol_yaw (``episode_task``), e.g. for curricula   |
| `scenario_params` | a dict updating the env's ``scenario_params`` key by key                  |
| `robot`           | a RobotSpec (drive, mass, odometry) replacing the env's for the episode   |
|                   | (``env.unwrapped.episode_robot``), e.g. for domain randomisation          |
| `lidar`           | a LidarSpec (noise, dropouts, resolution) replacing the env's likewise    |

``robot`` and ``lidar`` must keep the body, the speed limits, the mounts and the range (and
n_beams with ``observation="scan"``): the spaces depend on them.

Together ``start_distance`` and ``start_offset`` fix the whole start pose (x, y, yaw) of R in
the world: ``dock_env.scenarios.start_pose``. A start whose footprint overlaps a solid raises
ValueError.

## Version history
* v0: initial release. The localizer moved from ``step`` into the localization stage without
  changing any observation, reward or trajectory.
* v1: the 'estimate' vector (also in the goal Dict) carries ``est_age`` (index 7), so a belief
  stage can carry a delayed estimate (localizer latency, rotating-scan span) to the present.
  Everything else as v0.
* v2: the reward of `RewardSpec`'s v2 formula (accuracy inside the tolerance, smoothness, timeout);
  observations, dynamics and trajectories as v1. The default id (``dock_env.ENV_ID``) from v2 on:
  a reward change moves no trajectory, so studies on it give the same trials as on v1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dock_env.geometry import IDENTITY, Pose2D, compose, inverse, relative
from dock_env.lidar import LidarArray, LidarScan
from dock_env.localization import CartEstimate, PosePrior
from dock_env.localization_stage import FrontEnd, LocalizationStage, driver_points
from dock_env.render import SceneView, heading_label, robot_outline
from dock_env.robot import Odometry
from dock_env.scenarios import build_scene
from dock_env.scene import outline_segments
from dock_env.specs import CartSpec, LidarSpec, RobotSpec, TaskSpec
from dock_env.validation import bounded, validate
from dock_env.world import DockWorld

OBSERVATION_MODES = ("estimate", "scan", "goal")
RESET_OPTIONS = ("start_offset", "start_distance", "tolerance_scale", "scenario_params", "robot", "lidar")
# what an episode's RobotSpec / LidarSpec (reset options) must keep: the spaces and the lidar mounts depend on them
_FIXED_ROBOT_FIELDS = ("width", "length", "v_max", "omega_max")
_FIXED_LIDAR_FIELDS = ("mounts", "range_max")
_POSITION_BOUND = 20.0
_AGE_BOUND = 10.0  # s, the largest est_age an observation reports


@dataclass(frozen=True)
class RewardSpec:
    """The reward weights of every CartDock version; which terms apply is the env version's.

    Notation: d = |(x, y)| + yaw_weight |yaw| the distance of the true pose of R in the target
    frame (S; C in pin mode); a_t in [-1, 1]^2 the command of step t after clipping (a_{-1} = 0);
    e = (x / tol_x, y / tol_y, yaw / tol_yaw) the error in units of the episode's tolerance;
    ``success`` = stopped within tolerance without collision; ``failure`` = stopped outside
    tolerance, or the area left; ``timeout`` = the env's own truncation (``TaskSpec.max_steps``).

    v0 and v1 (dense): ``w_p (d_prev - d) - c_t + B_s [success] - P_c [collision] - F [failure]``
    with w_p = progress_weight, c_t = time_penalty, B_s = success_bonus, P_c = collision_penalty,
    F = failure_penalty. Goal mode: ``-d dt + B_s [within tolerance] - P_c [collision]``.

    v2 (dense) adds an accuracy bonus, a smoothness charge and a timeout penalty:

        r_t = w_p (d_prev - d) - c_t - c_a |a_t - a_{t-1}|^2
              + [success] (B_s + B_a q(e)) - P_c [collision] - F [failure or timeout],
        q(e) = 1 - |e| / sqrt(3)  in [0, 1] inside the tolerance box (|e_i| <= 1),

    c_a = smoothness_penalty, B_a = accuracy_bonus. q is 1 at a perfect stop, 0 at the box's
    corner and strictly decreasing in each |e_i|: a more accurate stop scores strictly more.
    Hovering costs c_t a step, oscillating also c_a |Delta a|^2, and the timeout costs F.
    Goal mode (v2): the progress term becomes ``-d dt`` (a function of the goals only, so HER can
    relabel it); every other term as in dense mode, read from ``info["reward_context"]``.

    Why a stop-and-wait (or any hover) until the timeout scores below any successful dock of the
    same episode (dense modes). With N = max_steps, the progress terms telescope to
    w_p (d_0 - d_end) and |Delta a|^2 <= 8, so a success at step T <= N returns at least
    w_p d_0 - w_p d_tol - c_t T - 8 c_a T + B_s (d_tol = |(tol_x, tol_y)| + yaw_weight tol_yaw,
    the largest d inside the tolerance), and a timeout at most w_p d_0 - c_t N - F. The dock
    wins whenever B_s + F > w_p d_tol + 8 c_a N: CartDock-v2 checks this inequality
    (`check_dock_beats_timeout`) and refuses weights that break it.
    """

    progress_weight: float = bounded(10.0, ge=0)  # per metre of progress toward S
    yaw_weight: float = bounded(0.5, ge=0)  # metres per radian in the distance d
    time_penalty: float = bounded(0.01, ge=0)
    success_bonus: float = bounded(10.0, ge=0)
    collision_penalty: float = bounded(20.0, ge=0)
    failure_penalty: float = bounded(5.0, ge=0)
    accuracy_bonus: float = bounded(5.0, ge=0)  # v2: B_a, for a perfect stop
    smoothness_penalty: float = bounded(0.002, ge=0)  # v2: c_a, per unit of |Delta a|^2

    def __post_init__(self) -> None:
        validate(self)

    def check_dock_beats_timeout(self, task: TaskSpec) -> None:
        """ValueError unless B_s + F > w_p d_tol + 8 c_a N (the v2 guarantee of the docstring)."""
        d_tol = math.hypot(task.tol_x, task.tol_y) + self.yaw_weight * task.tol_yaw
        worst = self.progress_weight * d_tol + 8 * self.smoothness_penalty * task.max_steps
        if self.success_bonus + self.failure_penalty <= worst:
            total = self.success_bonus + self.failure_penalty
            raise ValueError(f"RewardSpec.success_bonus + failure_penalty ({total}) must exceed "
                             f"progress_weight d_tol + 8 smoothness_penalty max_steps ({worst:.4g}) in "
                             "CartDock-v2, or a hover until the timeout could outscore a dock")


def accuracy(x_err, y_err, yaw_err, task: TaskSpec):
    """q(e) = 1 - |e| / sqrt(3), e = (x / tol_x, y / tol_y, yaw / tol_yaw) (arrays broadcast)."""
    e = np.stack(np.broadcast_arrays(np.asarray(x_err, float) / task.tol_x, np.asarray(y_err, float) / task.tol_y,
                                     np.asarray(yaw_err, float) / task.tol_yaw))
    return 1.0 - np.sqrt(np.sum(e * e, axis=0)) / math.sqrt(3.0)


def goal_distance(achieved: np.ndarray, desired: np.ndarray, yaw_weight: float):
    """(d, (dx, dy), dyaw) between (x, y, cos, sin) goals over leading axes, with
    d = |(dx, dy)| + yaw_weight |dyaw|."""
    delta = achieved[..., :2] - desired[..., :2]
    dyaw = np.arctan2(achieved[..., 3] * desired[..., 2] - achieved[..., 2] * desired[..., 3],
                      achieved[..., 2] * desired[..., 2] + achieved[..., 3] * desired[..., 3])
    return np.hypot(delta[..., 0], delta[..., 1]) + yaw_weight * np.abs(dyaw), delta, dyaw


def goal_reward(achieved_goal, desired_goal, info, task: TaskSpec, spec: RewardSpec, dt: float) -> np.ndarray:
    """-d dt + success_bonus [within tolerance] - collision_penalty [info collision], vectorised.

    ``info`` is a dict, a sequence of dicts (one per goal, as SB3's HER passes) or None.
    """
    achieved = np.asarray(achieved_goal, dtype=np.float64)
    desired = np.asarray(desired_goal, dtype=np.float64)
    distance, delta, dyaw = goal_distance(achieved, desired, spec.yaw_weight)
    within = task.within_tolerance(delta[..., 0], delta[..., 1], dyaw)
    infos = [info] if isinstance(info, dict) else [] if info is None else list(info)
    flags = np.array([bool(i.get("collision", False)) for i in infos], dtype=float)
    collided = flags.reshape(distance.shape) if flags.size == distance.size else 0.0
    return -distance * dt + spec.success_bonus * within - spec.collision_penalty * collided


REWARD_CONTEXT = ("collision", "stopped", "left_area", "timeout", "action_change")


def goal_reward_v2(achieved_goal, desired_goal, info, task: TaskSpec, spec: RewardSpec, dt: float) -> np.ndarray:
    """The v2 goal-mode reward of `RewardSpec`, vectorised: the goal-dependent terms (-d dt, whether
    the stop is within tolerance, its accuracy) from the goals, the rest from each info's
    ``reward_context`` (``REWARD_CONTEXT``: collision, stopped, left_area, timeout as 0/1 and
    action_change = |a_t - a_{t-1}|^2). ``info``: a dict, a sequence of dicts, or None (all zero)."""
    achieved = np.asarray(achieved_goal, dtype=np.float64)
    desired = np.asarray(desired_goal, dtype=np.float64)
    distance, delta, dyaw = goal_distance(achieved, desired, spec.yaw_weight)
    infos = [info] if isinstance(info, dict) else [] if info is None else list(info)
    if len(infos) not in (0, 1, distance.size):
        raise ValueError(f"goal_reward_v2: {len(infos)} infos for {distance.size} goals")
    if any("reward_context" not in i for i in infos):
        raise ValueError("goal_reward_v2 needs each info's reward_context (CartDock-v2 puts it in every step's "
                         "info; with SB3's HER pass replay_buffer_kwargs copy_info_dict=True)")
    table = np.array([[float(i["reward_context"][k]) for k in REWARD_CONTEXT] for i in infos] or [[0.0] * 5])
    shape = distance.shape if len(infos) > 1 else ()
    collision, stopped, left_area, timeout, change = (column.reshape(shape) for column in table.T)
    within = task.within_tolerance(delta[..., 0], delta[..., 1], dyaw)
    success = stopped * within * (1 - collision)
    failure = np.maximum(np.maximum(stopped * (1 - within), left_area), timeout)
    bonus = spec.success_bonus + spec.accuracy_bonus * accuracy(delta[..., 0], delta[..., 1], dyaw, task)
    return (-distance * dt - spec.time_penalty - spec.smoothness_penalty * change + success * bonus
            - spec.collision_penalty * collision - spec.failure_penalty * failure)


def pose_goal(pose: Pose2D) -> np.ndarray:
    return np.array([pose.x, pose.y, math.cos(pose.yaw), math.sin(pose.yaw)], dtype=np.float32)


def _achieved_goal(robot_in_stop: Pose2D) -> np.ndarray:
    return np.clip(pose_goal(robot_in_stop), -_POSITION_BOUND, _POSITION_BOUND)


DESIRED_GOAL = pose_goal(IDENTITY)  # the robot at S


class CartDockEnv(gym.Env):
    __doc__ = __doc__
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}
    _modes: tuple[str, ...] = ("estimate", "scan")

    def __init__(self, scenario: str = "SC", observation: str = "estimate",
                 render_mode: str | None = None, cart: CartSpec | None = None,
                 robot: RobotSpec | None = None, lidar: LidarSpec | None = None,
                 task: TaskSpec | None = None, reward: RewardSpec | None = None,
                 scenario_params: dict | None = None, estimate_age: bool = False, reward_v2: bool = False):
        if observation not in self._modes:
            raise ValueError(f"unknown observation {observation!r} for {type(self).__name__}; valid: "
                             f"{', '.join(self._modes)} (gym.make picks the class for every mode)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}")
        self.cart, self.robot = cart or CartSpec(), robot or RobotSpec()
        self.lidar_spec, self.task, self.reward_spec = lidar or LidarSpec(), task or TaskSpec(), reward or RewardSpec()
        self.scenario, self.scenario_params = scenario, dict(scenario_params or {})
        self.observation_mode, self.render_mode = observation, render_mode
        if not isinstance(estimate_age, bool):
            raise ValueError(f"estimate_age must be a bool, got {estimate_age!r}")
        self.estimate_age = estimate_age  # CartDock-v1: the estimate vector carries est_age
        if not isinstance(reward_v2, bool):
            raise ValueError(f"reward_v2 must be a bool, got {reward_v2!r}")
        self.reward_v2 = reward_v2  # CartDock-v2: the reward of RewardSpec's v2 formula
        if reward_v2:
            self.reward_spec.check_dock_beats_timeout(self.task)
        build_scene(scenario, self.cart, np.random.default_rng(0), self.task.start_distance, robot=self.robot,
                    **self.scenario_params)  # validate the scenario name and parameters now
        self.lidar = LidarArray(self.lidar_spec, self.robot)
        self.dt = self.task.control_dt
        self.stop_world = compose(IDENTITY, self.task.stop_in_cart)
        self.episode_task = self.task  # the task of the current episode (reset options may change it)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = self._make_observation_space()
        self._view = SceneView()
        self._window = None
        self.render_in_step = True  # human mode; a wrapping stage that renders itself turns it off
        self.shown_estimate: CartEstimate | None = None  # what render draws as the estimated C; the stage sets it

    # ----------------------------------------------------------------- spaces
    def _make_observation_space(self) -> spaces.Space:
        r = self.robot
        high = np.array([1, _POSITION_BOUND, _POSITION_BOUND, 1, 1, 2 * r.v_max, 2 * r.omega_max]
                        + ([_AGE_BOUND] if self.estimate_age else []), dtype=np.float32)
        low = -high
        low[0] = 0.0
        low[7:] = 0.0
        estimate = self.estimate_space = spaces.Box(low, high, dtype=np.float32)
        if self.observation_mode == "estimate":
            return estimate
        if self.observation_mode == "scan":
            n = self.lidar.n_rays
            return spaces.Box(0.0, self.lidar_spec.range_max, (n,), np.float32)
        goal_high = np.array([_POSITION_BOUND, _POSITION_BOUND, 1, 1], dtype=np.float32)
        goal = spaces.Box(-goal_high, goal_high, dtype=np.float32)
        return spaces.Dict({"observation": estimate, "achieved_goal": goal, "desired_goal": goal})

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: {list(RESET_OPTIONS)}")
        self.episode_task = self._episode_task(options)
        self.episode_robot, lidar = self._episode_specs(options)
        self.scene = build_scene(self.scenario, self.cart, self.np_random, self.episode_task.start_distance,
                                 start_offset=options.get("start_offset"), robot=self.robot,
                                 **self._episode_scenario_params(options))
        self.world = DockWorld(self.scene, self.episode_robot, self.dt / self.task.physics_substeps,
                               history=lidar.scan_span)
        self._starts, self._ends = outline_segments(self.scene.solids)
        self._odometry = Odometry(self.episode_robot, self.np_random)
        self._lidar_bits = np.random.PCG64(int(self.np_random.integers(2**63)))
        self._lidar_rng = np.random.Generator(self._lidar_bits)
        self._lidar_start = self._lidar_bits.state
        self._episode_lidar = lidar.for_episode(np.random.Generator(self._lidar_bits.jumped()))
        self.navigation_prior = self._navigation_prior(np.random.Generator(self._lidar_bits.jumped(2)))
        self._steps = 0
        self._target = self.stop_world
        self._stop_errors: Pose2D | None = None
        self._travelled = 0.0
        self._odom = (0.0, 0.0)
        self._command = (0.0, 0.0)
        self._action = np.zeros(2)  # the last clipped action in [-1, 1]^2 (v2's smoothness term)
        self._trail = [self.world.pose]
        self._distance = self._distance_to_target(relative(self._target, self.world.pose))
        self._scan: LidarScan | None = None
        self.shown_estimate = None
        pose = self.world.pose
        info = self._info(pose, relative(self.stop_world, pose), {}, False, "approach")
        info["navigation_prior"] = self.navigation_prior
        return self._observation(), info

    # ------------------------------------------------------------------- step
    def step(self, action):
        command = self._command_from(action)
        action_now = np.array([command[0] / self.robot.v_max, command[1] / self.robot.omega_max])
        action_change, self._action = float(np.sum((action_now - self._action) ** 2)), action_now
        before = self.world.pose
        self.world.step(command, self.task.physics_substeps)
        pose = self.world.pose
        self._steps += 1
        self._command = command
        self._trail.append(pose)
        self._travelled += math.hypot(pose.x - before.x, pose.y - before.y)
        self._odom = self._odometry.measure(before, pose, self.dt, self.np_random)
        self._scan = None
        in_stop, in_target = relative(self.stop_world, pose), relative(self._target, pose)
        collision = self.world.contacts > 0
        stopped = self._is_stopped()
        within = bool(self.episode_task.within_tolerance(in_target.x, in_target.y, in_target.yaw))
        left_area = math.hypot(in_stop.x, in_stop.y) > self.task.area_radius
        at_stop_point = self._target is self.stop_world
        go_on_to_pin = stopped and within and not collision and at_stop_point and self.task.dock_to_pin
        if go_on_to_pin:
            self._stop_errors = in_stop
            stopped = False
        success = stopped and within and not collision
        terminated = collision or stopped or left_area
        truncated = not terminated and self._steps >= self.task.max_steps
        if (terminated or truncated) and self._stop_errors is None:
            self._stop_errors = in_stop
        context = {"collision": collision, "stopped": stopped, "left_area": left_area, "timeout": truncated,
                   "action_change": action_change}
        terms = self._reward_terms(in_target, success, collision, (stopped and not within) or left_area, context)
        reward = sum(terms.values())
        if go_on_to_pin:
            self._target, self._travelled = IDENTITY, 0.0
            self._distance = self._distance_to_target(relative(self._target, pose))
        phase = "docked" if success else "failed" if terminated else self._phase(pose)
        info = self._info(pose, in_stop, terms, success, phase)
        info["reward_context"] = context
        if self.render_mode == "human" and self.render_in_step:
            self.render()
        return self._observation(), float(reward), terminated, truncated, info

    def _navigation_prior(self, rng: np.random.Generator) -> PosePrior:
        """Where navigation says the cart is at the start: C in R plus N(0, Sigma), Sigma =
        diag(s_xy^2, s_xy^2, s_yaw^2) (k d)^2 with k = 1 / the paper's 1.36 m and d this episode's
        start distance (`TaskSpec.prior_sigma_xy`, ``prior_sigma_yaw``). Drawn from a jumped copy
        of the lidar stream, so it shifts no other draw."""
        task = self.episode_task
        scale = task.start_distance / TaskSpec().start_distance
        sigma = np.array([task.prior_sigma_xy, task.prior_sigma_xy, task.prior_sigma_yaw]) * scale
        truth = inverse(self.world.pose)
        noise = sigma * rng.standard_normal(3)
        return PosePrior(Pose2D(truth.x + noise[0], truth.y + noise[1], truth.yaw + noise[2]), np.diag(sigma**2))

    def _episode_scenario_params(self, options: dict) -> dict:
        """The env's ``scenario_params`` updated, key by key, by this episode's reset option of that name."""
        overrides = options.get("scenario_params") or {}
        if not isinstance(overrides, dict):
            raise ValueError(f"reset option scenario_params must be a dict, got {overrides!r}")
        return {**self.scenario_params, **overrides}

    def _episode_task(self, options: dict) -> TaskSpec:
        """The env's task with this episode's ``start_distance`` and ``tolerance_scale`` (validated by TaskSpec)."""
        task = self.task
        distance = options.get("start_distance", task.start_distance)
        scale = options.get("tolerance_scale", 1.0)
        if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"reset option tolerance_scale must be a number > 0, got {scale!r}")
        if distance == task.start_distance and scale == 1.0:
            return task
        return replace(task, start_distance=distance, tol_x=task.tol_x * scale, tol_y=task.tol_y * scale,
                       tol_yaw=task.tol_yaw * scale)

    def _episode_specs(self, options: dict) -> tuple[RobotSpec, LidarArray]:
        """This episode's RobotSpec and lidar array: the ``robot`` / ``lidar`` reset options (e.g. for
        domain randomisation) or the env's own. They must keep the fields the spaces and the mounts
        depend on (``_FIXED_ROBOT_FIELDS``, ``_FIXED_LIDAR_FIELDS``; in scan mode also n_beams)."""
        robot, spec = options.get("robot", self.robot), options.get("lidar", self.lidar_spec)
        fixed_lidar = _FIXED_LIDAR_FIELDS + (("n_beams",) if self.observation_mode == "scan" else ())
        for name, value, kind, keep in (("robot", robot, RobotSpec, _FIXED_ROBOT_FIELDS),
                                        ("lidar", spec, LidarSpec, fixed_lidar)):
            if not isinstance(value, kind):
                raise ValueError(f"reset option {name} must be a {kind.__name__}, got {value!r}")
            own = self.robot if name == "robot" else self.lidar_spec
            changed = [f for f in keep if getattr(value, f) != getattr(own, f)]
            if changed:
                raise ValueError(f"reset option {name} must keep the env's {', '.join(changed)} "
                                 f"({kind.__name__}: the spaces depend on them)")
        if spec == self.lidar_spec:  # the array depends on the robot's outline only, which is fixed
            return robot, self.lidar
        return robot, LidarArray(spec, robot)

    def _command_from(self, action) -> tuple[float, float]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be numeric with shape (2,), got {action!r}") from None
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        return float(a[0]) * self.robot.v_max, float(a[1]) * self.robot.omega_max

    def _is_stopped(self) -> bool:
        task = self.task
        if self._travelled < task.min_travel:
            return False
        v_cmd, w_cmd = self._command
        v, w = self.world.velocity
        return max(abs(v_cmd), abs(v)) < task.stop_speed and max(abs(w_cmd), abs(w)) < task.stop_omega

    def _phase(self, pose: Pose2D) -> str:
        if self._target is not self.stop_world:
            return "to_pin"
        front = compose(pose, Pose2D(self.robot.length / 2, 0.0, 0.0))
        return "entering" if front.x >= self.cart.mouth_x else "approach"

    # ------------------------------------------------------------- perception
    @property
    def scan(self) -> LidarScan:
        """This step's lidar scan, the latest one complete at the end of the step (taken over the
        recorded sub-step poses when the lidar rotates). Its noise comes from the episode's lidar
        stream advanced to 2^32 draws per step, so reading it (or not) has no effect on the rest of
        the simulation; the episode's mount calibration error comes from a jumped copy of it."""
        if self._scan is None:
            self._lidar_bits.state = self._lidar_start
            self._lidar_bits.advance(self._steps << 32)
            self._scan = self._episode_lidar.scan(self.world.track, self._starts, self._ends, self._lidar_rng,
                                                  self.world.crowd)
        return self._scan

    def _estimate_vector(self) -> np.ndarray:
        """The 'estimate' vector with no estimate (est_valid = 0) and this step's odometry."""
        vec = np.zeros(len(self.estimate_space.low), dtype=np.float32)
        vec[5:7] = self._odom
        return np.clip(vec, self.estimate_space.low, self.estimate_space.high)

    def _observation(self):
        if self.observation_mode == "estimate":
            return self._estimate_vector()
        if self.observation_mode == "scan":
            ranges = self.scan.ranges.reshape(-1)
            return np.where(np.isfinite(ranges), ranges, self.lidar_spec.range_max).astype(np.float32)
        return {"observation": self._estimate_vector(),
                "achieved_goal": _achieved_goal(relative(self.stop_world, self.world.pose)),
                "desired_goal": DESIRED_GOAL.copy()}

    # ----------------------------------------------------------------- reward
    def _distance_to_target(self, in_target: Pose2D) -> float:
        """d of the robot pose ``in_target`` (R in the current target frame, S or C)."""
        return math.hypot(in_target.x, in_target.y) + self.reward_spec.yaw_weight * abs(in_target.yaw)

    def _reward_terms(self, in_target: Pose2D, success: bool, collision: bool, failure: bool,
                      context: dict) -> dict:
        """This step's reward by term (RewardSpec: v0/v1, or v2 with ``reward_v2``)."""
        spec = self.reward_spec
        if self.observation_mode == "goal":  # goal mode always targets S, so in_target is R in S
            rule = goal_reward_v2 if self.reward_v2 else goal_reward
            reward = rule(_achieved_goal(in_target), DESIRED_GOAL, {"collision": collision, "reward_context": context},
                          self.episode_task, spec, self.dt)
            return {"goal": float(reward)}
        distance = self._distance_to_target(in_target)
        progress, self._distance = self._distance - distance, distance
        terms = {"progress": spec.progress_weight * progress, "time": -spec.time_penalty,
                 "success": spec.success_bonus * success, "collision": -spec.collision_penalty * collision,
                 "failure": -spec.failure_penalty * failure}
        if self.reward_v2:
            terms["failure"] = -spec.failure_penalty * (failure or context["timeout"])
            terms["smoothness"] = -spec.smoothness_penalty * context["action_change"]
            quality = float(accuracy(in_target.x, in_target.y, in_target.yaw, self.episode_task)) if success else 0.0
            terms["accuracy"] = spec.accuracy_bonus * quality
        return terms

    # ------------------------------------------------------------------- info
    def _info(self, pose: Pose2D, in_stop: Pose2D, terms: dict, success: bool, phase: str) -> dict:
        return {"time": self._steps * self.dt, "truth": in_stop,
                "truth_cart": inverse(pose),  # C is the world origin, so T_R_C = T_W_R^-1
                "errors": (in_stop.x, in_stop.y, in_stop.yaw), "stop_errors": self._stop_errors,
                "pin_errors": pose, "phase": phase, "is_success": success,  # world frame = C
                "collision": self.world.contacts > 0, "reward_terms": terms, "odometry": self._odom}

    # ----------------------------------------------------------------- render
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        image = self.render_frame()
        if self.render_mode == "rgb_array":
            return image
        import matplotlib.pyplot as plt

        if self._window is None:
            from matplotlib.backends import BackendFilter, backend_registry

            backend = plt.get_backend()
            if backend.lower() in backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE):
                gym.logger.warn(f"render_mode='human' draws in a matplotlib window, but matplotlib's backend is "
                                f"{backend!r}, which shows none (no display?): nothing will appear. Set MPLBACKEND "
                                "to an interactive backend (e.g. TkAgg, QtAgg) on a machine with a display, or use "
                                "render_mode='rgb_array' and save the frames.")
            plt.ion()
            self._window = plt.imshow(image)
            plt.axis("off")
        else:
            self._window.set_data(image)
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def render_frame(self) -> np.ndarray:
        """An RGB image of the scene, robot, lidar points and the estimated cart frame (``shown_estimate``)."""
        import cv2

        pose = self.world.pose
        estimate = None if self.shown_estimate is None else compose(pose, self.shown_estimate.pose)
        points_world = pose.transform_points(self.scan.points)
        trail = np.array([(p.x, p.y) for p in self._trail])
        crowd = self.world.crowd
        image = self._view.draw(self.scene.solids, robot_outline(pose, self.robot.outline), points_world,
                                estimate, self.stop_world, trail, (crowd.leg_centres(self.world.time)[0], crowd.radii))
        label = f"{self.scenario} step {self._steps}  R in S: {heading_label(relative(self.stop_world, pose))}"
        cv2.putText(image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
        return image

    def close(self):
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close("all")
            self._window = None


class CartDockGoalEnv(CartDockEnv):
    """CartDock-v0 with the goal-conditioned Dict observation and ``compute_reward`` for HER.

    A separate class because SB3 and Gymnasium-Robotics treat any env with ``compute_reward``
    as goal-conditioned.
    """

    _modes: tuple[str, ...] = ("goal",)

    def __init__(self, observation: str = "goal", **kwargs):
        super().__init__(observation=observation, **kwargs)

    def compute_reward(self, achieved_goal, desired_goal, info):
        rule = goal_reward_v2 if self.reward_v2 else goal_reward
        return rule(achieved_goal, desired_goal, info, self.episode_task, self.reward_spec, self.dt)


def make_env(observation: str = "estimate", localizer="oracle", latency: float = 0.0, deskew: bool = False,
             prior: bool = False, front_end: FrontEnd = driver_points, track: bool = False,
             **kwargs) -> LocalizationStage:
    """The entry point of CartDock-v0: the sensing env (the goal-conditioned class for
    observation="goal") in the localization stage of ``localizer`` (with its ``latency``, ``deskew``,
    ``prior``, ``front_end`` and ``track``, see `dock_env.localization_stage`); every other keyword goes
    to the env."""
    if observation not in OBSERVATION_MODES:
        raise ValueError(f"unknown observation {observation!r}; valid: {', '.join(OBSERVATION_MODES)}")
    task = kwargs.get("task")
    if observation == "goal" and task is not None and task.dock_to_pin:
        raise ValueError("TaskSpec.dock_to_pin is not supported with observation='goal' (its goal is S)")
    cls = CartDockGoalEnv if observation == "goal" else CartDockEnv
    return LocalizationStage(cls(observation=observation, **kwargs), localizer, latency=latency, deskew=deskew,
                             prior=prior, front_end=front_end, track=track)


def make_env_v1(**kwargs) -> LocalizationStage:
    """The entry point of CartDock-v1: CartDock-v0 whose estimate vector carries ``est_age``."""
    for name in ("estimate_age", "reward_v2"):
        if name in kwargs:
            raise ValueError(f"{name} is fixed by the env version (CartDock-v1), not an argument of it")
    return make_env(estimate_age=True, **kwargs)


def make_env_v2(**kwargs) -> LocalizationStage:
    """The entry point of CartDock-v2: CartDock-v1 with the v2 reward (`RewardSpec`)."""
    for name in ("estimate_age", "reward_v2"):
        if name in kwargs:
            raise ValueError(f"{name} is fixed by the env version (CartDock-v2), not an argument of it")
    return make_env(estimate_age=True, reward_v2=True, **kwargs)
