import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from experiments import cli, studies
from experiments.runner.conditions import build_trials
from experiments.runner.run import run_trials
from experiments.runner.spec import trial_seed

TIMING = ["loc_ms_median"]  # wall-clock time: the only column allowed to differ between runs


def _oracle_specs(reps=1):
    return build_trials(localizers=["oracle"], controllers_=["pid", "pid+ekf"], reps=reps)


def test_protocol_is_the_papers_72_trials():
    # paper V-A: 3 start poses x 3 repetitions x 4 scenarios, for each of GR and CL = 72 attempts
    specs = build_trials(localizers=["gr", "cl"])
    assert len(specs) == 72 and len({s.trial_id for s in specs}) == 72
    gr = [s for s in specs if s.localizer == "gr"]
    assert len(gr) == 36
    offsets = sorted({(round(s.start_y * 1000), round(math.degrees(s.start_yaw))) for s in gr})
    assert offsets == [(-50, -10), (0, 0), (50, 10)]
    # paired design: GR and CL face the same seed for the same scenario, start and repetition
    by_key = {(s.scenario, s.start_index, s.rep, s.localizer): s.seed for s in specs}
    assert all(by_key[(sc, k, r, "gr")] == by_key[(sc, k, r, "cl")] for sc, k, r, _ in by_key)
    assert len({s.seed for s in gr}) == 36


def test_seeds_come_from_seed_sequence_and_depend_on_base_seed():
    assert trial_seed(0, "paper", "SC", 0, 0) != trial_seed(1, "paper", "SC", 0, 0)
    assert trial_seed(0, "paper", "SC", 0, 0) != trial_seed(0, "paper", "SW", 0, 0)
    assert trial_seed(0, "paper", "SC", 0, 1) == trial_seed(0, "paper", "SC", 0, 1)


def test_serial_and_parallel_runs_write_identical_tables(tmp_path):
    specs = _oracle_specs()
    serial = run_trials(specs, tmp_path / "serial", jobs=1, progress=False)
    run_trials(specs, tmp_path / "parallel", jobs=2, progress=False)
    assert (tmp_path / "serial/trajectories.csv").read_bytes() == (tmp_path / "parallel/trajectories.csv").read_bytes()
    a = pd.read_csv(tmp_path / "serial/trials.csv").drop(columns=TIMING)
    b = pd.read_csv(tmp_path / "parallel/trials.csv").drop(columns=TIMING)
    pd.testing.assert_frame_equal(a, b)
    assert len(serial) == len(specs) and serial["success"].all()


def test_resume_skips_finished_trials(tmp_path, monkeypatch):
    specs = _oracle_specs()
    run_trials(specs[:5], tmp_path, progress=False)
    first = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "trials").iterdir()}
    ran = []
    import experiments.runner.run as runner

    real = runner.run_one
    monkeypatch.setattr(runner, "run_one", lambda spec: ran.append(spec.trial_id) or real(spec))
    table = run_trials(specs, tmp_path, progress=False)
    assert sorted(ran) == sorted(s.trial_id for s in specs[5:])
    assert all((tmp_path / "trials" / n).stat().st_mtime_ns == t for n, t in first.items())
    assert len(table) == len(specs)


def test_a_run_killed_midway_leaves_no_corrupt_file_and_resumes(tmp_path):
    code = ("from experiments.runner.conditions import build_trials\nfrom experiments.runner.run import run_trials\n"
            f"run_trials(build_trials(localizers=['oracle'], controllers_=['pid'], reps=6), r'{tmp_path}', "
            "progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((tmp_path / "trials").glob("*.json"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    written = list((tmp_path / "trials").glob("*.json"))
    assert 3 <= len(written) < 72
    for path in written:  # every visible file is complete
        json.loads(path.read_text())
    assert not (tmp_path / "trials.csv").exists()
    table = run_trials(build_trials(localizers=["oracle"], controllers_=["pid"], reps=6), tmp_path,
                       progress=False)
    assert len(table) == 72 and table["success"].all()


def test_reduced_paper_protocol_end_to_end(tmp_path):
    summary = studies.run("paper", out=tmp_path, quick=True, jobs=2)
    trials = pd.read_csv(tmp_path / "trials.csv")
    assert len(trials) == 16 and set(trials["localizer"]) == {"gr", "cl"}
    for column in ["scenario", "localizer", "controller", "start_y_mm", "start_yaw_deg", "rep", "seed", "success",
                   "collided", "x_err_mm", "y_err_mm", "yaw_err_deg", "steps", "loc_ms_median"]:
        assert column in trials.columns
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(on_disk["success_rate"]) == {"gr", "cl"}
    assert on_disk["success_rate"] == summary["success_rate"]
    # the paper's headline: GR docks in every scenario
    assert all(rate == 1.0 for rate in on_disk["success_rate"]["gr"].values())
    assert {p.name for p in (tmp_path / "figures").iterdir()} >= {"success_rates.png", "error_boxplots.png"}
    assert (tmp_path / "report.html").stat().st_size > 10_000
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["git_commit"] and manifest["versions"]["pymunk"].startswith("7")


@pytest.mark.parametrize("argv, message", [
    (["paper", "--reps", "0"], "positive integer"),
    (["paper", "--jobs", "two"], "positive integer"),
    (["paper", "--localizer", "icp"], "unknown localizer 'icp'; valid: oracle, gr, gr_faithful, cl"),
    (["paper", "--controller", "mpc"], "unknown controller 'mpc'"),
    (["paper", "--controller", "pid+kalman"], "unknown filter 'kalman'"),
    (["demo", "--scenario", "XX"], "unknown scenario 'XX'; valid: SC, SW, DC, TW, random"),
])
def test_bad_cli_arguments_give_a_clear_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_protocol_arguments_raise_value_error(tmp_path):
    with pytest.raises(ValueError, match="valid: SC, SW, DC, TW, random"):
        build_trials(scenarios=["XX"])
    with pytest.raises(ValueError, match="reps"):
        build_trials(reps=0)
    with pytest.raises(ValueError, match="jobs"):
        run_trials(_oracle_specs(), Path(tmp_path), jobs=0)


def test_a_learned_controllers_policy_path_reaches_the_trial():
    from experiments.runner.trial import run_one

    spec = build_trials(localizers=["oracle"], controllers_=["ppo"], reps=1,
                        controller_paths={"ppo": "/no/such/policy.zip"})[0]
    assert spec.controller_path == "/no/such/policy.zip"
    with pytest.raises(FileNotFoundError, match="/no/such/policy"):
        run_one(spec)


def test_a_pool_of_learned_trials_runs_after_the_parent_used_torch_threads(tmp_path):
    """Forked workers inheriting a parent's torch thread pool once hung at their first policy step."""
    code = ("import torch; torch.set_num_threads(2); (torch.ones(400, 400) @ torch.ones(400, 400)).sum(); "
            "from experiments.runner.conditions import build_trials; from experiments.runner.run import run_trials; "
            "specs = build_trials(localizers=['oracle'], controllers_=['ppo'], scenarios=['SC', 'DC'], reps=2, "
            "starts=1); "
            f"print(int(run_trials(specs, {str(tmp_path)!r}, jobs=2, progress=False)['success'].sum()))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.strip() == "4"
