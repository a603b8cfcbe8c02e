"""The paper's study end to end: trials -> summary.json -> figures -> report.

``run_study`` is shared by ``cartdock paper`` (GR vs CL, paper V-A) and ``cartdock filters``
(raw vs EKF/UKF-filtered estimates): both run a trial list, analyse each condition separately
and write the same kind of results folder.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from dock_env import PAPER_SCENARIOS, CartSpec, LidarSpec, RobotSpec, TaskSpec
from experiments import report, stats
from experiments.backends import check_backend
from experiments.figures import write_figures
from experiments.filter_study import filter_table, plot_filter_study
from experiments.io import (
    MANIFEST_JSON,
    TRAJECTORIES_CSV,
    TRIALS_DIR,
    manifest,
    write_atomic,
    write_json,
)
from experiments.protocol import (
    HARD_LIDAR,
    HARD_OFFSET_LIMITS,
    StudyInterrupted,
    TrialSpec,
    build_trials,
    pending_trials,
    run_trials,
    spec_record,
)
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


def saved_trials(out: str | Path) -> tuple[int, int]:
    """(saved, total) trials of the study recorded in ``out/manifest.json``; (0, 0) without one."""
    out = Path(out)
    try:
        trials = json.loads((out / MANIFEST_JSON).read_text())["trials"]
    except (OSError, ValueError, KeyError):
        return 0, 0
    ids = [TrialSpec(**t).trial_id for t in trials]
    return sum((out / TRIALS_DIR / f"{i}.json").is_file() for i in ids), len(ids)


def _plain(obj):
    """``obj`` as JSON gives it back (tuples -> lists, numbers and strings as stored)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def _fingerprint(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]


def _flat(obj, prefix: str = "") -> dict:
    if isinstance(obj, dict) and obj:
        return {k: v for key, value in obj.items() for k, v in _flat(value, f"{prefix}{key}.").items()}
    return {prefix[:-1]: obj}


def _differences(before: dict, now: dict) -> list[str]:
    """What differs between two study records {study, config, trials}, in words."""
    if before.get("study") != now["study"]:
        return [f"study {before.get('study')} -> {now['study']}"]
    old, new = _flat(before.get("config") or {}), _flat(now["config"])
    out = [f"{key} {old.get(key, '(none)')} -> {new.get(key, '(none)')}" for key in sorted({*old, *new})
           if old.get(key) != new.get(key)]
    if out or before.get("trials") == now["trials"]:
        return out
    new_ids = {json.dumps(t, sort_keys=True) for t in now["trials"]}
    old_ids = {json.dumps(t, sort_keys=True) for t in before.get("trials", [])}
    return [f"trial list {len(old_ids)} -> {len(new_ids)} trials ({len(new_ids - old_ids)} not in the saved list, "
            f"{len(old_ids - new_ids)} saved ones not in the new one)"]


def _check_resumable(out: Path, record: dict) -> dict | None:
    """The manifest already in ``out`` if it was made by the same study (same fingerprint), None
    for a new folder; else ValueError naming what differs."""
    for folder in (out, *out.parents):
        if folder.exists():
            if not folder.is_dir():
                raise NotADirectoryError(f"{folder} is not a directory (out: {out})")
            break
    path = out / MANIFEST_JSON
    if not path.is_file():
        saved = list((out / TRIALS_DIR).glob("*.json"))
        if saved:
            raise ValueError(f"{out} holds {len(saved)} saved trials but no {MANIFEST_JSON}, so how they were made "
                             "is unknown; use another --out, or --force to delete them and start over")
        return None
    previous = json.loads(path.read_text())
    before = {k: previous.get(k) for k in ("study", "config", "trials")}
    before["trials"] = [spec_record(t) for t in before["trials"] or []]
    if _fingerprint(_plain(before)) != record["fingerprint"]:
        differs = _differences(_plain(before), record)
        raise ValueError(f"{out} holds a study made differently ({'; '.join(differs[:4])}"
                         f"{'; ...' if len(differs) > 4 else ''}); re-run with its settings to resume, use another "
                         "--out, or --force to delete its results and start over")
    return previous


def run_recorded(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, *, name: str, config: dict,
                 progress: bool = True, backend: str = "local", address: str | None = None
                 ) -> tuple[pd.DataFrame, dict]:
    """Run ``specs`` into ``out`` (resuming what is saved there), keeping ``out/manifest.json``;
    return the trials table and this study's timing.

    ``out`` must be new or hold the same study: same ``name``, ``config`` and trial list (seeds
    included), else ValueError naming what differs (`clear_results` starts over). The git commit
    is recorded per run, not compared: a resumed study lists every commit it ran on. ``backend``
    and ``address`` choose where the trials run (`experiments.protocol.run_trials`); they are
    recorded per run, not compared, since they change no result.

    The timing holds ``wall_time_s`` (the trials' wall time summed over every run of this study),
    ``wall_time_this_run_s``, ``trials_run_this_run``, ``study_trials`` and ``runs``.
    """
    out = Path(out)
    check_backend(backend, address)
    study = _plain({"study": name, "config": config, "trials": [asdict(s) for s in specs]})
    study["trials"] = [spec_record(t) for t in study["trials"]]
    study["fingerprint"] = _fingerprint({k: study[k] for k in ("study", "config", "trials")})
    previous = _check_resumable(out, study)
    runs = list((previous or {}).get("runs", []))
    todo = len(pending_trials(specs, out))
    this_run = {"started": datetime.now(UTC).isoformat(timespec="seconds"), "jobs": jobs, "backend": backend,
                "trials_to_run": todo, "trials_run": 0, "wall_time_s": 0.0, "status": "running"}
    record = manifest(**study, n_trials=len(specs), runs=[*runs, this_run])
    this_run["git_commit"] = record["git_commit"]
    commits = sorted({r.get("git_commit") for r in runs if r.get("trials_run")} - {record["git_commit"]})
    if todo and commits:
        print(f"note: {out} holds trials run at commit {', '.join(commits)}; this run is at {record['git_commit']} "
              f"(every run is listed in {MANIFEST_JSON})", file=sys.stderr)

    def save_manifest(status: str, ran: int, wall: float) -> None:
        this_run.update(status=status, trials_run=ran, wall_time_s=wall)
        record["wall_time_s"] = sum(float(r.get("wall_time_s") or 0.0) for r in record["runs"])
        write_json(out / MANIFEST_JSON, record)

    save_manifest("running", 0, 0.0)
    start = time.perf_counter()
    try:
        trials = run_trials(specs, out, jobs=jobs, progress=progress, backend=backend, address=address)
    except StudyInterrupted as stop:
        save_manifest("interrupted", stop.saved - (len(specs) - todo), time.perf_counter() - start)
        raise
    wall_s = time.perf_counter() - start
    save_manifest("done", todo, wall_s)
    return trials, {"wall_time_s": record["wall_time_s"], "wall_time_this_run_s": wall_s,
                    "trials_run_this_run": todo, "study_trials": len(specs), "runs": len(record["runs"])}


def run_study(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, *, name: str, method: str,
              baseline: str, config: dict, progress: bool = True, backend: str = "local",
              address: str | None = None,
              split: Callable[[pd.DataFrame], dict[str, pd.DataFrame]] = stats.split_conditions,
              figures: bool = True) -> dict:
    """`run_recorded`, then summary.json, figures/ and report.html per part; return the summaries
    (each carrying the timing of `run_recorded`).

    ``split`` groups the trials into the parts analysed separately (by default their condition):
    part "paper" (or "") writes summary.json and figures/, part NAME summary_NAME.json and
    figures_NAME/ (none with ``figures=False``).
    """
    out = Path(out)
    trials, timing = run_recorded(specs, out, jobs, name=name, config=config, progress=progress, backend=backend,
                                  address=address)
    trajectories = pd.read_csv(out / TRAJECTORIES_CSV) if figures else None
    summaries = {}
    for condition, rows in split(trials).items():
        summary = stats.summarize(rows, method=method, baseline=baseline)
        summary.update(timing)
        suffix = "" if condition in ("", "paper") else f"_{condition}"
        stats.write_summary_json(summary, out / f"summary{suffix}.json")
        if figures and trajectories is not None:
            traj = trajectories[trajectories["trial_id"].isin(rows["trial_id"])]
            write_figures(rows, out / f"figures{suffix}", summary=summary, trajectories=traj)
        summaries[condition or "paper"] = summary
    report.write_report(out)
    return summaries


def run_paper(out: str | Path, reps: int = 3, jobs: int = 1, localizers: Sequence[str] = (),
              controllers: Sequence[str] = (), base_seed: int = 0, quick: bool = False,
              progress: bool = True, backend: str = "local", address: str | None = None) -> dict:
    specs = paper_trials(reps, localizers, controllers, base_seed, quick)
    config = {"reps": reps, "base_seed": base_seed, "quick": quick, "cart": asdict(CartSpec()),
              "robot": asdict(RobotSpec()), "lidar": asdict(LidarSpec()), "task": asdict(TaskSpec())}
    summary = run_study(specs, out, jobs, name="paper", method="gr", baseline="cl", config=config,
                        progress=progress, backend=backend, address=address)["paper"]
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
                progress: bool = True, backend: str = "local", address: str | None = None) -> pd.DataFrame:
    """The filter study; writes filters.csv and figures/filters.png beside the usual files and
    returns the table of `experiments.filter_study`."""
    out = Path(out)
    config = {"reps": reps, "base_seed": base_seed, "quick": quick, "hard_lidar": HARD_LIDAR,
              "hard_offset_limits": HARD_OFFSET_LIMITS}
    run_study(filters_trials(reps, base_seed, quick), out, jobs, name="filters", method="gr/pid+ekf",
              baseline="gr", config=config, progress=progress, backend=backend, address=address)
    table = filter_table(pd.read_csv(out / "trials.csv"))
    write_atomic(out / "filters.csv", table.to_csv(index=False, float_format="%.6g"))
    plot_filter_study(table, out / "figures" / "filters.png")
    report.write_report(out)
    return table
