"""A bag through a live `cartdock ros detect` process, lock-stepped (`detect_bag`), and the detector's
latency measured so (`bench_detect_latency`, part of `cartdock bench`).

Latency is the detector's own: from the moment the scan that completes a set is taken from its
DDS reader to the moment the pose is written (`experiments.ros.detect`), per merged scan, as its
diagnostic reports it. The reference beside it, from the same diagnostics, is the localizer's time
on the same scans (``loc_ms``); the difference is the node's work: conversion, merge, de-skew,
belief and publication.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dock_env.specs import LidarSpec
from experiments.ros.dds import MAX_DOMAIN_ID, Node
from experiments.ros.detect import DetectionListener, DetectTopics
from experiments.ros.play import BagPlayer


@dataclass
class DetectRun:
    """What a detector process published for a bag (`DetectionListener`'s poses and diagnostics),
    and what it printed."""

    poses: list
    diagnostics: list[dict[str, str]]
    stdout: str
    returncode: int


def spare_domain() -> int:
    """A DDS domain id for a private run, from this process's id (1 .. MAX_DOMAIN_ID)."""
    return 1 + os.getpid() % MAX_DOMAIN_ID


def detect_bag(bag: str | Path, domain: int, args: Sequence[str] = (), topics: DetectTopics | None = None,
               timeout: float = 60.0) -> DetectRun:
    """Start ``cartdock ros detect ARGS`` on ``domain``, play ``bag``'s scan, odometry and /tf_static
    topics to it, each bag-time group after the detector has answered the previous one (waits of at
    most ``timeout`` s), then end it with Ctrl-C (SIGINT). ValueError when the detector fails."""
    topics = topics or DetectTopics()
    command = [sys.executable, "-m", "experiments.cli", "ros", "detect", "--timeout", str(timeout),
               "--scan-topics", ",".join(topics.scans), *args]
    process = subprocess.Popen(command, env={**os.environ, "ROS_DOMAIN_ID": str(domain)}, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        node = Node(domain)
        listener = DetectionListener(node, topics)
        player = BagPlayer(node, bag, [*topics.scans, topics.odom, "/tf_static"])
        node.wait_for_readers(list(player.writers.values()), timeout)
        node.wait_for_writers(timeout)
        listener.wait_listening(timeout)

        def step(group) -> None:
            listener.expect([topic for topic, _ in group])
            if process.poll() is not None:
                raise ValueError(f"cartdock ros detect ended (exit {process.returncode}): "
                                 f"{process.communicate()[0].strip()}")
            listener.wait_for_scans(timeout)
        player.play(after=step)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=timeout)
    return DetectRun(listener.poses, listener.diagnostics, output, process.returncode)


def _stats(values: Sequence[float]) -> dict[str, float]:
    return {"median_ms": float(np.median(values)), "p95_ms": float(np.percentile(values, 95))}


def bench_detect_latency(n_beams: int = 3200, scenario: str = "DC", episodes: int = 1) -> dict:
    """Record ``episodes`` GR episodes of ``scenario`` with ``n_beams`` beams per unit (3,200: a
    merged scan of about 1,600 points in DC), feed them to a detector process over DDS and return
    its latency and the localizer's time (median, p95 ms) and the merged scans' point counts."""
    from experiments.ros.record import record

    with tempfile.TemporaryDirectory(prefix="cartdock-latency-") as tmp:
        bag = Path(tmp) / "bag"
        record(bag, scenario=scenario, localizer="gr", controller="pid", episodes=episodes,
               lidar=LidarSpec(n_beams=n_beams))
        run = detect_bag(bag, spare_domain())
    if run.returncode != 0 or not run.diagnostics:
        raise ValueError(f"cartdock ros detect failed (exit {run.returncode}): {run.stdout.strip()}")
    points = [int(d["n_points"]) for d in run.diagnostics]
    return {"scenario": scenario, "n_beams_per_unit": n_beams, "scans": len(run.diagnostics),
            "points_median": float(np.median(points)), "points_min": min(points), "points_max": max(points),
            "latency": _stats([float(d["latency_ms"]) for d in run.diagnostics]),
            "reference_localizer": _stats([float(d["loc_ms"]) for d in run.diagnostics])}


def format_latency(result: dict) -> str:
    lat, loc = result["latency"], result["reference_localizer"]
    return (f"cartdock ros detect, scan arrival -> pose published ({result['scans']} merged scans, median "
            f"{result['points_median']:.0f} points):\n"
            f"  latency, ms                                  {lat['median_ms']:>10.2f}   p95 {lat['p95_ms']:.2f}\n"
            f"  the localizer alone (reference), ms          {loc['median_ms']:>10.2f}   p95 {loc['p95_ms']:.2f}")
