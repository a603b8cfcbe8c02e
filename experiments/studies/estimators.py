"""What each belief estimator buys over raw GR, per realism profile, prior-free and with the
navigation prior: the realism study's answer to the mission's question (`estimator_table`,
`plot_estimators`).

The trials are the realism study's GR trials (`experiments.studies.realism`); every estimator of a
profile variant and prior arm runs on the same seeds as raw GR (``pid``), so the comparison is
paired. Per (variant, prior, controller): success with its Wilson 95 % interval, the median and the
largest |x|, |y|, |yaw| at the stop over the docked trials, ``lost_vs_raw``: the trials raw GR
docked and this estimator did not (a filter must never cost a trial raw GR docks), and the
belief's consistency over all its trials: ``nees_mean``, the mean of the trials' mean NEES (3 for
a consistent filter), and ``nees_within_95``, the mean share of steps whose NEES lies within the
chi-square 95 % bound (0.95 for a consistent filter), and ``nis_mean``, the mean of the trials'
mean NIS of the filter's updates (3 when its innovations are as large as it predicts); NaN for
raw GR, whose belief has no covariance (`experiments.runner.trial`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter

from dock_env.realism import PROFILES
from experiments.analysis.outcomes import outcome_table
from experiments.reporting.figures import (
    PAGE_WIDTH_IN,
    TOLERANCE,
    controller_tick,
    figure_legend,
    new_figure,
    save_figure,
)

RAW = "pid"  # the controller on raw GR estimates every estimator is compared with
KEYS = ["variant", "prior", "controller"]
MEASURES = ("success_pct", "success_low_pct", "success_high_pct", "median_abs_x_mm", "max_abs_x_mm",
            "median_abs_y_mm", "max_abs_y_mm", "median_abs_yaw_deg", "max_abs_yaw_deg")
COLUMNS = [*KEYS, "n", "docked", *MEASURES, "lost_vs_raw", "nees_mean", "nees_within_95", "nis_mean"]
#: (median column, max column, label, tolerance key) of the error panels.
_PANELS = (("median_abs_x_mm", "max_abs_x_mm", "|x| at the stop [mm]", "x_err_mm"),
           ("median_abs_y_mm", "max_abs_y_mm", "|y| at the stop [mm]", "y_err_mm"),
           ("median_abs_yaw_deg", "max_abs_yaw_deg", "|yaw| at the stop [deg]", "yaw_err_deg"))


def variant_names(trials: pd.DataFrame) -> pd.Series:
    """Each trial's profile variant: its profile, ``-deskew`` appended for de-skewed scans."""
    return trials["profile"].astype(str).where(~trials["deskew"].astype(bool), trials["profile"] + "-deskew")


def variant_key(name: str) -> tuple[int, bool]:
    """A variant's place in `dock_env.realism.PROFILES` order, each de-skewed after its raw scans."""
    return PROFILES.index(name.removesuffix("-deskew")), name.endswith("-deskew")


def estimator_table(trials: pd.DataFrame, localizer: str = "gr") -> pd.DataFrame:
    """`COLUMNS` for ``localizer``'s trials (module docstring): the variants in `dock_env.realism.PROFILES`
    order (each de-skewed after its raw scans), prior-free first, raw GR first and then the estimators
    in the trials' order."""
    gr = trials[trials["localizer"] == localizer].assign(
        variant=lambda t: variant_names(t), prior=lambda t: t["prior"].astype(bool))
    if gr.empty:
        raise ValueError(f"no {localizer!r} trials to compare estimators on")
    table = outcome_table(gr, KEYS)
    pair = ["variant", "prior", "scenario", "start_y_mm", "start_yaw_deg", "rep"]
    raw = gr[gr["controller"] == RAW].set_index(pair)["success"].astype(bool)
    lost, nees, within, nis = [], [], [], []
    for r in table.itertuples():
        mine = gr[(gr["variant"] == r.variant) & (gr["prior"] == r.prior) & (gr["controller"] == r.controller)]
        raw_docked = raw.reindex(mine.set_index(pair).index)
        lost.append(int((raw_docked.fillna(False).to_numpy(bool) & ~mine["success"].astype(bool).to_numpy()).sum()))
        nees.append(_mean(mine, "belief_nees_mean"))
        within.append(_mean(mine, "belief_nees_within_95"))
        nis.append(_mean(mine, "belief_nis_mean"))
    variants = {name: variant_key(name) for name in set(gr["variant"])}
    controllers = {name: k for k, name in enumerate(dict.fromkeys([RAW, *gr["controller"]]))}
    table = table.assign(lost_vs_raw=lost, nees_mean=nees, nees_within_95=within, nis_mean=nis,
                         _v=table["variant"].map(variants), _c=table["controller"].map(controllers))
    return table.sort_values(["_v", "prior", "_c"], kind="stable")[COLUMNS].reset_index(drop=True)


def _mean(rows: pd.DataFrame, column: str) -> float:
    """The mean of a column over the rows where it is finite (NaN if the column is missing or none is)."""
    if column not in rows.columns:
        return float("nan")
    values = pd.to_numeric(rows[column], errors="coerce").dropna()
    return float(values.mean()) if len(values) else float("nan")


def plot_estimators(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """Rows: prior-free, with the prior. Columns: success (Wilson 95 % bars), then |x|, |y|, |yaw| at the
    stop (marker: median, line up to the largest). Each profile variant along x, the estimators side by
    side within it; the dashed line is the tolerance."""
    if table.empty:
        raise ValueError("estimator table is empty")
    variants = list(dict.fromkeys(table["variant"]))
    ctrls = list(dict.fromkeys(table["controller"]))
    priors = [p for p in (False, True) if p in set(table["prior"])]
    fig = new_figure(PAGE_WIDTH_IN, 2.6 * len(priors) + 0.8)
    axes = fig.subplots(len(priors), 1 + len(_PANELS), squeeze=False)
    width = 0.8 / len(ctrls)
    colours = [f"C{k}" for k in range(len(ctrls))]
    x0 = np.arange(len(variants))
    for row, prior in zip(axes, priors, strict=True):
        sub = table[table["prior"] == prior].set_index(["variant", "controller"])
        for k, ctrl in enumerate(ctrls):
            xs = x0 - 0.4 + width * (k + 0.5)
            rows = [sub.loc[(v, ctrl)] if (v, ctrl) in sub.index else None for v in variants]

            def values(column, rows=rows):
                return np.array([np.nan if r is None else float(r[column]) for r in rows])

            rate, low, high = values("success_pct"), values("success_low_pct"), values("success_high_pct")
            row[0].errorbar(xs, rate, yerr=[rate - low, high - rate], fmt="o", ms=3, color=colours[k], lw=0.8,
                            label=controller_tick(ctrl))
            for ax, (median, largest, _, _) in zip(row[1:], _PANELS, strict=True):
                med, top = values(median), values(largest)
                ax.vlines(xs, med, top, color=colours[k], lw=0.8)
                ax.plot(xs, med, "o", ms=3, color=colours[k])
        row[0].set_ylim(0, 105)
        row[0].set_ylabel(("with the prior" if prior else "prior-free") + "\nsuccess [%]", fontsize=8)
        for ax, (_, _, label, tol) in zip(row[1:], _PANELS, strict=True):
            ax.axhline(TOLERANCE[tol], color="0.4", ls="--", lw=0.8)
            ax.set_yscale("log")
            plain = FuncFormatter(lambda value, _: f"{value:g}")
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_formatter(FuncFormatter(lambda value, _: f"{value:g}" if str(value)[0] in "25" else ""))
            ax.tick_params(axis="y", which="minor", labelsize=5)
            ax.set_title(label, fontsize=8)
        for ax in row:
            ax.set_xticks(x0, variants, rotation=60, ha="right", fontsize=6)
            ax.tick_params(axis="y", labelsize=6)
    handles, _ = axes[0][0].get_legend_handles_labels()
    figure_legend(fig, handles, ncols=len(ctrls))
    return save_figure(fig, out_path)
