"""Scan -> cart pose localizers: GR (the paper's geometric registration, IV-C, plus an optional
refinement) and CL (its DBSCAN clustering baseline, IV-B).

    loc = localizers.make("gr", cart=CartSpec())     # or "cl"; refine=False gives the paper's GR
    est = loc.estimate(points)                       # (N, 2) metres in frame R -> CartEstimate | None
"""

from dock_env.localization import CartEstimate
from localizers.cl import CLLocalizer, CLParams
from localizers.gr import GRLocalizer, GRParams
from localizers.registry import NAMES, make

__all__ = ["NAMES", "CLLocalizer", "CLParams", "CartEstimate", "GRLocalizer", "GRParams", "make"]
