"""Running a trial list into a results folder: resumable, parallel, interruptible.

`run_trials` runs every spec not saved yet on a backend (`experiments.runner.backends`) through
one loop, `drive`: keep up to two units of work per worker in flight, save each record in the
driver as it arrives, stop within a poll period of a SIGINT. `run_recorded` adds the study
record (`experiments.runner.manifest`): refuse a folder of another study, extend one whose saved
trials the new list contains, hold the folder's lock, and time every run.

Ctrl-C (SIGINT, to this process or its whole process group) stops a run within a fraction of a
second: the workers ignore it, the driver cancels the queued trials, ends the workers and raises
`StudyInterrupted` with the number saved; the same call resumes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from experiments.runner.backends import Backend, make_backend
from experiments.runner.files import write_json
from experiments.runner.interrupts import SigintGuard
from experiments.runner.manifest import check_resumable, study_record
from experiments.runner.outputs import MANIFEST_JSON
from experiments.runner.provenance import manifest
from experiments.runner.spec import TrialSpec, spec_record
from experiments.runner.store import pending_trials, save_trial, write_tables
from experiments.runner.trial import run_one

POLL_S = 0.2  # how often the driver looks at a SIGINT while it waits for results


class StudyInterrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) stopped `run_trials`: ``saved`` of ``total`` trials are saved in ``out``,
    complete; the others are not. Running the same trial list into ``out`` again resumes."""

    def __init__(self, saved: int, total: int, out: str | Path):
        self.saved, self.total, self.out = saved, total, Path(out)
        super().__init__(self.message)

    @property
    def message(self) -> str:
        return f"{self.saved}/{self.total} trials saved in {self.out}; re-run the same command to resume"


def batches(items: Sequence, size: int) -> list[list]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def drive(backend: Backend, todo: Sequence[TrialSpec], jobs: int, save: Callable[[dict], None],
          guard: SigintGuard) -> None:
    """Run ``todo`` on ``backend``: at most two units of work per worker in flight, each record
    saved (``save``) as its unit finishes; on a SIGINT (``guard.requested``) or an error, cancel
    what is in flight, release the workers and raise."""
    workers = backend.start(min(jobs, len(todo)))
    queue = iter(batches(todo, backend.batch_size(len(todo), workers)))
    running: set = set()

    def fill() -> None:
        while len(running) < 2 * workers:
            batch = next(queue, None)
            if batch is None:
                return
            running.add(backend.submit(batch))

    try:
        fill()
        while running:
            for handle in backend.wait(running, POLL_S):
                running.discard(handle)
                try:
                    records = backend.result(handle)
                except Exception:
                    if guard.requested:  # the worker got the process group's SIGINT too
                        raise KeyboardInterrupt from None
                    raise
                for record in records:
                    save(record)
            if guard.requested:
                raise KeyboardInterrupt
            fill()
    except BaseException:
        backend.cancel(running)
        raise
    finally:
        backend.close()


def _progress(total: int, done: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, desc="trials", unit="trial", disable=not enabled, leave=False)


def run_trials(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, progress: bool = True,
               backend: str = "local", address: str | None = None) -> pd.DataFrame:
    """Run every spec not finished yet in ``out``; rebuild and return the trials table.

    ``backend`` "local": ``jobs`` worker processes on this machine (one job: in this process);
    "ray": Ray tasks on a local instance of ``jobs`` CPUs, or on the cluster at ``address``. Either
    way the driver saves each record, and the rows are the same. SIGINT (Ctrl-C) stops the run once
    the trials at hand are saved (`experiments.runner.interrupts.SigintGuard`), with StudyInterrupted.
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be an int >= 1, got {jobs!r}")
    runner = make_backend(backend, address)
    out = Path(out)
    todo = pending_trials(specs, out)
    saved, bar = len(specs) - len(todo), None

    def save(record: dict) -> None:
        nonlocal saved, bar
        save_trial(out, record)
        saved += 1
        if bar is None:  # made once a trial is back, after the workers are forked: no thread to fork
            bar = _progress(len(specs), saved - 1, progress)
        bar.update(1)

    serial = backend == "local" and (jobs == 1 or len(todo) <= 1)
    try:
        with SigintGuard() as guard:
            if serial:
                for spec in todo:
                    record = run_one(spec)
                    with guard.deferred():
                        save(record)
            elif todo:
                drive(runner, todo, jobs, save, guard)
    except KeyboardInterrupt:
        raise StudyInterrupted(saved, len(specs), out) from None
    finally:
        if bar is not None:
            bar.close()
    return write_tables(out, [s.trial_id for s in specs])


def run_recorded(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, *, name: str, config: dict,
                 progress: bool = True, backend: str = "local", address: str | None = None,
                 prepare: Callable[[], object] | None = None) -> tuple[pd.DataFrame, dict]:
    """Run ``specs`` into ``out`` (resuming what is saved there), keeping ``out/manifest.json``;
    return the trials table and this study's timing.

    ``out`` must be new, hold the same study (same ``name``, ``config`` and trial list, seeds
    included) or a part of it (an extension: every saved trial is in ``specs``), else ValueError
    naming what differs (`experiments.runner.store.clear_results` starts over). The caller holds
    ``out``'s lock (`experiments.runner.manifest.folder_lock`). The git commit is recorded per run,
    not compared: a resumed study lists every commit it ran on. ``backend`` and ``address`` are
    recorded per run, not compared, since they change no result. ``prepare`` (e.g. compiling
    kernels) runs once the folder is accepted and before the timer, when there are trials to run.

    The timing holds ``wall_time_s`` (the trials' wall time summed over every run of this study),
    ``wall_time_this_run_s``, ``trials_run_this_run``, ``study_trials`` and ``runs``.
    """
    out = Path(out)
    make_backend(backend, address)  # refuse a bad backend before the folder is touched
    study = study_record(name, config, [spec_record(asdict(s)) for s in specs])
    previous, extended_from = check_resumable(out, study)
    runs = list((previous or {}).get("runs", []))
    todo = len(pending_trials(specs, out))
    this_run = {"started": datetime.now(UTC).isoformat(timespec="seconds"), "jobs": jobs, "backend": backend,
                "trials_to_run": todo, "trials_run": 0, "wall_time_s": 0.0, "status": "running"}
    if extended_from is not None:
        this_run["extended_from"] = extended_from
        print(f"note: extending the study in {out} from {extended_from} to {len(specs)} trials; the saved "
              "ones are kept", file=sys.stderr)
    record = manifest(**study, n_trials=len(specs), runs=[*runs, this_run])
    this_run["git_commit"] = record["git_commit"]
    commits = sorted({r.get("git_commit") for r in runs if r.get("trials_run")} - {record["git_commit"]})
    if todo and commits:
        print(f"note: {out} holds trials run at commit {', '.join(commits)}; this run is at "
              f"{record['git_commit']} (every run is listed in {MANIFEST_JSON})", file=sys.stderr)

    def save_manifest(status: str, ran: int, wall: float) -> None:
        this_run.update(status=status, trials_run=ran, wall_time_s=wall)
        record["wall_time_s"] = sum(float(r.get("wall_time_s") or 0.0) for r in record["runs"])
        write_json(out / MANIFEST_JSON, record)

    if todo and prepare is not None:
        prepare()
    save_manifest("running", 0, 0.0)
    start = time.perf_counter()
    try:
        trials = run_trials(specs, out, jobs=jobs, progress=progress, backend=backend, address=address)
    except StudyInterrupted as stop:
        save_manifest("interrupted", stop.saved - (len(specs) - todo), time.perf_counter() - start)
        raise
    except BaseException:
        save_manifest("failed", len(specs) - len(pending_trials(specs, out)) - (len(specs) - todo),
                      time.perf_counter() - start)
        raise
    wall_s = time.perf_counter() - start
    save_manifest("done", todo, wall_s)
    return trials, {"wall_time_s": record["wall_time_s"], "wall_time_this_run_s": wall_s,
                    "trials_run_this_run": todo, "study_trials": len(specs), "runs": len(record["runs"])}
