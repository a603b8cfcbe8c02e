"""A results folder's study record (``DIR/manifest.json``): which study made it, with which
configuration and trial list, and every run; whether a new run may resume or extend it; and the
lock that keeps two runs out of one folder.

Resuming: a folder may take a run of the same study with the same configuration (seeds
included). It may also be **extended**: when the new trial list contains every saved one (more
localizers, controllers or repetitions), the saved trials are kept, only the new ones run, and
the run records ``extended_from`` (the trial count before). Keys of the configuration that only
shape the trial list (`TRIAL_LIST_KEYS`: ``reps``, ``quick``) may change in an extension; any
other change, or a trial list that drops a saved trial, is refused with what differs.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import socket
import sys
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

from experiments.runner.outputs import MANIFEST_JSON, TRIALS_DIR
from experiments.runner.spec import spec_record

LOCK_FILE = ".lock"
#: Configuration keys that choose how many trials run, not how one runs: they may grow in an extension.
TRIAL_LIST_KEYS = ("reps", "quick")


def plain(obj):
    """``obj`` as JSON gives it back (tuples -> lists, numbers and strings as stored)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def fingerprint(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]


def _flat(obj, prefix: str = "") -> dict:
    if isinstance(obj, dict) and obj:
        return {k: v for key, value in obj.items() for k, v in _flat(value, f"{prefix}{key}.").items()}
    return {prefix[:-1]: obj}


def _config_differences(before: dict, now: dict, ignore: tuple[str, ...] = ()) -> list[str]:
    old, new = _flat(before or {}), _flat(now)
    return [f"{key} {old.get(key, '(none)')} -> {new.get(key, '(none)')}" for key in sorted({*old, *new})
            if old.get(key) != new.get(key) and key.split(".")[0] not in ignore]


def _trial_keys(trials: list[dict]) -> set[str]:
    return {json.dumps(t, sort_keys=True) for t in trials}


def study_record(name: str, config: dict, trials: list[dict]) -> dict:
    """{study, config, trials, fingerprint}: what names a study in its manifest (``trials`` as
    `spec_record` gives them)."""
    record = plain({"study": name, "config": config, "trials": trials})
    record["fingerprint"] = fingerprint({k: record[k] for k in ("study", "config", "trials")})
    return record


def check_resumable(out: Path, record: dict) -> tuple[dict | None, int | None]:
    """(the manifest already in ``out`` or None for a new folder, the saved trial count if this run
    extends it else None). ValueError naming what differs for a folder of another study, another
    configuration or a trial list that drops saved trials."""
    check_folder(out)
    path = out / MANIFEST_JSON
    if not path.is_file():
        saved = list((out / TRIALS_DIR).glob("*.json"))
        if saved:
            raise ValueError(f"{out} holds {len(saved)} saved trials but no {MANIFEST_JSON}, so how they were made "
                             "is unknown; use another --out, or --force to delete them and start over")
        return None, None
    previous = json.loads(path.read_text())
    before = plain({k: previous.get(k) for k in ("study", "config", "trials")})
    before["trials"] = [spec_record(t) for t in before["trials"] or []]
    if fingerprint(before) == record["fingerprint"]:
        return previous, None
    if before["study"] != record["study"]:
        differs = [f"study {before['study']} -> {record['study']}"]
    else:
        differs = _config_differences(before["config"], record["config"], ignore=TRIAL_LIST_KEYS)
        old, new = _trial_keys(before["trials"]), _trial_keys(record["trials"])
        if not differs and old <= new:
            return previous, len(old)
        if not differs:
            differs = [f"trial list {len(old)} -> {len(new)} trials ({len(old - new)} saved ones not in the new "
                       "list: an extension keeps every saved trial)"]
    raise ValueError(f"{out} holds a study made differently ({'; '.join(differs[:4])}"
                     f"{'; ...' if len(differs) > 4 else ''}); re-run with its settings to resume, use another "
                     "--out, or --force to delete its results and start over")


def check_folder(out: Path) -> None:
    """NotADirectoryError naming the first of ``out`` and its parents that exists and is not a folder."""
    for folder in (out, *out.parents):
        if folder.exists():
            if not folder.is_dir():
                raise NotADirectoryError(f"{folder} is not a directory (out: {out})")
            break


@contextlib.contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` while a run writes into ``out``: a second run into the same folder is
    refused (ValueError naming the holder) instead of running the same trials twice.

    The lock is an ``flock`` on the open file, so the kernel releases it however this process ends
    (return, exception, Ctrl-C, ``kill``, even ``kill -9``); the file itself stays, naming the last
    holder."""
    out = Path(out)
    check_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            raise ValueError(f"{out} is in use by {holder}; wait for it to finish, or use another --out") from None
        holder = (f"pid {os.getpid()} on {socket.gethostname()} ({' '.join([Path(sys.argv[0]).name, *sys.argv[1:3]])}, "
                  f"started {datetime.now(UTC).isoformat(timespec='seconds')})")
        os.ftruncate(fd, 0)
        os.pwrite(fd, holder.encode(), 0)
        yield
    finally:
        os.close(fd)
