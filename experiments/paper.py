"""The paper's study end to end: trials -> summary.json -> figures -> report.

``run_study`` is shared by ``cartdock paper`` (GR vs CL, paper V-A) and ``cartdock filters``
(raw vs EKF/UKF-filtered estimates): both run a trial list, analyse each condition separately
and write the same kind of results folder.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from dock_env import PAPER_SCENARIOS, CartSpec, LidarSpec, RobotSpec, TaskSpec
from experiments import figures, report, stats
from experiments.filter_study import filter_table, plot_filter_study
from experiments.io import manifest, write_atomic, write_json
from experiments.protocol import HARD_LIDAR, HARD_OFFSET_LIMITS, TrialSpec, build_trials, run_trials
from experiments.snapshots import plot_recognition


def _unique(names: Sequence[str]) -> list[str]:
    return list(dict.fromkeys(names))


def paper_trials(reps: int = 3, localizers: Sequence[str] = (), controllers: Sequence[str] = (),
                 base_seed: int = 0, quick: bool = False) -> list[TrialSpec]:
    """GR and CL (plus extra localizers) x PID (plus extra controllers) on the 72-trial protocol.

    ``quick``: one start offset (+50 mm, +10 deg) and two repetitions, for CI.
    """
    return build_trials(localizers=_unique(["gr", "cl", *localizers]),
                        controllers_=_unique(["pid", *controllers]), scenarios=PAPER_SCENARIOS,
                        reps=2 if quick else reps, base_seed=base_seed, starts=1 if quick else None)


def run_study(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, *, name: str, method: str,
              baseline: str, config: dict, progress: bool = True) -> dict:
    """Run ``specs`` into ``out`` and write summary.json, figures/ and report.html; return the summaries."""
    out = Path(out)
    start = time.perf_counter()
    write_json(out / "manifest.json", manifest(study=name, n_trials=len(specs), jobs=jobs, config=config,
                                               trials=[asdict(s) for s in specs]))
    trials = run_trials(specs, out, jobs=jobs, progress=progress)
    wall_s = time.perf_counter() - start
    trajectories = pd.read_csv(out / "trajectories.csv")
    summaries = {}
    for condition, rows in stats.split_conditions(trials).items():
        summary = stats.summarize(rows, method=method, baseline=baseline)
        summary["wall_time_s"] = wall_s
        suffix = "" if condition in ("", "paper") else f"_{condition}"
        stats.write_summary_json(summary, out / f"summary{suffix}.json")
        traj = trajectories[trajectories["trial_id"].isin(rows["trial_id"])]
        figures.write_figures(rows, out / f"figures{suffix}", summary=summary, trajectories=traj)
        summaries[condition or "paper"] = summary
    report.write_report(out)
    return summaries


def run_paper(out: str | Path, reps: int = 3, jobs: int = 1, localizers: Sequence[str] = (),
              controllers: Sequence[str] = (), base_seed: int = 0, quick: bool = False,
              progress: bool = True) -> dict:
    specs = paper_trials(reps, localizers, controllers, base_seed, quick)
    config = {"reps": reps, "base_seed": base_seed, "quick": quick, "cart": asdict(CartSpec()),
              "robot": asdict(RobotSpec()), "lidar": asdict(LidarSpec()), "task": asdict(TaskSpec())}
    summary = run_study(specs, out, jobs, name="paper", method="gr", baseline="cl", config=config,
                        progress=progress)["paper"]
    plot_recognition(Path(out) / "figures" / "recognition.png", seed=base_seed)
    report.write_report(out)
    return summary


FILTER_LOCALIZERS = ("gr", "gr_faithful", "cl")


def filters_trials(reps: int = 3, base_seed: int = 0, quick: bool = False) -> list[TrialSpec]:
    """Raw vs EKF vs UKF with GR, the paper's GR and CL, on the paper protocol and on the harder set."""
    ctrls = ["pid", "pid+ekf", "pid+ukf"]
    paper = build_trials(localizers=FILTER_LOCALIZERS, controllers_=ctrls, reps=2 if quick else reps,
                         base_seed=base_seed, starts=1 if quick else None)
    hard = build_trials(localizers=FILTER_LOCALIZERS, controllers_=ctrls, scenarios=(*PAPER_SCENARIOS, "random"),
                        reps=1 if quick else reps, base_seed=base_seed, condition="hard", starts=1 if quick else 3)
    return paper + hard


def run_filters(out: str | Path, reps: int = 3, jobs: int = 1, base_seed: int = 0, quick: bool = False,
                progress: bool = True) -> pd.DataFrame:
    """The filter study; writes filters.csv and figures/filters.png beside the usual files and
    returns the table of `experiments.filter_study`."""
    out = Path(out)
    config = {"reps": reps, "base_seed": base_seed, "quick": quick, "hard_lidar": HARD_LIDAR,
              "hard_offset_limits": HARD_OFFSET_LIMITS}
    run_study(filters_trials(reps, base_seed, quick), out, jobs, name="filters", method="gr/pid+ekf",
              baseline="gr", config=config, progress=progress)
    table = filter_table(pd.read_csv(out / "trials.csv"))
    write_atomic(out / "filters.csv", table.to_csv(index=False, float_format="%.6g"))
    plot_filter_study(table, out / "figures" / "filters.png")
    report.write_report(out)
    return table
