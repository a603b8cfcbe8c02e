"""One training run: train, evaluate during training, save the policy in the project format."""

from __future__ import annotations

import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controllers.base import EnvBinding
from controllers.learned import feature_names
from controllers.policy_io import FEATURES_VERSION, write_policy
from experiments.runner.files import write_json
from experiments.runner.provenance import git_commit, manifest
from experiments.training.build import (
    build_model,
    build_vec_env,
    curriculum_callback,
    normalize,
    resume_model,
    scan_extractor_record,
    trains_periods,
)
from experiments.training.config import TrainConfig, residual_base, reward_spec, train_config_record
from experiments.training.progress import progress_bar, reporting_eval_callback
from experiments.training.randomization import parse_ranges, period_range

# what a training run writes into its output directory (files, then folders)
TRAIN_OUTPUTS = ("model.zip", "model.json", "model.vecnormalize.pkl", "train.json", "best", "eval", "checkpoints",
                 "logs")


def tensorboard_available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def policy_config(config: TrainConfig, binding: EnvBinding) -> dict:
    """What `controllers.learned.LearnedController` reads beside the model zip; ``binding`` is
    the training env's (its stop distance, control period and drive limits)."""
    cnn = {"features_extractor": scan_extractor_record(config)} if config.features == "cnn1d" else {}
    features = ("ScanObservation: ranges, odometry, command" if cnn else "scan ranges"
                if config.observation == "scan" else feature_names(trains_periods(config)))
    task: dict = {"stop_distance": binding.stop_distance, "control_dt": binding.dt}
    periods = period_range(parse_ranges(config.randomize))
    if periods is not None:  # binds to any period in the range (controllers.policy_io.check_trained_specs)
        task["control_dt_range"] = list(periods)
    return {**cnn, "algo": config.algo, "observation": config.observation, "features_version": FEATURES_VERSION,
            "features": features,
            "deadzone": config.deadzone, "normalize": config.normalize, "her": config.her,
            "net_arch": list(config.net_arch),
            "task": task,
            "robot": {"v_max": binding.v_max, "omega_max": binding.omega_max},
            "belief": None if config.belief == "raw" else config.belief,
            "residual": list(config.residual) or None,
            "residual_base": asdict(residual_base(config)) if config.residual else None,
            "env": {"id": config.env_id, "reward": asdict(reward_spec(config)),
                    "randomize": [r.text for r in parse_ranges(config.randomize)],
                    "scenarios": list(config.scenarios), "localizer": config.localizer,
                    "oracle": {"sigma_xy": config.oracle_sigma_xy, "sigma_yaw_deg": config.oracle_sigma_yaw_deg,
                               "dropout": config.oracle_dropout},
                    "lidar": {"range_sigma": config.lidar_range_sigma, "dropout": config.lidar_dropout},
                    "start_y_max": config.start_y_max, "start_yaw_max_deg": config.start_yaw_max_deg,
                    "curriculum": config.curriculum, "distance_start": config.distance_start,
                    "tolerance_start": config.tolerance_start,
                    "tolerance_end": config.tolerance_end},
            "train_config": train_config_record(config)}


def save_policy(stem: str | Path, model, venv, config: TrainConfig, extra: dict | None = None,
                vecnormalize: bool = True) -> Path:
    """`controllers.policy_io.write_policy` of ``model`` trained in ``venv`` under ``config``; the JSON
    records the specs of the training env itself."""
    binding = EnvBinding.from_specs(*venv.get_attr("specs", indices=[0])[0])
    record = {**policy_config(config, binding), **(extra or {})}
    return write_policy(stem, model, record, venv if config.normalize else None, vecnormalize=vecnormalize)


def previous_run(out: str | Path) -> list[str]:
    """The `TRAIN_OUTPUTS` of an earlier run present in ``out``, in that order (folders as ``name/``)."""
    out = Path(out)
    return [name + ("/" if (out / name).is_dir() else "") for name in TRAIN_OUTPUTS if (out / name).exists()]


def clear_previous_run(out: str | Path, force: bool) -> None:
    """ValueError naming ``out`` and the outputs of an earlier run found in it (`previous_run`), or,
    with ``force``, delete exactly those (nothing else in ``out``)."""
    out, found = Path(out), previous_run(out)
    if found and not force:
        raise ValueError(f"{out} holds a previous training run ({', '.join(found)}); use another --out, or --force "
                         "to delete those and train again")
    for name in found:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def train(config: TrainConfig, out: str | Path, export: str | Path | None = None, verbose: bool = True,
          after_eval=None, resume: str | Path | None = None, force: bool = False, progress: bool = False) -> dict:
    """Train, evaluate during training, save and (optionally) export; returns the train.json record.

    ``out`` must not hold a previous run's outputs (`TRAIN_OUTPUTS`; ValueError) unless ``force``,
    which deletes them first. Evaluations: every ``config.eval_interval`` timesteps (counted over
    all training envs), each printed as one line on stdout with ``verbose``
    (`progress.evaluation_line`); ``progress``: a progress bar on stderr.

    ``after_eval``: an SB3 callback run after every evaluation (EvalCallback's
    ``callback_after_eval``; its ``parent`` is the EvalCallback). ``resume``: the stem of a policy
    saved during a run of this config (`save_policy`, with its VecNormalize pickle): training goes
    on from its weights, normalisation statistics and timestep count up to ``config.timesteps``
    (the envs and the random streams start afresh; a SAC replay buffer starts empty)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure

    out = Path(out)
    clear_previous_run(out, force)
    out.mkdir(parents=True, exist_ok=True)
    command = config.command(out, export)
    venv = build_vec_env(config, config.n_envs, training=True)
    if resume is not None:
        venv, model = resume_model(config, resume, venv)
    else:
        if config.normalize:
            venv = normalize(config, venv, training=True)
        model = build_model(config, venv)
    formats = ["csv"] + (["tensorboard"] if tensorboard_available() else [])
    model.set_logger(configure(str(out / "logs"), formats))
    saver = policy_saver(config, venv, command)
    callbacks = [curriculum_callback()(config.timesteps)] + ([progress_bar(config.timesteps)] if progress else [])
    eval_env = evaluation = None
    if config.eval_interval:
        eval_env = build_vec_env(config, 1, training=False)
        if config.normalize:
            eval_env = normalize(config, eval_env, training=False)
        eval_env.seed(config.seed + 10_000)
        # EvalCallback counts its calls, one per step of all n_envs training envs together
        evaluation = reporting_eval_callback(
            verbose, eval_env=eval_env, n_eval_episodes=config.eval_episodes,
            eval_freq=max(1, config.eval_interval // config.n_envs), log_path=str(out / "eval"), deterministic=True,
            verbose=0, callback_on_new_best=saver(out / "best" / "best_model"), callback_after_eval=after_eval)
        callbacks.append(evaluation)
    if config.checkpoint_freq:
        callbacks.append(saver(out / "checkpoints" / "model", every=config.checkpoint_freq))
    start = time.perf_counter()
    model.learn(total_timesteps=config.timesteps - model.num_timesteps, callback=CallbackList(callbacks),
                progress_bar=False, reset_num_timesteps=resume is None)
    wall = time.perf_counter() - start
    record = {"command": command, "git_commit": git_commit(), "wall_time_s": wall,
              "timesteps": int(model.num_timesteps),
              "steps_per_s": model.num_timesteps / wall, "torch_threads": torch.get_num_threads(),
              "vec_env": config.vec_env, "n_envs": config.n_envs,
              "eval_interval": config.eval_interval,
              "eval_time_s": evaluation.eval_time_s if evaluation is not None else 0.0, "log_formats": formats,
              "final_eval_success_rate": _last_eval_success(out)}
    if resume is not None:
        record["resumed_from"] = str(resume)
    if "tensorboard" not in formats:
        record["note"] = "tensorboard is not installed: CSV logs only (logs/progress.csv)"
    zip_path = save_policy(out / "model", model, venv, config, {"training": record})
    if export is not None:
        save_policy(export, model, venv, config, {"training": record}, vecnormalize=False)
    venv.close()
    if eval_env is not None:
        eval_env.close()
    write_json(out / "train.json", manifest(**record, seed=config.seed, model=str(zip_path),
                                            config=train_config_record(config)))
    return record


def _last_eval_success(out: Path) -> float | None:
    path = out / "eval" / "evaluations.npz"
    if not path.is_file():
        return None
    with np.load(path) as data:
        if "successes" not in data or len(data["successes"]) == 0:
            return None
        return float(np.mean(data["successes"][-1]))


def saved_record(command: str, timesteps: int, saved_as: str) -> dict:
    """What a checkpoint's or best policy's JSON says of its training: the command and the steps."""
    return {"timesteps": int(timesteps), "training": {"command": command, "timesteps": int(timesteps),
                                                      "saved_as": saved_as}}


def policy_saver(config: TrainConfig, venv, command: str):
    from stable_baselines3.common.callbacks import BaseCallback

    class PolicySaver(BaseCallback):
        """Saves the policy with its config and VecNormalize statistics (loadable by controllers.make):
        every ``every`` timesteps as ``STEM_<timesteps>_steps``, or, with ``every=0`` (as an
        EvalCallback's callback_on_new_best), as ``STEM`` whenever called."""

        def __init__(self, stem: Path, every: int = 0):
            super().__init__()
            self.stem, self.every, self._next = Path(stem), every, every

        def _on_training_start(self) -> None:
            if self.every:  # the next multiple of every (a resumed run starts past 0)
                self._next = (self.model.num_timesteps // self.every + 1) * self.every

        def _on_step(self) -> bool:
            if self.every == 0:
                save_policy(self.stem, self.model, venv, config, saved_record(command, self.num_timesteps, "best"))
            elif self.num_timesteps >= self._next:
                self._next += self.every
                save_policy(f"{self.stem}_{self.num_timesteps}_steps", self.model, venv, config,
                            saved_record(command, self.num_timesteps, "checkpoint"))
            return True

    return PolicySaver
