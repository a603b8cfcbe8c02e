"""The paper's future work (VI-B, "Noise effect"): raw localizer estimates against EKF- and
UKF-filtered ones, on the paper protocol and on the harder set.

Per condition, localizer and controller: success, the spread (standard deviation over trials)
of y_err and yaw_err at the stop point, mean |x_err|, and the jitter along the approach: the
median over trials of each trial's standard deviation of (estimate - truth) for the raw
localizer output, and of (belief - truth) for what the controller acted on. The study's options and
trials are `experiments.studies.filters_study`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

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


#: (column, panel title, log scale) of the filter figure's measures.
FIGURE_MEASURES = (("y_err_std_mm", "sd of y_err at the stop [mm]", True),
                   ("x_err_abs_mean_mm", "mean |x_err| at the stop [mm]", True),
                   ("belief_y_jitter_mm", "jitter of the y acted on [mm]", True),
                   ("success_pct", "success [%], Wilson 95 % CI", False))
CONTROLLER_COLOURS = {"pid": "tab:blue", "pid+ekf": "tab:orange", "pid+ukf": "tab:green"}


def _log_bars(ax, x: np.ndarray, values: np.ndarray, width: float, colour: str) -> None:
    """Bars on a log axis labelled with their values; a zero or missing value, which a log axis
    cannot show, is written at the bottom instead."""
    ok = np.isfinite(values) & (values > 0)
    bars = ax.bar(x[ok], values[ok], width=width * 0.95, color=colour)
    ax.bar_label(bars, labels=[f"{v:.0f}" if v >= 10 else f"{v:.2g}" for v in values[ok]], rotation=90, padding=2,
                 fontsize=7)
    for xi, v in zip(x[~ok], values[~ok], strict=True):
        ax.text(xi, 0.02, "0" if v == 0 else "n/a", transform=ax.get_xaxis_transform(), ha="center", va="bottom",
                fontsize=7, color=colour)


def plot_filter_study(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """One row per condition, one panel per measure of :data:`FIGURE_MEASURES`: bars per localizer,
    one per controller (raw, EKF, UKF); millimetres on log scales so GR's sub-millimetre bars show
    beside CL's, success with Wilson 95 % intervals."""
    from matplotlib.patches import Patch

    from experiments.reporting.figures import (
        PAGE_WIDTH_IN,
        draw_rates,
        figure_legend,
        group_offsets,
        new_figure,
        save_figure,
    )

    need = ["condition", "localizer", "controller", "n", *(m for m, _, _ in FIGURE_MEASURES)]
    missing = [c for c in need if c not in table.columns]
    if missing:
        raise ValueError(f"filter table is missing required column(s): {', '.join(missing)}")
    if table.empty:
        raise ValueError("filter table is empty")
    conditions = sorted(table["condition"].unique())
    locs = sorted(table["localizer"].unique())
    ctrls = list(dict.fromkeys(table["controller"]))
    colours = {c: CONTROLLER_COLOURS.get(c, f"C{3 + k}") for k, c in enumerate(ctrls)}
    offsets, width = group_offsets(len(ctrls))
    fig = new_figure(PAGE_WIDTH_IN, 3.1 * len(conditions) + 0.9)
    axes = fig.subplots(len(conditions), len(FIGURE_MEASURES), squeeze=False)
    for row, condition in enumerate(conditions):
        sub = table[table["condition"] == condition]
        for col, (measure, title, log) in enumerate(FIGURE_MEASURES):
            ax = axes[row, col]
            if log:
                ax.set_yscale("log")
            for j, ctrl in enumerate(ctrls):
                cells = sub[sub["controller"] == ctrl]
                x = np.array([locs.index(v) for v in cells["localizer"]], dtype=float) + offsets[j]
                if log:
                    _log_bars(ax, x, cells[measure].to_numpy(dtype=float), width, colours[ctrl])
                else:
                    n = cells["n"].to_numpy(dtype=int)
                    draw_rates(ax, x, np.rint(cells[measure].to_numpy(dtype=float) * n / 100), n, width,
                               colours[ctrl], colours[ctrl], fontsize=6)
            if log:
                low, high = ax.get_ylim()
                ax.set_ylim(low, high * 10)
            else:
                ax.set_ylim(-4, 125)
                ax.set_yticks(np.arange(0, 101, 25))
            ax.set_xticks(np.arange(len(locs)), locs, fontsize=8)
            ax.set_title(f"{condition} set\n{title}", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
    handles = [Patch(color=colours[c], label=c) for c in ctrls]
    figure_legend(fig, handles, ncols=len(handles), title="controller (pid: raw localizer estimates)")
    return save_figure(fig, out_path)
