"""Descriptive statistics of the docking study: success, errors, accuracy, timing, error reduction.

Every trial with a finite error enters the error statistics, failed ones included (as in the paper:
CL fails all of SW, DC and TW, yet its errors there are in the ANOVA and in Fig. 11).

- Success rate: the fraction ``k / n`` of trials with ``success`` true, per method and scenario,
  with the Wilson score interval (``statsmodels.stats.proportion.proportion_confint(method="wilson")``)
  at level 1 - alpha = 95 %:

      centre = (k + z^2/2) / (n + z^2),   half = z / (n + z^2) * sqrt(k (n - k) / n + z^2 / 4),

  z = 1.96. Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at k = 0 or
  k = n: 9/9 gives [0.701, 1], 0/9 gives [0, 0.299].
- Accuracy: the largest absolute error per method (all trials and successful trials), the reading
  of the paper's "+-5.06 mm and +-1.11 deg".
- Error reduction of method M vs baseline B for error e within scenario s:
  ``r_s = 1 - mean|e_M,s| / mean|e_B,s|`` (mean absolute signed error over all trials of the cell).
  The paper reports "on average" over the scenarios (Fig. 11(d) shows the reduction per scenario),
  so the headline per error type is the mean of ``r_s`` over the scenarios (``mean_over_scenarios``);
  the reduction of the pooled means (``pooled``) is reported beside it. "overall" is the mean of the
  three per-type values, which reproduces the paper's 70.0 % from 74.6, 73.5 and 62.0 %.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from experiments.analysis.stats.schema import (
    ERROR_COLUMNS,
    analysis_frame,
    error_data,
    find_label,
    ordered_methods,
    ordered_scenarios,
)

CI_LEVEL = 0.95
CI_METHOD = "wilson"


def success_counts(trials: pd.DataFrame) -> dict[str, dict[str, dict[str, int]]]:
    """``{method: {scenario: {"success": k, "n": n}}}`` (only cells that have trials)."""
    df = analysis_frame(trials)
    out: dict[str, dict[str, dict[str, int]]] = {}
    for m in ordered_methods(df["method"]):
        sub = df[df["method"] == m]
        out[m] = {}
        for s in ordered_scenarios(sub["scenario"]):
            cell = sub.loc[sub["scenario"] == s, "success"]
            out[m][s] = {"success": int(cell.sum()), "n": int(len(cell))}
    return out


def success_rate(trials: pd.DataFrame) -> dict[str, dict[str, float]]:
    """``{method: {scenario: fraction of successful trials}}`` (only cells that have trials)."""
    return {m: {s: c["success"] / c["n"] for s, c in per.items()} for m, per in success_counts(trials).items()}


def wilson_interval(successes: Any, n: Any, level: float = CI_LEVEL) -> tuple[Any, Any]:
    """(low, high), the Wilson score interval at confidence ``level`` = 1 - alpha (z the 1 - alpha/2
    normal quantile; formula in the module docstring) of the binomial proportions ``successes / n``,
    as fractions: floats for scalar counts, arrays of their broadcast shape for arrays of counts.
    The interval always holds the observed rate k / n (it does in exact arithmetic; the bounds are
    clipped to it where rounding puts them a last bit past it, e.g. high = 1 - 1e-16 at k = n).
    Raises ValueError unless n > 0 and 0 <= successes <= n everywhere."""
    k, m = np.asarray(successes), np.asarray(n)
    if np.any(m <= 0) or np.any(k < 0) or np.any(k > m):
        raise ValueError(f"successes must be in [0, n] with n > 0; got successes={successes}, n={n}")
    low, high = proportion_confint(k, m, alpha=1.0 - level, method=CI_METHOD)
    rate = k / m
    low, high = np.minimum(low, rate), np.maximum(high, rate)
    if k.ndim == 0 and m.ndim == 0:
        return float(low), float(high)
    return np.asarray(low, dtype=float), np.asarray(high, dtype=float)


def success_rate_ci(trials: pd.DataFrame, level: float = CI_LEVEL) -> dict[str, dict[str, dict[str, Any]]]:
    """``{method: {scenario: {"rate", "low", "high", "success", "n"}}}``: success rates with Wilson intervals."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m, per in success_counts(trials).items():
        out[m] = {}
        for s, c in per.items():
            low, high = wilson_interval(c["success"], c["n"], level)
            out[m][s] = {"rate": c["success"] / c["n"], "low": low, "high": high, **c}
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
    """``{error: {"dropped_nonfinite", "by_method": {method: {scenario | "all": descriptives}}}}``."""
    df = analysis_frame(trials)
    out: dict[str, Any] = {}
    for err in ERROR_COLUMNS:
        data, dropped = error_data(df, err, None)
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
    df = analysis_frame(trials)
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
    df = analysis_frame(trials)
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
    df = analysis_frame(trials)
    methods = ordered_methods(df["method"])
    m_lab, b_lab = find_label(methods, method), find_label(methods, baseline)
    if m_lab is None or b_lab is None:
        absent = [n for n, lab in ((method, m_lab), (baseline, b_lab)) if lab is None]
        return {"method": method, "baseline": baseline, "reason": f"no trials for {', '.join(absent)}"}
    out: dict[str, Any] = {"method": m_lab, "baseline": b_lab,
                           "definition": "1 - mean|err_method| / mean|err_baseline|, per scenario; "
                                         "headline = mean over scenarios; overall = mean over error types"}
    heads, pooled_all = [], []
    for err in ERROR_COLUMNS:
        data, _ = error_data(df, err, [m_lab, b_lab])
        absolute = data.assign(value=data["value"].abs())
        per: dict[str, Any] = {}
        for s in ordered_scenarios(data["scenario"]):
            cell = absolute[absolute["scenario"] == s]
            per[s] = _reduction(cell.loc[cell["method"] == m_lab, "value"].to_numpy(),
                                cell.loc[cell["method"] == b_lab, "value"].to_numpy())
        vals = [v["reduction"] for v in per.values() if v["reduction"] is not None]
        head = float(np.mean(vals)) if vals else None
        pooled = _reduction(absolute.loc[absolute["method"] == m_lab, "value"].to_numpy(),
                            absolute.loc[absolute["method"] == b_lab, "value"].to_numpy())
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
    """``1 - mean(a) / mean(b)`` for absolute errors ``a`` (method) and ``b`` (baseline), or a reason."""
    if a.size == 0 or b.size == 0:
        return {"reduction": None, "reason": "no trials for one of the methods"}
    mb = float(b.mean())
    if mb <= 0.0:
        return {"reduction": None, "reason": "baseline mean |error| is zero"}
    return {"reduction": 1.0 - float(a.mean()) / mb, "mean_abs_method": float(a.mean()), "mean_abs_baseline": mb,
            "n_method": int(a.size), "n_baseline": int(b.size)}
