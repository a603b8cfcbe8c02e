"""The one table of studies, read by the CLI (one subcommand each), the report and the docs.

    from experiments import studies
    studies.names()                          # ("paper", "filters", ...)
    studies.get("paper")                     # the Study object (its module imported now)
    studies.register("mine", MyStudy)        # a factory (e.g. the class) returning a `Study`
    studies.run("paper", out="results/p", quick=True)   # trials, analysis, report; returns the summary

The table is a `dock_env.factories.Registry`, as the localizer and controller tables are: a name
maps to a factory returning the `Study` (`experiments.studies.base`), and a ``MODULE:ATTRIBUTE``
label resolves itself. The built-in studies are loaded on first use, so ``cartdock --help``
imports none of them; their one-line summaries sit in this table. An installed distribution adds
a study through the entry point group ``cartdock.studies`` (name = ``module:factory``), read on the
first lookup; ``cartdock NAME`` then runs it like any other.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from importlib import import_module, metadata
from pathlib import Path
from typing import Any

ENTRY_POINT_GROUP = "cartdock.studies"


class _Lazy:
    """A study's factory that imports its module only when called; ``summary`` is known before."""

    def __init__(self, target: str, summary: str):
        self.target, self.summary = target, summary

    def __call__(self) -> Any:
        module, _, attribute = self.target.partition(":")
        return getattr(import_module(module), attribute)()


BUILT_IN = {
    "paper": _Lazy("experiments.studies.paper:PaperStudy",
                   "the paper's 72-trial study for GR and CL, statistics, figures, report"),
    "filters": _Lazy("experiments.studies.filters_study:FiltersStudy",
                     "raw vs EKF/UKF-filtered estimates, paper protocol and a harder set"),
    "realism": _Lazy("experiments.studies.realism_study:RealismStudy",
                     "each sensing and timing effect alone and all together, for GR, the paper's GR and CL with "
                     "raw, EKF, UKF, scale-UKF and far-end beliefs, a faster PID and the graceful law, with and "
                     "without de-skew"),
    "sensitivity": _Lazy("experiments.studies.sensitivity.command:SensitivityStudy",
                         "each sensor, geometry and timing assumption alone, then two jointly: where the paper's "
                         "GR/CL numbers hold"),
    "sweep": _Lazy("experiments.studies.sweep.study:SweepStudy",
                   "a grid of start offsets, distances, scenarios and methods: the docking envelope"),
    "robustness": _Lazy("experiments.studies.robustness.study:RobustnessStudy",
                        "the robustness suite: families of hard trials beyond the paper's protocol x GR/PID, "
                        "GR/PID+EKF, GR/graceful, GR/PPO, CL/PID; table, figure, report"),
    "learned": _Lazy("experiments.studies.learned.command:LearnedStudy",
                     "learned policies (estimate or scan) vs PID (raw, EKF) and graceful on the paper, hard, worn and "
                     "robustness sets"),
    "certify": _Lazy("experiments.studies.certify:CertifyStudy", "ASTM F3499-21 success-run test: n docks in a row"),
    "docking": _Lazy("experiments.studies.docking:DockingStudy", "the docking behaviour with retries off and on: paper "
                     "protocol, robustness suite, realism profile 'paper'"),
}

_table: Any = None  # the Registry, made on first use: `catalog` reads no module of dock_env


def _studies() -> Any:
    """The table (a `dock_env.factories.Registry`), with the installed distributions' studies."""
    global _table
    if _table is None:
        from dock_env.factories import Registry

        _table = Registry("study", BUILT_IN)
        for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
            if entry.name not in BUILT_IN:
                _table.register(entry.name, _Lazy(entry.value, summary=""))
    return _table


def catalog() -> dict[str, str]:
    """name -> one-line summary of every study, importing no study module and, before the table is
    first used, nothing of dock_env either (what ``cartdock --help`` lists)."""
    if _table is not None:
        return {name: summary_of(name) for name in _table.names()}
    entries = {entry.name: "" for entry in metadata.entry_points(group=ENTRY_POINT_GROUP)}
    return {**{name: lazy.summary for name, lazy in BUILT_IN.items()}, **{k: v for k, v in entries.items()
                                                                          if k not in BUILT_IN}}


def names() -> tuple[str, ...]:
    return tuple(_studies().names())


def register(name: str, factory: Callable[[], Any], *, replace: bool = False) -> None:
    """Add a study: ``factory()`` returns a `Study` (a class with a no-argument constructor works)."""
    _studies().register(name, factory, replace=replace)


def summary_of(name: str) -> str:
    """The one-line summary of a study, without importing its module when it is a built-in one."""
    factory = _studies().factory(name)
    return getattr(factory, "summary", "") or get(name).summary


def get(name: str) -> Any:
    """The `Study` registered as ``name``; ValueError listing the names for an unknown one. A
    built-in study comes straight from `BUILT_IN` while nothing has been registered (its command's
    help then reads no module of the simulator)."""
    factory = BUILT_IN.get(name) if _table is None else None
    study = (factory or _studies().factory(name))()
    if study.name != name and ":" not in name:
        raise ValueError(f"study {name!r} is registered to a study that calls itself {study.name!r}")
    return study


def of_folder(out: str | Path) -> Any | None:
    """The study that made the results folder ``out`` (its manifest's ``study``), or None when the
    folder has no manifest or names no registered study."""
    from experiments.runner.outputs import MANIFEST_JSON

    try:
        name = json.loads((Path(out) / MANIFEST_JSON).read_text())["study"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return get(name) if name in _studies().names() else None


def options_for(study: Any, **values: Any) -> argparse.Namespace:
    """The options of ``study`` at their command-line defaults, with ``values`` (the shared options
    ``out``, ``jobs``, ``seed``, ``backend``, ``address``, ``progress`` or the study's own) on top;
    ValueError naming an unknown key."""
    parser = argparse.ArgumentParser(prog=f"cartdock {study.name}", add_help=False)
    study.add_arguments(parser)
    options = vars(parser.parse_args([]))
    shared = {"out": f"results/{study.name}", "jobs": 1, "seed": getattr(study, "default_seed", 0),
              "backend": "local", "address": None,
              "progress": False, "force": False}
    unknown = sorted(set(values) - set(options) - set(shared))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} of study {study.name!r}; valid: "
                         f"{', '.join(sorted({*options, *shared}))}")
    return argparse.Namespace(**{**shared, **options, **values})


def _warm_up_kernels() -> None:
    """Compile GR's numba kernels (or load them from numba's cache) before the trials, saying so on
    stderr (with the progress bar; without it, silently): the time stays out of the trial timer
    and the progress bar's ETA."""
    print("GR's numba kernels: compiling on a first run (a minute or two), loading from the cache after ... ",
          end="", file=sys.stderr, flush=True)
    from localizers.warmup import warm_up

    print(f"ready in {warm_up():.1f} s", file=sys.stderr)


def run(study: Any, options: argparse.Namespace | None = None, **values: Any) -> dict:
    """Run ``study`` (a `Study` or its name) end to end into ``options.out``: its trials (resuming
    what is saved there, extending a folder whose saved trials the list contains, refusing one of
    another study or configuration), its analysis and the report; return its summary. The folder
    is locked meanwhile: a second run into it is refused, naming the holder.

    ``options``: a namespace as the CLI parses it; or keywords (`options_for`)."""
    from experiments.reporting.report import write_report
    from experiments.runner.manifest import folder_lock
    from experiments.runner.outputs import TRIAL_OUTPUTS
    from experiments.runner.run import run_recorded
    from experiments.runner.store import clear_results
    from localizers.warmup import warm_up

    study = get(study) if isinstance(study, str) else study
    options = options if options is not None else options_for(study, **values)
    if options.seed is None:
        options.seed = getattr(study, "default_seed", 0)
    out = Path(options.out)
    specs, config = study.trials(options), study.config(options)  # bad options fail before the folder is touched
    with folder_lock(out):  # a second run into ``out`` is refused, naming this one
        if options.force:
            removed = clear_results(out, (*TRIAL_OUTPUTS, *study.outputs))
            if removed:
                print(f"--force: deleted {removed} result files from {out}", file=sys.stderr)
        trials, timing = run_recorded(specs, out, options.jobs, name=study.name, config=config,
                                      progress=options.progress, backend=options.backend, address=options.address,
                                      prepare=_warm_up_kernels if options.progress else warm_up)
        summary = study.analyse(trials, out, options, timing)
        write_report(out, study)
    return {**summary, **{k: v for k, v in timing.items() if k not in summary}}
