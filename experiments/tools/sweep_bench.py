"""``cartdock bench --sweep``: trials per second of a sweep batch on the local pool and on Ray,
each run the way a study runs it.

One batch of trials taken evenly from the default envelope grid (every method, scenario and
distance) is run from scratch into temporary folders by `run_trials` with ``jobs`` workers, once
per backend in each of ``repeats`` rounds, the order alternating from round to round (local, ray;
ray, local; ...) so that a change in the machine's other load falls on both alike. Every run starts
and stops its own workers, as a study does: the pool forks ``jobs`` processes; the ray backend
starts a local Ray instance of ``jobs`` CPUs (its daemons, then ``jobs`` worker processes that
import the project) and shuts it down. Figures are medians over the rounds:

    rate_b   = trials / wall time of a run on backend b            (trials/s)
    overhead = rate_local / rate_ray - 1                           (Ray's extra wall time, per unit)

Ray's start-up is timed apart, once: ``ray.init`` of a new instance plus one trial on each worker.
It is paid once per study, so the overhead of a longer study tends to the per-trial part alone.

Scaling estimate for N nodes of c CPUs: a trial costs ``cpu_s = jobs / rate_local`` CPU-seconds
here, so N nodes run about ``N x c / (cpu_s x (1 + overhead))`` trials/s; the driver saves every
record itself, so the rate cannot pass ``1 / save_s`` (its measured time to write one record)
however many nodes join.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from experiments.runner.run import run_trials
from experiments.runner.store import load_records, save_trial
from experiments.studies.sweep.grid import DEFAULT_GRID, load_grid

NODE_COUNTS = (1, 2, 4, 8, 16)
SWEEP_TRIALS = 192  # enough that the start-up is a minor part, as in the 1,260-trial envelope sweep
BACKEND_ORDER = ("local", "ray")


def sample_trials(n: int) -> list:
    trials = load_grid(DEFAULT_GRID).trials()
    step = max(1, len(trials) // n)
    return trials[::step][:n]


def _rate(specs, out: Path, jobs: int, backend: str) -> float:
    start = time.perf_counter()
    run_trials(specs, out, jobs=jobs, progress=False, backend=backend)
    return len(specs) / (time.perf_counter() - start)


def _startup_s(specs, jobs: int) -> float:
    """``ray.init`` of a new local instance plus one trial on each worker (a worker process starts,
    imports the project and loads what a trial loads first: numba's kernels, the policy)."""
    from experiments.runner.backends.ray_tasks import ray_session, run_batch

    start = time.perf_counter()
    with ray_session(None, jobs) as ray:
        task = ray.remote(num_cpus=1)(run_batch)
        ray.get([task.remote([spec]) for spec in specs[:jobs]])
        return time.perf_counter() - start


def bench_sweep(n_trials: int = SWEEP_TRIALS, jobs: int = 2, repeats: int = 3, cpus_per_node: int = 8) -> dict:
    """The measures of the module docstring, over ``repeats`` rounds of one run per backend."""
    specs = sample_trials(n_trials)
    runs: dict[str, list[float]] = {backend: [] for backend in BACKEND_ORDER}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            for backend in BACKEND_ORDER[::1 if k % 2 == 0 else -1]:
                runs[backend].append(_rate(specs, Path(tmp) / f"{backend}{k}", jobs, backend))
        records = load_records(Path(tmp) / "local0", [s.trial_id for s in specs])
        start = time.perf_counter()
        for record in records:
            save_trial(Path(tmp) / "saves", record)
        save_s = (time.perf_counter() - start) / len(records)
    startup_s = _startup_s(specs, jobs)
    local_rate, ray_rate = (statistics.median(runs[backend]) for backend in BACKEND_ORDER)
    overhead = local_rate / ray_rate - 1
    cpu_s = jobs / local_rate
    estimate = {str(n): min(n * cpus_per_node / (cpu_s * (1 + overhead)), 1 / save_s) for n in NODE_COUNTS}
    return {"trials": len(specs), "jobs": jobs, "repeats": repeats, "local_trials_per_s": local_rate,
            "ray_trials_per_s": ray_rate, "local_runs": runs["local"], "ray_runs": runs["ray"],
            "ray_overhead": overhead, "ray_startup_s": startup_s, "cpu_s_per_trial": cpu_s,
            "driver_save_s_per_trial": save_s, "cpus_per_node": cpus_per_node,
            "estimated_trials_per_s_by_nodes": estimate}


def format_sweep_bench(result: dict) -> str:
    r = result
    nodes = ", ".join(f"{n} node{'s' if n != '1' else ''} {v:.0f}/s"
                      for n, v in r["estimated_trials_per_s_by_nodes"].items())
    lines = [f"sweep batch of {r['trials']} trials, {r['jobs']} workers, each run starting its own "
             f"(median of {r['repeats']} runs each, in alternation):",
             f"  local pool  {r['local_trials_per_s']:.2f} trials/s",
             f"  ray         {r['ray_trials_per_s']:.2f} trials/s: {100 * r['ray_overhead']:+.0f} % wall time against "
             f"the local pool (start-up: ray.init and a first trial per worker, {r['ray_startup_s']:.1f} s)",
             f"  per trial   {r['cpu_s_per_trial']:.2f} CPU-s; the driver saves one in "
             f"{1000 * r['driver_save_s_per_trial']:.1f} ms",
             f"  estimate with {r['cpus_per_node']} CPUs per node: {nodes}"]
    return "\n".join(lines)
