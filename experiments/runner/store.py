"""A study's results folder: one file per finished trial, the tables rebuilt from them, and the
files a study writes.

Each finished trial is written atomically to ``DIR/trials/<trial_id>.json`` (its spec, its row
and its trajectory); a re-run skips trials whose file exists (refusing one saved from another
spec), so an interrupted study resumes where it stopped and never reads a half-written file.
``trials.csv`` and ``trajectories.csv`` are rebuilt, atomically, from those files, sorted by trial
id, so a serial run and a parallel run write the same bytes (except the wall-clock column
``loc_ms_median``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import pandas as pd

from experiments.runner.files import write_atomic
from experiments.runner.outputs import MANIFEST_JSON, TRAJECTORIES_CSV, TRIALS_CSV, TRIALS_DIR, Output
from experiments.runner.spec import TrialSpec, spec_record
from experiments.runner.trial import TRAJECTORY_COLUMNS, TRIAL_COLUMNS


def trial_path(out: Path, trial_id: str) -> Path:
    return out / TRIALS_DIR / f"{trial_id}.json"


def save_trial(out: Path, record: dict) -> None:
    write_atomic(trial_path(out, record["row"]["trial_id"]), json.dumps(record, allow_nan=True))


def pending_trials(specs: Sequence[TrialSpec], out: str | Path) -> list[TrialSpec]:
    """The specs without a saved trial in ``out``.

    Raises ValueError if a saved trial of the same id was made from another spec (another seed,
    start offset or policy): ``out`` then holds another study, and resuming would mix the two."""
    out = Path(out)
    todo = []
    for spec in specs:
        path = trial_path(out, spec.trial_id)
        if not path.exists():
            todo.append(spec)
            continue
        saved, wanted = spec_record(json.loads(path.read_text()).get("spec") or {}), spec_record(spec)
        if saved != wanted:
            differs = sorted(k for k in {**wanted, **saved} if saved.get(k) != wanted.get(k))
            raise ValueError(f"{path} was made for another trial ({', '.join(differs)} differ); "
                             "use another output folder, or delete its trials to start over")
    return todo


def saved_trials(out: str | Path) -> tuple[int, int]:
    """(saved, total) trials of the study recorded in ``out/manifest.json``; (0, 0) without one."""
    out = Path(out)
    try:
        trials = json.loads((out / MANIFEST_JSON).read_text())["trials"]
    except (OSError, ValueError, KeyError):
        return 0, 0
    ids = [TrialSpec(**t).trial_id for t in trials]
    return sum(trial_path(out, i).is_file() for i in ids), len(ids)


def load_records(out: Path, trial_ids: Sequence[str]) -> list[dict]:
    return [json.loads(trial_path(out, t).read_text()) for t in sorted(trial_ids)]


def write_tables(out: str | Path, trial_ids: Sequence[str]) -> pd.DataFrame:
    """trials.csv and trajectories.csv from the per-trial files, sorted by trial id."""
    out = Path(out)
    records = load_records(out, trial_ids)
    extra = list(dict.fromkeys(k for r in records for k in r["row"] if k not in TRIAL_COLUMNS))  # DOCKING_COLUMNS
    trials = pd.DataFrame([r["row"] for r in records], columns=TRIAL_COLUMNS + extra)
    frames = []
    for r in records:
        traj = pd.DataFrame(r["trajectory"])
        for key in ("trial_id", "scenario", "localizer", "controller"):
            traj[key] = r["row"][key]
        frames.append(traj)
    trajectories = pd.concat(frames, ignore_index=True)[TRAJECTORY_COLUMNS] if frames else \
        pd.DataFrame(columns=TRAJECTORY_COLUMNS)
    write_atomic(out / TRIALS_CSV, trials.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / TRAJECTORIES_CSV, trajectories.to_csv(index=False, float_format="%.6g"))
    return trials


def written_outputs(out: str | Path, outputs: Iterable[Output]) -> list[str]:
    """The names of ``outputs`` present in ``out``, in their order (folders as ``name/``)."""
    out, names = Path(out), []
    for output in outputs:
        for path in sorted(out.glob(output.pattern)):
            name = path.relative_to(out).parts[0] + ("/" if path.parent != out else "")
            if name not in names:
                names.append(name)
    return names


def clear_results(out: str | Path, outputs: Iterable[Output]) -> int:
    """Delete the files of ``outputs`` in ``out`` and the temporary files `write_atomic` may have
    left beside them (nothing else; folders left empty go too); returns how many. ``cartdock STUDY
    --force`` calls it with the study's outputs to start the study over."""
    out, removed = Path(out), 0
    patterns = [o.pattern for o in outputs]
    patterns += sorted({str(Path(p).parent / ".*.tmp") for p in patterns})
    for pattern in patterns:
        for path in out.glob(pattern):
            if path.is_file():
                path.unlink()
                removed += 1
                if path.parent != out and not any(path.parent.iterdir()):
                    path.parent.rmdir()
    return removed
