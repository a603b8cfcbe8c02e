"""Mixed pixels, incidence-dependent noise and dropout, mount calibration error: each against
its documented model, with binomial or chi-square bounds."""

import math

import numpy as np
import pytest
from scipy import stats

from dock_env import LidarSpec, Pose2D, RobotSpec
from dock_env.lidar import LidarArray
from dock_env.scene import outline_segments, rectangle

NOISELESS = {"range_sigma": 0.0, "range_sigma_per_m": 0.0, "dropout": 0.0, "max_incidence": math.pi / 2}
AT_ORIGIN = Pose2D(0.0, 0.0, 0.0)


def _wall_and_pillar():
    """A wall 3 m ahead (all of it within range) and a pillar in front of part of it: depth jumps of
    ~1.3 m at the pillar's sides."""
    return outline_segments([rectangle("wall", "w", 3.0, -7.0, 3.05, 7.0),
                             rectangle("pallet", "p", 1.5, -0.3, 1.7, 0.3)])


def _jump_neighbour(ranges: np.ndarray, min_jump: float) -> np.ndarray:
    """Independently of the code under test: the range of each beam's neighbour across the larger
    jump over ``min_jump`` on a full-circle unit, NaN where there is none."""
    out = np.full(ranges.shape, np.nan)
    best = np.zeros(ranges.shape)
    for shift in (1, -1):
        other = np.roll(ranges, shift, axis=1)
        with np.errstate(invalid="ignore"):
            jump = np.abs(other - ranges)
        better = np.isfinite(jump) & (jump > min_jump) & (jump > best)
        out[better], best[better] = other[better], jump[better]
    return out.reshape(-1)


def test_mixed_pixels_only_at_depth_jumps_between_the_two_surfaces_at_the_configured_rate():
    p, min_jump = 0.3, 0.1
    spec = LidarSpec(mixed_pixel_probability=p, mixed_pixel_min_jump=min_jump, **NOISELESS)
    lidar = LidarArray(spec, RobotSpec())
    starts, ends = _wall_and_pillar()
    true, _, _ = lidar.true_ranges(AT_ORIGIN, starts, ends)
    neighbour = _jump_neighbour(true.reshape(2, -1), min_jump)
    at_jump = np.isfinite(neighbour)
    assert at_jump.sum() >= 4
    n_scans, mixed_total = 400, 0
    for seed in range(n_scans):
        measured = lidar.scan(AT_ORIGIN, starts, ends, np.random.default_rng(seed)).ranges.reshape(-1)
        returned = np.isfinite(true)
        mixed = returned & (measured != true)
        assert not np.any(mixed & ~at_jump)  # never away from a depth discontinuity
        low, high = np.minimum(true, neighbour), np.maximum(true, neighbour)
        assert np.all((measured[mixed] > low[mixed]) & (measured[mixed] < high[mixed]))
        mixed_total += mixed.sum()
    trials = n_scans * at_jump.sum()
    lo, hi = stats.binom.ppf([1e-6, 1 - 1e-6], trials, p)
    assert lo <= mixed_total <= hi


def test_mixed_pixels_off_by_default_and_need_a_returning_neighbour():
    starts, ends = outline_segments([rectangle("pallet", "p", 1.5, -0.3, 1.7, 0.3)])  # nothing behind it
    spec = LidarSpec(mixed_pixel_probability=1.0, **NOISELESS)
    lidar = LidarArray(spec, RobotSpec())
    true, _, _ = lidar.true_ranges(AT_ORIGIN, starts, ends)
    scan = lidar.scan(AT_ORIGIN, starts, ends, np.random.default_rng(0))
    np.testing.assert_array_equal(scan.ranges.reshape(-1), true)  # edges against empty space stay sharp
    assert LidarSpec().mixed_pixel_probability == 0.0


def _wall_beside():
    """A long wall y = 1 (its face toward the robot): every beam meets it at its own incidence."""
    return outline_segments([rectangle("wall", "w", -30.0, 1.0, 30.0, 1.05)])


def test_incidence_dropout_follows_its_law():
    base, gain = 0.05, 0.5
    spec = LidarSpec(dropout=base, incidence_dropout_gain=gain, range_sigma=0.0, range_sigma_per_m=0.0,
                     max_incidence=math.pi / 2, range_max=60.0)
    lidar = LidarArray(spec, RobotSpec())
    starts, ends = _wall_beside()
    true, index, _ = lidar.true_ranges(AT_ORIGIN, starts, ends)
    hit = index >= 0
    sec = 1.0 / np.abs(lidar.directions[hit, 1])  # the wall's normal is y: cos(alpha) = |d_y|
    p = base + (1 - base) * (1 - np.exp(-gain * (sec - 1)))
    n_scans = 200
    dropped = sum((~np.isfinite(lidar.scan(AT_ORIGIN, starts, ends, np.random.default_rng(s)).ranges.reshape(-1)[hit]))
                  .sum() for s in range(n_scans))
    mean, sd = n_scans * p.sum(), math.sqrt(n_scans * np.sum(p * (1 - p)))
    assert abs(dropped - mean) < 5 * sd
    assert p.max() > 3 * base  # the law matters here: grazing beams drop far more often


def test_incidence_noise_follows_its_law():
    sigma0, gain = 0.01, 1.0
    spec = LidarSpec(range_sigma=sigma0, range_sigma_per_m=0.0, incidence_noise_gain=gain, dropout=0.0,
                     max_incidence=math.radians(80), range_max=60.0)
    lidar = LidarArray(spec, RobotSpec())
    starts, ends = _wall_beside()
    true, _, _ = lidar.true_ranges(AT_ORIGIN, starts, ends)
    residuals = []
    for seed in range(100):
        measured = lidar.scan(AT_ORIGIN, starts, ends, np.random.default_rng(seed)).ranges.reshape(-1)
        ok = np.isfinite(measured)
        sigma = sigma0 * (1 + gain * (1 / np.abs(lidar.directions[ok, 1]) - 1))
        residuals.append((measured[ok] - true[ok]) / sigma)
    z = np.concatenate(residuals)
    lo, hi = stats.chi2.ppf([1e-6, 1 - 1e-6], len(z)) / len(z)
    assert lo < np.mean(z**2) < hi


def test_mount_calibration_error_is_drawn_once_and_casts_from_the_true_mount():
    spec = LidarSpec(mount_sigma_xy=0.01, mount_sigma_yaw=0.02, **NOISELESS)
    nominal = LidarArray(spec, RobotSpec())
    errors = np.random.default_rng(5).standard_normal((2, 3)) * (0.01, 0.01, 0.02)
    episode = nominal.for_episode(np.random.default_rng(5))
    for m, true, (dx, dy, dyaw) in zip(spec.mounts, episode.mounts, errors, strict=True):
        assert (true.x, true.y, true.yaw) == pytest.approx((m.x + dx, m.y + dy, m.yaw + dyaw), abs=1e-15)
    starts, ends = outline_segments([rectangle("wall", "w", 3.0, -20.0, 3.05, 20.0)])
    scan = episode.scan(AT_ORIGIN, starts, ends, np.random.default_rng(0))
    unit = scan.beam_index // spec.n_beams
    true_mount = np.array([(m.x, m.y, m.yaw) for m in episode.mounts])[unit]
    local = nominal.local_angles[scan.beam_index % spec.n_beams]
    true_range = (3.0 - true_mount[:, 0]) / np.cos(true_mount[:, 2] + local)  # cast from the true mount
    expected = nominal.origins[scan.beam_index] + true_range[:, None] * nominal.directions[scan.beam_index]
    np.testing.assert_allclose(scan.points, expected, atol=1e-9)  # ... and reported with the nominal one
    assert np.max(np.abs(scan.points[:, 0] - 3.0)) > 0.01  # the wall is no longer where it is


def test_a_calibration_error_never_moves_a_corner_unit_into_its_own_body():
    spec = LidarSpec(mount_sigma_xy=0.005, mount_sigma_yaw=0.01)
    nominal = LidarArray(spec, RobotSpec())
    for seed in range(20):  # about a quarter of these draws put a unit inside the body outline
        np.testing.assert_array_equal(nominal.for_episode(np.random.default_rng(seed)).visible, nominal.visible)


def test_no_calibration_error_draws_nothing():
    lidar = LidarArray(LidarSpec(), RobotSpec())
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert lidar.for_episode(rng) is lidar
    assert rng.bit_generator.state == state
