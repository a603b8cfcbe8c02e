"""Recognition snapshots like the paper's Fig. 12 (CL) and 13 (GR): one scan per scenario, at the
start pose (+50 mm, +10 deg), with what each localizer made of it."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym

import localizers
from dock_env import PAPER_SCENARIOS, PAPER_START_OFFSETS
from experiments.figures import new_figure, save_figure
from localizers.plot import plot_estimate


def plot_recognition(out_path: str | os.PathLike[str], localizer_names: Sequence[str] = ("gr", "cl"),
                     scenarios: Sequence[str] = PAPER_SCENARIOS, seed: int = 0,
                     start_offset=PAPER_START_OFFSETS[0]) -> Path:
    """A grid of panels (localizer x scenario) of the first scan of an episode; returns the path."""
    fig = new_figure(3.6 * len(scenarios), 3.4 * len(localizer_names))
    axes = fig.subplots(len(localizer_names), len(scenarios), squeeze=False)
    for col, scenario in enumerate(scenarios):
        env = gym.make("CartDock-v0", scenario=scenario, localizer=None)
        _, info = env.reset(seed=seed, options={"start_offset": start_offset})
        points = env.unwrapped.scan.points  # type: ignore[attr-defined]
        for row, name in enumerate(localizer_names):
            estimate = localizers.make(name).estimate(points)
            verdict = "no estimate" if estimate is None else "estimate"
            ax = plot_estimate(axes[row, col], points, estimate, info["truth_cart"],
                               title=f"{name.upper()} in {scenario}: {verdict}")
            ax.set_xlim(-0.5, 4.0)
            ax.set_ylim(-1.5, 1.5)
        env.close()
    return save_figure(fig, out_path)
