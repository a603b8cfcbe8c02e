"""``cartdock sensitivity``: the assumptions of `experiments.studies.sensitivity.axes` run as a study:
its options, trials and configuration; the tables, summary and report section are
`experiments.studies.sensitivity.study`'s."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import add_repetitions, localizer_name, unique
from experiments.studies.sensitivity import SENSITIVITY_CSV, SENSITIVITY_JSON, SENSITIVITY_MD

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock sensitivity --help` reads none of them
    import pandas as pd

    from experiments.studies.sensitivity.axes import Setting


class SensitivityStudy:
    name = "sensitivity"
    summary = ("each sensor, geometry and timing assumption alone, then two jointly: where the paper's GR/CL "
               "numbers hold")
    outputs = (Output(SENSITIVITY_CSV, "success (Wilson 95 %) and stop errors per setting and method"),
               Output(SENSITIVITY_MD, "that table and the paper's claims per setting, in Markdown"),
               Output(SENSITIVITY_JSON, "settings, claims per setting, the paper region, wall times"),
               Output("figures/*.png", "success and max |x| against each assumption, claims, grid"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)
        parser.add_argument("--axis", action="append", default=[], metavar="NAME",
                            help="run only this assumption (repeatable; experiments.studies.sensitivity.axes "
                                 "describes each, and a wrong name is refused with the list)")
        parser.add_argument("--localizer", action="append", default=[], type=localizer_name, metavar="NAME",
                            help="an extra localizer (repeatable; any registered name); GR, the paper's GR and CL "
                                 "always run")

    def _settings(self, options: argparse.Namespace) -> tuple[list[str], bool, list[Setting]]:
        from experiments.studies.sensitivity.axes import AXES, GRID_AXES, check_axis, study_settings

        chosen = [check_axis(a).name for a in options.axis] or list(AXES)
        grid = all(a in chosen for a in GRID_AXES)
        return chosen, grid, study_settings(chosen, quick=options.quick, grid=grid)

    def trials(self, options: argparse.Namespace) -> list:
        from experiments.studies.sensitivity.axes import LOCALIZERS, setting_trials

        _, _, settings = self._settings(options)
        return setting_trials(settings, options.reps, options.seed, options.quick,
                              localizers=unique([*LOCALIZERS, *options.localizer]))

    def config(self, options: argparse.Namespace) -> dict:
        from experiments.studies.sensitivity.axes import CONTROLLERS, GRID_VALUES, LOCALIZERS, QUICK_GRID_VALUES

        chosen, grid, _ = self._settings(options)
        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick, "axes": chosen, "grid": grid,
                "grid_values": {k: list(v) for k, v in (QUICK_GRID_VALUES if options.quick else GRID_VALUES).items()},
                "localizers": unique([*LOCALIZERS, *options.localizer]), "controllers": list(CONTROLLERS)}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.studies.sensitivity.study import write_sensitivity

        return write_sensitivity(out, self._settings(options)[2], timing)

    def headline(self, summary: dict) -> str:
        import pandas as pd

        from experiments.studies.sensitivity.study import format_success_grid

        return format_success_grid(pd.DataFrame(summary["table"]))

    def report(self, doc, out: Path) -> None:
        from experiments.studies.sensitivity.study import report_section

        report_section(doc, out)
