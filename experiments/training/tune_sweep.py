"""``cartdock train --tune``: SB3 training over seeds and hyper-parameters with Ray Tune.

    cartdock train --tune --space space.json --timesteps 20000 --eval-freq 5000 --jobs 2 --out DIR

One Tune trial is one `train` of one `TrainConfig`: the ``cartdock train`` options given beside
``--tune`` with the trial's values from the search space (`tune_space`) on top. Trials run
``--jobs`` at a time, each on ``torch_threads`` (default 1) CPUs of a local Ray instance
(``num_cpus = jobs x torch_threads``, the object store of `ray_backend`) or of the cluster at
``--address``. Each reports its evaluations with a policy checkpoint (`tune_trial`).

Ranking: the trials that finished, by their last evaluation's ``--metric`` (eval_success_rate by
default, the share of the ``eval_episodes`` that docked), ties broken by the other of
eval_success_rate / eval_mean_reward, then by trial id (the first wins, in a run and in its restore
alike); the last evaluation, not the best one, so the winner is not the luckiest of many noisy
evaluations. The policy written is the one that evaluation measured.

Files in DIR (`TUNE_OUTPUTS`):

- ``tune.json``: the request (space, base config, metric) and, once done, the outcome (trials,
  errors, the best trial), the wall time and the package versions;
- ``tune_trials.csv``: one row per trial: its values, last metrics, reports, rank, status;
- ``best_policy.zip``, ``.json``, ``.vecnormalize.pkl``: the winner in the project's policy format
  (``controllers.make("ppo", path="DIR/best_policy")``); the JSON adds ``tune_sweep`` (metric, rank,
  trials, space) to what `run.save_policy` records (``train_config``: the trial's config; ``tune``:
  its trial id and metrics);
- ``tune/``: Ray Tune's experiment, per-trial results and checkpoints.

Resuming: running the same command into DIR again restores the experiment in ``DIR/tune``
(``Tuner.restore``): finished trials are not run again, unfinished ones go on from their latest
checkpoint, errored ones are retried from theirs. A DIR made with another space, base config or
metric is refused unless ``--force`` deletes it first. On a cluster, DIR must be a folder that every
node reads and writes at the same path (NFS), as Tune's ``storage_path``.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pandas as pd

from dock_env.atomic_files import write_atomic
from experiments.runner.backends.ray_tasks import ray_session
from experiments.runner.files import write_json
from experiments.runner.outputs import Output
from experiments.runner.provenance import manifest
from experiments.runner.run import StudyInterrupted
from experiments.runner.store import clear_results
from experiments.training.config import TrainConfig, train_config_record
from experiments.training.tune_space import SearchSpace
from experiments.training.tune_trial import METRICS, POLICY_STEM, run_trial

EXPERIMENT = "tune"  # Ray Tune's experiment folder in DIR
TUNE_JSON, TRIALS_TABLE, BEST_STEM = "tune.json", "tune_trials.csv", "best_policy"
EVAL_TIMESTEPS = "eval_timesteps"  # the table's name of a trial's timestep count at its last evaluation
RANK_METRICS = ("eval_success_rate", "eval_mean_reward")  # --metric choices; the other breaks ties
TUNE_HINT = "cartdock train --tune needs Ray Tune, which is not installed: pip install -e '.[ray]'"
TUNE_OUTPUTS = (
    Output(TUNE_JSON, "the search space, base config, metric, best trial, wall time"),
    Output(TRIALS_TABLE, "one row per trial: its values, last metrics, rank"),
    Output(f"{BEST_STEM}.*", "the best trial's policy (zip, JSON, VecNormalize pickle)"),
    Output(EXPERIMENT, "Ray Tune's experiment (trial results, checkpoints; what a re-run restores)"),
)


def import_tune():
    """``ray.tune``, or ValueError with the install command."""
    try:
        from ray import tune
    except ImportError:
        raise ValueError(TUNE_HINT) from None
    return tune


def check_base(base: TrainConfig) -> None:
    """What every trial needs of the shared options: evaluations (the metrics) within the run, one process."""
    if not 0 < base.eval_interval <= base.timesteps:
        raise ValueError(f"--tune needs 0 < eval_freq <= timesteps (trials report their evaluations), got "
                         f"eval_freq={base.eval_interval}, timesteps={base.timesteps}")
    if base.vec_env != "dummy":
        raise ValueError("--tune runs each trial's envs in its own process: vec_env must be 'dummy'")


def _start(out: Path, request: dict, force: bool) -> None:
    """Refuse a DIR that holds another sweep (unless ``force``: delete it), then record the request."""
    recorded = out / TUNE_JSON
    if force:
        shutil.rmtree(out / EXPERIMENT, ignore_errors=True)
        clear_results(out, TUNE_OUTPUTS)
    elif recorded.is_file():
        before = json.loads(recorded.read_text())
        if {k: before.get(k) for k in request} != json.loads(json.dumps(request)):
            raise ValueError(f"{out} holds a sweep of another space, config or metric ({recorded}); use another "
                             "--out, or --force to delete it and start over")
    elif (out / EXPERIMENT).exists():
        raise ValueError(f"{out / EXPERIMENT} exists without {recorded}; use another --out, or --force")
    write_json(recorded, manifest(**request, status="running"))


def run_tune(out: str | Path, base: TrainConfig, space: SearchSpace, jobs: int = 2, address: str | None = None,
             metric: str = RANK_METRICS[0], force: bool = False) -> dict:
    """Run (or resume) the sweep into ``out``; returns the tune.json record. StudyInterrupted when
    Tune was stopped (Ctrl-C) before every trial ended."""
    if metric not in RANK_METRICS:
        raise ValueError(f"unknown tune metric {metric!r}; valid: {', '.join(RANK_METRICS)}")
    check_base(base)
    tune = import_tune()
    out = Path(out).resolve()
    request = {"space": space.record(), "base_config": train_config_record(base), "metric": metric}
    _start(out, request, force)
    trainable = tune.with_resources(tune.with_parameters(run_trial, base=base), {"cpu": base.torch_threads})
    experiment = out / EXPERIMENT
    start = time.perf_counter()
    with ray_session(address, jobs * base.torch_threads):
        if tune.Tuner.can_restore(experiment):
            tuner = tune.Tuner.restore(str(experiment), trainable, resume_unfinished=True, resume_errored=True)
        else:
            tuner = tune.Tuner(
                trainable, param_space=space.param_space(),
                tune_config=tune.TuneConfig(metric=metric, mode="max", num_samples=space.samples,
                                            max_concurrent_trials=jobs, reuse_actors=True),
                run_config=tune.RunConfig(name=EXPERIMENT, storage_path=str(out), verbose=1))
        results = tuner.fit()
    wall = time.perf_counter() - start
    ended, total = _ended_trials(tune, experiment)
    if ended < total:
        raise StudyInterrupted(ended, total, out)
    table = trial_table(results, space, metric)
    write_atomic(out / TRIALS_TABLE, table.to_csv(index=False))
    record = {**request, "status": "done", "trials": len(table), "finished": int(results.num_terminated),
              "errors": int(results.num_errors), "wall_time_this_run_s": wall, "jobs": jobs, "address": address}
    finished = table[table["rank"].notna()]
    if len(finished):
        best = finished.sort_values("rank").iloc[0]
        winner = next(r for r in results if _trial_id(r) == best["trial_id"])
        write_best_policy(out, winner, {"metric": metric, "rank_by": list(_rank_by(metric)), "rank": 1,
                                        "trials": len(table), "finished": len(finished), "space": space.record(),
                                        "experiment": str(experiment)})
        record["best"] = {"trial_id": best["trial_id"], "policy": str(out / f"{BEST_STEM}.zip"),
                          **{k: _plain(best[k]) for k in (*space.names, EVAL_TIMESTEPS, *METRICS)}}
    write_json(out / TUNE_JSON, manifest(**record))
    return record


def _ended_trials(tune, experiment: Path) -> tuple[int, int]:
    """(trials terminated or errored, trials) in the experiment state Tune saved on leaving ``fit``
    (the ResultGrid's own trials are all marked terminated once an interrupted run cleans up)."""
    trials = tune.ExperimentAnalysis(str(experiment)).trials
    return sum(t.status in ("TERMINATED", "ERROR") for t in trials), len(trials)


def _rank_by(metric: str) -> tuple[str, ...]:
    return (metric, *(m for m in RANK_METRICS if m != metric))


def _trial_id(result) -> str:
    return str(result.metrics.get("trial_id") or Path(result.path).name)


def _plain(value):
    """A table cell as a JSON value (numpy scalars as Python numbers)."""
    return value.item() if hasattr(value, "item") else value


def _cell(value):
    """A trial's value in the table: lists (net_arch, scenarios) as comma-separated text."""
    return ",".join(map(str, value)) if isinstance(value, list | tuple) else value


def trial_table(results, space: SearchSpace, metric: str) -> pd.DataFrame:
    """One row per trial: id, status, the space's values, the last reported metrics (``eval_timesteps``:
    the timestep count they were measured at), the number of reports, training time, rank (1 = best;
    empty for a trial that did not finish) and error."""
    rows = []
    for result in results:
        last = result.metrics or {}
        rows.append({"trial_id": _trial_id(result), "status": "error" if result.error else "finished",
                     **{name: _cell(result.config.get(name)) for name in space.names},
                     EVAL_TIMESTEPS: last.get("timesteps"), **{m: last.get(m) for m in METRICS},
                     "reports": last.get("training_iteration", 0), "train_time_s": last.get("time_total_s"),
                     "checkpoint": result.checkpoint.path if result.checkpoint else None,
                     "error": str(result.error).splitlines()[0] if result.error else None})
    table = pd.DataFrame(rows).sort_values("trial_id", kind="stable", ignore_index=True)  # ties: first trial wins
    ranked = table[(table["status"] == "finished") & table["checkpoint"].notna()]
    order = ranked.sort_values(list(_rank_by(metric)), ascending=False, kind="stable").index
    table["rank"] = pd.Series(range(1, len(order) + 1), index=order, dtype="Int64")
    return table


def write_best_policy(out: Path, result, sweep: dict) -> Path:
    """Copy the policy of ``result``'s latest checkpoint to DIR/best_policy.*, its JSON with ``sweep`` added."""
    with result.checkpoint.as_directory() as folder:
        source = Path(folder)
        for path in sorted(source.glob(f"{POLICY_STEM}.*")):
            target = out / (BEST_STEM + path.name[len(POLICY_STEM):])
            if path.suffix == ".json":
                write_json(target, {**json.loads(path.read_text()), "tune_sweep": sweep})
            else:
                write_atomic(target, path.read_bytes())
    return out / f"{BEST_STEM}.zip"
