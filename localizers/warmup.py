"""Compile GR's numba kernels before they are needed: `warm_up`.

Every kernel is ``numba.njit(cache=True)``: the first call in a fresh checkout compiles it (tens
of seconds for all of them) and writes the machine code to numba's on-disk cache; later processes
load it from there in milliseconds. Calling `warm_up` once before a batch of trials moves that
compile out of the first trials (and, with a process pool, out of every worker at once: they load
what the warm-up wrote).
"""

from __future__ import annotations

import time

import numpy as np

from dock_env.localization import PosePrior
from localizers.gr import GRLocalizer, GRParams
from localizers.scans import ScanSimulator


def warm_up() -> float:
    """Compile, or load from numba's cache, every numba kernel of GR (CL has none) and of the lidar
    model that makes its scans; the wall time it took, in seconds (about 0.1 s once cached).

    It localizes one synthetic scan (scenario DC: a wall and a second cart, 0.9 m before the mouth,
    offset 0.05 m and 0.1 rad) with every GR path that reaches a kernel: the paper's pipeline
    (``refine=False``), the refined one, and the refined one with a navigation prior (candidates
    and the leg-face pass)."""
    start = time.perf_counter()
    sim = ScanSimulator("DC")
    scan = sim.scan(sim.pose_before_mouth(0.9, (0.05, 0.1)), np.random.default_rng(0))
    prior = PosePrior(scan.truth, np.diag([0.05**2, 0.05**2, 0.05**2]))
    GRLocalizer(params=GRParams(refine=False)).estimate(scan.points)
    refined = GRLocalizer()
    refined.estimate(scan.points)
    refined.estimate(scan.points, prior=prior)
    return time.perf_counter() - start
