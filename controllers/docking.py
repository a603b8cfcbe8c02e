"""Docking as a docking server runs it, around any controller: detect, approach, verify, retry, undock.

`DockingBehaviour` wraps a controller with SB3's ``predict`` shape (PID, graceful, a learned policy,
a user's) unchanged and runs the state machine of Nav2's docking server
(``nav2_docking/opennav_docking/src/docking_server.cpp``: ``dockRobot``, ``doInitialPerception``,
``approachDock``, ``resetApproach``, ``undockRobot``), one call of ``predict`` per control step:

    detect ──estimate──> approach ──stopped──> verify ──within──> done ──undock()──> undock ──> undocked
      │ timeout              │ timeout            │ outside / lost
      v                      v                    v
    failed             (attempt fails)  ──retries left──> back_out ──at staging──> detect
                                         └─none left──> failed

- **detect**: zero command until the localizer delivers an estimate (``est_valid``); none within
  ``initial_perception_timeout`` s: failed, ``dock_not_detected``. The first attempt starts at the
  hand-over pose (the env's start pose, where navigation leaves the robot); a retry at the staging pose.
- **approach**: the wrapped controller drives, its episode started afresh (``episode_start``) for each
  attempt. The approach ends when the robot has stopped: after ``TaskSpec.min_travel`` m of odometry,
  the controller's command and the measured odometry both below ``TaskSpec.stop_speed`` and
  ``stop_omega`` (the env's own stop rule, on what the robot knows: command and odometry, not the
  true velocity). Still moving after ``dock_approach_timeout`` s: the attempt fails, ``approach_timeout``.
- **verify**: the pose of R in S from the behaviour's belief of C in R at the stop (the localizer's
  latest estimate, carried by odometry through dropouts: `controllers.belief.BeliefStage`, raw), which
  must be within ``verify_scale`` times the env's tolerance box (|x| <= tol_x, |y| <= tol_y,
  |yaw| <= tol_yaw). No estimate for more than ``external_detection_timeout`` s: ``detection_lost``;
  outside the box: ``out_of_tolerance``. The truth is not read here: it is what the trial is scored
  on (`run_docking`).
- **back_out** (a retry, at most ``max_retries``): reverse along the dock axis to the staging pose P =
  S (+) (staging_x_offset, 0, staging_yaw_offset), then detect and approach again. Not there within
  ``dock_approach_timeout`` s: failed, ``back_out_timeout``.
- **undock** (``undock()`` once docked): the same reverse to the staging pose; ``undocked`` within the
  undock tolerances, ``undock_timeout`` after ``dock_approach_timeout`` s.

The reverse law (CartDock's; Nav2 reverses with its graceful law): with the robot at (x, y, yaw) in P
(x along the dock axis, positive toward the cart),

    v     = -clip(back_out_gain x, +-back_out_speed)
    yaw*  = sign(x) atan(lateral_gain y)        (reversing with yaw = yaw*: dy/dt = v sin(yaw*) pulls y to 0)
    omega = clip(heading_gain wrap(yaw* - yaw), +-back_out_turn_rate)

and P is reached when |x| <= undock_linear_tolerance and |yaw| <= undock_angular_tolerance (the
lateral offset is what the steering leaves after the reverse; the next approach corrects it).

Parameters (`DockingParams`) and Nav2's names and defaults:

| field | default | Nav2 |
|---|---|---|
| staging_x_offset | -0.7 m | SimpleChargingDock ``staging_x_offset`` (-0.7): the staging pose along the dock's x |
| staging_yaw_offset | 0.0 rad | ``staging_yaw_offset`` (0.0) |
| initial_perception_timeout | 5.0 s | ``initial_perception_timeout`` (5.0) |
| dock_approach_timeout | 30.0 s | ``dock_approach_timeout`` (30.0); Nav2 bounds the reset to staging by it too |
| max_retries | 3 | ``max_retries`` (3) |
| undock_linear_tolerance | 0.05 m | ``undock_linear_tolerance`` (0.05) |
| undock_angular_tolerance | 0.05 rad | ``undock_angular_tolerance`` (0.05) |
| external_detection_timeout | 1.0 s | ``external_detection_timeout`` (1.0): older detections do not count |
| verify_scale | 1.0 | ``docking_threshold`` (0.05 m): here the env's tolerance box times this |
| back_out_speed, back_out_turn_rate | 0.15 m/s, 0.5 rad/s | none: the reverse law above |
| back_out_gain, lateral_gain, heading_gain | 1.0 /s, 2.0 rad/m, 2.0 /s | none: the reverse law above |

Nav2's dock pose is S, its staging pose P; Nav2 detects the dock once at the staging pose and then
refines it; here the localization stage delivers an estimate every scan. Time is sim time: the
behaviour's clock advances by the bound env's control period per ``predict`` call; a measured
wall-clock time never enters it.

The env scores one approach: its episode terminates at the robot's first stop. `run_docking` keeps
stepping the same world past that, as a docking server goes on after a failed approach; it reads
the collision, the area and the truth from ``info`` and ignores ``terminated`` / ``truncated``, which
score a single approach (and the env's 40 s time limit). The behaviour's own timeouts bound the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers import belief
from controllers.base import ESTIMATE_FIELDS, EnvBinding, checked_observation
from controllers.evaluation import TrialRecorder, TrialResult
from dock_env.geometry import Pose2D, relative, wrap_angle
from dock_env.localization_stage import localization_stage
from dock_env.validation import bounded, build, validate

DETECT, APPROACH, BACK_OUT, DONE, UNDOCK, UNDOCKED, FAILED = (
    "detect", "approach", "back_out", "done", "undock", "undocked", "failed")
#: why an attempt or a run failed, one line each (`run_docking` adds the last three, from the truth)
REASONS = {
    "dock_not_detected": "no estimate within initial_perception_timeout (at the start or after backing out)",
    "approach_timeout": "the approach did not stop within dock_approach_timeout",
    "detection_lost": "at the stop, no estimate for more than external_detection_timeout",
    "out_of_tolerance": "at the stop, the localizer put the robot outside the tolerance box",
    "back_out_timeout": "the reverse to the staging pose did not arrive within dock_approach_timeout",
    "undock_timeout": "the undock did not reach the staging pose within dock_approach_timeout",
    "collision": "the robot touched a solid or a person",
    "left_area": "the robot left the env's area around S",
    "false_accept": "verified from the localizer, but the true stop lies outside the tolerance box",
}


@dataclass(frozen=True)
class DockingParams:
    """The behaviour's parameters: Nav2's docking server names and defaults where it has them
    (module docstring, table), CartDock's reverse law for the rest."""

    staging_x_offset: float = bounded(-0.7, lt=0)  # m: the staging pose P lies this far along S's x (before S)
    staging_yaw_offset: float = bounded(0.0, ge=-math.pi, le=math.pi)  # rad: P's heading relative to S
    initial_perception_timeout: float = bounded(5.0, gt=0)  # s to wait for the first estimate
    dock_approach_timeout: float = bounded(30.0, gt=0)  # s for one approach, one back-out or the undock
    max_retries: int = bounded(3, ge=0)  # attempts after the first
    undock_linear_tolerance: float = bounded(0.05, gt=0)  # m along the axis: at P
    undock_angular_tolerance: float = bounded(0.05, gt=0)  # rad: at P's heading
    external_detection_timeout: float = bounded(1.0, gt=0)  # s: an older estimate does not verify
    verify_scale: float = bounded(1.0, gt=0)  # the verified box: the env's tolerances times this
    back_out_speed: float = bounded(0.15, gt=0)  # m/s, top reverse speed
    back_out_turn_rate: float = bounded(0.5, gt=0)  # rad/s, top turn rate while reversing
    back_out_gain: float = bounded(1.0, gt=0)  # 1/s: reverse speed per m left to P
    lateral_gain: float = bounded(2.0, ge=0)  # rad/m: heading set-point per m of lateral offset
    heading_gain: float = bounded(2.0, gt=0)  # 1/s: turn rate per rad of heading error

    def __post_init__(self) -> None:
        validate(self)


def make_params(text: str = "") -> DockingParams:
    """`DockingParams` from ``KEY=VALUE;...`` text (e.g. ``"max_retries=0"``; "" for the defaults);
    ValueError naming an unknown key or a bad value."""
    values: dict[str, object] = {}
    for item in (part for part in text.split(";") if part.strip()):
        key, sep, value = (s.strip() for s in item.partition("="))
        if not sep:
            raise ValueError(f"docking parameter {item!r} is not KEY=VALUE")
        values[key] = _number(key, value)
    return build(DockingParams, values, owner="DockingParams")


def _number(key: str, text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"DockingParams.{key} must be a number, got {text!r}") from None


def reverse_command(robot_in_staging: tuple[float, float, float], p: DockingParams) -> tuple[float, float]:
    """(v m/s, omega rad/s) of the reverse law (module docstring) for the robot at (x, y, yaw) in P."""
    x, y, yaw = robot_in_staging
    v = -min(max(p.back_out_gain * x, -p.back_out_speed), p.back_out_speed)
    target = float(np.sign(x)) * math.atan(p.lateral_gain * y)
    omega = min(max(p.heading_gain * wrap_angle(target - yaw), -p.back_out_turn_rate), p.back_out_turn_rate)
    return v, omega


@dataclass(frozen=True)
class Attempt:
    """One approach: its start (the detection) and end in sim time s, the pose of R in S the
    behaviour believed at its end (NaN without a belief) and why it failed ("" if verified)."""

    start_s: float
    end_s: float
    estimated: tuple[float, float, float]
    reason: str


class DockingBehaviour:
    """The docking state machine around ``controller`` (module docstring), with SB3's ``predict``
    shape for one env: ``predict(obs) -> (action, None)``, one call per control step.

    ``bind(env)`` binds the wrapped controller too and reads the env's control period, drive limits,
    stop distance, tolerances and stop rule (`EnvBinding`, ``env.unwrapped.task``); ``episode_start``
    or ``reset()`` starts a new docking at DETECT. After DONE, ``undock()`` reverses to the staging
    pose. ``state``, ``attempts``, ``failure_reason`` and ``time`` (sim s) tell where it is.
    """

    def __init__(self, controller, params: DockingParams | None = None):
        if hasattr(controller, "wrap_env"):
            raise ValueError(f"{type(controller).__name__} observes the env through a wrapper of its own (a scan "
                             "policy): the docking behaviour reads the 'estimate' observation")
        self.controller = controller
        self.params = params or DockingParams()
        self.binding: EnvBinding | None = None
        self.reset()

    def bind(self, env) -> DockingBehaviour:
        if hasattr(self.controller, "bind"):
            self.controller.bind(env)
        self.binding, self.task = EnvBinding.of(env), env.unwrapped.task
        self.observation_space = env.unwrapped.estimate_space
        self.reset()
        return self

    def reset(self) -> None:
        self.state, self.failure_reason = DETECT, ""
        self.attempts: list[Attempt] = []
        self._step = 0  # predict calls (control steps) so far
        self._since = 0  # the step the current state began on
        self._travel = 0.0  # m of odometry since the approach began
        self._first_step = True
        self._belief = belief.BeliefStage(None, self.params.external_detection_timeout)

    @property
    def belief(self) -> Pose2D | None:
        """The behaviour's own belief of C in R (raw estimates carried by odometry), None before any."""
        return None if self._belief.pose is None else Pose2D(*self._belief.pose)

    @property
    def finished(self) -> bool:
        return self.state in (DONE, UNDOCKED, FAILED)

    def undock(self) -> None:
        if self.state != DONE:
            raise ValueError(f"undock() needs a docked robot (state {DONE!r}), the state is {self.state!r}")
        self._enter(UNDOCK)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.binding is None:
            raise ValueError("DockingBehaviour is not bound to an env: call behaviour.bind(env) first "
                             "(controllers.docking.run_docking does)")
        batch, single = checked_observation(observation, self.observation_space, fields=ESTIMATE_FIELDS)
        if not single:
            raise ValueError(f"DockingBehaviour drives one env: got a batch of {len(batch)} observations")
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        obs = batch[0]
        self._belief.update(belief.measurement(obs), obs[5], obs[6], self.binding.dt, belief.measurement_age(obs))
        self._travel += abs(float(obs[5])) * self.binding.dt
        v, omega = self._command(obs)
        self._step += 1
        action = np.array([v / self.binding.v_max, omega / self.binding.omega_max])
        return np.clip(action, -1.0, 1.0).astype(np.float32), state

    @property
    def time(self) -> float:
        """Sim s of the observation the next ``predict`` call is given (0 at the first)."""
        return self._step * self.binding.dt if self.binding is not None else 0.0

    # ------------------------------------------------------------------ states
    def _enter(self, state: str) -> None:
        self.state, self._since = state, self._step

    def _elapsed(self) -> float:
        """Sim s since the current state began (whole control steps)."""
        assert self.binding is not None
        return (self._step - self._since) * self.binding.dt

    def _fail(self, reason: str) -> tuple[float, float]:
        assert reason in REASONS, reason
        self.failure_reason = reason
        self._enter(FAILED)
        return 0.0, 0.0

    def _command(self, obs: np.ndarray) -> tuple[float, float]:
        """This step's (v, omega) in m/s and rad/s; a state entered on this step (detect once at the
        staging pose, approach once detected) acts on it at once."""
        p = self.params
        if self.state in (BACK_OUT, UNDOCK):
            v, omega = self._reverse()
            if self.state != DETECT:
                return v, omega
        if self.state == DETECT:
            if self._belief.fresh:
                self._enter(APPROACH)
                self._travel, self._first_step = 0.0, True
            elif self._elapsed() >= p.initial_perception_timeout:
                return self._fail("dock_not_detected")
            else:
                return 0.0, 0.0
        if self.state == APPROACH:
            return self._approach(obs)
        return 0.0, 0.0

    def _approach(self, obs: np.ndarray) -> tuple[float, float]:
        p, env, task = self.params, self.binding, self.task
        assert env is not None
        action, _ = self.controller.predict(obs, state=None, episode_start=np.array([self._first_step]),
                                            deterministic=True)
        self._first_step = False
        a = np.asarray(action, dtype=float).reshape(2).clip(-1.0, 1.0)
        v, omega = float(a[0]) * env.v_max, float(a[1]) * env.omega_max
        stopped = (self._travel >= task.min_travel and max(abs(v), abs(obs[5])) < task.stop_speed
                   and max(abs(omega), abs(obs[6])) < task.stop_omega)
        if stopped:
            self._end_attempt(self._verify())
            return 0.0, 0.0
        if self._elapsed() >= p.dock_approach_timeout:
            self._end_attempt("approach_timeout")
            return 0.0, 0.0
        return v, omega

    def _robot_in_stop(self) -> tuple[float, float, float] | None:
        assert self.binding is not None
        if self._belief.pose is None:
            return None
        return belief.robot_in_stop(self._belief.pose, self.binding.stop_distance)

    def _verify(self) -> str:
        """"" if the belief at the stop puts R in S inside the scaled tolerance box, else why not."""
        pose = self._robot_in_stop()
        if pose is None or self._belief.lost:
            return "detection_lost"
        x, y, yaw = pose
        s, task = self.params.verify_scale, self.task
        within = abs(x) <= s * task.tol_x and abs(y) <= s * task.tol_y and abs(yaw) <= s * task.tol_yaw
        return "" if within else "out_of_tolerance"

    def _end_attempt(self, reason: str) -> None:
        assert self.binding is not None and (not reason or reason in REASONS), reason
        start = self._since * self.binding.dt
        pose = self._robot_in_stop()
        self.attempts.append(Attempt(start, self.time, pose if pose is not None else (math.nan,) * 3, reason))
        if not reason:
            self._enter(DONE)
        elif len(self.attempts) <= self.params.max_retries:
            self._enter(BACK_OUT)
        else:
            self._fail(reason)

    def _reverse(self) -> tuple[float, float]:
        p = self.params
        undocking = self.state == UNDOCK
        if self._elapsed() >= p.dock_approach_timeout:
            return self._fail("undock_timeout" if undocking else "back_out_timeout")
        pose = self._robot_in_stop()
        assert pose is not None  # an approach (and so a back-out or an undock) begins on an estimate
        staging = Pose2D(p.staging_x_offset, 0.0, p.staging_yaw_offset)
        in_staging = relative(staging, Pose2D(*pose))
        if abs(in_staging.x) <= p.undock_linear_tolerance and abs(in_staging.yaw) <= p.undock_angular_tolerance:
            self._enter(UNDOCKED if undocking else DETECT)
            return 0.0, 0.0
        return reverse_command((in_staging.x, in_staging.y, in_staging.yaw), p)


@dataclass(frozen=True, eq=False)
class DockingResult:
    """A docking run: ``trial`` is the whole run as one trial (its ``success``: verified, and the
    true stop within the env's tolerance, no collision; ``stop_errors``: the true R in S at the last
    attempt's stop; ``final_phase``: the behaviour's last state); ``attempts`` with ``true_stops``
    (true R in S at each attempt's end); ``first_success``: the first attempt's true stop within
    tolerance without a collision by then (the single-approach score); ``failure_reason`` ("" on
    success, else a `REASONS` key); ``time_s``: sim s from the start to done or failed;
    ``undocked``: the undock reached the staging pose (None when not asked for)."""

    trial: TrialResult
    attempts: tuple[Attempt, ...]
    true_stops: tuple[tuple[float, float, float], ...]
    first_success: bool
    failure_reason: str
    time_s: float
    undocked: bool | None = None
    staging_errors: tuple[float, float, float] = field(default=(math.nan,) * 3)

    @property
    def success(self) -> bool:
        return self.trial.success


def run_docking(env, behaviour: DockingBehaviour, seed: int, start_offset=None,
                start_distance: float | None = None, undock: bool = False) -> DockingResult:
    """Reset ``env`` (as `controllers.run_trial` does) and run ``behaviour`` until it is done or failed,
    or the robot collides or leaves the area; with ``undock``, after a dock, reverse to the staging
    pose too (``staging_errors``: the true robot pose in P at the end). ``env`` is stepped past its
    first stop (module docstring)."""
    stage = localization_stage(env)
    behaviour.bind(env)
    given = {"start_offset": start_offset, "start_distance": start_distance}
    obs, info = env.reset(seed=seed, options={k: v for k, v in given.items() if v is not None} or None)
    recorder = TrialRecorder(stage, env.unwrapped.dt)
    recorder.record(info)
    task, p = env.unwrapped.episode_task, behaviour.params
    true_stops: list[tuple[float, float, float]] = []
    reason, docked_at = "", None
    while not behaviour.finished:
        attempts = len(behaviour.attempts)
        action, _ = behaviour.predict(obs)
        if len(behaviour.attempts) > attempts:  # the attempt ended on this observation: its truth
            truth = info["truth"]
            true_stops.append((truth.x, truth.y, truth.yaw))
        if behaviour.state == DONE:
            docked_at = len(recorder.actions)
            if not undock:
                break
            behaviour.undock()
        recorder.act(behaviour, action)
        obs, _, _, _, info = env.step(action)
        recorder.record(info)
        if info["collision"] or info["reward_context"]["left_area"]:
            reason = "collision" if info["collision"] else "left_area"
            break
    within = [bool(task.within_tolerance(*t)) for t in true_stops]
    collided = bool(info["collision"])
    if not reason and behaviour.state == FAILED and docked_at is None:
        reason = behaviour.failure_reason
    if not reason and not within[-1]:
        reason = "false_accept"
    success = not reason and docked_at is not None
    last = true_stops[-1] if true_stops else (math.nan,) * 3
    end = docked_at if docked_at is not None else len(recorder.actions)
    trial = recorder.result(info, success=success, collided=collided, terminated=True,
                            final_phase=behaviour.state, stop_errors=last)
    staging = undocked = None
    if undock and docked_at is not None:
        pose = info["truth"]
        in_p = relative(Pose2D(p.staging_x_offset, 0.0, p.staging_yaw_offset), pose)
        staging, undocked = (in_p.x, in_p.y, in_p.yaw), behaviour.state == UNDOCKED
    first = bool(within[0]) if within else False
    return DockingResult(trial, tuple(behaviour.attempts), tuple(true_stops), first, reason,
                         end * env.unwrapped.dt, undocked, staging or (math.nan,) * 3)
