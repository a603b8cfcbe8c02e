"""The trials table the statistics read, checked once, and the labels and orders they report in.

Input: a pandas DataFrame with one row per trial (``DIR/trials.csv``). Required columns
(:data:`REQUIRED_COLUMNS`): ``scenario, localizer, success, x_err_mm, y_err_mm, yaw_err_deg``;
optional: ``controller`` (to tell apart e.g. GR+PID from GR+EKF), ``collided``, ``loc_ms_median``
(timing) and ``condition`` (one value per analysed table; :func:`split_conditions` splits a mixed one).

Method label: the localizer name ("gr", "cl"). If the table holds more than one controller, rows run
with the reference controller (the most common one among the GR/CL rows) keep the plain localizer
name and the others become "localizer/controller" (e.g. "gr/pid+ekf").

Every function of the package goes through :func:`analysis_frame`, so a bad table is refused with
the same ValueError (naming the column) whichever statistic is asked for first.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from experiments.analysis import paper_reference

REQUIRED_COLUMNS: tuple[str, ...] = ("scenario", "localizer", "success", "x_err_mm", "y_err_mm", "yaw_err_deg")
ERROR_COLUMNS: tuple[str, ...] = paper_reference.ERROR_COLUMNS
_BOOL_TEXT = {"true": True, "false": False, "1": True, "0": False, "1.0": True, "0.0": False,
              "yes": True, "no": False}


def finite_or_none(x: Any) -> float | None:
    """``x`` as a finite Python float, or None (for NaN, inf and anything not a number)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def jsonable(obj: Any) -> Any:
    """Recursively convert numpy/pandas scalars and containers to JSON types; NaN/inf -> None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return finite_or_none(obj)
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
    return _order(values, paper_reference.ALGORITHMS)


def ordered_scenarios(values: Iterable[Any]) -> list[str]:
    """Unique scenarios: the paper's SC, SW, DC, TW first, the rest sorted."""
    return _order(values, paper_reference.SCENARIOS)


def find_label(labels: Sequence[str], name: str) -> str | None:
    """The label in ``labels`` equal to ``name`` ignoring case, or None."""
    for lab in labels:
        if lab.lower() == name.lower():
            return lab
    return None


def _as_bool(s: pd.Series, name: str) -> pd.Series:
    if s.dtype == bool:
        return s
    out = s.map(lambda v: _BOOL_TEXT.get(str(v).strip().lower()))
    if out.isna().any():
        bad = sorted({str(v) for v, o in zip(s, out, strict=True) if o is None or o != o})[:5]
        raise ValueError(f"column {name!r} must be boolean (True/False, 1/0); got {bad}")
    return out.astype(bool)


def validate_trials(trials: pd.DataFrame, required: Sequence[str] = REQUIRED_COLUMNS) -> pd.DataFrame:
    """Check ``trials`` and return a normalised copy (string factors, boolean success, float errors).

    Raises ValueError naming any missing columns, for a ``success`` (or ``collided``) column that is
    not boolean-like, and for a table mixing several ``condition`` values (see :func:`split_conditions`).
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
    for col in ("success", "collided"):
        if col in df.columns:
            df[col] = _as_bool(df[col], col)
    for col in (*ERROR_COLUMNS, "loc_ms_median"):
        if col in df.columns:
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    return df


def split_conditions(trials: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """``{condition: rows}`` for a table with a ``condition`` column ("paper", "hard"), else ``{"": trials}``."""
    if "condition" not in trials.columns:
        return {"": trials}
    return {str(c): g.reset_index(drop=True) for c, g in trials.groupby(trials["condition"].astype(str), sort=True)}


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
    paper_rows = loc.str.lower().isin([a.lower() for a in paper_reference.ALGORITHMS])
    pool = ctrl[paper_rows] if paper_rows.any() else ctrl
    counts = pool.value_counts()
    ref = sorted(counts[counts == counts.max()].index)[0]
    return loc.where(ctrl == ref, loc + "/" + ctrl).rename("method")


def analysis_frame(trials: pd.DataFrame) -> pd.DataFrame:
    """:func:`validate_trials` plus a ``method`` column (:func:`method_labels`): the input of every statistic."""
    df = validate_trials(trials)
    df["method"] = method_labels(df)
    return df


def error_data(df: pd.DataFrame, error: str, methods: Sequence[str] | None) -> tuple[pd.DataFrame, int]:
    """Columns (method, scenario, value) for the finite values of ``error``; also the number dropped."""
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
    gr, cl = find_label(methods, "gr"), find_label(methods, "cl")
    if gr is not None and cl is not None:
        return [gr, cl]
    return list(methods)
