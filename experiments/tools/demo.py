"""A demo docking episode: PID pure-pursuit with the oracle localizer, saved as PNG and GIF."""

from __future__ import annotations

import io
import math
from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import controllers
import dock_env
from dock_env import PAPER_START_OFFSETS
from dock_env.env import CartDockEnv
from experiments.runner.files import write_atomic, write_json
from experiments.runner.provenance import manifest


def run_demo(out: str | Path, scenario: str = "DC", localizer: str = "oracle", seed: int = 0,
             start_offset=PAPER_START_OFFSETS[0], gif_every: int = 2) -> dict:
    """Dock once, write ``demo.png`` (final frame), ``demo.gif`` and ``demo.json``; return the summary."""
    out = Path(out)
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=localizer)
    sim: CartDockEnv = env.unwrapped  # type: ignore[assignment]
    controller = controllers.make("pid").bind(env)
    obs, info = env.reset(seed=seed, options={"start_offset": start_offset})
    frames = [sim.render_frame()]
    done, steps = False, 0
    while not done:
        action, _ = controller.predict(obs, episode_start=np.array([steps == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
        if steps % gif_every == 0 or done:
            frames.append(sim.render_frame())
    env.close()
    buffer = io.BytesIO()
    iio.imwrite(buffer, np.stack(frames), extension=".gif", duration=100 * gif_every, loop=0)
    write_atomic(out / "demo.gif", buffer.getvalue())
    write_atomic(out / "demo.png", bytes(iio.imwrite("<bytes>", frames[-1], extension=".png")))
    x_err, y_err, yaw_err = info["errors"]
    summary = {"scenario": scenario, "localizer": localizer, "controller": "pid", "seed": seed,
               "start_offset": list(start_offset), "steps": steps, "success": bool(info["is_success"]),
               "collided": bool(info["collision"]), "x_err_mm": x_err * 1000, "y_err_mm": y_err * 1000,
               "yaw_err_deg": math.degrees(yaw_err)}
    write_json(out / "demo.json", manifest(**summary))
    return summary
