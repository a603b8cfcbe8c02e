"""Tests that hold where the ANOVA's assumptions fail, and which result to read.

The two-way ANOVA of :mod:`experiments.analysis.stats.inference` assumes normal residuals with one common
variance in every (method, scenario) cell. Docking errors break both: a method that fails in a
scenario stops far away with a spread of its own, next to a method that docks within a millimetre.
Beside the ANOVA, for the same design (same methods, same complete scenarios):

Per level of the other factor (method within each scenario, scenario within each method)
- Welch's test, which drops the equal-variance assumption. Two groups: Welch's t-test
  (``scipy.stats.ttest_ind(equal_var=False)``), t = (m_a - m_b) / sqrt(s_a^2/n_a + s_b^2/n_b) with
  the Welch-Satterthwaite degrees of freedom nu = (s_a^2/n_a + s_b^2/n_b)^2 / sum_g (s_g^2/n_g)^2/(n_g - 1).
  More groups: Welch's ANOVA (``statsmodels.stats.oneway.anova_oneway(use_var="unequal")``): with
  weights w_g = n_g / s_g^2, W = sum w_g, weighted mean m* = sum w_g m_g / W and
  L = sum (1 - w_g/W)^2 / (n_g - 1),

      F* = [sum w_g (m_g - m*)^2 / (k - 1)] / [1 + 2 (k - 2) L / (k^2 - 1)],  df = (k - 1, (k^2 - 1) / (3 L)).

- A rank test, which drops the normality assumption. Two groups: Mann-Whitney U
  (``scipy.stats.mannwhitneyu``, two-sided); more groups: Kruskal-Wallis H (``scipy.stats.kruskal``),
  H = 12 / (N (N + 1)) sum_g R_g^2 / n_g - 3 (N + 1) for rank sums R_g (tie-corrected), ~ chi^2(k - 1).

These are per-level tests, not adjusted across levels, like the ANOVA's simple main effects.

For the factorial design: the aligned rank transform (ART) ANOVA of Wobbrock, Findlater, Gergle and
Higgins (CHI 2011; Higgins and Tashtoush 1994), which tests main effects and the interaction without
assuming normality. With cell means m_ij, marginal means m_i. and m_.j (means over the trials at that
level) and grand mean m, each trial's residual is e = y - m_ij. For each effect, the response is
aligned so that only that effect remains, then ranked:

    method:             y^(A)  = e + (m_i. - m)
    scenario:           y^(B)  = e + (m_.j - m)
    method:scenario:    y^(AB) = e + (m_ij - m_i. - m_.j + m)

and r = rank(y^(E)) (mid-ranks for ties). The full factorial type III ANOVA of r (the same model as
the ANOVA on the raw errors) is fitted once per effect and only the row of effect E is read. With one
factor only, y^(E) = y - m and the ART ANOVA is the one-way ANOVA on the ranks of y. No maintained
Python package provides ART, so it is built here on statsmodels OLS.

Which to read (:func:`verdict`): when Levene's test or the Shapiro-Wilk test of the ANOVA residuals
rejects at alpha = 0.05, the ANOVA's F and t tests are not to be trusted; the summary says so and
names the robust result to read instead: the ART ANOVA for the main effects and the interaction, and
per level the rank test when normality fails (Mann-Whitney / Kruskal-Wallis), else Welch's test.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.oneway import anova_oneway

from experiments.analysis.stats.inference import (
    ALPHA,
    ANOVA_TYP,
    Design,
    call_quiet,
    design,
    factorial_anova,
    nested_levels,
    stars,
)
from experiments.analysis.stats.schema import analysis_frame, finite_or_none

ART_REFERENCE = ("Wobbrock, Findlater, Gergle, Higgins (2011), The aligned rank transform for nonparametric "
                 "factorial analyses using only ANOVA procedures, CHI '11, pp. 143-146")
TEST_NAMES = {"welch": {2: "Welch t-test", 3: "Welch ANOVA"}, "rank": {2: "Mann-Whitney U", 3: "Kruskal-Wallis H"}}


def _groups(groups: Sequence[Sequence[float] | np.ndarray]) -> list[np.ndarray]:
    gs = [np.asarray(g, dtype=float).ravel() for g in groups]
    return [g[np.isfinite(g)] for g in gs]


def _result(test: str, statistic: Any, df: list[Any] | None, p: Any, gs: list[np.ndarray],
            warns: list[str]) -> dict[str, Any]:
    stat, pv = finite_or_none(statistic), finite_or_none(p)
    base: dict[str, Any] = {"test": test, "n": [int(g.size) for g in gs]}
    if stat is None or pv is None:
        return {**base, "statistic": None, "p": None, "stars": "",
                "reason": f"{test} undefined" + (": " + "; ".join(warns) if warns else "")}
    out = {**base, "statistic": stat, "df": None if df is None else [finite_or_none(x) for x in df],
           "p": pv, "stars": stars(pv)}
    if warns:
        out["warnings"] = warns
    return out


def _undefined(test: str, gs: list[np.ndarray], reason: str) -> dict[str, Any]:
    return {"test": test, "n": [int(g.size) for g in gs], "statistic": None, "p": None, "stars": "", "reason": reason}


def welch_test(groups: Sequence[Sequence[float] | np.ndarray]) -> dict[str, Any]:
    """Welch's t-test (two groups) or Welch's ANOVA (more), no equal-variance assumption.

    Returns ``{"test", "n", "statistic" (t or F), "df" ([nu] or [k - 1, nu]), "p", "stars"}``, or
    ``statistic``/``p`` None with a ``reason`` (fewer than 2 groups or values per group, zero variance).
    """
    gs = _groups(groups)
    name = TEST_NAMES["welch"][min(len(gs), 3)] if len(gs) >= 2 else "Welch test"
    if len(gs) < 2:
        return _undefined(name, gs, "fewer than 2 groups")
    if any(g.size < 2 for g in gs):
        return _undefined(name, gs, "a group has fewer than 2 values")
    variances = [float(g.var(ddof=1)) for g in gs]
    if len(gs) == 2:
        if sum(variances) <= 0.0:
            return _undefined(name, gs, "zero variance in both groups")
        res, warns = call_quiet(sps.ttest_ind, gs[0], gs[1], equal_var=False)
        return _result(name, res.statistic, [res.df], res.pvalue, gs, warns)
    if min(variances) <= 0.0:
        return _undefined(name, gs, "a group has zero variance (Welch weights n/s^2 undefined)")
    res, warns = call_quiet(anova_oneway, gs, use_var="unequal", welch_correction=True)
    return _result(name, res.statistic, [res.df_num, res.df_denom], res.pvalue, gs, warns)


def rank_test(groups: Sequence[Sequence[float] | np.ndarray]) -> dict[str, Any]:
    """Mann-Whitney U (two groups, two-sided; U of the first group) or Kruskal-Wallis H (more).

    Returns ``{"test", "n", "statistic" (U or H), "df" (None or [k - 1]), "p", "stars"}``, or
    ``statistic``/``p`` None with a ``reason`` (fewer than 2 groups, an empty group, all values tied).
    """
    gs = _groups(groups)
    name = TEST_NAMES["rank"][min(len(gs), 3)] if len(gs) >= 2 else "rank test"
    if len(gs) < 2:
        return _undefined(name, gs, "fewer than 2 groups")
    if any(g.size == 0 for g in gs):
        return _undefined(name, gs, "a group has no values")
    pooled = np.concatenate(gs)
    if float(pooled.max() - pooled.min()) <= 0.0:
        return _undefined(name, gs, "all values are tied")
    if len(gs) == 2:
        res, warns = call_quiet(sps.mannwhitneyu, gs[0], gs[1], alternative="two-sided")
        return _result(name, res.statistic, None, res.pvalue, gs, warns)
    res, warns = call_quiet(sps.kruskal, *gs)
    return _result(name, res.statistic, [len(gs) - 1], res.pvalue, gs, warns)


def robust_effects(d: Design) -> dict[str, Any]:
    """Welch and rank tests of the method within each scenario and of the scenario within each method."""
    out: dict[str, Any] = {}
    for family, within in (("method_within_scenario", "scenario"), ("scenario_within_method", "method")):
        out[family] = {}
        for lev, levels in nested_levels(d, within):
            gs = [d.values(*((x, lev) if within == "scenario" else (lev, x))) for x in levels]
            out[family][lev] = {"levels": levels, "welch": welch_test(gs), "rank": rank_test(gs)}
    return out


# ----------------------------------------------------------------------------------------------
# aligned rank transform ANOVA
# ----------------------------------------------------------------------------------------------

def aligned_responses(data: pd.DataFrame, factors: Sequence[str]) -> dict[str, np.ndarray]:
    """``{effect: y^(E)}``: the response ``value`` aligned for each effect (formulas in the module docstring).

    ``factors``: one or two column names of ``data``; effects are each factor and, for two, their
    interaction ``"a:b"``. Raises ValueError for another number of factors or a missing column.
    """
    if len(factors) not in (1, 2):
        raise ValueError(f"factors must name one or two columns, got {list(factors)}")
    missing = [c for c in (*factors, "value") if c not in data.columns]
    if missing:
        raise ValueError(f"data is missing column(s): {', '.join(missing)}")
    y = data["value"].to_numpy(dtype=float)
    grand = float(y.mean())
    cell = data.groupby(list(factors))["value"].transform("mean").to_numpy(dtype=float)
    resid = y - cell
    marg = {f: data.groupby(f)["value"].transform("mean").to_numpy(dtype=float) for f in factors}
    out = {f: resid + (marg[f] - grand) for f in factors}
    if len(factors) == 2:
        a, b = factors
        out[f"{a}:{b}"] = resid + (cell - marg[a] - marg[b] + grand)
    return out


def _ranks(aligned: np.ndarray) -> np.ndarray:
    """Mid-ranks of ``aligned``, with values equal to 12 significant digits counted as ties
    (aligned values built from equal data can differ in the last bits)."""
    scale = float(np.abs(aligned).max())
    return sps.rankdata(np.round(aligned / scale, 12) if scale > 0 else aligned)


def art_from_design(d: Design, error: str) -> dict[str, Any]:
    """The ART ANOVA entry of ``summary.json`` for one error type (see :func:`art_anova`)."""
    out: dict[str, Any] = {"error": error, "method": "aligned rank transform ANOVA", "reference": ART_REFERENCE,
                           "typ": ANOVA_TYP, "design": d.kind, "n": d.n, "methods": d.methods,
                           "scenarios": d.scenarios, "notes": list(d.notes), "table": []}
    reason = d.skip_reason()
    if reason is not None:
        out.update({"skipped": True, "reason": reason})
        return out
    for effect, aligned in aligned_responses(d.data, d.factors).items():
        ranked = Design(d.data.assign(value=_ranks(aligned)), d.methods, d.scenarios, [])
        why = ranked.skip_reason()
        if why is not None:
            out["table"].append({"term": effect, "df": None, "df_resid": None, "F": None, "p": None, "stars": "",
                                 "reason": why})
            continue
        rows, fit, _ = factorial_anova(ranked.data, ranked.factors)
        row = next(r for r in rows if r["term"] == effect)
        out["table"].append({"term": effect, "df": row["df"], "df_resid": float(fit.df_resid), "F": row["F"],
                             "p": row["p"], "stars": row["stars"]})
    out["skipped"] = False
    return out


def art_anova(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
              absolute: bool = False) -> dict[str, Any]:
    """Aligned rank transform ANOVA (method x scenario, type III on the aligned ranks) of ``error``.

    Returns ``{"design", "n", "table": [{"term", "df", "df_resid", "F", "p", "stars"}], "notes", ...}``,
    one row per effect, each from its own aligned ranks; ``"skipped": True`` and a ``reason`` when the
    design has no factor, no residual degrees of freedom or no residual variance.
    """
    return art_from_design(design(analysis_frame(trials), error, methods, absolute), error)


def robust_from_design(d: Design, error: str) -> dict[str, Any]:
    """The ``robust`` entry of ``summary.json`` for one error type: ``{"art_anova": ..., "method_within_scenario":
    {scenario: {"levels", "welch", "rank"}}, "scenario_within_method": {method: {...}}}``."""
    return {"art_anova": art_from_design(d, error), **robust_effects(d)}


# ----------------------------------------------------------------------------------------------
# which result to read
# ----------------------------------------------------------------------------------------------

def _significant(p: float | None, alpha: float) -> bool | None:
    return None if p is None else p < alpha


def _disagreements(anova: dict[str, Any], simple: dict[str, Any], robust: dict[str, Any], per_level: str,
                   alpha: float) -> list[str]:
    """Where the ANOVA (or its simple effects) and the robust result to read differ in significance."""
    out = []
    art = {r["term"]: r.get("p") for r in robust["art_anova"].get("table", [])}
    for r in anova.get("table", []):
        if r["term"] in art:
            a, b = _significant(r.get("p"), alpha), _significant(art[r["term"]], alpha)
            if a is not None and b is not None and a != b:
                out.append(f"{r['term']}: ANOVA {'significant' if a else 'not significant'}, ART "
                           f"{'significant' if b else 'not significant'}")
    for family in ("method_within_scenario", "scenario_within_method"):
        for lev, ent in simple.get(family, {}).items():
            rob = robust.get(family, {}).get(lev, {}).get(per_level, {})
            a, b = _significant(ent.get("p"), alpha), _significant(rob.get("p"), alpha)
            if a is not None and b is not None and a != b:
                what = "method within " if family == "method_within_scenario" else "scenario within "
                out.append(f"{what}{lev}: ANOVA simple effect {'significant' if a else 'not significant'}, "
                           f"{rob['test']} {'significant' if b else 'not significant'}")
    return out


def _family_test(robust: dict[str, Any], family: str, key: str) -> str:
    """The name of the ``key`` test ("welch" or "rank") as run in ``family`` (it depends on the levels)."""
    return next((e[key]["test"] for e in robust.get(family, {}).values()), TEST_NAMES[key][2])


def verdict(assumptions: dict[str, Any], anova: dict[str, Any], simple: dict[str, Any], robust: dict[str, Any],
            alpha: float = ALPHA) -> dict[str, Any]:
    """Whether the ANOVA's assumptions hold and, if not, which robust result to read instead.

    ``assumptions``/``anova``/``simple``/``robust``: the entries of one error type in ``summary.json``.
    Returns ``{"assumptions": "hold" | "violated" | "not testable", "violations": [{"check", "p",
    "meaning"}], "read": {"factorial" | "method_within_scenario" | "scenario_within_method": {"key",
    "test"}}, "disagreements": [...], "message"}``. ``read["factorial"]["key"]`` is ``"anova"`` or
    ``"art_anova"`` (in ``summary["robust"][error]``); the per-level keys are ``"simple_effects"`` or the
    test (``"welch"``, ``"rank"``) inside each level of ``summary["robust"][error][family]``.
    """
    checks = (("levene", "Levene", "unequal variances across the cells"),
              ("shapiro_residuals", "Shapiro-Wilk on the residuals", "non-normal residuals"))
    p_of = {name: assumptions.get(name, {}).get("p") for name, _, _ in checks}
    violations = [{"check": name, "label": label, "p": p_of[name], "meaning": meaning}
                  for name, label, meaning in checks if p_of[name] is not None and p_of[name] <= alpha]
    untested = [label for name, label, _ in checks if p_of[name] is None]
    status = "violated" if violations else "not testable" if untested else "hold"
    out: dict[str, Any] = {"assumptions": status, "alpha": alpha, "violations": violations, "disagreements": []}
    if anova.get("skipped"):
        return {**out, "read": None, "message": f"no ANOVA ({anova.get('reason')}): nothing to choose between"}
    if not violations:
        message = (f"the ANOVA's assumptions hold (Levene and Shapiro-Wilk do not reject at alpha = {alpha:g}): "
                   "read the ANOVA" if status == "hold" else
                   f"{' and '.join(untested)} could not be computed, so the ANOVA's assumptions are unchecked: "
                   "read it beside the robust tests")
        simple_read = {"key": "simple_effects", "test": "simple main effect (pooled MSE)"}
        return {**out, "message": message, "read": {"factorial": {"key": "anova", "test": "two-way ANOVA"},
                                                    "method_within_scenario": simple_read,
                                                    "scenario_within_method": simple_read}}
    key = "rank" if any(v["check"] == "shapiro_residuals" for v in violations) else "welch"
    tests = {fam: _family_test(robust, fam, key) for fam in ("method_within_scenario", "scenario_within_method")}
    what = "; ".join(f"{v['label']} p = {v['p']:.2g} <= {alpha:g}: {v['meaning']}" for v in violations)
    message = (f"the ANOVA's assumptions are violated ({what}), so its F and t tests are not reliable. Read "
               f"instead the aligned rank transform (ART) ANOVA for the main effects and the interaction, the "
               f"{tests['method_within_scenario']} test for the method within each scenario and the "
               f"{tests['scenario_within_method']} test for the scenario within each method.")
    return {**out, "message": message,
            "read": {"factorial": {"key": "art_anova", "test": "aligned rank transform ANOVA"},
                     **{fam: {"key": key, "test": t} for fam, t in tests.items()}},
            "disagreements": _disagreements(anova, simple, robust, key, alpha)}
