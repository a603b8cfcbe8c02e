"""experiments.analysis.stats.robust against closed forms, scipy on the same data, and the ART's known properties."""

import itertools

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from experiments.analysis import stats
from experiments.analysis.stats.inference import design
from experiments.analysis.stats.schema import analysis_frame


def trials_from(cells: dict) -> pd.DataFrame:
    """cells: {(localizer, scenario): [errors]}; x, y and yaw errors get the same values."""
    rows = [{"scenario": sc, "localizer": loc, "success": True, "x_err_mm": v, "y_err_mm": v, "yaw_err_deg": v}
            for (loc, sc), vals in cells.items() for v in vals]
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------------------------
# Welch
# ----------------------------------------------------------------------------------------------

def test_welch_t_matches_the_closed_form():
    a, b = np.array([12.1, 14.3, 11.8, 13.0, 12.7]), np.array([15.2, 19.8, 11.1, 22.4, 17.0, 16.3, 20.9])
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / np.sqrt(va + vb)
    nu = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    res = stats.welch_test([a, b])
    assert res["test"] == "Welch t-test" and res["n"] == [5, 7]
    assert res["statistic"] == pytest.approx(t, rel=1e-12)
    assert res["df"] == [pytest.approx(nu, rel=1e-12)]
    assert res["p"] == pytest.approx(2 * sps.t.sf(abs(t), nu), rel=1e-10)


def _welch_anova_by_hand(groups):
    n = np.array([g.size for g in groups], dtype=float)
    m = np.array([g.mean() for g in groups])
    w = n / np.array([g.var(ddof=1) for g in groups])
    k, W = len(groups), w.sum()
    mstar = (w * m).sum() / W
    L = ((1 - w / W) ** 2 / (n - 1)).sum()
    F = ((w * (m - mstar) ** 2).sum() / (k - 1)) / (1 + 2 * (k - 2) * L / (k ** 2 - 1))
    return F, k - 1, (k ** 2 - 1) / (3 * L)


def test_welch_anova_matches_welch_1951_and_reduces_to_t_squared():
    rng = np.random.default_rng(11)
    groups = [rng.normal(0, 1, 6), rng.normal(1, 4, 9), rng.normal(0.5, 2, 5)]
    F, d1, d2 = _welch_anova_by_hand(groups)
    res = stats.welch_test(groups)
    assert res["test"] == "Welch ANOVA"
    assert res["statistic"] == pytest.approx(F, rel=1e-10)
    assert res["df"] == [pytest.approx(d1), pytest.approx(d2, rel=1e-10)]
    assert res["p"] == pytest.approx(sps.f.sf(F, d1, d2), rel=1e-9)
    # with two groups Welch's F is Welch's t squared on the same degrees of freedom
    F2, _, nu2 = _welch_anova_by_hand(groups[:2])
    t = stats.welch_test(groups[:2])
    assert t["statistic"] ** 2 == pytest.approx(F2, rel=1e-10) and t["df"][0] == pytest.approx(nu2, rel=1e-10)


def test_welch_undefined_cases_name_the_reason():
    assert "fewer than 2 values" in stats.welch_test([[1.0], [2.0, 3.0]])["reason"]
    assert "both groups" in stats.welch_test([[1.0, 1.0], [2.0, 2.0]])["reason"]
    assert "zero variance" in stats.welch_test([[1.0, 1.0], [2.0, 3.0], [4.0, 6.0]])["reason"]
    assert stats.welch_test([[1.0, 2.0]])["p"] is None
    one_flat = stats.welch_test([[1.0, 1.0, 1.0], [2.0, 3.0, 5.0]])  # defined: the se comes from the other group
    t = (1.0 - 10.0 / 3.0) / np.sqrt(np.var([2.0, 3.0, 5.0], ddof=1) / 3)  # and nu = n_b - 1 = 2
    assert one_flat["statistic"] == pytest.approx(t) and one_flat["df"] == [pytest.approx(2.0)]
    assert one_flat["p"] == pytest.approx(2 * sps.t.sf(abs(t), 2))


# ----------------------------------------------------------------------------------------------
# rank tests
# ----------------------------------------------------------------------------------------------

def test_mann_whitney_counts_pairs_and_matches_scipy():
    a, b = [1.2, 3.4, 0.5, 2.2, 5.1], [4.0, 6.3, 5.5, 2.9, 7.7, 8.1]
    U = sum(1.0 for x, y in itertools.product(a, b) if x > y)  # no ties
    res = stats.rank_test([a, b])
    assert res["test"] == "Mann-Whitney U" and res["statistic"] == U == 3
    assert res["p"] == pytest.approx(sps.mannwhitneyu(a, b, alternative="two-sided").pvalue, rel=1e-12)
    # exact for these small samples: P(U <= 3) * 2 over the C(11, 5) equally likely rank sets
    ranks = list(itertools.combinations(range(1, 12), 5))
    u_of = [sum(r) - 15 for r in ranks]
    assert res["p"] == pytest.approx(2 * sum(u <= 3 for u in u_of) / len(ranks), rel=1e-12)


def test_kruskal_wallis_matches_the_closed_form_without_ties():
    groups = [[2.9, 3.0, 2.5, 2.6, 3.2], [3.8, 2.7, 4.0, 2.4], [2.8, 3.4, 3.7, 2.2, 2.0]]
    allv = np.concatenate(groups)
    r = sps.rankdata(allv)
    N, ends = allv.size, np.cumsum([0] + [len(g) for g in groups])
    H = 12 / (N * (N + 1)) * sum(r[a:b].sum() ** 2 / (b - a) for a, b in itertools.pairwise(ends)) - 3 * (N + 1)
    res = stats.rank_test(groups)
    assert res["test"] == "Kruskal-Wallis H" and res["df"] == [2]
    assert res["statistic"] == pytest.approx(H, rel=1e-12)
    assert res["p"] == pytest.approx(sps.chi2.sf(H, 2), rel=1e-10)


def test_rank_tests_refuse_all_tied_values():
    assert "tied" in stats.rank_test([[1.0, 1.0], [1.0, 1.0]])["reason"]
    assert "tied" in stats.rank_test([[2.0], [2.0], [2.0, 2.0]])["reason"]
    assert "no values" in stats.rank_test([[], [1.0, 2.0]])["reason"]


# ----------------------------------------------------------------------------------------------
# aligned rank transform ANOVA
# ----------------------------------------------------------------------------------------------

def _balanced_two_way_f(y: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """{effect: (F, df, df_err)} of the balanced two-way ANOVA with interaction, by the textbook sums."""
    la, lb = np.unique(a), np.unique(b)
    n = y.size // (la.size * lb.size)
    g = y.mean()
    ma = np.array([y[a == i].mean() for i in la])
    mb = np.array([y[b == j].mean() for j in lb])
    cell = np.array([[y[(a == i) & (b == j)].mean() for j in lb] for i in la])
    ss_a = n * lb.size * ((ma - g) ** 2).sum()
    ss_b = n * la.size * ((mb - g) ** 2).sum()
    ss_ab = n * ((cell - ma[:, None] - mb[None, :] + g) ** 2).sum()
    fitted = np.array([cell[list(la).index(i), list(lb).index(j)] for i, j in zip(a, b, strict=True)])
    df_e = y.size - la.size * lb.size
    mse = ((y - fitted) ** 2).sum() / df_e
    dfs = {"method": la.size - 1, "scenario": lb.size - 1, "method:scenario": (la.size - 1) * (lb.size - 1)}
    ss = {"method": ss_a, "scenario": ss_b, "method:scenario": ss_ab}
    return {k: (ss[k] / dfs[k] / mse, dfs[k], df_e) for k in ss}


def _art_by_hand(df: pd.DataFrame) -> dict[str, tuple[float, float, float]]:
    """Wobbrock et al.'s steps written out: align, rank, balanced ANOVA, read one effect each."""
    y, a, b = df["y_err_mm"].to_numpy(float), df["localizer"].to_numpy(), df["scenario"].to_numpy()
    g = y.mean()
    ma = pd.Series(y).groupby(a).transform("mean").to_numpy()
    mb = pd.Series(y).groupby(b).transform("mean").to_numpy()
    mab = pd.Series(y).groupby([a, b]).transform("mean").to_numpy()
    resid = y - mab
    aligned = {"method": resid + ma - g, "scenario": resid + mb - g, "method:scenario": resid + mab - ma - mb + g}
    return {k: _balanced_two_way_f(sps.rankdata(v), a, b)[k] for k, v in aligned.items()}


def _skewed_cells(seed: int, interaction: bool) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    cells = {}
    for i, loc in enumerate(("gr", "cl", "x1")):
        for j, sc in enumerate(("SC", "SW", "DC")):
            shift = 1.0 * i + 0.7 * j + (2.5 * (i == j) if interaction else 0.0)
            cells[(loc, sc)] = list(shift + rng.exponential(1.0, 6))  # skewed errors, additive unless asked
    return trials_from(cells)


def test_art_anova_equals_the_procedure_written_out():
    df = _skewed_cells(3, interaction=True)
    res = stats.art_anova(df, "y_err_mm", methods=["gr", "cl", "x1"])
    assert not res["skipped"] and res["design"] == "two-way"
    table = {r["term"]: r for r in res["table"]}
    for term, (F, d1, d2) in _art_by_hand(df).items():
        assert table[term]["F"] == pytest.approx(F, rel=1e-9)
        assert (table[term]["df"], table[term]["df_resid"]) == (d1, d2)
        assert table[term]["p"] == pytest.approx(sps.f.sf(F, d1, d2), rel=1e-7)


def test_alignment_leaves_only_the_effect_of_interest():
    df = _skewed_cells(4, interaction=True)
    d = design(analysis_frame(df), "y_err_mm", ["gr", "cl", "x1"])
    a, b = d.data["method"].to_numpy(), d.data["scenario"].to_numpy()
    raw = _balanced_two_way_f(d.data["value"].to_numpy(), a, b)
    aligned = stats.aligned_responses(d.data, ["method", "scenario"])
    for effect, values in aligned.items():
        assert values.sum() == pytest.approx(0.0, abs=1e-9)  # aligned responses sum to zero
        got = _balanced_two_way_f(values, a, b)
        for other in got:
            if other == effect:
                assert got[other][0] == pytest.approx(raw[other][0], rel=1e-9)  # the effect itself is kept
            else:
                assert got[other][0] == pytest.approx(0.0, abs=1e-9)  # every other effect is removed
    with pytest.raises(ValueError, match="one or two"):
        stats.aligned_responses(d.data, ["method", "scenario", "value"])


def test_art_finds_no_interaction_in_additive_data_and_finds_a_real_one():
    for seed in range(5):
        add = {r["term"]: r for r in stats.art_anova(_skewed_cells(seed, False), "y_err_mm",
                                                     methods=["gr", "cl", "x1"])["table"]}
        assert add["method:scenario"]["p"] > 0.05
        assert add["method"]["p"] < 0.05 and add["scenario"]["p"] < 0.05
        inter = {r["term"]: r for r in stats.art_anova(_skewed_cells(seed, True), "y_err_mm",
                                                       methods=["gr", "cl", "x1"])["table"]}
        assert inter["method:scenario"]["p"] < 1e-3


def test_art_with_one_factor_is_the_kruskal_wallis_test_as_an_f_test():
    # one method: the ART of the scenario effect is the one-way ANOVA on the ranks, which is Kruskal-Wallis'
    # H in F form (Conover and Iman 1981): F = (H / (k - 1)) / ((N - 1 - H) / (N - k)), exact without ties
    rng = np.random.default_rng(8)
    cells = {("gr", sc): list(rng.exponential(1.0, n) + shift)
             for sc, n, shift in (("SC", 5, 0.0), ("SW", 7, 0.8), ("DC", 6, 1.5), ("TW", 5, 0.3))}
    res = stats.art_anova(trials_from(cells), "y_err_mm")
    assert res["design"] == "one-way" and [r["term"] for r in res["table"]] == ["scenario"]
    H = sps.kruskal(*cells.values()).statistic
    N, k = 23, 4
    F = (H / (k - 1)) / ((N - 1 - H) / (N - k))
    assert res["table"][0]["F"] == pytest.approx(F, rel=1e-9)
    assert res["table"][0]["p"] == pytest.approx(sps.f.sf(F, k - 1, N - k), rel=1e-8)


def test_art_main_effect_agrees_with_kruskal_wallis_on_the_aligned_responses():
    # Kruskal-Wallis in F form is the one-way ANOVA of the ranks of y^(method); the ART reads the same effect
    # sum of squares over the two-way residual, which is smaller by the (near-zero) other effects but has
    # 4 degrees of freedom fewer, so F_ART >= F_KW (N - 6) / (N - 2) and both are close
    rng = np.random.default_rng(21)
    cells = {(loc, sc): list(rng.exponential(1.0, 8) + (1.2 if loc == "cl" else 0.0))
             for loc in ("gr", "cl") for sc in ("SC", "SW", "DC")}
    df = trials_from(cells)
    art = {r["term"]: r for r in stats.art_anova(df, "y_err_mm")["table"]}
    d = design(analysis_frame(df), "y_err_mm", None)
    aligned, m = stats.aligned_responses(d.data, ["method", "scenario"])["method"], d.data["method"].to_numpy()
    kw = sps.kruskal(aligned[m == "gr"], aligned[m == "cl"])
    N = 48
    F_kw = kw.statistic / ((N - 1 - kw.statistic) / (N - 2))
    assert art["method"]["p"] < 0.05 and kw.pvalue < 0.05
    assert F_kw * (N - 6) / (N - 2) <= art["method"]["F"] <= F_kw
    assert art["scenario"]["p"] > 0.05 and art["method:scenario"]["p"] > 0.05


def test_art_skips_a_design_without_residual_degrees_of_freedom():
    res = stats.art_anova(trials_from({("gr", "SC"): [1.0], ("cl", "SC"): [2.0], ("gr", "SW"): [0.0],
                                       ("cl", "SW"): [4.0]}), "y_err_mm")
    assert res["skipped"] and "degrees of freedom" in res["reason"] and res["table"] == []


# ----------------------------------------------------------------------------------------------
# in the summary, and which result to read
# ----------------------------------------------------------------------------------------------

def _paper_like(seed: int = 7) -> pd.DataFrame:
    """GR docks within a millimetre everywhere; CL is biased and spread in three scenarios."""
    rng = np.random.default_rng(seed)
    cells = {}
    for k, sc in enumerate(("SC", "SW", "DC", "TW")):
        cells[("gr", sc)] = list(rng.normal(0.0, 0.1, 9))
        cells[("cl", sc)] = list(rng.normal(0.0, 0.2, 9) if k == 0 else rng.normal(40.0 * k, 3.0 * k ** 2, 9))
    return trials_from(cells)


def test_summary_carries_robust_tests_equal_to_scipy_on_the_same_cells():
    df = _paper_like()
    s = stats.summarize(df)
    for sc in ("SC", "SW", "DC", "TW"):
        gr = df.loc[(df["localizer"] == "gr") & (df["scenario"] == sc), "y_err_mm"]
        cl = df.loc[(df["localizer"] == "cl") & (df["scenario"] == sc), "y_err_mm"]
        ent = s["robust"]["y_err_mm"]["method_within_scenario"][sc]
        assert ent["levels"] == ["gr", "cl"]
        assert ent["welch"]["p"] == pytest.approx(sps.ttest_ind(gr, cl, equal_var=False).pvalue, rel=1e-9)
        assert ent["rank"]["p"] == pytest.approx(sps.mannwhitneyu(gr, cl).pvalue, rel=1e-12)
    cl_groups = [df.loc[(df["localizer"] == "cl") & (df["scenario"] == sc), "y_err_mm"] for sc in ("SC", "SW", "DC",
                                                                                                  "TW")]
    kw = s["robust"]["y_err_mm"]["scenario_within_method"]["cl"]["rank"]
    assert kw["p"] == pytest.approx(sps.kruskal(*cl_groups).pvalue, rel=1e-12)
    assert {r["term"] for r in s["robust"]["y_err_mm"]["art_anova"]["table"]} == {"method", "scenario",
                                                                                   "method:scenario"}


def test_verdict_names_the_robust_result_when_the_checks_reject():
    s = stats.summarize(_paper_like())
    lev, sw = (s["assumptions"]["y_err_mm"][k]["p"] for k in ("levene", "shapiro_residuals"))
    assert lev < 0.05 and sw < 0.05  # the premise: both checks reject on these data
    v = s["verdict"]["y_err_mm"]
    assert v["assumptions"] == "violated" and {x["check"] for x in v["violations"]} == {"levene", "shapiro_residuals"}
    assert v["read"]["factorial"]["key"] == "art_anova"
    assert v["read"]["method_within_scenario"] == {"key": "rank", "test": "Mann-Whitney U"}
    assert v["read"]["scenario_within_method"] == {"key": "rank", "test": "Kruskal-Wallis H"}
    assert "violated" in v["message"] and "ART" in v["message"] and "Mann-Whitney" in v["message"]
    text = stats.format_comparison(s)
    assert "violated" in text and "ART ANOVA" in text and "Robust test of the method within scenario" in text


def test_verdict_logic_for_each_combination_of_checks():
    s = stats.summarize(_paper_like())
    an, se, rob = (s[k]["y_err_mm"] for k in ("anova", "simple_effects", "robust"))

    def checks(lev, sw):
        return {"levene": {"p": lev}, "shapiro_residuals": {"p": sw}}

    hold = stats.verdict(checks(0.4, 0.3), an, se, rob)
    assert hold["assumptions"] == "hold" and hold["read"]["factorial"]["key"] == "anova"
    unequal = stats.verdict(checks(0.01, 0.3), an, se, rob)  # normal but heteroscedastic: Welch
    assert unequal["assumptions"] == "violated"
    assert unequal["read"]["method_within_scenario"] == {"key": "welch", "test": "Welch t-test"}
    assert unequal["read"]["scenario_within_method"] == {"key": "welch", "test": "Welch ANOVA"}
    assert unequal["read"]["factorial"]["key"] == "art_anova"
    skewed = stats.verdict(checks(0.4, 0.001), an, se, rob)
    assert skewed["read"]["method_within_scenario"]["key"] == "rank"
    unknown = stats.verdict(checks(None, None), an, se, rob)
    assert unknown["assumptions"] == "not testable" and "could not be computed" in unknown["message"]
    skipped = stats.verdict(checks(0.01, 0.01), {"skipped": True, "reason": "no factor"}, se, rob)
    assert skipped["read"] is None and "no factor" in skipped["message"]


def test_verdict_lists_where_anova_and_robust_tests_disagree():
    s = stats.summarize(_paper_like())
    an, se, rob = (s[k]["y_err_mm"] for k in ("anova", "simple_effects", "robust"))
    rob = {**rob, "method_within_scenario": {**rob["method_within_scenario"],
                                             "SC": {**rob["method_within_scenario"]["SC"],
                                                    "rank": {"test": "Mann-Whitney U", "p": 0.001}}}}
    assert se["method_within_scenario"]["SC"]["p"] > 0.05  # the premise
    v = stats.verdict({"levene": {"p": 0.001}, "shapiro_residuals": {"p": 0.001}}, an, se, rob)
    assert any("method within SC" in d and "Mann-Whitney U significant" in d for d in v["disagreements"])
