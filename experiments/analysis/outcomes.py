"""Per-group outcomes of a trials table: how many docked, with the Wilson interval, and the stop errors.

`outcome_table(trials, keys)` groups the trials by ``keys`` (in order of first appearance) and gives,
per group: ``n`` trials, ``docked`` k, ``success_pct`` = 100 k / n with its Wilson 95 % interval
(``success_low_pct``, ``success_high_pct``; `experiments.analysis.stats.wilson_interval`), and over the docked
trials the largest, the mean and the median absolute stop error of each kind (``max_abs_x_mm``,
``mean_abs_x_mm``, ``median_abs_x_mm``, ..., ``median_abs_yaw_deg``; NaN when none docked). The largest is the paper's
"+-" bound (`experiments.analysis.paper_reference`); the errors of undocked trials are left out because a
robot that stopped elsewhere or collided has no meaningful stop error.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from experiments.analysis.stats import wilson_interval

#: (trials column, short name, unit) of the stop errors.
STOP_ERRORS = (("x_err_mm", "x", "mm"), ("y_err_mm", "y", "mm"), ("yaw_err_deg", "yaw", "deg"))
ERROR_COLUMNS = tuple(f"{kind}_abs_{name}_{unit}" for _, name, unit in STOP_ERRORS
                      for kind in ("max", "mean", "median"))
OUTCOME_COLUMNS = ("n", "docked", "success_pct", "success_low_pct", "success_high_pct", *ERROR_COLUMNS)


def outcome_table(trials: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """One row per group of ``keys``: the keys, then `OUTCOME_COLUMNS` (module docstring)."""
    keys = list(keys)
    missing = [c for c in (*keys, "success", *(c for c, _, _ in STOP_ERRORS)) if c not in trials.columns]
    if missing:
        raise ValueError(f"trials table is missing required column(s): {', '.join(missing)}")
    rows = []
    for values, g in trials.groupby(keys, sort=False, dropna=False):
        docked = g[g["success"].astype(bool)]
        low, high = wilson_interval(len(docked), len(g))
        row = dict(zip(keys, values, strict=True))
        row.update(n=len(g), docked=len(docked), success_pct=100.0 * len(docked) / len(g),
                   success_low_pct=100.0 * low, success_high_pct=100.0 * high)
        for column, name, unit in STOP_ERRORS:
            errors = docked[column].abs().to_numpy(dtype=float)
            row[f"max_abs_{name}_{unit}"] = float(errors.max()) if len(errors) else np.nan
            row[f"mean_abs_{name}_{unit}"] = float(errors.mean()) if len(errors) else np.nan
            row[f"median_abs_{name}_{unit}"] = float(np.median(errors)) if len(errors) else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=[*keys, *OUTCOME_COLUMNS])
