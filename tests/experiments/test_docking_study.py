"""``cartdock docking``: its trial list (paired retries off and on), its summary against hand-counted
cells, its registration, its docs table and a small end-to-end run."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from experiments import studies
from experiments.cli import main
from experiments.reporting import docs_tables
from experiments.studies.docking import docking_trials, summarize, table


def test_trials_pair_retries_off_and_on():
    """paper set, 1 start, 1 rep: 4 scenarios x 2 methods = 8 trials per retry setting, each with its
    twin on the same seed; the ids differ by the docking parameters only."""
    specs = docking_trials(["paper"], ["gr/pid", "cl/graceful"], [0, 3], reps=1, starts=1)
    assert len(specs) == 16
    off, on = specs[:8], specs[8:]
    assert {s.docking for s in off} == {"max_retries=0"} and {s.docking for s in on} == {"max_retries=3"}
    assert [s.seed for s in off] == [s.seed for s in on]
    assert [s.trial_id.replace("max_retries0", "max_retries3") for s in off] == [s.trial_id for s in on]
    assert all(s.prior for s in specs) and {(s.localizer, s.controller) for s in off} == {("gr", "pid"),
                                                                                         ("cl", "graceful")}


def test_realism_set_leaves_the_learned_policies_out():
    """The shipped policy refuses the 'paper' profile's 5 Hz loop: only PID's 4 trials remain."""
    specs = docking_trials(["realism"], ["gr/ppo", "gr/pid"], [0], reps=1, starts=1)
    assert [(s.controller, s.profile) for s in specs] == [("pid", "paper")] * 4


def test_trials_refuse_bad_choices():
    with pytest.raises(ValueError, match="unknown trial set.*valid: paper, realism, robustness"):
        docking_trials(["papers"], ["gr/pid"], [0])
    with pytest.raises(ValueError, match="retries must be ints >= 0"):
        docking_trials(["paper"], ["gr/pid"], [-1])


def _rows(**columns) -> pd.DataFrame:
    n = len(columns["success"])
    base = {"condition": ["paper"] * n, "profile": ["ideal"] * n, "localizer": ["gr"] * n, "controller": ["pid"] * n,
            "docking": ["max_retries=3"] * n}
    return pd.DataFrame({**base, **columns})


def test_summary_counts_by_hand():
    """Four trials: docked at once (8 s), docked by a retry costing 9 s (17 s), docked by two retries
    costing 10 s each (28 s), and a collision: 3/4, 6 attempts / 3 successes = 2.0, 2 docked by a
    retry, median retry cost of the retried trials median(9, 10) = 9.5 s, median time to dock 17 s."""
    trials = _rows(success=[True, True, True, False], first_success=[True, False, False, False],
                   attempts=[1, 2, 3, 0], retry_cost_s=[math.nan, 9.0, 10.0, math.nan],
                   dock_time_s=[8.0, 17.0, 28.0, 3.0], failure_reason=["", "", "", "collision"])
    cell = summarize(trials)["cells"]["paper"]["gr/pid"]["3"]
    assert (cell["n"], cell["successes"], cell["first_successes"]) == (4, 3, 1)
    assert cell["attempts_per_success"] == pytest.approx(2.0)
    assert (cell["retried"], cell["docked_by_retry"]) == (2, 2)
    assert cell["retry_cost_s_median"] == pytest.approx(9.5)
    assert cell["dock_time_s_median"] == pytest.approx(17.0)
    assert cell["failures"] == {"collision": 1}
    assert cell["wilson_low"] < 0.75 < cell["wilson_high"]


def test_summary_sets_and_targets():
    """A robustness trial (condition) and a realism trial (profile 'paper') land in their sets; the
    realism target needs every trial (1/1 met), the robustness one 99.5 % (0/1 not met)."""
    trials = _rows(condition=["robustness", "paper"], profile=["ideal", "paper"], success=[False, True],
                   first_success=[False, True], attempts=[4, 1], retry_cost_s=[8.0, math.nan],
                   dock_time_s=[40.0, 8.0], failure_reason=["out_of_tolerance", ""])
    summary = summarize(trials)
    assert summary["sets"] == ["realism", "robustness"]
    met = {(t["set"], t["method"]): t["met"] for t in summary["targets"]}
    assert met == {("robustness", "gr/pid"): False, ("realism", "gr/pid"): True}
    head, rows = table(summary)
    assert rows[1][-1] == "out of tolerance 1" and head[3] == "success (Wilson 95 %)"


def test_registered_with_a_light_help():
    assert studies.catalog()["docking"].startswith("the docking behaviour")
    assert studies.get("docking").name == "docking"


def test_quick_paper_set_end_to_end(tmp_path):
    """8 trials (GR + PID, paper set, one start and repetition, retries off and on): all docked at
    the first approach; the docs table renders from the folder, stamped with its command."""
    out = tmp_path / "docking"
    assert main(["docking", "--out", str(out), "--quick", "--sets", "paper", "--methods", "gr/pid", "--jobs", "1",
                 "--no-progress"]) == 0
    summary = json.loads((out / "docking.json").read_text())
    for r in ("0", "3"):
        cell = summary["cells"]["paper"]["gr/pid"][r]
        assert (cell["successes"], cell["n"], cell["first_successes"]) == (4, 4, 4)
    trials = pd.read_csv(out / "trials.csv")
    assert {"attempts", "failure_reason", "retry_cost_s", "dock_time_s"} <= set(trials.columns)
    assert (out / "figures" / "docking_success.png").is_file()
    text = docs_tables.render("docking", out)
    assert "cartdock docking --quick --sets paper --methods gr/pid --retries 0,3 --n 1" in text
    assert "| paper | gr/pid | 3 |" in text
