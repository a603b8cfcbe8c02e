"""Each reading of an ambiguous step of the paper's GR (README, "Auditing the paper's GR") on a
constructed input whose answer is worked out by hand in the test."""

import math

import numpy as np
import pytest

import localizers
from dock_env.geometry import Pose2D
from dock_env.specs import CartSpec
from localizers.gr.estimation import ransac_rigid, rigid_matrix
from localizers.gr.hfd import HFDConfig, complete_rails, geometric_filter, pair_descriptors
from localizers.registry import GR_READINGS

CFG = HFDConfig(h_min=40, h_max=150, gap_max=30, w_min=75, w_max=95, theta_max=math.radians(5), rail_length=120,
                votes=10, theta_step=math.radians(0.5), max_lines=40)


# ------------------------------------------------------------ Descriptor Combinations
def test_descriptor_points_shorter_and_longer_measure_at_different_endpoints():
    longer = [[0.0, 0.0], [100.0, 0.0]]
    shorter = [[10.0, 40.0], [50.0, 44.0]]  # on y = 40 + 0.1 (x - 10), i.e. 0.1 x - y + 39 = 0
    lines = np.array([longer, shorter])
    _, at_shorter = pair_descriptors(lines, "shorter")
    np.testing.assert_allclose(at_shorter[0, :2], [40.0, 44.0])  # heights of the shorter's ends over y = 0
    _, at_longer = pair_descriptors(lines, "longer")
    norm = math.sqrt(0.1**2 + 1)
    np.testing.assert_allclose(at_longer[0, :2], [39.0 / norm, 49.0 / norm])  # (0, 0), (100, 0) to that line
    assert at_longer[0, 2] == at_shorter[0, 2] == pytest.approx(math.atan(0.1))


# ------------------------------------------------------------ Geometric Filter
def test_length_filter_on_detected_lines_drops_an_overlong_line_and_on_completed_ones_keeps_it():
    lines = np.array([[[0.0, 0.0], [200.0, 0.0]], [[0.0, 84.0], [100.0, 84.0]]])  # 200 px > h_max = 150
    pairs, des = pair_descriptors(lines)
    assert not geometric_filter(lines, pairs, des, CFG).any()
    completed = HFDConfig(**{**CFG.__dict__, "length_filter": "completed"})  # completed: l = 120 in [40, 150]
    assert geometric_filter(lines, pairs, des, completed).all()


# ------------------------------------------------------------ Complete Rails
# left rail seen from its mouth (u = 0) to u = 100; right rail from u = 20 to u = 110; 84 px apart
LEFT, RIGHT = [[0.0, 84.0], [100.0, 84.0]], [[20.0, 0.0], [110.0, 0.0]]


def test_end_anchor_keeps_the_farther_end_and_grows_back_to_l():
    keys, sides = complete_rails(np.array([LEFT, RIGHT]), np.array([[1, 0]]), 120.0, anchor="end")
    np.testing.assert_array_equal(sides, [[0, 1]])
    np.testing.assert_allclose(keys[0], [[-10, 84], [110, 84], [-10, 0], [110, 0]], atol=1e-12)


def test_start_anchor_keeps_the_nearer_start_and_grows_forward_to_l():
    keys, _ = complete_rails(np.array([LEFT, RIGHT]), np.array([[1, 0]]), 120.0, anchor="start")
    np.testing.assert_allclose(keys[0], [[0, 84], [120, 84], [0, 0], [120, 0]], atol=1e-12)


def test_primary_frame_by_range_differs_from_along_the_rails_for_a_viewpoint_off_to_the_side():
    # from (200, -300) the left end (100, 84) is 392 px away, the right end (110, 0) 313: along the
    # rails the right end is farther, by range the left one
    view = (200.0, -300.0)
    lines, pair = np.array([LEFT, RIGHT]), np.array([[1, 0]])
    along, _ = complete_rails(lines, pair, 120.0, primary_frame="along", viewpoint=view)
    by_range, _ = complete_rails(lines, pair, 120.0, primary_frame="range", viewpoint=view)
    np.testing.assert_allclose(along[0, [1, 3], 0], [110, 110], atol=1e-12)
    np.testing.assert_allclose(by_range[0, [1, 3], 0], [100, 100], atol=1e-12)


def test_secondary_shift_perpendicular_lands_on_the_foot_of_the_perpendicular():
    a = np.array([math.cos(0.05), math.sin(0.05)])
    left = np.array([[0.0, 84.0], [100.0, 84.0]])  # primary: its end is farther
    right = np.array([[0.0, 0.0], 70.0 * a])
    keys, _ = complete_rails(np.array([left, right]), np.array([[0, 1]]), 120.0, secondary_shift="perpendicular")
    foot = (a @ left[1]) * a  # projection of the primary end onto the right line through the origin
    np.testing.assert_allclose(keys[0, 3], foot, atol=1e-12)
    along, _ = complete_rails(np.array([left, right]), np.array([[0, 1]]), 120.0, secondary_shift="along_line")
    assert along[0, 3, 0] == pytest.approx(100.0)  # x = 0 in the primary frame instead
    assert abs(foot[0] - 100.0) > 0.1


# ------------------------------------------------------------ Cart Estimation
def test_similarity_transform_recovers_a_known_scale_that_the_rigid_fit_cannot():
    src = np.array([[0.0, 0.0], [120.0, 0.0], [0.0, 84.0], [120.0, 84.0]])
    truth = rigid_matrix(0.2, 30.0, -12.0, 1.05)
    dst = src @ truth[:2, :2].T + truth[:2, 2]
    similar, inliers = ransac_rigid(src, dst, 0.5, 500, 0, scale=True)
    assert inliers.all()
    np.testing.assert_allclose(similar, truth, atol=1e-9)
    rigid = ransac_rigid(src, dst, 1e9, 500, 0)[0]
    assert np.linalg.det(rigid[:2, :2]) == pytest.approx(1.0)


# ------------------------------------------------------------ the whole pipeline
def _rails_with_far_ends_hidden(cart: CartSpec, pin: Pose2D, hidden: float, spacing: float = 0.005) -> np.ndarray:
    """Points on both rails' inner faces from the mouth to ``hidden`` metres short of the back end, and on
    both legs' front faces, of a cart whose pin is at ``pin`` in frame R."""
    l2, g2 = cart.rail_length / 2, cart.rail_gap / 2
    u = np.arange(-l2, l2 - hidden, spacing)
    v = np.arange(g2, g2 + cart.leg_length, spacing)
    local = np.concatenate([np.c_[u, np.full_like(u, g2)], np.c_[u, np.full_like(u, -g2)],
                            np.c_[np.full_like(v, -l2), v], np.c_[np.full_like(v, -l2), -v]])
    return pin.transform_points(local)


@pytest.mark.parametrize("anchor, along_error", [("end", -0.30), ("start", 0.0)])
def test_anchor_reading_on_a_scan_whose_far_rail_ends_are_hidden(anchor, along_error):
    """The back 0.30 m of both rails unseen (grazing incidence): anchored at the far ends the cart
    comes out 0.30 m nearer, anchored at the mouth it comes out where it is (within a pixel). The
    rails lie along image rows, so each is one unbroken Hough line."""
    cart = CartSpec()
    pin = Pose2D(1.9, 0.02, 0.0)
    loc = localizers.make("gr_faithful", cart=cart, complete_anchor=anchor)
    est = loc.estimate(_rails_with_far_ends_hidden(cart, pin, 0.30))
    error = Pose2D.from_matrix(np.linalg.solve(pin.matrix, est.pose.matrix))
    assert error.x == pytest.approx(along_error, abs=0.015)
    assert abs(error.y) < 0.01 and abs(error.yaw) < math.radians(0.5)


def test_every_reading_is_a_registered_gr_faithful_variant_and_bad_values_are_refused():
    for name, reading in GR_READINGS.items():
        loc = localizers.make(name)
        assert not loc.params.refine
        assert all(getattr(loc.params, k) == v for k, v in reading.items())
    with pytest.raises(ValueError, match="complete_anchor must be one of end, start"):
        localizers.make("gr_faithful", complete_anchor="middle")
