"""GR's covariance against its errors in the loop, per realism effect: the per-scan NEES that the
realism study's consistency table reports (`experiments.studies.consistency`)."""

from dataclasses import replace

import numpy as np
import pytest

from experiments.runner.conditions import build_trials
from experiments.runner.trial import run_one

# (profile, de-skew): the effects whose terms GR's covariance carries (mount errors, the sweep,
# mixed pixels behind the far ends) and all of them together; without those terms the mean NEES of
# 12 such trials was 316 / 238, 16, 18 and 67 / 121 (legs / far ends)
EFFECTS = [("calibration", False), ("skew", True), ("mixed", False), ("paper", True)]


def _mean_nees(rows: list[dict], evidence: str) -> float:
    count = np.array([r[f"scan_count_{evidence}"] for r in rows], dtype=float)
    nees = np.array([r[f"scan_nees_mean_{evidence}"] for r in rows], dtype=float)
    has = (count > 0) & np.isfinite(nees)
    return float((count[has] * nees[has]).sum() / count[has].sum())


def _rows(profile: str, deskew: bool, scenarios: tuple[str, ...], reps: int) -> list[dict]:
    specs = build_trials(localizers=("gr",), controllers_=("pid",), scenarios=scenarios, reps=reps,
                         profile=profile, deskew=deskew)
    return [run_one(replace(spec, prior=True))["row"] for spec in specs]


@pytest.mark.parametrize(("profile", "deskew"), EFFECTS)
def test_grs_nees_stays_near_three_under_each_effect(profile, deskew):
    # SC and TW (a wall behind the cart: the mixed pixels' case), one start: about 80 estimates each way;
    # the bounds are loose for so few, correlated estimates, and far from the hundreds without the terms
    rows = _rows(profile, deskew, ("SC", "TW"), reps=1)
    rows = [r for r in rows if r["start_y_mm"] == rows[0]["start_y_mm"]]
    for evidence in ("legs", "far_ends"):
        assert 1.2 <= _mean_nees(rows, evidence) <= 8.0, evidence


@pytest.mark.slow
@pytest.mark.parametrize(("profile", "deskew"), EFFECTS)
def test_grs_nees_over_the_paper_protocol(profile, deskew):
    rows = _rows(profile, deskew, ("SC", "SW", "DC", "TW"), reps=3)  # 36 trials
    for evidence in ("legs", "far_ends"):
        assert 2.5 <= _mean_nees(rows, evidence) <= 5.0, evidence
