"""experiments.analysis.stats against a published worked example, independent computations and hand cases."""

import gc
import itertools
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from experiments.analysis import stats

# Montgomery, Design and Analysis of Experiments, Example 5.1 (battery design): life in hours for
# three plate materials at 15, 70 and 125 F, n = 4 per cell. Published ANOVA (Table 5.5):
# SS material 10683.72 (df 2), temperature 39118.72 (df 2), interaction 9613.78 (df 4),
# error 18230.75 (df 27, MSE 675.21); F 7.91, 28.97, 3.56.
BATTERY = {
    (1, 15): [130, 155, 74, 180], (1, 70): [34, 40, 80, 75], (1, 125): [20, 70, 82, 58],
    (2, 15): [150, 188, 159, 126], (2, 70): [136, 122, 106, 115], (2, 125): [25, 70, 58, 45],
    (3, 15): [138, 110, 168, 160], (3, 70): [174, 120, 150, 139], (3, 125): [96, 104, 82, 60],
}


def battery_trials() -> pd.DataFrame:
    """The battery data in the trials schema: material -> localizer, temperature -> scenario."""
    rows = []
    for (mat, temp), lives in BATTERY.items():
        for life in lives:
            rows.append({"scenario": f"T{temp}", "localizer": f"m{mat}", "success": True,
                         "x_err_mm": float(life), "y_err_mm": float(life), "yaw_err_deg": float(life)})
    return pd.DataFrame(rows)


def trials_from(cells: dict, success=True) -> pd.DataFrame:
    """cells: {(localizer, scenario): [y errors]}; x and yaw errors get the same values."""
    rows = []
    for (loc, sc), vals in cells.items():
        for v in vals:
            rows.append({"scenario": sc, "localizer": loc, "success": success, "x_err_mm": v, "y_err_mm": v,
                         "yaw_err_deg": v})
    return pd.DataFrame(rows)


def test_two_way_anova_reproduces_montgomery_example_5_1():
    res = stats.two_way_anova(battery_trials(), "y_err_mm")
    assert res["design"] == "two-way" and res["typ"] == 3 and not res["skipped"] and res["balanced"]
    table = {r["term"]: r for r in res["table"]}
    published = {"method": (2, 10683.72, 7.91), "scenario": (2, 39118.72, 28.97),
                 "method:scenario": (4, 9613.78, 3.56)}
    for term, (df, ss, F) in published.items():
        assert table[term]["df"] == df
        assert table[term]["sum_sq"] == pytest.approx(ss, abs=0.01)
        assert table[term]["F"] == pytest.approx(F, abs=0.005)
    assert table["Residual"]["sum_sq"] == pytest.approx(18230.75, abs=0.01)
    assert res["df_resid"] == 27
    assert res["mse"] == pytest.approx(675.21, abs=0.005)
    # Montgomery: P = 0.0020 (material), < 0.0001 (temperature), 0.0186 (interaction)
    assert table["method"]["p"] == pytest.approx(0.0020, abs=5e-5)
    assert table["scenario"]["p"] < 1e-4
    assert table["method:scenario"]["p"] == pytest.approx(0.0186, abs=5e-5)
    assert table["method:scenario"]["stars"] == "*"


def test_simple_effects_and_holm_pairwise_match_independent_computation():
    res = stats.simple_main_effects(battery_trials(), "y_err_mm")
    mse, df_e = 18230.75 / 27, 27
    for temp in (15, 70, 125):
        means = np.array([np.mean(BATTERY[(m, temp)]) for m in (1, 2, 3)])
        ss = 4 * ((means - means.mean()) ** 2).sum()
        F = (ss / 2) / mse
        ent = res["method_within_scenario"][f"T{temp}"]
        assert ent["F"] == pytest.approx(F, rel=1e-9)
        assert (ent["df_num"], ent["df_den"]) == (2, df_e)
        assert ent["p"] == pytest.approx(sps.f.sf(F, 2, df_e), rel=1e-7)
        # pairwise t tests with the pooled MSE, Holm applied by hand to the 3 p-values of the family
        raw = {}
        for a, b in itertools.combinations((1, 2, 3), 2):
            t = (np.mean(BATTERY[(a, temp)]) - np.mean(BATTERY[(b, temp)])) / np.sqrt(mse * (1 / 4 + 1 / 4))
            raw[(f"m{a}", f"m{b}")] = 2 * sps.t.sf(abs(t), df_e)
        order = sorted(raw, key=raw.get)
        holm, running = {}, 0.0
        for i, key in enumerate(order):
            running = max(running, min(1.0, (3 - i) * raw[key]))
            holm[key] = running
        got = {(p["a"], p["b"]): p for p in ent["pairwise"]}
        assert set(got) == set(raw)
        for key in raw:
            assert got[key]["p_raw"] == pytest.approx(raw[key], rel=1e-7)
            assert got[key]["p_adj"] == pytest.approx(holm[key], rel=1e-7)
            assert got[key]["stars"] == stats.stars(holm[key])
    # Montgomery's conclusion at 70 F: material 1 differs from 2 and 3; 2 and 3 do not differ.
    at70 = {(p["a"], p["b"]): p["p_adj"] for p in res["method_within_scenario"]["T70"]["pairwise"]}
    assert at70[("m1", "m2")] < 0.05 and at70[("m1", "m3")] < 0.05 and at70[("m2", "m3")] > 0.05
    # the effect of temperature within material 1, same pooled error term
    means = np.array([np.mean(BATTERY[(1, t)]) for t in (15, 70, 125)])
    F = (4 * ((means - means.mean()) ** 2).sum() / 2) / mse
    assert res["scenario_within_method"]["m1"]["F"] == pytest.approx(F, rel=1e-9)
    assert res["mse"] == pytest.approx(mse)


def test_two_methods_pairwise_equals_simple_effect():
    rng = np.random.default_rng(3)
    cells = {(loc, sc): list(rng.normal(0 if loc == "gr" else 5, 2, 5)) for loc in ("gr", "cl") for sc in ("SC", "SW")}
    res = stats.simple_main_effects(trials_from(cells), "y_err_mm")
    for sc in ("SC", "SW"):
        ent = res["method_within_scenario"][sc]
        (pw,) = ent["pairwise"]
        assert pw["p_adj"] == pytest.approx(pw["p_raw"]) == pytest.approx(ent["p"])
        assert pw["t"] ** 2 == pytest.approx(ent["F"])


def test_stars():
    assert [stats.stars(p) for p in (5e-5, 5e-4, 5e-3, 0.04, 0.05, 0.5, None, float("nan"))] == \
        ["****", "***", "**", "*", "ns", "ns", "", ""]


def test_error_reduction_hand_computed():
    cells = {("gr", "SC"): [1.0, -3.0], ("cl", "SC"): [-4.0, 4.0],
             ("gr", "SW"): [2.0, -2.0], ("cl", "SW"): [10.0, -10.0]}
    res = stats.error_reduction(trials_from(cells))
    y = res["y_err_mm"]
    assert y["per_scenario"]["SC"]["reduction"] == pytest.approx(1 - 2 / 4)
    assert y["per_scenario"]["SW"]["reduction"] == pytest.approx(1 - 2 / 10)
    assert y["mean_over_scenarios"] == pytest.approx((0.5 + 0.8) / 2)
    assert y["pooled"] == pytest.approx(1 - 2 / 7)
    assert res["overall"]["mean_over_scenarios"] == pytest.approx(0.65)  # same data for all three types


def test_error_reduction_degenerate():
    cells = {("gr", "SC"): [1.0, 2.0], ("cl", "SC"): [0.0, 0.0]}
    res = stats.error_reduction(trials_from(cells))
    assert res["y_err_mm"]["per_scenario"]["SC"]["reduction"] is None
    assert "zero" in res["y_err_mm"]["per_scenario"]["SC"]["reason"]
    assert res["y_err_mm"]["mean_over_scenarios"] is None and res["overall"]["mean_over_scenarios"] is None
    only_gr = stats.error_reduction(trials_from({("gr", "SC"): [1.0, 2.0]}))
    assert "cl" in only_gr["reason"]


def test_success_rate_hand_computed():
    df = pd.DataFrame({"scenario": ["SC", "SC", "SC", "SC", "SW", "SW", "SW"],
                       "localizer": ["gr", "gr", "cl", "cl", "gr", "cl", "cl"],
                       "success": [True, True, True, False, True, False, False],
                       "x_err_mm": 0.0, "y_err_mm": 0.0, "yaw_err_deg": 0.0})
    assert stats.success_rate(df) == {"gr": {"SC": 1.0, "SW": 1.0}, "cl": {"SC": 0.5, "SW": 0.0}}
    # booleans read back from CSV as strings are accepted
    df2 = df.assign(success=df["success"].map({True: "True", False: "False"}))
    assert stats.success_rate(df2) == stats.success_rate(df)
    assert stats.success_counts(df)["cl"]["SC"] == {"success": 1, "n": 2}


def test_missing_columns_named():
    df = pd.DataFrame({"scenario": ["SC"], "localizer": ["gr"], "x_err_mm": [0.0]})
    with pytest.raises(ValueError, match="success.*y_err_mm.*yaw_err_deg"):
        stats.summarize(df)
    with pytest.raises(ValueError, match="success"):
        stats.success_rate(df)
    bad = pd.DataFrame({"scenario": ["SC"], "localizer": ["gr"], "success": ["maybe"], "x_err_mm": [0.0],
                        "y_err_mm": [0.0], "yaw_err_deg": [0.0]})
    with pytest.raises(ValueError, match="success"):
        stats.summarize(bad)
    with pytest.raises(ValueError):
        stats.summarize([1, 2, 3])


def _strict_json(summary):
    return json.loads(json.dumps(summary, allow_nan=False))


def test_degenerate_small_cells_and_zero_variance_cell():
    # 2 values per cell: Shapiro skipped everywhere, Levene undefined, ANOVA still defined
    cells = {("gr", "SC"): [1.0, 2.0], ("cl", "SC"): [5.0, 9.0], ("gr", "SW"): [0.0, 1.0], ("cl", "SW"): [3.0, 4.0]}
    s = _strict_json(stats.summarize(trials_from(cells)))
    a = s["assumptions"]["y_err_mm"]
    assert a["shapiro_cells"]["gr"]["SC"]["p"] is None and "fewer than 3" in a["shapiro_cells"]["gr"]["SC"]["reason"]
    assert a["levene"]["p"] is None and a["levene"]["reason"]
    assert s["anova"]["y_err_mm"]["design"] == "two-way" and not s["anova"]["y_err_mm"]["skipped"]
    # a zero-variance cell among normal ones
    cells = {("gr", "SC"): [1.0, 1.0, 1.0], ("cl", "SC"): [5.0, 9.0, 7.5],
             ("gr", "SW"): [0.0, 1.0, 0.5], ("cl", "SW"): [3.0, 4.0, 8.0]}
    s = _strict_json(stats.summarize(trials_from(cells)))
    assert s["assumptions"]["y_err_mm"]["shapiro_cells"]["gr"]["SC"]["reason"] == "zero variance"
    assert s["assumptions"]["y_err_mm"]["levene"]["p"] is not None
    assert s["anova"]["y_err_mm"]["table"][0]["F"] is not None


def test_degenerate_all_zero_variance_and_one_trial_per_cell():
    cells = {("gr", "SC"): [1.0, 1.0], ("cl", "SC"): [5.0, 5.0], ("gr", "SW"): [0.0, 0.0], ("cl", "SW"): [3.0, 3.0]}
    s = _strict_json(stats.summarize(trials_from(cells)))
    an = s["anova"]["y_err_mm"]
    assert an["skipped"] and "zero residual variance" in an["reason"] and an["table"] == []
    ent = s["simple_effects"]["y_err_mm"]["method_within_scenario"]["SC"]
    assert ent["p"] is None and ent["reason"]
    cells = {("gr", "SC"): [1.0], ("cl", "SC"): [5.0], ("gr", "SW"): [0.0], ("cl", "SW"): [3.0]}
    s = _strict_json(stats.summarize(trials_from(cells)))
    assert s["anova"]["y_err_mm"]["skipped"] and "degrees of freedom" in s["anova"]["y_err_mm"]["reason"]
    assert "Notes" in stats.format_comparison(s)


def test_single_localizer_gives_one_way_anova():
    rng = np.random.default_rng(0)
    cells = {("gr", sc): list(rng.normal(i, 1, 4)) for i, sc in enumerate(("SC", "SW", "DC"))}
    s = _strict_json(stats.summarize(trials_from(cells)))
    an = s["anova"]["y_err_mm"]
    assert an["design"] == "one-way" and [r["term"] for r in an["table"]] == ["scenario", "Residual"]
    assert any("one-way" in n for n in an["notes"])
    one_way = sps.f_oneway(*cells.values())
    assert an["table"][0]["F"] == pytest.approx(one_way.statistic)
    se = s["simple_effects"]["y_err_mm"]
    assert se["method_within_scenario"]["SC"]["p"] is None
    assert se["scenario_within_method"]["gr"]["F"] == pytest.approx(one_way.statistic)
    assert len(se["scenario_within_method"]["gr"]["pairwise"]) == 3
    assert s["error_reduction"]["reason"]
    # one localizer and one scenario: nothing to test
    s = _strict_json(stats.summarize(trials_from({("gr", "SC"): [1.0, 2.0, 4.0]})))
    assert s["anova"]["y_err_mm"]["design"] == "none" and s["anova"]["y_err_mm"]["skipped"]
    text = stats.format_comparison(s)
    assert "GR SC" in text and "100 %" in text


def test_missing_cell_and_nonfinite_errors_are_reported():
    rng = np.random.default_rng(1)
    cells = {(loc, sc): list(rng.normal(0, 1, 4)) for loc in ("gr", "cl") for sc in ("SC", "SW")}
    cells[("gr", "DC")] = [0.1, 0.2, 0.3]
    df = trials_from(cells)
    df.loc[0, "y_err_mm"] = np.nan
    an = stats.two_way_anova(df, "y_err_mm")
    assert an["scenarios"] == ["SC", "SW"] and an["n"] == 15
    assert any("DC" in n for n in an["notes"]) and any("non-finite" in n for n in an["notes"])


def test_method_labels_with_several_controllers():
    df = pd.DataFrame({"localizer": ["gr", "cl", "gr", "gr"], "controller": ["pid", "pid", "pid/ekf", "ppo"]})
    assert stats.method_labels(df).tolist() == ["gr", "cl", "gr/pid/ekf", "gr/ppo"]


def test_summary_of_a_protocol_sized_table_is_strict_json():
    rng = np.random.default_rng(7)
    rows = []
    for sc, k in zip(("SC", "SW", "DC", "TW"), (1, 2, 3, 4), strict=True):
        for loc in ("gr", "cl"):
            for rep in range(9):
                sd = 3.0 if loc == "gr" else 10.0 * k
                e = rng.normal(0, sd, 3) + (0 if loc == "gr" else 4 * k)
                rows.append({"scenario": sc, "localizer": loc, "controller": "pid", "rep": rep,
                             "success": bool(np.all(np.abs(e[:2]) <= 35)), "x_err_mm": e[0], "y_err_mm": e[1],
                             "yaw_err_deg": e[2] / 10, "loc_ms_median": 1.0})
    s = _strict_json(stats.summarize(pd.DataFrame(rows)))
    assert set(s["success_rate"]) == {"gr", "cl"} and set(s["success_rate"]["gr"]) == {"SC", "SW", "DC", "TW"}
    assert s["anova"]["x_err_mm"]["balanced"] and s["assumptions"]["x_err_mm"]["levene"]["center"] == "median"
    fams = s["simple_effects"]["y_err_mm"]["scenario_within_method"]["cl"]["pairwise"]
    assert len(fams) == 6 and all(p["p_adj"] >= p["p_raw"] for p in fams)
    rows_ = stats.pairwise_table(s["simple_effects"]["y_err_mm"])
    assert len(rows_) == 4 + 12
    text = stats.format_comparison(s)
    for needle in ("Success rate", "74.6 %", "Holm", "Shaffer", "+-5.06 mm", "155.0 ms"):
        assert needle in text


def test_anova_family_follows_the_compared_pair():
    rng = np.random.default_rng(5)
    rows = []
    for ctrl in ("pid", "pid+ekf", "pid+ukf"):
        for loc in ("gr", "cl"):
            for sc in ("SC", "random"):
                for _ in range(4):
                    v = rng.normal()
                    rows.append({"scenario": sc, "localizer": loc, "controller": ctrl, "success": True,
                                 "x_err_mm": v, "y_err_mm": v, "yaw_err_deg": v})
    df = pd.DataFrame(rows)
    s = _strict_json(stats.summarize(df, method="gr/pid+ekf", baseline="gr"))
    assert s["methods"][:2] == ["gr", "cl"] and "gr/pid+ekf" in s["methods"]
    assert s["anova"]["y_err_mm"]["methods"] == ["gr/pid+ekf", "gr"]
    assert s["error_reduction"]["method"] == "gr/pid+ekf"
    assert s["scenarios"] == ["SC", "random"]
    text = stats.format_comparison(s)
    assert "Error reduction GR with PID+EKF vs GR" in text and "paper: GR vs CL only" in text
    assert stats.summarize(df)["anova"]["y_err_mm"]["methods"] == ["gr", "cl"]


def test_holm_by_hand_and_against_statsmodels():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04; running max 0.02, 0.03, 0.06, 0.06
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.3, 0.6]) == pytest.approx([0.6, 0.6]) and stats.holm([0.7]) == [0.7]
    assert stats.holm([0.5, 0.5, 0.5]) == [1.0, 1.0, 1.0]  # capped at 1
    rng = np.random.default_rng(2)
    for m in (2, 3, 6, 12):
        p = np.concatenate([rng.uniform(0, 0.1, m // 2), rng.uniform(0, 1, m - m // 2)])
        p[-1] = p[0]  # a tie
        assert stats.holm(list(p)) == pytest.approx(list(multipletests(p, method="holm")[1]), rel=1e-12)
    with pytest.raises(ValueError, match="pvals"):
        stats.holm([0.5, 1.5])


def test_summary_leaves_the_garbage_collector_alone(monkeypatch):
    """No process-wide side effect: no collection forced, nothing frozen, collector state unchanged."""
    frozen, enabled = gc.get_freeze_count(), gc.isenabled()

    def forbidden(*args, **kwargs):
        raise AssertionError("the statistics must not drive the garbage collector")

    for name in ("collect", "freeze", "unfreeze", "disable", "enable"):
        monkeypatch.setattr(gc, name, forbidden)
    rng = np.random.default_rng(4)
    cells = {(loc, sc): list(rng.normal(0, 1, 5)) for loc in ("gr", "cl") for sc in ("SC", "SW", "DC", "TW")}
    s = stats.summarize(trials_from(cells))
    assert len(s["simple_effects"]["y_err_mm"]["scenario_within_method"]["gr"]["pairwise"]) == 6
    assert (gc.get_freeze_count(), gc.isenabled()) == (frozen, enabled)


def test_wilson_interval_closed_form_and_in_the_summary():
    z = sps.norm.ppf(0.975)
    for k, n in ((9, 9), (0, 9), (5, 9), (81, 263)):
        centre = (k + z ** 2 / 2) / (n + z ** 2)
        half = z / (n + z ** 2) * np.sqrt(k * (n - k) / n + z ** 2 / 4)
        assert stats.wilson_interval(k, n) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert stats.wilson_interval(0, 9)[1] == pytest.approx(z ** 2 / (9 + z ** 2))  # 0.299: not empty at k = 0
    with pytest.raises(ValueError, match="successes"):
        stats.wilson_interval(3, 2)
    df = pd.DataFrame({"scenario": ["SC"] * 4, "localizer": ["gr"] * 4, "success": [True, True, True, False],
                       "x_err_mm": 0.0, "y_err_mm": 0.0, "yaw_err_deg": 0.0})
    ci = _strict_json(stats.summarize(df))["success_rate_ci"]["gr"]["SC"]
    assert (ci["success"], ci["n"], ci["rate"]) == (3, 4, 0.75)
    assert (ci["low"], ci["high"]) == pytest.approx(stats.wilson_interval(3, 4))


def test_formats_and_display_names():
    assert stats.format_number(-1109.527) == "-1,109.53" and stats.format_number(0.1234, 3) == "0.123"
    assert stats.format_number(None) == "-"
    assert stats.format_p(0.0432) == "0.043 *" and stats.format_p(8.16e-21) == "8.2e-21 ****"
    assert stats.format_p(0.5, with_stars=False) == "0.500"
    assert stats.format_pct(0.8834) == "88.3 %"
    assert [stats.display_name(m) for m in ("gr", "CL", "gr/pid+ekf", "gr_faithful", "mine")] == \
        ["GR", "CL", "GR with PID+EKF", "GR (as published)", "mine"]
    assert stats.format_rate({"success": 9, "n": 9}, {"low": 0.7009, "high": 1.0}) == "100 % (9/9), 95 % CI 70-100 %"


def test_trials_of_several_variants_get_no_pooled_tests():
    """The battery data split into two variants (as robustness families are) pools what the variants
    change: no ANOVA, with the reason; one variant, or none, keeps Montgomery's tests."""
    two = battery_trials().assign(variant=lambda d: np.where(d.index % 2 == 0, "coarse_lidar", "worn_drive"))
    summary = stats.summarize(two)
    assert summary["anova"] == {} and summary["verdict"] == {}
    assert "2 variants (coarse_lidar, worn_drive)" in summary["pooled_tests_skipped"]
    assert summary["success_rate"]  # the descriptive statistics stay
    for one in (battery_trials(), battery_trials().assign(variant="worn_drive")):
        kept = stats.summarize(one)
        assert "pooled_tests_skipped" not in kept and set(kept["anova"]) == set(stats.ERROR_COLUMNS)
