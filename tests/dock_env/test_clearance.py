"""Polygon distances and the corridor (dock_env.clearance), and ray-circle casting
(dock_env.raycast.cast_circles), against closed-form geometry."""

import math

import numpy as np
import pytest

from dock_env.clearance import box_gap, circle_overlap, convex_distance, convex_overlap, corridor, farther_than
from dock_env.geometry import Pose2D
from dock_env.raycast import cast_circles
from dock_env.specs import CartSpec, RobotSpec

SQUARE = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])


@pytest.mark.parametrize("shift, distance", [
    ((1.5, 0.0), 0.5), ((1.3, 1.4), math.hypot(0.3, 0.4)), ((0.5, 0.5), 0.0), ((1.0, 0.2), 0.0), ((-0.2, -1.7), 0.7),
])
def test_convex_distance_of_two_unit_squares(shift, distance):
    other = SQUARE + shift
    assert convex_distance(SQUARE, other) == pytest.approx(distance)
    assert convex_distance(other[::-1], SQUARE) == pytest.approx(distance)  # either orientation
    assert convex_overlap(SQUARE, other) == (distance == 0.0)


def test_box_gap_bounds_the_distance_and_farther_than_agrees_with_it():
    half = math.sqrt(0.5)
    diamond = np.array([(0.0, -half), (half, 0.0), (0.0, half), (-half, 0.0)]) + (2.0 + half, 2.0 + half)
    assert box_gap(SQUARE, diamond) == pytest.approx(math.sqrt(2.0))  # boxes [0, 1]^2 and [2, 2 + 2 half]^2
    exact = (2.0 + half) / math.sqrt(2.0)  # corner (1, 1) to the diamond's edge on x + y = 4 + half
    assert convex_distance(SQUARE, diamond) == pytest.approx(exact) and exact >= box_gap(SQUARE, diamond)
    assert farther_than([diamond], SQUARE, exact - 1e-9) and not farther_than([diamond], SQUARE, exact + 1e-9)


def test_a_turned_square_is_as_far_as_its_corner():
    half = math.sqrt(0.5)  # a unit square turned 45 deg, its left corner 0.3 m from the square's right edge
    diamond = np.array([(0.0, -half), (half, 0.0), (0.0, half), (-half, 0.0)]) + (1.3 + half, 0.5)
    assert convex_distance(SQUARE, diamond) == pytest.approx(0.3)


def test_circle_overlap():
    assert circle_overlap((0.5, 0.5), 0.01, SQUARE)  # centre inside
    assert circle_overlap((1.2, 0.5), 0.21, SQUARE) and not circle_overlap((1.2, 0.5), 0.19, SQUARE)
    assert circle_overlap((1.3, 1.4), 0.51, SQUARE) and not circle_overlap((1.3, 1.4), 0.49, SQUARE)


def test_a_straight_start_has_a_rectangular_corridor():
    cart, robot = CartSpec(), RobotSpec()
    start = Pose2D(cart.mouth_x - 1.36, 0.0, 0.0)
    lane = corridor(cart, robot, start)
    x, y = lane[:, 0], lane[:, 1]
    area = 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1))  # shoelace, > 0 counter-clockwise
    assert area == pytest.approx((1.36 + robot.length / 2) * robot.width)  # rear at the start to front at the mouth
    assert x.min() == pytest.approx(cart.mouth_x - 1.36 - robot.length / 2) and x.max() == pytest.approx(cart.mouth_x)


def test_cast_circles_in_closed_form():
    origins = np.zeros((4, 2))
    directions = np.array([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (math.sqrt(0.5), math.sqrt(0.5))])
    centres = np.array([[(2.0, 0.3), (0.0, -3.0)]])  # every beam sees both circles at the same place
    radii = np.array([0.5, 0.2])
    ranges, index, cos = cast_circles(origins, directions, centres, radii)
    assert ranges[0] == pytest.approx(2.0 - math.sqrt(0.5**2 - 0.3**2)) and index[0] == 0
    assert cos[0] == pytest.approx(math.sqrt(0.5**2 - 0.3**2) / 0.5)  # normal (-0.8, -0.6) at the hit
    assert np.isinf(ranges[1:3]).all() and (index[1:3] == -1).all()  # +y and -x miss both
    d = directions[3] @ np.array([2.0, 0.3])  # the diagonal beam passes 1.20 m from (2, 0.3): a miss
    assert math.sqrt(2.0**2 + 0.3**2 - d**2) > 0.5 and np.isinf(ranges[3])
    inside, _, _ = cast_circles(np.array([(2.0, 0.3)]), directions[:1], centres, radii)
    assert np.isinf(inside[0])  # a beam that starts inside a circle sees none of it


def test_cast_circles_takes_each_beams_own_centres():
    origins = np.zeros((2, 2))
    directions = np.array([(1.0, 0.0), (1.0, 0.0)])
    centres = np.array([[(1.0, 0.0)], [(3.0, 0.0)]])  # the circle moved between the two beams
    ranges, _, _ = cast_circles(origins, directions, centres, np.array([0.1]))
    np.testing.assert_allclose(ranges, [0.9, 2.9])
