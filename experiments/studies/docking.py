"""``cartdock docking``: what a docking server's retries buy and cost (`controllers.docking`).

Every trial runs through the docking behaviour (detect, approach, verify, back out and retry)
once with retries off (``max_retries`` 0: one approach, verified) and once on (Nav2's 3), on the
same seed, so the two are paired. Three trial sets, each a study of its own elsewhere:

- ``paper``: the paper's protocol (Chinchilla et al., RA-L 2025, sec. V-A): SC, SW, DC, TW x 3 start
  poses x ``--reps`` (36 trials per method at 3);
- ``realism``: the same trials under the realism profile ``paper`` (`dock_env.realism`: rotating
  10 Hz scans, mixed pixels, incidence, mount errors, 5 Hz control, GR's 155 ms latency), without
  the learned policies: the shipped ones are trained at 10 Hz control and refuse the 5 Hz loop;
- ``robustness``: the robustness suite (`experiments.studies.robustness.families`), ``--n`` draws per
  family (17 families).

Every set runs with the navigation prior (`TrialSpec.prior`, the localization stage's) unless
``--no-prior``. Methods are ``LOCALIZER/CONTROLLER[+FILTER]`` labels: PID, PID+EKF, the graceful law
and the shipped PPO policy, with GR and with CL.

A trial succeeds when the behaviour verified the dock and the true stop lies within the paper's
tolerance (35 mm, 35 mm, 4 deg) without a collision. Per set x method x retry setting
(``docking.json``): success with its Wilson 95 % interval (`experiments.analysis.stats.wilson_interval`),
the first approach's success (what a single-approach study scores), attempts per success, the
successes a retry made, the time cost of a retry (median over the trials that retried of their mean
time from one attempt's end to the next one's: back out, detect, approach again; sim s), the median
time to dock, and the failures by reason (`controllers.docking.REASONS`): what retries cannot fix.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import comma_names, positive_int, unique

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock docking --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec

SETS = ("paper", "realism", "robustness")
METHODS = ("gr/pid", "gr/pid+ekf", "gr/graceful", "gr/ppo", "cl/pid", "cl/pid+ekf", "cl/graceful", "cl/ppo")
RETRIES = (0, 3)  # max_retries: off, Nav2's default
DEFAULT_N = 2  # robustness draws per family by default (34 trials per method); the suite's own default is 16
# (trials, minutes on 2 jobs here) for --help: the default run measured (861 s), the full one at its rate
COST = {"default": (1552, 15), "full": (5360, 50)}
SUMMARY_JSON, TABLE_MD, FIGURE = "docking.json", "docking.md", "docking_success.png"


def docking_trials(sets: Sequence[str], methods: Sequence[str], retries: Sequence[int], reps: int = 3,
                   n: int = DEFAULT_N, families: Sequence[str] | None = None, base_seed: int = 0, prior: bool = True,
                   starts: int | None = None) -> list[TrialSpec]:
    """The trials of ``sets`` x ``methods`` x ``retries`` (module docstring); ``starts`` limits the
    paper's start poses (``--quick``). ValueError naming a bad set, method or retry count."""
    from dataclasses import replace

    import controllers
    from controllers.policy_io import ALGOS
    from experiments.runner.conditions import build_trials
    from experiments.runner.spec import check_choices
    from experiments.studies.robustness.families import FAMILIES, suite_trials
    from experiments.studies.sweep.grid import split_method

    check_choices("trial set", sets, SETS)
    if not list(methods):
        raise ValueError(f"no method given; e.g. {', '.join(METHODS)} (LOCALIZER/CONTROLLER[+FILTER])")
    if not list(retries) or any(isinstance(r, bool) or not isinstance(r, int) or r < 0 for r in retries):
        raise ValueError(f"retries must be ints >= 0 (max_retries; 0 is off), got {list(retries)!r}")
    base: list[TrialSpec] = []
    for name in sets:
        if name == "robustness":
            base += suite_trials(list(families or FAMILIES), methods, n, base_seed, prior)
            continue
        profile = "paper" if name == "realism" else "ideal"
        for loc, ctrl in (split_method(m) for m in methods):
            if name == "realism" and controllers.parse_label(ctrl)[0] in ALGOS:
                continue  # trained at 10 Hz control: refuses the profile's 5 Hz loop (module docstring)
            base += [replace(s, prior=prior) for s in build_trials([loc], [ctrl], reps=reps, base_seed=base_seed,
                                                                   profile=profile, starts=starts)]
    return [replace(s, docking=f"max_retries={r}") for r in retries for s in base]


def trial_set(trials: pd.DataFrame) -> pd.Series:
    """Each trial's set: ``robustness`` (its condition), ``realism`` (profile ``paper``) or ``paper``."""
    import numpy as np
    import pandas as pd

    choice = np.where(trials["condition"] == "robustness", "robustness",
                      np.where(trials["profile"] == "paper", "realism", "paper"))
    return pd.Series(choice, index=trials.index, name="set")


def max_retries(trials: pd.DataFrame) -> pd.Series:
    """Each trial's ``max_retries``, read from its ``docking`` parameters."""
    from controllers.docking import make_params

    return trials["docking"].map(lambda text: make_params(str(text)).max_retries).rename("max_retries")


def _cell(g: pd.DataFrame) -> dict:
    import numpy as np

    from experiments.analysis.stats import wilson_interval

    success = g["success"].astype(bool)
    n, k = len(g), int(success.sum())
    low, high = wilson_interval(k, n)
    attempts = g["attempts"].to_numpy(dtype=float)
    retried = g[attempts >= 2]
    costs = retried["retry_cost_s"].to_numpy(dtype=float)
    reasons = g.loc[~success, "failure_reason"].fillna("").astype(str).value_counts()
    return {"n": n, "successes": k, "rate": k / n, "wilson_low": low, "wilson_high": high,
            "first_successes": int(g["first_success"].astype(bool).sum()),
            "attempts_per_success": float(attempts[success].mean()) if k else float("nan"),
            "retried": len(retried), "docked_by_retry": int((success & (attempts >= 2)).sum()),
            "retry_cost_s_median": float(np.median(costs)) if len(costs) else float("nan"),
            "dock_time_s_median": float(np.median(g.loc[success, "dock_time_s"])) if k else float("nan"),
            "failures": {str(reason): int(count) for reason, count in reasons.items()}}


def summarize(trials: pd.DataFrame) -> dict:
    """``{"sets", "methods", "retries", "cells": {set: {method: {str(max_retries): cell}}}, "targets"}``."""
    df = trials.assign(set=trial_set(trials), max_retries=max_retries(trials),
                       method=trials["localizer"] + "/" + trials["controller"])
    sets = [s for s in SETS if (df["set"] == s).any()]
    methods = sorted(unique(df["method"]), key=lambda m: METHODS.index(m) if m in METHODS else len(METHODS))
    retries = sorted(int(r) for r in df["max_retries"].unique())
    cells: dict[str, dict[str, dict[str, dict]]] = {}
    for (name, method, r), g in df.groupby(["set", "method", "max_retries"], sort=False):
        cells.setdefault(str(name), {}).setdefault(str(method), {})[str(r)] = _cell(g)
    return {"sets": sets, "methods": methods, "retries": retries, "cells": cells, "targets": targets(cells, retries)}


#: (set, method, target): docked share with the most retries run; ``None``: every trial (36/36)
TARGETS = (("robustness", "gr/pid", 0.995), ("realism", "gr/pid", None), ("paper", "gr/graceful", 0.99))


def targets(cells: dict, retries: Sequence[int]) -> list[dict]:
    """The study's targets (`TARGETS`) on the cells present, with the most retries run."""
    most = str(max(retries))
    found = []
    for name, method, rate in TARGETS:
        cell = cells.get(name, {}).get(method, {}).get(most)
        if cell:
            met = cell["successes"] == cell["n"] if rate is None else cell["rate"] >= rate
            found.append({"set": name, "method": method, "max_retries": int(most), "target": rate,
                          "successes": cell["successes"], "n": cell["n"], "rate": cell["rate"], "met": bool(met),
                          "retry_cost_s_median": cell["retry_cost_s_median"]})
    return found


def targets_text(summary: dict) -> list[str]:
    lines = []
    for t in summary["targets"]:
        goal = "every trial" if t["target"] is None else f">= {100 * t['target']:.1f} %"
        cost = t["retry_cost_s_median"]
        lines.append(f"{t['method']} on {t['set']}, max_retries {t['max_retries']}: {t['successes']}/{t['n']} "
                     f"({100 * t['rate']:.1f} %; target {goal}): {'met' if t['met'] else 'NOT met'}; median retry "
                     f"cost {'-' if cost != cost else f'{cost:.1f} s'}")
    return lines


def _failures(failures: dict) -> str:
    return ", ".join(f"{reason.replace('_', ' ')} {count}" for reason, count in failures.items()) or "-"


def _seconds(value: float) -> str:
    return "-" if value != value else f"{value:.1f}"


def table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per set x method x retry setting."""
    head = ["set", "method", "max retries", "success (Wilson 95 %)", "first approach", "attempts / success",
            "docked by a retry", "retry cost [s]", "time to dock [s]", "failures by reason"]
    rows = []
    for name in summary["sets"]:
        for method in summary["methods"]:
            for r, c in sorted(summary["cells"].get(name, {}).get(method, {}).items(), key=lambda kv: int(kv[0])):
                rows.append([name, method, r,
                             f"{100 * c['rate']:.1f} % ({c['successes']}/{c['n']}; "
                             f"{100 * c['wilson_low']:.0f}-{100 * c['wilson_high']:.0f})",
                             f"{c['first_successes']}/{c['n']}",
                             f"{c['attempts_per_success']:.2f}" if c["successes"] else "-",
                             str(c["docked_by_retry"]), _seconds(c["retry_cost_s_median"]),
                             _seconds(c["dock_time_s_median"]), _failures(c["failures"])])
    return head, rows


def success_figure(summary: dict):
    """One panel per set: per method, success with Wilson 95 % bars, one bar per retry setting."""
    import numpy as np

    from experiments.reporting.figures import PAGE_WIDTH_IN, draw_rates, figure_legend, group_offsets, new_figure

    sets, methods, retries = summary["sets"], summary["methods"], summary["retries"]
    fig = new_figure(PAGE_WIDTH_IN, 2.4 * len(sets) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(sets), 1, squeeze=False)[:, 0])
    offsets, width = group_offsets(len(retries))
    faces = ["0.85", "#1f77b4", "#ff7f0e", "#2ca02c"]
    handles = []
    for ax, name in zip(axes, sets, strict=True):
        for j, r in enumerate(retries):
            present = [(i, summary["cells"][name][m][str(r)]) for i, m in enumerate(methods)
                       if str(r) in summary["cells"].get(name, {}).get(m, {})]
            if not present:
                continue
            x = np.array([i for i, _ in present]) + offsets[j]
            bars = draw_rates(ax, x, np.array([c["successes"] for _, c in present]),
                              np.array([c["n"] for _, c in present]), width, faces[j % len(faces)], "0.2",
                              fontsize=7)
            if ax is axes[0]:
                bars.set_label("retries off" if r == 0 else f"max_retries {r}")
                handles.append(bars)
        for i, m in enumerate(methods):
            if not summary["cells"].get(name, {}).get(m):
                ax.text(i, 5, "not run", ha="center", va="bottom", fontsize=7, color="0.4")
        ax.set_xticks(range(len(methods)), methods, fontsize=8)
        ax.set_xlim(-0.5, len(methods) - 0.5)
        ax.set_ylim(0, 118)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.set_ylabel("success [%]", fontsize=9)
        ax.set_title(f"{name} set", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    figure_legend(fig, handles, ncols=len(handles))
    return fig


def write_summary(trials: pd.DataFrame, out: Path, timing: dict) -> dict:
    """docking.json, docking.md and figures/docking_success.png; returns the summary (with ``timing``)."""
    from experiments.reporting.figures import save_figure
    from experiments.runner.files import write_atomic, write_json
    from experiments.studies.robustness.summary import markdown

    summary = {**summarize(trials), **timing}
    write_json(out / SUMMARY_JSON, summary)
    write_atomic(out / TABLE_MD, "\n".join(["# Docking with retries", "", *targets_text(summary), "",
                                            markdown(*table(summary))]))
    save_figure(success_figure(summary), out / "figures" / FIGURE)
    return summary


class DockingStudy:
    name = "docking"
    summary = "the docking behaviour with retries off and on: paper protocol, robustness suite, realism profile 'paper'"
    outputs = (Output(SUMMARY_JSON, "per set x method x max_retries: success (Wilson 95 %), attempts, retry cost, "
                                    "failures by reason; targets"),
               Output(TABLE_MD, "the same table in Markdown"),
               Output(f"figures/{FIGURE}", "success per set, method and retry setting"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        cost = (f"Every trial runs twice, retries off and on, through controllers.docking. The default run (3 sets, "
                f"8 methods, {DEFAULT_N} robustness draws per family, {COST['default'][0]} trials) takes about "
                f"{COST['default'][1]} min on 2 jobs here; --n 16 (the suite's own size, {COST['full'][0]} trials) "
                f"about {COST['full'][1]} min; --sets and --methods cut it down.")
        parser.description = f"{parser.description or ''} {cost}".strip()
        parser.add_argument("--sets", type=comma_names, default=None, metavar="A,B",
                            help=f"comma-separated trial sets (default: {','.join(SETS)})")
        parser.add_argument("--methods", type=comma_names, default=None, metavar="A,B",
                            help=f"comma-separated LOCALIZER/CONTROLLER[+FILTER] labels (default: {','.join(METHODS)})")
        parser.add_argument("--retries", type=comma_names, default=None, metavar="0,3",
                            help="comma-separated max_retries settings (default: 0,3: off and Nav2's)")
        parser.add_argument("--reps", type=positive_int, default=3, help="repetitions per start pose, paper and "
                                                                         "realism sets (paper: 3)")
        parser.add_argument("--n", type=positive_int, default=DEFAULT_N,
                            help=f"robustness draws per family (default {DEFAULT_N}; the suite's own: 16)")
        parser.add_argument("--families", type=comma_names, default=None, metavar="A,B",
                            help="comma-separated robustness families (default: all)")
        parser.add_argument("--no-prior", action="store_true", help="run the localizers without the navigation prior")
        parser.add_argument("--quick", action="store_true",
                            help="one start pose, one repetition, one draw per family (a smoke test; CI)")

    def _settings(self, options: argparse.Namespace) -> dict:
        try:
            retries = [int(r) for r in options.retries or RETRIES]
        except ValueError:
            raise ValueError(f"--retries must be comma-separated ints >= 0, got {options.retries!r}") from None
        return {"sets": unique(options.sets or SETS), "methods": unique(options.methods or METHODS),
                "retries": list(dict.fromkeys(retries)), "reps": 1 if options.quick else options.reps,
                "n": 1 if options.quick else options.n, "families": options.families,
                "base_seed": options.seed, "prior": not options.no_prior, "starts": 1 if options.quick else None}

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        return docking_trials(**self._settings(options))

    def config(self, options: argparse.Namespace) -> dict:
        """The settings (sets, methods, sizes: the docs stamp names them) and the behaviour's defaults."""
        from dataclasses import asdict

        from controllers.docking import DockingParams

        return {**self._settings(options), "quick": options.quick, "docking": asdict(DockingParams())}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        return write_summary(trials, out, timing)

    def headline(self, summary: dict) -> str:
        from experiments.studies.robustness.summary import markdown

        return markdown(*table(summary)) + "\n" + "\n".join(targets_text(summary))

    def report(self, doc, out: Path) -> None:
        summary = json.loads((out / SUMMARY_JSON).read_text())
        doc.h(2, "Docking with retries")
        doc.p("Each trial runs through the docking behaviour (controllers.docking: detect, approach, verify from the "
              "localizer, back out to the staging pose and retry) with retries off and on, on the same seed. "
              "Success: verified, and the true stop within 35 mm, 35 mm, 4 deg without a collision. The retry cost "
              "is the median, over the trials that retried, of the sim time from one attempt's end to the next "
              "one's.")
        doc.ul(targets_text(summary))
        doc.table(*table(summary))
        figure = out / "figures" / FIGURE
        doc.figure_dirs.add(out / "figures")
        if figure.is_file():
            doc.img(figure, f"figures/{FIGURE}", "Success per set, method and retry setting, Wilson 95 % intervals.")
