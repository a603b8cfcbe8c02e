"""What a training run shows while it runs: a progress bar of its env steps (stderr) and one line
per evaluation (stdout), written through tqdm so the two do not garble each other."""

from __future__ import annotations

import time

import numpy as np


def evaluation_line(timesteps: int, rewards, successes, new_best: bool) -> str:
    """One evaluation in one line: the timestep count, the share of episodes that docked
    (``successes``: their ``info["is_success"]``; "-" when none reported it), the mean episode
    return +- its standard deviation, and whether the return is the run's best so far."""
    rewards = np.asarray(rewards, float)
    docked = f"{100 * np.mean(successes):.0f} % ({int(np.sum(successes))}/{len(successes)})" if len(successes) else "-"
    return (f"eval at {timesteps} steps: success {docked}, reward {rewards.mean():.2f} +- {rewards.std():.2f}"
            + (", new best" if new_best else ""))


def progress_bar(total: int):
    """An SB3 callback showing a tqdm bar on stderr of the run's env steps out of ``total`` (a
    resumed run starts at its saved count); closed when training ends."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class ProgressBar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=min(self.model.num_timesteps, total), desc="train", unit="step",
                            leave=False, dynamic_ncols=True)

        def _on_step(self) -> bool:
            self.bar.update(min(self.num_timesteps, total) - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return ProgressBar()


def reporting_eval_callback(report: bool, **eval_kwargs):
    """SB3's EvalCallback (``eval_kwargs``: its arguments, ``log_path`` among them) that, with
    ``report``, prints `evaluation_line` after every evaluation; "new best" is EvalCallback's own
    test (a mean return above every earlier one), the one that calls ``callback_on_new_best``.
    Its ``eval_time_s`` sums the wall time of the evaluations."""
    from stable_baselines3.common.callbacks import EvalCallback
    from tqdm import tqdm

    class ReportingEvalCallback(EvalCallback):
        eval_time_s = 0.0

        def _on_step(self) -> bool:
            evaluates = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            best, start = self.best_mean_reward, time.perf_counter()
            go_on = super()._on_step()
            if evaluates:
                self.eval_time_s += time.perf_counter() - start
            if evaluates and report:
                tqdm.write(evaluation_line(self.num_timesteps, self.evaluations_results[-1], self._is_success_buffer,
                                           self.best_mean_reward > best))
            return go_on

    return ReportingEvalCallback(**eval_kwargs)
