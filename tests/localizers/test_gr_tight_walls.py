"""GR at the mouth of a bay whose walls stand a hand's width from the legs (robustness suite, tight_walls)."""

import math

import numpy as np
import pytest

import localizers
from localizers.robustness import pose_error
from localizers.scans import ScanSimulator


@pytest.mark.parametrize("gap", [0.02, 0.03, 0.05])
def test_the_mouth_is_not_read_off_a_wall_beside_the_legs(gap):
    """With the robot's front at the mouth, the TW side walls' inner faces run ``gap`` beyond the legs'
    tips, densely sampled right beside the lidars; the legs' front faces must still give the mouth:
    the along-rail error stays within the 35 mm tolerance (a wall read as the mouth is off by a
    decimetre or more)."""
    sim = ScanSimulator("TW", gap=gap)
    gr = localizers.make("gr", cart=sim.cart)
    errors = []
    for k, rng in enumerate(np.random.default_rng(s) for s in np.random.SeedSequence(5).spawn(12)):
        distance = 0.25 + 0.15 * k / 11  # robot centre 0.25-0.40 m before the mouth: its front 0-0.1 m out
        robot = sim.pose_before_mouth(distance, (rng.uniform(-0.005, 0.005), math.radians(rng.uniform(-1, 1))))
        scan = sim.scan(robot, rng)
        estimate = gr.estimate(scan.points)
        assert estimate is not None
        errors.append(pose_error(estimate.pose, scan.truth)[0])
    assert np.max(np.abs(errors)) <= 0.035, np.round(np.array(errors) * 1000, 1)
