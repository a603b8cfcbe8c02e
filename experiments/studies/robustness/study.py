"""``cartdock robustness``: the robustness suite (`experiments.studies.robustness.families`) as a
study: its options, trials, summary (`experiments.studies.robustness.summary`) and report section."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.runner.outputs import Output
from experiments.studies.base import comma_names, positive_int
from experiments.studies.robustness import DEFAULT_N, METHODS, QUICK_N


class RobustnessStudy:
    name = "robustness"
    summary = ("the robustness suite: families of hard trials beyond the paper's protocol x GR/PID, GR/PID+EKF, "
               "GR/graceful, GR/PPO, CL/PID; table, figure, report")
    outputs = (Output("robustness.json", "per family x method success (Wilson 95 %), outcomes, stop errors, targets"),
               Output("robustness.md", "the same tables in Markdown"),
               Output("robustness_failures.csv", "every failed trial, what it drew, its outcome and likely cause"),
               Output("figures/*.png", "success per family and method"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--quick", action="store_true", help=f"{QUICK_N} trials per family (CI)")
        parser.add_argument("--n", type=positive_int, default=None,
                            help=f"trials per family (default {DEFAULT_N}; {QUICK_N} with --quick)")
        parser.add_argument("--families", type=comma_names, default=None, metavar="A,B",
                            help="comma-separated families (default: all; experiments.studies.robustness.families "
                                 "describes each, and a wrong name is refused with the list)")
        parser.add_argument("--methods", type=comma_names, default=None, metavar="A,B",
                            help="comma-separated LOCALIZER/CONTROLLER[+FILTER] labels (default: "
                                 f"{', '.join(METHODS)})")
        parser.add_argument("--no-prior", action="store_true",
                            help="run the localizers without the navigation prior (the paper's, prior-free)")

    def _settings(self, options: argparse.Namespace) -> dict:
        from experiments.studies.robustness.families import FAMILIES

        if options.n is not None and options.quick:
            raise ValueError("--n and --quick exclude each other (--quick is a few trials per family)")
        return {"families": list(FAMILIES) if options.families is None else list(options.families),
                "methods": list(METHODS) if options.methods is None else list(options.methods),
                "n": options.n if options.n is not None else QUICK_N if options.quick else DEFAULT_N,
                "base_seed": options.seed, "prior": not options.no_prior, "quick": options.quick}

    def trials(self, options: argparse.Namespace) -> list:
        from experiments.studies.robustness.families import suite_trials

        s = self._settings(options)
        return suite_trials(s["families"], s["methods"], s["n"], s["base_seed"], s["prior"])

    def config(self, options: argparse.Namespace) -> dict:
        return self._settings(options)

    def analyse(self, trials, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.studies.robustness.summary import write_summary

        return write_summary(trials, self.trials(options), out, timing)

    def headline(self, summary: dict) -> str:
        from experiments.studies.robustness.summary import markdown, table, targets_text

        return markdown(*table(summary)) + "\n" + "\n".join(targets_text(summary))

    def report(self, doc, out: Path) -> None:
        import json

        from experiments.studies.robustness import summary as rs

        summary = json.loads((out / "robustness.json").read_text())
        doc.p("Docking beyond the protocol of Chinchilla et al. (RA-L 2025, sec. V), family by family. Errors are "
              "the robot's signed pose in the stop frame S when it stops.")
        doc.h(2, "Robustness suite")
        doc.p("Families of hard trials beyond the paper's protocol (experiments.studies.robustness.families "
              "documents each); success with Wilson 95 % intervals, collisions and wrong-target stops; navigation "
              f"prior {'on' if summary.get('prior') else 'off'}.")
        doc.ul(rs.targets_text(summary))
        doc.table(*rs.table(summary))
        figure = out / "figures" / rs.FIGURE
        doc.figure_dirs.add(out / "figures")
        if figure.is_file():
            doc.img(figure, f"figures/{rs.FIGURE}", "Success per family and method, Wilson 95 % intervals; the top "
                    "row pools every family.")
        doc.h(3, "Stop errors")
        doc.table(*rs.error_table(summary))
