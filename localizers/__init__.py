"""Scan -> cart pose localizers: GR (the paper's geometric registration, IV-C, plus an optional
refinement) and CL (its DBSCAN clustering baseline, IV-B), in the one localizer table.

    loc = localizers.make("gr", cart=CartSpec())     # "gr_faithful", "cl", "oracle" or any registered name
    est = loc.estimate(points)                       # (N, 2) metres in frame R -> CartEstimate | None
    est = loc.estimate(points, prior=PosePrior(pose, covariance))  # GR, CL: the candidate the prior admits
    localizers.register("mine", factory)             # factory(cart, **params); then usable by name everywhere
    localizers.names()                               # every registered name
    localizers.make("mypkg.myloc:MyLocalizer")       # MODULE:ATTRIBUTE: imported, then registered under the label
    localizers.parse_params("gr", ["votes=6"])       # KEY=VALUE text -> typed keywords for make

`localizers.register` states the contract a localizer meets; docs/examples/my_localizer.py is a
complete plugin.
"""

from dock_env.localization import CartEstimate
from localizers.cl import CLLocalizer, CLParams
from localizers.gr import GRLocalizer, GRParams
from localizers.registry import make, names, parse_params, register

__all__ = ["CLLocalizer", "CLParams", "CartEstimate", "GRLocalizer", "GRParams", "make", "names", "parse_params",
           "register"]
