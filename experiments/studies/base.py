"""The `Study` contract: what a study is to the command line, the runner and the report.

A study is one object (the shape of Nav2's dock plugin interface, one sentence per method):

| member | what it is |
|---|---|
| ``name`` | the subcommand (``cartdock NAME``) and the manifest's ``study`` |
| ``summary`` | one line for ``--help`` and the docs |
| ``outputs`` | the files it writes besides the runner's (`experiments.runner.store.TRIAL_OUTPUTS`), one line each |
| ``add_arguments(parser)`` | adds its own options only (the shared ones are the CLI's: `SHARED_OPTIONS`) |
| ``trials(options)`` | the `TrialSpec` list to run: seeded, so a re-run resumes |
| ``config(options)`` | what else makes a run of it what it is (recorded and compared in the manifest) |
| ``analyse(trials, out, options, timing)`` | writes its summary files and figures; returns its summary |
| ``headline(summary)`` | the text the command prints when it is done |
| ``report(doc, out)`` | writes its sections of ``out/report.html`` from the files in ``out`` |

`experiments.studies.run` runs any of them end to end: trials (resuming, extending, refusing a
folder of another study), analysis, report. ``options`` is an `argparse.Namespace` holding the
shared options (``out``, ``jobs``, ``seed``, ``backend``, ``address``, ``progress``) and the
study's own.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from experiments.runner.outputs import Output

if TYPE_CHECKING:
    import pandas as pd

#: The files `experiments.studies.parts.summarize_parts` writes (the studies on the paper's protocol).
PART_OUTPUTS = (
    Output("summary*.json", "success rates, error statistics, ANOVA, wall times"),
    Output("figures*/*.png", "trajectories, error box plots, success rates"),
)
#: The options every study takes, defined once by the CLI (`experiments.cli`): dest -> help.
SHARED_OPTIONS = ("out", "jobs", "seed", "backend", "address", "force", "progress")


@runtime_checkable
class Study(Protocol):
    name: str
    summary: str
    outputs: tuple[Output, ...]

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Add this study's own options to its subcommand's parser."""

    def trials(self, options: argparse.Namespace) -> list:
        """The trials to run (TrialSpecs), seeded from ``options.seed``."""

    def config(self, options: argparse.Namespace) -> dict:
        """The settings, beyond the trial list, that a resumed run must share (JSON-serialisable)."""

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        """Write the summary files and figures of ``trials`` (the rows of `trials()`) into ``out``."""

    def headline(self, summary: dict) -> str:
        """What the command prints of ``summary`` (a table) when the study is done."""

    def report(self, doc: Any, out: Path) -> None:
        """Write this study's sections of the report of ``out`` into ``doc`` (`experiments.reporting.report`)."""


def positive_int(text: str) -> int:
    """An argparse type: an int >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def comma_names(text: str) -> list[str]:
    """"a,b,,c" -> ["a", "b", "c"]: a comma-separated option."""
    return [t for t in text.split(",") if t]


def comma_tuple(kind):
    """An argparse type: "1,2,,3" -> (kind("1"), kind("2"), kind("3")), a comma-separated option of ``kind``."""
    def parse(text: str):
        try:
            return tuple(kind(t) for t in text.split(",") if t.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated {kind.__name__}s, got {text!r}") from None

    return parse


def add_repetitions(parser: argparse.ArgumentParser) -> None:
    """``--reps`` and ``--quick``, for the studies on the paper's start poses."""
    parser.add_argument("--reps", type=positive_int, default=3, help="repetitions per start pose (paper: 3)")
    parser.add_argument("--quick", action="store_true", help="one start pose and fewer repetitions (a smoke test; CI)")


def localizer_name(text: str) -> str:
    """An argparse type: a registered localizer name or a MODULE:ATTRIBUTE label."""
    import dock_env

    names = dock_env.localizer_names()
    if text not in names:
        raise argparse.ArgumentTypeError(f"unknown localizer {text!r}; valid: {', '.join(names)} "
                                         "(or MODULE:ATTRIBUTE)")
    return text


def controller_label(text: str) -> str:
    """An argparse type: a registered controller name with an optional belief filter, NAME[+FILTER]."""
    import controllers

    try:
        controllers.parse_label(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def unique(names: Sequence[str]) -> list[str]:
    return list(dict.fromkeys(names))
