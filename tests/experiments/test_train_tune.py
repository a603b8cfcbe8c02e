"""cartdock train --tune: the search space, a small sweep on Ray Tune interrupted and restored, the best policy."""

import json
import os
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import controllers
from experiments import cli
from experiments.runner.run import StudyInterrupted
from experiments.training import TrainConfig, train
from experiments.training.tune_space import DEFAULT_SPACE, FIXED_FIELDS, load_space, space_from_dict
from experiments.training.tune_sweep import TUNE_HINT, run_tune

# a trial of the sweep: 4 rollouts of 2 envs x 64 steps per evaluation (of 1 episode)
BASE = TrainConfig(timesteps=512, n_envs=2, n_steps=64, batch_size=64, n_epochs=1, eval_freq=512, eval_episodes=1,
                   net_arch=(16, 16))
SHORT, LONG = 512, 2048  # the two trials' timesteps: the long one is still running when the short one has ended
SWEEP_SPACE = {"timesteps": [SHORT, LONG], "learning_rate": {"loguniform": [1e-4, 1e-3]}, "seed": 3}


def test_unknown_and_fixed_space_keys_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown search-space key\(s\) \['lr'\]; valid: .*learning_rate.*samples"):
        space_from_dict({"lr": [1e-3]})
    for fixed in FIXED_FIELDS:
        with pytest.raises(ValueError, match=rf"\['{fixed}'\] \({fixed}: fixed for every trial"):
            space_from_dict({fixed: [1, 2]})


@pytest.mark.parametrize("space, names", [
    ({"gamma": [0.9, 1.5]}, "'gamma': grid value 1.5 is refused: TrainConfig.gamma must be"),
    ({"n_steps": {"uniform": [64, 128]}}, "'n_steps' is an integer field"),
    ({"learning_rate": {"loguniform": [0.0, 1e-3]}}, "loguniform needs lo > 0"),
    ({"learning_rate": {"uniform": [1e-3, 1e-4]}}, "lo < hi"),
    ({"batch_size": {"randint": [0, 64]}}, "'batch_size': range end 0 is refused"),
    ({"ent_coef": {"normal": [0, 1]}}, "a distribution is one of {choice, uniform, loguniform, randint"),
    ({"net_arch": [[64, 64], [0]]}, "'net_arch': grid value [0] is refused"),
    ({"net_arch": 64}, "'net_arch': value must be a list"),
    ({"algo": {"choice": ["ppo", "a2c"]}}, "unknown algo 'a2c'"),
    ({"samples": 0}, "'samples' must be a positive integer"),
    ({"seed": []}, "a grid needs at least one value"),
])
def test_bad_space_values_name_the_key(space, names):
    with pytest.raises(ValueError) as error:
        space_from_dict(space)
    assert names in str(error.value)


def test_a_space_counts_its_trials_and_reads_back_from_its_record(tmp_path):
    data = {"seed": [0, 1, 2], "gamma": [0.98, 0.99], "net_arch": {"choice": [[32], [64, 64]]},
            "learning_rate": {"loguniform": [1e-4, 1e-3]}, "n_steps": {"randint": [64, 257]}, "ent_coef": 0.01,
            "scenarios": ["SC", "DC"], "samples": 2}
    space = space_from_dict(data)
    assert space.n_trials() == 2 * 3 * 2
    assert space.names == ("seed", "gamma", "net_arch", "learning_rate", "n_steps", "ent_coef", "scenarios")
    assert space.record() == data and space_from_dict(space.record()) == space
    (tmp_path / "space.json").write_text(json.dumps(data))
    assert load_space(tmp_path / "space.json") == space
    assert space_from_dict(DEFAULT_SPACE).n_trials() == 6


def test_tune_options_without_tune_and_a_bad_space_file_are_one_line_errors(tmp_path, capsys):
    (tmp_path / "space.json").write_text(json.dumps({"learning_rate": [1e-3], "nsteps": [64]}))
    cases = [(["--space", str(tmp_path / "space.json")], "--space: only with --tune"),
             (["--tune", "--space", str(tmp_path / "space.json")], "unknown search-space key(s) ['nsteps']"),
             (["--tune", "--eval-freq", "0"], "--tune needs 0 < eval_freq <= timesteps"),
             (["--tune", "--export", "x"], "--export and --throughput do not go with --tune")]
    for argv, message in cases:
        assert cli.main(["train", "--out", str(tmp_path / "out"), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("cartdock: error: ") and message in err and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_without_ray_tune_the_sweep_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert cli.main(["train", "--tune", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == f"cartdock: error: {TUNE_HINT}" and "pip install -e '.[ray]'" in TUNE_HINT
    assert not (tmp_path / "out").exists()


def test_a_resumed_training_goes_on_from_the_saved_timestep_count(tmp_path):
    """Evaluations every 128 steps: a run resumed from a 256-step policy evaluates at 384 and 512
    (a run from scratch would at 128, 256, 384, 512)."""
    config = replace(BASE, timesteps=256, eval_freq=128, eval_episodes=1)
    train(config, tmp_path / "first", verbose=False)
    record = train(replace(config, timesteps=512), tmp_path / "second", verbose=False,
                   resume=tmp_path / "first" / "model")
    with np.load(tmp_path / "second" / "eval" / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [384, 512]
    assert record["timesteps"] == 512 and record["resumed_from"] == str(tmp_path / "first" / "model")


def _results(trial_dir: Path) -> list[dict]:
    """Tune's own record of a trial's reports (one JSON line per report)."""
    return [json.loads(line) for line in (trial_dir / "result.json").read_text().splitlines()]


def _interrupt_when_the_long_trial_checkpointed(experiment: Path, stop: threading.Event) -> None:
    """SIGINT to this process (as Ctrl-C) once the long trial saved a checkpoint: the short trial
    ran before it (one trial at a time) and has ended."""
    while not stop.wait(0.1):
        if any(experiment.glob(f"run_trial_*timesteps={LONG}*/checkpoint_*")):
            os.kill(os.getpid(), signal.SIGINT)
            return


@pytest.fixture(scope="module")
def sweep(ray_instance, tmp_path_factory):
    """The two-trial sweep, one trial at a time: interrupted while the long trial runs, then run again."""
    out = tmp_path_factory.mktemp("tune")
    space = space_from_dict(SWEEP_SPACE, BASE)
    previous = signal.signal(signal.SIGINT, lambda *_: None)  # a late SIGINT must not stop pytest
    stop = threading.Event()
    watcher = threading.Thread(target=_interrupt_when_the_long_trial_checkpointed, args=(out / "tune", stop))
    watcher.start()
    try:
        with pytest.raises(StudyInterrupted) as interrupted:
            run_tune(out, BASE, space, jobs=1)
    finally:
        stop.set()
        watcher.join()
        signal.signal(signal.SIGINT, previous)
    short_dir = next((out / "tune").glob(f"run_trial_*timesteps={SHORT}*"))
    before = (short_dir / "result.json").read_text()
    long_before = _results(next((out / "tune").glob(f"run_trial_*timesteps={LONG}*")))
    record = run_tune(out, BASE, space, jobs=1)
    return out, record, interrupted.value, before, long_before


def test_an_interrupted_sweep_resumes_without_rerunning_finished_trials(sweep):
    out, record, interrupted, short_before, long_before = sweep
    assert (interrupted.saved, interrupted.total) == (1, 2) and "re-run the same command" in interrupted.message
    assert record["status"] == "done" and (record["trials"], record["finished"], record["errors"]) == (2, 2, 0)
    short_dir = next((out / "tune").glob(f"run_trial_*timesteps={SHORT}*"))
    assert (short_dir / "result.json").read_text() == short_before  # not one more report
    long_reports = _results(next((out / "tune").glob(f"run_trial_*timesteps={LONG}*")))
    steps = [r["timesteps"] for r in long_reports]
    # the long trial went on from the last checkpoint Tune had registered when the run stopped: its
    # latest, or (a SIGINT between the report and Tune's state snapshot) an earlier one or none; the
    # runs after the restore repeat no step and lose none, and the trial ends at LONG
    assert long_reports[:len(long_before)] == long_before and len(long_before) >= 1
    after = steps[len(long_before):]
    assert after == sorted(set(after)) and after[-1] == LONG
    assert after[0] <= long_before[-1]["timesteps"] + BASE.eval_freq
    assert sorted(set(steps)) == list(range(BASE.eval_freq, LONG + 1, BASE.eval_freq))


def test_trials_report_every_evaluation_and_the_table_holds_their_last(sweep):
    out, _, _, _, _ = sweep
    table = pd.read_csv(out / "tune_trials.csv")
    assert len(table) == 2 and set(table["status"]) == {"finished"} and sorted(table["rank"]) == [1, 2]
    short = table[table["timesteps"] == SHORT].iloc[0]  # the trial's config value
    assert sorted(table["eval_timesteps"]) == [SHORT, LONG]  # its last evaluation's count
    reports = _results(next((out / "tune").glob(f"run_trial_*timesteps={SHORT}*")))
    assert [r["timesteps"] for r in reports] == [BASE.eval_freq]  # SHORT / eval_freq evaluations
    last = reports[-1]
    for name in ("eval_success_rate", "eval_mean_reward", "eval_mean_length"):
        assert short[name] == pytest.approx(last[name])
    assert 0 <= last["eval_success_rate"] <= 1 and 0 < last["eval_mean_length"] <= 400
    assert np.isfinite(last["eval_mean_reward"])
    assert 1e-4 <= short["learning_rate"] <= 1e-3 and short["seed"] == 3


def test_the_best_policy_is_the_winning_trials_last_checkpoint_and_loads(sweep):
    out, record, _, _, _ = sweep
    # the winner, from Tune's records alone: highest success rate of the last evaluation, then return
    last = {d: _results(d)[-1] for d in (out / "tune").glob("run_trial_*")}
    score = {d: (r["eval_success_rate"], r["eval_mean_reward"]) for d, r in last.items()}
    winners = [d for d in score if score[d] == max(score.values())]
    policy = json.loads((out / "best_policy.json").read_text())
    winner = next(d for d in winners if last[d]["trial_id"] == policy["tune"]["trial_id"])
    params = json.loads((winner / "params.json").read_text())
    trained = policy["train_config"]
    assert {k: trained[k] for k in params} == params and trained["seed"] == 3
    assert policy["tune"]["eval_success_rate"] == last[winner]["eval_success_rate"]
    assert policy["tune_sweep"]["metric"] == "eval_success_rate"
    assert record["best"]["trial_id"] == policy["tune"]["trial_id"]
    newest = max(winner.glob("checkpoint_*"))
    assert (out / "best_policy.zip").read_bytes() == (newest / "policy.zip").read_bytes()
    env = gym.make("CartDock-v0", scenario="SC")
    obs, _ = env.reset(seed=0)
    action, _ = controllers.make("ppo", path=out / "best_policy").bind(env).predict(obs, episode_start=[True])
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_rerunning_a_finished_sweep_runs_nothing_and_another_space_is_refused(sweep, capsys):
    out, _, _, _, _ = sweep
    before = {p: p.read_text() for p in (out / "tune").glob("run_trial_*/result.json")}
    record = run_tune(out, BASE, space_from_dict(SWEEP_SPACE, BASE), jobs=1)
    assert record["finished"] == 2 and {p: p.read_text() for p in before} == before
    assert cli.main(["train", "--tune", "--out", str(out), "--timesteps", "512", "--eval-freq", "512"]) == 2
    assert "holds a sweep of another space, config or metric" in capsys.readouterr().err
