"""Learned docking policies (stable-baselines3 PPO / SAC) behind the controllers' ``predict`` shape.

A saved policy is three files sharing one stem (``controllers/policies/ppo_cartdock.*`` is the
one shipped with the package):

| file                      | what                                                              |
|---------------------------|-------------------------------------------------------------------|
| ``STEM.zip``              | the SB3 model (``PPO.save`` / ``SAC.save``)                       |
| ``STEM.json``             | the policy config: algo, observation mode, feature and action    |
|                           | adapters, observation normalisation statistics (VecNormalize's),  |
|                           | the training env config and the command that trained it           |
| ``STEM.vecnormalize.pkl`` | SB3's VecNormalize pickle, to resume training (not needed to act) |

The policy does not read the env's observation directly; the same two adapters run in training
(`PolicyAdapterWrapper`) and in the controller (`LearnedController`), so both see one input:

Features (``observation="estimate"`` and ``"goal"``), computed by `EstimateFeatures` from the
env's 7-vector. The latest cart estimate is held, carried forward by odometry through dropouts
exactly like the PID controller's belief (`controllers.pid.carry_forward`), and turned into the
robot's pose in the stop frame S:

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
"""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers import belief
from dock_env.geometry import Pose2D
from dock_env.specs import RobotSpec, TaskSpec

ALGOS = ("ppo", "sac")
POLICY_DIR = Path(__file__).resolve().parent / "policies"
SHIPPED = {"ppo": POLICY_DIR / "ppo_cartdock.zip", "sac": POLICY_DIR / "sac_cartdock.zip"}
FEATURE_NAMES = ("has_belief", "fresh", "x_s", "y_s", "cos_yaw_s", "sin_yaw_s", "odom_v", "odom_omega",
                 "estimate_age", "last_v", "last_omega")
FEATURES_VERSION = 1
DEFAULT_DEADZONE = 0.3
AGE_CAP = 1.0  # s


# ------------------------------------------------------------------------------------ adapters
def apply_deadzone(action, width: float) -> np.ndarray:
    """a' = sign(a) max(|a| - w, 0) / (1 - w) after clipping a to [-1, 1]; w = 0 is the identity."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if width <= 0:
        return a
    return np.sign(a) * np.maximum(np.abs(a) - width, 0.0) / (1.0 - width)


class EstimateFeatures:
    """The policy's features from the env's 'estimate' 7-vector, for one episode at a time.

    Stateful like the PID controller: call ``reset()`` at every episode start, then ``update(obs,
    last_action)`` once per step with the observation and the action that led to it (zeros first).
    """

    n_features = len(FEATURE_NAMES)

    def __init__(self, stop_distance: float = TaskSpec().stop_distance, dt: float = TaskSpec().control_dt,
                 v_max: float = RobotSpec().v_max, omega_max: float = RobotSpec().omega_max):
        self.stop_distance, self.dt, self.v_max, self.omega_max = stop_distance, dt, v_max, omega_max
        self.reset()

    def reset(self) -> None:
        self._belief: tuple[float, float, float] | None = None
        self.age = AGE_CAP
        self._misses = 0

    @property
    def must_wait(self) -> bool:
        """No estimate yet this episode, or none for more than AGE_CAP (the PID's "lost"): the
        adapters then command a stop whatever the policy says."""
        return self._belief is None or self._misses * self.dt > AGE_CAP + 1e-9

    def update(self, obs, last_action=(0.0, 0.0)) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.shape != (7,):
            raise ValueError(f"observation must have shape (7,) (the 'estimate' layout), got {obs.shape}")
        v, omega = (float(obs[5]), float(obs[6])) if np.all(np.isfinite(obs[5:7])) else (0.0, 0.0)
        measurement = belief.measurement(obs)
        if measurement is not None:
            self._belief, self.age, self._misses = measurement, 0.0, 0
        else:
            self._misses += 1
            self.age = min(self._misses * self.dt, AGE_CAP)
            if self._belief is not None:
                self._belief = belief.carry_forward(self._belief, v, omega, self.dt)
        out = np.zeros(self.n_features, dtype=np.float32)
        if self._belief is not None:
            x, y, yaw = belief.robot_in_stop(self._belief, self.stop_distance)
            out[:6] = (1.0, measurement is not None, x, y, math.cos(yaw), math.sin(yaw))
        out[6:9] = (v / self.v_max, omega / self.omega_max, self.age / AGE_CAP)
        out[9:] = np.clip(np.asarray(last_action, dtype=np.float64).reshape(2), -1.0, 1.0)
        return np.clip(out, -20.0, 20.0)

    @property
    def belief(self) -> Pose2D | None:
        """The held pose of C in R."""
        return None if self._belief is None else Pose2D(*self._belief)

    def believed_goal(self) -> np.ndarray:
        """(x, y, cos yaw, sin yaw) of the robot in S as believed; the nominal start if none yet."""
        if self._belief is None:
            return np.array([-1.26, 0.0, 1.0, 0.0], dtype=np.float32)
        x, y, yaw = belief.robot_in_stop(self._belief, self.stop_distance)
        return np.array([x, y, math.cos(yaw), math.sin(yaw)], dtype=np.float32)


def feature_space() -> spaces.Box:
    return spaces.Box(-20.0, 20.0, (EstimateFeatures.n_features,), np.float32)


class PolicyAdapterWrapper(gym.Wrapper):
    """The training side of the adapters: features in, dead-zoned actions out.

    ``observation`` is the wrapped env's mode ("estimate", "scan" or "goal").
    """

    def __init__(self, env: gym.Env, deadzone: float = DEFAULT_DEADZONE):
        super().__init__(env)
        base = env.unwrapped
        self.mode = base.observation_mode
        self.deadzone = float(deadzone)
        self._features = EstimateFeatures(base.task.stop_distance, base.dt, base.robot.v_max, base.robot.omega_max)
        self._last = np.zeros(2)
        if self.mode == "estimate":
            self.observation_space = feature_space()
        elif self.mode == "goal":
            goals = env.observation_space
            self.observation_space = spaces.Dict({"observation": feature_space(),
                                                  "achieved_goal": goals["achieved_goal"],
                                                  "desired_goal": goals["desired_goal"]})

    def _adapt(self, obs):
        if self.mode == "scan":
            return obs
        if self.mode == "goal":
            return {**obs, "observation": self._features.update(obs["observation"], self._last)}
        return self._features.update(obs, self._last)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._features.reset()
        self._last = np.zeros(2)
        return self._adapt(obs), info

    def step(self, action):
        command = apply_deadzone(action, self.deadzone)
        if self.mode != "scan" and self._features.must_wait:
            command = np.zeros(2)
        obs, reward, terminated, truncated, info = self.env.step(command)
        self._last = command
        return self._adapt(obs), reward, terminated, truncated, info


# ---------------------------------------------------------------------------------- controller
def resolve_policy_path(algo: str, path=None) -> Path:
    """The model zip of ``algo``: ``path`` (with or without '.zip') or the shipped one."""
    if algo not in ALGOS:
        raise ValueError(f"unknown learned algo {algo!r}; valid: {', '.join(ALGOS)}")
    if path is None:
        zip_path = SHIPPED[algo]
        if not zip_path.is_file():
            raise FileNotFoundError(f"no shipped {algo} policy at {zip_path}; train one with `cartdock train "
                                    f"--algo {algo} --export {zip_path.with_suffix('')}` or pass path=...")
        return zip_path
    zip_path = Path(path)
    if zip_path.suffix != ".zip":
        zip_path = zip_path.with_name(zip_path.name + ".zip")
    if not zip_path.is_file():
        raise FileNotFoundError(f"policy model file not found: {zip_path}")
    return zip_path


def config_path(zip_path: Path) -> Path:
    return zip_path.with_suffix(".json")


def vecnormalize_path(zip_path: Path) -> Path:
    return zip_path.with_suffix(".vecnormalize.pkl")


def _zero(_progress_remaining: float) -> float:
    return 0.0


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


class LearnedController:
    """A saved SB3 policy with the PID controller's ``predict`` contract.

    ``predict(obs, state=None, episode_start=None, deterministic=True)`` takes the env's raw
    observation, one (shape (7,) in 'estimate' mode) or a batch ((n, 7)); it keeps one feature
    state per batch slot, cleared by ``reset()`` or ``episode_start``. Actions are float32,
    finite, in [-1, 1]. ``belief`` is the held estimate of C in R (first slot), for run_trial.
    """

    def __init__(self, algo: str = "ppo", path=None, torch_threads: int | None = 1, device: str = "cpu"):
        zip_path = resolve_policy_path(algo, path)
        cfg_file = config_path(zip_path)
        if not cfg_file.is_file():
            raise FileNotFoundError(f"policy config not found: {cfg_file} (it must sit beside {zip_path.name})")
        self.config = json.loads(cfg_file.read_text())
        trained = self.config.get("algo")
        if trained != algo:
            raise ValueError(f"{zip_path} holds a {trained!r} policy, not {algo!r}")
        if self.config.get("features_version", FEATURES_VERSION) != FEATURES_VERSION:
            raise ValueError(f"{cfg_file}: features_version {self.config.get('features_version')} is not "
                             f"{FEATURES_VERSION}; retrain the policy")
        if torch_threads is not None:
            import torch

            torch.set_num_threads(int(torch_threads))
        self.algo, self.path = algo, zip_path
        self.observation_mode = self.config.get("observation", "estimate")
        self.deadzone = float(self.config.get("deadzone", DEFAULT_DEADZONE))
        # Acting needs neither the training schedules (which may be classes of the training code) nor,
        # for SAC, a replay buffer (a HER buffer could not even be built without an env).
        custom = {"learning_rate": 0.0, "lr_schedule": _zero}
        if algo == "sac":
            custom.update(buffer_size=1, replay_buffer_class=None, replay_buffer_kwargs={})
        self.model = _algo_class(algo).load(zip_path, device=device, custom_objects=custom)
        self.normalizer = None
        if self.config.get("normalize", False):
            self.normalizer = _load_normalizer(self.config, zip_path)
        task, robot = self.config.get("task", {}), self.config.get("robot", {})
        self._feature_args = (task.get("stop_distance", TaskSpec().stop_distance),
                              task.get("control_dt", TaskSpec().control_dt),
                              robot.get("v_max", RobotSpec().v_max), robot.get("omega_max", RobotSpec().omega_max))
        if self.observation_mode == "scan":
            self.obs_shape = tuple(self.model.observation_space.shape)
        else:
            self.obs_shape = (7,)
        self._slots: list[EstimateFeatures] = []
        self._last = np.zeros((0, 2))

    def __repr__(self) -> str:
        return f"LearnedController(algo={self.algo!r}, path={str(self.path)!r})"

    def reset(self) -> None:
        self._slots = []
        self._last = np.zeros((0, 2))

    @property
    def belief(self) -> Pose2D | None:
        return self._slots[0].belief if self._slots else None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if isinstance(observation, dict):
            observation = observation["observation"]
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.shape == self.obs_shape
        batch = obs.reshape((1, *self.obs_shape)) if single else obs
        if batch.ndim != len(self.obs_shape) + 1 or batch.shape[1:] != self.obs_shape:
            shape = ", ".join(map(str, self.obs_shape))
            raise ValueError(f"observation must have shape ({shape},) or (n, {shape}) ({self.observation_mode!r} "
                             f"layout), got {obs.shape}")
        n = len(batch)
        if len(self._slots) != n:
            self._slots = [EstimateFeatures(*self._feature_args) for _ in range(n)]
            self._last = np.zeros((n, 2))
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
        starts = np.broadcast_to(starts, (n,))
        for i in np.flatnonzero(starts):
            self._slots[i].reset()
            self._last[i] = 0.0
        policy_obs = self._policy_input(batch)
        raw, _ = self.model.predict(policy_obs, deterministic=deterministic)
        raw = np.nan_to_num(np.asarray(raw, dtype=np.float64).reshape(n, 2), nan=0.0, posinf=1.0, neginf=-1.0)
        actions = apply_deadzone(raw, self.deadzone)
        if self.observation_mode != "scan":
            actions[[slot.must_wait for slot in self._slots]] = 0.0
        self._last = actions.copy()
        actions = actions.astype(np.float32)
        return (actions[0] if single else actions), state

    def _policy_input(self, batch: np.ndarray):
        if self.observation_mode == "scan":
            x = np.nan_to_num(batch, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
        else:
            x = np.stack([slot.update(row, last) for slot, row, last in zip(self._slots, batch, self._last,
                                                                                strict=True)])
            if self.observation_mode == "goal":
                goals = np.stack([slot.believed_goal() for slot in self._slots])
                desired = np.tile(np.array([0.0, 0.0, 1.0, 0.0], np.float32), (len(batch), 1))
                x = {"observation": x, "achieved_goal": goals, "desired_goal": desired}
        if self.normalizer is not None:
            x = self.normalizer(x)
        return x


class ObsNormalizer:
    """VecNormalize's observation transform, clip((x - mean) / sqrt(var + eps), -clip, clip), from
    statistics stored in the policy JSON (``obs_normalization``); per Dict key if keyed."""

    def __init__(self, record: dict):
        self.clip, self.epsilon = float(record["clip_obs"]), float(record["epsilon"])
        self.stats = {key: (np.asarray(v["mean"], np.float64), np.asarray(v["var"], np.float64))
                      for key, v in record["stats"].items()}

    @staticmethod
    def record(venv) -> dict:
        """The JSON record of a VecNormalize's observation statistics."""
        rms = venv.obs_rms if isinstance(venv.obs_rms, dict) else {"": venv.obs_rms}
        return {"clip_obs": float(venv.clip_obs), "epsilon": float(venv.epsilon),
                "stats": {key: {"mean": r.mean.tolist(), "var": r.var.tolist()} for key, r in rms.items()}}

    def _one(self, x, key: str):
        mean, var = self.stats[key]
        return np.clip((x - mean) / np.sqrt(var + self.epsilon), -self.clip, self.clip).astype(np.float32)

    def __call__(self, x):
        if isinstance(x, dict):
            return {k: self._one(v, k) if k in self.stats else v for k, v in x.items()}
        return self._one(x, "")


def _load_normalizer(config: dict, zip_path: Path):
    """The JSON statistics if present, else the SB3 VecNormalize pickle beside the model."""
    if "obs_normalization" in config:
        return ObsNormalizer(config["obs_normalization"])
    vn_file = vecnormalize_path(zip_path)
    if not vn_file.is_file():
        raise FileNotFoundError(f"VecNormalize statistics not found: {vn_file} (the config beside "
                                f"{zip_path.name} says normalize=true)")
    with open(vn_file, "rb") as handle:
        normalizer = pickle.load(handle)
    normalizer.training = False
    return normalizer.normalize_obs


def load_learned(algo: str, path=None, **kwargs) -> LearnedController:
    """``controllers.make("ppo" | "sac", path=None, torch_threads=1, device="cpu")``."""
    valid = {"torch_threads", "device"}
    unknown = sorted(set(kwargs) - valid)
    if unknown:
        raise ValueError(f"unknown {algo} controller parameter(s) {unknown}; "
                         "valid: ['path', 'torch_threads', 'device']")
    return LearnedController(algo, path, **kwargs)
