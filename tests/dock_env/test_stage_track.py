"""The localization stage's track without a navigation prior (``track=True``): acquisition only of a
cart the robot stands in front of, the gate around the tracked estimate, and the second ask with
the tracked prior. Scripted localizers return the true cart or the DC neighbour's pose (the true
cart moved 2 half-widths + 0.10 m to its right, where `dock_env.scenarios` puts it), so what the
stage should deliver follows from the geometry alone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dock_env
from dock_env import CartSpec, Pose2D, compose
from dock_env.localization import CartEstimate
from dock_env.localization_stage import LocalizationStage

START = (0.05, np.radians(10.0))  # the paper's first start offset
STILL = np.zeros(2, dtype=np.float32)


class Scripted:
    """Returns ``script(truth)``'s poses in turn, one per scan (the last one repeated), whatever the points."""

    def __init__(self, script):
        self.script, self.calls = script, 0
        self.truth: Pose2D | None = None

    def reset(self):
        self.calls = 0

    def estimate(self, points):
        poses = self.script(self.truth)
        pose = poses[min(self.calls, len(poses) - 1)]
        self.calls += 1
        return CartEstimate(pose)


class ScriptedWithPrior(Scripted):
    """As `Scripted` without a prior; with one, the true cart (a localizer that finds it among its candidates)."""

    def __init__(self, script):
        super().__init__(script)
        self.priors: list = []

    def estimate(self, points, prior=None):
        if prior is None:
            return super().estimate(points)
        self.priors.append(prior)
        return CartEstimate(self.truth)


def neighbour(truth: Pose2D) -> Pose2D:
    return compose(truth, Pose2D(0.0, -(2 * CartSpec().half_width + 0.10), 0.0))


def _env(localizer, track: bool = True):
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer=localizer, track=track)
    # the truth at the start, read before the first scan is localized (the robot then stands still)
    probe = gym.make(dock_env.ENV_ID, scenario="SC", localizer=None)
    _, info = probe.reset(seed=0, options={"start_offset": START})
    localizer.truth = info["truth_cart"]
    return env


def _delivered(env, steps: int) -> list[Pose2D | None]:
    _, info = env.reset(seed=0, options={"start_offset": START})
    out = [info["estimate"]]
    for _ in range(steps):
        out.append(env.step(STILL)[4]["estimate"])
    return [None if e is None else e.pose for e in out]


def test_the_neighbour_is_not_acquired_but_the_target_is():
    loc = Scripted(lambda truth: [neighbour(truth), truth])
    env = _env(loc)
    assert _delivered(env, 1) == [None, loc.truth]
    untracked = _env(Scripted(lambda truth: [neighbour(truth), truth]), track=False)
    assert _delivered(untracked, 1) == [neighbour(loc.truth), loc.truth]


def test_an_estimate_off_the_track_is_dropped():
    loc = Scripted(lambda truth: [truth, neighbour(truth), truth])
    env = _env(loc)
    assert _delivered(env, 2) == [loc.truth, None, loc.truth]


def test_a_localizer_that_takes_a_prior_is_asked_again_with_the_track():
    loc = ScriptedWithPrior(lambda truth: [truth, neighbour(truth)])
    env = _env(loc)
    delivered = _delivered(env, 2)
    assert delivered == [loc.truth, loc.truth, loc.truth]
    assert len(loc.priors) == 2  # asked again on each step the neighbour came back
    first = loc.priors[0]
    # the reset's estimate carried over one step of a standing robot's odometry noise (5 mm/s, 0.1 s)
    np.testing.assert_allclose(first.pose.as_array(), loc.truth.as_array(), atol=2e-3)
    np.testing.assert_allclose(np.diag(first.covariance),
                               LocalizationStage.TRACK_SIGMA**2 + env.unwrapped.dt * LocalizationStage.PRIOR_WALK**2)


def test_track_must_be_a_bool():
    with pytest.raises(ValueError, match="track"):
        gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", track=1)
