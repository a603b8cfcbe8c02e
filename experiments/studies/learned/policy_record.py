"""What a compared learned policy is, beside how it docks: its training record and its compute per step.

`training_record` reads the policy JSON's ``training`` (a checkpoint's or best model's JSON has
its ``timesteps`` only) and the run's evaluation curve, `predict_ms` times ``predict`` in one GR
episode. `cartdock learned` (`experiments.studies.learned.study`) reports both per policy in ``learned.json``
and ``learned.md``; both are wall clock or bookkeeping, never used to decide anything.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

PREDICT_LOCALIZER = "gr"
TRAINING_KEYS = ("command", "timesteps", "wall_time_s", "steps_per_s", "final_eval_success_rate")


def predict_ms(controller, steps: int = 100, scenario: str = "DC", seed: int = 0) -> float:
    """Median wall time (ms) of one ``controller.predict`` over the first ``steps`` steps of one GR
    episode (the env's own localizer time excluded), under whatever load the machine has."""
    import gymnasium as gym

    import dock_env

    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=PREDICT_LOCALIZER)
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
    """Timesteps, wall time and throughput of a policy's training (`TRAINING_KEYS` of its JSON's
    ``training``), and the evaluation curve [[timesteps, success rate], ...] if the run's
    ``eval/evaluations.npz`` is beside the zip or one folder up (``checkpoints/``, ``best/``)."""
    config = controller.config
    record = dict(config.get("training") or {"timesteps": config.get("timesteps")})
    keep = {k: record[k] for k in TRAINING_KEYS if k in record}
    run = Path(controller.path).parent
    curve = next((c for c in (run / "eval" / "evaluations.npz", run.parent / "eval" / "evaluations.npz")
                  if c.is_file()), None)
    if curve is not None:
        with np.load(curve) as data:
            if "successes" in data:
                keep["eval_curve"] = [[int(t), float(np.mean(s))] for t, s in zip(data["timesteps"],
                                                                                   data["successes"], strict=True)]
    return keep
