"""One Ray Tune trial of ``cartdock train --tune``: one `train` of one TrainConfig, reporting to Tune.

The trial runs in a Ray worker process on ``torch_threads`` CPUs (torch's thread count is set
there, in the worker, not in the driver). After every evaluation of `train` (EvalCallback, every
``eval_freq`` timesteps, ``eval_episodes`` episodes on the paper's scenarios and tolerance) it
reports :data:`METRICS` and ``timesteps`` to Tune with a checkpoint: the policy at that moment in
the project's format (`run.save_policy`: ``policy.zip``, ``policy.json`` with the trial's config
and these metrics, ``policy.vecnormalize.pkl``). A trial restored from a checkpoint (an
interrupted sweep run again) goes on training from it (`train(..., resume=...)`) instead of
starting over.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from experiments.training.config import TrainConfig
from experiments.training.run import save_policy, train
from experiments.training.tune_space import trial_config

# reported after every evaluation: the share of episodes that docked (the paper's success test),
# the mean episode return and the mean episode length (steps)
METRICS = ("eval_success_rate", "eval_mean_reward", "eval_mean_length")
POLICY_STEM = "policy"  # the policy files in every checkpoint: policy.zip, policy.json, policy.vecnormalize.pkl


def tune_reporter(config: TrainConfig):
    """An SB3 callback for EvalCallback's ``callback_after_eval`` that reports the evaluation just
    made (``self.parent``) to Tune, with the current policy as the checkpoint."""
    from ray import tune
    from stable_baselines3.common.callbacks import BaseCallback

    class TuneReport(BaseCallback):
        def _on_step(self) -> bool:
            evaluation: Any = self.parent  # the EvalCallback that ran the evaluation
            successes = evaluation.evaluations_successes[-1] if evaluation.evaluations_successes else []
            metrics = {"timesteps": int(self.num_timesteps),
                       "eval_success_rate": float(np.mean(successes)) if successes else float("nan"),
                       "eval_mean_reward": float(evaluation.last_mean_reward),
                       "eval_mean_length": float(np.mean(evaluation.evaluations_length[-1]))}
            with tempfile.TemporaryDirectory() as folder:
                extra = {"timesteps": metrics["timesteps"],
                         "tune": {"trial_id": tune.get_context().get_trial_id(), **metrics}}
                save_policy(Path(folder) / POLICY_STEM, self.model, self.model.get_env(), config, extra)
                tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(folder))
            return True

    return TuneReport()


def run_trial(values: dict, base: TrainConfig) -> None:
    """The Tune trainable: train ``base`` with the trial's ``values`` (its draw from the space),
    from the trial's latest checkpoint if it has one."""
    import torch
    from ray import tune

    config = replace(trial_config(base, values), checkpoint_freq=0)  # Tune's checkpoints are the trial's
    torch.set_num_threads(config.torch_threads)  # this worker process runs this trial only
    checkpoint = tune.get_checkpoint()
    with tempfile.TemporaryDirectory() as work:
        resume = None
        if checkpoint is not None:
            resume = Path(checkpoint.to_directory(str(Path(work) / "checkpoint"))) / POLICY_STEM
        train(config, Path(work) / "run", verbose=False, after_eval=tune_reporter(config), resume=resume)
