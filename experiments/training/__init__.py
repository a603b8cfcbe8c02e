"""Train a stable-baselines3 docking policy on CartDock (``cartdock train``), one module per job:
`config` (TrainConfig), `curriculum` (CurriculumEnv), `build` (envs, model, callbacks), `run`
(train, save_policy), `throughput` and `cli`; ``cartdock train --tune`` (Ray Tune sweeps): `tune_space`
(the search space file), `tune_trial` (one trial, reporting to Tune), `tune_sweep` (the Tuner,
restore, the best policy and the trial table) and `tune_cli`; `zoo`: the RL Baselines3 Zoo's env
wrapper for the hyperparameter files ``zoo_ppo*.yml`` beside it, and the export of a Zoo run.

    cartdock train --algo ppo --timesteps 1000000 --out results/train/ppo [--export controllers/policies/ppo_cartdock]

What a run does:

- builds ``n_envs`` copies of `CurriculumEnv` (one CartDock env, ``env_id``, default v2, per training
  scenario; each reset picks a scenario, draws a start offset and the domain randomisation) wrapped in
  the policy adapters of `controllers.learned.PolicyAdapterWrapper` and a Monitor, in a DummyVecEnv (or SubprocVecEnv),
  optionally under VecNormalize;
- curriculum (optional, `CurriculumEnv`): over the first ``curriculum_fraction`` of the timesteps,
  starts move out from just in front of the cart mouth (``distance_start``) to the paper's 1.36 m,
  start offsets widen to ``start_y_max``/``start_yaw_max_deg``, the success tolerance shrinks from
  ``tolerance_start`` to ``tolerance_end`` times the paper's (+-35 mm, +-4 deg; below 1 leaves a
  margin for estimate noise; evaluation always uses the paper's), and scenarios beyond the first
  are unlocked half way. Without the near starts, runs tend to learn to approach and then stop or
  hover in front of the mouth: entering the rails with 35 mm of clearance a side under
  exploration noise collides often (-20), while hovering until truncation costs 0.01 per step;
- an EvalCallback on a separate env (paper scenarios, full offset range, paper tolerance) logs
  ``eval/success_rate`` from ``info["is_success"]`` and keeps the best policy in ``best/best_model.*``;
  every ``checkpoint_freq`` steps the policy is saved as ``checkpoints/model_<steps>_steps.*``
  (both loadable with ``controllers.make(algo, path=...)``); the logger writes ``logs/progress.csv`` (and TensorBoard
  event files when the ``tensorboard`` package is installed; it is not a dependency);
- writes ``model.zip``, ``model.json`` (the policy config read by `controllers.make`, the env
  config, the training config and the exact command) and ``model.vecnormalize.pkl`` into the
  output directory, atomically, plus ``train.json`` (wall time, throughput, manifest);
  ``--export STEM`` writes the policy again as ``STEM.zip`` and ``STEM.json`` (all a policy needs).

Training uses the oracle localizer by default (truth plus noise, no scan to cast or register,
so thousands of steps per second); its noise and dropouts are parameters so the policy meets
estimate noise and gaps like a real localizer's. ``--her`` trains SAC with a HerReplayBuffer on
the goal-conditioned observation (``--obs goal``). ``--obs scan --features cnn1d`` trains PPO from
raw lidar ranges with the 1-D CNN of `controllers.scan_cnn` (observation:
`dock_env.scan_observation.ScanObservation`; policy: `controllers.scan_policy`).
"""

from __future__ import annotations

from experiments.training.build import build_vec_env
from experiments.training.cli import add_train_arguments, config_from_args, main_train
from experiments.training.config import TrainConfig
from experiments.training.curriculum import CurriculumEnv
from experiments.training.run import save_policy, train
from experiments.training.throughput import measure_throughput

__all__ = ["CurriculumEnv", "TrainConfig", "add_train_arguments", "build_vec_env", "config_from_args", "main_train",
           "measure_throughput", "save_policy", "train"]
