"""``cartdock bench --sweep``: trials per second of a sweep batch on the local pool and on Ray.

Measured on one batch of trials taken evenly from the default envelope grid (every method,
scenario and distance), run from scratch into temporary folders by the local process pool and by a
local Ray instance, both with ``jobs`` workers, in alternation, best of ``repeats`` runs each.
Ray's fixed cost is timed apart: the ``ray.init`` of a new instance plus one trial on each worker
(a worker process starts, imports the project and loads numba's kernels and the policy; a forked
pool worker inherits the driver's imports but loads the rest in its first trial, in every study).

Scaling estimate for N nodes of c CPUs: a trial costs ``cpu_s = jobs / local_rate`` CPU-seconds
here, so N nodes run about ``efficiency x N x c / cpu_s`` trials/s, where ``efficiency`` is the
measured Ray/local ratio once started; the driver saves every record itself, so the rate cannot
pass ``1 / save_s`` (its measured time to write one record) however many nodes join.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from experiments.runner.run import run_trials
from experiments.runner.store import load_records, save_trial
from experiments.studies.sweep.grid import DEFAULT_GRID, load_grid

NODE_COUNTS = (1, 2, 4, 8, 16)


def sample_trials(n: int) -> list:
    trials = load_grid(DEFAULT_GRID).trials()
    step = max(1, len(trials) // n)
    return trials[::step][:n]


def _warm_up(ray, specs, workers: int) -> None:
    """One trial on each worker: the worker process starts, imports the project and loads what a
    trial loads first (numba's compiled kernels, the policy), all part of Ray's fixed cost."""
    from experiments.runner.backends.ray_tasks import run_batch

    task = ray.remote(num_cpus=1)(run_batch)
    ray.get([task.remote([spec]) for spec in specs[:workers]])


def _rate(specs, out: Path, **backend) -> float:
    start = time.perf_counter()
    run_trials(specs, out, jobs=backend.pop("jobs"), progress=False, **backend)
    return len(specs) / (time.perf_counter() - start)


def bench_sweep(n_trials: int = 32, jobs: int = 2, repeats: int = 3, cpus_per_node: int = 8) -> dict:
    """The measures of the module docstring; each backend runs the batch ``repeats`` times, in
    alternation with the other, and keeps its best rate (the run least slowed by other load)."""
    from experiments.runner.backends.ray_tasks import OBJECT_STORE_BYTES, import_ray

    ray = import_ray()
    specs = sample_trials(n_trials)
    local, on_ray = [], []
    with tempfile.TemporaryDirectory() as tmp:
        local.append(_rate(specs, Path(tmp) / "local0", jobs=jobs))
        records = load_records(Path(tmp) / "local0", [s.trial_id for s in specs])
        start = time.perf_counter()
        for record in records:
            save_trial(Path(tmp) / "saves", record)
        save_s = (time.perf_counter() - start) / len(records)
        start = time.perf_counter()
        ray.init(num_cpus=jobs, object_store_memory=OBJECT_STORE_BYTES, include_dashboard=False, log_to_driver=False)
        try:
            _warm_up(ray, specs, jobs)
            startup_s = time.perf_counter() - start
            for k in range(repeats):
                on_ray.append(_rate(specs, Path(tmp) / f"ray{k}", jobs=jobs, backend="ray"))
                if k + 1 < repeats:
                    local.append(_rate(specs, Path(tmp) / f"local{k + 1}", jobs=jobs))
        finally:
            ray.shutdown()
    local_rate, ray_rate = max(local), max(on_ray)
    cpu_s = jobs / local_rate
    efficiency = ray_rate / local_rate
    estimate = {str(n): min(efficiency * n * cpus_per_node / cpu_s, 1 / save_s) for n in NODE_COUNTS}
    return {"trials": len(specs), "jobs": jobs, "repeats": repeats, "local_trials_per_s": local_rate,
            "ray_trials_per_s": ray_rate, "local_runs": local, "ray_runs": on_ray, "ray_over_local": efficiency,
            "ray_startup_s": startup_s, "cpu_s_per_trial": cpu_s, "driver_save_s_per_trial": save_s,
            "cpus_per_node": cpus_per_node, "estimated_trials_per_s_by_nodes": estimate}


def format_sweep_bench(result: dict) -> str:
    r = result
    nodes = ", ".join(f"{n} node{'s' if n != '1' else ''} {v:.0f}/s"
                      for n, v in r["estimated_trials_per_s_by_nodes"].items())
    lines = [f"sweep batch of {r['trials']} trials, {r['jobs']} workers (best of {r['repeats']} runs each):",
             f"  local pool  {r['local_trials_per_s']:.2f} trials/s",
             f"  ray         {r['ray_trials_per_s']:.2f} trials/s once started ({100 * r['ray_over_local']:.0f} % of "
             f"local), start-up {r['ray_startup_s']:.1f} s",
             f"  per trial   {r['cpu_s_per_trial']:.2f} CPU-s; the driver saves one in "
             f"{1000 * r['driver_save_s_per_trial']:.1f} ms",
             f"  estimate with {r['cpus_per_node']} CPUs per node: {nodes}"]
    return "\n".join(lines)
