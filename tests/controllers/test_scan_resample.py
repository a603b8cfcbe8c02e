"""`controllers.scan_policy.ResampledScan`: another lidar seen at the trained scan shape and range."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env
from controllers.scan_policy import ResampledScan
from dock_env import LidarSpec
from dock_env.scan_observation import ScanObservation


def _pair(lidar: LidarSpec, seed: int = 3):
    """The same step seen raw (ScanObservation) and resampled to 2 x 800 beams, 12 m."""
    raw = ScanObservation(gym.make(dock_env.ENV_ID, scenario="DC", localizer=None, lidar=lidar))
    resampled = ResampledScan(gym.make(dock_env.ENV_ID, scenario="DC", localizer=None, lidar=lidar), (2, 800), 12.0,
                              True)
    options = {"start_offset": (0.05, math.radians(10))}
    a, _ = raw.reset(seed=seed, options=options)
    b, _ = resampled.reset(seed=seed, options=options)
    action = np.array([0.5, 0.1])
    a, *_ = raw.step(action)
    b, *_ = resampled.step(action)
    return a, b, resampled


def test_the_default_lidar_is_seen_unchanged():
    a, b, env = _pair(LidarSpec())
    assert env.observation_space == ScanObservation(gym.make(dock_env.ENV_ID, localizer=None)).observation_space
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_a_coarser_lidar_is_read_at_the_nearest_beam_angle():
    a, b, env = _pair(LidarSpec(n_beams=400))
    assert b["ranges"].shape == (2, 800) and env.observation_space.contains(b)
    np.testing.assert_array_equal(b["ranges"][:, 0::2], a["ranges"])  # beam 2k of 800 is beam k of 400
    np.testing.assert_array_equal(b["ranges"][:, 1::2], np.roll(a["ranges"], -1, axis=1))  # k + 1/2 rounds up


def test_a_shorter_lidar_reads_no_return_as_the_trained_range():
    a, b, _ = _pair(LidarSpec(range_max=3.0))
    near = a["ranges"] < 3.0
    assert near.any() and (~near).any()
    np.testing.assert_array_equal(b["ranges"][near], a["ranges"][near])
    np.testing.assert_array_equal(b["ranges"][~near], 12.0)


def test_another_number_of_units_or_field_of_view_is_refused():
    env = gym.make(dock_env.ENV_ID, localizer=None)
    with pytest.raises(ValueError, match="LidarSpec.mounts"):
        ResampledScan(env, (3, 800), 12.0, True)
    with pytest.raises(ValueError, match="LidarSpec.field_of_view"):
        ResampledScan(env, (2, 800), 12.0, False)
