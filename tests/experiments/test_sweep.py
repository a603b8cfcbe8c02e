"""cartdock sweep: grid files, the trial list and its seeds, resuming, the envelope and its figures."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from experiments import cli
from experiments.reporting import report
from experiments.runner.spec import TrialSpec
from experiments.runner.trial import run_one
from experiments.studies.sweep.envelope import FIGURES, docking_region
from experiments.studies.sweep.grid import DEFAULT_GRID, QUICK_GRID, grid_from_dict, load_grid

TINY = {"methods": ["gr/pid", "oracle/pid"], "scenarios": ["SC"], "start_y_mm": [-50, 50], "start_yaw_deg": [0],
        "start_distance_m": [1.0, 1.36]}


def _write(tmp_path, grid: dict, name: str = "tiny.json"):
    path = tmp_path / name
    path.write_text(json.dumps(grid))
    return path


def test_the_shipped_grids_load_and_name_distinct_trials():
    envelope, quick = load_grid(DEFAULT_GRID), load_grid(QUICK_GRID)
    trials = envelope.trials()
    assert len(trials) == 7 * 5 * 3 * 3 * 4 and len({t.trial_id for t in trials}) == len(trials)
    assert len(quick.trials()) == 12
    assert {t.start_distance for t in trials} == {1.0, 1.36, 1.8}


@pytest.mark.parametrize(("change", "named"), [
    ({"start_y": [0]}, "start_y"), ({"methods": ["gr"]}, "methods"), ({"methods": ["xx/pid"]}, "methods"),
    ({"methods": ["gr/nope"]}, "methods"), ({"scenarios": ["XX"]}, "scenarios"), ({"reps": 0}, "reps"),
    ({"profiles": ["dreamy"]}, "profiles"), ({"start_distance_m": [0]}, "start_distance_m"),
    ({"start_yaw_deg": ["a"]}, "start_yaw_deg"), ({"sample": 5, "start_y_mm": [1, 2, 3]}, "start_y_mm"),
])
def test_bad_grid_keys_are_refused_by_name(change, named):
    with pytest.raises(ValueError, match=named):
        grid_from_dict({**TINY, **change})


def test_a_grid_without_methods_or_of_another_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="'methods' is missing"):
        grid_from_dict({"scenarios": ["SC"]})
    with pytest.raises(ValueError, match="ends in .json"):
        load_grid(_write(tmp_path, TINY, "grid.txt"))


def test_a_yaml_grid_equals_its_json():
    yaml = pytest.importorskip("yaml")
    assert grid_from_dict(yaml.safe_load(yaml.safe_dump(TINY))) == grid_from_dict(TINY)


def test_seeds_are_paired_across_methods_and_the_default_distance_keeps_ids():
    trials = grid_from_dict(TINY).trials()
    by_start = {}
    for t in trials:
        by_start.setdefault((t.start_index, t.rep), set()).add(t.seed)
    assert all(len(seeds) == 1 for seeds in by_start.values())
    assert len({s for seeds in by_start.values() for s in seeds}) == len(by_start)
    default = TrialSpec("paper", "SC", "gr", "pid", 0, 0.05, 0.1, 0, 1)
    assert default.trial_id == "paper-SC-gr-pid-s0-r0"
    assert TrialSpec("paper", "SC", "gr", "pid", 0, 0.05, 0.1, 0, 1, start_distance=1.0).trial_id.endswith(
        "-d1000-s0-r0")


def test_a_sampled_grid_is_seeded():
    grid = {**TINY, "sample": 6, "start_y_mm": [-100, 100], "start_yaw_deg": [-10, 10]}
    a, b = grid_from_dict(grid).starts(), grid_from_dict(grid).starts()
    assert a == b and len(a) == 12 and all(abs(y) <= 0.1 and abs(yaw) <= math.radians(10) for _, y, yaw in a)
    assert grid_from_dict({**grid, "base_seed": 1}).starts() != a


def test_the_start_distance_reaches_the_env():
    near, far = (run_one(TrialSpec("sweep", "SC", "oracle", "pid", 0, 0.0, 0.0, 0, 3, start_distance=d))
                 for d in (1.0, 1.8))
    assert near["trajectory"]["x_mm"][0] == pytest.approx(far["trajectory"]["x_mm"][0] + 800, abs=1)
    assert near["row"]["start_distance_m"] == 1.0


def test_docking_region_is_the_largest_block_at_95_percent():
    k = np.array([[0, 9, 9], [9, 9, 9], [9, 9, 0]])
    n = np.full((3, 3), 9)
    assert docking_region(k, n) in ((slice(0, 2), slice(1, 3)), (slice(1, 3), slice(0, 2)))
    assert docking_region(np.zeros((2, 2), int), n[:2, :2]) is None


def test_a_sweep_writes_the_envelope_resumes_and_refuses_another_grid(tmp_path):
    out, grid = tmp_path / "run", _write(tmp_path, TINY)
    args = ["sweep", "--out", str(out), "--grid", str(grid), "--no-progress", "--jobs", "2"]
    assert cli.main(args) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 8 and set(trials["start_distance_m"]) == {1.0, 1.36}
    envelope = json.loads((out / "envelope.json").read_text())
    assert set(envelope["methods"]) == {"gr/pid", "oracle/pid"}
    for method in envelope["methods"].values():
        assert 0 <= method["wilson_low"] <= method["rate"] <= method["wilson_high"] <= 1
    assert "## Docking envelope" in (out / "report.md").read_text()
    for name in FIGURES.values():
        assert (out / "figures" / name).stat().st_size > 10_000
        assert name in report.FIGURE_CAPTIONS and name in (out / "report.md").read_text()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*.json")}
    assert cli.main(args) == 0  # resumes: nothing re-run
    assert mtimes == {p.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*.json")}
    other = _write(tmp_path, {**TINY, "start_y_mm": [0]}, "other.json")
    assert cli.main(["sweep", "--out", str(out), "--grid", str(other), "--no-progress"]) == 2
    assert cli.main(["sweep", "--out", str(out), "--grid", str(other), "--no-progress", "--force"]) == 0
    assert len(pd.read_csv(out / "trials.csv")) == 4


def test_bad_sweep_options_are_one_line_errors(tmp_path, capsys):
    grid = _write(tmp_path, {**TINY, "colour": "red"})
    assert cli.main(["sweep", "--out", str(tmp_path / "a"), "--grid", str(grid)]) == 2
    assert "unknown grid key(s) ['colour']" in capsys.readouterr().err
    assert cli.main(["sweep", "--out", str(tmp_path / "a"), "--quick", "--grid", str(grid)]) == 2
    assert cli.main(["sweep", "--out", str(tmp_path / "a"), "--quick", "--address", "x:1"]) == 2
    assert "needs the ray backend" in capsys.readouterr().err
