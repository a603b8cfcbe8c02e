"""Statistics of the docking study (paper section V-B), from a trials table to summary.json.

Input: a pandas DataFrame with one row per trial (``DIR/trials.csv``). Required columns
(:data:`REQUIRED_COLUMNS`): ``scenario, localizer, success, x_err_mm, y_err_mm, yaw_err_deg``;
optional: ``controller`` (to tell apart e.g. GR+PID from GR+EKF), ``loc_ms_median`` (timing) and
``condition`` (one value per analysed table; :func:`split_conditions` splits a mixed one).
Errors are the robot's signed pose in the stop frame S when it stops. Every trial with a finite
error enters the error statistics, failed ones included (as in the paper: CL fails all of SW, DC
and TW, yet its errors there are in the ANOVA and in Fig. 11).

Methods and the choices made
----------------------------
- Method label: the localizer name ("gr", "cl"). If the table holds more than one controller, rows
  run with the reference controller (the most common one among the GR/CL rows) keep the plain
  localizer name and the others become "localizer/controller" (e.g. "gr/ekf").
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
  MSE, Holm-adjusted with ``statsmodels.stats.multitest.multipletests(method="holm")``. One family per
  simple effect: the method pairs within one scenario, and the scenario pairs (6 for four scenarios)
  within one method. With two methods the GR-vs-CL family has a single member, so its Holm p equals
  its raw p and the simple-effect p. The paper used Shaffer's modified sequentially rejective
  Bonferroni procedure, which statsmodels does not provide; Holm's procedure is the sequentially
  rejective Bonferroni baseline that Shaffer's refines (Shaffer's adjusted p <= Holm's), so Holm is
  the conservative choice: anything significant here would be under Shaffer too.
- Stars as in Fig. 11: **** p < 1e-4, *** p < 1e-3, ** p < 1e-2, * p < 0.05, "ns" otherwise.
- Error reduction of method M vs baseline B for error e within scenario s:
  ``r_s = 1 - mean|e_M,s| / mean|e_B,s|`` (mean absolute signed error over all trials of the cell).
  The paper reports "on average" over the scenarios (Fig. 11(d) shows the reduction per scenario),
  so the headline per error type is the mean of ``r_s`` over the scenarios (``mean_over_scenarios``);
  the reduction of the pooled means (``pooled``) is reported beside it. "overall" is the mean of the
  three per-type values, which reproduces the paper's 70.0 % from 74.6, 73.5 and 62.0 %.
- Success rate: fraction of trials with ``success`` true, per method and scenario.
- Accuracy: largest absolute error per method (all trials and successful trials), the reading of
  the paper's "+-5.06 mm and +-1.11 deg".

No NaN is ever presented as a result: a statistic that cannot be computed is ``None`` with a
``reason`` next to it, and :func:`summarize` returns plain Python types (``json.dumps`` with
``allow_nan=False`` accepts it).
"""

from __future__ import annotations

import gc
import itertools
import json
import math
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import statsmodels.api as sm
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.multitest import multipletests

from experiments import paper_reference as paper
from experiments.io import write_atomic

REQUIRED_COLUMNS: tuple[str, ...] = ("scenario", "localizer", "success", "x_err_mm", "y_err_mm", "yaw_err_deg")
ERROR_COLUMNS: tuple[str, ...] = paper.ERROR_COLUMNS
ANOVA_TYP = 3
LEVENE_CENTER = "median"
P_ADJUST = "holm"
ALPHA = 0.05
_REL_ZERO = 1e-12  # residual SS below this fraction of the total SS counts as zero variance


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------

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


def _num(x: Any) -> float | None:
    """A finite Python float, or None."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _jsonable(obj: Any) -> Any:
    """Recursively convert numpy/pandas scalars and containers to JSON types; NaN/inf -> None."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _num(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def _order(values: Iterable[Any], preferred: Sequence[str]) -> list[str]:
    """Unique values as strings, ``preferred`` ones first in that order (case-insensitive), rest sorted."""
    vals = sorted({str(v) for v in values})
    pref = [p.lower() for p in preferred]
    first = sorted((v for v in vals if v.lower() in pref), key=lambda v: pref.index(v.lower()))
    return first + [v for v in vals if v.lower() not in pref]


def ordered_methods(values: Iterable[Any]) -> list[str]:
    """Unique method labels: gr, cl first, the rest sorted."""
    return _order(values, [a.lower() for a in paper.ALGORITHMS])


def ordered_scenarios(values: Iterable[Any]) -> list[str]:
    """Unique scenarios: the paper's SC, SW, DC, TW first, the rest sorted."""
    return _order(values, paper.SCENARIOS)


def _find(labels: Sequence[str], name: str) -> str | None:
    """The label in ``labels`` equal to ``name`` ignoring case, or None."""
    for lab in labels:
        if lab.lower() == name.lower():
            return lab
    return None


def validate_trials(trials: pd.DataFrame, required: Sequence[str] = REQUIRED_COLUMNS) -> pd.DataFrame:
    """Check ``trials`` and return a normalised copy (string factors, boolean success, float errors).

    Raises ValueError naming any missing columns, for a ``success`` column that is not boolean-like,
    and for a table mixing several ``condition`` values (see :func:`split_conditions`).
    """
    if not isinstance(trials, pd.DataFrame):
        raise ValueError(f"trials must be a pandas DataFrame, got {type(trials).__name__}")
    missing = [c for c in required if c not in trials.columns]
    if missing:
        raise ValueError(f"trials table is missing required column(s): {', '.join(missing)}")
    if "condition" in trials.columns and trials["condition"].nunique(dropna=False) > 1:
        conds = ", ".join(sorted(str(c) for c in trials["condition"].unique()))
        raise ValueError(f"trials hold several conditions ({conds}); analyse one at a time, "
                         "e.g. with split_conditions(trials)")
    df = trials.copy()
    for col in ("scenario", "localizer", "controller"):
        if col in df.columns:
            df[col] = df[col].astype(str)
    if "success" in df.columns:
        df["success"] = _as_bool(df["success"], "success")
    if "collided" in df.columns:
        df["collided"] = _as_bool(df["collided"], "collided")
    for col in (*ERROR_COLUMNS, "loc_ms_median"):
        if col in df.columns:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    return df


def split_conditions(trials: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """``{condition: rows}`` for a table with a ``condition`` column ("paper", "hard"), else ``{"": trials}``."""
    if "condition" not in trials.columns:
        return {"": trials}
    return {str(c): g.reset_index(drop=True) for c, g in trials.groupby(trials["condition"].astype(str), sort=True)}


def _as_bool(s: pd.Series, name: str) -> pd.Series:
    if s.dtype == bool:
        return s
    mapping = {"true": True, "false": False, "1": True, "0": False, "1.0": True, "0.0": False,
               "yes": True, "no": False}
    out = s.map(lambda v: mapping.get(str(v).strip().lower()))
    if out.isna().any():
        bad = sorted({str(v) for v, o in zip(s, out, strict=True) if o is None or o != o})[:5]
        raise ValueError(f"column {name!r} must be boolean (True/False, 1/0); got {bad}")
    return out.astype(bool)


def method_labels(trials: pd.DataFrame) -> pd.Series:
    """One label per trial: the localizer name, or "localizer/controller" off the reference controller.

    The reference controller is the most common controller among GR/CL rows (or among all rows if
    there are none); with a single controller in the table every label is the plain localizer name.
    """
    loc = trials["localizer"].astype(str)
    if "controller" not in trials.columns:
        return loc.rename("method")
    ctrl = trials["controller"].astype(str)
    if ctrl.nunique() <= 1:
        return loc.rename("method")
    paper_rows = loc.str.lower().isin([a.lower() for a in paper.ALGORITHMS])
    pool = ctrl[paper_rows] if paper_rows.any() else ctrl
    counts = pool.value_counts()
    ref = sorted(counts[counts == counts.max()].index)[0]
    return loc.where(ctrl == ref, loc + "/" + ctrl).rename("method")


def _frame(trials: pd.DataFrame) -> pd.DataFrame:
    df = validate_trials(trials)
    df["method"] = method_labels(df)
    return df


def _error_data(df: pd.DataFrame, error: str, methods: Sequence[str] | None) -> tuple[pd.DataFrame, int]:
    """Columns (method, scenario, value) for finite values of ``error``; also the number dropped."""
    if error not in df.columns:
        raise ValueError(f"trials table is missing required column(s): {error}")
    sub = df if methods is None else df[df["method"].isin(list(methods))]
    vals = sub[error].to_numpy(dtype=float)
    ok = np.isfinite(vals)
    data = pd.DataFrame({"method": sub["method"].to_numpy()[ok], "scenario": sub["scenario"].to_numpy()[ok],
                         "value": vals[ok]})
    return data, int((~ok).sum())


def default_anova_methods(methods: Sequence[str]) -> list[str]:
    """GR and CL when both are present (the paper's comparison), else every method."""
    gr, cl = _find(methods, "gr"), _find(methods, "cl")
    if gr is not None and cl is not None:
        return [gr, cl]
    return list(methods)


# ----------------------------------------------------------------------------------------------
# descriptive statistics
# ----------------------------------------------------------------------------------------------

def success_rate(trials: pd.DataFrame) -> dict[str, dict[str, float]]:
    """``{method: {scenario: fraction of successful trials}}`` (only cells that have trials)."""
    df = _frame(trials)
    out: dict[str, dict[str, float]] = {}
    for m in ordered_methods(df["method"]):
        sub = df[df["method"] == m]
        out[m] = {s: float(sub.loc[sub["scenario"] == s, "success"].mean())
                  for s in ordered_scenarios(sub["scenario"])}
    return out


def success_counts(trials: pd.DataFrame) -> dict[str, dict[str, dict[str, int]]]:
    """``{method: {scenario: {"success": k, "n": n}}}``."""
    df = _frame(trials)
    out: dict[str, dict[str, dict[str, int]]] = {}
    for m in ordered_methods(df["method"]):
        sub = df[df["method"] == m]
        out[m] = {}
        for s in ordered_scenarios(sub["scenario"]):
            cell = sub.loc[sub["scenario"] == s, "success"]
            out[m][s] = {"success": int(cell.sum()), "n": int(len(cell))}
    return out


def _describe(values: np.ndarray) -> dict[str, Any]:
    n = int(values.size)
    if n == 0:
        return {"n": 0, "reason": "no finite values"}
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {"n": n, "mean": float(values.mean()), "sd": float(values.std(ddof=1)) if n >= 2 else None,
            "median": float(med), "q1": float(q1), "q3": float(q3), "min": float(values.min()),
            "max": float(values.max()), "mean_abs": float(np.abs(values).mean()),
            "max_abs": float(np.abs(values).max())}


def error_summary(trials: pd.DataFrame) -> dict[str, Any]:
    """``{error: {method: {scenario | "all": descriptives}}}`` over trials with a finite error."""
    df = _frame(trials)
    out: dict[str, Any] = {}
    for err in ERROR_COLUMNS:
        data, dropped = _error_data(df, err, None)
        per: dict[str, Any] = {}
        for m in ordered_methods(df["method"]):
            dm = data[data["method"] == m]
            per[m] = {s: _describe(dm.loc[dm["scenario"] == s, "value"].to_numpy())
                      for s in ordered_scenarios(df.loc[df["method"] == m, "scenario"])}
            per[m]["all"] = _describe(dm["value"].to_numpy())
        out[err] = {"dropped_nonfinite": dropped, "by_method": per}
    return out


def accuracy(trials: pd.DataFrame) -> dict[str, Any]:
    """Largest |error| per method, over all trials and over successful ones (the paper's +- bound)."""
    df = _frame(trials)
    out: dict[str, Any] = {}
    for m in ordered_methods(df["method"]):
        sub = df[df["method"] == m]
        out[m] = {}
        for key, rows in (("all", sub), ("successful", sub[sub["success"]])):
            entry: dict[str, Any] = {"n": int(len(rows))}
            for err in ERROR_COLUMNS:
                v = rows[err].to_numpy(dtype=float)
                v = np.abs(v[np.isfinite(v)])
                entry[f"max_abs_{err}"] = float(v.max()) if v.size else None
                entry[f"mean_abs_{err}"] = float(v.mean()) if v.size else None
            pos = [entry[f"max_abs_{e}"] for e in ("x_err_mm", "y_err_mm") if entry[f"max_abs_{e}"] is not None]
            entry["max_abs_position_mm"] = max(pos) if pos else None
            out[m][key] = entry
    return out


def timing(trials: pd.DataFrame) -> dict[str, Any]:
    """Median over trials of the per-trial median localizer time (ms), per method."""
    df = _frame(trials)
    if "loc_ms_median" not in df.columns:
        return {"reason": "no loc_ms_median column"}
    out: dict[str, Any] = {}
    for m in ordered_methods(df["method"]):
        v = df.loc[df["method"] == m, "loc_ms_median"].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        out[m] = {"median_ms": float(np.median(v)) if v.size else None, "n": int(v.size)}
    return out


def error_reduction(trials: pd.DataFrame, method: str = "gr", baseline: str = "cl") -> dict[str, Any]:
    """Error reduction of ``method`` vs ``baseline``: ``1 - mean|e_method| / mean|e_baseline|``.

    Per error type: ``per_scenario`` (scenarios both methods ran), ``mean_over_scenarios`` (the
    headline, the paper's "on average") and ``pooled`` (ratio of the means over all trials).
    ``overall``: mean of the per-type headline values (and of the pooled values). Fractions, not %.
    """
    df = _frame(trials)
    methods = ordered_methods(df["method"])
    m_lab, b_lab = _find(methods, method), _find(methods, baseline)
    if m_lab is None or b_lab is None:
        absent = [n for n, lab in ((method, m_lab), (baseline, b_lab)) if lab is None]
        return {"method": method, "baseline": baseline, "reason": f"no trials for {', '.join(absent)}"}
    out: dict[str, Any] = {"method": m_lab, "baseline": b_lab,
                           "definition": "1 - mean|err_method| / mean|err_baseline|, per scenario; "
                                         "headline = mean over scenarios; overall = mean over error types"}
    heads, pooled_all = [], []
    for err in ERROR_COLUMNS:
        data, _ = _error_data(df, err, [m_lab, b_lab])
        per: dict[str, Any] = {}
        for s in ordered_scenarios(data["scenario"]):
            a = data.loc[(data["method"] == m_lab) & (data["scenario"] == s), "value"].abs()
            b = data.loc[(data["method"] == b_lab) & (data["scenario"] == s), "value"].abs()
            per[s] = _reduction(a.to_numpy(), b.to_numpy())
        vals = [v["reduction"] for v in per.values() if v["reduction"] is not None]
        head = float(np.mean(vals)) if vals else None
        pooled = _reduction(data.loc[data["method"] == m_lab, "value"].abs().to_numpy(),
                            data.loc[data["method"] == b_lab, "value"].abs().to_numpy())
        out[err] = {"per_scenario": per, "mean_over_scenarios": head, "pooled": pooled["reduction"],
                    **({"reason": "no scenario with a defined reduction"} if head is None else {})}
        heads.append(head)
        pooled_all.append(pooled["reduction"])
    ok = [h for h in heads if h is not None]
    okp = [p for p in pooled_all if p is not None]
    out["overall"] = {"mean_over_scenarios": float(np.mean(ok)) if len(ok) == len(heads) else None,
                      "pooled": float(np.mean(okp)) if len(okp) == len(pooled_all) else None}
    if len(ok) != len(heads):
        out["overall"]["reason"] = "an error type has no defined reduction"
    return out


def _reduction(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    if a.size == 0 or b.size == 0:
        return {"reduction": None, "reason": "no trials for one of the methods"}
    mb = float(b.mean())
    if mb <= 0.0:
        return {"reduction": None, "reason": "baseline mean |error| is zero"}
    return {"reduction": 1.0 - float(a.mean()) / mb, "mean_abs_method": float(a.mean()), "mean_abs_baseline": mb,
            "n_method": int(a.size), "n_baseline": int(b.size)}


# ----------------------------------------------------------------------------------------------
# assumptions
# ----------------------------------------------------------------------------------------------

def _call_quiet(fn, *args, **kwargs) -> tuple[Any, list[str]]:
    """Call ``fn`` recording (not raising) warnings; returns (result, warning messages)."""
    with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
        warnings.simplefilter("always")
        res = fn(*args, **kwargs)
    return res, [str(w.message) for w in caught]


def shapiro(values: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Shapiro-Wilk on ``values``: ``{"n", "W", "p"}`` or ``{"n", "W": None, "p": None, "reason"}``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n < 3:
        return {"n": n, "W": None, "p": None, "reason": "fewer than 3 values"}
    if float(v.max() - v.min()) <= 1e-12 * max(1.0, float(np.abs(v).max())):
        return {"n": n, "W": None, "p": None, "reason": "zero variance"}
    res, warns = _call_quiet(sps.shapiro, v)
    W, p = _num(res.statistic), _num(res.pvalue)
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
    res, warns = _call_quiet(sps.levene, *gs, center=center)
    W, p = _num(res.statistic), _num(res.pvalue)
    if W is None or p is None:
        return {**base, "W": None, "p": None, "reason": "Levene undefined: " + "; ".join(warns)}
    return {**base, "W": W, "p": p, "equal_variance_at_0.05": p > ALPHA}


# ----------------------------------------------------------------------------------------------
# ANOVA, simple main effects, pairwise comparisons
# ----------------------------------------------------------------------------------------------

class _Design:
    """The data of one error type prepared for the factorial analysis (internal)."""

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

    def skip_reason(self) -> str | None:
        if self.kind == "none":
            return "only one method and one scenario: no factor to test"
        if self.df_resid <= 0:
            return "no residual degrees of freedom (one trial per cell)"
        fit = self.cell_fit()
        if float(fit.ssr) <= _REL_ZERO * max(self.ss_total, 1e-300):
            return "zero residual variance within cells: F and t statistics undefined"
        return None


def _design(df: pd.DataFrame, error: str, methods: Sequence[str] | None, absolute: bool = False) -> _Design:
    all_methods = ordered_methods(df["method"])
    chosen = default_anova_methods(all_methods) if methods is None else [m for m in methods if m in all_methods]
    notes: list[str] = []
    unknown = [] if methods is None else [m for m in methods if m not in all_methods]
    if unknown:
        notes.append(f"methods without trials ignored: {', '.join(unknown)}")
    data, dropped = _error_data(df, error, chosen)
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
    return _Design(data.reset_index(drop=True), methods_present, scen, notes)


def _anova_from_design(d: _Design, error: str) -> dict[str, Any]:
    out: dict[str, Any] = {"error": error, "typ": ANOVA_TYP, "design": d.kind, "n": d.n,
                           "methods": d.methods, "scenarios": d.scenarios, "notes": list(d.notes),
                           "balanced": _balanced(d)}
    reason = d.skip_reason()
    if d.kind == "one-way":
        factor = "method" if len(d.methods) >= 2 else "scenario"
        other = "scenario" if factor == "method" else "method"
        only = (d.scenarios if factor == "method" else d.methods) or ["-"]
        out["notes"].append(f"only one {other} ({only[0]}): one-way ANOVA over {factor}")
    if reason is not None:
        out.update({"skipped": True, "reason": reason, "table": []})
        return out
    if d.kind == "two-way":
        formula = "value ~ C(method, Sum) * C(scenario, Sum)"
        names = {"C(method, Sum)": "method", "C(scenario, Sum)": "scenario",
                 "C(method, Sum):C(scenario, Sum)": "method:scenario", "Residual": "Residual"}
    else:
        factor = "method" if len(d.methods) >= 2 else "scenario"
        formula = f"value ~ C({factor}, Sum)"
        names = {f"C({factor}, Sum)": factor, "Residual": "Residual"}
    fit = smf.ols(formula, data=d.data).fit()
    table, warns = _call_quiet(anova_lm, fit, typ=ANOVA_TYP)
    rows = []
    for term, r in table.iterrows():
        if term not in names:
            continue  # the intercept row of a type III table
        df_term = float(r["df"])
        rows.append({"term": names[str(term)], "df": df_term, "sum_sq": _num(r["sum_sq"]),
                     "mean_sq": _num(r["sum_sq"] / df_term) if df_term > 0 else None,
                     "F": _num(r.get("F")), "p": _num(r.get("PR(>F)")), "stars": stars(_num(r.get("PR(>F)")))})
    out.update({"skipped": False, "formula": formula, "table": rows, "mse": _num(fit.mse_resid),
                "df_resid": float(fit.df_resid), "residuals": shapiro(fit.resid.to_numpy())})
    if warns:
        out["warnings"] = warns
    return out


def _balanced(d: _Design) -> bool:
    sizes = d.data.groupby(["method", "scenario"]).size()
    return bool(len(sizes) > 0 and sizes.nunique() == 1 and len(sizes) == len(d.methods) * len(d.scenarios))


def two_way_anova(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                  absolute: bool = False) -> dict[str, Any]:
    """Two-way ANOVA (method x scenario, with interaction, type III) of ``error``.

    Returns ``{"design": "two-way" | "one-way" | "none", "typ": 3, "table": [{"term", "df", "sum_sq",
    "mean_sq", "F", "p", "stars"}], "mse", "df_resid", "residuals": shapiro, "notes", ...}``; when the
    test cannot be done: ``"skipped": True`` and a ``"reason"``.
    """
    return _anova_from_design(_design(_frame(trials), error, methods, absolute), error)


def _effect_tests(d: _Design, within: str) -> dict[str, Any]:
    """Simple main effects and pairwise tests of one factor within each level of the other.

    ``within="scenario"``: effect of the method inside each scenario; ``within="method"``: effect of
    the scenario inside each method.
    """
    outer, inner = (d.scenarios, d.methods) if within == "scenario" else (d.methods, d.scenarios)
    results: dict[str, Any] = {}
    reason = d.skip_reason()
    fit = None if reason else d.cell_fit()
    for lev in outer:
        levels = [x for x in inner if d.col(*((x, lev) if within == "scenario" else (lev, x))) is not None]
        cols = [d.col(*((x, lev) if within == "scenario" else (lev, x))) for x in levels]
        entry: dict[str, Any] = {"levels": levels}
        if fit is None:
            entry.update({"F": None, "p": None, "reason": reason, "pairwise": []})
            results[lev] = entry
            continue
        if len(levels) < 2:
            entry.update({"F": None, "p": None, "reason": "fewer than 2 levels to compare", "pairwise": []})
            results[lev] = entry
            continue
        k = len(d.cells)
        R = np.zeros((len(cols) - 1, k))
        for i in range(len(cols) - 1):
            R[i, cols[i]] = 1.0
            R[i, cols[i + 1]] = -1.0
        ft = fit.f_test(R)
        p = _num(np.squeeze(ft.pvalue))
        entry.update({"F": _num(np.squeeze(ft.fvalue)), "df_num": float(ft.df_num), "df_den": float(ft.df_denom),
                      "p": p, "stars": stars(p)})
        pairs: list[dict[str, Any]] = []
        for (a, ca), (b, cb) in itertools.combinations(zip(levels, cols, strict=True), 2):
            r = np.zeros(k)
            r[ca], r[cb] = 1.0, -1.0
            tt = fit.t_test(r)
            pairs.append({"a": a, "b": b, "diff": _num(np.squeeze(tt.effect)), "se": _num(np.squeeze(tt.sd)),
                          "t": _num(np.squeeze(tt.tvalue)), "df": float(tt.df_denom),
                          "p_raw": _num(np.squeeze(tt.pvalue))})
        raw: list[float | None] = [pr["p_raw"] for pr in pairs]
        known = [x for x in raw if x is not None]
        if len(known) == len(raw):
            adj = known if len(known) == 1 else _holm(known)  # a family of one needs no adjustment
            for pr, pa in zip(pairs, adj, strict=True):
                pr["p_adj"] = _num(pa)
                pr["stars"] = stars(_num(pa))
        else:
            for pr in pairs:
                pr.update({"p_adj": None, "stars": "", "reason": "a p-value in the family is undefined"})
        entry["pairwise"] = pairs
        results[lev] = entry
    return results


def _holm(pvals: list[float]) -> list[float]:
    """Holm-adjusted p-values via statsmodels' ``multipletests``.

    Its holm branch calls ``gc.collect()``, which costs a full collection of the caller's heap (a
    quarter of a second with matplotlib loaded); freezing the existing objects for the call keeps
    that collection to the call's own garbage. ``unfreeze`` puts everything back as it was.
    """
    gc.freeze()
    try:
        return [float(p) for p in multipletests(pvals, alpha=ALPHA, method=P_ADJUST)[1]]
    finally:
        gc.unfreeze()


def simple_main_effects(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                        absolute: bool = False) -> dict[str, Any]:
    """Simple main effects with the full model's pooled MSE, and their Holm-adjusted pairwise tests.

    Returns ``{"method_within_scenario": {scenario: {"F", "df_num", "df_den", "p", "stars",
    "pairwise": [{"a", "b", "diff", "se", "t", "df", "p_raw", "p_adj", "stars"}]}},
    "scenario_within_method": {method: {...}}, "error_term": ..., "p_adjust": "holm"}``. Each
    ``pairwise`` list is one Holm family. Undefined entries carry ``None`` and a ``reason``.
    """
    return _simple_from_design(_design(_frame(trials), error, methods, absolute), error)


def _simple_from_design(d: _Design, error: str) -> dict[str, Any]:
    reason = d.skip_reason()
    out: dict[str, Any] = {
        "error": error, "p_adjust": P_ADJUST, "p_adjust_family": "the pairs within one level of the other factor",
        "error_term": "pooled MSE of the full (cell-means = two-way with interaction) model",
        "mse": None if reason else _num(d.cell_fit().mse_resid), "df_resid": d.df_resid,
        "method_within_scenario": _effect_tests(d, "scenario"),
        "scenario_within_method": _effect_tests(d, "method"),
    }
    if reason:
        out["reason"] = reason
    return out


def pairwise_table(simple: dict[str, Any]) -> list[dict[str, Any]]:
    """Flatten the pairwise results of :func:`simple_main_effects` into rows with a ``family`` field."""
    rows: list[dict[str, Any]] = []
    for fam, key in (("method_within_scenario", "scenario"), ("scenario_within_method", "method")):
        for lev, entry in simple.get(fam, {}).items():
            for pr in entry.get("pairwise", []):
                rows.append({"family": fam, key: lev, **pr})
    return rows


def assumption_checks(trials: pd.DataFrame, error: str, methods: Sequence[str] | None = None,
                      absolute: bool = False) -> dict[str, Any]:
    """Shapiro-Wilk per (method, scenario) cell and on the full model's residuals; Levene across cells."""
    d = _design(_frame(trials), error, methods, absolute)
    return _assumptions_from_design(d)


def _assumptions_from_design(d: _Design) -> dict[str, Any]:
    cells: dict[str, dict[str, Any]] = {}
    groups = []
    for m in d.methods:
        cells[m] = {}
        for s in d.scenarios:
            v = d.data.loc[(d.data["method"] == m) & (d.data["scenario"] == s), "value"].to_numpy()
            cells[m][s] = shapiro(v)
            if v.size:
                groups.append(v)
    if d.df_resid > 0 and d.n >= 3:
        resid = shapiro(d.cell_fit().resid)
    else:
        resid = {"n": d.n, "W": None, "p": None, "reason": "no residual degrees of freedom"}
    return {"shapiro_cells": cells, "shapiro_residuals": resid, "levene": levene(groups, center=LEVENE_CENTER)}


# ----------------------------------------------------------------------------------------------
# the whole summary
# ----------------------------------------------------------------------------------------------

def summarize(trials: pd.DataFrame, *, method: str = "gr", baseline: str = "cl",
              anova_methods: Sequence[str] | None = None, absolute: bool = False) -> dict[str, Any]:
    """Everything for ``summary.json``, as plain JSON types.

    Keys: ``n_trials``, ``methods``, ``scenarios``, ``success_rate`` ``{method: {scenario: float}}``,
    ``success_counts``, ``errors``, ``accuracy``, ``timing``, ``error_reduction``, ``assumptions``,
    ``anova``, ``simple_effects`` (each ``{error: ...}``), ``choices`` (the methods used) and
    ``paper`` (:func:`experiments.paper_reference.as_dict`). The ANOVA family is ``anova_methods``,
    by default ``method`` and ``baseline`` if both have trials, else every method. ``absolute=True`` runs the assumption
    checks, ANOVA and simple effects on |error| instead of the signed error (the paper's analysis,
    and the default, uses the signed error).
    """
    df = _frame(trials)
    out: dict[str, Any] = {
        "n_trials": int(len(df)),
        "methods": ordered_methods(df["method"]),
        "scenarios": ordered_scenarios(df["scenario"]),
        "success_rate": success_rate(df),
        "success_counts": success_counts(df),
        "errors": error_summary(df),
        "accuracy": accuracy(df),
        "timing": timing(df),
        "error_reduction": error_reduction(df, method=method, baseline=baseline),
        "assumptions": {}, "anova": {}, "simple_effects": {},
    }
    if "controller" in df.columns:
        out["controllers"] = sorted(df["controller"].unique().tolist())
    if anova_methods is None:
        labs = out["methods"]
        m_lab, b_lab = _find(labs, method), _find(labs, baseline)
        if m_lab is not None and b_lab is not None and m_lab != b_lab:
            anova_methods = [m_lab, b_lab]  # the compared pair (GR vs CL for the paper)
    for err in ERROR_COLUMNS:
        d = _design(df, err, anova_methods, absolute)
        out["assumptions"][err] = _assumptions_from_design(d)
        out["anova"][err] = _anova_from_design(d, err)
        out["simple_effects"][err] = _simple_from_design(d, err)
    out["choices"] = {
        "anova": f"statsmodels ols + anova_lm(typ={ANOVA_TYP}), sum-to-zero coding, method x scenario with "
                 "interaction, between-subjects; types I/II/III agree for a balanced design",
        "levene_center": LEVENE_CENTER,
        "simple_effects_error_term": "pooled MSE of the full model",
        "p_adjust": "Holm (statsmodels multipletests); the paper used Shaffer's modified sequentially rejective "
                    "Bonferroni, not available in statsmodels, which Holm bounds conservatively",
        "p_adjust_family": "pairs within one level of the other factor",
        "error_reduction": "1 - mean|err_GR| / mean|err_CL| per scenario, averaged over scenarios; overall = "
                           "mean over the three error types",
        "errors_include_failed_trials": True,
        "anova_response": "absolute error" if absolute else "signed error",
    }
    out["paper"] = paper.as_dict()
    return _jsonable(out)


# ----------------------------------------------------------------------------------------------
# ours beside the paper
# ----------------------------------------------------------------------------------------------

def _pct(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{100.0 * x:.{digits}f} %"


def _p(p: float | None) -> str:
    if p is None:
        return "-"
    return f"p = {p:.3f} {stars(p)}" if p >= 1e-3 else f"p = {p:.1e} {stars(p)}"


def comparison_rows(summary: dict[str, Any]) -> list[dict[str, str]]:
    """Rows ``{"section", "quantity", "ours", "paper"}`` of our results beside the published ones."""
    rows: list[dict[str, str]] = []

    def add(section: str, quantity: str, ours: str, theirs: str) -> None:
        rows.append({"section": section, "quantity": quantity, "ours": ours, "paper": theirs})

    methods = summary.get("methods", [])
    scen_all = list(dict.fromkeys([*paper.SCENARIOS, *summary.get("scenarios", [])]))
    counts = summary.get("success_counts", {})
    for m in list(dict.fromkeys([*(a.lower() for a in paper.ALGORITHMS), *methods])):
        lab = _find(methods, m) or m
        pname = paper.paper_name(lab)
        for s in scen_all:
            c = counts.get(lab, {}).get(s)
            ours = "-" if c is None else f"{_pct(c['success'] / c['n'], 0)} ({c['success']}/{c['n']})"
            theirs = _pct(paper.SUCCESS_RATE[pname][s], 0) if pname and s in paper.SUCCESS_RATE[pname] else "-"
            if ours != "-" or theirs != "-":
                add("Success rate", f"{lab.upper() if pname else lab} {s}", ours, theirs)

    er = summary.get("error_reduction", {})
    m_lab, b_lab = str(er.get("method", "gr")), str(er.get("baseline", "cl"))
    is_paper_pair = (m_lab.lower(), b_lab.lower()) == ("gr", "cl")
    sec = f"Error reduction {m_lab.upper() if is_paper_pair else m_lab} vs {b_lab.upper() if is_paper_pair else b_lab}"
    for err in ERROR_COLUMNS:
        e = er.get(err, {})
        ours = _pct(e.get("mean_over_scenarios"))
        if e.get("pooled") is not None:
            ours += f" (pooled {_pct(e.get('pooled'))})"
        add(sec, paper.ERROR_LABELS[err].split(" ")[0], ours,
            _pct(paper.ERROR_REDUCTION[err]) if is_paper_pair else "- (paper: GR vs CL only)")
    ov = er.get("overall", {})
    add(sec, "overall", _pct(ov.get("mean_over_scenarios")),
        _pct(paper.ERROR_REDUCTION["overall"]) if is_paper_pair else "-")

    gr = _find(methods, "gr")
    acc = summary.get("accuracy", {}).get(gr, {}).get("all", {}) if gr else {}
    pos, yaw = acc.get("max_abs_position_mm"), acc.get("max_abs_yaw_err_deg")
    add("Accuracy GR (max |error|)", "position", "-" if pos is None else f"+-{pos:.2f} mm",
        f"+-{paper.ACCURACY_GR['position_mm']:.2f} mm")
    add("Accuracy GR (max |error|)", "yaw", "-" if yaw is None else f"+-{yaw:.2f} deg",
        f"+-{paper.ACCURACY_GR['yaw_deg']:.2f} deg")

    tim = summary.get("timing", {})
    for a in paper.ALGORITHMS:
        lab = _find(methods, a)
        t = tim.get(lab, {}).get("median_ms") if lab else None
        add("Time per step (ours: localizer only)", a, "-" if t is None else f"{t:.1f} ms",
            f"{paper.TIMING_MS[a]:.1f} ms")

    def short(err: str) -> str:
        return paper.ERROR_LABELS[err].split(" ")[0]

    for err in ERROR_COLUMNS:
        an = summary.get("anova", {}).get(err, {})
        inter = next((r for r in an.get("table", []) if r["term"] == "method:scenario"), None)
        if inter is not None and inter.get("F") is not None:
            ours = f"F({inter['df']:.0f}, {an.get('df_resid', 0):.0f}) = {inter['F']:.2f}, {_p(inter['p'])}"
        else:
            ours = f"- ({an.get('reason') or an.get('design', 'no two-way design')})"
        add("Two-way ANOVA: method x scenario interaction", short(err), ours,
            f"p < {paper.INTERACTION_P_BELOW[err]:g}")

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        pub = paper.SIMPLE_EFFECT_ALGORITHM[err]
        for s in scen_all:
            ent = se.get("method_within_scenario", {}).get(s)
            if ent is None and s not in paper.SCENARIOS:
                continue
            theirs = f"p < {pub['p_below']:g}" if s in pub["significant_in"] else "not significant"
            add("Simple main effect of the method within scenario", f"{short(err)} {s}",
                "-" if ent is None else _p(ent.get("p")), theirs)

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        for s in scen_all:
            ent = se.get("method_within_scenario", {}).get(s)
            pw = next((pr for pr in (ent or {}).get("pairwise", [])
                       if {pr["a"].lower(), pr["b"].lower()} == {"gr", "cl"}), None)
            if pw is None and s not in paper.SCENARIOS:
                continue
            theirs = "significant" if s in paper.PAIRWISE_ALGORITHM[err] else "not significant"
            add("Pairwise GR vs CL (ours Holm, paper Shaffer)", f"{short(err)} {s}",
                "-" if pw is None else _p(pw.get("p_adj")), theirs)

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        pub_s = paper.SIMPLE_EFFECT_SCENARIO[err]
        for a in paper.ALGORITHMS:
            lab = _find(methods, a)
            ent = se.get("scenario_within_method", {}).get(lab) if lab else None
            add("Simple main effect of the scenario within method", f"{short(err)} {a}",
                "-" if ent is None else _p(ent.get("p")),
                f"p < {pub_s['p_below']:g}" if a in pub_s["significant_in"] else "not significant")
    return rows


def format_comparison(summary: dict[str, Any]) -> str:
    """A plain-text table of our results beside the paper's, grouped by section."""
    rows = comparison_rows(summary)
    wq = max([len(r["quantity"]) for r in rows] + [8])
    wo = max([len(r["ours"]) for r in rows] + [4])
    lines: list[str] = []
    section = None
    for r in rows:
        if r["section"] != section:
            section = r["section"]
            if lines:
                lines.append("")
            lines.append(section)
            lines.append(f"  {'':<{wq}}  {'ours':<{wo}}  paper")
        lines.append(f"  {r['quantity']:<{wq}}  {r['ours']:<{wo}}  {r['paper']}")
    notes = []
    for err in ERROR_COLUMNS:
        an = summary.get("anova", {}).get(err, {})
        notes += [f"{err}: {n}" for n in an.get("notes", [])]
        if an.get("skipped"):
            notes.append(f"{err}: ANOVA skipped: {an.get('reason')}")
    if notes:
        lines += ["", "Notes", *(f"  {n}" for n in notes)]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# results files
# ----------------------------------------------------------------------------------------------

def write_summary_json(summary: dict[str, Any], path: str | Path) -> Path:
    """Write ``summary`` as strict JSON (no NaN) atomically; returns the path."""
    text = json.dumps(_jsonable(summary), indent=2, allow_nan=False)
    return write_atomic(path, text + "\n")


__all__ = ["ALPHA", "ANOVA_TYP", "ERROR_COLUMNS", "LEVENE_CENTER", "P_ADJUST", "REQUIRED_COLUMNS", "accuracy",
           "assumption_checks", "comparison_rows", "default_anova_methods", "error_reduction", "error_summary",
           "format_comparison", "levene", "method_labels", "ordered_methods", "ordered_scenarios", "pairwise_table",
           "shapiro", "simple_main_effects", "split_conditions", "stars", "success_counts", "success_rate",
           "summarize", "timing", "two_way_anova", "validate_trials", "write_summary_json"]
