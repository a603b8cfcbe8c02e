import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dock_env import CartSpec, LidarSpec, Pose2D, RobotSpec, TaskSpec, compose, inverse, relative, wrap_angle
from dock_env.scene import cart_solids

coord = st.floats(-10, 10, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
poses = st.builds(Pose2D, coord, coord, angle)


@given(poses, poses)
def test_compose_equals_matrix_product(a, b):
    np.testing.assert_allclose(compose(a, b).matrix, a.matrix @ b.matrix, atol=1e-9)


@given(poses)
def test_inverse_equals_matrix_inverse(a):
    np.testing.assert_allclose(inverse(a).matrix, np.linalg.inv(a.matrix), atol=1e-9)


@given(poses, poses)
def test_relative_is_b_in_a(a, b):
    np.testing.assert_allclose(compose(a, relative(a, b)).matrix, b.matrix, atol=1e-9)


@given(poses, st.lists(st.tuples(coord, coord), min_size=1, max_size=5))
def test_transform_points_matches_homogeneous(a, pts):
    pts = np.array(pts)
    homogeneous = (a.matrix @ np.c_[pts, np.ones(len(pts))].T).T[:, :2]
    np.testing.assert_allclose(a.transform_points(pts), homogeneous, atol=1e-9)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(theta):
    w = wrap_angle(theta)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(theta), abs_tol=1e-6)
    assert math.isclose(math.sin(w), math.sin(theta), abs_tol=1e-6)


def test_wrap_angle_pi_maps_to_minus_pi():
    assert wrap_angle(math.pi) == -math.pi


def test_pose_rejects_non_finite():
    with pytest.raises(ValueError, match="Pose2D.yaw"):
        Pose2D(0.0, 0.0, float("nan"))


@pytest.mark.parametrize("spec, field_name, value", [
    (CartSpec, "rail_gap", -0.42), (CartSpec, "rail_length", 0.0), (CartSpec, "leg_length", 0.01),
    (CartSpec, "rail_thickness", float("inf")), (RobotSpec, "width", 0.0), (RobotSpec, "v_max", -1.0),
    (RobotSpec, "motor_lag", -0.1), (LidarSpec, "n_beams", 3), (LidarSpec, "dropout", 1.5),
    (LidarSpec, "range_max", 0.1), (TaskSpec, "tol_y", 0.0), (TaskSpec, "physics_substeps", 0),
])
def test_invalid_spec_names_the_field(spec, field_name, value):
    with pytest.raises(ValueError, match=f"{spec.__name__}.{field_name}"):
        spec(**{field_name: value})


def test_cart_rails_match_the_paper_geometry():
    cart = CartSpec(goal_offset=(0.1, -0.02))
    left, right = cart_solids(cart)
    # inner faces of the long sections are rail_gap apart, centred on the rail centre (pin - offset)
    inner_left = left.outline[:, 1].min()
    inner_right = right.outline[:, 1].max()
    assert math.isclose(inner_left - inner_right, 0.42, abs_tol=1e-12)
    assert math.isclose((inner_left + inner_right) / 2, 0.02, abs_tol=1e-12)
    # rails run from the mouth at -l/2 - x_off to the back at +l/2 - x_off
    assert math.isclose(left.outline[:, 0].min(), -0.6 - 0.1, abs_tol=1e-12)
    assert math.isclose(right.outline[:, 0].max(), 0.6 - 0.1, abs_tol=1e-12)
    # the legs reach leg_length outward from the inner faces; outlines are counter-clockwise
    assert math.isclose(left.outline[:, 1].max() - inner_left, 0.15, abs_tol=1e-12)
    for rail in (left, right):
        x, y = rail.outline[:, 0], rail.outline[:, 1]
        signed_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        expected = 1.2 * 0.03 + (0.15 - 0.03) * 0.03
        assert math.isclose(signed_area, expected, rel_tol=1e-12)
