"""The paper's inference (sec. V-B): assumption checks, two-way ANOVA, simple main effects, Holm.

- Design: two between-subjects factors, method (the paper's "algorithm") x scenario, with
  interaction; each trial is an independent run. By default the ANOVA family is GR vs CL (the
  paper's comparison) when both are present, else every method present.
- Normality: Shapiro-Wilk (``scipy.stats.shapiro``) in every (scenario, method) cell with >= 3
  values and non-zero range, and on the residuals of the full model.
- Homogeneity of variance: Levene's test with ``center="median"``, i.e. the Brown-Forsythe variant
  that Kutner et al. (the paper's ref. [25], sec. 18.2) present as the Levene/Brown-Forsythe test;
  robust to the skewed errors of failed trials.
- ANOVA: ``statsmodels`` OLS ``value ~ C(method, Sum) * C(scenario, Sum)`` and ``anova_lm(typ=3)``
  (sum-to-zero coding, as type III requires; Kutner's regression approach for unbalanced data). For
  a balanced design, which the protocol produces, types I, II and III agree. With one method only
  (or one scenario only) the ANOVA is one-way over the other factor, with the reason recorded; with
  neither, or with no residual degrees of freedom, or with zero residual variance, it is skipped
  with the reason recorded. Scenarios lacking a cell for some method are left out of the two-way
  design (recorded), since a factorial model needs every cell.
- Simple main effects: the effect of the method within each scenario and of the scenario within
  each method, as F tests (``OLSResults.f_test``) of equal cell means in a cell-means model fitted to
  the same data, so the error term is the pooled MSE of the full model with its N - (cells)
  degrees of freedom (the textbook choice, e.g. Kutner sec. 19.7 / Maxwell & Delaney).
- Pairwise comparisons: t tests of cell-mean differences (``OLSResults.t_test``) with the same pooled
  MSE, Holm-adjusted (:func:`holm`). One family per simple effect: the method pairs within one
  scenario, and the scenario pairs (6 for four scenarios) within one method. With two methods the
  GR-vs-CL family has a single member, so its Holm p equals its raw p and the simple-effect p. The
  paper used Shaffer's modified sequentially rejective Bonferroni procedure; Holm's procedure is the
  sequentially rejective Bonferroni baseline that Shaffer's refines (Shaffer's adjusted p <= Holm's),
  so Holm is the conservative choice: anything significant here would be under Shaffer too.
- Stars as in Fig. 11: **** p < 1e-4, *** p < 1e-3, ** p < 1e-2, * p < 0.05, "ns" otherwise.

The ANOVA's F tests assume normal residuals with equal variances in every cell; when the checks
reject that, :mod:`experiments.analysis.stats.robust` gives the tests to read instead.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd
import statsmodels.api as sm
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm

from experiments.analysis.stats.schema import (
    analysis_frame,
    default_anova_methods,
    error_data,
    finite_or_none,
    ordered_methods,
    ordered_scenarios,
)

ANOVA_TYP = 3
LEVENE_CENTER = "median"
P_ADJUST = "holm"
ALPHA = 0.05
_REL_ZERO = 1e-12  # residual SS below this fraction of the total SS counts as zero variance


def stars(p: float | None) -> str:
    """Significance stars as in the paper's Fig. 11; "" when p is None or not finite."""
    if p is None or not math.isfinite(p):
        return ""
    if p < 1e-4:
        return "****"
    if p < 1e-3:
        return "***"
    if p < 1e-2:
        return "**"
    if p < 0.05:
        return "*"
    return "ns"


def call_quiet(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, list[str]]:
    """Call ``fn`` recording (not raising) warnings; returns (result, warning messages)."""
    with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
        warnings.simplefilter("always")
        res = fn(*args, **kwargs)
    return res, [str(w.message) for w in caught]


def holm(pvals: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given.

    With the m p-values sorted, p_(1) <= ... <= p_(m), the adjusted values are

        p~_(i) = min(1, max_{j <= i} (m - j + 1) p_(j)),

    and H_(i) is rejected at level alpha iff p~_(i) <= alpha (Holm 1979). Equal to
    ``statsmodels.stats.multitest.multipletests(method="holm")``, which is not called because its holm
    branch runs ``gc.collect()``: a full collection of the caller's heap on every call (about 0.1 s
    with the study's modules loaded, six times per summary).
    """
    p = np.asarray(pvals, dtype=float)
    if p.ndim != 1 or not np.all((p >= 0.0) & (p <= 1.0)):
        raise ValueError(f"pvals must be a flat sequence of probabilities in [0, 1]; got {list(pvals)}")
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return [float(v) for v in out]


# ----------------------------------------------------------------------------------------------
# assumptions
# ----------------------------------------------------------------------------------------------

def shapiro(values: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Shapiro-Wilk on ``values``: ``{"n", "W", "p"}`` or ``{"n", "W": None, "p": None, "reason"}``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n < 3:
        return {"n": n, "W": None, "p": None, "reason": "fewer than 3 values"}
    if float(v.max() - v.min()) <= 1e-12 * max(1.0, float(np.abs(v).max())):
        return {"n": n, "W": None, "p": None, "reason": "zero variance"}
    res, warns = call_quiet(sps.shapiro, v)
    W, p = finite_or_none(res.statistic), finite_or_none(res.pvalue)
    if W is None or p is None:
        return {"n": n, "W": None, "p": None, "reason": "Shapiro-Wilk undefined: " + "; ".join(warns)}
    out: dict[str, Any] = {"n": n, "W": W, "p": p, "normal_at_0.05": p > ALPHA}
    if warns:
        out["warnings"] = warns
    return out


def levene(groups: Sequence[np.ndarray], center: str = LEVENE_CENTER) -> dict[str, Any]:
    """Levene's test (``scipy.stats.levene``, default ``center="median"``: Brown-Forsythe)."""
    gs = [np.asarray(g, dtype=float) for g in groups]
    gs = [g[np.isfinite(g)] for g in gs]
    gs = [g for g in gs if g.size > 0]
    base: dict[str, Any] = {"center": center, "k": len(gs), "n": int(sum(g.size for g in gs))}
    if len(gs) < 2:
        return {**base, "W": None, "p": None, "reason": "fewer than 2 groups"}
    if base["n"] <= len(gs):
        return {**base, "W": None, "p": None, "reason": "no residual degrees of freedom"}
    ctr = np.median if center == "median" else np.mean
    z = [np.abs(g - ctr(g)) for g in gs]
    ss_within = sum(float(((zi - zi.mean()) ** 2).sum()) for zi in z)
    if ss_within <= 1e-24:
        return {**base, "W": None, "p": None,
                "reason": "absolute deviations have zero within-group variance (test undefined)"}
    res, warns = call_quiet(sps.levene, *gs, center=center)
    W, p = finite_or_none(res.statistic), finite_or_none(res.pvalue)
    if W is None or p is None:
        return {**base, "W": None, "p": None, "reason": "Levene undefined: " + "; ".join(warns)}
    return {**base, "W": W, "p": p, "equal_variance_at_0.05": p > ALPHA}


# ----------------------------------------------------------------------------------------------
# the factorial design of one error type
# ----------------------------------------------------------------------------------------------

class Design:
    """The data of one error type prepared for the factorial analysis: columns method, scenario, value."""

    def __init__(self, data: pd.DataFrame, methods: list[str], scenarios: list[str], notes: list[str]):
        self.data = data
        self.methods = methods
        self.scenarios = scenarios
        self.notes = notes
        self.cells = [(m, s) for m in methods for s in scenarios
                      if ((data["method"] == m) & (data["scenario"] == s)).any()]
        self.n = int(len(data))
        self.df_resid = self.n - len(self.cells)
        y = data["value"].to_numpy(dtype=float)
        self.ss_total = float(((y - y.mean()) ** 2).sum()) if self.n else 0.0
        self._fit: Any = None

    @property
    def kind(self) -> str:
        if len(self.methods) >= 2 and len(self.scenarios) >= 2:
            return "two-way"
        if len(self.methods) >= 2 or len(self.scenarios) >= 2:
            return "one-way"
        return "none"

    @property
    def factors(self) -> list[str]:
        """The factors of the model: both for a two-way design, else the one with >= 2 levels."""
        if self.kind == "two-way":
            return ["method", "scenario"]
        return ["method"] if len(self.methods) >= 2 else ["scenario"] if len(self.scenarios) >= 2 else []

    def values(self, method: str, scenario: str) -> np.ndarray:
        """The values of one cell."""
        sel = (self.data["method"] == method) & (self.data["scenario"] == scenario)
        return self.data.loc[sel, "value"].to_numpy(dtype=float)

    def cell_fit(self) -> Any:
        """OLS of the cell-means model (one indicator per non-empty cell); its MSE is the pooled MSE."""
        if self._fit is None:
            keys = list(zip(self.data["method"], self.data["scenario"], strict=True))
            X = np.array([[1.0 if k == c else 0.0 for c in self.cells] for k in keys])
            self._fit = sm.OLS(self.data["value"].to_numpy(dtype=float), X).fit()
        return self._fit

    def col(self, m: str, s: str) -> int | None:
        try:
            return self.cells.index((m, s))
        except ValueError:
            return None

    def balanced(self) -> bool:
        sizes = self.data.groupby(["method", "scenario"]).size()
        return bool(len(sizes) > 0 and sizes.nunique() == 1 and len(sizes) == len(self.methods) * len(self.scenarios))

    def skip_reason(self) -> str | None:
        if self.kind == "none":
            return "only one method and one scenario: no factor to test"
        if self.df_resid <= 0:
            return "no residual degrees of freedom (one trial per cell)"
        fit = self.cell_fit()
        if float(fit.ssr) <= _REL_ZERO * max(self.ss_total, 1e-300):
            return "zero residual variance within cells: F and t statistics undefined"
        return None


def design(df: pd.DataFrame, error: str, methods: Sequence[str] | None, absolute: bool = False) -> Design:
    """The :class:`Design` of ``error`` for ``methods`` (default :func:`default_anova_methods`) in a frame
    from :func:`~experiments.analysis.stats.schema.analysis_frame`; dropped trials and scenarios go into ``notes``."""
    all_methods = ordered_methods(df["method"])
    chosen = default_anova_methods(all_methods) if methods is None else [m for m in methods if m in all_methods]
    notes: list[str] = []
    unknown = [] if methods is None else [m for m in methods if m not in all_methods]
    if unknown:
        notes.append(f"methods without trials ignored: {', '.join(unknown)}")
    data, dropped = error_data(df, error, chosen)
    if absolute:
        data["value"] = data["value"].abs()
        notes.append(f"analysis of |{error}| (absolute errors)")
    if dropped:
        notes.append(f"{dropped} trial(s) with a non-finite {error} left out")
    methods_present = [m for m in chosen if (data["method"] == m).any()]
    scen = ordered_scenarios(data["scenario"])
    if len(methods_present) >= 2:
        complete = [s for s in scen if all(((data["method"] == m) & (data["scenario"] == s)).any()
                                           for m in methods_present)]
        if len(complete) < len(scen):
            notes.append("scenarios without trials for every method left out of the factorial design: "
                         + ", ".join(s for s in scen if s not in complete))
            data = data[data["scenario"].isin(complete)]
            scen = complete
            if not scen:
                notes.append("no scenario has trials for every method")
    return Design(data.reset_index(drop=True), methods_present, scen, notes)


# ----------------------------------------------------------------------------------------------
# ANOVA
# ----------------------------------------------------------------------------------------------

def factorial_anova(data: pd.DataFrame, factors: Sequence[str]) -> tuple[list[dict[str, Any]], Any, list[str]]:
    """Type III ANOVA of ``value`` on ``factors`` (one, or two with interaction), sum-to-zero coding.

    Returns (rows ``{"term", "df", "sum_sq", "mean_sq", "F", "p", "stars"}`` without the intercept,
    the fitted OLS model, warnings).
    """
    terms = [f"C({f}, Sum)" for f in factors]
    formula = "value ~ " + " * ".join(terms)
    names = dict(zip(terms, factors, strict=True)) | {"Residual": "Residual"}
    if len(factors) == 2:
        names[":".join(terms)] = ":".join(factors)
    fit = smf.ols(formula, data=data).fit()
    table, warns = call_quiet(anova_lm, fit, typ=ANOVA_TYP)
    rows = []
    for term, r in table.iterrows():
        if term not in names:
            continue  # the intercept row of a type III table
        df_term = float(r["df"])
        p = finite_or_none(r.get("PR(>F)"))
        rows.append({"term": names[str(term)], "df": df_term, "sum_sq": finite_or_none(r["sum_sq"]),
                     "mean_sq": finite_or_none(r["sum_sq"] / df_term) if df_term > 0 else None,
                     "F": finite_or_none(r.get("F")), "p": p, "stars": stars(p)})
    return rows, fit, warns


def anova_from_design(d: Design, error: str) -> dict[str, Any]:
    """The ANOVA entry of ``summary.json`` for one error type (see :func:`two_way_anova`)."""
    out: dict[str, Any] = {"error": error, "typ": ANOVA_TYP, "design": d.kind, "n": d.n,
                           "methods": d.methods, "scenarios": d.scenarios, "notes": list(d.notes),
                           "balanced": d.balanced()}
    reason = d.skip_reason()
    if d.kind == "one-way":
        factor = d.factors[0]
        other = "scenario" if factor == "method" else "method"
        only = (d.scenarios if factor == "method" else d.methods) or ["-"]
        out["notes"].append(f"only one {other} ({only[0]}): one-way ANOVA over {factor}")
    if reason is not None:
        out.update({"skipped": True, "reason": reason, "table": []})
        return out
    rows, fit, warns = factorial_anova(d.data, d.factors)
    out.update({"skipped": False, "formula": str(fit.model.formula), "table": rows,
                "mse": finite_or_none(fit.mse_resid), "df_resid": float(fit.df_resid),
                "residuals": shapiro(fit.resid.to_numpy())})
    if warns:
        out["warnings"] = warns
    return out


def two_way_anova(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                  absolute: bool = False) -> dict[str, Any]:
    """Two-way ANOVA (method x scenario, with interaction, type III) of ``error``.

    Returns ``{"design": "two-way" | "one-way" | "none", "typ": 3, "table": [{"term", "df", "sum_sq",
    "mean_sq", "F", "p", "stars"}], "mse", "df_resid", "residuals": shapiro, "notes", ...}``; when the
    test cannot be done: ``"skipped": True`` and a ``"reason"``.
    """
    return anova_from_design(design(analysis_frame(trials), error, methods, absolute), error)


# ----------------------------------------------------------------------------------------------
# simple main effects and pairwise comparisons
# ----------------------------------------------------------------------------------------------

def nested_levels(d: Design, within: str) -> list[tuple[str, list[str]]]:
    """``[(outer level, inner levels present)]``: for ``within="scenario"`` each scenario with the
    methods that have trials there; for ``within="method"`` each method with its scenarios."""
    if within not in ("scenario", "method"):
        raise ValueError(f"within must be 'scenario' or 'method', got {within!r}")
    if within == "scenario":
        return [(s, [m for m in d.methods if d.col(m, s) is not None]) for s in d.scenarios]
    return [(m, [s for s in d.scenarios if d.col(m, s) is not None]) for m in d.methods]


def _effect_tests(d: Design, within: str) -> dict[str, Any]:
    """Simple main effects and pairwise tests of one factor within each level of the other.

    ``within="scenario"``: effect of the method inside each scenario; ``within="method"``: effect of
    the scenario inside each method.
    """
    results: dict[str, Any] = {}
    reason = d.skip_reason()
    fit = None if reason else d.cell_fit()
    k = len(d.cells)
    for lev, levels in nested_levels(d, within):
        cols = [d.col(*((x, lev) if within == "scenario" else (lev, x))) for x in levels]
        entry: dict[str, Any] = {"levels": levels}
        results[lev] = entry
        if fit is None or len(levels) < 2:
            entry.update({"F": None, "p": None, "reason": reason or "fewer than 2 levels to compare", "pairwise": []})
            continue
        R = np.zeros((len(cols) - 1, k))
        for i in range(len(cols) - 1):
            R[i, cols[i]] = 1.0
            R[i, cols[i + 1]] = -1.0
        ft = fit.f_test(R)
        p = finite_or_none(np.squeeze(ft.pvalue))
        entry.update({"F": finite_or_none(np.squeeze(ft.fvalue)), "df_num": float(ft.df_num),
                      "df_den": float(ft.df_denom), "p": p, "stars": stars(p)})
        pairs: list[dict[str, Any]] = []
        for (a, ca), (b, cb) in itertools.combinations(zip(levels, cols, strict=True), 2):
            r = np.zeros(k)
            r[ca], r[cb] = 1.0, -1.0
            tt = fit.t_test(r)
            pairs.append({"a": a, "b": b, "diff": finite_or_none(np.squeeze(tt.effect)),
                          "se": finite_or_none(np.squeeze(tt.sd)), "t": finite_or_none(np.squeeze(tt.tvalue)),
                          "df": float(tt.df_denom), "p_raw": finite_or_none(np.squeeze(tt.pvalue))})
        raw = [pr["p_raw"] for pr in pairs]
        if all(x is not None for x in raw):
            for pr, pa in zip(pairs, holm(raw), strict=True):
                pr["p_adj"] = pa
                pr["stars"] = stars(pa)
        else:
            for pr in pairs:
                pr.update({"p_adj": None, "stars": "", "reason": "a p-value in the family is undefined"})
        entry["pairwise"] = pairs
    return results


def simple_from_design(d: Design, error: str) -> dict[str, Any]:
    """The simple-effects entry of ``summary.json`` for one error type (see :func:`simple_main_effects`)."""
    reason = d.skip_reason()
    out: dict[str, Any] = {
        "error": error, "p_adjust": P_ADJUST, "p_adjust_family": "the pairs within one level of the other factor",
        "error_term": "pooled MSE of the full (cell-means = two-way with interaction) model",
        "mse": None if reason else finite_or_none(d.cell_fit().mse_resid), "df_resid": d.df_resid,
        "method_within_scenario": _effect_tests(d, "scenario"),
        "scenario_within_method": _effect_tests(d, "method"),
    }
    if reason:
        out["reason"] = reason
    return out


def simple_main_effects(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                        absolute: bool = False) -> dict[str, Any]:
    """Simple main effects with the full model's pooled MSE, and their Holm-adjusted pairwise tests.

    Returns ``{"method_within_scenario": {scenario: {"F", "df_num", "df_den", "p", "stars",
    "pairwise": [{"a", "b", "diff", "se", "t", "df", "p_raw", "p_adj", "stars"}]}},
    "scenario_within_method": {method: {...}}, "error_term": ..., "p_adjust": "holm"}``. Each
    ``pairwise`` list is one Holm family. Undefined entries carry ``None`` and a ``reason``.
    """
    return simple_from_design(design(analysis_frame(trials), error, methods, absolute), error)


def assumptions_from_design(d: Design) -> dict[str, Any]:
    """Shapiro-Wilk per cell and on the cell-means model's residuals; Levene across the cells."""
    cells: dict[str, dict[str, Any]] = {}
    groups = []
    for m in d.methods:
        cells[m] = {}
        for s in d.scenarios:
            v = d.values(m, s)
            cells[m][s] = shapiro(v)
            if v.size:
                groups.append(v)
    if d.df_resid > 0 and d.n >= 3:
        resid = shapiro(d.cell_fit().resid)
    else:
        resid = {"n": d.n, "W": None, "p": None, "reason": "no residual degrees of freedom"}
    return {"shapiro_cells": cells, "shapiro_residuals": resid, "levene": levene(groups, center=LEVENE_CENTER)}


def assumption_checks(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                      absolute: bool = False) -> dict[str, Any]:
    """Shapiro-Wilk per (method, scenario) cell and on the full model's residuals; Levene across cells."""
    return assumptions_from_design(design(analysis_frame(trials), error, methods, absolute))
