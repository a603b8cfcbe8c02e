"""Do the paper's published numbers hold in a set of trials? One verdict per claim.

The paper's headline (`experiments.analysis.paper_reference`): GR docks in every trial (36 of 36) within
+-5.06 mm and +-1.11 deg, CL docks in 56 % of the SC trials (5 of 9) and in none of the SW, DC and
TW trials. For one GR method and one CL method (``localizer/controller`` labels) in a trials table
of one setting, the four claims read:

============== ===========================================================================
claim          holds when
============== ===========================================================================
``gr_docks``   every trial of the GR method docked (the paper: 100 % in every scenario)
``gr_bound``   ... and over them max(|x|, |y|) <= 5.06 mm and max |yaw| <= 1.11 deg
``cl_sc``      the paper's 56 % lies in the Wilson 95 % interval of CL's SC rate k/n: with
               n = 9, k from 3 to 7; `claims` also gives ``cl_sc_exact`` (k/n rounds to 56 %)
``cl_others``  CL docked in none of its SW, DC and TW trials
============== ===========================================================================

Rates of 100 % and 0 % are read as published, exactly: a Wilson interval of 35/36 or 1/27 excludes
them anyway, while a 56 % from 9 trials is itself uncertain, so CL's SC rate is compared through
the interval. A method without trials in a scenario leaves its claim unknown (``None``), never true; ``all`` is
False when any claim fails, else unknown when any is unknown.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from experiments.analysis import paper_reference as paper
from experiments.analysis.stats import wilson_interval

CLAIMS: dict[str, str] = {
    "gr_docks": "GR docks in every trial",
    "gr_bound": f"GR within +-{paper.ACCURACY_GR['position_mm']} mm, +-{paper.ACCURACY_GR['yaw_deg']} deg",
    "cl_sc": f"CL {paper.SUCCESS_RATE['CL']['SC']:.0%} in SC (inside our Wilson 95 % interval)",
    "cl_others": "CL 0 % in SW, DC, TW",
}
OTHER_SCENARIOS = tuple(s for s in paper.SCENARIOS if s != "SC")


def _method(trials: pd.DataFrame, label: str) -> pd.DataFrame:
    localizer, _, controller = label.partition("/")
    return trials[(trials["localizer"] == localizer) & (trials["controller"] == controller)]


def claims(trials: pd.DataFrame, gr: str = "gr/pid", cl: str = "cl/pid") -> dict[str, Any]:
    """``{claim: True | False | None, ..., "all": ..., "cl_sc_docked": k, "cl_sc_n": n, "cl_sc_exact": ...}``
    for the trials of one setting (module docstring)."""
    g, c = _method(trials, gr), _method(trials, cl)
    out: dict[str, Any] = dict.fromkeys(CLAIMS)
    if len(g):
        docked = g["success"].astype(bool)
        out["gr_docks"] = bool(docked.all())
        position = max(g["x_err_mm"].abs().max(), g["y_err_mm"].abs().max())
        out["gr_bound"] = bool(out["gr_docks"] and position <= paper.ACCURACY_GR["position_mm"]
                               and g["yaw_err_deg"].abs().max() <= paper.ACCURACY_GR["yaw_deg"])
    sc = c[c["scenario"] == "SC"]["success"].astype(bool)
    out["cl_sc_docked"], out["cl_sc_n"], out["cl_sc_exact"] = int(sc.sum()), len(sc), None
    if len(sc):
        low, high = wilson_interval(int(sc.sum()), len(sc))
        out["cl_sc"] = bool(low <= paper.SUCCESS_RATE["CL"]["SC"] <= high)
        out["cl_sc_exact"] = round(100 * sc.mean()) == round(100 * paper.SUCCESS_RATE["CL"]["SC"])
    others = c[c["scenario"].isin(OTHER_SCENARIOS)]
    if set(others["scenario"]) == set(OTHER_SCENARIOS):
        out["cl_others"] = not bool(others["success"].astype(bool).any())
    verdicts = [out[k] for k in CLAIMS]
    out["all"] = False if False in verdicts else None if None in verdicts else True
    return out
