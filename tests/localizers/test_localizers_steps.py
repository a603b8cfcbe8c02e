"""Each GR/CL step on synthetic input with a known, independently computed answer."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dock_env.specs import CartSpec
from localizers.cl import cart_from_lines, fit_line, select_clusters
from localizers.gr.estimation import kabsch_2d, pixel_to_metric, ransac_rigid, rigid_matrix
from localizers.gr.hfd import HFDConfig, complete_rails, detect_lines, geometric_filter, orient_lines, pair_descriptors
from localizers.gr.matcher import match_descriptors
from localizers.gr.pcpp import PixelGrid, reference_polylines, render, sample_polylines

finite = st.floats(-50, 50, allow_nan=False)
angles = st.floats(-math.pi, math.pi, allow_nan=False)


# ---------------------------------------------------------------- PCPP
def test_reference_pattern_is_two_mirrored_ls_shifted_by_the_goal_offset():
    cart = CartSpec(rail_gap=0.40, rail_length=1.0, leg_length=0.1, goal_offset=(0.05, -0.02))
    left, right = reference_polylines(cart)
    # leg tip -> corner -> back end; frame C is the rail centre + (x_off, y_off)
    np.testing.assert_allclose(left, [(-0.55, 0.32), (-0.55, 0.22), (0.45, 0.22)])
    np.testing.assert_allclose(right, [(-0.55, -0.28), (-0.55, -0.18), (0.45, -0.18)])


def test_sampled_polylines_stay_on_the_segments_and_respect_the_spacing():
    poly = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]]])
    pts = sample_polylines(poly, 0.01)
    on_first = np.isclose(pts[:, 1], 0.0) & (pts[:, 0] >= 0) & (pts[:, 0] <= 1)
    on_second = np.isclose(pts[:, 0], 1.0) & (pts[:, 1] >= 0) & (pts[:, 1] <= 0.5)
    assert np.all(on_first | on_second)
    xs = np.sort(pts[on_first, 0])
    assert np.max(np.diff(xs)) <= 0.01 + 1e-12


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=20), st.floats(0.001, 0.1))
def test_pixel_metre_round_trip(points, resolution):
    pts = np.array(points)
    grid = PixelGrid.around(pts, resolution, 3)
    px = grid.to_pixels(pts)
    np.testing.assert_allclose(grid.to_metres(px), pts, atol=1e-9)
    homog = np.c_[pts, np.ones(len(pts))] @ grid.matrix.T
    np.testing.assert_allclose(homog[:, :2], px, atol=1e-7)
    assert np.all(px >= 3 - 1e-9)  # the pad
    assert np.all(px[:, 0] < grid.shape[1]) and np.all(px[:, 1] < grid.shape[0])


def test_render_marks_the_rounded_pixel_of_each_point_and_dilates_by_the_dot_radius():
    grid = PixelGrid((0.0, 0.0), 0.01, (20, 30))
    pts = np.array([[0.052, 0.101], [0.2, 0.15]])  # -> (u, v) = (5, 10) and (20, 15)
    image = render(pts, grid, 0)
    assert image[10, 5] == 255 and image[15, 20] == 255 and image.sum() == 2 * 255
    assert render(pts, grid, 1)[9:12, 4:7].min() == 255
    assert render(np.array([[5.0, 5.0]]), grid, 0).sum() == 0  # outside the grid: ignored


# ---------------------------------------------------------------- HFD
CFG = HFDConfig(h_min=40, h_max=150, gap_max=30, w_min=75, w_max=95, theta_max=math.radians(5), rail_length=120,
                votes=10, theta_step=math.radians(0.5), max_lines=40)


def test_descriptors_of_known_line_pairs():
    lines = np.array([
        [[0, 0], [100, 0]],  # long line along u
        [[10, 84], [60, 84]],  # parallel, 84 px to its left
        [[20, -10], [20, -60]],  # perpendicular
        [[0, 30], [50, 40]],  # tilted: starts 30 px away, ends 40 px away
    ], dtype=float)
    pairs, des = pair_descriptors(lines)
    got = {tuple(p): d for p, d in zip(pairs.tolist(), des, strict=True)}
    np.testing.assert_allclose(got[(0, 1)], [84, 84, 0], atol=1e-12)
    np.testing.assert_allclose(got[(0, 2)], [10, 60, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(got[(0, 3)], [30, 40, math.atan2(10, 50)], atol=1e-12)
    assert (1, 0) not in got  # the longer line comes first


def test_orientation_puts_the_start_nearest_the_viewpoint():
    lines = np.array([[[100, 5], [10, 5]], [[10, -5], [100, -5]]], dtype=float)
    out = orient_lines(lines, np.array([0.0, 0.0]))
    np.testing.assert_array_equal(out[:, 0, 0], [10, 10])


def test_geometric_filter_keeps_only_rail_like_pairs():
    lines = np.array([
        [[0, 0], [120, 0]], [[0, 85], [110, 85]],  # a rail pair: 85 px apart, both ~l long
        [[0, 30], [120, 30]],  # too close to both
        [[0, -85], [200, -85]],  # right distance from line 0 but longer than h_max
        [[0, 170], [120, 180]],  # 85 px from line 1 but tilted by 4.8 deg and diverging to 95
    ], dtype=float)
    pairs, des = pair_descriptors(lines)
    kept = {tuple(sorted(p)) for p in pairs[geometric_filter(lines, pairs, des, CFG)].tolist()}
    assert (0, 1) in kept
    assert not any(2 in p or 3 in p for p in kept)


def test_complete_rails_aligns_the_secondary_end_and_extends_both_to_l():
    # left rail seen to its far end (u = 150), right rail truncated at u = 110; both 84 px apart
    lines = np.array([[[60, 0], [110, 0]], [[50, 84], [150, 84]]], dtype=float)
    keys, sides = complete_rails(lines, np.array([[1, 0]]), 120.0)
    np.testing.assert_array_equal(sides, [[1, 0]])  # (left, right)
    np.testing.assert_allclose(keys[0], [[30, 84], [150, 84], [30, 0], [150, 0]], atol=1e-12)


def test_complete_rails_slides_the_secondary_end_along_its_own_tilted_line():
    a = np.array([math.cos(0.02), math.sin(0.02)])
    left = np.array([[0.0, 84.0], [100.0, 84.0]])
    right = np.array([[0.0, 0.0], 70 * a])
    keys, _ = complete_rails(np.array([left, right]), np.array([[0, 1]]), 120.0)
    end_r = keys[0, 3]
    assert end_r[0] == pytest.approx(100.0)  # x = 0 in the primary (left) frame
    assert end_r[1] == pytest.approx(100 * math.tan(0.02))  # still on the right line
    np.testing.assert_allclose(keys[0, 2], end_r - 120 * a)


def test_detect_lines_finds_a_drawn_segment_and_nothing_in_noise_free_blank():
    image = np.zeros((100, 300), np.uint8)
    cv2.line(image, (20, 50), (220, 50), 255, 1)
    lines = orient_lines(detect_lines(image, CFG), np.array([0.0, 50.0]))
    assert len(lines) == 1
    np.testing.assert_allclose(lines[0], [[20, 50], [220, 50]], atol=1)
    assert len(detect_lines(np.zeros((50, 50), np.uint8), CFG)) == 0


# ---------------------------------------------------------------- matcher
def test_matcher_picks_the_nearest_actual_descriptor_for_each_reference():
    act = np.array([[80.0, 80.0, 0.0], [84.5, 83.5, 0.01], [90.0, 90.0, 0.0]])
    ref = np.array([[84.0, 84.0, 0.0], [91.0, 91.0, 0.0]])
    best, dist = match_descriptors(act, ref)
    np.testing.assert_array_equal(best, [1, 2])
    np.testing.assert_allclose(dist, [math.sqrt(0.5 + 1e-4), math.sqrt(2)])
    assert len(match_descriptors(np.zeros((0, 3)), ref)[0]) == 0


# ---------------------------------------------------------------- estimation
@settings(max_examples=100, deadline=None)
@given(angles, finite, finite, st.integers(2, 12), st.integers(0, 2**32 - 1))
def test_ransac_on_exact_correspondences_recovers_a_random_rigid_transform(theta, tx, ty, n, seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-100, 100, (n, 2))
    while np.linalg.norm(src[1] - src[0]) < 1.0:
        src = rng.uniform(-100, 100, (n, 2))
    truth = rigid_matrix(theta, tx, ty)
    dst = src @ truth[:2, :2].T + truth[:2, 2]
    found, inliers = ransac_rigid(src, dst, 0.5, 500, rng)
    assert inliers.all()
    np.testing.assert_allclose(found, truth, atol=1e-6)


def test_ransac_rejects_outliers_and_never_scales():
    rng = np.random.default_rng(1)
    src = rng.uniform(0, 200, (10, 2))
    truth = rigid_matrix(0.3, 12.0, -40.0)
    dst = src @ truth[:2, :2].T + truth[:2, 2]
    dst[[2, 7]] += (35.0, -20.0)
    found, inliers = ransac_rigid(src, dst, 1.0, 500, rng)
    assert inliers.tolist() == [k not in (2, 7) for k in range(10)]
    np.testing.assert_allclose(found, truth, atol=1e-9)
    scaled = ransac_rigid(src, 2.0 * src, 1e9, 500, rng)[0]
    assert np.linalg.det(scaled[:2, :2]) == pytest.approx(1.0)
    assert ransac_rigid(src[:1], dst[:1], 1.0, 10, rng) is None


def test_kabsch_weights_and_closed_form():
    src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    dst = np.array([[0.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])  # a quarter turn
    np.testing.assert_allclose(kabsch_2d(src, dst), rigid_matrix(math.pi / 2, 0.0, 0.0), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(angles, finite, finite, st.floats(0.001, 0.05), st.tuples(finite, finite), st.tuples(finite, finite))
def test_pixel_transform_converts_to_the_metric_transform(theta, tx, ty, res, o_ref, o_act):
    grid_ref = PixelGrid(o_ref, res, (10, 10))
    grid_act = PixelGrid(o_act, res, (10, 10))
    metric = rigid_matrix(theta, tx, ty)
    p_ref = np.array([[0.3, -0.2], [1.5, 0.7]])
    p_act = p_ref @ metric[:2, :2].T + metric[:2, 2]
    px = kabsch_2d(grid_ref.to_pixels(p_ref), grid_act.to_pixels(p_act))
    np.testing.assert_allclose(pixel_to_metric(px, grid_ref, grid_act), metric, atol=1e-6)


# ---------------------------------------------------------------- CL steps
def test_least_squares_line_and_degenerate_input():
    x = np.linspace(0, 2, 21)
    m, c = fit_line(np.c_[x, 0.25 * x - 0.3])
    assert (m, c) == (pytest.approx(0.25), pytest.approx(-0.3))
    assert fit_line(np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])) is None


def test_cluster_selection_takes_the_two_largest_left_first():
    pts = np.r_[np.c_[np.zeros(5), np.full(5, -1.0)], np.c_[np.zeros(9), np.full(9, 2.0)],
                np.c_[np.zeros(7), np.full(7, 1.0)], np.zeros((3, 2))]
    labels = np.r_[np.zeros(5), np.ones(9), np.full(7, 2), np.full(3, -1)].astype(int)
    assert select_clusters(pts, labels, 5) == (1, 2)
    assert select_clusters(pts, labels, 8) is None


def test_cl_pin_from_the_mean_line_and_the_farthest_points():
    cart = CartSpec(rail_length=1.2, goal_offset=(0.1, 0.02))
    # mean line y = tan(0.1) x + 0.05, far x = 2.0 and 2.2 -> end frame at x = 2.1
    pose = cart_from_lines(math.tan(0.1), 0.05, (2.0, 2.2), cart)
    end = np.array([2.1, math.tan(0.1) * 2.1 + 0.05])
    expected = end + np.array([[math.cos(0.1), -math.sin(0.1)], [math.sin(0.1), math.cos(0.1)]]) @ [0.1 - 0.6, 0.02]
    assert (pose.x, pose.y, pose.yaw) == (pytest.approx(expected[0]), pytest.approx(expected[1]), pytest.approx(0.1))

