"""``cartdock sweep``: a grid file (`experiments.studies.sweep.grid`) run as a study, its docking
envelope (`experiments.studies.sweep.envelope`) and report section."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock sweep --help` reads none of them
    from experiments.runner.spec import TrialSpec
    from experiments.studies.sweep.grid import Grid


def envelope_section(doc, results: Path) -> None:
    """The docking envelope (``envelope.json``, `experiments.studies.sweep.envelope`)."""
    import json

    from experiments.studies.sweep.envelope import envelope_table

    summary = json.loads((results / "envelope.json").read_text())
    doc.h(2, "Docking envelope")
    doc.p(f"Per method (localizer/controller), pooled over scenarios {', '.join(summary['scenarios'])}: the "
          f"region is the largest block of (y, yaw) cells that all dock >= {100 * summary['threshold']:.0f} %; "
          "rates with Wilson 95 % intervals. The figures are in the section below.")
    doc.table(*envelope_table(summary))


class SweepStudy:
    name = "sweep"
    default_seed = None  # without --seed, the grid file's base_seed
    summary = "a grid of start offsets, distances, scenarios and methods: the docking envelope"
    outputs = (Output("envelope.json", "the docking envelope per method (rates, Wilson intervals, region)"),
               Output("envelope.md", "the same table in Markdown"),
               Output("figures/*.png", "success maps over y and yaw, success vs distance, error maps"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--grid", default=None, metavar="FILE",
                            help="a grid file, .json or .yaml (keys: experiments.studies.sweep.grid; default: the "
                                 "envelope grid, 1,260 trials)")
        parser.add_argument("--quick", action="store_true", help="the 12-trial quick grid (CI)")

    def grid(self, options: argparse.Namespace) -> Grid:
        from dataclasses import replace

        from experiments.studies.sweep.grid import DEFAULT_GRID, QUICK_GRID, load_grid

        if options.grid and options.quick:
            raise ValueError(f"--grid and --quick exclude each other (--quick is the grid {QUICK_GRID.name})")
        grid = load_grid(options.grid or (QUICK_GRID if options.quick else DEFAULT_GRID))
        return grid if options.seed is None else replace(grid, base_seed=options.seed)

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        return self.grid(options).trials()

    def config(self, options: argparse.Namespace) -> dict:
        return self.grid(options).config()

    def analyse(self, trials, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        from experiments.studies.sweep import envelope

        return envelope.write_envelope(trials, out, self.grid(options), timing)

    def headline(self, summary: dict) -> str:
        from experiments.studies.sweep.envelope import envelope_markdown

        return envelope_markdown(summary)

    def report(self, doc, out: Path) -> None:
        from experiments.reporting.report import protocol_sections

        envelope_section(doc, out)
        protocol_sections(doc, out)
