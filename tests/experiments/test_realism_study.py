"""The realism study (experiments.studies.realism, ``cartdock realism``)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from dock_env.realism import PROFILES
from experiments import cli
from experiments.reporting.report import FIGURE_CAPTIONS
from experiments.runner.conditions import build_trials
from experiments.runner.run import run_trials
from experiments.studies.consistency import consistency_table, nees_band
from experiments.studies.estimators import estimator_table
from experiments.studies.realism import (
    DESKEW_PROFILES,
    PRIOR_LOCALIZERS,
    REALISM_CONTROLLERS,
    REALISM_LOCALIZERS,
    realism_table,
    realism_trials,
    variants,
)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("realism")
    assert cli.main(["realism", "--out", str(out), "--quick", "--jobs", "2", "--no-progress"]) == 0
    return out


def test_quick_study_writes_its_files(quick_run):
    for name in ("manifest.json", "trials.csv", "realism.csv", "report.html", "report.md",
                 "figures/realism_success.png", "figures/realism_errors.png", "summary_profile-ideal.json",
                 "summary_profile-paper.json", "summary_profile-paper-deskew.json", "estimators.csv",
                 "figures/estimators.png", "consistency.csv", "figures/consistency.png"):
        assert (quick_run / name).stat().st_size > 0, name
    assert not (quick_run / "summary.json").exists()  # the paper profile is not the paper condition
    table = pd.read_csv(quick_run / "realism.csv")
    arms = len(REALISM_LOCALIZERS) + len(PRIOR_LOCALIZERS)  # gr also runs with the prior, as gr+prior
    assert len(table) == len(variants()) * arms * len(REALISM_CONTROLLERS)
    assert set(table["localizer"]) == {*REALISM_LOCALIZERS, "gr+prior"}
    assert set(table.loc[table["deskew"], "profile"]) == set(DESKEW_PROFILES)
    html = (quick_run / "report.html").read_text()
    assert "Realism profiles" in html and "pid+ukf_scale" in html
    for name in ("realism_success.png", "realism_errors.png"):
        assert name in FIGURE_CAPTIONS and name in html


def test_ideal_profile_rows_equal_the_paper_protocols_rows(quick_run, tmp_path):
    """The profile machinery changes nothing by default: the same trials run by the paper protocol
    give the very same rows (bar the wall-clock column)."""
    paper = build_trials(localizers=("gr", "cl"), controllers_=("pid", "pid+ekf"), scenarios=("SC",), reps=1,
                         starts=1)
    ours = pd.read_csv(quick_run / "trials.csv").set_index("trial_id")
    run_trials(paper, tmp_path, progress=False)
    theirs = pd.read_csv(tmp_path / "trials.csv").set_index("trial_id")
    assert set(theirs.index) <= set(ours.index)
    columns = [c for c in theirs.columns if c != "loc_ms_median"]
    pd.testing.assert_frame_equal(ours.loc[theirs.index, columns], theirs[columns],
                                  check_dtype=False)  # a CSV column of 1.0s reads back as int
    assert (theirs["profile"] == "ideal").all() and not theirs["deskew"].any()


def test_trial_list():
    specs = realism_trials()
    per_variant = 4 * 3 * 3 * (len(REALISM_LOCALIZERS) + 1) * len(REALISM_CONTROLLERS)  # the paper protocol
    assert len(specs) == len(variants()) * per_variant  # + 1: GR again with the prior
    with_prior = [s for s in specs if s.prior]
    assert {s.localizer for s in with_prior} == {"gr"}
    plain = {s.trial_id: s.seed for s in specs if not s.prior}
    assert all(plain[s.trial_id.replace("-prior", "")] == s.seed for s in with_prior)  # paired seeds
    assert len({s.trial_id for s in specs}) == len(specs)
    assert DESKEW_PROFILES == ("skew", "paper")  # the profiles whose scans rotate
    assert {(s.profile, s.deskew) for s in specs} == set(variants())
    assert len(variants()) == len(PROFILES) + len(DESKEW_PROFILES)
    ideal = [s for s in specs if s.profile == "ideal"]
    skew = {s.trial_id.replace("-skew", ""): s.seed for s in specs if s.profile == "skew" and not s.deskew}
    assert all(skew[s.trial_id] == s.seed for s in ideal)  # profiles replay the same seeds


def test_build_trials_checks_profile_and_deskew():
    with pytest.raises(ValueError, match="realism profile"):
        build_trials(profile="foggy")
    with pytest.raises(ValueError, match="deskew"):
        build_trials(deskew="yes")


def test_realism_table_maxima_are_over_docked_trials():
    rows = [{"profile": "ideal", "deskew": False, "localizer": "gr", "controller": "pid", "success": s,
             "x_err_mm": x, "y_err_mm": -y, "yaw_err_deg": yaw, "prior": False}
            for s, x, y, yaw in ((True, 3.0, 1.0, -0.5), (True, -4.0, 0.5, 0.2), (False, 900.0, 50.0, 9.0))]
    rows.append({**rows[2], "controller": "pid+ekf"})
    table = realism_table(pd.DataFrame(rows)).set_index("controller")
    assert table.loc["pid", ["n", "docked"]].tolist() == [3, 2]
    assert table.loc["pid", "success_pct"] == pytest.approx(200 / 3)
    assert table.loc["pid", ["max_abs_x_mm", "max_abs_y_mm", "max_abs_yaw_deg"]].tolist() == [4.0, 1.0, 0.5]
    assert table.loc["pid+ekf", "docked"] == 0 and math.isnan(table.loc["pid+ekf", "max_abs_x_mm"])
    with pytest.raises(ValueError, match="deskew"):
        realism_table(pd.DataFrame(rows).drop(columns="deskew"))


def test_the_estimator_table_counts_by_hand_and_pairs_each_estimator_with_raw_gr():
    def trial(controller, rep, success, x, prior=False):
        return {"profile": "paper", "deskew": True, "localizer": "gr", "controller": controller, "prior": prior,
                "scenario": "DC", "start_y_mm": 50.0, "start_yaw_deg": 10.0, "rep": rep, "success": success,
                "x_err_mm": x, "y_err_mm": 1.0, "yaw_err_deg": 0.1}

    rows = [trial("pid", 0, True, 30.0), trial("pid", 1, True, -10.0), trial("pid", 2, False, 90.0),
            trial("pid+ekf_far_end", 0, True, 4.0), trial("pid+ekf_far_end", 1, False, 80.0),
            trial("pid+ekf_far_end", 2, True, -2.0), trial("pid", 0, True, 5.0, prior=True),
            {**trial("pid", 0, True, 1.0), "localizer": "cl"}]  # CL's row is not GR's
    table = estimator_table(pd.DataFrame(rows)).set_index(["variant", "prior", "controller"])
    raw, mine = table.loc[("paper-deskew", False, "pid")], table.loc[("paper-deskew", False, "pid+ekf_far_end")]
    assert (raw["n"], raw["docked"], raw["lost_vs_raw"]) == (3, 2, 0)
    assert (raw["median_abs_x_mm"], raw["max_abs_x_mm"]) == (20.0, 30.0)  # |30|, |-10|: the docked ones
    assert (mine["docked"], mine["lost_vs_raw"]) == (2, 1)  # rep 1: raw docked it, this did not
    assert (mine["median_abs_x_mm"], mine["max_abs_x_mm"]) == (3.0, 4.0)
    assert table.loc[("paper-deskew", True, "pid"), "docked"] == 1
    assert len(table) == 3
    assert table["nees_mean"].isna().all()  # these rows carry no belief NEES


def test_the_estimator_table_averages_the_trials_nees():
    rows = [{"profile": "ideal", "deskew": False, "localizer": "gr", "controller": c, "prior": False,
             "scenario": "SC", "start_y_mm": 0.0, "start_yaw_deg": 0.0, "rep": rep, "success": True,
             "x_err_mm": 1.0, "y_err_mm": 1.0, "yaw_err_deg": 0.1, "belief_nees_mean": nees,
             "belief_nees_within_95": within}
            for c, rep, nees, within in (("pid", 0, float("nan"), float("nan")), ("pid+ekf", 0, 2.0, 1.0),
                                         ("pid+ekf", 1, 6.0, 0.8))]
    table = estimator_table(pd.DataFrame(rows)).set_index("controller")
    assert math.isnan(table.loc["pid", "nees_mean"])
    assert table.loc["pid+ekf", ["nees_mean", "nees_within_95"]].tolist() == pytest.approx([4.0, 0.9])


def test_the_consistency_table_weighs_each_trials_nees_by_its_estimates():
    def trial(rep, legs, legs_nees, far, far_nees, r1, localizer="gr"):
        return {"profile": "calibration", "deskew": False, "localizer": localizer, "controller": "pid",
                "prior": True, "rep": rep, "scan_count_legs": legs, "scan_nees_mean_legs": legs_nees,
                "scan_along_lag1_legs": r1, "scan_count_far_ends": far, "scan_nees_mean_far_ends": far_nees,
                "scan_along_lag1_far_ends": float("nan")}

    rows = [trial(0, 30, 2.0, 10, 40.0, 0.5), trial(1, 10, 6.0, 0, float("nan"), 0.7),
            trial(2, 5, 100.0, 5, 100.0, 0.0, localizer="cl")]  # CL's row is not GR's
    table = consistency_table(pd.DataFrame(rows)).set_index("evidence")
    legs, far = table.loc["legs"], table.loc["far_ends"]
    assert (legs["trials"], legs["scans"]) == (2, 40)
    assert legs["nees_mean"] == pytest.approx((30 * 2.0 + 10 * 6.0) / 40)  # 3.0
    assert legs["r1"] == pytest.approx(0.6)  # the median of 0.5 and 0.7
    # n_eff = 40 (1 - 0.6) / 1.6 = 10 estimates: chi2(30) / 10 at 2.5 % and 97.5 %
    assert (legs["band_low"], legs["band_high"]) == pytest.approx((16.791 / 10, 46.979 / 10), abs=1e-3)
    assert legs["verdict"] == "honest"
    assert (far["scans"], far["verdict"]) == (10, "over-confident")  # 40 against at most ~5.2
    assert table["variant"].tolist() == ["calibration", "calibration"]


def test_the_nees_band_narrows_with_independent_estimates_and_widens_with_correlated_ones():
    low, high = nees_band(1000, 0.0)
    assert low < 3 < high and high - low < 0.6
    wide_low, wide_high = nees_band(1000, 0.9)  # 1000 (0.1 / 1.9) = 53 effective estimates
    assert wide_low < low and wide_high > high
    assert nees_band(1000, -0.5) == (low, high)  # anticorrelation earns no credit
    with pytest.raises(ValueError, match="scan_count_legs"):
        consistency_table(pd.DataFrame([{"localizer": "gr"}]))


def test_the_help_names_the_default_controllers(capsys):
    """`cartdock realism --help` states the default controllers, which are REALISM_CONTROLLERS."""
    with pytest.raises(SystemExit):
        cli.main(["realism", "--help"])
    text = "".join(capsys.readouterr().out.split())  # argparse wraps the list anywhere, inside a name too
    assert "controllerlabels(default:" + ",".join(REALISM_CONTROLLERS) + ")" in text
