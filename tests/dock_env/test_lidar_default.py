"""The default lidar is what it always was: instantaneous scans, bit for bit.

Two independent references: a frozen copy of the numpy scan that CartDock used before per-beam
timing existed (dock_env/lidar.py at commit 011f1a7), and the digest of an env rollout's scans
computed by running that commit's code (``_rollout_digest`` uses only API it already had).
"""

import hashlib
import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401  (registers CartDock-v0)
from dock_env import CartSpec, LidarSpec, Pose2D, RobotSpec
from dock_env.lidar import LidarArray
from dock_env.scenarios import build_scene
from dock_env.scene import outline_segments

# the paper scenes' rollouts of main 1d63777 (`random` left out since its clutter is redrawn to keep the
# approach corridor clear, dock_env.scenarios), points to the micrometre: the same digest under the AVX2
# and the AVX-512 OpenBLAS kernels (OPENBLAS_CORETYPE Haswell, SkylakeX); the code of this digest gives
# 1d63777's exact one (76337c57...) under the AVX-512 kernels
ROLLOUT_DIGEST = "dc089da871b73fcd32267e3791277fbbc515b50d1797e2c317a20af5a558c859"


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _reference_fans(origins, yaws, directions, starts, ends):
    """cast_fans as of 011f1a7 (numpy, full-circle counter-clockwise units)."""
    n_units = len(origins)
    n_beams = len(directions) // n_units
    step = 2.0 * math.pi / n_beams
    ranges, index = np.full(len(directions), np.inf), np.full(len(directions), -1)
    cos_incidence = np.full(len(directions), np.nan)
    edges = ends - starts
    rel_p = starts[None, :, :] - origins[:, None, :]
    unit, edge = np.nonzero(_cross2(edges[None], -rel_p) < 0.0)
    rel_p = rel_p[unit, edge]
    rel_q = ends[edge] - origins[unit]
    bearing_p = (np.arctan2(rel_p[:, 1], rel_p[:, 0]) - yaws[unit]) % (2 * math.pi)
    bearing_q = (np.arctan2(rel_q[:, 1], rel_q[:, 0]) - yaws[unit]) % (2 * math.pi)
    ccw = _cross2(rel_p, rel_q) > 0.0
    arc_start = np.where(ccw, bearing_p, bearing_q)
    width = (np.where(ccw, bearing_q, bearing_p) - arc_start) % (2 * math.pi)
    k0 = np.floor(arc_start / step).astype(np.int64)
    count = np.floor((arc_start + width) / step).astype(np.int64) - k0 + 2
    pair = np.repeat(np.arange(len(k0)), count)
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    beam = unit[pair] * n_beams + (k0[pair] + offset) % n_beams
    d, e, w = directions[beam], edges[edge[pair]], rel_p[pair]
    den = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        u = (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / den
    ok = (np.abs(den) > 1e-9) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    beam, t, pair, den = beam[ok], t[ok], pair[ok], den[ok]
    np.minimum.at(ranges, beam, t)
    nearest = t == ranges[beam]
    won, hit_edge = beam[nearest], edge[pair[nearest]]
    index[won] = hit_edge
    cos_incidence[won] = np.abs(den[nearest]) / np.hypot(edges[:, 0], edges[:, 1])[hit_edge]
    return ranges, index, cos_incidence


def _reference_scan(lidar: LidarArray, pose: Pose2D, starts, ends, rng):
    """LidarArray.scan as of 011f1a7: (ranges (n_rays,), points, beam index)."""
    spec = lidar.spec
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    a = np.array([[c, -s], [s, c]])
    b = -np.array([pose.x, pose.y]) @ a
    mounts = np.array([(m.x, m.y) for m in spec.mounts])
    yaws = np.array([m.yaw for m in spec.mounts])
    ranges, index, cos_incidence = _reference_fans(mounts, yaws, lidar.directions, starts @ a + b, ends @ a + b)
    ranges[~lidar.visible], index[~lidar.visible] = np.inf, -1
    beams = np.flatnonzero(index >= 0)
    cos_incidence, true_range = cos_incidence[beams], ranges[beams]
    measured = true_range + rng.standard_normal(len(beams)) * (spec.range_sigma + spec.range_sigma_per_m * true_range)
    valid = (rng.random(len(beams)) >= spec.dropout) & (cos_incidence >= math.cos(spec.max_incidence))
    valid &= (measured >= spec.range_min) & (measured <= spec.range_max)
    beams, measured = beams[valid], measured[valid]
    all_ranges = np.full(lidar.n_rays, np.inf)
    all_ranges[beams] = measured
    return all_ranges, lidar.origins[beams] + measured[:, None] * lidar.directions[beams], beams


@pytest.mark.parametrize("scenario", ["SC", "DC", "TW", "random"])
def test_default_scans_equal_the_reference_bit_for_bit(scenario):
    starts, ends = outline_segments(build_scene(scenario, CartSpec(), np.random.default_rng(7), 1.36).solids)
    lidar = LidarArray(LidarSpec(), RobotSpec())
    poses = np.random.default_rng(11)
    for k in range(40):
        pose = Pose2D(poses.uniform(-2.4, -0.3), poses.uniform(-0.15, 0.15), poses.uniform(-0.5, 0.5))
        scan = lidar.scan(pose, starts, ends, np.random.default_rng(k))
        ranges, points, beams = _reference_scan(lidar, pose, starts, ends, np.random.default_rng(k))
        np.testing.assert_array_equal(scan.ranges.reshape(-1), ranges)
        np.testing.assert_array_equal(scan.points, points)
        np.testing.assert_array_equal(scan.beam_index, beams)
        assert scan.stamp == 0.0 and scan.time_increment == 0.0 and not scan.point_times.any()


def _rollout_digest() -> str:
    """sha256 of the scan observations, beam indices and points (to the micrometre: the BLAS kernel
    numpy picks for the machine moves a point by ~1e-15 m) of seeded random rollouts in every paper
    scenario."""
    digest = hashlib.sha256()
    for scenario in ("SC", "SW", "DC", "TW"):
        env = gym.make("CartDock-v0", scenario=scenario, observation="scan", localizer=None)
        obs, _ = env.reset(seed=3)
        digest.update(obs.tobytes())
        rng = np.random.default_rng(5)
        for _ in range(60):
            action = rng.uniform(-1, 1, 2)
            action[0] = abs(action[0])
            obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
            digest.update(obs.tobytes())
            digest.update(np.round(env.unwrapped.scan.points, 6).tobytes())
            digest.update(env.unwrapped.scan.beam_index.tobytes())
            if terminated or truncated:
                obs, _ = env.reset(seed=4)
                digest.update(obs.tobytes())
    return digest.hexdigest()


def test_default_env_rollout_matches_the_digest_of_the_code_before_timing():
    assert _rollout_digest() == ROLLOUT_DIGEST
