"""``cartdock learned``: learned policies against PID on the trial sets of
`experiments.studies.learned.study` run as a study: its options, trials, configuration, the files
it writes and its report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import add_repetitions, comma_names, localizer_name
from experiments.studies.learned import DEFAULT_SETS

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock learned --help` reads none of them
    import pandas as pd

    from experiments.studies.learned.study import PolicyEntry


class LearnedStudy:
    name = "learned"
    summary = ("learned policies (estimate or scan) vs PID (raw, EKF) and graceful on the paper, hard, worn and "
               "robustness sets")
    outputs = (Output("summary*.json", "success rates, error statistics, ANOVA, wall times"),
               Output("figures*/*.png", "trajectories, error box plots, success rates; figures_learned/learned.png"),
               Output("learned.json", "the learned policy against PID, with each policy's training record"),
               Output("learned.md", "the same table in Markdown"),
               Output("learned.csv", "the same table, one row per set, localizer and controller"))

    def __init__(self) -> None:
        self._loaded: dict[tuple, dict] = {}

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)
        parser.add_argument("--algo", default="ppo", metavar="ALGO",
                            help="the learned policy's algorithm, one of controllers.policy_io.ALGOS (checked when "
                                 "the trials are built)")
        parser.add_argument("--policy", action="append", default=[], metavar="[LABEL=]PATH",
                            help="a saved model zip, estimate or scan observation, or 'shipped' (repeatable; "
                                 "default: the shipped policy)")
        parser.add_argument("--localizer", action="append", default=[], type=localizer_name, metavar="NAME",
                            help="localizers to run (repeatable; default: oracle and gr)")
        parser.add_argument("--set", type=comma_names, action="extend", default=[], metavar="NAME[,NAME]",
                            help="trial sets (repeatable; experiments.studies.learned.study describes each; "
                                 f"default: {', '.join(DEFAULT_SETS)})")
        parser.add_argument("--families", type=comma_names, default=None, metavar="F[,F]",
                            help="robustness families of --set robustness (default: all 17)")

    def _policies(self, options: argparse.Namespace) -> tuple[list[PolicyEntry], dict]:
        """The policy entries and the loaded policies by controller label (loaded once: fail now on an
        unknown algo or a missing file)."""
        import controllers
        from controllers.policy_io import ALGOS
        from experiments.studies.learned.study import parse_policies

        if options.algo not in ALGOS:
            raise ValueError(f"unknown --algo {options.algo!r}; valid: {', '.join(ALGOS)}")
        key = (options.algo, tuple(options.policy))
        if key not in self._loaded:
            entries = parse_policies(options.policy)
            loaded = {(f"{options.algo}@{e.label}" if e.label else options.algo):
                      controllers.make(options.algo, path=e.path) for e in entries}
            self._loaded[key] = {"entries": entries, "loaded": loaded}
        return self._loaded[key]["entries"], self._loaded[key]["loaded"]

    def _by_set(self, options: argparse.Namespace) -> dict[str, list]:
        from experiments.studies.learned.study import BASELINES, learned_trials

        entries, _ = self._policies(options)
        return learned_trials(options.algo, self._localizers(options), BASELINES, options.reps, options.seed,
                              options.quick, options.set or list(DEFAULT_SETS), entries, options.families)

    @staticmethod
    def _localizers(options: argparse.Namespace) -> list[str]:
        return list(options.localizer) or ["oracle", "gr"]

    def trials(self, options: argparse.Namespace) -> list:
        return [spec for specs in self._by_set(options).values() for spec in specs]

    def config(self, options: argparse.Namespace) -> dict:
        from experiments.studies.learned.study import BASELINES

        _, loaded = self._policies(options)
        return {"algo": options.algo,
                "policies": {m: {"path": str(p.path), "config": p.config} for m, p in loaded.items()},
                "reps": options.reps, "base_seed": options.seed, "quick": options.quick,
                "localizers": self._localizers(options), "baselines": list(BASELINES),
                "sets": list(options.set or DEFAULT_SETS),
                "families": None if options.families is None else list(options.families)}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        import pandas as pd

        from experiments.runner.files import write_atomic, write_json
        from experiments.runner.outputs import TRAJECTORIES_CSV
        from experiments.runner.provenance import manifest
        from experiments.studies.learned.policy_record import predict_ms, training_record
        from experiments.studies.learned.study import (
            learned_figure,
            learned_markdown,
            learned_table,
            path_lengths,
            policies_markdown,
            table_rows,
        )
        from experiments.studies.parts import summarize_parts

        _, loaded = self._policies(options)
        localizers = self._localizers(options)
        ref = "gr" if "gr" in localizers else localizers[0]
        summarize_parts(trials, out, method=f"{ref}/{next(iter(loaded))}", baseline=ref, timing=timing)
        set_of = {spec.trial_id: name for name, specs in self._by_set(options).items() for spec in specs}
        trials = pd.read_csv(out / "trials.csv")
        trials["path_length_m"] = trials["trial_id"].map(path_lengths(pd.read_csv(out / TRAJECTORIES_CSV)))
        table = learned_table(trials, set_of)
        described = {m: {"path": str(p.path), "observation": p.observation_mode, "training": training_record(p),
                         "predict_ms": predict_ms(p)} for m, p in loaded.items()}
        config = self.config(options)
        write_json(out / "learned.json", manifest(study="learned", table=table, policy_records=described, **config))
        markdown = learned_markdown(table) + "\n" + policies_markdown(described)
        write_atomic(out / "learned.md", markdown)
        write_atomic(out / "learned.csv", pd.DataFrame(table_rows(table)).to_csv(index=False))
        learned_figure(table, out / "figures_learned" / "learned.png")
        return {"table": table, "markdown": markdown}

    def headline(self, summary: dict) -> str:
        return summary["markdown"]

    def report(self, doc, out: Path) -> None:
        from experiments.reporting.report import protocol_sections

        protocol_sections(doc, out)
