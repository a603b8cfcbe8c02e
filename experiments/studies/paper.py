"""``cartdock paper``: the paper's study (sec. V-A): GR and CL (plus any localizer or controller
given) with PID on the 72-trial protocol, 4 scenarios x 3 start poses x 3 repetitions; its
statistics (sec. V-B), figures (Figs. 10-13) and report.

``--quick``: one start pose (+50 mm, +10 deg) and two repetitions, for CI.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from dock_env import PAPER_SCENARIOS, CartSpec, LidarSpec, RobotSpec, TaskSpec
from experiments.runner.conditions import build_trials
from experiments.runner.spec import TrialSpec
from experiments.studies.base import add_repetitions, controller_label, localizer_name, unique
from experiments.studies.parts import PART_OUTPUTS, summarize_parts


def paper_trials(reps: int = 3, localizers=(), controllers=(), base_seed: int = 0, quick: bool = False
                 ) -> list[TrialSpec]:
    """GR and CL (plus ``localizers``) x PID (plus ``controllers``) on the 72-trial protocol."""
    return build_trials(localizers=unique(["gr", "cl", *localizers]), controllers_=unique(["pid", *controllers]),
                        scenarios=PAPER_SCENARIOS, reps=2 if quick else reps, base_seed=base_seed,
                        starts=1 if quick else None)


class PaperStudy:
    name = "paper"
    summary = "the paper's 72-trial study for GR and CL, statistics, figures, report"
    outputs = (*PART_OUTPUTS,)

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)
        parser.add_argument("--localizer", action="append", default=[], type=localizer_name, metavar="NAME",
                            help="an extra localizer (repeatable; any registered name or MODULE:ATTRIBUTE, e.g. "
                                 "gr_faithful, oracle); GR and CL always run")
        parser.add_argument("--controller", action="append", default=[], type=controller_label,
                            metavar="NAME[+FILTER]",
                            help="an extra controller (repeatable; e.g. pid+ekf, pid+ukf, ppo, ppo+ekf); PID always runs")

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        return paper_trials(options.reps, options.localizer, options.controller, options.seed, options.quick)

    def config(self, options: argparse.Namespace) -> dict:
        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick, "cart": asdict(CartSpec()),
                "robot": asdict(RobotSpec()), "lidar": asdict(LidarSpec()), "task": asdict(TaskSpec())}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.analysis.claims import verdicts
        from experiments.reporting.snapshots import plot_recognition

        summary = summarize_parts(trials, out, method="gr", baseline="cl", timing=timing)["paper"]
        plot_recognition(out / "figures" / "recognition.png", seed=options.seed)
        return {**summary, "claims": [v.line() for v in verdicts(trials)]}

    def headline(self, summary: dict) -> str:
        """The table of ours beside the paper, then the verdict on each of the paper's claims."""
        from experiments.analysis import stats

        return (stats.format_comparison(summary) + "\nThe paper's claims on our trials\n"
                + "".join(f"  {line}\n" for line in summary["claims"]))

    def report(self, doc, out: Path) -> None:
        from experiments.reporting.report import protocol_sections

        protocol_sections(doc, out)
