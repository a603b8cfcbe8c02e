"""Recognition snapshots like the paper's Fig. 12 (CL) and 13 (GR): the first scan of an episode
per scenario, at the start pose (+50 mm, +10 deg by default), with what each localizer made of it.

One row per scenario, one column per localizer, all panels at the same scale; one legend for the
figure, on the right, names every mark of both localizers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure

import dock_env
import localizers
from dock_env import PAPER_SCENARIOS, PAPER_START_OFFSETS, CartSpec, Pose2D
from dock_env.localization import CartEstimate
from dock_env.render import format_signed
from experiments.reporting.figures import PAGE_WIDTH_IN, new_figure, save_figure
from localizers.plot import plot_estimate

#: Margin around the scan points and both frames, m.
MARGIN_M = 0.25


def estimate_verdict(estimate: CartEstimate | None, truth: Pose2D) -> str:
    """ "no cart found", or the estimate's error of frame C in R (estimate - truth)."""
    if estimate is None:
        return "no cart found"
    e = estimate.pose
    d_yaw = math.degrees(math.remainder(e.yaw - truth.yaw, math.tau))
    return (f"error x {format_signed(1000 * (e.x - truth.x))} mm, y {format_signed(1000 * (e.y - truth.y))} mm, "
            f"yaw {format_signed(d_yaw, 1)}°")


class FirstScan(NamedTuple):
    """The scan at reset (step 0, t = 0 s) with the reset info and the env's specs."""

    points: np.ndarray
    info: dict
    start_distance: float  # robot centre to the cart mouth, m
    cart: CartSpec


def _first_scan(scenario: str, seed: int, start_offset) -> FirstScan:
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=None)
    try:
        _, info = env.reset(seed=seed, options={"start_offset": start_offset})
        sim = env.unwrapped
        return FirstScan(sim.scan.points, info, sim.task.start_distance, sim.cart)  # type: ignore[attr-defined]
    finally:
        env.close()


def scan_caption(truth: Pose2D, start_distance: float) -> str:
    """Which scan the panels show: step, time, the start pose (robot in S) and its distances."""
    return (f"First lidar scan of each episode (step 0, t = 0.0 s) from the start pose "
            f"y {format_signed(1000 * truth.y)} mm, yaw {format_signed(math.degrees(truth.yaw))}° in S:\n"
            f"{start_distance:.2f} m before the cart mouth, {math.hypot(truth.x, truth.y):.2f} m from the stop point "
            "(cf. paper Fig. 12/13)")


def _window(scans: Sequence[np.ndarray], frames: Sequence[Pose2D]) -> tuple[tuple[float, float], tuple[float, float]]:
    """One x and y range holding every scan, the robot frame and the cart frames."""
    pts = np.concatenate([*scans, np.array([[0.0, 0.0]]), np.array([[f.x, f.y] for f in frames])])
    lo, hi = pts.min(axis=0) - MARGIN_M, pts.max(axis=0) + MARGIN_M
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _legend_entries(axes) -> tuple[list, list[str]]:
    """Every labelled mark of ``axes``, each label once, in order of appearance."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    return handles, labels


def recognition_figure(localizer_names: Sequence[str] = ("gr", "cl"), scenarios: Sequence[str] = PAPER_SCENARIOS,
                       seed: int = 0, start_offset=PAPER_START_OFFSETS[0]) -> Figure:
    """A grid of panels (scenario x localizer) of the first scan of an episode."""
    scans = {s: _first_scan(s, seed, start_offset) for s in scenarios}
    x_range, y_range = _window([scan.points for scan in scans.values()],
                               [scan.info["truth_cart"] for scan in scans.values()])
    panel_w = (PAGE_WIDTH_IN - 2.9) / len(localizer_names)
    panel_h = panel_w * (y_range[1] - y_range[0]) / (x_range[1] - x_range[0]) + 0.55
    fig = new_figure(PAGE_WIDTH_IN, panel_h * len(scenarios) + 0.8)
    axes = fig.subplots(len(scenarios), len(localizer_names), squeeze=False)
    for row, scenario in enumerate(scenarios):
        scan, truth = scans[scenario], scans[scenario].info["truth_cart"]
        for col, name in enumerate(localizer_names):
            estimate = localizers.make(name, cart=scan.cart).estimate(scan.points)
            ax = plot_estimate(axes[row, col], scan.points, estimate, truth, legend=False)
            ax.set_title(f"{scenario}, {name.upper()}: {estimate_verdict(estimate, truth)}", fontsize=9)
            ax.set_xlim(*x_range)
            ax.set_ylim(*y_range)
    handles, labels = _legend_entries(axes.T.ravel())  # column by column: the shared marks, then each localizer's
    fig.legend(handles, labels, loc="outside right center", fontsize=8, frameon=False, markerscale=1.5)
    first = scans[scenarios[0]]
    fig.suptitle(scan_caption(first.info["truth"], first.start_distance), fontsize=10)
    return fig


def plot_recognition(out_path: str | os.PathLike[str], localizer_names: Sequence[str] = ("gr", "cl"),
                     scenarios: Sequence[str] = PAPER_SCENARIOS, seed: int = 0,
                     start_offset=PAPER_START_OFFSETS[0]) -> Path:
    """:func:`recognition_figure` written to ``out_path``; returns the path."""
    return save_figure(recognition_figure(localizer_names, scenarios, seed, start_offset), out_path)
