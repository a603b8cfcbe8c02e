"""What the robustness suite measured: each trial's outcome, a table per family x method, a figure.

Outcome of a trial (one of `OUTCOMES`), from its row of ``trials.csv`` and its cart:

============== ===========================================================================
outcome        the trial ended ...
============== ===========================================================================
success        stopped at S within tolerance without contact (the env's ``is_success``)
collision      with a contact (with anything: the target, a neighbour, a wall, clutter)
wrong_target   stopped without contact, its stop more than ``rail_gap / 2`` from S: S is
               fixed to the pin, so the robot docked toward a pin more than half a rail gap
               from the target's, i.e. outside the target's corridor (under or in front of
               another cart, a pallet, a wall); as `localizers.robustness.outcome` judges a
               single estimate
off_tolerance  stopped without contact within ``rail_gap / 2`` of S but outside tolerance
lost           left the working area (``TaskSpec.area_radius`` around S)
timeout        still moving after ``TaskSpec.max_steps``
============== ===========================================================================

Per family x method (and pooled over families, family ``all``): n, successes, the rate and its
Wilson 95 % interval (`experiments.analysis.stats.wilson_interval`), the count of each outcome, and the
median and 95th percentile of |x_err|, |y_err|, |yaw_err| over the trials that stopped without
contact inside the corridor (success or off_tolerance: a wrong target's or a lost robot's
"error" measures the other cart or the distance, not the accuracy).

`TARGETS`, the suite's acceptance rule: PID + GR and PID + GR + EKF succeed in >= 99 % of the
suite's trials with no collision and no wrong-target stop (`NO_FAILURE_OF`); the learned policy in
>= 95 %.

Every failed trial is listed in ``robustness_failures.csv`` with what it drew, two measures from
its trajectory, ``est_rate`` (the share of steps with an estimate), ``late_est_rate`` (the same over
the last second) and ``late_est_err_mm`` (how far
the last estimate put the robot from where it truly was, in S), and the ``cause`` they point to
(`cause`): a first guess to start the diagnosis from, not its end.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from dock_env.specs import CartSpec, TaskSpec
from experiments.analysis.stats import wilson_interval
from experiments.reporting.figures import PAGE_WIDTH_IN, new_figure, save_figure
from experiments.runner import env_overrides
from experiments.runner.files import write_atomic, write_json
from experiments.runner.outputs import TRIALS_DIR
from experiments.runner.spec import TrialSpec

OUTCOMES = ("success", "collision", "wrong_target", "off_tolerance", "lost", "timeout")
ERRORS = ("x_err_mm", "y_err_mm", "yaw_err_deg")
TARGETS = {"gr/pid": 0.99, "gr/pid+ekf": 0.99, "gr/ppo": 0.95}  # success over the suite (module docstring)
NO_FAILURE_OF = {"gr/pid": ("collision", "wrong_target"), "gr/pid+ekf": ("collision", "wrong_target")}
SUMMARY_JSON, TABLE_MD, FAILURES_CSV = "robustness.json", "robustness.md", "robustness_failures.csv"
FIGURE = "robustness_success.png"


def rail_gap(spec: TrialSpec) -> float:
    """The rail gap of the trial's cart (its env overrides, else the default cart's)."""
    return float(env_overrides.decode(spec.env_overrides).get("cart", {}).get("rail_gap", CartSpec().rail_gap))


def outcomes(trials: pd.DataFrame, specs: Sequence[TrialSpec]) -> pd.Series:
    """Each trial's outcome (module table), indexed like ``trials``."""
    gaps = trials["trial_id"].map({s.trial_id: rail_gap(s) for s in specs}).to_numpy(dtype=float)
    distance = np.hypot(trials["x_err_mm"], trials["y_err_mm"]).to_numpy() / 1000.0
    success, collided = trials["success"].astype(bool).to_numpy(), trials["collided"].astype(bool).to_numpy()
    stopped = np.isfinite(trials["time_to_stop_s"].to_numpy(dtype=float))
    choice = np.select(
        [success, collided, ~stopped, distance > TaskSpec().area_radius, distance > gaps / 2],
        ["success", "collision", "timeout", "lost", "wrong_target"], default="off_tolerance")
    return pd.Series(choice, index=trials.index, name="outcome")


def _with_outcomes(trials: pd.DataFrame, specs: Sequence[TrialSpec]) -> pd.DataFrame:
    df = trials.copy()
    df["method"] = df["localizer"] + "/" + df["controller"]
    df["family"] = df["variant"]
    df["outcome"] = outcomes(df, specs)
    return df


def _cell(g: pd.DataFrame) -> dict:
    n, k = len(g), int((g["outcome"] == "success").sum())
    low, high = wilson_interval(k, n)
    counts = g["outcome"].value_counts()
    entry = {"n": n, "successes": k, "rate": k / n, "wilson_low": low, "wilson_high": high,
             **{o: int(counts.get(o, 0)) for o in OUTCOMES if o != "success"}}
    accurate = g[g["outcome"].isin(("success", "off_tolerance"))]
    for column in ERRORS:
        values = accurate[column].abs().to_numpy(dtype=float)
        entry[f"{column}_median"] = float(np.median(values)) if len(values) else float("nan")
        entry[f"{column}_p95"] = float(np.percentile(values, 95)) if len(values) else float("nan")
    return entry


def summarize(trials: pd.DataFrame, specs: Sequence[TrialSpec]) -> dict:
    """``{"families", "methods", "cells": {method: {family | "all": cell}}, "targets": ...}``."""
    df = _with_outcomes(trials, specs)
    families = list(dict.fromkeys(s.variant for s in specs))
    methods = list(dict.fromkeys(f"{s.localizer}/{s.controller}" for s in specs))
    cells = {m: {**{f: _cell(g) for f, g in df[df["method"] == m].groupby("family", sort=False)},
                 "all": _cell(df[df["method"] == m])} for m in methods if (df["method"] == m).any()}
    targets = {}
    for method, rate in TARGETS.items():
        if method in cells:
            pooled = cells[method]["all"]
            forbidden = {o: pooled[o] for o in NO_FAILURE_OF.get(method, ())}
            targets[method] = {"rate_target": rate, "rate": pooled["rate"], "forbidden": forbidden,
                               "met": pooled["rate"] >= rate and not any(forbidden.values())}
    return {"families": families, "methods": methods, "cells": cells, "targets": targets,
            "prior": bool(specs[0].prior) if specs else None}


LATE_STEPS = 10  # the last second at 10 Hz: the estimates the robot stopped on


def _late_estimates(trajectory: dict) -> tuple[float, float]:
    """(share of the last `LATE_STEPS` steps with an estimate, the largest |estimate - truth| of the
    robot in S among them, mm; NaN: none): what the controller last acted on."""
    est = np.c_[trajectory["est_x_mm"], trajectory["est_y_mm"]].astype(float)[-LATE_STEPS:]
    truth = np.c_[trajectory["x_mm"], trajectory["y_mm"]].astype(float)[-LATE_STEPS:]
    valid = np.isfinite(est[:, 0])
    error = float(np.max(np.hypot(*(est[valid] - truth[valid]).T))) if valid.any() else float("nan")
    return float(valid.mean()), error


START_CONTACT_STEPS = 2  # a collision within this many steps: the robot started in or against a solid


def cause(outcome: str, steps: int, late_est_rate: float, late_est_err_mm: float, gap: float) -> str:
    """The likely cause of a failure: ``infeasible_start`` (a contact within `START_CONTACT_STEPS`),
    ``localizer_missed`` (estimates in under half of the last `LATE_STEPS` steps: the controller
    stopped or drove blind), ``localizer_wrong_target`` (a late estimate more than ``gap / 2`` off),
    ``localizer_error`` (off by more than the 35 mm tolerance), else ``controller``
    (it believed the right pose and still failed)."""
    if outcome == "collision" and steps <= START_CONTACT_STEPS:
        return "infeasible_start"
    if late_est_rate < 0.5 or not np.isfinite(late_est_err_mm):
        return "localizer_missed"
    if late_est_err_mm > 1000 * gap / 2:
        return "localizer_wrong_target"
    return "localizer_error" if late_est_err_mm > 1000 * TaskSpec().tol_y else "controller"


def failures(trials: pd.DataFrame, specs: Sequence[TrialSpec], out: str | Path) -> pd.DataFrame:
    """One row per failed trial: what it drew, its outcome and the hints of the module docstring."""
    df = _with_outcomes(trials, specs)
    failed = df[df["outcome"] != "success"].copy()
    by_id = {s.trial_id: s for s in specs}
    failed["env_overrides"] = failed["trial_id"].map(lambda t: by_id[t].env_overrides)
    late = [_late_estimates(json.loads((Path(out) / TRIALS_DIR / f"{t}.json").read_text())["trajectory"])
            for t in failed["trial_id"]]
    failed["late_est_rate"] = [rate for rate, _ in late]
    failed["late_est_err_mm"] = [error for _, error in late]
    failed["cause"] = [cause(o, s, r, e, rail_gap(by_id[t])) for o, s, r, e, t in
                       zip(failed["outcome"], failed["steps"], failed["late_est_rate"], failed["late_est_err_mm"],
                           failed["trial_id"], strict=True)]
    columns = ["trial_id", "family", "method", "outcome", "scenario", "start_distance_m", "start_y_mm",
               "start_yaw_deg", "seed", "profile", "env_overrides", "final_phase", "steps", "x_err_mm", "y_err_mm",
               "yaw_err_deg", "est_rate", "late_est_rate", "late_est_err_mm", "cause"]
    return failed[columns].reset_index(drop=True)


def _pct(c: dict) -> str:
    interval = f"{100 * c['wilson_low']:.0f}-{100 * c['wilson_high']:.0f}"
    return f"{100 * c['rate']:.0f} % ({c['successes']}/{c['n']}; {interval})"


def table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per family and ``all``; per method its success with the Wilson
    interval and its collisions / wrong-target stops."""
    methods = summary["methods"]
    head = ["family", *(f"{m} success (Wilson 95 %)" for m in methods), *(f"{m} coll./wrong" for m in methods)]
    rows = []
    for family in [*summary["families"], "all"]:
        cells = [summary["cells"][m].get(family) for m in methods]
        rows.append([family, *(_pct(c) if c else "-" for c in cells),
                     *(f"{c['collision']}/{c['wrong_target']}" if c else "-" for c in cells)])
    return head, rows


def error_table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): per method and family the median / p95 |stop errors|."""
    head = ["method", "family", "|x| median / p95 [mm]", "|y| median / p95 [mm]", "|yaw| median / p95 [deg]",
            "off tol. / lost / timeout"]
    rows = []
    for method in summary["methods"]:
        for family in [*summary["families"], "all"]:
            c = summary["cells"][method].get(family)
            if c:
                rows.append([method, family, *(f"{c[f'{e}_median']:.3g} / {c[f'{e}_p95']:.3g}" for e in ERRORS),
                             f"{c['off_tolerance']}/{c['lost']}/{c['timeout']}"])
    return head, rows


def markdown(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"


def targets_text(summary: dict) -> list[str]:
    """One line per target of `TARGETS`: met or not, with the pooled numbers."""
    lines = []
    for method, t in summary["targets"].items():
        forbidden = ", ".join(f"{v} {k.replace('_', '-')}" for k, v in t["forbidden"].items())
        lines.append(f"{method}: {100 * t['rate']:.1f} % (target >= {100 * t['rate_target']:.0f} %"
                     f"{', no collision or wrong-target stop' if t['forbidden'] else ''})"
                     f"{'; ' + forbidden if forbidden else ''}: {'met' if t['met'] else 'NOT met'}")
    return lines


METHOD_STYLE = {"gr/pid": ("#1f77b4", "o"), "gr/pid+ekf": ("#2ca02c", "s"), "gr/graceful": ("#9467bd", "^"),
                "gr/ppo": ("#ff7f0e", "D"),
                "cl/pid": ("#c2185b", "v")}


def success_figure(summary: dict):
    """Success per family (rows) and method (markers, dodged), Wilson 95 % bars, the pooled row on top."""
    families = ["all", *summary["families"]]
    methods = summary["methods"]
    fig = new_figure(PAGE_WIDTH_IN, 0.36 * len(families) + 1.3)
    ax = fig.subplots()
    dodge = (np.arange(len(methods)) - (len(methods) - 1) / 2) * 0.8 / max(1, len(methods))
    for m, method in enumerate(methods):
        colour, marker = METHOD_STYLE.get(method, (f"C{m + 4}", "o"))
        cells = [summary["cells"][method].get(f) for f in families]
        y = np.array([i for i, c in enumerate(cells) if c]) + dodge[m]
        rate = np.array([100 * c["rate"] for c in cells if c])
        low = np.array([100 * c["wilson_low"] for c in cells if c])
        high = np.array([100 * c["wilson_high"] for c in cells if c])
        ax.errorbar(rate, y, xerr=[np.maximum(rate - low, 0), np.maximum(high - rate, 0)], fmt=marker,
                    color=colour, ms=5, capsize=2, lw=1.2, label=method)
    for threshold, style, align in ((99, "--", "left"), (95, ":", "right")):
        ax.axvline(threshold, color="0.4", ls=style, lw=1)
        ax.text(threshold, -0.75, f" {threshold} % ", ha=align, va="center", fontsize=7, color="0.3")
    n = summary["cells"][methods[0]]["all"]["n"] // max(1, len(summary["families"]))
    ax.set_yticks(range(len(families)), [f"all ({len(summary['families'])} families)", *families[1:]], fontsize=8)
    ax.axhline(0.5, color="0.7", lw=0.8)
    ax.set_ylim(len(families) - 0.5, -1.0)
    ax.set_xlim(-2, 102)
    ax.set_xlabel(f"success [%], Wilson 95 % interval ({n} trials per family and method)", fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    fig.legend(loc="outside lower center", ncols=len(methods), frameon=False, fontsize=9)
    return fig


def write_summary(trials: pd.DataFrame, specs: Sequence[TrialSpec], out: str | Path,
                  timing: dict | None = None) -> dict:
    """robustness.json, robustness.md, robustness_failures.csv and figures/robustness_success.png;
    returns the summary (with ``timing``)."""
    out = Path(out)
    summary = {**summarize(trials, specs), **(timing or {})}
    write_json(out / SUMMARY_JSON, summary)
    text = ["# Robustness suite", "", *targets_text(summary), "", markdown(*table(summary)), "## Stop errors", "",
            markdown(*error_table(summary))]
    write_atomic(out / TABLE_MD, "\n".join(text))
    write_atomic(out / FAILURES_CSV, failures(trials, specs, out).to_csv(index=False, float_format="%.6g"))
    save_figure(success_figure(summary), out / "figures" / FIGURE)
    return summary
