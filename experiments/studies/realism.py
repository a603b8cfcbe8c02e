"""The realism study (``cartdock realism``): which sensing and timing effect breaks which method,
and what the belief filters and de-skew recover.

Every profile of `dock_env.realism` (each effect alone, and all together as ``paper``) on the paper
protocol (4 scenarios x 3 starts x 3 repetitions), for GR, the paper's GR (``gr_faithful``) and CL,
each with PID on the raw estimates, on the EKF, the UKF, the UKF with the odometry-gain state
(`controllers.filters`) and the far-end bias EKF (`controllers.far_end_filter`), with the faster
PID (``pid_fast``, raw and with the far-end EKF) and with the graceful control law. GR's trials
run again with the navigation prior (``prior=True``; the table names them ``gr+prior``). Profiles
whose lidars rotate (`DESKEW_PROFILES`) run with and without de-skew; for the others de-skew
changes nothing and is not run. Seeds do not depend on the
profile, so every profile replays the same scenes, starts and noise draws: the comparison is paired,
and the ``ideal`` trials are the paper study's trials.

Per profile variant (``ideal``, ..., ``skew-deskew``, ``paper-deskew``) the study writes the usual
statistics as ``summary_profile-<variant>.json`` (the prefix keeps the ``paper`` profile apart from
the paper condition's ``summary.json``); `realism_table` reduces the trials to one row per
(profile, de-skew, localizer, controller): success, and the largest |x|, |y|, |yaw| at the stop over
the docked trials (the paper's +- bound; none when no trial docked); `experiments.studies.estimators`
compares the estimators on GR's trials. The study's options and report are
`experiments.studies.realism_study`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LogNorm, Normalize

from dock_env.realism import PROFILES, realism_kwargs
from experiments.analysis.outcomes import outcome_table
from experiments.reporting.figures import PAGE_WIDTH_IN, TOLERANCE, controller_tick, new_figure, save_figure
from experiments.runner.conditions import build_trials
from experiments.runner.spec import TrialSpec, check_choices

REALISM_LOCALIZERS = ("gr", "gr_faithful", "cl")
REALISM_CONTROLLERS = ("pid", "pid+ekf", "pid+ukf", "pid+ukf_scale", "pid+ekf_far_end", "pid_fast",
                       "pid_fast+ekf_far_end", "graceful")
#: The localizers whose trials run a second time with the navigation prior (GR's estimate takes one).
PRIOR_LOCALIZERS = ("gr",)
PRIOR_SUFFIX = "+prior"  # the localizer's name in the realism table for its trials with the prior
#: The profiles with rotating scans: the only ones where de-skew changes what the localizer sees.
DESKEW_PROFILES = tuple(p for p in PROFILES if realism_kwargs(p)["lidar"].scan_period > 0)
QUICK_SCENARIOS = ("SC",)
TABLE_COLUMNS = ["profile", "deskew", "localizer", "controller", "n", "docked", "success_pct", "max_abs_x_mm",
                 "max_abs_y_mm", "max_abs_yaw_deg"]
#: (column, label, unit) of the stop errors in the table and the figure.
ERRORS = (("max_abs_x_mm", "max |x| at the stop", "mm"), ("max_abs_y_mm", "max |y| at the stop", "mm"),
          ("max_abs_yaw_deg", "max |yaw| at the stop", "deg"))
_TOLERANCE = {"max_abs_x_mm": TOLERANCE["x_err_mm"], "max_abs_y_mm": TOLERANCE["y_err_mm"],
              "max_abs_yaw_deg": TOLERANCE["yaw_err_deg"]}


def variant(profile: str, deskew: bool) -> str:
    """The name of a profile variant: the profile, with ``-deskew`` when its scans are de-skewed."""
    return f"{profile}-deskew" if deskew else profile


def variants() -> list[tuple[str, bool]]:
    """(profile, deskew) of every variant the study runs, in `PROFILES` order."""
    return [(p, d) for p in PROFILES for d in ((False, True) if p in DESKEW_PROFILES else (False,))]


def realism_trials(reps: int = 3, base_seed: int = 0, quick: bool = False, profiles: Sequence[str] = PROFILES,
                   localizers: Sequence[str] = REALISM_LOCALIZERS,
                   controllers: Sequence[str] = REALISM_CONTROLLERS) -> list[TrialSpec]:
    """Every variant of ``profiles`` x localizer x controller on the paper protocol, and the trials of
    `PRIOR_LOCALIZERS` again with the navigation prior (``quick``: SC only, one start, one repetition:
    a smoke test). The prior leaves the seeds as they are: both arms face the same draws."""
    check_choices("realism profile", profiles, PROFILES)
    scenarios: dict[str, Any] = {"scenarios": QUICK_SCENARIOS} if quick else {}
    specs = [spec for profile, deskew in variants() if profile in profiles
             for spec in build_trials(localizers=localizers, controllers_=controllers,
                                      reps=1 if quick else reps, base_seed=base_seed, starts=1 if quick else None,
                                      profile=profile, deskew=deskew, **scenarios)]
    return specs + [replace(spec, prior=True) for spec in specs if spec.localizer in PRIOR_LOCALIZERS]


def split_variants(trials: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """``{"profile-<variant>": rows}`` of a trials table's prior-free trials, in `variants` order
    (run_study's ``split``: each variant's statistics are the paper's, which has no prior)."""
    if "prior" in trials.columns:
        trials = trials[~trials["prior"].astype(bool)]
    names = "profile-" + trials["profile"].astype(str).where(~trials["deskew"].astype(bool),
                                                             trials["profile"] + "-deskew")
    order = ["profile-" + variant(p, d) for p, d in variants()]
    return {name: trials[names == name].reset_index(drop=True) for name in order if (names == name).any()}


def realism_table(trials: pd.DataFrame) -> pd.DataFrame:
    """One row per (profile, deskew, localizer, controller) with the measures of the module docstring; a
    localizer's trials with the prior count as the localizer ``NAME+prior`` (a table without a
    ``prior`` column predates the prior: its trials are prior-free)."""
    with_prior = trials["prior"].astype(bool) if "prior" in trials.columns else False
    trials = trials.assign(localizer=trials["localizer"].where(~with_prior, trials["localizer"] + PRIOR_SUFFIX))
    table = outcome_table(trials, ["profile", "deskew", "localizer", "controller"])[TABLE_COLUMNS]
    table = table.assign(deskew=table["deskew"].astype(bool))
    order = {name: k for k, name in enumerate(variant(p, d) for p, d in variants())}
    keys = [order.get(variant(p, d), len(order)) for p, d in zip(table["profile"], table["deskew"], strict=True)]
    names = (*REALISM_LOCALIZERS, *(name + PRIOR_SUFFIX for name in PRIOR_LOCALIZERS))
    loc = [names.index(v) if v in names else len(names) for v in table["localizer"]]
    ctrl = [REALISM_CONTROLLERS.index(v) if v in REALISM_CONTROLLERS else len(REALISM_CONTROLLERS)
            for v in table["controller"]]
    return table.assign(_v=keys, _l=loc, _c=ctrl).sort_values(["_v", "_l", "_c"]).drop(
        columns=["_v", "_l", "_c"]).reset_index(drop=True)


def _cell(value: float, ideal: float, digits: int) -> str:
    text = "-" if not np.isfinite(value) else f"{value:.{digits}f}"
    return f"{text} ({'-' if not np.isfinite(ideal) else f'{ideal:.{digits}f}'})"


def format_realism_table(table: pd.DataFrame) -> str:
    """The table with each value beside the ``ideal`` profile's value of the same method, in brackets
    ("-": no trial docked)."""
    ideal = table[table["profile"] == "ideal"].set_index(["localizer", "controller"])
    rows = []
    for _, r in table.iterrows():
        base = ideal.loc[(r["localizer"], r["controller"])] if (r["localizer"], r["controller"]) in ideal.index \
            else pd.Series(dtype=float)
        rows.append({"profile": variant(r["profile"], r["deskew"]), "localizer": r["localizer"],
                     "controller": r["controller"],
                     "success % (ideal)": _cell(r["success_pct"], base.get("success_pct", np.nan), 0),
                     "|x| mm": _cell(r["max_abs_x_mm"], base.get("max_abs_x_mm", np.nan), 1),
                     "|y| mm": _cell(r["max_abs_y_mm"], base.get("max_abs_y_mm", np.nan), 1),
                     "|yaw| deg": _cell(r["max_abs_yaw_deg"], base.get("max_abs_yaw_deg", np.nan), 2)})
    return pd.DataFrame(rows).to_string(index=False)


# ----------------------------------------------------------------------------------------------
# figures: one heat map per localizer (and error), variants down, controllers across
# ----------------------------------------------------------------------------------------------

def _grid(table: pd.DataFrame, localizer: str, column: str) -> tuple[np.ndarray, list[str], list[str]]:
    """(values (variants x controllers), variant names, controllers) of one localizer."""
    sub = table[table["localizer"] == localizer]
    names = list(dict.fromkeys(variant(p, d) for p, d in zip(sub["profile"], sub["deskew"], strict=True)))
    ctrls = [c for c in REALISM_CONTROLLERS if c in set(sub["controller"])] + sorted(
        set(sub["controller"]) - set(REALISM_CONTROLLERS))
    grid = np.full((len(names), len(ctrls)), np.nan)
    for _, r in sub.iterrows():
        grid[names.index(variant(r["profile"], r["deskew"])), ctrls.index(r["controller"])] = r[column]
    return grid, names, ctrls


def _heat(ax, grid: np.ndarray, labels: np.ndarray, names: list[str], ctrls: list[str], norm, cmap: str,
          floor: float = -np.inf):
    """A heat map of ``grid`` (NaN grey), each cell labelled with ``labels`` in black or white, whichever
    reads on its colour; colours of values below ``floor`` are those of ``floor`` (a log scale cannot show 0)."""
    shown = np.ma.masked_invalid(np.maximum(grid, floor))
    image = ax.imshow(shown, cmap=colormaps[cmap].with_extremes(bad="0.85"), norm=norm, aspect="auto")
    for (i, j), v in np.ndenumerate(shown.filled(np.nan)):
        r, g, b, _ = image.cmap(norm(v)) if np.isfinite(v) else (0.85, 0.85, 0.85, 1.0)
        ax.text(j, i, labels[i, j], ha="center", va="center", fontsize=7,
                color="black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white")
    ax.set_xticks(np.arange(len(ctrls)), [controller_tick(c) for c in ctrls], fontsize=7, rotation=30, ha="right")
    ax.set_yticks(np.arange(len(names)), names, fontsize=7)
    ax.tick_params(length=0)


def _localizers(table: pd.DataFrame) -> list[str]:
    present = set(table["localizer"])
    return [loc for loc in REALISM_LOCALIZERS if loc in present] + sorted(present - set(REALISM_LOCALIZERS))


def plot_realism_success(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """Success rate (docked / trials) per profile variant (rows) and controller (columns), one panel per
    localizer."""
    if table.empty:
        raise ValueError("realism table is empty")
    locs = _localizers(table)
    fig = new_figure(PAGE_WIDTH_IN, 4.6)
    axes = fig.subplots(1, len(locs), squeeze=False)[0]
    for ax, loc in zip(axes, locs, strict=True):
        grid, names, ctrls = _grid(table, loc, "success_pct")
        docked, n = _grid(table, loc, "docked")[0], _grid(table, loc, "n")[0]
        labels = np.vectorize(lambda k, m: "" if not np.isfinite(m) else f"{k:.0f}/{m:.0f}")(docked, n)
        _heat(ax, grid, labels, names, ctrls, Normalize(0, 100), "RdYlGn")
        ax.set_title(f"{loc}: success [%], docked/trials", fontsize=9)
    fig.colorbar(ScalarMappable(Normalize(0, 100), "RdYlGn"), ax=list(axes), shrink=0.8, label="success [%]")
    return save_figure(fig, out_path)


def plot_realism_errors(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """The largest |x|, |y|, |yaw| at the stop over the docked trials (rows of panels), per localizer
    (columns), on a log colour scale up to the tolerance; grey: no trial docked."""
    if table.empty:
        raise ValueError("realism table is empty")
    locs = _localizers(table)
    fig = new_figure(PAGE_WIDTH_IN, 10.5)
    axes = fig.subplots(len(ERRORS), len(locs), squeeze=False)
    for row, (column, label, unit) in enumerate(ERRORS):
        tol = _TOLERANCE[column]
        norm = LogNorm(tol / 300, tol)
        for ax, loc in zip(axes[row], locs, strict=True):
            grid, names, ctrls = _grid(table, loc, column)
            labels = np.vectorize(lambda v: "-" if not np.isfinite(v) else f"{v:.2g}" if v < 10 else f"{v:.0f}")(grid)
            _heat(ax, grid, labels, names, ctrls, norm, "viridis", tol / 300)
            ax.set_title(f"{loc}: {label} [{unit}]", fontsize=9)
        fig.colorbar(ScalarMappable(norm, "viridis"), ax=list(axes[row]), shrink=0.8,
                     label=f"{unit} (tolerance {tol:g})")
    return save_figure(fig, out_path)


REALISM_FIGURES = {"success": "realism_success.png", "errors": "realism_errors.png"}


def plot_realism(table: pd.DataFrame, out_dir: str | os.PathLike[str]) -> list[Path]:
    out = Path(out_dir)
    return [plot_realism_success(table, out / REALISM_FIGURES["success"]),
            plot_realism_errors(table, out / REALISM_FIGURES["errors"])]
