"""What learning from scans costs and gains: the scan-CNN policy against PPO and PID on GR's estimates.

    python -m experiments.scan_comparison --policy DIR/model.zip --out results/scan_comparison [--jobs 2]

Three controllers meet the very same trials (`experiments.learned.learned_trials`: the paper
protocol, 4 scenarios x 3 starts x 3 repetitions = 36, and the hard set, 5 scenarios with
``random`` x 3 drawn starts x 3 = 45, noisier lidars), all in study envs with the GR localizer:

| method   | what the controller reads                                                       |
|----------|---------------------------------------------------------------------------------|
| gr/pid   | GR's estimate through the raw belief stage, PID pure pursuit                    |
| gr/ppo   | the same belief, the shipped estimate-observation PPO (`controllers.make("ppo")`) |
| scan/ppo | `dock_env.scan_observation.ScanObservation` (raw ranges, odometry, last command), |
|          | the scan-CNN policy at ``--policy``; GR still runs in its env, so every trial   |
|          | sees the same sensor noise and drift as the others, but the policy never reads it |

The two PPO policies are both controller "ppo" (one with a path), so their trials live in two
sub-studies of ``--out`` (``estimate/`` and ``scan/``, each a resumable study folder with
``trials/`` and ``trials.csv``). On top this writes ``scan_comparison.json`` and
``scan_comparison.md``: per condition and method the success count with its Wilson 95 % interval,
collisions, the stop errors of the successful trials (mean, sd, largest |e|), the median time to
stop, the compute per control step (GR's median ms per scan over the trials, and each policy's
median ``predict`` time, both wall clock under whatever load the machine has) and each policy's
training record (timesteps, wall time, steps/s, from its JSON), plus the scan policy's evaluation
curve during training when ``eval/evaluations.npz`` sits beside it.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.io import manifest, write_atomic, write_json
from experiments.learned import controller_stats, learned_trials
from experiments.protocol import CONDITIONS, run_trials

LOCALIZER = "gr"
METHODS = ("gr/pid", "gr/ppo", "scan/ppo")
ERROR_COLUMNS = (("x_err_mm", 1), ("y_err_mm", 1), ("yaw_err_deg", 2))


def comparison_trials(policy: str | Path, reps: int = 3, base_seed: int = 0, quick: bool = False,
                      conditions: Sequence[str] = ("paper", "hard")) -> dict[str, list]:
    """{sub-study: trial specs}: PID and the shipped PPO in ``estimate``, the scan policy in ``scan``."""
    common: dict[str, Any] = {"localizers": (LOCALIZER,), "reps": reps, "base_seed": base_seed, "quick": quick,
              "sets": conditions}
    def flat(sets: dict[str, list]) -> list:
        return [spec for specs in sets.values() for spec in specs]

    return {"estimate": flat(learned_trials("ppo", baselines=("pid",), **common)),
            "scan": flat(learned_trials("ppo", baselines=(), path=str(policy), **common))}


def predict_ms(controller, steps: int = 100, scenario: str = "DC", seed: int = 0) -> float:
    """Median wall time (ms) of one ``controller.predict`` over the first ``steps`` steps of one GR
    episode (the env's own localizer time excluded); reported, never used."""
    import gymnasium as gym

    import dock_env

    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=LOCALIZER)
    if hasattr(controller, "wrap_env"):
        env = controller.wrap_env(env)
    controller.bind(env)
    obs, _ = env.reset(seed=seed)
    times = []
    for k in range(steps):
        start = time.perf_counter()
        action, _ = controller.predict(obs, episode_start=np.array([k == 0]))
        times.append((time.perf_counter() - start) * 1000.0)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return float(statistics.median(times))


def training_record(controller) -> dict:
    """Timesteps, wall time and throughput of a policy's training (its JSON's ``training``; a
    checkpoint's or best model's JSON has its ``timesteps`` only), and the evaluation curve
    (timesteps, success rate) if the run's ``eval/evaluations.npz`` is beside it or one folder up
    (``checkpoints/``, ``best/``)."""
    config = controller.config
    record = dict(config.get("training") or {"timesteps": config.get("timesteps")})
    keep = {k: record[k] for k in ("command", "timesteps", "wall_time_s", "steps_per_s", "final_eval_success_rate")
            if k in record}
    run = Path(controller.path).parent
    curves = [folder / "eval" / "evaluations.npz" for folder in (run, run.parent)]
    curve = next((c for c in curves if c.is_file()), None)
    if curve is not None:
        with np.load(curve) as data:
            if "successes" in data:
                keep["eval_curve"] = [[int(t), float(np.mean(s))] for t, s in zip(data["timesteps"],
                                                                                   data["successes"], strict=True)]
    return keep


def method_of(row: pd.Series) -> str:
    return "scan/ppo" if row["study"] == "scan" else f"{row['localizer']}/{row['controller']}"


def comparison_table(trials: pd.DataFrame) -> dict:
    """{condition: {method: stats}}: `experiments.learned.controller_stats` over all scenarios, with
    the success count's Wilson 95 % interval as ``wilson_95``, each stop error's mean, sd and largest
    |e| over the successful trials, and GR's median ms per scan (0 for the scan policy)."""
    df = trials.copy()
    df["method"] = [method_of(row) for _, row in df.iterrows()]
    df["success"], df["collided"] = df["success"].astype(bool), df["collided"].astype(bool)
    if "path_length_m" not in df:
        df["path_length_m"] = np.nan
    out: dict = {}
    for (condition, method), rows in df.groupby(["condition", "method"], sort=False):
        stats = controller_stats(rows)
        stats["wilson_95"] = [stats["ci_low"], stats["ci_high"]]
        ok = rows[rows["success"]]
        for column, _ in ERROR_COLUMNS:
            values = ok[column].astype(float)
            stats[column] = None if values.empty else {
                "mean": stats[f"mean_{column}"], "std": stats[f"sd_{column}"] or 0.0,
                "max_abs": float(values.abs().max())}
        stats["localizer_ms_median"] = (0.0 if method == "scan/ppo" else
                                        float(rows["loc_ms_median"].astype(float).median()))
        out.setdefault(str(condition), {})[str(method)] = stats
    return out


def _error(stats: dict, column: str, digits: int) -> str:
    e = stats[column]
    return "-" if e is None else f"{e['mean']:+.{digits}f} ± {e['std']:.{digits}f} ({e['max_abs']:.{digits}f})"


def comparison_markdown(table: dict, compute: dict, training: dict) -> str:
    lines = ["| set | method | success (Wilson 95 %) | collisions | x_err mm | y_err mm | yaw_err deg | "
             "time to stop s | ms per step: localizer + policy |", "|---|---|---|---|---|---|---|---|---|"]
    for condition in sorted(table, key=CONDITIONS.index):
        by_method = table[condition]
        for method in METHODS:
            if method not in by_method:
                continue
            s = by_method[method]
            low, high = s["wilson_95"]
            t = "-" if s["median_time_to_stop_s"] is None else f"{s['median_time_to_stop_s']:.1f}"
            policy_ms = compute[method.split("/")[1] if method != "scan/ppo" else "scan"]
            errors = " | ".join(_error(s, column, digits) for column, digits in ERROR_COLUMNS)
            lines.append(f"| {condition} | {method} | {s['successes']}/{s['n']} ({100 * low:.0f}-{100 * high:.0f} %) "
                         f"| {100 * s['collision_rate']:.0f} % | {errors} | {t} | "
                         f"{s['localizer_ms_median']:.2f} + {policy_ms:.2f} |")
    lines += ["", "Stop errors over the successful trials: mean ± sd (largest |e|); time to stop: median.", "",
              "| policy | timesteps | training wall time | steps/s | last evaluation success |",
              "|---|---|---|---|---|"]
    for name, record in training.items():
        wall = record.get("wall_time_s")
        success = record.get("final_eval_success_rate")
        lines.append(f"| {name} | {record.get('timesteps', '-')} | {'-' if wall is None else f'{wall / 60:.1f} min'} "
                     f"| {record.get('steps_per_s', float('nan')):.0f} | "
                     f"{'-' if success is None else f'{100 * success:.0f} %'} |")
    return "\n".join(lines) + "\n"


def run_comparison(policy: str | Path, out: str | Path, reps: int = 3, jobs: int = 1, base_seed: int = 0,
                   quick: bool = False, progress: bool = True) -> dict:
    """Run (or resume) the comparison into ``out``; returns the scan_comparison.json record."""
    import controllers
    from controllers.scan_policy import ScanPolicyController

    out = Path(out)
    scan = controllers.make("ppo", path=policy)
    if not isinstance(scan, ScanPolicyController):
        raise ValueError(f"--policy {policy} is not a scan-CNN policy (its JSON records no features_extractor)")
    frames = []
    for study, specs in comparison_trials(policy, reps, base_seed, quick).items():
        trials = run_trials(specs, out / study, jobs=jobs, progress=progress)
        frames.append(trials.assign(study=study))
    table = comparison_table(pd.concat(frames, ignore_index=True))
    shipped = controllers.make("ppo")
    compute = {"pid": predict_ms(controllers.make("pid")), "ppo": predict_ms(shipped), "scan": predict_ms(scan)}
    training = {"gr/ppo (shipped)": training_record(shipped), "scan/ppo": training_record(scan)}
    record = manifest(study="scan_comparison", table=table, predict_ms=compute, training=training,
                      policy=str(scan.path), features_extractor=scan.extractor, reps=reps, base_seed=base_seed,
                      quick=quick)
    write_json(out / "scan_comparison.json", record)
    write_atomic(out / "scan_comparison.md", comparison_markdown(table, compute, training))
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.scan_comparison", description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True,
                        help="the scan-CNN policy's model zip (cartdock train --features cnn1d)")
    parser.add_argument("--out", default="results/scan_comparison", help="results folder (default: %(default)s)")
    parser.add_argument("--reps", type=int, default=3, help="repetitions per start (default: 3)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the trials (default: 0)")
    parser.add_argument("--quick", action="store_true", help="one start per scenario: a smoke run")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # this process is the command's own; more threads only slow a batch of one
    try:
        run_comparison(args.policy, args.out, args.reps, args.jobs, args.seed, args.quick)
    except (ValueError, FileNotFoundError) as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    print((Path(args.out) / "scan_comparison.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
