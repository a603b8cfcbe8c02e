"""``cartdock paper``: the paper's study (sec. V-A): GR and CL (plus any localizer or controller
given) with PID on the 72-trial protocol, 4 scenarios x 3 start poses x 3 repetitions; its
statistics (sec. V-B), figures (Figs. 10-13) and report.

``--quick``: one start pose (+50 mm, +10 deg) and two repetitions, for CI.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

from experiments.studies.base import PART_OUTPUTS, add_repetitions, controller_label, localizer_name, unique

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock paper --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec


class _Common(TypedDict):
    """The `build_trials` keywords every method group of `paper_trials` shares."""

    controllers_: Sequence[str]
    scenarios: Sequence[str]
    reps: int
    base_seed: int
    starts: int | None


def paper_trials(reps: int = 3, localizers=(), controllers=(), base_seed: int = 0, quick: bool = False,
                 localizer_params=()) -> list[TrialSpec]:
    """GR and CL (plus ``localizers``) x PID (plus ``controllers``) on the 72-trial protocol.

    ``localizer_params`` (``KEY=VALUE`` texts) go to the factory of each of ``localizers``, which
    then run beside GR and CL at their defaults (``--localizer gr --localizer-param votes=8`` runs
    GR twice: as the baseline and with 8 votes, method ``gr@p<crc>``)."""
    from dataclasses import replace

    from dock_env import PAPER_SCENARIOS
    from dock_env.localization import parse_localizer_params
    from experiments.runner.conditions import build_trials
    from experiments.runner.spec import canonical_params

    params = canonical_params(localizer_params)
    if params and not localizers:
        raise ValueError("--localizer-param goes to the localizers given with --localizer; none given")
    for name in localizers if params else ():
        parse_localizer_params(name, params.split(";"))  # an unknown key or a bad value: ValueError naming it
    common: _Common = {"controllers_": unique(["pid", *controllers]), "scenarios": PAPER_SCENARIOS,
                       "reps": 2 if quick else reps, "base_seed": base_seed, "starts": 1 if quick else None}
    if not params:
        return build_trials(localizers=unique(["gr", "cl", *localizers]), **common)
    return build_trials(localizers=["gr", "cl"], **common) + [
        replace(spec, localizer_params=params) for spec in build_trials(localizers=unique(localizers), **common)]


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
                            help="an extra controller (repeatable; e.g. pid+ekf, pid+ukf, ppo, ppo+ekf); PID always "
                                 "runs")
        parser.add_argument("--localizer-param", action="append", default=[], metavar="KEY=VALUE",
                            help="a parameter of the --localizer factories (repeatable; typed from the factory's "
                                 "signature, e.g. votes=8 for gr); they run beside GR and CL at their defaults")

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        return paper_trials(options.reps, options.localizer, options.controller, options.seed, options.quick,
                            options.localizer_param)

    def config(self, options: argparse.Namespace) -> dict:
        from dataclasses import asdict

        from dock_env import CartSpec, LidarSpec, RobotSpec, TaskSpec

        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick, "cart": asdict(CartSpec()),
                "robot": asdict(RobotSpec()), "lidar": asdict(LidarSpec()), "task": asdict(TaskSpec())}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.analysis.claims import verdicts
        from experiments.reporting.snapshots import plot_recognition
        from experiments.studies.parts import summarize_parts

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
