"""Figures of the docking study, after the paper's Fig. 10 and Fig. 11 (matplotlib, headless).

Each figure has a builder ``<name>_figure(...) -> Figure`` that draws on a bare
``matplotlib.figure.Figure`` (Agg canvas, no pyplot state, no display needed) and a writer
``plot_<name>(..., out_path) -> Path`` that saves it as PNG atomically (temporary file beside the
target, then ``os.replace``). Figures are at most :data:`PAGE_WIDTH_IN` wide, so the report shows
them at their natural size; legends sit outside the axes.

Inputs
------
``trials``: the trials table (see :mod:`experiments.analysis.stats`; columns ``scenario, localizer, success,
x_err_mm, y_err_mm, yaw_err_deg`` at least). ``summary``: the dict of :func:`experiments.analysis.stats.summarize`
(optional; computed when needed and not given).

``trajectories`` (``DIR/trajectories.csv``): a DataFrame or a list of dicts, one row per recorded
step of a trial, columns

===============  =====================================================================
``trial_id``     identifies the trial (the same value as in the trials table's ``trial_id``)
``scenario``     SC, SW, DC, TW, ...
``localizer``    gr, cl, ... (an optional ``controller`` column labels methods as in stats)
``t_s``          time since the start of the trial, s
``x_mm``         true robot x in the stop frame S, mm (negative while approaching; 0 at the stop point)
``y_mm``         true robot y in S, mm
``yaw_deg``      true robot yaw in S, degrees
``est_x_mm``     robot x in S as the localizer's estimate puts it, mm (empty: no estimate that step)
``est_y_mm``     the same for y, mm
``est_yaw_deg``  the same for yaw, degrees
===============  =====================================================================

The ``est_*`` columns are needed by :func:`localization_error_figure` only.
"""

from __future__ import annotations

import math
import os
import string
from collections.abc import Iterable, Sequence
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import BarContainer
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from matplotlib.ticker import MaxNLocator

from dock_env import PAPER_SCENARIOS, CartSpec, Pose2D, RobotSpec, TaskSpec
from dock_env.render import COLOURS as SCENE_COLOURS
from dock_env.scenarios import build_scene
from dock_env.scene import cart_solids
from experiments.analysis import paper_reference, stats
from experiments.runner.files import write_atomic

TRAJECTORY_COLUMNS: tuple[str, ...] = ("trial_id", "scenario", "localizer", "t_s", "x_mm", "y_mm", "yaw_deg")
ESTIMATE_COLUMNS: tuple[str, ...] = ("est_x_mm", "est_y_mm", "est_yaw_deg")
#: Paper's colours: pink for CL, light blue for GR; other methods get tab10 colours.
METHOD_COLORS = {"cl": "#f4a3b8", "gr": "#8ec5e8"}
METHOD_EDGE = {"cl": "#c2185b", "gr": "#1f77b4"}
_FALLBACK = ("#ffbb78", "#98df8a", "#c5b0d5", "#c49c94", "#dbdb8d", "#9edae5", "#ff9896")
_FALLBACK_EDGE = ("#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#bcbd22", "#17becf", "#d62728")
TOLERANCE = {"y_err_mm": paper_reference.TOLERANCE["position_mm"], "x_err_mm": paper_reference.TOLERANCE["position_mm"],
             "yaw_err_deg": paper_reference.TOLERANCE["yaw_deg"]}
FIGURE_FILES = {"success": "success_rates.png", "boxplots": "error_boxplots.png",
                "reduction": "error_reduction.png", "trajectories": "trajectories.png",
                "paths": "paths_over_scene.png", "localization": "localization_error.png"}
#: The report's page is 1,200 px wide: 9.5 in at :data:`DPI` leaves room for its margins.
PAGE_WIDTH_IN = 9.5
DPI = 120
#: Star colour of the method pairs within a scenario (the paper's yellow, darkened to read on white).
PAIR_COLOR = "#b8860b"
STARS_NOTE = "stars: Holm-adjusted pairwise p, **** < 1e-4, *** < 1e-3, ** < 0.01, * < 0.05, ns otherwise"
#: The paper's published success rate, drawn over our bar (on top of a 0 % stripe too).
PAPER_MARKER: dict[str, Any] = {"marker": "D", "color": "k", "mfc": "white", "mew": 1.5, "ms": 7, "ls": "none",
                                "zorder": 5}
#: Width of the distance bins of the localisation-error figure, m.
DISTANCE_BIN_M = 0.05


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def save_figure(fig: Figure, out_path: str | os.PathLike[str], dpi: int = DPI) -> Path:
    """Render ``fig`` to PNG bytes and write them atomically to ``out_path``; returns the path."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return write_atomic(out_path, buf.getvalue())


def new_figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figure_legend(fig: Figure, handles: Sequence[Any], ncols: int, title: str | None = None) -> Legend:
    """One legend for the whole figure, below every axes (constrained layout makes room for it)."""
    return fig.legend(handles=list(handles), loc="outside lower center", ncols=ncols, frameon=False,
                      title=title, title_fontsize=9, fontsize=9)


def controller_tick(label: str) -> str:
    """A controller label as a tick or legend entry: PID's belief stage alone ("pid" -> "raw",
    "pid+ekf" -> "+ekf"), a PID preset's name before it ("pid_fast" -> "fast raw", "pid_fast+ekf" ->
    "fast +ekf"), any other label as it is."""
    name, plus, belief = label.partition("+")
    if name != "pid" and not name.startswith("pid_"):
        return label
    stage = plus + belief if plus else "raw"
    return stage if name == "pid" else f"{name.removeprefix('pid_')} {stage}"


def group_offsets(n_bars: int) -> tuple[np.ndarray, float]:
    """Offsets from a group's centre of ``n_bars`` side-by-side bars filling 0.8 of the group, and their width."""
    width = 0.8 / max(1, n_bars)
    return -0.4 + width * (np.arange(n_bars) + 0.5), width


def draw_rates(ax: Axes, x: np.ndarray, successes: np.ndarray, n: np.ndarray, width: float, face: str, edge: str,
               fontsize: float = 9) -> BarContainer:
    """Success-rate bars in % with Wilson 95 % intervals, ``k/n`` above each interval (upright
    when ``width`` leaves room for it, else turned) and, for a 0 % rate, a thick stripe in the edge
    colour on the baseline (gid ``"zero-rate"``) so it shows."""
    x, k, n = np.asarray(x, dtype=float), np.asarray(successes, dtype=int), np.asarray(n, dtype=int)
    rate = 100.0 * k / n
    lo, hi = (100.0 * b for b in stats.wilson_interval(k, n))
    bars = ax.bar(x, rate, width=width * 0.95, color=face, edgecolor=edge)
    ax.errorbar(x, rate, yerr=[rate - np.minimum(lo, rate), np.maximum(hi, rate) - rate], fmt="none",
                ecolor="0.25", elinewidth=1.0, capsize=3)
    for xi in x[k == 0]:
        ax.plot([xi - width * 0.45, xi + width * 0.45], [0.0, 0.0], color=edge, lw=5, solid_capstyle="butt",
                gid="zero-rate")
    for xi, top, ki, ni in zip(x, hi, k, n, strict=True):
        ax.text(xi, top + 3.5, f"{ki}/{ni}", ha="center", va="bottom", fontsize=fontsize,
                rotation=0 if width >= 0.2 else 90)
    return bars


def _colors(methods: Sequence[str]) -> tuple[dict[str, str], dict[str, str]]:
    face, edge = {}, {}
    k = 0
    for m in methods:
        key = m.lower()
        if key in METHOD_COLORS:
            face[m], edge[m] = METHOD_COLORS[key], METHOD_EDGE[key]
        else:
            face[m], edge[m] = _FALLBACK[k % len(_FALLBACK)], _FALLBACK_EDGE[k % len(_FALLBACK_EDGE)]
            k += 1
    return face, edge


def _display(m: str) -> str:
    return m.upper() if paper_reference.paper_name(m) else m


def _line_style(m: str) -> str:
    """GR solid, CL dashed, the rest dotted (as in Fig. 10)."""
    return {"gr": "-", "cl": "--"}.get(m.lower(), ":")


def _error_name(err: str) -> str:
    return paper_reference.ERROR_LABELS.get(err, err).split(" ")[0]


def _plot_order(methods: Sequence[str]) -> list[str]:
    """The paper draws CL left of GR: put cl first, gr second, then the rest."""
    low = [m.lower() for m in methods]
    first = [methods[low.index(n)] for n in ("cl", "gr") if n in low]
    return first + [m for m in methods if m not in first]


def _frame(trials: pd.DataFrame) -> pd.DataFrame:
    df = stats.validate_trials(trials)
    if df.empty:
        raise ValueError("trials table is empty")
    df["method"] = stats.method_labels(df)
    return df


def _scenarios(df: pd.DataFrame) -> list[str]:
    return stats.ordered_scenarios(df["scenario"])


def _methods(df: pd.DataFrame) -> list[str]:
    return _plot_order(stats.ordered_methods(df["method"]))


def _key(label: str, **style: Any) -> Line2D:
    """A legend entry for a line or marker style."""
    return Line2D([], [], label=label, **style)


def _method_keys(methods: Sequence[str], edge: dict[str, str]) -> list[Line2D]:
    return [_key(_display(m), color=edge[m], ls=_line_style(m), lw=1.5) for m in methods]


def _tolerance_keys() -> list[Line2D]:
    tol_p, tol_y = paper_reference.TOLERANCE["position_mm"], paper_reference.TOLERANCE["yaw_deg"]
    return [_key(f"tolerance ±{tol_p:g} mm / ±{tol_y:g}°", color="red", ls="--", lw=1),
            _key("zero error", color="green", ls="--", lw=1)]


# ----------------------------------------------------------------------------------------------
# Fig. 10(c): success rates
# ----------------------------------------------------------------------------------------------

def success_rates_figure(trials: pd.DataFrame) -> Figure:
    """Bars of the success rate per scenario and method with Wilson 95 % intervals; the paper's
    rates as black diamonds; a 0 % rate drawn as a stripe on the baseline."""
    df = _frame(trials)
    counts = stats.success_counts(df)
    scen, methods = _scenarios(df), _methods(df)
    face, edge = _colors(methods)
    fig = new_figure(min(PAGE_WIDTH_IN, 1.5 * len(scen) + 2.5), 4.0)
    ax = fig.add_subplot()
    offsets, width = group_offsets(len(methods))
    for j, m in enumerate(methods):
        cells = [i for i, s in enumerate(scen) if s in counts[m]]
        k = [counts[m][scen[i]]["success"] for i in cells]
        n = [counts[m][scen[i]]["n"] for i in cells]
        draw_rates(ax, np.array(cells) + offsets[j], np.array(k), np.array(n), width, face[m], edge[m])
        published = paper_reference.SUCCESS_RATE.get(paper_reference.paper_name(m) or "", {})
        shown = [i for i in cells if scen[i] in published]
        ax.plot(np.array(shown) + offsets[j], [100 * published[scen[i]] for i in shown], **PAPER_MARKER)
    ax.set_xticks(np.arange(len(scen)), scen)
    ax.set_ylim(-4, 118)
    ax.set_yticks(np.arange(0, 101, 20))
    ax.set_ylabel("success rate [%]")
    ax.set_title("Docking success rate (cf. paper Fig. 10(c))")
    ax.grid(axis="y", alpha=0.3)
    handles: list[Artist] = [Patch(facecolor=face[m], edgecolor=edge[m], label=_display(m)) for m in methods]
    handles += [_key("paper", **PAPER_MARKER), _key("Wilson 95 % interval", color="0.25", lw=1, marker="_", ms=8),
                _key("0 % (no success)", color="0.4", lw=5)]
    figure_legend(fig, handles, ncols=min(len(handles), 5), title="label above a bar: successes / trials")
    return fig


def plot_success_rates(trials: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    return save_figure(success_rates_figure(trials), out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 11(a-c): box plots with significance stars, one row per method with its own scale
# ----------------------------------------------------------------------------------------------

def _bracket(ax: Axes, x0: float, x1: float, y: float, h: float, text: str, color: str) -> None:
    ax.plot([x0, x0, x1, x1], [y, y + h, y + h, y], color=color, lw=1.0)
    ax.text((x0 + x1) / 2, y + h, text, ha="center", va="bottom", color=color, fontsize=9, fontweight="bold")


def _significant(pairs: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    return [pr for pr in pairs if pr.get("p_adj") is not None and pr["p_adj"] < stats.ALPHA]


def _simple_effects(df: pd.DataFrame, err: str, summary: dict[str, Any] | None) -> dict[str, Any]:
    if summary is not None and err in summary.get("simple_effects", {}):
        return summary["simple_effects"][err]
    return stats.simple_main_effects(df, err)


def _method_boxes(ax: Axes, df: pd.DataFrame, method: str, scen: Sequence[str], error: str, face: str, edge: str,
                  pairs: Sequence[dict[str, Any]]) -> None:
    """One method's boxes per scenario on an axis scaled to its own data, with the significant
    scenario pairs as brackets in the method's colour."""
    pos: dict[str, int] = {}
    data = []
    for i, s in enumerate(scen):
        v = df.loc[df["scenario"] == s, error].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            pos[s] = i
            data.append(v)
    if data:
        ax.boxplot(data, positions=list(pos.values()), widths=0.5, patch_artist=True, showmeans=True,
                   manage_ticks=False, boxprops={"facecolor": face, "edgecolor": edge},
                   medianprops={"color": edge, "lw": 1.8}, whiskerprops={"color": edge}, capprops={"color": edge},
                   meanprops={"marker": r"$\spadesuit$", "markerfacecolor": "red", "markeredgecolor": "red",
                              "markersize": 8},
                   flierprops={"marker": "o", "markerfacecolor": "0.55", "markeredgecolor": "0.55", "markersize": 3})
    values = np.concatenate(data) if data else np.array([-1.0, 1.0])
    tol = TOLERANCE.get(error)
    on_scale = tol is None or float(np.abs(values).max()) >= tol / 2
    extent = np.concatenate([values, [0.0], [-tol, tol] if tol is not None and on_scale else []])
    top, bottom = float(extent.max()), float(extent.min())
    span = max(top - bottom, 1e-3 * max(abs(top), abs(bottom)), 1e-6)
    level, h = top + 0.06 * span, 0.03 * span
    for pr in _significant(pairs):
        if pr["a"] in pos and pr["b"] in pos:
            _bracket(ax, pos[pr["a"]], pos[pr["b"]], level, h, pr["stars"], edge)
            level += 0.14 * span
    ax.set_ylim(bottom - (0.08 if on_scale else 0.22) * span, level + 0.04 * span)
    ax.axhline(0.0, color="green", ls="--", lw=1)
    if tol is not None:
        _tolerance_lines(ax, tol, " mm" if error.endswith("_mm") else "°", on_scale)
    ax.set_xticks(np.arange(len(scen)), scen)
    ax.set_xlim(-0.6, len(scen) - 0.4)
    ax.grid(axis="y", alpha=0.3)


def _tolerance_lines(ax: Axes, tol: float, unit: str, on_scale: bool) -> None:
    """The +-tolerance lines, or, for data far inside the tolerance, a note in the strip left for
    it below the data."""
    if on_scale:
        for t in (tol, -tol):
            ax.axhline(t, color="red", ls="--", lw=1)
    else:
        ax.text(0.99, 0.015, f"±{tol:g}{unit} tolerance off scale", transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8, color="red")


def _method_pair_ticks(ax: Axes, scen: Sequence[str], simple: dict[str, Any], named: bool) -> None:
    """Tick labels "scenario" plus, below, the stars of the method pairs compared within it, each
    with the pair's names if ``named`` (else the stars alone: a figure of two methods)."""
    labels = []
    for s in scen:
        pairs = [pr for pr in simple.get("method_within_scenario", {}).get(s, {}).get("pairwise", [])
                 if pr.get("stars")]
        lines = [f"{_display(pr['a'])}–{_display(pr['b'])} {pr['stars']}" if named else pr["stars"] for pr in pairs]
        labels.append("\n".join([s, *lines]))
    ax.set_xticks(np.arange(len(scen)), labels)
    for tick in ax.get_xticklabels():
        tick.set_color(PAIR_COLOR)
        if named:
            tick.set_fontsize(8)


def _method_pairs(simple_effects: Iterable[dict[str, Any]]) -> list[tuple[str, str]]:
    """The (a, b) method pairs tested within the scenarios, in display names, each once."""
    pairs = ((_display(pr["a"]), _display(pr["b"])) for simple in simple_effects
             for ent in simple.get("method_within_scenario", {}).values() for pr in ent.get("pairwise", []))
    return list(dict.fromkeys(pairs))


def _panel_letter(k: int) -> str:
    """a, b, ..., z, aa, bb, ..."""
    return string.ascii_lowercase[k % 26] * (k // 26 + 1)


def _box_keys() -> list[Any]:
    return [Patch(facecolor="white", edgecolor="k", label="box: quartiles, line: median"),
            _key("mean", color="red", marker=r"$\spadesuit$", ls="none", ms=8),
            _key("outlier (> 1.5 IQR)", color="0.55", marker="o", ls="none", ms=4),
            *_tolerance_keys()]


def error_boxplots_figure(trials: pd.DataFrame, *, summary: dict[str, Any] | None = None,
                          errors: Sequence[str] = stats.ERROR_COLUMNS) -> Figure:
    """Box plots of each error per scenario (cf. Fig. 11(a-c)), one row per method, each panel on
    its own y-scale so that a method's mm-level spread is not flattened by another's metre-level
    failures.

    Boxes: quartiles, line: median, red spade: mean, grey dots: outliers; red dashed: the +-35 mm /
    +-4 deg tolerance (noted when off scale); green dashed: zero error. Stars from the Holm-adjusted
    pairwise tests of ``summary`` (computed if not given): brackets in the method's colour between
    scenarios within that method; below the bottom row's scenario names, the method pairs within
    the scenario.
    """
    df = _frame(trials)
    scen, methods = _scenarios(df), _methods(df)
    face, edge = _colors(methods)
    simple = {err: _simple_effects(df, err, summary) for err in errors}
    compared = _method_pairs(simple.values())
    fig = new_figure(PAGE_WIDTH_IN, 2.5 * len(methods) + 1.6)
    axes = fig.subplots(len(methods), len(errors), squeeze=False)
    for col, err in enumerate(errors):
        for row, m in enumerate(methods):
            ax = axes[row][col]
            pairs = simple[err].get("scenario_within_method", {}).get(m, {}).get("pairwise", [])
            _method_boxes(ax, df[df["method"] == m], m, scen, err, face[m], edge[m], pairs)
            ax.set_title(f"({_panel_letter(row * len(errors) + col)}) {_error_name(err)}: {_display(m)}",
                         fontsize=10)
            ax.set_ylabel(paper_reference.ERROR_LABELS.get(err, err))
        _method_pair_ticks(axes[-1][col], scen, simple[err], named=len(compared) > 1)
    which = " vs ".join(compared[0]) if len(compared) == 1 else "method pairs"
    figure_legend(fig, _box_keys(), ncols=3, title=f"{STARS_NOTE}\nbrackets: scenario pairs within a method; "
                                                     f"{which} within a scenario: stars under its name, bottom row")
    fig.suptitle("Docking errors in the stop frame S, one row per method on its own scale (cf. paper Fig. 11)",
                 fontsize=11)
    return fig


def plot_error_boxplots(trials: pd.DataFrame, out_path: str | os.PathLike[str], *,
                        summary: dict[str, Any] | None = None,
                        errors: Sequence[str] = stats.ERROR_COLUMNS) -> Path:
    return save_figure(error_boxplots_figure(trials, summary=summary, errors=errors), out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 11(d): error reduction
# ----------------------------------------------------------------------------------------------

def _reduction_value(red: dict[str, Any], group: str, bar: str) -> float:
    """The reduction in % of error type ``group`` ("overall": mean of the types) in scenario ``bar``
    ("mean": the mean over scenarios); NaN where undefined."""
    if bar == "mean":
        v = red.get(group, {}).get("mean_over_scenarios")
    elif group == "overall":
        per = [red.get(e, {}).get("per_scenario", {}).get(bar, {}).get("reduction") for e in stats.ERROR_COLUMNS]
        v = float(np.mean(per)) if all(p is not None for p in per) else None
    else:
        v = red.get(group, {}).get("per_scenario", {}).get(bar, {}).get("reduction")
    return np.nan if v is None else 100.0 * v


def error_reduction_figure(trials: pd.DataFrame, *, summary: dict[str, Any] | None = None, method: str = "gr",
                           baseline: str = "cl") -> Figure:
    """Error reduction of ``method`` vs ``baseline`` (cf. Fig. 11(d)), each bar labelled with its value.

    Groups: y_err, x_err, yaw_err, overall; bars: each scenario and the mean over scenarios
    (hatched), with the paper's published mean as a black line.
    """
    if summary is not None and "error_reduction" in summary:
        red = summary["error_reduction"]
    else:
        red = stats.error_reduction(trials, method=method, baseline=baseline)
    groups = [*stats.ERROR_COLUMNS, "overall"]
    scen = list(dict.fromkeys(s for e in stats.ERROR_COLUMNS for s in red.get(e, {}).get("per_scenario", {})))
    bars = [*scen, "mean"]
    fig = new_figure(PAGE_WIDTH_IN, 4.4)
    ax = fig.add_subplot()
    offsets, width = group_offsets(len(bars))
    x = np.arange(len(groups))
    cmap = ("#4c72b0", "#55a868", "#c44e52", "#8172b2", "#ccb974", "#64b5cd", "#8c8c8c")
    values = []
    for j, b in enumerate(bars):
        vals = np.array([_reduction_value(red, g, b) for g in groups])
        values.append(vals)
        xs = x + offsets[j]
        cont = ax.bar(xs, np.nan_to_num(vals), width=width * 0.95, color=cmap[j % len(cmap)] if b != "mean" else "0.35",
                      hatch="//" if b == "mean" else None, edgecolor="k", lw=0.5, label=b)
        ax.bar_label(cont, labels=["n/a" if np.isnan(v) else f"{v:.1f}" for v in vals], padding=2, fontsize=8)
        if b == "mean":
            for xi, g in zip(xs, groups, strict=True):
                ax.plot([xi - width * 0.6, xi + width * 0.6], [100 * paper_reference.ERROR_REDUCTION[g]] * 2, color="k",
                        lw=2.5)
    finite = np.concatenate(values)
    finite = finite[np.isfinite(finite)]
    low = min(0.0, float(finite.min())) if finite.size else 0.0
    ax.set_ylim(low - 12 if low < 0 else 0, max(100.0, float(finite.max()) if finite.size else 0.0) + 12)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, [_error_name(g) for g in groups])
    ax.set_ylabel("error reduction [%]")
    m_lab, b_lab = _display(red.get("method", method)), _display(red.get("baseline", baseline))
    ax.set_title(f"Error reduction {m_lab} vs {b_lab}: 1 − mean|e_{m_lab}| / mean|e_{b_lab}| (cf. Fig. 11(d))",
                 fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    if red.get("reason"):
        ax.text(0.5, 0.5, red["reason"], transform=ax.transAxes, ha="center", va="center", color="red")
    handles: list[Artist] = [Patch(facecolor=cmap[j % len(cmap)], edgecolor="k", label=b) for j, b in enumerate(scen)]
    handles += [Patch(facecolor="0.35", edgecolor="k", hatch="//", label="mean over scenarios"),
                _key("paper (mean)", color="k", lw=2.5)]
    figure_legend(fig, handles, ncols=len(handles), title="labels: reduction in %")
    return fig


def plot_error_reduction(trials: pd.DataFrame, out_path: str | os.PathLike[str], *,
                         summary: dict[str, Any] | None = None, method: str = "gr", baseline: str = "cl") -> Path:
    return save_figure(error_reduction_figure(trials, summary=summary, method=method, baseline=baseline), out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 10(a, b): trajectories
# ----------------------------------------------------------------------------------------------

def validate_trajectories(trajectories: pd.DataFrame | Iterable[dict[str, Any]],
                          required: Sequence[str] = TRAJECTORY_COLUMNS) -> pd.DataFrame:
    """The trajectories as a DataFrame with the ``required`` columns (numbers as floats) and a
    ``method`` column; ValueError naming missing columns, or for an empty table."""
    df = trajectories.copy() if isinstance(trajectories, pd.DataFrame) else pd.DataFrame(list(trajectories))
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise ValueError(f"trajectories are missing required column(s): {', '.join(missing)}")
    if df.empty:
        raise ValueError("trajectories are empty: no recorded steps to draw")
    for c in ("trial_id", "scenario", "localizer"):
        df[c] = df[c].astype(str)
    for c in required:
        if c not in ("trial_id", "scenario", "localizer"):
            df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["method"] = stats.method_labels(df)
    return df


def select_trajectories(trajectories: pd.DataFrame | Iterable[dict[str, Any]], trials: pd.DataFrame, *,
                        start_y_mm: float = 50.0, start_yaw_deg: float = 10.0, rep: int | None = None) -> pd.DataFrame:
    """The trajectories of the trials that started at (``start_y_mm``, ``start_yaw_deg``): one per
    scenario and method (the lowest ``rep``, or ``rep`` if given), as in Fig. 10.

    Needs ``trial_id``, ``start_y_mm`` and ``start_yaw_deg`` in ``trials``.
    """
    traj = validate_trajectories(trajectories)
    need = ["trial_id", "scenario", "localizer", "start_y_mm", "start_yaw_deg"]
    missing = [c for c in need if c not in trials.columns]
    if missing:
        raise ValueError(f"trials table is missing column(s) needed to select trajectories: {', '.join(missing)}")
    t = trials.copy()
    t["trial_id"] = t["trial_id"].astype(str)
    t["method"] = stats.method_labels(t.assign(localizer=t["localizer"].astype(str)))
    sel = t[np.isclose(t["start_y_mm"].astype(float), start_y_mm, atol=0.5)
            & np.isclose(t["start_yaw_deg"].astype(float), start_yaw_deg, atol=0.05)]
    if rep is not None and "rep" in sel.columns:
        sel = sel[sel["rep"] == rep]
    if "rep" in sel.columns:
        sel = sel.sort_values("rep")
    ids = sel.groupby(["scenario", "method"], sort=False)["trial_id"].first().tolist()
    return traj[traj["trial_id"].isin(ids)].reset_index(drop=True)


def timed_out_trials(trials: pd.DataFrame) -> set[str]:
    """Ids of the trials that never stopped (``time_to_stop_s`` empty: truncated at the time limit)."""
    if "trial_id" not in trials.columns or "time_to_stop_s" not in trials.columns:
        return set()
    stopped = pd.to_numeric(trials["time_to_stop_s"], errors="coerce")
    return set(trials.loc[stopped.isna(), "trial_id"].astype(str))


def time_window(df: pd.DataFrame, timed_out: Iterable[str]) -> float:
    """The right end of the time axis: a little past the longest run that stopped, or past the
    longest run if every run timed out."""
    ends = df.groupby("trial_id")["t_s"].max()
    stopped = ends[~ends.index.isin(list(timed_out))]
    return 1.05 * float((stopped if len(stopped) else ends).max())


def _mark_timeout(ax: Axes, tr: pd.DataFrame, t_max: float, color: str) -> None:
    """A triangle where a timed-out run leaves the time axis, labelled with the time it ran to."""
    shown = tr[tr["t_s"] <= t_max]
    if shown.empty or tr["t_s"].iloc[-1] <= t_max:
        return
    t, yaw = shown["t_s"].iloc[-1], shown["yaw_deg"].iloc[-1]
    ax.plot(t, yaw, ">", color=color, ms=7, clip_on=False)
    ax.annotate(f"runs to {tr['t_s'].iloc[-1]:.0f} s", (t, yaw), textcoords="offset points", xytext=(-6, -5),
                ha="right", va="top", fontsize=8, color=color)


def trajectories_figure(trajectories: pd.DataFrame | Iterable[dict[str, Any]], *,
                        trial_ids: Sequence[Any] | None = None, title: str | None = None,
                        timed_out: Iterable[str] = ()) -> Figure:
    """Position (y over x in S) and yaw-over-time trajectories per scenario (cf. Fig. 10(a, b)).

    One column per scenario; top row the path in the stop frame (x_mm horizontal, y_mm vertical,
    the stop point at the origin), bottom row yaw_deg against t_s. GR solid, CL dashed (others
    dotted), an x at the end pose. Red dashed: the +-35 mm and +-4 deg tolerance; green: the goal.
    ``trial_ids`` restricts the plot to those trials; by default every trial in ``trajectories`` is
    drawn. The time axis ends just past the longest run not in ``timed_out``; a run that goes on
    beyond it (a timeout) ends in a triangle labelled with the time it ran to.
    """
    df = validate_trajectories(trajectories)
    if trial_ids is not None:
        df = df[df["trial_id"].isin([str(t) for t in trial_ids])]
        if df.empty:
            raise ValueError("none of the trial_ids is in the trajectories")
    timed_out = {str(t) for t in timed_out}
    t_max = time_window(df, timed_out)
    scen, methods = _scenarios(df), _methods(df)
    _, edge = _colors(methods)
    fig = new_figure(PAGE_WIDTH_IN, 6.2)
    axes = fig.subplots(2, len(scen), squeeze=False)
    for i, s in enumerate(scen):
        ax_p, ax_y = axes[0][i], axes[1][i]
        for m in methods:
            for tid, tr in df[(df["scenario"] == s) & (df["method"] == m)].groupby("trial_id", sort=True):
                tr = tr.sort_values("t_s")
                ax_p.plot(tr["x_mm"], tr["y_mm"], _line_style(m), color=edge[m], lw=1.3)
                ax_p.plot(tr["x_mm"].iloc[-1], tr["y_mm"].iloc[-1], "x", color=edge[m], ms=7, mew=1.5)
                ax_y.plot(tr["t_s"], tr["yaw_deg"], _line_style(m), color=edge[m], lw=1.3)
                if tid in timed_out:
                    _mark_timeout(ax_y, tr, t_max, edge[m])
        tol_p, tol_y = paper_reference.TOLERANCE["position_mm"], paper_reference.TOLERANCE["yaw_deg"]
        for ax, tol in ((ax_p, tol_p), (ax_y, tol_y)):
            ax.axhline(tol, color="red", ls="--", lw=0.8)
            ax.axhline(-tol, color="red", ls="--", lw=0.8)
            ax.axhline(0, color="green", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
        ax_p.plot([0], [0], marker="*", color="green", ms=11, ls="none")
        ax_p.set_title(s)
        ax_p.set_xlabel("x in S [mm]")
        ax_p.xaxis.set_major_locator(MaxNLocator(3))
        ax_y.set_xlim(0, t_max)
        ax_y.set_xlabel("t [s]")
    axes[0][0].set_ylabel("y in S [mm]")
    axes[1][0].set_ylabel("yaw in S [deg]")
    handles = [*_method_keys(methods, edge), _key("end pose", color="0.2", marker="x", ls="none", ms=7, mew=1.5),
               _key("stop point S", color="green", marker="*", ls="none", ms=11),
               _key("timed out: runs on to the time limit", color="0.2", marker=">", ls="none", ms=7),
               *_tolerance_keys()]
    figure_legend(fig, handles, ncols=4)
    fig.suptitle(title or "Robot trajectories in the stop frame (cf. paper Fig. 10(a, b))", fontsize=11)
    return fig


def plot_trajectories(trajectories: pd.DataFrame | Iterable[dict[str, Any]], out_path: str | os.PathLike[str], *,
                      trial_ids: Sequence[Any] | None = None, title: str | None = None,
                      timed_out: Iterable[str] = ()) -> Path:
    return save_figure(trajectories_figure(trajectories, trial_ids=trial_ids, title=title, timed_out=timed_out),
                       out_path)


# ----------------------------------------------------------------------------------------------
# paths over the scene (top-down, world frame = cart frame C)
# ----------------------------------------------------------------------------------------------

def scene_solids(scenario: str, cart: CartSpec, task: TaskSpec) -> tuple[Any, ...]:
    """The static solids of a paper scenario (which has no random geometry), else the target cart alone."""
    if scenario in PAPER_SCENARIOS:
        return build_scene(scenario, cart, np.random.default_rng(0), task.start_distance).solids
    return cart_solids(cart)


def _scene_colour(kind: str) -> tuple[float, float, float]:
    """The env rendering's RGB colour of a solid's kind, as matplotlib fractions."""
    r, g, b = SCENE_COLOURS[kind]
    return r / 255.0, g / 255.0, b / 255.0


def draw_scene(ax: Axes, solids: Iterable[Any]) -> None:
    """Fill every convex part of ``solids`` in its kind's scene colour."""
    for solid in solids:
        colour = _scene_colour(solid.kind)
        for part in solid.parts:
            ax.add_patch(Polygon(part, closed=True, facecolor=colour, edgecolor="none", zorder=1))


def _in_cart_frame(tr: pd.DataFrame, stop_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory positions in S (mm) as world (= cart frame C) coordinates in m: S is C shifted by
    ``stop_distance`` along -x with the same axes."""
    return tr["x_mm"].to_numpy() / 1000.0 - stop_distance, tr["y_mm"].to_numpy() / 1000.0


def paths_figure(trajectories: pd.DataFrame | Iterable[dict[str, Any]], *, cart: CartSpec | None = None,
                 robot: RobotSpec | None = None, task: TaskSpec | None = None) -> Figure:
    """Top-down robot paths of every trial over the scene, one panel per scenario, world frame C.

    Rails, walls and pallets as in the env's rendering; each trial's path in its method's colour and
    line style, the robot's footprint at the end pose outlined; the stop point S (star) and the pin
    (+). A ``random`` scene differs per trial, so only its target cart is drawn.
    """
    cart, robot, task = cart or CartSpec(), robot or RobotSpec(), task or TaskSpec()
    df = validate_trajectories(trajectories)
    scen, methods = _scenarios(df), _methods(df)
    _, edge = _colors(methods)
    solids = {s: scene_solids(s, cart, task) for s in scen}
    x_all, y_all = _in_cart_frame(df, task.stop_distance)
    corners = np.concatenate([part for scene in solids.values() for solid in scene for part in solid.parts])
    x0, x1 = min(x_all.min(), corners[:, 0].min()) - 0.45, max(x_all.max(), corners[:, 0].max()) + 0.15
    y0, y1 = min(y_all.min(), corners[:, 1].min()) - 0.15, max(y_all.max(), corners[:, 1].max()) + 0.15
    ncols = min(2, len(scen))
    nrows = math.ceil(len(scen) / ncols)
    panel_w = (PAGE_WIDTH_IN - 0.6) / ncols
    fig = new_figure(PAGE_WIDTH_IN, nrows * (panel_w * (y1 - y0) / (x1 - x0) + 0.55) + 0.9)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, s in zip(axes, scen, strict=False):
        draw_scene(ax, solids[s])
        for m in methods:
            for _tid, tr in df[(df["scenario"] == s) & (df["method"] == m)].groupby("trial_id", sort=True):
                tr = tr.sort_values("t_s")
                xs, ys = _in_cart_frame(tr, task.stop_distance)
                ax.plot(xs, ys, _line_style(m), color=edge[m], lw=1.0, alpha=0.8, zorder=3)
                end = Pose2D(xs[-1], ys[-1], math.radians(tr["yaw_deg"].iloc[-1]))
                ax.add_patch(Polygon(end.transform_points(np.array(robot.outline)), closed=True, fill=False,
                                     edgecolor=edge[m], lw=0.8, zorder=2))
        ax.plot(-task.stop_distance, 0.0, "*", color="green", ms=11, zorder=4)
        ax.plot(0.0, 0.0, "+", color="k", ms=10, mew=1.5, zorder=4)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(s if s in PAPER_SCENARIOS else f"{s} (target cart only: the clutter differs per trial)",
                     fontsize=10)
        ax.set_xlabel("x in C [m]")
        ax.set_ylabel("y in C [m]")
    for ax in axes[len(scen):]:
        ax.set_visible(False)
    handles = [*_method_keys(methods, edge),
               Patch(facecolor="none", edgecolor="0.3", label="robot at its end pose"),
               _key("stop point S", color="green", marker="*", ls="none", ms=11),
               _key("pin (origin of C)", color="k", marker="+", ls="none", ms=10, mew=1.5),
               *[Patch(facecolor=_scene_colour(k), label=k) for k in ("rail", "wall")]]
    figure_legend(fig, handles, ncols=4)
    fig.suptitle("Robot paths of every trial over the scene, top-down in the cart frame C", fontsize=11)
    return fig


def plot_paths(trajectories: pd.DataFrame | Iterable[dict[str, Any]], out_path: str | os.PathLike[str], *,
               cart: CartSpec | None = None, robot: RobotSpec | None = None, task: TaskSpec | None = None) -> Path:
    return save_figure(paths_figure(trajectories, cart=cart, robot=robot, task=task), out_path)


# ----------------------------------------------------------------------------------------------
# localisation error against the distance to the stop point
# ----------------------------------------------------------------------------------------------

LOCALIZATION_ERRORS = (("abs_x_mm", "|x estimate − truth| [mm]"), ("abs_y_mm", "|y estimate − truth| [mm]"),
                       ("abs_yaw_deg", "|yaw estimate − truth| [deg]"))


def localization_errors(trajectories: pd.DataFrame | Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Per step: ``method``, ``distance_m`` (robot centre to the stop point) and the absolute
    estimate errors ``abs_x_mm``, ``abs_y_mm``, ``abs_yaw_deg`` (yaw wrapped to [-180, 180));
    NaN errors where the localizer gave no estimate."""
    df = validate_trajectories(trajectories, required=(*TRAJECTORY_COLUMNS, *ESTIMATE_COLUMNS))
    dyaw = (df["est_yaw_deg"] - df["yaw_deg"] + 180.0) % 360.0 - 180.0
    return pd.DataFrame({"method": df["method"], "distance_m": np.hypot(df["x_mm"], df["y_mm"]) / 1000.0,
                         "abs_x_mm": (df["est_x_mm"] - df["x_mm"]).abs(),
                         "abs_y_mm": (df["est_y_mm"] - df["y_mm"]).abs(), "abs_yaw_deg": dyaw.abs()})


def binned_quartiles(distance: np.ndarray, values: np.ndarray, bin_m: float = DISTANCE_BIN_M,
                     min_count: int = 3) -> pd.DataFrame:
    """Bin centre, 25th, 50th and 75th percentile of ``values`` in distance bins of ``bin_m``
    (finite values only; bins with fewer than ``min_count`` values left out)."""
    ok = np.isfinite(values) & np.isfinite(distance)
    frame = pd.DataFrame({"bin": np.floor(distance[ok] / bin_m), "v": values[ok]})
    g = frame.groupby("bin")["v"]
    out = pd.DataFrame({"centre": (g.size().index + 0.5) * bin_m, "n": g.size().to_numpy(),
                        "q25": g.quantile(0.25).to_numpy(), "q50": g.median().to_numpy(),
                        "q75": g.quantile(0.75).to_numpy()})
    return out[out["n"] >= min_count].reset_index(drop=True)


def localization_error_figure(trajectories: pd.DataFrame | Iterable[dict[str, Any]]) -> Figure:
    """|estimate - truth| of the robot pose in S against the distance to the stop point, per method:
    median per 5 cm bin (line) and the interquartile range (band), over every step of every trial
    in which the localizer gave an estimate; log scale. The legend gives each method's share of
    steps without an estimate."""
    err = localization_errors(trajectories)
    methods = _methods(err)
    _, edge = _colors(methods)
    fig = new_figure(PAGE_WIDTH_IN, 3.8)
    axes = fig.subplots(1, len(LOCALIZATION_ERRORS), squeeze=False)[0]
    for ax, (col, label) in zip(axes, LOCALIZATION_ERRORS, strict=True):
        for m in methods:
            sub = err[err["method"] == m]
            q = binned_quartiles(sub["distance_m"].to_numpy(), sub[col].to_numpy())
            ax.fill_between(q["centre"], q["q25"], q["q75"], color=edge[m], alpha=0.2, lw=0)
            ax.plot(q["centre"], q["q50"], _line_style(m), color=edge[m], lw=1.6)
        ax.set_yscale("log")
        ax.set_xlim(left=max(ax.get_xlim()[1], DISTANCE_BIN_M), right=0.0)
        ax.set_xlabel("distance to the stop point [m]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    handles: list[Artist] = []
    for m in methods:
        missing = 100.0 * float(err.loc[err["method"] == m, "abs_x_mm"].isna().mean())
        handles.append(_key(f"{_display(m)} ({missing:.0f} %)", color=edge[m], ls=_line_style(m), lw=1.6))
    handles.append(Patch(facecolor="0.6", alpha=0.4, label="interquartile range"))
    figure_legend(fig, handles, ncols=min(len(handles), 4),
                  title="line: median per 5 cm of distance; in brackets: the share of steps without an estimate")
    fig.suptitle("Localisation error of the robot pose in S along the approach (all scenarios and trials)",
                 fontsize=11)
    return fig


def plot_localization_error(trajectories: pd.DataFrame | Iterable[dict[str, Any]],
                            out_path: str | os.PathLike[str]) -> Path:
    return save_figure(localization_error_figure(trajectories), out_path)


# ----------------------------------------------------------------------------------------------
# everything at once
# ----------------------------------------------------------------------------------------------

def write_figures(trials: pd.DataFrame, out_dir: str | os.PathLike[str], *, summary: dict[str, Any] | None = None,
                  trajectories: pd.DataFrame | Iterable[dict[str, Any]] | None = None, cart: CartSpec | None = None,
                  robot: RobotSpec | None = None, task: TaskSpec | None = None) -> list[Path]:
    """Write all figures into ``out_dir`` (normally ``DIR/figures``); returns their paths.

    The trajectory figures are drawn when ``trajectories`` is given: Fig. 10 from the
    (+50 mm, +10 deg) trials if the trials table allows selecting them, else from every
    trajectory; the paths over the scene (with ``cart``, ``robot``, ``task``, defaults if not
    given) and the localisation error from every trajectory (this one needs the ``est_*`` columns).
    """
    out = Path(out_dir)
    if summary is None:
        summary = stats.summarize(trials)
    paths = [plot_success_rates(trials, out / FIGURE_FILES["success"]),
             plot_error_boxplots(trials, out / FIGURE_FILES["boxplots"], summary=summary),
             plot_error_reduction(trials, out / FIGURE_FILES["reduction"], summary=summary)]
    if trajectories is None:
        return paths
    traj = validate_trajectories(trajectories)
    chosen, title = traj, None
    if {"trial_id", "start_y_mm", "start_yaw_deg"} <= set(trials.columns):
        picked = select_trajectories(traj, trials)
        if len(picked):
            chosen = picked
            title = "Trajectories from +50 mm, +10°, one trial per scenario and method (cf. Fig. 10(a, b))"
    paths.append(plot_trajectories(chosen, out / FIGURE_FILES["trajectories"], title=title,
                                   timed_out=timed_out_trials(trials)))
    paths.append(plot_paths(traj, out / FIGURE_FILES["paths"], cart=cart, robot=robot, task=task))
    paths.append(plot_localization_error(traj, out / FIGURE_FILES["localization"]))
    return paths


__all__ = ["DPI", "ESTIMATE_COLUMNS", "FIGURE_FILES", "METHOD_COLORS", "PAGE_WIDTH_IN", "TOLERANCE",
           "TRAJECTORY_COLUMNS", "binned_quartiles", "draw_rates", "draw_scene", "error_boxplots_figure",
           "error_reduction_figure", "figure_legend", "group_offsets", "localization_error_figure",
           "localization_errors", "new_figure", "paths_figure", "plot_error_boxplots", "plot_error_reduction",
           "plot_localization_error", "plot_paths", "plot_success_rates", "plot_trajectories", "save_figure",
           "scene_solids", "select_trajectories", "success_rates_figure", "time_window", "timed_out_trials",
           "trajectories_figure", "validate_trajectories", "write_figures"]
