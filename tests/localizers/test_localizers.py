"""The localizers' API, bad input, and estimates on noise-free synthetic carts with a known pose."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401  (registers CartDock-v0)
import localizers
from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate
from dock_env.specs import CartSpec
from localizers.gr.pcpp import reference_polylines, sample_polylines

NAMES = ("gr", "cl")


def synthetic_cart(cart: CartSpec, pose: Pose2D, spacing: float = 0.02, legs=(True, True)) -> np.ndarray:
    """The visible faces of ``cart`` (inner faces and legs' front faces) at ``pose`` in frame R."""
    polylines = reference_polylines(cart)
    parts = [sample_polylines(polylines[k:k + 1, 1:], spacing) for k in range(2)]
    parts += [sample_polylines(polylines[k:k + 1, :2], spacing / 4) for k in range(2) if legs[k]]
    return pose.transform_points(np.unique(np.concatenate(parts), axis=0))


# ------------------------------------------------------------------ API
def test_make_lists_valid_names_and_names_bad_fields():
    with pytest.raises(ValueError, match="gr, gr_faithful, cl"):
        localizers.make("icp")
    with pytest.raises(ValueError, match="resolution"):
        localizers.make("gr", resolution=-1.0)
    with pytest.raises(ValueError, match="gap_max"):
        localizers.make("cl", gap_max=float("nan"))
    with pytest.raises(ValueError, match="unknown CLParams .*field.*eps"):
        localizers.make("cl", eps=0.3)
    with pytest.raises(ValueError, match="h_max"):
        localizers.make("gr", h_min=0.5, h_max=0.4)
    with pytest.raises(ValueError, match="reference pattern"):
        localizers.make("gr", h_min=1.5, h_max=2.0)  # no line of the pattern is long enough
    assert localizers.CartEstimate is CartEstimate


@pytest.mark.parametrize("name", NAMES)
def test_env_resolves_the_name(name):
    env = gym.make("CartDock-v0", scenario="SC", localizer=name)
    _, info = env.reset(seed=3, options={"start_offset": (0.0, 0.0)})
    est, truth = info["estimate"], info["truth_cart"]
    assert isinstance(est, CartEstimate)
    assert math.hypot(est.pose.x - truth.x, est.pose.y - truth.y) < 0.1
    np.testing.assert_allclose(est.matrix @ est.inverse(), np.eye(3), atol=1e-12)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("points", [
    np.zeros((0, 2)), [], np.array([[1.0, 0.0]]),
    np.c_[np.linspace(0.5, 3.0, 200), np.zeros(200)],  # all collinear: one line, no pair
    np.full((50, 2), np.nan), np.array([[np.inf, 0.0], [0.0, -np.inf], [1.0, np.nan]]),
    np.full((300, 2), 1.5),  # one point repeated
])
def test_degenerate_scans_give_none(name, points):
    assert localizers.make(name).estimate(points) is None


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("points", [np.zeros((5, 3)), np.zeros(4), np.zeros((2, 2, 2)), [["a", "b"]]])
def test_malformed_shapes_raise(name, points):
    with pytest.raises(ValueError, match="points"):
        localizers.make(name).estimate(points)


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_rows_are_dropped(name):
    cart = CartSpec()
    truth = Pose2D(1.8, 0.05, 0.05)
    pts = synthetic_cart(cart, truth)
    dirty = np.r_[pts, [[np.nan, 1.0], [np.inf, np.inf], [2.0, -np.inf]]]
    a, b = localizers.make(name).estimate(pts), localizers.make(name).estimate(dirty)
    assert a is not None and b is not None
    np.testing.assert_allclose(a.pose.as_array(), b.pose.as_array())


@pytest.mark.parametrize("name", NAMES)
def test_100000_points_finish_with_a_documented_outcome(name):
    rng = np.random.default_rng(0)
    clutter = rng.uniform(-5, 5, (100_000, 2))
    est = localizers.make(name).estimate(clutter)
    assert est is None or isinstance(est, CartEstimate)
    dense = np.repeat(synthetic_cart(CartSpec(), Pose2D(1.8, 0.0, 0.0), 0.005), 60, axis=0)[:100_000]
    est = localizers.make(name).estimate(dense + rng.normal(0, 0.002, dense.shape))
    assert est is not None and abs(est.pose.y) < 0.01


# ------------------------------------------------------------------ synthetic carts
POSES = [Pose2D(1.9, 0.0, 0.0), Pose2D(1.9, -0.39, -0.1745), Pose2D(1.2, 0.3, 0.25), Pose2D(0.75, 0.01, -0.03)]


def rail_axes_error(est: Pose2D, truth: Pose2D) -> tuple[float, float, float]:
    """(along, lateral, yaw) error of an estimate, along and lateral in the true cart's axes."""
    c, s = math.cos(truth.yaw), math.sin(truth.yaw)
    dx, dy = est.x - truth.x, est.y - truth.y
    return c * dx + s * dy, -s * dx + c * dy, est.yaw - truth.yaw


@pytest.mark.parametrize("truth", POSES)
@pytest.mark.parametrize("cart", [CartSpec(), CartSpec(rail_gap=0.5, rail_length=0.9, goal_offset=(0.2, 0.03))])
def test_gr_recovers_a_noise_free_cart(truth, cart):
    pts = synthetic_cart(cart, truth)
    faithful = localizers.make("gr", cart=cart, refine=False).estimate(pts)
    refined = localizers.make("gr", cart=cart).estimate(pts)
    # faithful: lateral and yaw within the raster's quantisation (5 mm pixels); the along-rail
    # position rests on the far endpoints of Hough segments, which HoughLinesP's digital walk can
    # cut short on tilted sparse lines (paper VI-B)
    along, lateral, yaw = rail_axes_error(faithful.pose, truth)
    assert abs(lateral) < 0.005 and abs(yaw) < math.radians(0.5) and abs(along) < 0.05
    along, lateral, yaw = rail_axes_error(refined.pose, truth)
    assert abs(lateral) < 5e-4 and abs(yaw) < math.radians(0.05) and abs(along) < 1e-3
    assert faithful.covariance is None
    assert refined.debug["refine"]["evidence"] == "legs"
    assert np.all(np.linalg.eigvalsh(refined.covariance) > 0)


def test_gr_without_legs_falls_back_to_the_far_ends_and_says_so():
    truth = Pose2D(0.8, 0.0, 0.0)
    est = localizers.make("gr").estimate(synthetic_cart(CartSpec(), truth, legs=(False, False)))
    assert est.debug["refine"]["evidence"] == "far_ends"
    assert abs(est.pose.x - truth.x) < 0.02
    # the far ends are known to one sample spacing only: the along-rail variance says so
    assert est.covariance[0, 0] > 10 * est.covariance[1, 1]


def test_cl_l_shape_bias_when_one_leg_is_hidden():
    """Paper VI-A: each L tilts its own regression line; the average cancels the tilts only when
    both legs are seen alike. With one leg hidden, the mean slope keeps half of one tilt."""
    cart, truth = CartSpec(), Pose2D(1.9, 0.0, 0.0)
    both = localizers.make("cl").estimate(synthetic_cart(cart, truth))
    one = localizers.make("cl").estimate(synthetic_cart(cart, truth, legs=(True, False)))
    assert abs(both.pose.yaw) < math.radians(0.05)
    m_left = one.debug["slopes"][0]
    assert m_left < -0.01  # the left leg's points at the mouth pull the left line's near end outward
    assert one.pose.yaw == pytest.approx(math.atan(m_left / 2), abs=1e-9)
    gr = localizers.make("gr").estimate(synthetic_cart(cart, truth, legs=(True, False)))
    assert abs(gr.pose.yaw) < math.radians(0.05)


def test_goal_offset_moves_the_estimate_with_the_pin():
    truth_centre = Pose2D(1.9, 0.1, 0.1)
    plain, offset = CartSpec(), CartSpec(goal_offset=(0.15, -0.02))
    # the same rails; only the pin moves: C_offset = C_plain (+) (x_off, y_off)
    pts = synthetic_cart(plain, truth_centre)
    for name in NAMES:
        a = localizers.make(name, cart=plain).estimate(pts).pose
        b = localizers.make(name, cart=offset).estimate(pts).pose
        expected = a.transform_points(np.array([[0.15, -0.02]]))[0]
        np.testing.assert_allclose((b.x, b.y), expected, atol=2e-3)
