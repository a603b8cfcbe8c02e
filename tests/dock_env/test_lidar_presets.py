"""Lidar presets carry their datasheet figures; timing fields are validated."""

import math

import numpy as np
import pytest

from dock_env import LidarSpec, Pose2D, RobotSpec
from dock_env.lidar import LidarArray
from dock_env.lidar_presets import LIDAR_PRESETS, lidar_preset, mount_preset, sensor_profile
from dock_env.raycast import cast_rays
from dock_env.scenarios import build_scene
from dock_env.scene import outline_segments
from dock_env.specs import CartSpec

# name: (range min, max (m), sample rate (Hz), scan rate (Hz), resolution (deg), field of view (deg), sweep)
DATASHEETS = {
    "rplidar_a2": (0.15, 12.0, 8000, 10, 0.45, 360, "cw"),
    "rplidar_a3": (0.2, 25.0, 16000, 10, 0.225, 360, "cw"),
    "rplidar_s2": (0.05, 30.0, 32000, 10, 0.1125, 360, "cw"),
    "hokuyo_ust10lx": (0.06, 10.0, 1081 * 40, 40, 0.25, 270, "ccw"),
}


@pytest.mark.parametrize("name", sorted(DATASHEETS))
def test_presets_carry_their_datasheet_figures(name):
    range_min, range_max, sample_rate, scan_rate, resolution, fov, sweep = DATASHEETS[name]
    spec = lidar_preset(name)
    assert (spec.range_min, spec.range_max, spec.rotation) == (range_min, range_max, sweep)
    assert spec.scan_period == pytest.approx(1 / scan_rate)
    assert math.degrees(spec.angle_increment) == pytest.approx(resolution)
    assert math.degrees(spec.field_of_view) == pytest.approx(fov)
    assert spec.n_beams * scan_rate == pytest.approx(sample_rate)  # one revolution's samples
    assert spec.time_increment == pytest.approx(spec.scan_period * resolution / 360)
    assert set(DATASHEETS) == set(LIDAR_PRESETS)


def test_datasheet_accuracies_are_three_sigma():
    assert lidar_preset("rplidar_s2").range_sigma == pytest.approx(0.030 / 3)
    assert lidar_preset("hokuyo_ust10lx").range_sigma == pytest.approx(0.040 / 3)


def test_a_270_degree_unit_fires_from_minus_to_plus_135_degrees():
    lidar = LidarArray(lidar_preset("hokuyo_ust10lx"), RobotSpec())
    assert math.degrees(lidar.local_angles[0]) == pytest.approx(-135.0)
    assert math.degrees(lidar.local_angles[-1]) == pytest.approx(135.0)
    assert np.all(np.diff(lidar.local_angles) > 0)  # counter-clockwise sweep


@pytest.mark.parametrize("spec", [lidar_preset("hokuyo_ust10lx", scan_period=0.0),
                                  lidar_preset("rplidar_a2", scan_period=0.0),
                                  lidar_preset("rplidar_s2", scan_period=0.0, mounts=mount_preset("diagonal"))],
                         ids=["ust10lx", "a2", "s2-diagonal"])
def test_instantaneous_preset_ranges_match_casting_every_beam(spec):
    starts, ends = outline_segments(build_scene("TW", CartSpec(), np.random.default_rng(3), 1.36).solids)
    pose = Pose2D(-1.7, 0.04, math.radians(8))
    lidar = LidarArray(spec, RobotSpec())
    ranges, _, _ = lidar.true_ranges(pose, starts, ends)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    rot = np.array([[c, s], [-s, c]])
    expected, _ = cast_rays(pose.transform_points(lidar.origins), lidar.directions @ rot, starts, ends)
    expected[~lidar.visible] = np.inf
    np.testing.assert_array_equal(np.isfinite(ranges), np.isfinite(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(ranges[finite], expected[finite], atol=1e-9)


def test_unknown_names_and_fields_list_the_valid_ones():
    with pytest.raises(ValueError, match="rplidar_a2.*hokuyo_ust10lx"):
        lidar_preset("velodyne")
    with pytest.raises(ValueError, match="front_corners, diagonal"):
        mount_preset("roof")
    with pytest.raises(ValueError, match="default, paper"):
        sensor_profile("best")
    with pytest.raises(ValueError, match="scan_rate"):
        lidar_preset("rplidar_a2", scan_rate=10)


def test_overrides_and_mount_layouts():
    spec = lidar_preset("rplidar_a3", dropout=0.1, mounts=mount_preset("diagonal"))
    assert spec.dropout == 0.1 and spec.n_beams == 1600
    robot = RobotSpec()
    front_left, rear_right = mount_preset("diagonal", robot)
    assert (front_left.x, front_left.y) == (robot.length / 2, robot.width / 2)
    assert (rear_right.x, rear_right.y) == (-robot.length / 2, -robot.width / 2)
    for m in (front_left, rear_right):  # facing outward, along the body's diagonal through the corner
        assert m.x * math.cos(m.yaw) + m.y * math.sin(m.yaw) > 0
    assert mount_preset("front_corners") == LidarSpec().mounts


def test_profiles():
    assert sensor_profile("default") == LidarSpec()
    paper = sensor_profile("paper")
    a2 = lidar_preset("rplidar_a2")
    assert (paper.n_beams, paper.scan_period, paper.rotation) == (a2.n_beams, 0.1, "cw")
    assert paper.unit_phases == (0.0, 0.05)
    assert paper.mixed_pixel_probability > 0 and paper.incidence_noise_gain > 0 and paper.incidence_dropout_gain > 0
    assert paper.mount_sigma_xy > 0 and paper.mount_sigma_yaw > 0
    assert sensor_profile("paper", mixed_pixel_probability=0.0).mixed_pixel_probability == 0.0


def test_the_default_stays_instantaneous():
    spec = LidarSpec()
    assert spec.scan_period == 0.0 and spec.time_increment == 0.0 and spec.unit_phases == (0.0, 0.0)
    assert spec.rotation == "ccw" and spec.field_of_view == 2 * math.pi and spec.start_angle == 0.0
    assert not any(getattr(spec, f) for f in ("mixed_pixel_probability", "incidence_noise_gain",
                                              "incidence_dropout_gain", "mount_sigma_xy", "mount_sigma_yaw"))


@pytest.mark.parametrize("field, kwargs", [
    ("scan_period", {"scan_period": -0.1}),
    ("phase_offsets", {"scan_period": 0.1, "phase_offsets": (0.0, 0.1)}),
    ("phase_offsets", {"scan_period": 0.1, "phase_offsets": (-0.01, 0.0)}),
    ("phase_offsets", {"scan_period": 0.0, "phase_offsets": (0.0, 0.01)}),
    ("phase_offsets", {"scan_period": 0.1, "phase_offsets": (0.0,)}),
    ("rotation", {"rotation": "up"}),
    ("field_of_view", {"field_of_view": 0.0}),
    ("field_of_view", {"field_of_view": 7.0}),
    ("start_angle", {"start_angle": 4.0}),
    ("mixed_pixel_probability", {"mixed_pixel_probability": 1.5}),
    ("mixed_pixel_min_jump", {"mixed_pixel_min_jump": 0.0}),
    ("incidence_noise_gain", {"incidence_noise_gain": -1.0}),
    ("incidence_dropout_gain", {"incidence_dropout_gain": -1.0}),
    ("mount_sigma_xy", {"mount_sigma_xy": -0.001}),
    ("mount_sigma_yaw", {"mount_sigma_yaw": float("nan")}),
])
def test_invalid_timing_and_effects_name_the_field(field, kwargs):
    with pytest.raises(ValueError, match=f"LidarSpec.{field}"):
        LidarSpec(**kwargs)
