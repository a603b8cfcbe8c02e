"""Builders of the training envs, the vectorised env, the SB3 model and the training callbacks."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from controllers.learned import PolicyAdapterWrapper
from controllers.policy_io import vecnormalize_path
from dock_env import LidarSpec, OracleLocalizer
from experiments.training.config import TrainConfig, residual_base, reward_spec
from experiments.training.curriculum import CurriculumEnv
from experiments.training.randomization import parse_ranges, period_range


def _localizer(config: TrainConfig):
    if config.localizer == "oracle":
        return OracleLocalizer(sigma_xy=config.oracle_sigma_xy, sigma_yaw=math.radians(config.oracle_sigma_yaw_deg),
                               dropout=config.oracle_dropout)
    return config.localizer


def env_kwargs(config: TrainConfig) -> dict:
    kwargs: dict = {}
    if (config.lidar_range_sigma, config.lidar_dropout) != (LidarSpec().range_sigma, LidarSpec().dropout):
        kwargs["lidar"] = LidarSpec(range_sigma=config.lidar_range_sigma, dropout=config.lidar_dropout)
    if config.reward:
        kwargs["reward"] = reward_spec(config)
    return kwargs


def _wrapper(config: TrainConfig):
    """The observation wrapper of each training env: `ScanObservation` for the scan CNN, else none."""
    if config.features != "cnn1d":
        return None
    from dock_env.scan_observation import ScanObservation

    return ScanObservation


def training_lidar(config: TrainConfig) -> LidarSpec:
    """The LidarSpec of the training envs."""
    return env_kwargs(config).get("lidar", LidarSpec())


def scan_extractor_record(config: TrainConfig) -> dict:
    """The cnn1d policy's `controllers.scan_cnn.extractor_record` under ``config``."""
    from controllers.scan_cnn import extractor_record

    return extractor_record(training_lidar(config), config.net_arch, config.log_std_init, config.cnn_channels,
                            config.cnn_hidden)


def trains_periods(config: TrainConfig) -> bool:
    """Whether ``config`` randomises the control period (``task.control_dt``): its policy then sees
    the period among its features and binds across the range (`controllers.learned`)."""
    return period_range(parse_ranges(config.randomize)) is not None


def make_env_fn(config: TrainConfig, scenarios, rank: int, training: bool):
    """A picklable-free factory for one monitored, adapted CurriculumEnv."""

    def build():
        from stable_baselines3.common.monitor import Monitor

        env = CurriculumEnv(scenarios, config.observation, _localizer(config), start_y_max=config.start_y_max,
                            start_yaw_max=math.radians(config.start_yaw_max_deg),
                            curriculum=config.curriculum and training, curriculum_fraction=config.curriculum_fraction,
                            curriculum_start=config.curriculum_start, distance_start=config.distance_start,
                            tolerance_start=config.tolerance_start if training else 1.0,
                            tolerance_end=config.tolerance_end if training else 1.0,
                            progress=0.0 if training else 1.0, wrapper=_wrapper(config), env_id=config.env_id,
                            randomize=parse_ranges(config.randomize) if training else (),
                            **env_kwargs(config))
        adapted = PolicyAdapterWrapper(env, config.deadzone, None if config.belief == "raw" else config.belief,
                                       residual=config.residual or None, residual_base=residual_base(config),
                                       period=trains_periods(config))
        return Monitor(adapted, info_keywords=("is_success",))

    return build


def build_vec_env(config: TrainConfig, n_envs: int, training: bool = True, scenarios=None):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    scenarios = scenarios or (config.scenarios if training else config.eval_scenarios)
    fns = [make_env_fn(config, scenarios, rank, training) for rank in range(n_envs)]
    if config.vec_env == "subproc" and n_envs > 1:
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


def normalize(config: TrainConfig, venv, training: bool):
    from stable_baselines3.common.vec_env import VecNormalize

    # goal: the estimate features only; cnn1d: odometry only (ScanCNN maps the ranges itself, commands are in [-1, 1])
    keys = ["observation"] if config.observation == "goal" else ["odometry"] if config.features == "cnn1d" else None
    if training:
        return VecNormalize(venv, norm_obs=True, norm_reward=config.algo == "ppo", gamma=config.gamma,
                            norm_obs_keys=keys)
    return VecNormalize(venv, training=False, norm_obs=True, norm_reward=False, norm_obs_keys=keys)


class _Linear:
    """SB3 schedule: value * progress_remaining (1 at the start, 0 at the end); picklable."""

    def __init__(self, value: float):
        self.value = value

    def __call__(self, progress_remaining: float) -> float:
        return self.value * progress_remaining


def build_model(config: TrainConfig, venv):
    import torch
    from stable_baselines3 import PPO, SAC, HerReplayBuffer

    policy = "MultiInputPolicy" if config.observation == "goal" or config.features == "cnn1d" else "MlpPolicy"
    arch = list(config.net_arch)
    lr = _Linear(config.learning_rate) if config.lr_schedule == "linear" else config.learning_rate
    if config.algo == "ppo":
        if config.features == "cnn1d":
            from controllers.scan_cnn import policy_kwargs

            kwargs = policy_kwargs(scan_extractor_record(config))
        else:
            kwargs = {"net_arch": {"pi": arch, "vf": arch}, "activation_fn": torch.nn.Tanh,
                      "log_std_init": config.log_std_init}
        return _quiet(PPO(policy, venv, learning_rate=lr, n_steps=config.n_steps,
                          batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
                          gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
                          policy_kwargs=kwargs, seed=config.seed, device="cpu", verbose=0))
    her: dict[str, Any] = {"replay_buffer_class": HerReplayBuffer,
           "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future",
                                    "copy_info_dict": True}} if config.her else {}  # v2's reward reads the infos
    return _quiet(SAC(policy, venv, learning_rate=lr, buffer_size=config.buffer_size,
                      learning_starts=config.learning_starts, batch_size=config.sac_batch_size, gamma=config.gamma,
                      train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                      policy_kwargs={"net_arch": arch}, seed=config.seed, device="cpu", verbose=0, **her))


def _quiet(model):
    """``model`` with a logger that writes nothing: without one, SB3's ``learn`` makes its default
    logger, which creates an empty folder SB3-<date> in the system's temp directory on every call.
    `run.train` sets its own logger (OUT/logs)."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def resume_model(config: TrainConfig, stem, venv):
    """(VecNormalize-wrapped venv, model) continuing a policy saved by `run.save_policy` under
    ``config``: its weights, optimiser state and timestep count, and its normalisation statistics
    (STEM.vecnormalize.pkl), on the fresh envs ``venv``."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecNormalize

    zip_path = Path(str(stem) + ".zip")
    if config.normalize:
        venv = VecNormalize.load(str(vecnormalize_path(zip_path)), venv)
    algo = PPO if config.algo == "ppo" else SAC
    return venv, algo.load(zip_path, env=venv, device="cpu")


def curriculum_callback():
    from stable_baselines3.common.callbacks import BaseCallback

    class CurriculumCallback(BaseCallback):
        """Tells every training env the share of training done, at the start of each rollout."""

        def __init__(self, total: int):
            super().__init__()
            self.total = total

        def _set(self) -> None:
            progress = min(1.0, self.num_timesteps / self.total)
            self.training_env.env_method("set_progress", progress)
            self.logger.record("curriculum/progress", progress)
            self.logger.record("curriculum/ramp", self.training_env.env_method("ramp")[0])

        def _on_training_start(self) -> None:
            self._set()

        def _on_rollout_start(self) -> None:
            self._set()

        def _on_step(self) -> bool:
            if self.model.__class__.__name__ == "SAC" and self.n_calls % 1000 == 0:
                self._set()
            return True

    return CurriculumCallback
