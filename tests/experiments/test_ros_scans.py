"""LaserScan messages from the sim's scans and their merge (no ROS library needed)."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import dock_env
from dock_env import LidarSpec
from dock_env.deskew import deskew
from dock_env.lidar_presets import lidar_preset
from experiments.ros.scans import (
    Extrinsic,
    LaserScanFrontEnd,
    ScanMessage,
    lidar_spec_from_scans,
    merge_scans,
    quaternion_yaw,
    scan_messages,
    to_ns,
    yaw_quaternion,
)


def _scan(lidar: LidarSpec | None = None, steps: int = 3):
    env = gym.make(dock_env.ENV_ID, scenario="DC", localizer=None, lidar=lidar or LidarSpec())
    env.reset(seed=3)
    for _ in range(steps):
        _, _, _, _, info = env.step(np.array([0.6, 0.3]))
    return env.unwrapped, info


def test_fields_follow_the_lidar_spec():
    spec = LidarSpec(n_beams=400, rotation="cw", start_angle=-1.0, scan_period=0.1, phase_offsets=(0.0, 0.03))
    sim, info = _scan(spec)
    scan = sim.scan
    messages = scan_messages(scan, spec, info["time"])
    assert [msg.frame_id for msg in messages] == ["laser_0", "laser_1"]
    for j, msg in enumerate(messages):
        assert msg.angle_min == np.float32(-1.0)
        assert msg.angle_increment == np.float32(-spec.angle_increment)  # clockwise: decreasing angles
        assert msg.angle_max == np.float32(-1.0 - 399 * spec.angle_increment)
        assert msg.time_increment == np.float32(spec.time_increment) and msg.scan_time == np.float32(0.1)
        assert (msg.range_min, msg.range_max) == (np.float32(0.15), np.float32(12.0))
        assert msg.ranges.dtype == np.float32 and msg.ranges.shape == (400,)
        np.testing.assert_array_equal(msg.ranges, scan.ranges[j].astype(np.float32))  # inf: no return (REP 117)
        assert msg.stamp_ns == to_ns(scan.stamp + (0.0, 0.03)[j])  # the unit's first beam
    assert np.isinf(messages[0].ranges).any()


def test_merge_reproduces_the_env_points_within_float32():
    sim, info = _scan()
    scan = sim.scan
    merged = LaserScanFrontEnd(sim.lidar_spec)(scan, info["odometry"], info["time"], False)
    points, stamp = merged
    assert points.shape == scan.points.shape  # the same returns, in the same order
    assert np.max(np.abs(points - scan.points)) < 2e-6  # float32 ranges and angles, at up to 12 m
    assert stamp == pytest.approx(info["time"], abs=1e-9)


def test_timed_merge_deskews_like_the_stage():
    spec = LidarSpec(scan_period=0.1, phase_offsets=(0.0, 0.05))
    sim, info = _scan(spec)
    scan, now = sim.scan, info["time"]
    points, stamp = LaserScanFrontEnd(spec)(scan, info["odometry"], now, True)
    expected = deskew(scan.points, scan.point_times, info["odometry"], reference_time=now - scan.stamp)
    assert np.max(np.abs(points - expected)) < 2e-6
    assert stamp == pytest.approx(now, abs=1e-6)
    raw = merge_scans(scan_messages(scan, spec, now), LaserScanFrontEnd(spec).extrinsics)
    np.testing.assert_allclose(raw.point_times, scan.point_times, atol=1e-8)


def test_extrinsics_and_quaternions():
    for yaw in (0.0, 0.7, -math.pi / 4, 3.0):
        assert quaternion_yaw(*yaw_quaternion(yaw)) == pytest.approx(yaw, abs=1e-12)
    upside_down = Extrinsic.from_transform((0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0))  # roll pi
    message = ScanMessage("l", 0, np.float32(math.pi / 2), np.float32(math.pi / 2), np.float32(0.1), np.float32(0),
                          np.float32(0), np.float32(0.1), np.float32(5), np.array([1.0], dtype=np.float32))
    merged = merge_scans([message], [upside_down])
    np.testing.assert_allclose(merged.points, [[0.1, 0.2 - 1.0]], atol=1e-7)  # +y in the laser is -y in base


def test_invalid_ranges_and_fields():
    ranges = np.array([1.0, np.nan, np.inf, -np.inf, 0.05, 6.0, 2.0], dtype=np.float32)
    message = ScanMessage("l", 0, np.float32(0), np.float32(0.6), np.float32(0.1), np.float32(0), np.float32(0),
                          np.float32(0.1), np.float32(5), ranges)
    merged = merge_scans([message], [Extrinsic.from_transform((0, 0, 0), yaw_quaternion(0.0))])
    assert len(merged.points) == 2  # NaN, +-inf and values outside [range_min, range_max] are no returns
    with pytest.raises(ValueError, match="angle_increment"):
        ScanMessage("l", 0, np.float32(0), np.float32(0), np.float32(0), np.float32(0), np.float32(0),
                    np.float32(0.1), np.float32(5), ranges)
    with pytest.raises(ValueError, match="range_min"):
        ScanMessage("l", 0, np.float32(0), np.float32(0), np.float32(0.1), np.float32(0), np.float32(0),
                    np.float32(5), np.float32(1), ranges)
    with pytest.raises(ValueError, match="one extrinsic per scan"):
        merge_scans([message], [])


def test_stage_front_end_is_used():
    calls = []

    def front_end(scan, odometry, now, deskew):
        calls.append(now)
        return scan.points[:0], now

    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", front_end=front_end)
    _, info = env.reset(seed=0)
    assert calls == [0.0] and info["estimate"] is None  # an empty cloud: no estimate
    with pytest.raises(ValueError, match="front_end"):
        gym.make(dock_env.ENV_ID, front_end=3)


def test_cli_says_how_to_install_rosbags(monkeypatch, tmp_path, capsys):
    import importlib.util

    from experiments.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a))
    assert main(["replay", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "pip install 'cartdock[ros]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


GEOMETRY = ("n_beams", "field_of_view", "rotation", "start_angle", "scan_period", "range_min", "range_max")


@pytest.mark.parametrize("spec", [
    LidarSpec(), LidarSpec(n_beams=400, rotation="cw", start_angle=-1.0, scan_period=0.1, phase_offsets=(0.0, 0.03)),
    lidar_preset("hokuyo_ust10lx", range_sigma=0.004), lidar_preset("rplidar_a2", phase_offsets=(0.0, 0.05)),
], ids=["default", "cw-400-phased", "hokuyo-270", "a2-half-turn"])
def test_the_lidar_spec_is_read_back_from_its_laserscans(spec):
    sim, info = _scan(spec, steps=1)
    messages = scan_messages(sim.scan, spec, info["time"])
    derived = lidar_spec_from_scans(messages, LaserScanFrontEnd(spec).extrinsics,
                                    base=LidarSpec(range_sigma=spec.range_sigma))
    for key in GEOMETRY:
        expected, got = getattr(spec, key), getattr(derived, key)
        assert got == expected if isinstance(expected, str) else got == pytest.approx(expected, abs=1e-6), key
    assert derived.angle_increment == pytest.approx(spec.angle_increment, rel=1e-6)
    assert derived.range_sigma == spec.range_sigma  # not in a LaserScan: the base's
    for mount, expected in zip(derived.mounts, spec.mounts, strict=True):
        assert (mount.x, mount.y, mount.yaw) == pytest.approx((expected.x, expected.y, expected.yaw), abs=1e-9)
    np.testing.assert_allclose(derived.unit_phases, spec.unit_phases, atol=1e-9)


def test_an_upside_down_unit_is_read_as_one_sweeping_the_other_way():
    """Beam k of the derived spec (LidarSpec's formula: mu + start + s k dtheta) must point where the
    merge puts the mirrored unit's k-th return."""
    upside_down = Extrinsic.from_transform((0.2, -0.1, 0.3), (math.cos(0.35), math.sin(0.35), 0.0, 0.0))  # roll pi, yaw
    n, step, start = 8, 2 * math.pi / 8, 0.3
    message = ScanMessage("l", 0, np.float32(start), np.float32(start + 7 * step), np.float32(step), np.float32(0),
                          np.float32(0), np.float32(0.1), np.float32(5), np.full(n, 1.0, dtype=np.float32))
    derived = lidar_spec_from_scans([message], [upside_down])
    assert derived.rotation == "cw" and derived.n_beams == n and derived.full_circle
    mount = derived.mounts[0]
    k = np.arange(n)
    angles = mount.yaw + derived.start_angle - k * derived.angle_increment
    expected = np.c_[mount.x + np.cos(angles), mount.y + np.sin(angles)]
    np.testing.assert_allclose(merge_scans([message], [upside_down]).points, expected, atol=1e-6)


def test_units_that_differ_are_refused_naming_the_field():
    spec = LidarSpec()
    sim, info = _scan(spec, steps=1)
    first, second = scan_messages(sim.scan, spec, info["time"])
    coarse = replace(second, ranges=second.ranges[::2], angle_increment=np.float32(2 * second.angle_increment))
    with pytest.raises(ValueError, match="n_beams"):
        lidar_spec_from_scans([first, coarse], LaserScanFrontEnd(spec).extrinsics)
    with pytest.raises(ValueError, match="one extrinsic per scan"):
        lidar_spec_from_scans([first], [])
