"""The DC trials of the paper protocol that GR lost to the neighbour cart under the ``paper`` realism
profile without a prior (de-skewed): with incidence dropouts the paper's GR finds the target's rail
pair in few scans and the identical neighbour's, 0.82 m aside, in some of the others, and the robot
turned 35-160 degrees towards it or away. With the stage's track (`dock_env.localization_stage`,
every study trial) each docks, and none turns or slides farther from the cart's axis than its start.

The expectations are the paper's success rule and the start itself: a robot that keeps to its
target never needs more heading error than it started with (at most 10 degrees) nor more lateral
offset (50 mm) on the way in.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.runner.conditions import build_trials
from experiments.runner.trial import run_one

#: (controller, start_y in mm, repetition) of the DC trials that failed before the track.
LOST_TO_THE_NEIGHBOUR = [("pid", 50, 0), ("pid", 50, 1), ("pid", 0, 0), ("pid", 0, 2),
                         ("pid+ekf", 50, 0), ("pid+ekf", 50, 1), ("pid+ekf", 0, 0)]


def _spec(controller: str, start_y_mm: int, rep: int):
    specs = build_trials(localizers=("gr",), controllers_=(controller,), scenarios=("DC",), profile="paper",
                         deskew=True)
    return next(s for s in specs if round(s.start_y * 1000) == start_y_mm and s.rep == rep)


@pytest.mark.parametrize(("controller", "start_y_mm", "rep"), LOST_TO_THE_NEIGHBOUR)
def test_gr_keeps_to_the_target_in_dc_under_incidence_dropouts(controller, start_y_mm, rep):
    spec = _spec(controller, start_y_mm, rep)
    record = run_one(spec)
    row, path = record["row"], record["trajectory"]
    assert row["success"] and not row["collided"], (row["final_phase"], row["x_err_mm"], row["y_err_mm"])
    yaw, y = np.abs(path["yaw_deg"]), np.abs(path["y_mm"])
    assert yaw.max() <= abs(math.degrees(spec.start_yaw)) + 1.0
    assert y.max() <= abs(spec.start_y) * 1000 + 10.0
