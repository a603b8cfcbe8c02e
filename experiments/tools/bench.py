"""Benchmarks: env steps per second and localizer time per scan, each beside a reference run
measured in the same process (Gymnasium's CartPole-v1, and highway-env's parking-v0 when it is
installed: ``pip install highway-env``), so numbers from a loaded machine stay comparable.
The scan-observation cases run the default lidars (instantaneous scans) and the "paper" sensor
profile (rotating units with per-beam timing and every sensor effect on, `dock_env.lidar_presets`);
"estimate+gr, prior" is GR given the stage's navigation and tracked prior (``prior=True``).
The command line's start-up (`cli_startup`) is timed as whole processes, ``cartdock --help`` and an
argument error beside ``python -c pass``, the interpreter's own start-up in the same run. Each
shipped policy's ``predict`` (`bench_policies`) is timed at one torch thread beside a fixed
pure-Python loop timed in the same run. With the
``dds`` extra, the live detector's latency (`experiments.ros.latency`: scan arrival to pose
publication at about 1,600 points) beside the localizer's own time on the same scans."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import dock_env
from dock_env.lidar_presets import sensor_profile
from experiments.runner.files import write_json
from experiments.runner.provenance import manifest

ENV_CASES: dict[str, dict] = {
    "estimate+oracle": {"observation": "estimate", "localizer": "oracle"},
    "scan": {"observation": "scan", "localizer": None},
    "scan, paper sensors": {"observation": "scan", "localizer": None, "lidar": sensor_profile("paper")},
    "estimate+gr": {"observation": "estimate", "localizer": "gr"},
    "estimate+gr, prior": {"observation": "estimate", "localizer": "gr", "prior": True},
    "estimate+cl": {"observation": "estimate", "localizer": "cl"},
}


def steps_per_second(make, n_steps: int, repeats: int, seed: int = 0) -> dict:
    """Median and spread of steps/s over ``repeats`` runs of ``n_steps`` random actions."""
    env = make()
    rates = []
    for r in range(repeats):
        rng = np.random.default_rng(seed + r)
        actions: np.ndarray
        if isinstance(env.action_space, gym.spaces.Box):
            actions = rng.uniform(-1, 1, (n_steps, *env.action_space.shape)).astype(np.float32)
            actions[:, 0] = np.abs(actions[:, 0])  # mostly forward: CartDock episodes reach the cart
        else:
            actions = rng.integers(0, env.action_space.n, n_steps)
        env.reset(seed=seed + r)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(n_steps / (time.perf_counter() - start))
    env.close()
    return {"median": float(np.median(rates)), "min": float(np.min(rates)), "max": float(np.max(rates)),
            "repeats": repeats, "steps": n_steps}


def _highway_parking():
    import highway_env

    gym.register_envs(highway_env)
    return gym.make("parking-v0")


def bench_envs(n_steps: int = 2000, repeats: int = 5, scenario: str = "DC") -> dict:
    results: dict = {"reference": {"CartPole-v1": steps_per_second(lambda: gym.make("CartPole-v1"), n_steps, repeats)}}
    if importlib.util.find_spec("highway_env") is not None:
        results["reference"]["highway-env parking-v0"] = steps_per_second(_highway_parking, max(n_steps // 10, 50),
                                                                          repeats)
    else:
        results["reference"]["highway-env parking-v0"] = "not installed (pip install highway-env)"
    loc_available = importlib.util.find_spec("localizers.registry") is not None
    for name, kwargs in ENV_CASES.items():
        if kwargs["localizer"] in ("gr", "cl") and not loc_available:
            continue
        results[f"{dock_env.ENV_ID} {scenario} {name}"] = steps_per_second(
            lambda kw=kwargs: gym.make(dock_env.ENV_ID, scenario=scenario, **kw), n_steps, repeats)
    parking: dict | str = results["reference"]["highway-env parking-v0"]
    if isinstance(parking, dict):
        for key, value in list(results.items()):
            if key.startswith("CartDock"):
                value["ratio_to_parking_v0"] = value["median"] / parking["median"]
    return results


#: The command lines timed by `cli_startup`, each a whole ``python -c`` process (name -> code).
STARTUP_CASES = {
    "python -c pass (reference)": "pass",
    "cartdock --help": "from experiments.cli import main; main(['--help'])",
    "cartdock paper --help": "from experiments.cli import main; main(['paper', '--help'])",
    "cartdock paper --reps x (an argument error)": "from experiments.cli import main; main(['paper', '--reps', 'x'])",
}


def cli_startup(repeats: int) -> dict:
    """Wall seconds (median, min, max over ``repeats`` runs, interleaved) of each of
    `STARTUP_CASES` as a fresh process, and each median's ratio to the reference's."""
    times: dict[str, list[float]] = {name: [] for name in STARTUP_CASES}
    for _ in range(repeats):
        for name, code in STARTUP_CASES.items():
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], capture_output=True, check=False)
            times[name].append(time.perf_counter() - start)
    reference = float(np.median(times["python -c pass (reference)"]))
    return {name: {"median_s": float(np.median(t)), "min_s": min(t), "max_s": max(t),
                   "ratio_to_reference": float(np.median(t)) / reference} for name, t in times.items()}


#: The shipped policies `bench_policies` times (``NAME.zip`` in `controllers.policy_io.POLICY_DIR`).
POLICY_FILES = ("ppo_cartdock", "ppo_period", "scan_imitation")
POLICY_REFERENCE = "python loop, 20,000 multiply-adds (reference)"


def _reference_loop() -> int:
    return sum(i * i for i in range(20_000))


def _ms_summary(seconds: list[float]) -> dict:
    ms = 1000 * np.asarray(seconds)
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)), "calls": len(ms)}


def bench_policies(calls: int = 300, files: tuple[str, ...] = POLICY_FILES) -> dict:
    """``predict`` wall ms (median, 90th percentile) of each shipped policy at one torch thread over
    ``calls`` control steps of GR trials with the prior in SC (the env reset when an episode ends),
    and of `POLICY_REFERENCE`, called once before each ``predict`` in the same loop, so that both see
    the same load; each median's ratio to the reference's. Torch's thread count is put back."""
    import torch

    import controllers
    from controllers.policy_io import POLICY_DIR

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    reference: list[float] = []
    results: dict = {}
    try:
        for name in files:
            policy = controllers.make("ppo", path=POLICY_DIR / f"{name}.zip")
            env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", prior=True)
            env = policy.wrap_env(env) if hasattr(policy, "wrap_env") else env
            policy.bind(env)
            obs, _ = env.reset(seed=0)
            times = []
            for k in range(calls):
                start = time.perf_counter()
                _reference_loop()
                reference.append(time.perf_counter() - start)
                start = time.perf_counter()
                action, _ = policy.predict(obs, deterministic=True)
                times.append(time.perf_counter() - start)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    obs, _ = env.reset(seed=k + 1)
            env.close()
            results[name] = _ms_summary(times)
    finally:
        torch.set_num_threads(threads)
    results[POLICY_REFERENCE] = _ms_summary(reference)
    base = results[POLICY_REFERENCE]["median_ms"]
    for value in results.values():
        value["ratio_to_reference"] = value["median_ms"] / base
    return results


def run_bench(out: str | Path, quick: bool = False) -> dict:
    """Gather env, localizer and start-up benchmarks into ``out/bench.json``."""
    n_steps, repeats = (300, 3) if quick else (2000, 5)
    results = {"env_steps_per_s": bench_envs(n_steps, repeats), "cli_startup": cli_startup(3 if quick else 7)}
    if importlib.util.find_spec("localizers.bench") is not None:
        from localizers.bench import bench_localizers

        results["localizer_ms_per_scan"] = bench_localizers(repeats=20 if quick else 200)
    results["policy_predict_ms"] = bench_policies(calls=30 if quick else 300)
    if all(importlib.util.find_spec(name) is not None for name in ("cyclonedds", "rosbags")):
        from experiments.ros.latency import bench_detect_latency

        results["ros_detect_latency"] = bench_detect_latency(episodes=1 if quick else 3)
    write_json(Path(out) / "bench.json", manifest(quick=quick, **results))
    return results


def format_bench(results: dict) -> str:
    lines = ["env steps per second (median over repeats):"]
    envs = results["env_steps_per_s"]
    for name, value in envs.get("reference", {}).items():
        lines.append(f"  {name:<44} " + (f"{value['median']:>10.0f}" if isinstance(value, dict) else value))
    for name, value in envs.items():
        if name != "reference":
            ratio = value.get("ratio_to_parking_v0")
            lines.append(f"  {name:<44} {value['median']:>10.0f}" + (f"   x{ratio:.1f} parking-v0" if ratio else ""))
    lines.append("command-line start-up, s (median of whole processes; x the interpreter's start-up):")
    for name, value in results.get("cli_startup", {}).items():
        lines.append(f"  {name:<44} {value['median_s']:>10.3f}   x{value['ratio_to_reference']:.1f}")
    if "localizer_ms_per_scan" in results:
        from localizers.bench import format_table

        lines.append(format_table(results["localizer_ms_per_scan"]))
    if "policy_predict_ms" in results:
        lines.append("policy predict at one torch thread, ms (median / p90; x the reference loop's median):")
        for name, value in results["policy_predict_ms"].items():
            lines.append(f"  {name:<44} {value['median_ms']:>6.2f} / {value['p90_ms']:.2f}"
                         f"   x{value['ratio_to_reference']:.2f}")
    if "ros_detect_latency" in results:
        from experiments.ros.latency import format_latency

        lines.append(format_latency(results["ros_detect_latency"]))
    return "\n".join(lines)

