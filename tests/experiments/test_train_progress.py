"""cartdock train while it trains: evaluations spread over the run and printed, a progress bar, and an
--out that already holds a run refused unless --force."""

import argparse
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import dock_env
from experiments import cli
from experiments.training import TrainConfig, add_train_arguments, train

SMALL = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "eval_episodes": 1, "checkpoint_freq": 0,
         "net_arch": (16, 16)}
SMALL_ARGV = ["--n-envs", "2", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1", "--eval-episodes", "1",
              "--checkpoint-freq", "0", "--net-arch", "16,16"]


def test_the_evaluation_interval_is_a_tenth_of_the_run_unless_given():
    assert TrainConfig(timesteps=2048).eval_interval == 204
    assert TrainConfig(timesteps=5).eval_interval == 1
    assert TrainConfig().eval_interval == 100_000
    assert TrainConfig(timesteps=2048, eval_freq=512).eval_interval == 512
    assert TrainConfig(timesteps=2048, eval_freq=0).eval_interval == 0
    with pytest.raises(ValueError, match="TrainConfig.eval_freq must be an int >= 0 or None"):
        TrainConfig(eval_freq=-1)


def test_a_short_run_evaluates_ten_times_and_prints_each_evaluation(tmp_path, capsys):
    """2048 steps of 2 envs: an evaluation every 204 steps (102 steps of the two envs), 10 in all."""
    record = train(TrainConfig(timesteps=2048, **SMALL), tmp_path / "run")
    assert record["eval_interval"] == 204 and 0 < record["eval_time_s"] < record["wall_time_s"]
    with np.load(tmp_path / "run" / "eval" / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [204 * k for k in range(1, 11)]
        successes, rewards = data["successes"], data["results"]
    assert (tmp_path / "run" / "best" / "best_model.zip").is_file()
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("eval at ")]
    assert len(lines) == 10
    for k, line in enumerate(lines):
        docked = int(successes[k].sum())
        assert line.startswith(f"eval at {204 * (k + 1)} steps: success {100 * docked:.0f} % ({docked}/1), "
                               f"reward {rewards[k].mean():.2f} +- 0.00")
    assert lines[0].endswith(", new best")  # the first evaluation is always the best so far
    best = -np.inf
    for line, reward in zip(lines, rewards.mean(axis=1), strict=True):
        assert line.endswith(", new best") == (reward > best)
        best = max(best, reward)


def _previous_run(out):
    """An --out holding a previous run's outputs (placeholders) beside a file of the user's."""
    for name in ("model.zip", "model.json", "train.json", "best/best_model.zip", "eval/evaluations.npz",
                 "checkpoints/model_64_steps.zip", "logs/progress.csv"):
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text("previous run")
    (out / "notes.txt").write_text("mine")


def test_an_out_holding_a_previous_run_is_refused_before_anything_is_written(tmp_path, capsys):
    _previous_run(tmp_path)
    before = {p: p.read_text() for p in tmp_path.rglob("*") if p.is_file()}
    assert cli.main(["train", "--out", str(tmp_path), "--timesteps", "128", *SMALL_ARGV]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"cartdock: error: {tmp_path} holds a previous training run (model.zip, model.json, train.json, "
                   "best/, eval/, checkpoints/, logs/); use another --out, or --force to delete those and train again")
    assert {p: p.read_text() for p in tmp_path.rglob("*") if p.is_file()} == before
    with pytest.raises(ValueError, match="holds a previous training run"):
        train(TrainConfig(timesteps=128, **SMALL), tmp_path)


def test_force_deletes_exactly_the_previous_runs_outputs(tmp_path, capsys):
    _previous_run(tmp_path)
    assert cli.main(["train", "--out", str(tmp_path), "--timesteps", "128", "--eval-freq", "0", "--force",
                     *SMALL_ARGV]) == 0
    assert not any((tmp_path / name).exists() for name in ("best", "eval", "checkpoints"))  # no evaluation this time
    assert not (tmp_path / "logs" / "progress.csv").read_text().startswith("previous run")
    assert zipfile.is_zipfile(tmp_path / "model.zip")
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert "trained 128 steps" in capsys.readouterr().out


def test_the_progress_bar_shows_on_stderr_unless_no_progress(tmp_path, capsys):
    argv = ["train", "--timesteps", "128", "--eval-freq", "0", *SMALL_ARGV]
    assert cli.main([*argv, "--out", str(tmp_path / "bar")]) == 0
    err = capsys.readouterr().err
    assert "train:" in err and "/128" in err
    assert cli.main([*argv, "--out", str(tmp_path / "quiet"), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_the_observation_help_reads_the_estimate_size_from_the_env():
    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    size = gym.make(dock_env.ENV_ID, observation="estimate", localizer=None).observation_space.shape[0]
    assert f"estimate ({size} floats in {dock_env.ENV_ID})" in " ".join(parser.format_help().split())
