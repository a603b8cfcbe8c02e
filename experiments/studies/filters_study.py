"""``cartdock filters``: raw vs EKF/UKF-filtered estimates as a study: its options, trials and
configuration (the measures, their table and figure: `experiments.studies.filters`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import PART_OUTPUTS, add_repetitions

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock filters --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec

FILTER_LOCALIZERS = ("gr", "gr_faithful", "cl")
FILTERS_CSV = "filters.csv"


def filters_trials(reps: int = 3, base_seed: int = 0, quick: bool = False) -> list[TrialSpec]:
    """Raw vs EKF vs UKF with GR, the paper's GR and CL, on the paper protocol and on the harder set."""
    from dock_env import PAPER_SCENARIOS
    from experiments.runner.conditions import build_trials

    ctrls = ["pid", "pid+ekf", "pid+ukf"]
    paper = build_trials(localizers=FILTER_LOCALIZERS, controllers_=ctrls, reps=2 if quick else reps,
                         base_seed=base_seed, starts=1 if quick else None)
    hard = build_trials(localizers=FILTER_LOCALIZERS, controllers_=ctrls, scenarios=(*PAPER_SCENARIOS, "random"),
                        reps=1 if quick else reps, base_seed=base_seed, condition="hard", starts=1 if quick else 3)
    return paper + hard


class FiltersStudy:
    name = "filters"
    summary = "raw vs EKF/UKF-filtered estimates, paper protocol and a harder set"
    outputs = (*PART_OUTPUTS, Output(FILTERS_CSV, "raw vs EKF vs UKF per localizer"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        return filters_trials(options.reps, options.seed, options.quick)

    def config(self, options: argparse.Namespace) -> dict:
        from experiments.runner.conditions import HARD_LIDAR, HARD_OFFSET_LIMITS

        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick, "hard_lidar": HARD_LIDAR,
                "hard_offset_limits": HARD_OFFSET_LIMITS}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        import pandas as pd

        from experiments.runner.files import write_atomic
        from experiments.runner.outputs import TRIALS_CSV
        from experiments.studies.filters import filter_table, plot_filter_study
        from experiments.studies.parts import summarize_parts

        summaries = summarize_parts(trials, out, method="gr/pid+ekf", baseline="gr", timing=timing)
        table = filter_table(pd.read_csv(out / TRIALS_CSV))  # the table as saved, as a re-analysis reads it
        write_atomic(out / FILTERS_CSV, table.to_csv(index=False, float_format="%.6g"))
        plot_filter_study(table, out / "figures" / "filters.png")
        return {"table": table.to_dict("records"), "parts": summaries}

    def headline(self, summary: dict) -> str:
        import pandas as pd

        from experiments.studies.filters import TABLE_COLUMNS, format_filter_table

        return format_filter_table(pd.DataFrame(summary["table"], columns=TABLE_COLUMNS))

    def report(self, doc, out: Path) -> None:
        from experiments.reporting.report import protocol_sections

        protocol_sections(doc, out)
