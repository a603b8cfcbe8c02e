"""Per-beam timing of a rotating lidar, against closed-form geometry, and de-skew."""

import math

import numpy as np
import pytest

from dock_env import LidarSpec, Pose2D, RobotSpec
from dock_env.deskew import deskew, twist_displacement
from dock_env.lidar import LidarArray
from dock_env.raycast import cast_rays
from dock_env.scenarios import build_scene
from dock_env.scene import outline_segments, rectangle
from dock_env.specs import CartSpec
from dock_env.trajectory import PoseTrack

WALL_X = 3.0  # the front face of a wall x in [3, 3.05], |y| <= 20, in the world
NOISELESS = {"range_sigma": 0.0, "range_sigma_per_m": 0.0, "dropout": 0.0, "max_incidence": math.pi / 2}


def _wall():
    return outline_segments([rectangle("wall", "w", WALL_X, -20.0, WALL_X + 0.05, 20.0)])


def _twist_track(start: Pose2D, v: float, omega: float, duration: float, dt: float) -> PoseTrack:
    """Poses of a body moving with constant (v, omega) from ``start``, sampled every ``dt``."""
    times = np.arange(0.0, duration + dt / 2, dt)
    rel = twist_displacement(v, omega, times)
    c, s = math.cos(start.yaw), math.sin(start.yaw)
    return PoseTrack(times, np.stack([start.x + c * rel[:, 0] - s * rel[:, 1], start.y + s * rel[:, 0] + c * rel[:, 1],
                                      start.yaw + rel[:, 2]], axis=1))


def _spec(**kw) -> LidarSpec:
    return LidarSpec(n_beams=720, scan_period=0.1, **{**NOISELESS, **kw})


def _distance_to_outline(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest segment."""
    e = ends - starts
    w = points[:, None, :] - starts[None]
    along = np.clip(np.sum(w * e, axis=2) / np.sum(e * e, axis=1), 0.0, 1.0)
    gap = w - along[..., None] * e
    return np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=1)


@pytest.mark.parametrize("rotation", ["ccw", "cw"])
def test_straight_drive_each_point_is_the_wall_hit_at_its_own_time(rotation):
    spec = _spec(rotation=rotation, phase_offsets=(0.0, 0.03))
    lidar = LidarArray(spec, RobotSpec())
    v = 0.3
    track = PoseTrack([0.0, 0.2], [(0.0, 0.0, 0.0), (v * 0.2, 0.0, 0.0)])  # straight along +x
    starts, ends = _wall()
    scan = lidar.scan(track, starts, ends, np.random.default_rng(0))
    assert scan.stamp == pytest.approx(0.2 - lidar.scan_span)
    assert scan.time_increment == pytest.approx(0.1 / 720) and scan.scan_time == 0.1
    unit = scan.beam_index // spec.n_beams
    mount = np.array([(m.x, m.y) for m in spec.mounts])[unit]
    angle = np.array([m.yaw for m in spec.mounts])[unit] + lidar.local_angles[scan.beam_index % spec.n_beams]
    d = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    travelled = v * scan.point_times  # along x, since the stamp
    on_wall = d[:, 0] > 0
    assert on_wall.sum() > 150
    expected_range = (WALL_X - v * scan.stamp - travelled - mount[:, 0]) / d[:, 0]
    expected = mount + expected_range[:, None] * d
    np.testing.assert_allclose(scan.points[on_wall], expected[on_wall], atol=1e-6)
    # the skewed point plus the travel since the stamp is where the beam met the wall, in R at the stamp
    np.testing.assert_allclose(scan.points[on_wall, 0] + travelled[on_wall], WALL_X - v * scan.stamp, atol=1e-6)
    assert np.ptp(travelled[on_wall]) > 0.02  # the skew is real: ~3 cm over the scan


def test_turning_in_place_skews_each_point_by_omega_times_its_time():
    spec = _spec(rotation="cw")
    lidar = LidarArray(spec, RobotSpec())
    omega = 0.5
    track = PoseTrack([0.0, 0.05, 0.1], [(0.0, 0.0, 0.0), (0.0, 0.0, 0.025), (0.0, 0.0, 0.05)])
    starts, ends = _wall()
    scan = lidar.scan(track, starts, ends, np.random.default_rng(0))
    assert scan.stamp == pytest.approx(0.1 - lidar.scan_span)
    yaw_at_stamp = omega * scan.stamp
    turn = omega * scan.point_times  # the robot's rotation since the stamp, about R's origin
    p = scan.points
    assert len(p) > 150

    def world_x(rotation):
        return np.cos(yaw_at_stamp + rotation) * p[:, 0] - np.sin(yaw_at_stamp + rotation) * p[:, 1]

    np.testing.assert_allclose(world_x(turn), WALL_X, atol=1e-6)
    # without that rotation the points are off the wall by up to ~ omega T r
    assert np.max(np.abs(world_x(0.0) - WALL_X)) > 0.05


def test_an_at_rest_timed_scan_is_the_instantaneous_scan_with_times():
    starts, ends = outline_segments(build_scene("DC", CartSpec(), np.random.default_rng(1), 1.36).solids)
    pose = Pose2D(-1.9, 0.03, 0.1)
    instant = LidarArray(LidarSpec(), RobotSpec()).scan(pose, starts, ends, np.random.default_rng(3))
    timed_array = LidarArray(LidarSpec(scan_period=0.1), RobotSpec())
    timed = timed_array.scan(PoseTrack.at_rest(pose, time=2.0), starts, ends, np.random.default_rng(3))
    np.testing.assert_array_equal(timed.beam_index, instant.beam_index)
    np.testing.assert_allclose(timed.points, instant.points, atol=1e-9)
    np.testing.assert_array_equal(timed.point_times, timed_array.beam_times[timed.beam_index])
    assert instant.stamp == 0.0 and instant.time_increment == 0.0 and not instant.point_times.any()
    assert timed.stamp == pytest.approx(2.0 - 0.1 * 799 / 800)


@pytest.mark.parametrize("v, omega", [(0.3, 0.0), (0.3, 0.5), (-0.2, -0.8)])
def test_deskew_recovers_the_instantaneous_scan_at_the_stamp(v, omega):
    starts, ends = outline_segments(build_scene("TW", CartSpec(), np.random.default_rng(2), 1.36).solids)
    spec = _spec(phase_offsets=(0.0, 0.05))
    lidar = LidarArray(spec, RobotSpec())
    track = _twist_track(Pose2D(-2.0, 0.02, 0.05), v, omega, 0.2, 1e-4)  # dense: chords = arcs within 1e-9 m
    scan = lidar.scan(track, starts, ends, np.random.default_rng(0))
    stamp_pose = Pose2D(*track.poses_at([scan.stamp])[0])
    starts_r, ends_r = (inverse_points(stamp_pose, x) for x in (starts, ends))
    skewed_gap = _distance_to_outline(scan.points, starts_r, ends_r)
    fixed = deskew(scan.points, scan.point_times, (v, omega))
    assert np.max(_distance_to_outline(fixed, starts_r, ends_r)) < 1e-6
    assert np.max(skewed_gap) > 0.01
    # the instantaneous scan at the stamp sees the same points: a beam from the mount towards a
    # de-skewed point meets the scene there (unless the moving unit saw past an edge it now hides)
    unit = scan.beam_index // spec.n_beams
    mount = np.array([(m.x, m.y) for m in spec.mounts])[unit]
    direction = (fixed - mount) / np.linalg.norm(fixed - mount, axis=1)[:, None]
    recast, _ = cast_rays(mount, direction, starts_r, ends_r)
    agree = np.abs(recast - np.linalg.norm(fixed - mount, axis=1)) < 1e-6
    assert agree.mean() > 0.99


def test_deskew_to_a_reference_time_and_with_a_pose_callable():
    starts, ends = _wall()
    lidar = LidarArray(_spec(), RobotSpec())
    v, omega = 0.3, 0.4
    track = _twist_track(Pose2D(0.0, 0.0, 0.0), v, omega, 0.1, 1e-4)
    scan = lidar.scan(track, starts, ends, np.random.default_rng(0))
    end = scan.point_times.max()
    by_twist = deskew(scan.points, scan.point_times, (v, omega), reference_time=end)
    by_track = deskew(scan.points, scan.point_times, lambda t: track.poses_at(scan.stamp + t), reference_time=end)
    np.testing.assert_allclose(by_track, by_twist, atol=1e-6)
    end_pose = Pose2D(*track.poses_at([scan.stamp + end])[0])
    starts_r, ends_r = (inverse_points(end_pose, x) for x in (starts, ends))
    assert np.max(_distance_to_outline(by_twist, starts_r, ends_r)) < 1e-6


def test_deskew_with_noise_stays_within_noise_and_beats_the_skewed_scan():
    starts, ends = _wall()
    sigma = 0.002
    lidar = LidarArray(_spec(range_sigma=sigma), RobotSpec())
    v, omega = 0.4, 1.0
    track = _twist_track(Pose2D(0.0, 0.0, 0.0), v, omega, 0.1, 1e-4)
    scan = lidar.scan(track, starts, ends, np.random.default_rng(4))
    fixed = deskew(scan.points, scan.point_times, (v, omega))
    stamp_pose = Pose2D(*track.poses_at([scan.stamp])[0])
    starts_r, ends_r = (inverse_points(stamp_pose, x) for x in _wall())
    gap_fixed = _distance_to_outline(fixed, starts_r, ends_r)
    gap_skewed = _distance_to_outline(scan.points, starts_r, ends_r)
    assert np.max(gap_fixed) < 5 * sigma
    assert np.mean(gap_skewed) > 5 * np.mean(gap_fixed)


def test_deskew_rejects_bad_input():
    with pytest.raises(ValueError, match="points"):
        deskew(np.zeros((3, 3)), np.zeros(3), (0.1, 0.0))
    with pytest.raises(ValueError, match="motion"):
        deskew(np.zeros((3, 2)), np.zeros(3), "fast")
    with pytest.raises(ValueError, match="motion"):
        deskew(np.zeros((3, 2)), np.zeros(3), lambda t: np.zeros((2, 3)))


def test_twist_displacement_is_the_se2_exponential():
    v, omega, dt = 0.3, 0.7, np.array([0.0, 0.05, 0.1])
    rel = twist_displacement(v, omega, dt)
    np.testing.assert_allclose(rel[:, 0], v * np.sin(omega * dt) / omega, atol=1e-15)
    np.testing.assert_allclose(rel[:, 1], v * (1 - np.cos(omega * dt)) / omega, atol=1e-15)
    np.testing.assert_allclose(twist_displacement(v, 0.0, dt), np.stack([v * dt, 0 * dt, 0 * dt], axis=1))


def test_pose_track_interpolates_on_the_circle_and_holds_before_its_start():
    track = PoseTrack([0.0, 1.0], [(0.0, 0.0, math.pi - 0.1), (1.0, 2.0, -math.pi + 0.1)])
    poses = track.poses_at([-1.0, 0.5, 1.0])
    np.testing.assert_allclose(poses[0], (0.0, 0.0, math.pi - 0.1))
    np.testing.assert_allclose(poses[1], (0.5, 1.0, math.pi))  # through pi, not through 0
    with pytest.raises(ValueError, match="after the track"):
        track.poses_at([1.5])
    with pytest.raises(ValueError, match="increasing"):
        PoseTrack([0.0, 0.0], [(0, 0, 0), (1, 0, 0)])


def inverse_points(pose: Pose2D, points: np.ndarray) -> np.ndarray:
    """World points in the frame ``pose``."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    d = points - (pose.x, pose.y)
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


@pytest.mark.parametrize("scenario, seed, duration", [("DC", 0, 0.2), ("TW", 1, 0.2), ("random", 2, 0.2),
                                                      ("random", 3, 0.2), ("DC", 4, 0.1), ("TW", 5, 0.04)])
def test_timed_ranges_match_brute_force_casting_from_each_beams_own_pose(scenario, seed, duration):
    """Fans with slack (5 sub-steps per scan, fast motion) miss no hit of casting every beam
    against every segment from its own interpolated pose in the world frame, also when the scan
    began before the track (the robot at rest there, as at an episode's start)."""
    rng = np.random.default_rng(seed)
    starts, ends = outline_segments(build_scene(scenario, CartSpec(), rng, 1.36).solids)
    spec = LidarSpec(scan_period=0.1, rotation="cw", phase_offsets=(0.0, 0.07), **NOISELESS)
    lidar = LidarArray(spec, RobotSpec())
    start = Pose2D(rng.uniform(-2.2, -1.3), rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3))  # lidars outside solids
    track = _twist_track(start, 0.4, rng.choice([-1.0, 1.0]), duration, 0.02)
    ranges, _, _ = lidar.true_ranges(track, starts, ends)

    poses = track.poses_at(np.minimum(track.end_time - lidar.scan_span + lidar.beam_times, track.end_time))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    m, d = lidar.origins, lidar.directions  # no calibration error: the nominal beams are cast
    origins_w = np.stack([poses[:, 0] + c * m[:, 0] - s * m[:, 1], poses[:, 1] + s * m[:, 0] + c * m[:, 1]], axis=1)
    directions_w = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)
    expected, _ = cast_rays(origins_w, directions_w, starts, ends)
    expected[~lidar.visible] = np.inf
    finite = np.isfinite(expected)
    assert finite.sum() > 200
    np.testing.assert_array_equal(np.isfinite(ranges), finite)
    np.testing.assert_allclose(ranges[finite], expected[finite], atol=1e-9)
