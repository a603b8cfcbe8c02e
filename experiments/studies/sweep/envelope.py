"""The docking envelope of a sweep: where, in start offsets (y, yaw) and distance, each method docks.

A method is a ``localizer/controller`` pair. Trials are pooled into cells of the (y, yaw) grid
(a sampled sweep: each start goes to the nearest cell centre), over scenarios and distances unless
a figure splits them. Per cell: n trials, k successes, the rate k/n and its Wilson 95 % interval
(`experiments.analysis.stats.wilson_interval`).

The **docking region** of a method is the largest axis-aligned block of cells (most cells; ties:
the block nearest the centre) in which every cell's rate is >= :data:`THRESHOLD`. It is a point
criterion: with 9 trials per cell, 95 % means 9 of 9, whose Wilson interval still reaches down to
70 %; the table gives the pooled rate inside the block with its interval, so the evidence behind
the region is in plain view.

Writes ``figures/envelope_success.png`` (rate maps per method and scenario, region outlined),
``figures/envelope_distance.png`` (rate against start distance), ``figures/envelope_errors.png``
(median |stop error| maps over the trials that stopped without contact) and ``envelope.json`` /
``envelope.md`` (the table).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.patches import Rectangle

from experiments.analysis.stats import wilson_interval
from experiments.reporting.figures import PAGE_WIDTH_IN, TOLERANCE, new_figure, save_figure
from experiments.runner.files import write_atomic, write_json

THRESHOLD = 0.95
ENVELOPE_JSON, ENVELOPE_MD = "envelope.json", "envelope.md"
FIGURES = {"success": "envelope_success.png", "distance": "envelope_distance.png", "errors": "envelope_errors.png"}
ERRORS = (("x_err_mm", "|x_err| [mm]"), ("y_err_mm", "|y_err| [mm]"), ("yaw_err_deg", "|yaw_err| [deg]"))


def with_cells(trials: pd.DataFrame, y_cells, yaw_cells, methods=()) -> pd.DataFrame:
    """``trials`` plus ``method``, ``y_cell`` and ``yaw_cell`` (index of the nearest cell centre),
    ordered by ``methods`` (the grid's order; others after them)."""
    df = trials.copy()
    df["method"] = df["localizer"] + "/" + df["controller"]
    rank = {m: k for k, m in enumerate(methods)}
    df = df.sort_values("method", key=lambda col: col.map(lambda m: rank.get(m, len(rank))), kind="stable")
    df["y_cell"] = np.abs(df["start_y_mm"].to_numpy()[:, None] - np.asarray(y_cells)[None, :]).argmin(axis=1)
    df["yaw_cell"] = np.abs(df["start_yaw_deg"].to_numpy()[:, None] - np.asarray(yaw_cells)[None, :]).argmin(axis=1)
    df["success"] = df["success"].astype(bool)
    return df


def rate_grid(df: pd.DataFrame, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(successes, n) per (y cell, yaw cell)."""
    k, n = np.zeros(shape, dtype=int), np.zeros(shape, dtype=int)
    for (i, j), g in df.groupby(["y_cell", "yaw_cell"]):
        k[i, j], n[i, j] = int(g["success"].sum()), len(g)
    return k, n


def docking_region(k: np.ndarray, n: np.ndarray, threshold: float = THRESHOLD) -> tuple[slice, slice] | None:
    """The largest block of cells all docking at >= ``threshold`` (ties: nearest the grid centre), or None."""
    ok = (n > 0) & (k >= threshold * n)
    centre = (np.array(ok.shape) - 1) / 2
    best, best_key = None, None
    for i0, i1 in itertools.combinations_with_replacement(range(ok.shape[0]), 2):
        for j0, j1 in itertools.combinations_with_replacement(range(ok.shape[1]), 2):
            if ok[i0:i1 + 1, j0:j1 + 1].all():
                offset = abs((i0 + i1) / 2 - centre[0]) + abs((j0 + j1) / 2 - centre[1])
                key = ((i1 - i0 + 1) * (j1 - j0 + 1), -offset)
                if best_key is None or key > best_key:
                    best, best_key = (slice(i0, i1 + 1), slice(j0, j1 + 1)), key
    return best


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson_interval(k, n) if n else (np.nan, np.nan)
    return {"successes": int(k), "n": int(n), "rate": k / n if n else float("nan"),
            "wilson_low": float(lo), "wilson_high": float(hi)}


def envelope_summary(df: pd.DataFrame, y_cells, yaw_cells) -> dict:
    """Per method: overall rate, rate per start distance, cells >= THRESHOLD, the docking region."""
    shape = (len(y_cells), len(yaw_cells))
    methods = {}
    for method, g in df.groupby("method", sort=False):
        k, n = rate_grid(g, shape)
        region = docking_region(k, n)
        entry = {**_rate(int(g["success"].sum()), len(g)),
                 "cells_at_threshold": int(((n > 0) & (k >= THRESHOLD * n)).sum()), "cells": int((n > 0).sum()),
                 "by_distance_m": {f"{d:g}": _rate(int(h["success"].sum()), len(h))
                                   for d, h in g.groupby("start_distance_m")},
                 "region": None}
        if region is not None:
            ys, yaws = y_cells[region[0]], yaw_cells[region[1]]
            entry["region"] = {"y_mm": [ys[0], ys[-1]], "yaw_deg": [yaws[0], yaws[-1]],
                               **_rate(int(k[region].sum()), int(n[region].sum()))}
        methods[method] = entry
    return {"threshold": THRESHOLD, "y_cells_mm": list(y_cells), "yaw_cells_deg": list(yaw_cells),
            "scenarios": sorted(df["scenario"].unique()), "distances_m": sorted(df["start_distance_m"].unique()),
            "methods": methods}


def _pct(r: dict) -> str:
    if not r["n"]:
        return "-"
    low, high = 100 * r["wilson_low"], 100 * r["wilson_high"]
    return f"{100 * r['rate']:.0f} % ({r['successes']}/{r['n']}; {low:.0f}-{high:.0f})"


def envelope_table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the summary: one row per method, rates with Wilson 95 % intervals."""
    distances = [f"{d:g}" for d in summary["distances_m"]]
    head = ["method", "success (Wilson 95 %)", f"cells >= {100 * summary['threshold']:.0f} %",
            "region y [mm]", "region yaw [deg]", "success in region", *(f"at {d} m" for d in distances)]
    rows = []
    for method, m in summary["methods"].items():
        reg = m["region"]
        rows.append([method, _pct(m), f"{m['cells_at_threshold']}/{m['cells']}",
                     f"{reg['y_mm'][0]:g} to {reg['y_mm'][1]:g}" if reg else "none",
                     f"{reg['yaw_deg'][0]:g} to {reg['yaw_deg'][1]:g}" if reg else "none", _pct(reg) if reg else "-",
                     *(_pct(m["by_distance_m"][d]) if d in m["by_distance_m"] else "-" for d in distances)])
    return head, rows


def envelope_markdown(summary: dict) -> str:
    head, rows = envelope_table(summary)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows]) + "\n"


def _heatmap(ax, values: np.ndarray, y_cells, yaw_cells, vmax: float, cmap: str, labels: np.ndarray):
    image = ax.imshow(np.ma.masked_invalid(values), origin="lower", aspect="auto", vmin=0, vmax=vmax,
                      cmap=colormaps[cmap].with_extremes(bad="0.85"))
    ax.set_xticks(range(len(yaw_cells)), [f"{v:g}" for v in yaw_cells], fontsize=7)
    ax.set_yticks(range(len(y_cells)), [f"{v:g}" for v in y_cells], fontsize=7)
    for (i, j), text in np.ndenumerate(labels):
        r, g, b, _ = image.cmap(image.norm(values[i, j])) if np.isfinite(values[i, j]) else (1, 1, 1, 1)
        ink = "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"  # readable on dark cells
        ax.text(j, i, text, ha="center", va="center", fontsize=6, color=ink)
    return image


def _panel_grid(rows: int, cols: int, height_per_row: float = 1.9):
    fig = new_figure(PAGE_WIDTH_IN, height_per_row * rows + 0.9)
    return fig, fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)


def success_figure(df: pd.DataFrame, y_cells, yaw_cells):
    """Rate maps: one row per method, one column per scenario and one pooled; region outlined."""
    methods, scenarios = list(dict.fromkeys(df["method"])), ["all", *sorted(df["scenario"].unique())]
    fig, axes = _panel_grid(len(methods), len(scenarios))
    shape, image = (len(y_cells), len(yaw_cells)), None
    for (r, method), (c, scenario) in itertools.product(enumerate(methods), enumerate(scenarios)):
        g = df[(df["method"] == method) & ((df["scenario"] == scenario) | (scenario == "all"))]
        k, n = rate_grid(g, shape)
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        ax = axes[r, c]
        image = _heatmap(ax, 100 * rate, y_cells, yaw_cells, 100, "RdYlGn",
                         np.where(n > 0, np.char.mod("%d", np.rint(100 * np.nan_to_num(rate))), ""))
        region = docking_region(k, n)
        if region is not None:
            i, j = region
            ax.add_patch(Rectangle((j.start - 0.5, i.start - 0.5), j.stop - j.start, i.stop - i.start, fill=False,
                                   lw=2, ec="k"))
        ax.set_title(f"{method}, {scenario}" + (f" (n={int(n.max())}/cell)" if n.any() else ""), fontsize=8)
        if c == 0:
            ax.set_ylabel("start y [mm]", fontsize=8)
        if r == len(methods) - 1:
            ax.set_xlabel("start yaw [deg]", fontsize=8)
    bar = fig.colorbar(image, ax=axes, shrink=0.6)
    bar.set_label(f"success [%]; black box: largest block >= {100 * THRESHOLD:.0f} %", fontsize=8)
    return fig


def distance_figure(df: pd.DataFrame):
    """Success rate (Wilson 95 %) against start distance, one line per method, per scenario and pooled."""
    scenarios = ["all", *sorted(df["scenario"].unique())]
    fig = new_figure(PAGE_WIDTH_IN, 3.0)
    axes = fig.subplots(1, len(scenarios), squeeze=False, sharey=True)[0]
    methods = list(dict.fromkeys(df["method"]))
    for ax, scenario in zip(axes, scenarios, strict=True):
        part = df if scenario == "all" else df[df["scenario"] == scenario]
        for m, method in enumerate(methods):
            g = part[part["method"] == method].groupby("start_distance_m")["success"].agg(["sum", "count"])
            if g.empty:
                continue
            lo, hi = wilson_interval(g["sum"].to_numpy(), g["count"].to_numpy())
            rate = g["sum"] / g["count"]
            x = g.index.to_numpy() + (m - (len(methods) - 1) / 2) * 0.01  # a small dodge so bars do not overlap
            ax.errorbar(x, 100 * rate, yerr=[100 * (rate - lo), 100 * (hi - rate)], marker="o", ms=4, capsize=3,
                        label=method, color=f"C{m}")
        ax.axhline(100 * THRESHOLD, color="0.5", ls=":", lw=1)
        ax.set_title(scenario, fontsize=9)
        ax.set_xlabel("start distance [m]", fontsize=8)
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success [%], Wilson 95 % CI", fontsize=8)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(methods), frameon=False, fontsize=8)
    return fig


def errors_figure(df: pd.DataFrame, y_cells, yaw_cells):
    """Median |stop error| per cell over the trials that stopped without contact (a timed-out or
    colliding trial's final pose is no stop error), scaled to the tolerance."""
    methods = list(dict.fromkeys(df["method"]))
    fig, axes = _panel_grid(len(methods), len(ERRORS))
    image, stopped = None, np.isfinite(df["time_to_stop_s"]) & ~df["collided"].astype(bool)
    for (r, method), (c, (column, label)) in itertools.product(enumerate(methods), enumerate(ERRORS)):
        g = df[(df["method"] == method) & stopped]
        med = np.full((len(y_cells), len(yaw_cells)), np.nan)
        for (i, j), h in g.groupby(["y_cell", "yaw_cell"]):
            med[i, j] = h[column].abs().median()
        tolerance = TOLERANCE[column]
        image = _heatmap(axes[r, c], 100 * med / tolerance, y_cells, yaw_cells, 100, "viridis",
                         np.where(np.isfinite(med), np.char.mod("%.3g", np.nan_to_num(med)), ""))
        axes[r, c].set_title(f"{method}: median {label}", fontsize=8)
        if c == 0:
            axes[r, c].set_ylabel("start y [mm]", fontsize=8)
        if r == len(methods) - 1:
            axes[r, c].set_xlabel("start yaw [deg]", fontsize=8)
    bar = fig.colorbar(image, ax=axes, shrink=0.6)
    bar.set_label("median |error|, % of tolerance (35 mm, 4 deg)\ngrey: no trial stopped without contact", fontsize=8)
    return fig


def write_envelope(trials: pd.DataFrame, out: str | Path, grid, timing: dict | None = None) -> dict:
    """The figures, envelope.json and envelope.md of a sweep's trials; returns the summary."""
    out = Path(out)
    y_cells, yaw_cells = np.asarray(grid.y_cells), np.asarray(grid.yaw_cells)
    df = with_cells(trials, y_cells, yaw_cells, grid.methods)
    summary = {**envelope_summary(df, grid.y_cells, grid.yaw_cells), "grid": grid.name, **(timing or {})}
    save_figure(success_figure(df, y_cells, yaw_cells), out / "figures" / FIGURES["success"])
    save_figure(errors_figure(df, y_cells, yaw_cells), out / "figures" / FIGURES["errors"])
    if len(summary["distances_m"]) > 1:
        save_figure(distance_figure(df), out / "figures" / FIGURES["distance"])
    write_json(out / ENVELOPE_JSON, summary)
    write_atomic(out / ENVELOPE_MD, f"# Docking envelope: {grid.name}\n\n{envelope_markdown(summary)}")
    return summary


__all__ = ["ENVELOPE_JSON", "ENVELOPE_MD", "FIGURES", "THRESHOLD", "docking_region", "envelope_markdown",
           "envelope_summary", "envelope_table", "write_envelope"]
