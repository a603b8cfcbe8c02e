"""Figures of the docking study, after the paper's Fig. 10 and Fig. 11 (matplotlib, headless).

Every function takes data and an output path, draws on a bare ``matplotlib.figure.Figure`` (Agg
canvas, no pyplot state, no display needed), writes the PNG atomically (temporary file beside the
target, then ``os.replace``) and returns the path.

Inputs
------
``trials``: the trials table (see :mod:`experiments.stats`; columns ``scenario, localizer, success,
x_err_mm, y_err_mm, yaw_err_deg`` at least). ``summary``: the dict of :func:`experiments.stats.summarize`
(optional; computed when needed and not given).

``trajectories`` (``DIR/trajectories.csv``): a DataFrame or a list of dicts, one row per recorded
step of a trial, columns

=============  =====================================================================
``trial_id``   identifies the trial (the same value as in the trials table's ``trial_id``)
``scenario``   SC, SW, DC, TW, ...
``localizer``  gr, cl, ... (an optional ``controller`` column labels methods as in stats)
``t_s``        time since the start of the trial, s
``x_mm``       true robot x in the stop frame S, mm (negative while approaching; 0 at the stop point)
``y_mm``       true robot y in S, mm
``yaw_deg``    true robot yaw in S, degrees
=============  =====================================================================
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from experiments import paper_reference as paper
from experiments import stats
from experiments.io import write_atomic

TRAJECTORY_COLUMNS: tuple[str, ...] = ("trial_id", "scenario", "localizer", "t_s", "x_mm", "y_mm", "yaw_deg")
#: Paper's colours: pink for CL, light blue for GR; other methods get tab10 colours.
METHOD_COLORS = {"cl": "#f4a3b8", "gr": "#8ec5e8"}
METHOD_EDGE = {"cl": "#c2185b", "gr": "#1f77b4"}
_FALLBACK = ("#ffbb78", "#98df8a", "#c5b0d5", "#c49c94", "#dbdb8d", "#9edae5", "#ff9896")
_FALLBACK_EDGE = ("#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#bcbd22", "#17becf", "#d62728")
TOLERANCE = {"y_err_mm": paper.TOLERANCE["position_mm"], "x_err_mm": paper.TOLERANCE["position_mm"],
             "yaw_err_deg": paper.TOLERANCE["yaw_deg"]}
FIGURE_FILES = {"success": "success_rates.png", "boxplots": "error_boxplots.png",
                "reduction": "error_reduction.png", "trajectories": "trajectories.png"}


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def save_figure(fig: Figure, out_path: str | os.PathLike[str], dpi: int = 120) -> Path:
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
    return m.upper() if paper.paper_name(m) else m


def _plot_order(methods: Sequence[str]) -> list[str]:
    """The paper draws CL left of GR: put cl first, gr second, then the rest."""
    low = [m.lower() for m in methods]
    first = [methods[low.index(n)] for n in ("cl", "gr") if n in low]
    return first + [m for m in methods if m not in first]


def _frame(trials: pd.DataFrame) -> pd.DataFrame:
    df = stats.validate_trials(trials)
    df["method"] = stats.method_labels(df)
    return df


def _scenarios(df: pd.DataFrame) -> list[str]:
    return stats.ordered_scenarios(df["scenario"])


def _methods(df: pd.DataFrame) -> list[str]:
    return _plot_order(stats.ordered_methods(df["method"]))


# ----------------------------------------------------------------------------------------------
# Fig. 10(c): success rates
# ----------------------------------------------------------------------------------------------

def plot_success_rates(trials: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """Bars of the success rate per scenario and method; the paper's rates as black markers."""
    df = _frame(trials)
    counts = stats.success_counts(df)
    scen, methods = _scenarios(df), _methods(df)
    face, edge = _colors(methods)
    fig = new_figure(max(5.0, 1.4 * len(scen) + 2), 3.6)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(scen))
    marked = False
    for j, m in enumerate(methods):
        xs = x - 0.4 + width * (j + 0.5)
        vals = [100.0 * counts[m][s]["success"] / counts[m][s]["n"] if s in counts[m] else np.nan for s in scen]
        ax.bar(xs, np.nan_to_num(vals), width=width * 0.95, color=face[m], edgecolor=edge[m], label=_display(m))
        for xi, s, v in zip(xs, scen, vals, strict=True):
            if s in counts[m]:
                c = counts[m][s]
                ax.text(xi, v + 1.5, f"{c['success']}/{c['n']}", ha="center", va="bottom", fontsize=7)
            pname = paper.paper_name(m)
            if pname and s in paper.SUCCESS_RATE[pname]:
                ax.plot([xi - width * 0.45, xi + width * 0.45], [100 * paper.SUCCESS_RATE[pname][s]] * 2, color="k",
                        lw=2.2, label=None if marked else "paper")
                marked = True
    ax.set_xticks(x, scen)
    ax.set_ylim(0, 128)
    ax.set_yticks(np.arange(0, 101, 20))
    ax.set_ylabel("success rate [%]")
    ax.set_title("Docking success rate (cf. paper Fig. 10(c))")
    ax.legend(loc="upper right", fontsize=8, ncols=len(methods) + 1)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 11(a-c): box plots with significance stars
# ----------------------------------------------------------------------------------------------

def _bracket(ax: Axes, x0: float, x1: float, y: float, h: float, text: str, color: str) -> None:
    ax.plot([x0, x0, x1, x1], [y, y + h, y + h, y], color=color, lw=1.0)
    ax.text((x0 + x1) / 2, y + h, text, ha="center", va="bottom", color=color, fontsize=8, fontweight="bold")


def _draw_boxes(ax: Axes, df: pd.DataFrame, error: str, simple: dict[str, Any] | None) -> None:
    scen, methods = _scenarios(df), _methods(df)
    face, edge = _colors(methods)
    width = 0.8 / max(1, len(methods))
    pos: dict[tuple[str, str], float] = {}
    top = -np.inf
    bottom = np.inf
    for j, m in enumerate(methods):
        data, xs = [], []
        for i, s in enumerate(scen):
            v = df.loc[(df["method"] == m) & (df["scenario"] == s), error].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            xi = i - 0.4 + width * (j + 0.5)
            pos[(m, s)] = xi
            data.append(v)
            xs.append(xi)
            top, bottom = max(top, float(v.max())), min(bottom, float(v.min()))
        if not data:
            continue
        ax.boxplot(data, positions=xs, widths=width * 0.8, patch_artist=True, showmeans=True, manage_ticks=False,
                   boxprops={"facecolor": face[m], "edgecolor": edge[m]}, medianprops={"color": edge[m], "lw": 1.5},
                   whiskerprops={"color": edge[m]}, capprops={"color": edge[m]},
                   meanprops={"marker": r"$\spadesuit$", "markerfacecolor": "red", "markeredgecolor": "red",
                              "markersize": 7},
                   flierprops={"marker": "o", "markerfacecolor": "0.6", "markeredgecolor": "0.6", "markersize": 3})
        ax.plot([], [], "s", color=face[m], markeredgecolor=edge[m], label=_display(m))
    tol = TOLERANCE.get(error)
    if tol is not None:
        ax.axhline(tol, color="red", ls="--", lw=1)
        ax.axhline(-tol, color="red", ls="--", lw=1)
        top, bottom = max(top, tol), min(bottom, -tol)
    ax.axhline(0.0, color="green", ls="--", lw=1)
    if not np.isfinite(top):
        top, bottom = 1.0, -1.0
    span = max(top - bottom, 1e-9)
    h, step = 0.02 * span, 0.07 * span
    level = top + 0.03 * span
    if simple is not None:
        # yellow: method pairs within a scenario; method colour: scenario pairs within a method
        for s, ent in simple.get("method_within_scenario", {}).items():
            for pr in ent.get("pairwise", []):
                if (pr["a"], s) in pos and (pr["b"], s) in pos and pr.get("p_adj") is not None and pr["p_adj"] < 0.05:
                    _bracket(ax, pos[(pr["a"], s)], pos[(pr["b"], s)], level, h, pr["stars"], "#d4a300")
                    level += step
        for m, ent in simple.get("scenario_within_method", {}).items():
            for pr in ent.get("pairwise", []):
                if (m, pr["a"]) in pos and (m, pr["b"]) in pos and pr.get("p_adj") is not None and pr["p_adj"] < 0.05:
                    _bracket(ax, pos[(m, pr["a"])], pos[(m, pr["b"])], level, h, pr["stars"],
                             edge.get(m, "k"))
                    level += step
    ax.set_ylim(bottom - 0.05 * span, level + 0.05 * span)
    ax.set_xticks(np.arange(len(scen)), scen)
    ax.set_ylabel(paper.ERROR_LABELS.get(error, error))
    ax.grid(axis="y", alpha=0.3)


def plot_error_boxplots(trials: pd.DataFrame, out_path: str | os.PathLike[str], *,
                        summary: dict[str, Any] | None = None,
                        errors: Sequence[str] = stats.ERROR_COLUMNS) -> Path:
    """Box plots of each error per scenario and method (cf. Fig. 11(a-c)).

    Boxes: IQR, line: median, red spade: mean, grey dots: outliers; red dashed: the +-35 mm / +-4 deg
    tolerance; green dashed: zero error. Stars from the Holm-adjusted pairwise tests of ``summary``
    (computed if not given): yellow between methods within a scenario, in the method's colour
    between scenarios within that method.
    """
    df = _frame(trials)
    fig = new_figure(4.6 * len(errors), 4.2)
    axes = fig.subplots(1, len(errors), squeeze=False)[0]
    for k, (ax, err) in enumerate(zip(axes, errors, strict=True)):
        if summary is not None and err in summary.get("simple_effects", {}):
            simple = summary["simple_effects"][err]
        else:
            simple = stats.simple_main_effects(df, err)
        _draw_boxes(ax, df, err, simple)
        ax.set_title(f"({'abcdefgh'[k]}) {paper.ERROR_LABELS.get(err, err).split(' ')[0]}")
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Docking errors in the stop frame (cf. paper Fig. 11); stars: Holm-adjusted pairwise p")
    return save_figure(fig, out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 11(d): error reduction
# ----------------------------------------------------------------------------------------------

def plot_error_reduction(trials: pd.DataFrame, out_path: str | os.PathLike[str], *,
                         summary: dict[str, Any] | None = None, method: str = "gr", baseline: str = "cl") -> Path:
    """Error reduction of ``method`` vs ``baseline`` (cf. Fig. 11(d)).

    Groups: y_err, x_err, yaw_err, overall; bars: each scenario and the mean over scenarios
    (hatched), with the paper's published mean as a black marker.
    """
    if summary is not None and "error_reduction" in summary:
        red = summary["error_reduction"]
    else:
        red = stats.error_reduction(trials, method=method, baseline=baseline)
    groups = [*stats.ERROR_COLUMNS, "overall"]
    scen: list[str] = []
    for err in stats.ERROR_COLUMNS:
        for s in red.get(err, {}).get("per_scenario", {}):
            if s not in scen:
                scen.append(s)
    bars = [*scen, "mean"]
    fig = new_figure(8.0, 3.8)
    ax = fig.add_subplot()
    width = 0.8 / len(bars)
    x = np.arange(len(groups))
    cmap = ("#4c72b0", "#55a868", "#c44e52", "#8172b2", "#ccb974", "#64b5cd", "#8c8c8c")
    marked = False
    for j, b in enumerate(bars):
        vals = []
        for g in groups:
            if g == "overall":
                if b == "mean":
                    v = red.get("overall", {}).get("mean_over_scenarios")
                else:
                    per = [red.get(e, {}).get("per_scenario", {}).get(b, {}).get("reduction")
                           for e in stats.ERROR_COLUMNS]
                    v = float(np.mean(per)) if all(p is not None for p in per) else None
            elif b == "mean":
                v = red.get(g, {}).get("mean_over_scenarios")
            else:
                v = red.get(g, {}).get("per_scenario", {}).get(b, {}).get("reduction")
            vals.append(np.nan if v is None else 100.0 * v)
        xs = x - 0.4 + width * (j + 0.5)
        ax.bar(xs, np.nan_to_num(vals), width=width * 0.95, color=cmap[j % len(cmap)] if b != "mean" else "0.35",
               hatch="//" if b == "mean" else None, edgecolor="k", lw=0.5, label=b)
        for xi, v in zip(xs, vals, strict=True):
            if np.isnan(v):
                ax.text(xi, 1, "n/a", ha="center", va="bottom", fontsize=6, rotation=90)
        if b == "mean":
            for xi, g in zip(xs, groups, strict=True):
                ax.plot([xi - width * 0.6, xi + width * 0.6], [100 * paper.ERROR_REDUCTION[g]] * 2, color="k", lw=2.5,
                        label=None if marked else "paper (mean)")
                marked = True
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, [paper.ERROR_LABELS.get(g, g).split(" ")[0] for g in groups])
    ax.set_ylabel("error reduction [%]")
    m_lab, b_lab = red.get("method", method), red.get("baseline", baseline)
    ax.set_title(f"Error reduction {_display(m_lab)} vs {_display(b_lab)}: 1 - mean|e_{_display(m_lab)}| / "
                 f"mean|e_{_display(b_lab)}| (cf. Fig. 11(d))", fontsize=9)
    ax.legend(fontsize=7, ncols=len(bars) + 1, loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    if red.get("reason"):
        ax.text(0.5, 0.5, red["reason"], transform=ax.transAxes, ha="center", va="center", color="red")
    return save_figure(fig, out_path)


# ----------------------------------------------------------------------------------------------
# Fig. 10(a, b): trajectories
# ----------------------------------------------------------------------------------------------

def validate_trajectories(trajectories: pd.DataFrame | Iterable[dict[str, Any]]) -> pd.DataFrame:
    """The trajectories as a DataFrame with :data:`TRAJECTORY_COLUMNS`; ValueError naming missing ones."""
    df = trajectories.copy() if isinstance(trajectories, pd.DataFrame) else pd.DataFrame(list(trajectories))
    missing = [c for c in TRAJECTORY_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"trajectories are missing required column(s): {', '.join(missing)}")
    for c in ("trial_id", "scenario", "localizer"):
        df[c] = df[c].astype(str)
    for c in ("t_s", "x_mm", "y_mm", "yaw_deg"):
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


def plot_trajectories(trajectories: pd.DataFrame | Iterable[dict[str, Any]], out_path: str | os.PathLike[str], *,
                      trial_ids: Sequence[Any] | None = None, title: str | None = None) -> Path:
    """Position (y over x in S) and yaw-over-time trajectories per scenario (cf. Fig. 10(a, b)).

    One column per scenario; top row the path in the stop frame (x_mm horizontal, y_mm vertical,
    the stop point at the origin), bottom row yaw_deg against t_s. GR solid, CL dashed (others
    dotted), an x at the stop pose. Red dashed: the +-35 mm and +-4 deg tolerance; green: the goal.
    ``trial_ids`` restricts the plot to those trials; by default every trial in ``trajectories`` is
    drawn.
    """
    df = validate_trajectories(trajectories)
    if trial_ids is not None:
        df = df[df["trial_id"].isin([str(t) for t in trial_ids])]
    scen = stats.ordered_scenarios(df["scenario"]) or ["-"]
    methods = _plot_order(stats.ordered_methods(df["method"]))
    _, edge = _colors(methods)
    styles = {"gr": "-", "cl": "--"}
    fig = new_figure(3.2 * len(scen) + 0.5, 6.0)
    axes = fig.subplots(2, len(scen), squeeze=False)
    labelled: set[str] = set()
    for i, s in enumerate(scen):
        ax_p, ax_y = axes[0][i], axes[1][i]
        for m in methods:
            sub = df[(df["scenario"] == s) & (df["method"] == m)]
            for _tid, tr in sub.groupby("trial_id", sort=True):
                tr = tr.sort_values("t_s")
                ls = styles.get(m.lower(), ":")
                lab = None if m in labelled else _display(m)
                labelled.add(m)
                ax_p.plot(tr["x_mm"], tr["y_mm"], ls, color=edge[m], lw=1.3, label=lab)
                if len(tr):  # the stop pose; also shows a robot that never moved
                    ax_p.plot(tr["x_mm"].iloc[-1], tr["y_mm"].iloc[-1], "x", color=edge[m], ms=6)
                ax_y.plot(tr["t_s"], tr["yaw_deg"], ls, color=edge[m], lw=1.3)
        tol_p, tol_y = paper.TOLERANCE["position_mm"], paper.TOLERANCE["yaw_deg"]
        for ax, tol in ((ax_p, tol_p), (ax_y, tol_y)):
            ax.axhline(tol, color="red", ls="--", lw=0.8)
            ax.axhline(-tol, color="red", ls="--", lw=0.8)
            ax.axhline(0, color="green", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
        ax_p.plot([0], [0], marker="*", color="green", ms=9)
        ax_p.set_title(s)
        ax_p.set_xlabel("x in S [mm]")
        ax_p.xaxis.set_major_locator(MaxNLocator(4))
        ax_y.set_xlabel("t [s]")
        if i == 0:
            ax_p.set_ylabel("y in S [mm]")
            ax_y.set_ylabel("yaw in S [deg]")
    if labelled:
        axes[0][0].legend(fontsize=8)
    fig.suptitle(title or "Robot trajectories in the stop frame (cf. paper Fig. 10(a, b))")
    return save_figure(fig, out_path)


# ----------------------------------------------------------------------------------------------
# everything at once
# ----------------------------------------------------------------------------------------------

def write_figures(trials: pd.DataFrame, out_dir: str | os.PathLike[str], *, summary: dict[str, Any] | None = None,
                  trajectories: pd.DataFrame | Iterable[dict[str, Any]] | None = None) -> list[Path]:
    """Write all figures into ``out_dir`` (normally ``DIR/figures``); returns their paths.

    The trajectory figure is drawn when ``trajectories`` is given: the (+50 mm, +10 deg) trials as
    in Fig. 10 if the trials table allows selecting them, else every trajectory.
    """
    out = Path(out_dir)
    if summary is None:
        summary = stats.summarize(trials)
    paths = [plot_success_rates(trials, out / FIGURE_FILES["success"]),
             plot_error_boxplots(trials, out / FIGURE_FILES["boxplots"], summary=summary),
             plot_error_reduction(trials, out / FIGURE_FILES["reduction"], summary=summary)]
    if trajectories is not None:
        traj = validate_trajectories(trajectories)
        title = None
        try:
            chosen = select_trajectories(traj, trials)
            if len(chosen):
                traj = chosen
                title = "Trajectories from +50 mm, +10 deg, one trial per scenario and method (cf. Fig. 10(a, b))"
        except ValueError:
            pass
        paths.append(plot_trajectories(traj, out / FIGURE_FILES["trajectories"], title=title))
    return paths


__all__ = ["FIGURE_FILES", "METHOD_COLORS", "TOLERANCE", "TRAJECTORY_COLUMNS", "plot_error_boxplots",
           "plot_error_reduction", "plot_success_rates", "plot_trajectories", "save_figure", "select_trajectories",
           "validate_trajectories", "write_figures"]
