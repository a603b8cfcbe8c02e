"""The mixed-pixel term of a far-end estimate's covariance: p D^2 / 3 along the rails, D the gap to a
structure behind the cart."""

import dataclasses
import math

import numpy as np
import pytest

from dock_env.geometry import Pose2D, compose
from dock_env.specs import CartSpec
from localizers.gr import GRLocalizer
from localizers.gr.refine import refine


def _rails_and_wall(cart: CartSpec, pin: Pose2D, wall_gap: float | None) -> np.ndarray:
    """Points in R of both rails' inner faces over their rear 0.8 m (the lidars are past the mouth, the
    legs unseen), 1 cm apart, and a wall across the corridor ``wall_gap`` behind the far ends."""
    half_l, half_w = cart.rail_length / 2, cart.rail_gap / 2
    centre = compose(pin, cart.rail_centre)
    u = np.arange(half_l - 0.8, half_l + 1e-9, 0.01)
    local = [np.column_stack([u, np.full_like(u, side * half_w)]) for side in (1, -1)]
    if wall_gap is not None:
        v = np.arange(-half_w + 0.03, half_w - 0.03 + 1e-9, 0.01)
        local.append(np.column_stack([np.full_like(v, half_l + wall_gap), v]))
    q = np.vstack(local)
    c, s = math.cos(centre.yaw), math.sin(centre.yaw)
    return np.column_stack([centre.x + c * q[:, 0] - s * q[:, 1], centre.y + s * q[:, 0] + c * q[:, 1]])


@pytest.mark.parametrize("wall_gap", [0.10, 0.25])
def test_a_wall_behind_the_far_ends_adds_p_d_squared_over_three_along_the_rails(wall_gap):
    cart = CartSpec()
    pin = Pose2D(0.35, 0.01, 0.03)
    gr = GRLocalizer(cart)
    points = _rails_and_wall(cart, pin, wall_gap)
    plain = refine(points, pin, cart, gr.refine_config)
    mixed = refine(points, pin, cart, dataclasses.replace(gr.refine_config, mixed_pixel_probability=0.5))
    assert plain[2]["evidence"] == "far_ends" == mixed[2]["evidence"]
    assert mixed[0] == plain[0]  # the estimate stays where the points put it
    along = (plain[0].x - pin.x) * math.cos(pin.yaw) + (plain[0].y - pin.y) * math.sin(pin.yaw)
    d = wall_gap - along  # the wall's distance behind the estimated far ends
    axis = np.array([math.cos(plain[0].yaw), math.sin(plain[0].yaw)])
    extra = mixed[1] - plain[1]
    np.testing.assert_allclose(extra[:2, :2], 0.5 * d**2 / 3 * np.outer(axis, axis), rtol=1e-3, atol=1e-12)
    assert not extra[2].any()


def test_no_structure_behind_or_no_mixing_adds_nothing():
    cart = CartSpec()
    pin = Pose2D(0.35, 0.0, 0.0)
    gr = GRLocalizer(cart)
    mixing = dataclasses.replace(gr.refine_config, mixed_pixel_probability=0.5)
    open_back = _rails_and_wall(cart, pin, None)
    for points in (open_back, _rails_and_wall(cart, pin, 0.8)):  # none behind; one beyond the reach
        plain = refine(points, pin, cart, gr.refine_config)[1]
        np.testing.assert_array_equal(refine(points, pin, cart, mixing)[1], plain)
