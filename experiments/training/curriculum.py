"""`CurriculumEnv`: CartDock over several scenarios with a start-distance, offset and tolerance curriculum."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import gymnasium as gym
import numpy as np

import dock_env
from dock_env.env import CartDockEnv
from experiments.training.randomization import Range, draw_options


class CurriculumEnv(gym.Env):
    """CartDock (``env_id``) over several scenarios: each reset picks a scenario, a start distance and
    offset, and draws the ``randomize`` ranges (`experiments.training.randomization`: drive, lidar,
    start distance, the last only once the curriculum is done).

    With ``curriculum`` on, ``set_progress(p)`` (p in [0, 1], the share of training done) moves a
    ramp r = min(1, p / curriculum_fraction) from 0 to 1, and each episode draws:

    - the start distance (robot centre to the cart mouth): the task's own (1.36 m) with probability
      r / 2, else uniform in [d_0, d_0 + r (1.36 - d_0)], d_0 = ``distance_start``: early episodes
      begin just in front of the mouth, so entering the rails (35 mm of clearance a side) is learnt
      before the long approach;
    - the start offset: uniform within +-(start_y_max, start_yaw_max) times
      ``curriculum_start + (1 - curriculum_start) r`` times (d / 1.36)^2 (small offsets when close);
    - the success tolerance: the task's (the paper's +-35 mm, +-4 deg) times
      ``tolerance_start + (tolerance_end - tolerance_start) r``;
    - the scenario: the first one only while r < 1/2, then any.

    With ``curriculum`` off: the task's start distance, the full offset range, the tolerance times
    ``tolerance_end`` and any scenario. An explicit ``options={"start_offset": ...}`` overrides the draw.
    ``wrapper`` (e.g. `dock_env.scan_observation.ScanObservation`) wraps each scenario's env.

    Control period and latency (``randomize`` ranges ``task.control_dt`` and ``episode.latency``,
    `experiments.training.randomization`): an episode of period k h (h = the 20 ms physics step)
    runs in an env of its own, made on first use with ``TaskSpec(control_dt=k h,
    physics_substeps=k)`` and the reward's ``time_penalty`` scaled by k h / 0.1 s (the penalty per
    second stays the one given at 10 Hz; the other terms are per episode or per metre), and seeded
    from the scenario's seed and k. ``task`` and ``dt`` are the current episode's (a policy adapter
    re-binds to them at each reset); ``base_task`` is the env's own. The latency is set on the
    episode env's localization stage before its reset.
    """

    metadata = {"render_modes": [], "render_fps": 10}

    def __init__(self, scenarios=("SC",), observation: str = "estimate", localizer="oracle",
                 start_y_max: float = 0.10, start_yaw_max: float = math.radians(20.0), curriculum: bool = False,
                 curriculum_fraction: float = 0.3, curriculum_start: float = 0.25, distance_start: float = 0.5,
                 tolerance_start: float = 1.0, tolerance_end: float = 1.0, progress: float = 1.0,
                 wrapper=None, env_id: str = dock_env.ENV_ID, randomize: Sequence[Range] = (), **env_kwargs):
        self.scenarios = tuple(scenarios)
        self.randomize = tuple(randomize)
        wrap = wrapper or (lambda env: env)
        self._make = lambda scenario, **extra: wrap(gym.make(env_id, scenario=scenario, observation=observation,
                                                             localizer=localizer, **{**env_kwargs, **extra}))
        self._env_kwargs = env_kwargs
        self.envs = [self._make(s) for s in self.scenarios]
        self._period_envs: dict[tuple[int, int], gym.Env] = {}
        first = cast(CartDockEnv, self.envs[0].unwrapped)
        self.base_task = first.task
        self.observation_space, self.action_space = self.envs[0].observation_space, self.envs[0].action_space
        self.observation_mode, self.task, self.robot = first.observation_mode, first.task, first.robot
        self.estimate_space = first.estimate_space  # what a bound controller checks its input against
        self.lidar = first.lidar_spec
        self.dt = first.dt
        self.start_y_max, self.start_yaw_max = start_y_max, start_yaw_max
        self.curriculum, self.curriculum_fraction = curriculum, curriculum_fraction
        self.curriculum_start, self.distance_start = curriculum_start, distance_start
        self.tolerance_start, self.tolerance_end = float(tolerance_start), float(tolerance_end)
        self.progress = float(progress)
        self._rng = np.random.default_rng()
        self._randomize_rng = np.random.default_rng()
        self._seeded: set[int] = set()
        self._sub_seeds: list[int | None] = [None] * len(self.envs)
        self._active = 0
        self._current = self.envs[0]
        self._seeded_periods: set[tuple[int, int]] = set()

    @property
    def specs(self) -> tuple:
        """(task, robot) of the CartDock envs this trains in (picklable, for SubprocVecEnv's get_attr):
        the env's own task, whatever period the current episode runs at."""
        return self.base_task, self.robot

    def set_progress(self, progress: float) -> None:
        self.progress = float(np.clip(progress, 0.0, 1.0))

    def ramp(self) -> float:
        return 1.0 if not self.curriculum else min(1.0, self.progress / self.curriculum_fraction)

    def offset_scale(self) -> float:
        """Share of the full start-offset range drawn from now (at the task's start distance)."""
        return 1.0 if not self.curriculum else self.curriculum_start + (1.0 - self.curriculum_start) * self.ramp()

    def tolerance_scale(self) -> float:
        """Multiplier of the task's success tolerances (tol_x, tol_y, tol_yaw) from now."""
        if not self.curriculum:
            return self.tolerance_end
        return self.tolerance_start + (self.tolerance_end - self.tolerance_start) * self.ramp()

    def _draw_distance(self) -> float:
        full = self.task.start_distance
        if not self.curriculum:
            return full
        r = self.ramp()
        if self._rng.random() < r / 2:
            return full
        low = min(self.distance_start, full)
        return float(self._rng.uniform(low, low + r * (full - low)))

    def scenario_choices(self) -> tuple[int, ...]:
        if self.curriculum and self.ramp() < 0.5:
            return (0,)
        return tuple(range(len(self.envs)))

    @property
    def active(self):
        """The CartDock env of the current episode."""
        return self._current

    def _episode_env(self, index: int, control_dt: float | None):
        """The env of scenario ``index`` at ``control_dt`` (None or the env's own: the scenario's env)."""
        base = self.base_task
        if control_dt is None or math.isclose(control_dt, base.control_dt):
            return self.envs[index], None
        substeps = int(round(control_dt / (base.control_dt / base.physics_substeps)))
        key = (index, substeps)
        if key not in self._period_envs:
            from dataclasses import replace

            from dock_env.env import RewardSpec

            task = replace(base, control_dt=control_dt, physics_substeps=substeps)
            reward = self._env_kwargs.get("reward") or RewardSpec()
            reward = replace(reward, time_penalty=reward.time_penalty * control_dt / base.control_dt)
            self._period_envs[key] = self._make(self.scenarios[index], task=task, reward=reward)
        return self._period_envs[key], substeps

    @staticmethod
    def _stage(env):
        """The localization stage inside ``env`` (the one that holds the latency)."""
        from dock_env.localization_stage import LocalizationStage

        while not isinstance(env, LocalizationStage):
            env = env.env
        return env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            sequence = np.random.SeedSequence(seed)
            self._rng = np.random.default_rng(sequence.spawn(1)[0])
            self._sub_seeds = [int(s.generate_state(1)[0]) for s in sequence.spawn(len(self.envs))]
            self._randomize_rng = np.random.default_rng(sequence.spawn(1)[0])  # after the others: shifts none
            self._seeded = set()
            self._seeded_periods = set()
        self._active = int(self._rng.choice(self.scenario_choices()))
        distance, tol = self._draw_distance(), self.tolerance_scale()
        task = self.task
        drawn = draw_options(self.randomize, self._randomize_rng, self.robot, self.lidar)
        if self.ramp() < 1.0:  # the curriculum's near starts first; randomised distances once it is done
            drawn.pop("start_distance", None)
        distance = drawn.pop("start_distance", distance)
        latency = drawn.pop("latency", None)
        env, substeps = self._episode_env(self._active, drawn.pop("control_dt", None))
        options = {"start_distance": distance, "tolerance_scale": tol, **drawn, **(options or {})}
        if "start_offset" not in options:
            scale = self.offset_scale() * (distance / task.start_distance) ** 2
            options["start_offset"] = (float(self._rng.uniform(-1, 1) * self.start_y_max * scale),
                                       float(self._rng.uniform(-1, 1) * self.start_yaw_max * scale))
        if substeps is None:  # the scenario's own env: seeded on its first episode, whenever that comes
            seed = None
            if self._active not in self._seeded:
                seed = self._sub_seeds[self._active]
                if seed is None:
                    seed = int(self._rng.integers(2**31))
                self._seeded.add(self._active)
        else:
            seed = self._period_seed(self._active, substeps)
        self._current = env
        self.task, self.dt = env.unwrapped.task, env.unwrapped.dt
        if latency is not None:
            self._stage(env).latency = float(latency)
        obs, info = env.reset(seed=seed, options=options)
        return obs, self._slim(info)

    def _period_seed(self, index: int, substeps: int) -> int | None:
        """The first-use seed of a period env: from the scenario's seed and the sub-step count (None
        after its first episode, or for an unseeded env)."""
        key = (index, substeps)
        if key in self._seeded_periods:
            return None
        self._seeded_periods.add(key)
        base = self._sub_seeds[index]
        if base is None:
            return None
        return int(np.random.SeedSequence([base, substeps]).generate_state(1)[0])

    def step(self, action):
        obs, reward, terminated, truncated, info = self.active.step(action)
        return obs, reward, terminated, truncated, self._slim(info)

    def _slim(self, info: dict) -> dict:
        """Only what training reads (VecEnvs deep-copy every info dict, every step)."""
        slim = {"is_success": info["is_success"], "collision": info["collision"], "phase": info["phase"],
                "scenario": self.scenarios[self._active]}
        if "reward_context" in info and self.observation_mode == "goal":  # HER's compute_reward reads it (v2)
            slim["reward_context"] = info["reward_context"]
        return slim

    def compute_reward(self, achieved_goal, desired_goal, info):
        """The goal-conditioned reward (goal mode only; every scenario shares it)."""
        return self.active.unwrapped.compute_reward(achieved_goal, desired_goal, info)

    def close(self):
        for env in (*self.envs, *self._period_envs.values()):
            env.close()
