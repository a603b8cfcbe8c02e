"""Learned docking policies (stable-baselines3 PPO / SAC) behind the controllers' ``predict`` shape.

A saved policy (the model zip and its JSON config) is read and written by `controllers.policy_io`.
The policy does not read the env's observation directly; the same two adapters run in training
(`PolicyAdapterWrapper`) and in the controller (`LearnedController`), so both see one input:

Features (``observation="estimate"`` and ``"goal"``), computed by `EstimateFeatures` from the
env's 7-vector through the belief stage every controller shares (`controllers.belief.BeliefStage`:
raw, the latest estimate carried forward by odometry through dropouts; or EKF/UKF-filtered with
``filter=``), turned into the robot's pose in the stop frame S of the env it acts in:

| index | name           | unit       | meaning                                                 |
|-------|----------------|------------|---------------------------------------------------------|
| 0     | has_belief     | 0/1        | an estimate has been seen this episode                  |
| 1     | fresh          | 0/1        | the localizer returned an estimate this step            |
| 2     | x_s            | m          | robot x in S (negative before the stop point)           |
| 3     | y_s            | m          | robot y in S                                            |
| 4     | cos_yaw_s      |            | cos of the robot's yaw in S                             |
| 5     | sin_yaw_s      |            | sin of the robot's yaw in S                             |
| 6     | odom_v         | 1/v_max    | measured forward speed                                  |
| 7     | odom_omega     | 1/omega_max| measured yaw rate                                       |
| 8     | estimate_age   | s / 1 s    | time since the last estimate, capped at 1               |
| 9, 10 | last_action    |            | the command sent last step (the drive lags behind it)   |
| 11    | control_dt     | s / 0.1 s  | the bound env's control period (period policies only)   |

A policy trained across control periods (``cartdock train --randomize task.control_dt=LOW:HIGH``;
its JSON's ``features`` end with ``control_dt`` and its ``task`` records ``control_dt_range``) sees
the period as feature 11 and binds to any env whose period lies in that range
(`controllers.policy_io.check_trained_specs`); the others have features 0-10 and bind only at
the period they were trained at.

Safety rule (estimate and goal modes, in training and in the controller alike): before the first
estimate of an episode, and after more than 1 s without one, the command is zero whatever the
policy outputs, as the PID controller waits and stops when lost. (Trained with the oracle, which
always sees the cart, a policy has no sensible action for "no cart in view"; with GR at wide start
offsets it drove away instead of waiting for the first detection.)

For ``"scan"`` the features are the env's ranges unchanged. In goal mode the Dict keeps its goals;
at inference the achieved goal (the TRUE pose in S while training, as in Gymnasium-Robotics) is
replaced by the pose in S believed from the estimates, which is all a deployed robot knows.

Actions: the policy's output a in [-1, 1]^2 passes through a dead zone of width w per axis,

    a' = sign(a) max(|a| - w, 0) / (1 - w),

so "stop" (the env's success needs commanded |v| < 0.01 m/s, |omega| < 0.02 rad/s) is a set of
outputs of width 2w rather than a single point a Gaussian policy's mean would have to hit. The
default w = 0.3: with PPO's initial action noise (sigma = e^-1 = 0.37) a stop is then drawn on
both axes with probability ~0.3 per step near a zero mean; our runs with w = 0.1 and 0.2 learned
to approach the cart and then hover without ever stopping. Small commands stay available: the
map is continuous and onto [-1, 1] outside the dead zone.

Residual policies (``residual = (b_v, b_omega)`` in the policy JSON, `ResidualAction`): the command
is PID's (`controllers.pid` with the JSON's ``residual_base`` parameters, default PID's if it records
none, bound to the same env, with a belief stage of its own on the policy's filter) plus a bounded
learned correction,

    a = clip(a_pid + b * a', -1, 1),   b = (b_v, b_omega) in action units,

and exactly PID's command (zero) once PID has latched its stop, is lost or has no belief yet: the
stop decision and the lateral control are PID's, the policy learns the speed profile and trims.
With the dead zone, "no correction" is a set of outputs of width 2w, so a fresh policy starts
close to PID.
"""

from __future__ import annotations

import math
from typing import cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers import belief, policy_io
from controllers.base import BatchedController, EnvBinding
from controllers.pid import PIDDockingController, PIDParams
from dock_env.env import DESIRED_GOAL, CartDockEnv
from dock_env.validation import build

FEATURE_NAMES = ("has_belief", "fresh", "x_s", "y_s", "cos_yaw_s", "sin_yaw_s", "odom_v", "odom_omega",
                 "estimate_age", "last_v", "last_omega")
PERIOD_FEATURE = "control_dt"  # appended to FEATURE_NAMES by a policy trained across control periods
PERIOD_UNIT = 0.1  # s: the period feature is control_dt / PERIOD_UNIT (1 at CartDock's 10 Hz)
DEFAULT_DEADZONE = 0.3
AGE_CAP = 1.0  # s; also the belief stage's lost_after: a policy waits when lost
FEATURE_BOUND = 20.0


# ------------------------------------------------------------------------------------ adapters
def apply_deadzone(action, width: float) -> np.ndarray:
    """a' = sign(a) max(|a| - w, 0) / (1 - w) after clipping a to [-1, 1]; w = 0 is the identity."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if width <= 0:
        return a
    return np.sign(a) * np.maximum(np.abs(a) - width, 0.0) / (1.0 - width)


class EstimateFeatures:
    """The policy's features from the env's 'estimate' 7-vector, for one episode of one env.

    Stateful like the PID controller: a new instance (or ``reset()``) at every episode start, then
    ``update(obs)`` once per step; ``last_action`` is the command sent last (zeros first). With
    ``period``, the features end with the binding's control period (`PERIOD_FEATURE`).
    """

    def __init__(self, binding: EnvBinding, filter: str | None = None, period: bool = False, **filter_params):
        self.binding, self.filter_name, self._filter_params = binding, filter, filter_params
        self.period = bool(period)
        self.n_features = feature_count(self.period)
        self.reset()

    def reset(self) -> None:
        self.belief = belief.BeliefStage(self.filter_name, AGE_CAP, **self._filter_params)
        self.last_action = np.zeros(2)

    @property
    def must_wait(self) -> bool:
        """No belief yet this episode, or no estimate for more than AGE_CAP (the PID's "lost"): the
        adapters then command a stop whatever the policy says."""
        return self.belief.pose is None or self.belief.lost

    def update(self, obs) -> np.ndarray:
        """The features after this step's ``obs``: an 'estimate' vector of the env's observation space
        (the env's own, or one `controllers.base.checked_observation` passed)."""
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        env = self.binding
        v, omega = float(obs[5]), float(obs[6])
        self.belief.update(belief.measurement(obs), v, omega, env.dt, belief.measurement_age(obs))
        out = np.zeros(self.n_features, dtype=np.float32)
        if self.belief.pose is not None:
            x, y, yaw = belief.robot_in_stop(self.belief.pose, env.stop_distance)
            out[:6] = (1.0, self.belief.fresh, x, y, math.cos(yaw), math.sin(yaw))
        out[6:9] = (v / env.v_max, omega / env.omega_max, min(self.belief.age, AGE_CAP) / AGE_CAP)
        out[9:11] = np.clip(self.last_action.reshape(2), -1.0, 1.0)
        if self.period:
            out[11] = env.dt / PERIOD_UNIT
        return np.clip(out, -FEATURE_BOUND, FEATURE_BOUND)

    def believed_goal(self) -> np.ndarray:
        """(x, y, cos yaw, sin yaw) of the robot in S as believed; the desired goal (S itself) if none yet."""
        if self.belief.pose is None:  # the command is zero until the first estimate, whatever the policy sees
            return DESIRED_GOAL.copy()
        x, y, yaw = belief.robot_in_stop(self.belief.pose, self.binding.stop_distance)
        return np.array([x, y, math.cos(yaw), math.sin(yaw)], dtype=np.float32)


class ResidualAction:
    """a = clip(a_pid + b a', -1, 1), PID's own command where it holds (stop latched, lost, no belief).

    Holds one `PIDDockingController` with ``base`` (`PIDParams`, default PID's; a slot per batch
    row, as every controller) on the belief stage ``filter`` (None: raw), the one the policy's
    features come from, so the stop PID latches and the features agree on where the robot is;
    ``base(obs, episode_start)`` must see every observation once, in
    order, before ``combine``. A bound of 0 on one axis leaves that command to PID alone (b_omega =
    0: PID steers, the policy sets the speed)."""

    HOLD_PHASES = ("stop", "lost", "done")

    def __init__(self, bound, base: PIDParams | None = None, filter: str | None = None, **filter_params):
        bound = np.asarray(bound, dtype=np.float64).reshape(-1)
        if (bound.shape != (2,) or not np.all(np.isfinite(bound)) or np.any(bound < 0) or np.any(bound > 2)
                or not np.any(bound > 0)):
            raise ValueError(f"residual bound must be two numbers in [0, 2], not both 0 (b_v, b_omega), "
                             f"got {bound.tolist()}")
        self.bound = bound
        self.pid = PIDDockingController(params=base, filter=filter, **filter_params)
        self._base = np.zeros((0, 2))

    def bind(self, env) -> None:
        self.pid.bind(env)

    def base(self, obs, episode_start) -> np.ndarray:
        """PID's commands, shape (n, 2), for one raw observation (n = 1) or a batch, checked by PID's ``predict``."""
        actions, _ = self.pid.predict(obs, episode_start=episode_start)
        self._base = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        return self._base

    def combine(self, corrections: np.ndarray) -> np.ndarray:
        """PID's last commands plus ``corrections`` (dead-zoned policy outputs, (n, 2)) times the bound."""
        out = np.clip(self._base + self.bound * np.asarray(corrections).reshape(-1, 2), -1.0, 1.0)
        hold = [ep.phase in self.HOLD_PHASES or ep.belief.pose is None for ep in self.pid._slots]
        out[hold] = self._base[hold]
        return out


def feature_count(period: bool = False) -> int:
    """The number of estimate features, with or without the control period."""
    return len(FEATURE_NAMES) + int(period)


def feature_names(period: bool = False) -> list[str]:
    return [*FEATURE_NAMES, *([PERIOD_FEATURE] if period else [])]


def feature_space(period: bool = False) -> spaces.Box:
    return spaces.Box(-FEATURE_BOUND, FEATURE_BOUND, (feature_count(period),), np.float32)


class PolicyAdapterWrapper(gym.Wrapper):
    """The training side of the adapters: features in, dead-zoned actions out.

    ``observation`` is the wrapped env's mode ("estimate", "scan" or "goal"); ``filter`` the
    belief stage's filter (None: raw) the features are computed from; ``period``: the features
    end with the control period. The features and the residual's PID re-bind to the env at every
    reset whose control period changed (a training curriculum over several periods,
    `experiments.training.curriculum.CurriculumEnv`).
    """

    def __init__(self, env: gym.Env, deadzone: float = DEFAULT_DEADZONE, filter: str | None = None,
                 residual=None, residual_base: PIDParams | None = None, period: bool = False):
        super().__init__(env)
        self.mode = cast(CartDockEnv, env.unwrapped).observation_mode
        self.deadzone = float(deadzone)
        self._features = EstimateFeatures(EnvBinding.of(env), filter, period=period)
        if residual is not None and self.mode != "estimate":
            raise ValueError("a residual policy needs observation='estimate' (PID reads the estimate vector)")
        self.residual = None if residual is None else ResidualAction(residual, residual_base, filter)
        if self.residual is not None:
            self.residual.bind(env)
        if self.mode == "estimate":
            self.observation_space = feature_space(period)
        elif self.mode == "goal":
            goals = env.observation_space
            assert isinstance(goals, spaces.Dict)
            self.observation_space = spaces.Dict({"observation": feature_space(period),
                                                  "achieved_goal": goals["achieved_goal"],
                                                  "desired_goal": goals["desired_goal"]})

    def _adapt(self, obs, start: bool = False):
        if self.residual is not None:
            self.residual.base(obs, np.array([start]))
        if self.mode == "scan":
            return obs
        if self.mode == "goal":
            return {**obs, "observation": self._features.update(obs["observation"])}
        return self._features.update(obs)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        binding = EnvBinding.of(self.env)
        if binding != self._features.binding:  # another control period this episode
            self._features.binding = binding
            if self.residual is not None:
                self.residual.bind(self.env)
        self._features.reset()
        return self._adapt(obs, start=True), info

    def step(self, action):
        command = apply_deadzone(action, self.deadzone)
        if self.residual is not None:
            command = self.residual.combine(command)[0]
        if self.mode != "scan" and self._features.must_wait:
            command = np.zeros(2)
        obs, reward, terminated, truncated, info = self.env.step(command)
        self._features.last_action = command
        return self._adapt(obs), reward, terminated, truncated, info


# ---------------------------------------------------------------------------------- controller
class LearnedController(BatchedController):
    """A saved SB3 policy with the PID controller's ``predict`` contract (`controllers.base`).

    ``predict(obs, state=None, episode_start=None, deterministic=True)`` takes the env's raw
    observation, one (shape (7,) in 'estimate' mode, (8,) in CartDock-v1's) or a batch ((n, 7)),
    checked against the bound env's observation space (`controllers.base.checked_observation`); it
    keeps one feature state per batch slot. Actions are float32, finite, in [-1, 1]. ``filter`` picks the belief
    stage the features are computed from (None: the one the policy was trained on, its JSON's
    ``belief``, raw if it records none; ``"raw"`` (`controllers.belief.RAW`): raw, whatever it was
    trained on). A residual policy (JSON ``residual``) adds its correction
    to PID's command (`ResidualAction`), PID on the same belief stage as the features.

    Bound to an env (``bind(env)``), its features are relative to that env's stop frame S, so a
    policy follows a changed ``TaskSpec.stop_distance``; a control period outside those it was
    trained at (its JSON's ``task.control_dt_range``, or its one ``task.control_dt``) or drive
    limits other than those it was trained with raise ValueError naming the field.
    """

    def __init__(self, algo: str = "ppo", path=None, device: str = "cpu", filter: str | None = None,
                 **filter_params):
        super().__init__()
        zip_path = policy_io.resolve_policy_path(algo, path)
        self.config = policy_io.read_config(zip_path, algo)
        # None: the belief it was trained on (raw if none recorded); belief.RAW forces raw on any policy
        filter = None if filter == belief.RAW else filter or self.config.get("belief")
        self.algo, self.path, self.filter_name, self._filter_params = algo, zip_path, filter, filter_params
        residual, base = self.config.get("residual"), self.config.get("residual_base")
        self.residual = ResidualAction(residual, build(PIDParams, base, "PIDParams (residual_base)") if base
                                       else None, filter, **filter_params) if residual else None
        belief.BeliefStage(filter, AGE_CAP, **filter_params)  # validate the filter now
        self.observation_mode = self.config.get("observation", "estimate")
        self.period = PERIOD_FEATURE in (self.config.get("features") or ())
        self.deadzone = float(self.config.get("deadzone", DEFAULT_DEADZONE))
        self.model = policy_io.load_model(algo, zip_path, device)
        self.normalizer = None
        if self.config.get("normalize", False):
            self.normalizer = policy_io.load_normalizer(self.config, zip_path)
        if self.observation_mode == "scan":
            self.observation_fields = ()

    def __repr__(self) -> str:
        return f"LearnedController(algo={self.algo!r}, path={str(self.path)!r}, filter={self.filter_name!r})"

    def _check_binding(self, binding: EnvBinding) -> None:
        policy_io.check_trained_specs(self.config, self.path, binding)

    def bind(self, env) -> BatchedController:
        super().bind(env)
        if self.residual is not None:
            self.residual.bind(env)
        return self

    def _observation_space(self, env) -> spaces.Space:
        """The env's ranges vector (its ``observation="scan"`` space) for a scan policy, else its 'estimate' vector."""
        return env.unwrapped.observation_space if self.observation_mode == "scan" else super()._observation_space(env)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.residual is not None:  # PID sees the observation first (its slots follow episode_start)
            self.bound  # noqa: B018 (raises if unbound)
            self.residual.base(observation, episode_start)
        return super().predict(observation, state, episode_start, deterministic)

    def _new_slot(self) -> EstimateFeatures:
        return EstimateFeatures(self.bound, self.filter_name, period=self.period, **self._filter_params)

    def _act(self, slots: list, batch: np.ndarray, deterministic: bool) -> np.ndarray:
        raw, _ = self.model.predict(self._policy_input(slots, batch), deterministic=deterministic)
        raw = np.nan_to_num(np.asarray(raw, dtype=np.float64).reshape(len(batch), 2), nan=0.0, posinf=1.0,
                            neginf=-1.0)
        actions = apply_deadzone(raw, self.deadzone)
        if self.residual is not None:
            actions = self.residual.combine(actions)
        if self.observation_mode != "scan":
            actions[[slot.must_wait for slot in slots]] = 0.0
        for slot, action in zip(slots, actions, strict=True):
            slot.last_action = action.copy()
        return actions

    def _policy_input(self, slots: list, batch: np.ndarray):
        x: np.ndarray | dict[str, np.ndarray]
        if self.observation_mode == "scan":
            x = batch.astype(np.float32)
        else:
            x = np.stack([slot.update(row) for slot, row in zip(slots, batch, strict=True)])
            if self.observation_mode == "goal":
                goals = np.stack([slot.believed_goal() for slot in slots])
                x = {"observation": x, "achieved_goal": goals, "desired_goal": np.tile(DESIRED_GOAL, (len(batch), 1))}
        if self.normalizer is not None:
            x = self.normalizer(x)
        return x


def load_learned(algo: str, path=None, **kwargs) -> LearnedController:
    """``controllers.make("ppo" | "sac", path=None, device="cpu", filter=None, **filter_params)``."""
    return LearnedController(algo, path, **kwargs)
