"""The ray backend: the same rows as the local pool, Ctrl-C and resuming, a two-node cluster, no Ray, a
worker or the cluster lost mid-run."""

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from experiments import cli
from experiments.runner.backends import ray_tasks as ray_backend
from experiments.runner.run import batches, run_trials
from experiments.studies.sweep.grid import grid_from_dict

ROOT = Path(__file__).resolve().parents[2]
GRID = {"methods": ["gr/pid", "cl/pid"], "scenarios": ["SC", "DC"], "start_y_mm": [-80, 80], "start_yaw_deg": [-8, 8],
        "start_distance_m": [1.2]}
WALL_CLOCK = ["loc_ms_median"]  # the one column that is measured, not simulated


def _rows(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "trials.csv").drop(columns=WALL_CLOCK)


def _small_specs(n: int = 8):
    return grid_from_dict(GRID).trials()[:n]


def test_without_ray_the_backend_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert cli.main(["sweep", "--quick", "--out", str(tmp_path / "x"), "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"cartdock: error: {ray_backend.INSTALL_HINT}" and "pip install -e '.[ray]'" in err
    assert not (tmp_path / "x" / "manifest.json").exists()


def test_batches_cover_every_trial_once():
    assert ray_backend.batch_size(1000, 2) == ray_backend.MAX_BATCH and ray_backend.batch_size(5, 2) == 1
    items = list(range(23))
    assert [x for b in batches(items, 4) for x in b] == items


def test_local_and_ray_give_the_same_rows_whatever_the_workers(ray_instance, tmp_path, monkeypatch):
    specs = _small_specs()
    run_trials(specs, tmp_path / "serial", jobs=1, progress=False)
    run_trials(specs, tmp_path / "pool", jobs=2, progress=False)
    run_trials(specs, tmp_path / "ray", jobs=2, progress=False, backend="ray")
    monkeypatch.setattr(ray_backend, "MAX_BATCH", 1)  # one trial per task: other batches, other placement
    run_trials(specs, tmp_path / "ray1", jobs=1, progress=False, backend="ray")
    reference = _rows(tmp_path / "serial")
    assert len(reference) == len(specs) and reference["success"].any()
    for name in ("pool", "ray", "ray1"):
        pd.testing.assert_frame_equal(_rows(tmp_path / name), reference)
    traj = [pd.read_csv(tmp_path / name / "trajectories.csv") for name in ("serial", "ray")]
    pd.testing.assert_frame_equal(*traj)
    assert ray_instance.is_initialized()  # a running instance is used, and left running


def test_a_failing_trial_on_ray_raises_and_leaves_no_partial_file(ray_instance, tmp_path):
    good = _small_specs(2)
    bad = [type(good[0])(**{**good[0].__dict__, "controller_path": str(tmp_path / "missing.zip"),
                            "controller": "ppo", "rep": 9})]
    with pytest.raises(Exception, match="missing"):
        run_trials(good + bad, tmp_path / "run", jobs=2, progress=False, backend="ray")
    assert not list((tmp_path / "run").rglob("*.tmp"))


def test_a_worker_killed_mid_run_costs_a_retry_not_a_trial(ray_instance, tmp_path, monkeypatch):
    """The worker running the fifth trial dies (SIGKILL) the first time: Ray runs that task again on
    another worker, and every trial is saved with the local pool's row."""
    specs = _small_specs()
    marker, victim, run_batch = tmp_path / "killed", specs[4].trial_id, ray_backend.run_batch

    def run_batch_dying_once(batch):  # pickled by value: the workers never import this module
        if victim in {spec.trial_id for spec in batch} and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return run_batch(batch)

    monkeypatch.setattr(ray_backend, "run_batch", run_batch_dying_once)
    monkeypatch.setattr(ray_backend, "MAX_BATCH", 1)  # eight tasks, four in flight: the kill is mid-run
    run_trials(specs, tmp_path / "ray", jobs=2, progress=False, backend="ray")
    assert marker.exists()
    run_trials(specs, tmp_path / "local", jobs=1, progress=False)
    pd.testing.assert_frame_equal(_rows(tmp_path / "ray"), _rows(tmp_path / "local"))


def test_an_address_where_no_cluster_answers_is_one_line_at_once(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{probe.getsockname()[1]}"
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "sweep", "--quick", "--out", str(tmp_path / "x"),
                           "--no-progress", "--backend", "ray", "--address", address],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)  # a process with no Ray running
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip().splitlines()[-1]
    assert err.startswith(f"cartdock: error: no Ray cluster answers at {address}") and "Traceback" not in proc.stderr
    assert not list((tmp_path / "x").glob("trials/*.json"))


def _children(pid: int) -> list[int]:
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir() for c in (task / "children").read_text().split()]


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the raylet through /proc")
def test_a_ray_sweep_whose_instance_dies_ends_with_one_line_and_keeps_its_trials(tmp_path):
    """The local instance's raylet is killed (as ``ray stop`` would) after a few trials: the sweep
    ends with one message and exit status 1, every saved trial complete, and the same command resumes."""
    pytest.importorskip("ray")
    out, grid, proc = _sweep_until(tmp_path, saved=2)
    try:
        raylets = [pid for pid in _children(proc.pid) if b"raylet" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        assert raylets
        for pid in raylets:
            os.kill(pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("cartdock: error: the Ray cluster lost a batch of trials") and "re-run" in last
    files = list((out / "trials").glob("*.json"))
    assert 2 <= len(files) < 16 and not list(out.rglob("*.tmp"))
    for path in files:
        assert json.loads(path.read_text())["row"]["trial_id"] == path.stem
    assert json.loads((out / "manifest.json").read_text())["runs"][-1]["status"] == "failed"
    done = subprocess.run(_sweep_cmd(out, grid), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"ran {16 - len(files)} of 16 trials" in done.stdout


def _sweep_cmd(out: Path, grid: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", "sweep", "--out", str(out), "--grid", str(grid),
            "--no-progress", "--backend", "ray", *extra]


def _sweep_until(tmp_path: Path, saved: int) -> tuple[Path, Path, subprocess.Popen]:
    """A Ray sweep of `GRID` (16 trials) started in its own session, returned once ``saved`` trials
    are saved: (its folder, its grid file, the process)."""
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps(GRID))
    out = tmp_path / "run"
    proc = subprocess.Popen(_sweep_cmd(out, grid), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while len(list((out / "trials").glob("*.json"))) < saved:
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f"the sweep saved fewer than {saved} trials: {proc.communicate()}")
        time.sleep(0.05)
    return out, grid, proc


def test_a_ray_sweep_stopped_by_ctrl_c_resumes_without_rerunning(tmp_path):
    pytest.importorskip("ray")
    out, grid, proc = _sweep_until(tmp_path, saved=4)
    try:
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "trials saved in" in stderr.strip().splitlines()[-1]
    assert not list(out.rglob("*.tmp"))
    files = list((out / "trials").glob("*.json"))
    assert 4 <= len(files) < 16
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in files}
    for path in files:
        assert json.loads(path.read_text())["row"]["trial_id"] == path.stem
    done = subprocess.run(_sweep_cmd(out, grid), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"ran {16 - len(files)} of 16 trials" in done.stdout
    assert all((out / "trials" / name).stat().st_mtime_ns == mtime for name, (mtime, _) in before.items())
    assert len(pd.read_csv(out / "trials.csv")) == 16
    runs = json.loads((out / "manifest.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["interrupted", "done"] and {r["backend"] for r in runs} == {"ray"}


CLUSTER_SCRIPT = """
import sys
from ray.cluster_utils import Cluster
from experiments import cli
store = 100 * 1024 ** 2
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": store,
                                                          "include_dashboard": False})
cluster.add_node(num_cpus=1, object_store_memory=store)
cluster.wait_for_nodes()
try:
    code = cli.main(["sweep", "--out", sys.argv[1], "--grid", sys.argv[2], "--no-progress", "--backend", "ray",
                     "--address", cluster.address])
finally:
    cluster.shutdown()
sys.exit(code)
"""


def test_a_two_node_cluster_runs_a_sweep_with_the_local_rows(tmp_path):
    pytest.importorskip("ray")
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({**GRID, "scenarios": ["DC"]}))  # 8 trials, spread over both nodes
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(CLUSTER_SCRIPT), str(tmp_path / "cluster"),
                           str(grid)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert cli.main(["sweep", "--out", str(tmp_path / "local"), "--grid", str(grid), "--no-progress"]) == 0
    pd.testing.assert_frame_equal(_rows(tmp_path / "cluster"), _rows(tmp_path / "local"))
