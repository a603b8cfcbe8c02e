"""``cartdock certify``: the success-run test of ASTM F3499-21 ("Standard Test Method for
Confirming the Docking Performance of A-UGVs") on CartDock's docking, per method and scenario.

The test (F3499-21 sec. 7.5): the test requestor chooses the probability R that a repetition
succeeds and the confidence C in it; the A-UGV passes when it docks a number of sequential
repetitions without a failure. With zero failures allowed, n repetitions demonstrate R at
confidence C when R^n <= 1 - C, so

    n = ceil(ln(1 - C) / ln R)        (R 0.99, C 0.95: 299; R 0.95, C 0.90: 45; R 0.9, C 0.5: 7)

A method x scenario passes after n successes in a row and fails at the first failure, which is
reported (its trial id, start pose, outcome and stop errors).

What CartDock assumes where the standard's public summary is silent or leaves it to the requestor:

- Start locations (the standard: "one or more start locations", chosen by the requestor): the
  paper's three start offsets (Chinchilla et al., RA-L 2025, sec. V-A), cycled: repetition i
  starts from offset i mod 3, 1.36 m in front of the cart mouth, so each start gets n/3
  repetitions. Fixed, named starts are what the standard's report records; two of them are the
  corners of the paper's +-50 mm / +-10 deg bounds, the largest offsets the paper tested, where
  uniform draws within the bounds would mostly sample their easier interior.
- Repetitions: each one a new seed (`experiments.runner.spec.trial_seed` of the start and the
  repetition), so each faces fresh sensor noise, odometry drift and scene draws; the seeds do
  not depend on the method, so methods face the same repetitions.
- Success: CartDock's success rule (the paper's): the robot enters without any collision, stops
  at the stop point and |x_err|, |y_err| <= 35 mm, |yaw_err| <= 4 deg. Anything else is a failure,
  named by its outcome (`experiments.studies.robustness.summary.outcomes`).
- The environment: the paper protocol's (default cart, robot and lidar specs, the ideal realism
  profile, no navigation prior).

"Sequential" and the runner: `trials` returns all n trials of each method x scenario, so the
runner runs them in parallel (local pool or Ray) and a stopped run resumes. The test judges them
in their order: the first failure in order ends that test, and the trials after it are run but do
not count. The price is the compute of those trials on a failing method; in exchange the test
runs at the pool's speed, resumes, and a larger n (a higher R or C) extends a results folder,
keeping its trials. How many of all n docked is reported beside the verdict, marked as not
judged.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import unique

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock certify --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec

CONDITION = "certify"
DEFAULT_METHODS = ("gr/pid",)
SUMMARY_JSON, TABLE_MD = "certify.json", "certify.md"


def level(field: str, value: object) -> float:
    """``value`` as a float strictly between 0 and 1; ValueError naming ``field`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 < float(value) < 1.0:
        raise ValueError(f"{field} must be a number strictly between 0 and 1, got {value!r}")
    return float(value)


def required_repetitions(reliability: float, confidence: float) -> int:
    """The number n of sequential successes with zero failures that demonstrates ``reliability`` at
    ``confidence``: the least n with R^n <= 1 - C, ceil(ln(1 - C) / ln R). ValueError naming a level
    outside (0, 1). The ratio is rounded to 9 decimals first, so an exact n is not pushed up by a
    rounding error of the logarithms."""
    r, c = level("reliability", reliability), level("confidence", confidence)
    return max(1, math.ceil(round(math.log(1.0 - c) / math.log(r), 9)))


def certify_trials(methods: Sequence[str], scenarios: Sequence[str], n: int, base_seed: int = 0) -> list[TrialSpec]:
    """The n repetitions of each method (LOCALIZER/CONTROLLER[+FILTER]) in each scenario, in their
    order: repetition i starts from the paper's offset i mod 3 (module docstring)."""
    import dock_env
    from experiments.runner.spec import TrialSpec, check_choices, trial_seed
    from experiments.studies.sweep.grid import split_method

    if not list(methods):
        raise ValueError(f"no method given; e.g. {', '.join(DEFAULT_METHODS)} (LOCALIZER/CONTROLLER[+FILTER])")
    split = [split_method(m) for m in methods]
    check_choices("scenario", scenarios, dock_env.SCENARIOS)
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"n (repetitions) must be an int >= 1, got {n!r}")
    starts = dock_env.PAPER_START_OFFSETS
    specs = []
    for loc, ctrl in split:
        for scenario in scenarios:
            for i in range(n):
                k, rep = i % len(starts), i // len(starts)
                y, yaw = starts[k]
                specs.append(TrialSpec(CONDITION, scenario, loc, ctrl, k, y, yaw, rep,
                                       trial_seed(base_seed, CONDITION, scenario, k, rep)))
    return specs


def judge(successes: Iterable[bool]) -> dict:
    """The success-run verdict on repetitions in their order: passed (no failure), the successes
    before the first failure, and that failure's 1-based position (None when it passed)."""
    count = 0
    for success in successes:
        if not success:
            return {"passed": False, "successes_before_failure": count, "failure_position": count + 1}
        count += 1
    return {"passed": True, "successes_before_failure": count, "failure_position": None}


def summarize(trials: pd.DataFrame, specs: Sequence[TrialSpec], reliability: float, confidence: float) -> dict:
    """certify.json: R, C, n and per method x scenario the verdict of `judge` on the trials of
    ``specs`` in their order, how many of all its trials docked (not judged) and the failing trial."""
    from experiments.studies.robustness.summary import outcomes

    n = required_repetitions(reliability, confidence)
    rows = trials.set_index("trial_id", drop=False)
    missing = [s.trial_id for s in specs if s.trial_id not in rows.index]
    if missing:
        raise ValueError(f"the trials table lacks {len(missing)} trial(s) of the test, e.g. {missing[0]}")
    ordered = rows.loc[[s.trial_id for s in specs]].reset_index(drop=True)
    ordered["outcome"] = outcomes(ordered, specs)
    ordered["method"] = ordered["localizer"] + "/" + ordered["controller"]
    methods, scenarios = unique(ordered["method"]), unique(ordered["scenario"])
    cells: dict[str, dict[str, dict]] = {}
    for method in methods:
        for scenario in scenarios:
            g = ordered[(ordered["method"] == method) & (ordered["scenario"] == scenario)]
            if len(g) != n:
                raise ValueError(f"{method} in {scenario}: {len(g)} trials, but R {reliability} and C {confidence} "
                                 f"need n = {n}")
            verdict = judge(g["success"].astype(bool))
            failing = None
            if verdict["failure_position"] is not None:
                row = g.iloc[verdict["failure_position"] - 1]
                failing = {"trial_id": row["trial_id"], "position": verdict["failure_position"],
                           "start_y_mm": float(row["start_y_mm"]), "start_yaw_deg": float(row["start_yaw_deg"]),
                           "seed": int(row["seed"]), "outcome": row["outcome"], "collided": bool(row["collided"]),
                           "final_phase": row["final_phase"], "x_err_mm": float(row["x_err_mm"]),
                           "y_err_mm": float(row["y_err_mm"]), "yaw_err_deg": float(row["yaw_err_deg"])}
            cells.setdefault(method, {})[scenario] = {
                "passed": verdict["passed"], "successes_before_failure": verdict["successes_before_failure"],
                "docked_of_all": int(g["success"].astype(bool).sum()), "failing_trial": failing}
    return {"standard": "ASTM F3499-21", "reliability": float(reliability), "confidence": float(confidence), "n": n,
            "methods": methods, "scenarios": scenarios, "cells": cells,
            "passed": all(c["passed"] for by_scenario in cells.values() for c in by_scenario.values())}


def failure_text(failing: dict) -> str:
    """One line on a failing trial: its id, position, start pose, outcome and stop errors."""
    return (f"{failing['trial_id']} (repetition {failing['position']}; start {failing['start_y_mm']:+.0f} mm, "
            f"{failing['start_yaw_deg']:+.0f} deg; seed {failing['seed']}): {failing['outcome'].replace('_', ' ')}, "
            f"stop errors x {failing['x_err_mm']:+.1f} mm, y {failing['y_err_mm']:+.1f} mm, "
            f"yaw {failing['yaw_err_deg']:+.2f} deg")


def table(summary: dict) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per method x scenario: the verdict, the successes in a row of n, how
    many of all n docked (not judged) and the first failure."""
    n = summary["n"]
    head = ["method", "scenario", "verdict", f"successes in a row (of {n})", "docked of all (not judged)",
            "first failure"]
    rows = [[method, scenario, "PASS" if c["passed"] else "FAIL", str(c["successes_before_failure"]),
             f"{c['docked_of_all']}/{n}", failure_text(c["failing_trial"]) if c["failing_trial"] else "-"]
            for method, by_scenario in summary["cells"].items() for scenario, c in by_scenario.items()]
    return head, rows


def settings_line(summary: dict) -> str:
    return (f"{summary['standard']} success-run test: reliability R = {summary['reliability']:g} at confidence "
            f"C = {summary['confidence']:g} needs n = ceil(ln(1 - C) / ln R) = {summary['n']} sequential successes "
            f"per method and scenario, no failure allowed")


class CertifyStudy:
    name = "certify"
    summary = "ASTM F3499-21 success-run test: n docks in a row"
    outputs = (Output(SUMMARY_JSON, "R, C, n; per method x scenario pass/fail, successes before the first failure, "
                                    "the failing trial"),
               Output(TABLE_MD, "the same table in Markdown"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--reliability", type=float, default=0.99, metavar="R",
                            help="the probability R that a repetition docks, to demonstrate (0 < R < 1)")
        parser.add_argument("--confidence", type=float, default=0.95, metavar="C",
                            help="the confidence C in R (0 < C < 1)")
        parser.add_argument("--scenario", action="append", default=None, metavar="NAME",
                            help="a scenario to certify in (repeatable; default: the paper's SC, SW, DC, TW)")
        parser.add_argument("--method", action="append", default=None, metavar="LOC/CTRL",
                            help="a LOCALIZER/CONTROLLER[+FILTER] label to certify (repeatable; default: "
                                 f"{', '.join(DEFAULT_METHODS)})")

    def _settings(self, options: argparse.Namespace) -> dict:
        from dock_env import PAPER_SCENARIOS

        return {"n": required_repetitions(options.reliability, options.confidence),
                "methods": unique(options.method or DEFAULT_METHODS),
                "scenarios": unique(options.scenario or PAPER_SCENARIOS)}

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        s = self._settings(options)
        return certify_trials(s["methods"], s["scenarios"], s["n"], options.seed)

    def config(self, options: argparse.Namespace) -> dict:
        """The specs the trials run with; R, C, the methods and scenarios shape only the trial list,
        so a larger n or another method extends a results folder."""
        from dataclasses import asdict

        from dock_env import CartSpec, LidarSpec, RobotSpec, TaskSpec

        return {"base_seed": options.seed, "cart": asdict(CartSpec()), "robot": asdict(RobotSpec()),
                "lidar": asdict(LidarSpec()), "task": asdict(TaskSpec())}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.runner.files import write_atomic, write_json
        from experiments.studies.robustness.summary import markdown

        summary = {**summarize(trials, self.trials(options), options.reliability, options.confidence), **timing}
        write_json(out / SUMMARY_JSON, summary)
        write_atomic(out / TABLE_MD, f"# Certification\n\n{settings_line(summary)}.\n\n{markdown(*table(summary))}")
        return summary

    def headline(self, summary: dict) -> str:
        from experiments.studies.robustness.summary import markdown

        verdict = "every method x scenario PASSES" if summary["passed"] else "NOT every method x scenario passes"
        return f"{settings_line(summary)}.\n{markdown(*table(summary))}{verdict}"

    def report(self, doc, out: Path) -> None:
        import json

        summary = json.loads((out / SUMMARY_JSON).read_text())
        doc.h(2, "Certification (ASTM F3499-21 success-run test)")
        doc.p(f"{settings_line(summary)}. Repetition i starts from the paper's start offset i mod 3 (Chinchilla et "
              "al., RA-L 2025, sec. V-A) with its own seed; success is the paper's rule (no collision, stop within "
              "35 mm and 4 deg). The first failure in order ends a test; the trials after it ran but are not judged.")
        doc.table(*table(summary))
