"""Figures of the sensitivity study (`experiments.studies.sensitivity.study`), one panel per assumption.

- ``sensitivity_success.png``: success rate against each assumption (one panel per axis, the default
  value underlined), one line per method (colour: localizer; solid: raw estimates, dashed: EKF) with
  Wilson 95 % intervals; a gold star above a value where all of the paper's claims hold for a raw
  pairing (`experiments.studies.sensitivity.study.PAIRINGS`); the grey dotted line is CL's rate in SC alone,
  beside the paper's 56 %.
- ``sensitivity_x_error.png``: the largest |x| at the stop over the docked trials, the same layout, on a
  log scale with the tolerance (35 mm) and the paper's bound (5.06 mm).
- ``sensitivity_claims.png``: which of the paper's four claims hold in which setting, per pairing.
- ``sensitivity_grid.png``: success over the joint grid of the two `GRID_AXES`, one map per method.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.lines import Line2D

from experiments.analysis import paper_reference
from experiments.analysis.claims import CLAIMS
from experiments.reporting.figures import PAGE_WIDTH_IN, TOLERANCE, figure_legend, new_figure, save_figure
from experiments.studies.sensitivity.axes import AXES, GRID_AXES, Setting

FIGURES = {"success": "sensitivity_success.png", "x_error": "sensitivity_x_error.png",
           "claims": "sensitivity_claims.png", "grid": "sensitivity_grid.png"}
#: One sentence per figure, for the report (`experiments.reporting.report.condition_figures`).
CAPTIONS = {
    FIGURES["success"]: "Success rate against each assumption (one panel each, the default in bold on "
                         "a grey band), one line per method with Wilson 95 % intervals; the dotted grey "
                         "line is CL's rate in SC alone beside the paper's 56 %; a gold star marks a "
                         "value where all of the paper's claims hold.",
    FIGURES["x_error"]: "Largest |x| at the stop over the docked trials against each assumption, per "
                         "method, with the 35 mm tolerance and the paper's 5.06 mm bound.",
    FIGURES["claims"]: "Which of the paper's claims hold in which setting, for GR and the paper's GR on "
                        "raw estimates with CL (green: holds).",
    FIGURES["grid"]: "Success over the joint grid of the two strongest assumptions, one map per method.",
}
LOCALIZER_COLOURS = {"gr": "#1f77b4", "gr_faithful": "#2ca02c", "cl": "#c2185b"}
RAW_PAIRINGS = (("gr/pid", "cl/pid"), ("gr_faithful/pid", "cl/pid"))


def _style(method: str) -> dict:
    localizer, _, controller = method.partition("/")
    return {"color": LOCALIZER_COLOURS.get(localizer, "0.4"), "ls": "--" if "+" in controller else "-",
            "marker": "o" if "+" not in controller else "s"}


def axis_settings(settings: Sequence[Setting], axis: str) -> list[tuple[int, Setting]]:
    """(index of the value in the axis's values, setting) of the default and of every setting moving
    ``axis`` alone, by value."""
    values = list(AXES[axis].values)
    out = []
    for s in settings:
        moved = [a for a, v in s.values if v != AXES[a].default]
        if moved in ([], [axis]) and s.value(axis) in values:
            out.append((values.index(s.value(axis)), s))
    return sorted(out, key=lambda p: p[0])


def _value_label(axis: str, value) -> str:
    text = f"{value:g}" if isinstance(value, float) else str(value).replace("_", "\n", 1)
    return text


def _axis_panels(n: int, height_per_row: float):
    cols = 3
    rows = math.ceil(n / cols)
    fig = new_figure(PAGE_WIDTH_IN, height_per_row * rows + 0.8)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes


def _set_ticks(ax, axis: str) -> None:
    spec = AXES[axis]
    ax.set_xticks(range(len(spec.values)), [_value_label(axis, v) for v in spec.values], fontsize=7)
    ax.set_xlim(-0.4, len(spec.values) - 0.6)
    for tick, v in zip(ax.get_xticklabels(), spec.values, strict=True):
        if v == spec.default:
            tick.set_fontweight("bold")
    ax.axvspan(spec.values.index(spec.default) - 0.3, spec.values.index(spec.default) + 0.3, color="0.92", zorder=0)
    ax.set_title(spec.label, fontsize=9)
    ax.grid(axis="y", alpha=0.3)


def _method_keys(methods: Sequence[str]) -> list[Line2D]:
    return [Line2D([], [], label=m, ms=4, **_style(m)) for m in methods]


def plot_success(table: pd.DataFrame, claims_rows: pd.DataFrame, settings: Sequence[Setting],
                 out_path: str | os.PathLike[str]) -> Path:
    """Success [%] against each assumption (module docstring)."""
    axes_names = [a for a in AXES if len(axis_settings(settings, a)) > 1]
    methods = list(dict.fromkeys(table["method"]))
    fig, panels = _axis_panels(len(axes_names), 2.35)
    held = set(claims_rows[claims_rows[["gr", "cl"]].apply(tuple, axis=1).isin(RAW_PAIRINGS)
                           & (claims_rows["all"] == True)]["setting"])  # noqa: E712
    sc = claims_rows[(claims_rows["gr"] == RAW_PAIRINGS[0][0])].set_index("setting")
    offsets = np.linspace(-0.15, 0.15, len(methods))
    for ax, axis in zip(panels, axes_names, strict=False):
        points = axis_settings(settings, axis)
        x = np.array([i for i, _ in points], dtype=float)
        for offset, method in zip(offsets, methods, strict=True):
            rows = table[table["method"] == method].set_index("setting")
            names = [s.name for _, s in points if s.name in rows.index]
            xs = np.array([i for i, s in points if s.name in rows.index], dtype=float) + offset
            r = rows.loc[names]
            below = np.maximum(r["success_pct"] - r["success_low_pct"], 0)
            above = np.maximum(r["success_high_pct"] - r["success_pct"], 0)  # Wilson's 100 % can round below k/n
            ax.errorbar(xs, r["success_pct"], yerr=[below, above],
                        ms=3.5, lw=1.2, elinewidth=0.6, capsize=1.5, **_style(method))
        cl_sc = [100 * sc.loc[s.name, "cl_sc_docked"] / sc.loc[s.name, "cl_sc_n"] if s.name in sc.index else np.nan
                 for _, s in points]
        ax.plot(x, cl_sc, color="0.35", ls=":", lw=1.2, marker="x", ms=4)
        ax.axhline(100 * paper_reference.SUCCESS_RATE["CL"]["SC"], color="0.35", lw=0.6, ls=(0, (1, 3)))
        for i, s in points:
            if s.name in held:
                ax.plot(i, 112, marker="*", color="gold", mec="k", ms=11, clip_on=False)
        _set_ticks(ax, axis)
        ax.set_ylim(-5, 118)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.set_ylabel("success [%]", fontsize=8)
    keys = _method_keys(methods) + [
        Line2D([], [], color="0.35", ls=":", marker="x", label="cl/pid in SC alone (paper: 56 %, thin line)"),
        Line2D([], [], ls="none", marker="*", color="gold", mec="k", ms=10, label="all paper claims hold (raw)")]
    figure_legend(fig, keys, ncols=4, title="success over the 36 paper-protocol trials per method "
                                            "(bars: Wilson 95 %; grey band, bold tick: the default)")
    return save_figure(fig, out_path)


def plot_x_error(table: pd.DataFrame, settings: Sequence[Setting], out_path: str | os.PathLike[str]) -> Path:
    """Largest |x| at the stop over the docked trials against each assumption (module docstring)."""
    axes_names = [a for a in AXES if len(axis_settings(settings, a)) > 1]
    methods = list(dict.fromkeys(table["method"]))
    fig, panels = _axis_panels(len(axes_names), 2.2)
    for ax, axis in zip(panels, axes_names, strict=False):
        points = axis_settings(settings, axis)
        for method in methods:
            rows = table[table["method"] == method].set_index("setting")
            xs = [i for i, s in points if s.name in rows.index]
            ax.plot(xs, rows.loc[[s.name for _, s in points if s.name in rows.index], "max_abs_x_mm"], ms=3.5,
                    lw=1.2, **_style(method))
        ax.set_yscale("log")
        ax.axhline(TOLERANCE["x_err_mm"], color="k", lw=0.8)
        ax.axhline(paper_reference.ACCURACY_GR["position_mm"], color="darkorange", lw=0.8, ls="--")
        _set_ticks(ax, axis)
        ax.set_ylim(1, 45)
        ax.set_ylabel("max |x| [mm]", fontsize=8)
    keys = _method_keys(methods) + [Line2D([], [], color="k", lw=0.8, label="tolerance 35 mm"),
                                    Line2D([], [], color="darkorange", ls="--", label="paper's GR bound 5.06 mm")]
    figure_legend(fig, keys, ncols=4, title="largest |x| at the stop over the docked trials (none docked: no point)")
    return save_figure(fig, out_path)


def plot_claims(claims_rows: pd.DataFrame, settings: Sequence[Setting], out_path: str | os.PathLike[str]) -> Path:
    """Which claim holds in which setting: rows settings, columns the claims of each raw pairing."""
    names = [s.name for s in settings]
    columns = [(gr, cl, key) for gr, cl in RAW_PAIRINGS for key in (*CLAIMS, "all")]
    grid = np.full((len(names), len(columns)), np.nan)
    labels = np.full(grid.shape, "", dtype=object)
    indexed = claims_rows.set_index(["setting", "gr", "cl"])
    for i, name in enumerate(names):
        for j, (gr, cl, key) in enumerate(columns):
            if (name, gr, cl) not in indexed.index:
                continue
            row = indexed.loc[(name, gr, cl)]
            value = row[key]
            grid[i, j] = np.nan if value is None or pd.isna(value) else float(bool(value))
            labels[i, j] = f"{row['cl_sc_docked']}/{row['cl_sc_n']}" if key == "cl_sc" else \
                ("?" if np.isnan(grid[i, j]) else "yes" if grid[i, j] else "no")
    fig = new_figure(PAGE_WIDTH_IN, 0.9 + 0.22 * len(names))
    ax = fig.subplots()
    cmap = ListedColormap(["#f4a3a3", "#8fd18f"]).with_extremes(bad="0.85")
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, norm=Normalize(0, 1), aspect="auto")
    for (i, j), text in np.ndenumerate(labels):
        ax.text(j, i, text, ha="center", va="center", fontsize=6.5,
                fontweight="bold" if columns[j][2] == "all" else "normal")
    short = {"gr_docks": "GR docks\nevery trial", "gr_bound": "GR within\n5.06 mm, 1.11°", "cl_sc": "CL SC\n56 % in CI",
             "cl_others": "CL 0 %\nSW/DC/TW", "all": "all"}
    ax.set_xticks(range(len(columns)), [short[k] for _, _, k in columns], fontsize=6.5)
    ax.set_yticks(range(len(names)), names, fontsize=6.5)
    for j in range(len(CLAIMS) + 1, len(columns), len(CLAIMS) + 1):
        ax.axvline(j - 0.5, color="k", lw=1.5)
    ax.tick_params(length=0)
    ax.xaxis.set_ticks_position("top")
    for k, (gr, cl) in enumerate(RAW_PAIRINGS):
        ax.text((k + 0.5) * (len(CLAIMS) + 1) - 0.5, len(names) - 0.3, f"{gr} with {cl}", ha="center", va="top",
                fontsize=8, fontweight="bold")
    ax.set_title("The paper's claims per setting (green: holds; CL SC: docked/trials)", fontsize=9)
    return save_figure(fig, out_path)


def plot_grid(table: pd.DataFrame, settings: Sequence[Setting], out_path: str | os.PathLike[str]) -> Path | None:
    """Success over the joint grid of `GRID_AXES`, one map per method; None when the study has no grid."""
    a, b = GRID_AXES
    cells = [s for s in settings if set(x for x, v in s.values if v != AXES[x].default) <= {a, b}]
    va = sorted({s.value(a) for s in cells})
    vb = sorted({s.value(b) for s in cells})
    if len(va) < 2 or len(vb) < 2:
        return None
    methods = list(dict.fromkeys(table["method"]))
    fig = new_figure(PAGE_WIDTH_IN, 4.6)
    panels = fig.subplots(2, math.ceil(len(methods) / 2), squeeze=False).ravel()
    for ax, method in zip(panels, methods, strict=False):
        rows = table[table["method"] == method].set_index("setting")
        grid = np.full((len(va), len(vb)), np.nan)
        labels = np.full(grid.shape, "", dtype=object)
        for s in cells:
            if s.name in rows.index:
                i, j = va.index(s.value(a)), vb.index(s.value(b))
                grid[i, j] = rows.loc[s.name, "success_pct"]
                labels[i, j] = f"{rows.loc[s.name, 'docked']}/{rows.loc[s.name, 'n']}"
        ax.imshow(np.ma.masked_invalid(grid), cmap="RdYlGn", norm=Normalize(0, 100), aspect="auto",
                          origin="lower")
        for (i, j), text in np.ndenumerate(labels):
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(vb)), [f"{v:g}" for v in vb], fontsize=7)
        ax.set_yticks(range(len(va)), [f"{v:g}" for v in va], fontsize=7)
        ax.set_xlabel(AXES[b].label, fontsize=7)
        ax.set_ylabel(AXES[a].label, fontsize=7)
        ax.set_title(method, fontsize=8)
    for ax in panels[len(methods):]:
        ax.set_visible(False)
    fig.colorbar(ScalarMappable(Normalize(0, 100), "RdYlGn"), ax=list(panels), shrink=0.8, label="success [%]")
    return save_figure(fig, out_path)


def plot_sensitivity(table: pd.DataFrame, claims_rows: pd.DataFrame, settings: Sequence[Setting],
                     out_dir: str | os.PathLike[str]) -> list[Path]:
    """Every figure of the module docstring that the settings allow, into ``out_dir``."""
    out = Path(out_dir)
    paths = [plot_success(table, claims_rows, settings, out / FIGURES["success"]),
             plot_x_error(table, settings, out / FIGURES["x_error"]),
             plot_claims(claims_rows, settings, out / FIGURES["claims"])]
    grid = plot_grid(table, settings, out / FIGURES["grid"])
    return paths + ([grid] if grid else [])
