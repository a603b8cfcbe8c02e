"""The paper's future work (VI-B, "Noise effect"): raw localizer estimates against EKF- and
UKF-filtered ones, on the paper protocol and on the harder set.

Per condition, localizer and controller: success, the spread (standard deviation over trials)
of y_err and yaw_err at the stop point, mean |x_err|, and the jitter along the approach: the
median over trials of each trial's standard deviation of (estimate - truth) for the raw
localizer output, and of (belief - truth) for what the controller acted on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from experiments.figures import new_figure, save_figure

TABLE_COLUMNS = ["condition", "localizer", "controller", "n", "success_pct", "y_err_std_mm", "yaw_err_std_deg",
                 "x_err_abs_mean_mm", "est_y_jitter_mm", "belief_y_jitter_mm", "est_yaw_jitter_deg",
                 "belief_yaw_jitter_deg"]


def filter_table(trials: pd.DataFrame) -> pd.DataFrame:
    """One row per (condition, localizer, controller) with the measures of the module docstring."""
    missing = [c for c in ("condition", "localizer", "controller", "success", "x_err_mm", "y_err_mm",
                           "yaw_err_deg", "est_y_jitter_mm", "belief_y_jitter_mm") if c not in trials.columns]
    if missing:
        raise ValueError(f"trials table is missing required column(s): {', '.join(missing)}")
    rows = []
    for (condition, localizer, controller), g in trials.groupby(["condition", "localizer", "controller"], sort=True):
        rows.append({
            "condition": condition, "localizer": localizer, "controller": controller, "n": len(g),
            "success_pct": 100.0 * g["success"].astype(bool).mean(),
            "y_err_std_mm": g["y_err_mm"].std(ddof=1), "yaw_err_std_deg": g["yaw_err_deg"].std(ddof=1),
            "x_err_abs_mean_mm": g["x_err_mm"].abs().mean(),
            "est_y_jitter_mm": g["est_y_jitter_mm"].median(), "belief_y_jitter_mm": g["belief_y_jitter_mm"].median(),
            "est_yaw_jitter_deg": g["est_yaw_jitter_deg"].median(),
            "belief_yaw_jitter_deg": g["belief_yaw_jitter_deg"].median(),
        })
    return pd.DataFrame(rows, columns=TABLE_COLUMNS)


def format_filter_table(table: pd.DataFrame) -> str:
    shown = table.rename(columns={"success_pct": "success %", "y_err_std_mm": "sd y mm",
                                  "yaw_err_std_deg": "sd yaw deg", "x_err_abs_mean_mm": "|x| mm",
                                  "est_y_jitter_mm": "jit y raw",
                                  "belief_y_jitter_mm": "jit y used", "est_yaw_jitter_deg": "jit yaw raw",
                                  "belief_yaw_jitter_deg": "jit yaw used"})
    return shown.to_string(index=False, float_format=lambda v: f"{v:.2f}")


def plot_filter_study(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """Bars per localizer x controller: y_err spread, jitter used by the controller, success."""
    conditions = sorted(table["condition"].unique())
    measures = [("y_err_std_mm", "sd of y_err at the stop [mm]"), ("belief_y_jitter_mm", "jitter of y acted on [mm]"),
                ("success_pct", "success [%]")]
    bars = int(table.groupby("condition").size().max())
    fig = new_figure(max(4.2, 0.5 * bars) * len(measures), 3.6 * len(conditions))
    axes = fig.subplots(len(conditions), len(measures), squeeze=False)
    for row, condition in enumerate(conditions):
        sub = table[table["condition"] == condition]
        labels = [f"{loc}\n{ctrl}" for loc, ctrl in zip(sub["localizer"], sub["controller"], strict=True)]
        x = np.arange(len(sub))
        for col, (measure, title) in enumerate(measures):
            ax = axes[row, col]
            colours = ["tab:blue" if c == "pid" else "tab:orange" if c == "pid+ekf" else "tab:green"
                       for c in sub["controller"]]
            ax.bar(x, sub[measure].to_numpy(dtype=float), color=colours)
            ax.set_xticks(x, labels, fontsize=6, rotation=90)
            ax.set_title(f"{condition}: {title}", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, out_path)
