"""The x-error budget's closed forms against the simulator and against hand geometry."""

import math

import numpy as np
import pytest

from dock_env.lidar_presets import lidar_preset
from dock_env.specs import CartSpec, LidarSpec
from experiments.tools.x_budget import (
    face_geometry,
    far_end_budget,
    lidars_in_rail_frame,
    robot_before_mouth,
    simulated_face_spacing,
    spacing,
    stop_distance_before_mouth,
    visible_far_end,
)

CART = CartSpec()


@pytest.mark.parametrize("lidar", [LidarSpec(), LidarSpec(n_beams=360), lidar_preset("rplidar_a3", scan_period=0.0)],
                         ids=["0.45deg", "1.0deg", "a3"])
@pytest.mark.parametrize("distance", [1.36, 0.6, stop_distance_before_mouth(CART)])
def test_closed_form_spacing_matches_the_simulators_points_within_5_percent(lidar, distance):
    """The left unit on the right rail's inner face (the far rail it sees across the cart)."""
    robot = robot_before_mouth(distance, CART)
    u, simulated = simulated_face_spacing(lidar, robot, -1.0, unit=0, cart=CART)
    assert len(u) >= 5
    r, g = face_geometry(lidars_in_rail_frame(robot, lidar, CART)[0], -1.0, u, CART)
    predicted = spacing(r, lidar.angle_increment, g)
    np.testing.assert_allclose(simulated, predicted, rtol=0.05)
    assert simulated.max() > 3 * simulated.min()  # the spacing really varies along the face


def test_visible_far_end_follows_the_incidence_cut_off_by_hand():
    # a lidar 1 m before the rail centre, 0.2 m from the face: it sees out to 0.2 tan(max_incidence)
    origin = np.array([-1.0, CART.rail_gap / 2 - 0.2])
    reach = 0.2 * math.tan(math.radians(75))
    assert visible_far_end(origin, 1.0, CART, math.radians(75)) == pytest.approx(-1.0 + reach)
    assert visible_far_end(origin, 1.0, CART, math.radians(89.9)) == pytest.approx(CART.rail_length / 2)
    assert math.isnan(visible_far_end(origin, 1.0, CART, math.radians(45)))  # reach 0.2 m ends before the mouth
    outside = np.array([-1.0, CART.rail_gap / 2 + 0.1])  # beyond the left face: it sees the face's back
    assert math.isnan(visible_far_end(outside, 1.0, CART, math.radians(85)))


def test_budget_of_a_symmetric_approach_is_half_the_far_end_spacing_of_the_cross_lidar():
    lidar = LidarSpec()
    robot = robot_before_mouth(1.36, CART)
    origin = lidars_in_rail_frame(robot, lidar, CART)[0]  # left unit, sees the right face across the cart
    dv = origin[1] + CART.rail_gap / 2
    r = math.hypot(CART.rail_length / 2 - origin[0], dv)
    expected = r * r * lidar.angle_increment / dv / 2  # r^2 dtheta / |dv|, halved
    budget = far_end_budget(robot, lidar, CART)
    assert budget["faithful"] == pytest.approx(-expected, rel=1e-9)
    assert budget["cl"] == pytest.approx(budget["faithful"])  # both faces alike on the axis
    assert budget["hidden"] == 0.0


def test_the_figure_command_refuses_a_bad_seed_count(capsys):
    from experiments.tools.x_budget import main

    with pytest.raises(SystemExit):
        main(["--seeds", "0"])
    assert "--seeds must be >= 1" in capsys.readouterr().err
