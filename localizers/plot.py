"""Draw a scan and what a localizer made of it, like the paper's Fig. 7 and 13 (frame R, metres).

GR: Hough lines rejected by the geometric filter (black), kept but unmatched (grey, dashed), the
matched left and right rails (pink, light blue) with their start (orange) and end (purple)
points, the matched key points (crosses) and the reference key points mapped by the estimate
(squares). CL: the clusters (colours, noise in grey), the two selected ones outlined, and the
left, right and mean regression lines. Both: the points, the robot frame at the origin, the
estimated frame C (solid) and, if given, the true frame C (dashed).
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes

from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate

COLOURS = {"points": "0.55", "rejected": "black", "kept": "0.5", "left": "#ff5fa2", "right": "#4fb3ff",
           "start": "orange", "end": "purple", "x": "tab:red", "y": "tab:green"}


def draw_frame(ax: Axes, pose: Pose2D, length: float = 0.25, style: str = "-", label: str | None = None) -> None:
    """The x (red) and y (green) axes of ``pose``."""
    origin = np.array([pose.x, pose.y])
    for k, colour in enumerate((COLOURS["x"], COLOURS["y"])):
        tip = pose.transform_points(np.array([[length, 0.0], [0.0, length]])[k])[0]
        ax.plot(*np.c_[origin, tip], style, color=colour, lw=2)
    if label:
        ax.annotate(label, origin, textcoords="offset points", xytext=(4, -12), fontsize=8)


def _draw_gr(ax: Axes, debug: dict) -> None:
    lines, kept = debug["lines"], debug["kept"]
    matched = list(debug["matched_lines"])
    for k, (a, b) in enumerate(lines):
        if k not in matched:
            ax.plot(*np.c_[a, b], "--" if kept[k] else "-", color=COLOURS["kept" if kept[k] else "rejected"], lw=1)
    for k, side in zip(matched, ("left", "right"), strict=True):
        (a, b) = lines[k]
        ax.plot(*np.c_[a, b], color=COLOURS[side], lw=3, label=f"{side} rail")
        ax.plot(*a, "o", color=COLOURS["start"], ms=7, mfc="none", mew=2)
        ax.plot(*b, "o", color=COLOURS["end"], ms=7, mfc="none", mew=2)
    ax.plot(*debug["keypoints_act"].T, "x", color="k", ms=7, label="matched key points")
    ax.plot(*debug["keypoints_ref"].T, "s", color="k", ms=6, mfc="none", label="reference key points")


def _draw_cl(ax: Axes, debug: dict) -> None:
    pts, labels = debug["points"], debug["labels"]
    for k in np.unique(labels[labels >= 0]):
        mine = pts[labels == k]
        selected = k in debug["selected"]
        ax.plot(*mine.T, ".", ms=5 if selected else 3, alpha=1.0 if selected else 0.5)
    for line, colour, name in zip(debug["lines"], (COLOURS["left"], COLOURS["right"], "k"),
                                  ("left regression", "right regression", "mean regression"), strict=True):
        ax.plot(*line.T, color=colour, lw=2, label=name)


def plot_estimate(ax: Axes, points: np.ndarray, estimate: CartEstimate | None, truth: Pose2D | None = None,
                  title: str | None = None) -> Axes:
    """Draw ``points`` and ``estimate`` (GR or CL, recognised by its debug keys) on ``ax``."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    ax.plot(*pts.T, ".", color=COLOURS["points"], ms=2)
    draw_frame(ax, Pose2D(0.0, 0.0, 0.0), 0.2, label="R")
    if estimate is not None:
        if "matched_lines" in estimate.debug:
            _draw_gr(ax, estimate.debug)
        elif "labels" in estimate.debug:
            _draw_cl(ax, estimate.debug)
        draw_frame(ax, estimate.pose, label="C (estimate)")
    if truth is not None:
        draw_frame(ax, truth, style="--", label="C (truth)")
    ax.set_aspect("equal")
    ax.set_xlabel("x in R [m]")
    ax.set_ylabel("y in R [m]")
    if title:
        ax.set_title(title)
    if estimate is not None:
        ax.legend(loc="upper left", fontsize=7)
    return ax
