"""The vectorised ray caster against pymunk's own segment queries (an independent oracle)."""

import math

import numpy as np
import pymunk
import pytest

from dock_env import CartSpec, LidarSpec, Pose2D, RobotSpec
from dock_env.lidar import LidarArray
from dock_env.raycast import cast_rays
from dock_env.scenarios import build_scene
from dock_env.scene import outline_segments


def _pymunk_ranges(space, origins_w, directions_w, max_range):
    """First-hit distance of each ray among the static shapes, from pymunk."""
    static_only = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ 1)
    out = np.full(len(origins_w), np.inf)
    for i, (o, d) in enumerate(zip(origins_w, directions_w, strict=True)):
        end = o + max_range * d
        hit = space.segment_query_first(tuple(o), tuple(end), 0.0, static_only)
        if hit is not None:
            out[i] = hit.alpha * max_range
    return out


@pytest.mark.parametrize("scenario, pose", [
    ("DC", Pose2D(-1.9, 0.05, math.radians(10))),
    ("TW", Pose2D(-1.0, -0.03, math.radians(-4))),
    ("TW", Pose2D(-0.5, 0.0, 0.0)),  # robot front already between the rails
    ("random", Pose2D(-2.0, 0.08, math.radians(18))),
])
def test_ranges_match_pymunk_segment_queries(scenario, pose):
    cart, robot = CartSpec(), RobotSpec()
    scene = build_scene(scenario, cart, np.random.default_rng(7), 1.36)
    lidar = LidarArray(LidarSpec(), robot)
    starts, ends = outline_segments(scene.solids)
    ranges, _, _ = lidar.true_ranges(pose, starts, ends)

    space = pymunk.Space()
    for solid in scene.solids:
        for part in solid.parts:
            shape = pymunk.Poly(space.static_body, [tuple(p) for p in part])
            shape.filter = pymunk.ShapeFilter(categories=2)
            space.add(shape)
    origins_w = pose.transform_points(lidar.origins)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    directions_w = lidar.directions @ np.array([[c, s], [-s, c]])
    expected = _pymunk_ranges(space, origins_w, directions_w, 12.0)
    expected = np.where(lidar.visible, expected, np.inf)

    finite = np.isfinite(expected)
    assert finite.sum() > 200
    np.testing.assert_array_equal(np.isfinite(ranges), finite)
    np.testing.assert_allclose(ranges[finite], expected[finite], atol=1e-6)


def test_self_occlusion_blocks_exactly_the_rays_entering_the_body():
    robot = RobotSpec()
    lidar = LidarArray(LidarSpec(), robot)
    probe = lidar.origins + 0.01 * lidar.directions  # 1 cm along each ray
    inside = (np.abs(probe[:, 0]) < robot.length / 2) & (np.abs(probe[:, 1]) < robot.width / 2)
    # a ray running exactly along one of the body's edges grazes it: either outcome is right
    along_edge = np.min(np.abs(lidar.directions[:, :1] * lidar.directions[:, 1:]), axis=1) < 1e-12
    assert along_edge.sum() == 8  # 4 per corner unit: both edges, both ways
    np.testing.assert_array_equal((~lidar.visible)[~along_edge], inside[~along_edge])
    # a corner-mounted unit sees 270 of its 360 degrees
    per_unit = lidar.visible.reshape(2, -1).mean(axis=1)
    np.testing.assert_allclose(per_unit, 0.75, atol=2 / 800)


def test_cast_rays_closed_form_square():
    # unit square centred at (2, 0); rays from the origin
    square = np.array([(1.5, -0.5), (2.5, -0.5), (2.5, 0.5), (1.5, 0.5)])
    angles = np.array([0.0, math.atan2(0.4, 1.5), math.pi])
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    ranges, index = cast_rays(np.zeros((3, 2)), dirs, square, np.roll(square, -1, axis=0))
    np.testing.assert_allclose(ranges[:2], [1.5, math.hypot(1.5, 0.4)], atol=1e-12)
    assert ranges[2] == np.inf and index[2] == -1
    assert index[0] == 3  # the left face (1.5, 0.5) -> (1.5, -0.5)


def test_noise_dropout_and_range_limits():
    spec = LidarSpec(range_sigma=0.01, range_sigma_per_m=0.0, dropout=0.2)
    lidar = LidarArray(spec, RobotSpec())
    wall = np.array([(1.0, -5.0), (1.0, 5.0)])  # a long wall 0.7 m in front of the mounts
    starts, ends = wall[1:], wall[:1]  # oriented so that its outside faces the robot
    pose = Pose2D(0.0, 0.0, 0.0)
    true, index, _ = lidar.true_ranges(pose, starts, ends)
    hits = index >= 0
    rng = np.random.default_rng(0)
    errors, kept = [], []
    for _ in range(50):
        scan = lidar.scan(pose, starts, ends, rng)
        measured = scan.ranges.reshape(-1)
        kept.append(np.isfinite(measured[hits]).mean())
        ok = np.isfinite(measured)
        errors.append(measured[ok] - true[ok])
        # every returned point lies on the wall within noise
        assert np.all(np.abs(scan.points[:, 0] - 1.0) < 0.06)
        assert np.all(measured[ok] >= spec.range_min)
    errors = np.concatenate(errors)
    assert abs(np.std(errors) - 0.01) < 0.001
    assert abs(np.mean(errors)) < 0.001
    # kept fraction: 1 - dropout, minus grazing rays beyond max_incidence
    assert 0.70 < np.mean(kept) < 0.80
