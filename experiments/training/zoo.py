"""RL Baselines3 Zoo entry point: the env wrapper its hyperparameter file names, and the export of a
Zoo run to the project's policy format.

The Zoo makes one ``gym.make("CartDock-v2")`` per env, wraps it in the file's ``env_wrapper``, adds
its Monitor, vectorises and, with ``normalize``, puts VecNormalize on top. `CartDockTraining` is that
wrapper: it drops the env the Zoo made (one scene, one drive) and holds instead exactly the env
``cartdock train`` trains in for the same options (`experiments.training.build.make_env_fn`, its
Monitor included, which logs ``is_success`` in place of the Zoo's that wrapped the dropped env:
`CurriculumEnv` over the scenarios with the per-episode randomisation,
inside `controllers.learned.PolicyAdapterWrapper` with the residual PID, dead zone and, when the
control period is randomised, the period feature). Its keyword arguments are `TrainConfig` fields
(lists for the tuple fields), so the file states the training in the terms of the
``cartdock train`` command (``experiments/training/zoo_ppo.yml`` holds the shipped policy's)::

    python -m rl_zoo3.train --algo ppo --env CartDock-v2 --gym-packages dock_env \\
        --conf-file experiments/training/zoo_ppo.yml --seed 2 --eval-freq -1 --num-threads 1 -f results/zoo

What differs from ``cartdock train``: the Zoo builds its own logger, checkpoints and evaluation
(its evaluation env is the training env, randomisation included, unless ``--eval-freq -1`` turns
it off). Env, wrappers, normalisation, every PPO hyperparameter and the seeding are the same
(stable-baselines3 seeds env k with ``seed + k`` and the model with ``seed`` in both): at one torch
thread a Zoo run of ``zoo_ppo.yml`` gives the weights of the shipped policy's ``cartdock train``
command with the same seed, bit for bit (docs/training.md, "RL Baselines3 Zoo").

``python -m experiments.training.zoo RUN_DIR STEM [--conf-file FILE]`` writes a Zoo run (its
``CartDock-v2.zip`` and ``CartDock-v2/vecnormalize.pkl``) as ``STEM.zip`` and ``STEM.json``, the
files `controllers.make("ppo", path=STEM)` loads.
"""

from __future__ import annotations

import argparse
import pickle
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, cast

import gymnasium as gym

from experiments.training.config import TrainConfig
from experiments.training.curriculum import CurriculumEnv

ZOO_ENV_ID = "CartDock-v2"
ZOO_CONF = Path(__file__).resolve().parent / "zoo_ppo.yml"
WRAPPER = "experiments.training.zoo.CartDockTraining"
#: The Zoo's PPO hyperparameters and the TrainConfig fields they set.
PPO_KEYS = {"n_envs": "n_envs", "n_timesteps": "timesteps", "n_steps": "n_steps", "batch_size": "batch_size",
            "n_epochs": "n_epochs", "gamma": "gamma", "gae_lambda": "gae_lambda", "clip_range": "clip_range",
            "ent_coef": "ent_coef", "learning_rate": "learning_rate"}


def train_config(**options) -> TrainConfig:
    """The `TrainConfig` of the wrapper's keyword arguments (lists become tuples); ValueError naming
    an unknown field."""
    names = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ValueError(f"CartDockTraining: unknown TrainConfig field(s) {unknown}; valid: {', '.join(sorted(names))}")
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in options.items()}
    return TrainConfig(**values)


class CartDockTraining(gym.Wrapper):
    """The ``cartdock train`` training env for the options ``**options`` (TrainConfig fields), in
    place of the env the Zoo made (closed at once). ``training=False``: the evaluation env of
    ``cartdock train`` (its eval scenarios, no randomisation, the paper's tolerance)."""

    def __init__(self, env: gym.Env, training: bool = True, **options):
        from experiments.training.build import make_env_fn

        self.config = train_config(**options)
        scenarios = self.config.scenarios if training else self.config.eval_scenarios
        monitored = make_env_fn(self.config, scenarios, 0, training)()
        env.close()
        super().__init__(monitored)


def load_conf(path: str | Path = ZOO_CONF, env_id: str = ZOO_ENV_ID) -> dict:
    """The hyperparameters of ``env_id`` in a Zoo YAML file, read as the Zoo reads them (UnsafeLoader)."""
    import yaml

    with open(path, encoding="utf-8") as handle:
        return yaml.load(handle, Loader=yaml.UnsafeLoader)[env_id]  # noqa: S506 (the Zoo's own loader)


def wrapper_options(hyperparams: dict) -> dict:
    """The keyword arguments of `CartDockTraining` in a Zoo entry's ``env_wrapper``."""
    wrappers = hyperparams["env_wrapper"]
    for item in wrappers if isinstance(wrappers, list) else [wrappers]:
        if isinstance(item, dict) and WRAPPER in item:
            return dict(item[WRAPPER] or {})
    raise ValueError(f"the Zoo entry has no env_wrapper {WRAPPER}")


def conf_train_config(hyperparams: dict) -> TrainConfig:
    """The TrainConfig a Zoo entry amounts to: its wrapper's options plus its PPO hyperparameters and,
    from ``policy_kwargs``, the network and the initial log std (what ``cartdock train`` would run)."""
    import torch.nn as nn

    options = wrapper_options(hyperparams)
    for key, name in PPO_KEYS.items():
        if key in hyperparams:
            options[name] = type(getattr(TrainConfig(), name))(hyperparams[key])
    kwargs = eval(hyperparams.get("policy_kwargs", "dict()"), {"nn": nn, "dict": dict})  # noqa: S307 (as the Zoo)
    arch = kwargs.get("net_arch", {})
    if isinstance(arch, dict):
        arch = arch.get("pi", list(TrainConfig().net_arch))
    options.update(net_arch=list(arch), log_std_init=float(kwargs.get("log_std_init", TrainConfig().log_std_init)),
                   lr_schedule="constant", normalize=bool(hyperparams.get("normalize", False)))
    return train_config(**options)


def run_seed(run_dir: str | Path, env_id: str = ZOO_ENV_ID) -> int:
    """The ``--seed`` of the Zoo run in ``run_dir``, from the ``ENV/args.yml`` it writes (0 when the
    file is missing); the export records it as the policy's ``train_config.seed``."""
    import yaml

    args = Path(run_dir) / env_id / "args.yml"
    if not args.is_file():
        return 0
    with open(args, encoding="utf-8") as handle:
        return int(dict(yaml.load(handle, Loader=yaml.UnsafeLoader)).get("seed") or 0)  # noqa: S506 (its OrderedDict)


def export(run_dir: str | Path, stem: str | Path, conf: str | Path = ZOO_CONF, env_id: str = ZOO_ENV_ID) -> Path:
    """Write the Zoo run in ``run_dir`` (``ENV.zip``, ``ENV/vecnormalize.pkl``) as the policy ``STEM``."""
    from stable_baselines3 import PPO

    from controllers.base import EnvBinding
    from controllers.policy_io import write_policy
    from experiments.training.run import policy_config

    run_dir = Path(run_dir)
    config = replace(conf_train_config(load_conf(conf, env_id)), seed=run_seed(run_dir, env_id))
    model = PPO.load(run_dir / f"{env_id}.zip", device="cpu")
    venv = None
    if config.normalize:
        with open(run_dir / env_id / "vecnormalize.pkl", "rb") as handle:
            venv = pickle.load(handle)
    env = CartDockTraining(gym.make(env_id), **wrapper_options(load_conf(conf, env_id)))
    curriculum = cast(CurriculumEnv, env.unwrapped)
    binding = EnvBinding.from_specs(*curriculum.specs)
    env.close()
    record = {**policy_config(config, binding), "training": {"zoo_run": str(run_dir), "conf_file": str(conf),
                                                            "timesteps": int(model.num_timesteps)}}
    return write_policy(stem, model, record, venv, vecnormalize=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.training.zoo",
                                     description="write a Zoo run as a CartDock policy (STEM.zip, STEM.json)")
    parser.add_argument("run_dir", help="the Zoo's run folder, e.g. results/zoo/ppo/CartDock-v2_1")
    parser.add_argument("stem", help="the policy to write, e.g. results/zoo/policy")
    parser.add_argument("--conf-file", default=str(ZOO_CONF), help="the hyperparameter file the run used")
    args = parser.parse_args(argv)
    print(f"wrote {export(args.run_dir, args.stem, args.conf_file)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
