"""The certification study: n of the success-run test, its judging in order, the command end to end."""

import json
import math

import pandas as pd
import pytest

from dock_env import PAPER_START_OFFSETS
from experiments import studies
from experiments.cli import main
from experiments.studies import certify


@pytest.mark.parametrize("reliability, confidence, n", [(0.99, 0.95, 299), (0.95, 0.90, 45), (0.9, 0.5, 7),
                                                        (0.7, 0.5, 2)])
def test_n_is_the_least_run_of_successes_that_demonstrates_r_at_c(reliability, confidence, n):
    assert certify.required_repetitions(reliability, confidence) == n
    assert reliability ** n <= 1 - confidence < reliability ** (n - 1)  # the least such n


def test_an_exact_ratio_is_not_pushed_up_by_rounding():
    assert certify.required_repetitions(0.5, 0.75) == 2  # 0.5^2 = 1 - 0.75 exactly


@pytest.mark.parametrize("field, value", [("reliability", 1.0), ("reliability", 0.0), ("reliability", -0.5),
                                          ("confidence", 1.0), ("confidence", 0.0), ("confidence", float("nan")),
                                          ("confidence", "0.9"), ("reliability", True)])
def test_bad_levels_are_refused_naming_the_field(field, value):
    levels = {"reliability": 0.99, "confidence": 0.95, field: value}
    with pytest.raises(ValueError, match=field):
        certify.required_repetitions(**levels)


def test_bad_options_are_refused_before_the_folder_is_touched(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["certify", "--reliability", "1.5", "--out", str(out), "--no-progress"]) == 2
    assert "reliability" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="confidence"):
        studies.run("certify", out=out, confidence=0.0)
    with pytest.raises(ValueError, match="scenario"):
        studies.run("certify", out=out, scenario=["nowhere"])
    with pytest.raises(ValueError, match="LOCALIZER/CONTROLLER"):
        studies.run("certify", out=out, method=["gr"])
    assert not out.exists()


def test_repetitions_cycle_the_papers_starts_each_with_its_own_seed():
    specs = certify.certify_trials(["gr/pid", "oracle/pid"], ["SC", "TW"], 7, base_seed=3)
    assert len(specs) == 2 * 2 * 7
    first = [s for s in specs if s.localizer == "gr" and s.scenario == "SC"]
    assert [(s.start_y, s.start_yaw) for s in first] == [PAPER_START_OFFSETS[i % 3] for i in range(7)]
    assert len({s.seed for s in first}) == 7
    paired = [s for s in specs if s.localizer == "oracle" and s.scenario == "SC"]
    assert [s.seed for s in paired] == [s.seed for s in first]  # methods face the same repetitions


@pytest.mark.parametrize("successes, expected", [
    ([True] * 5, {"passed": True, "successes_before_failure": 5, "failure_position": None}),
    ([False, True, True], {"passed": False, "successes_before_failure": 0, "failure_position": 1}),
    ([True, True, True, False, True], {"passed": False, "successes_before_failure": 3, "failure_position": 4}),
])
def test_judge_stops_at_the_first_failure_in_order(successes, expected):
    assert certify.judge(successes) == expected


def _table(specs, failures: dict[int, dict]) -> pd.DataFrame:
    """Rows as trials.csv holds them, in reverse order (the judging follows the specs, not the table):
    every trial docks except those at the 0-based positions in ``failures``, with those columns."""
    rows = []
    for i, s in enumerate(specs):
        row = {"trial_id": s.trial_id, "scenario": s.scenario, "localizer": s.localizer, "controller": s.controller,
               "start_y_mm": s.start_y * 1000, "start_yaw_deg": math.degrees(s.start_yaw), "seed": s.seed,
               "success": True, "collided": False, "final_phase": "done", "x_err_mm": 1.0, "y_err_mm": -2.0,
               "yaw_err_deg": 0.3, "time_to_stop_s": 20.0}
        rows.append({**row, **failures.get(i, {})})
    return pd.DataFrame(rows[::-1])


def test_a_failure_at_position_k_fails_with_k_minus_1_successes_and_is_reported():
    specs = certify.certify_trials(["oracle/pid"], ["SC"], 7)  # R 0.9, C 0.5: n = 7
    crash = {"success": False, "collided": True, "final_phase": "approach", "y_err_mm": 80.0}
    table = _table(specs, {4: crash, 5: {"success": False}})  # position 5 (1-based) fails, so does 6
    summary = certify.summarize(table, specs, 0.9, 0.5)
    cell = summary["cells"]["oracle/pid"]["SC"]
    assert summary["n"] == 7 and summary["passed"] is False
    assert cell["passed"] is False and cell["successes_before_failure"] == 4 and cell["docked_of_all"] == 5
    failing = cell["failing_trial"]
    assert failing["trial_id"] == specs[4].trial_id and failing["position"] == 5
    y, yaw = PAPER_START_OFFSETS[4 % 3]
    assert (failing["start_y_mm"], failing["start_yaw_deg"]) == pytest.approx((y * 1000, math.degrees(yaw)))
    assert failing["outcome"] == "collision" and failing["y_err_mm"] == 80.0
    head, rows = certify.table(summary)
    assert rows[0][:5] == ["oracle/pid", "SC", "FAIL", "4", "5/7"] and specs[4].trial_id in rows[0][5]


def test_all_successes_pass_and_a_short_table_is_refused():
    specs = certify.certify_trials(["oracle/pid"], ["SC", "SW"], 7)
    summary = certify.summarize(_table(specs, {}), specs, 0.9, 0.5)
    assert summary["passed"] is True
    assert all(c == {"passed": True, "successes_before_failure": 7, "docked_of_all": 7, "failing_trial": None}
               for c in summary["cells"]["oracle/pid"].values())
    with pytest.raises(ValueError, match="lacks 1 trial"):
        certify.summarize(_table(specs, {}).iloc[1:], specs, 0.9, 0.5)


def test_a_small_certification_end_to_end(tmp_path):
    out = tmp_path / "certify"
    summary = studies.run("certify", out=out, reliability=0.7, confidence=0.5, scenario=["SC"],
                          method=["oracle/pid"])
    assert summary["n"] == 2 and set(summary["cells"]) == {"oracle/pid"}
    saved = json.loads((out / "certify.json").read_text())
    assert saved["n"] == 2 and saved["reliability"] == 0.7 and saved["confidence"] == 0.5
    assert saved["cells"]["oracle/pid"]["SC"] == {"passed": True, "successes_before_failure": 2, "docked_of_all": 2,
                                                 "failing_trial": None}  # seeded: the oracle docks both
    assert len(pd.read_csv(out / "trials.csv")) == 2
    assert "= 2 sequential successes" in (out / "certify.md").read_text()
    assert "ASTM F3499-21" in (out / "report.md").read_text()
    assert "| oracle/pid | SC | PASS | 2 | 2/2 | - |" in studies.get("certify").headline(summary)
