"""CartDock-v0 with rotating, imperfect lidars (the "paper" sensor profile)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dock_env  # noqa: F401  (registers CartDock-v0)
from dock_env.lidar_presets import sensor_profile

ACTIONS = np.tile(np.array([[0.7, 0.2], [0.7, -0.3]], dtype=np.float32), (15, 1))


def _paper_env(**kwargs):
    return gym.make("CartDock-v0", scenario="DC", observation="scan", localizer=None, lidar=sensor_profile("paper"),
                    **kwargs)


def _rollout(env, seed):
    env.reset(seed=seed)
    scans = []
    for action in ACTIONS:
        env.step(action)
        scans.append(env.unwrapped.scan)
    return scans


def test_paper_profile_env_passes_the_checker():
    check_env(_paper_env().unwrapped, skip_render_check=True)


def test_same_seed_same_timed_scans_and_stamps():
    first, second = _rollout(_paper_env(), 3), _rollout(_paper_env(), 3)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_array_equal(a.points, b.points)
        assert a.stamp == b.stamp


def test_a_step_delivers_the_scan_completed_at_its_end():
    env = _paper_env()
    env.reset(seed=0)
    lidar = env.unwrapped._episode_lidar
    for step, action in enumerate(ACTIONS[:10], start=1):
        env.step(action)
        scan = env.unwrapped.scan
        assert env.unwrapped.world.time == pytest.approx(step * 0.1)
        assert scan.stamp == pytest.approx(step * 0.1 - lidar.scan_span)
        assert scan.point_times.min() >= 0 and scan.point_times.max() <= lidar.scan_span
        assert scan.time_increment == pytest.approx(0.1 / 800) and scan.scan_time == 0.1


def test_mount_calibration_is_per_episode():
    env = _paper_env().unwrapped
    env.reset(seed=1)
    mounts = env._episode_lidar.mounts
    env.step(ACTIONS[0])
    assert env._episode_lidar.mounts == mounts  # fixed within the episode
    env.reset(seed=2)
    assert env._episode_lidar.mounts != mounts
    assert all(m != nominal for m, nominal in zip(mounts, env.lidar_spec.mounts, strict=True))


def test_reading_timed_scans_changes_nothing_else():
    quiet = gym.make("CartDock-v0", scenario="DC", localizer=None, lidar=sensor_profile("paper"))
    reading = _paper_env()
    quiet.reset(seed=4)
    reading.reset(seed=4)
    for action in ACTIONS:
        _, _, _, _, info_q = quiet.step(action)
        _, _, _, _, info_r = reading.step(action)
        assert info_q["truth"] == info_r["truth"] and info_q["odometry"] == info_r["odometry"]


def test_default_env_scans_are_instantaneous_at_the_step_time():
    env = gym.make("CartDock-v0", scenario="SC", observation="scan", localizer=None)
    env.reset(seed=0)
    env.step(ACTIONS[0])
    env.step(ACTIONS[1])
    scan = env.unwrapped.scan
    assert scan.stamp == pytest.approx(0.2) and scan.time_increment == 0.0 and not scan.point_times.any()
