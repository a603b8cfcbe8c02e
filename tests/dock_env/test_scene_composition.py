"""Composed scenes (dock_env.scenarios' scenario_params): every key moves the solids where the
closed-form placement says, bad values name the key, and the env collides with what it builds."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401  (registers CartDock-v0)
from dock_env.scenarios import build_scene
from dock_env.specs import CartSpec

CART = CartSpec()
HW = CART.rail_gap / 2 + CART.leg_length  # the envelope's half width, 0.36 m
BACK = CART.rail_length / 2  # the target's back, x = 0.6 m (pin at the rail centre)


def _scene(name="SC", **params):
    return build_scene(name, CART, np.random.default_rng(0), 1.36, start_offset=(0.0, 0.0), **params)


def _owned(scene, owner):
    return np.concatenate([s.outline for s in scene.solids if s.owner == owner])


def test_wall_gap_and_cart_gap_move_walls_and_neighbour_separately():
    scene = _scene("DC", wall_gap=0.25, cart_gap=0.05)  # neighbour right, wall left
    wall, cart2 = _owned(scene, "wall"), _owned(scene, "cart2")
    assert wall[:, 1].min() == pytest.approx(HW + 0.25)  # inner face
    assert wall[:, 0].max() == pytest.approx(BACK + 0.25)  # far end behind the back
    assert cart2[:, 1].max() == pytest.approx(-(HW + 0.05))  # the neighbour's envelope edge
    assert cart2[:, 1].min() == pytest.approx(-(HW + 0.05 + 2 * HW))
    # its inner rail faces: centre line at -(2 HW + gap), +-rail_gap / 2 about it
    centre = -(2 * HW + 0.05)
    inner_faces = {round(y, 9) for y in cart2[:, 1]} & {round(centre + CART.rail_gap / 2, 9),
                                                        round(centre - CART.rail_gap / 2, 9)}
    assert len(inner_faces) == 2


def test_gap_is_the_default_of_both():
    scene = _scene("DC", gap=0.2)
    assert _owned(scene, "wall")[:, 1].min() == pytest.approx(HW + 0.2)
    assert _owned(scene, "cart2")[:, 1].max() == pytest.approx(-(HW + 0.2))


def test_neighbours_on_both_sides_and_walls_beyond_them():
    scene = _scene("TW", neighbours=("left", "right"), cart_gap=0.1, wall_gap=0.07)
    assert _owned(scene, "cart2")[:, 1].min() == pytest.approx(HW + 0.1)
    assert _owned(scene, "cart3")[:, 1].max() == pytest.approx(-(HW + 0.1))
    assert _owned(scene, "wall_left")[:, 1].min() == pytest.approx(HW + 0.1 + 2 * HW + 0.07)
    assert _owned(scene, "wall_right")[:, 1].max() == pytest.approx(-(HW + 0.1 + 2 * HW + 0.07))
    back = _owned(scene, "wall_back")
    assert back[:, 0].min() == pytest.approx(BACK + 0.07)
    assert back[:, 1].max() == pytest.approx(HW + 0.1 + 2 * HW + 0.07 + 0.05)  # to the side wall's outer face


def test_neighbours_on_one_side_stand_in_a_row():
    scene = _scene("SC", neighbours=("right", {"side": "right", "gap": 0.3}), cart_gap=0.1)
    second = _owned(scene, "cart3")
    assert second[:, 1].max() == pytest.approx(-(HW + 0.1 + 2 * HW + 0.3))


def test_dc_with_neighbours_on_both_sides_puts_its_wall_beyond_the_left_one():
    scene = _scene("DC", neighbours=("left", "right"))
    assert _owned(scene, "wall")[:, 1].min() == pytest.approx(HW + 0.1 + 2 * HW + 0.1)


def test_a_rotated_shifted_neighbour_is_the_plain_one_turned_about_its_rail_centre():
    plain = _owned(_scene("SC", neighbours=("left",)), "cart2")
    dx, dy, dyaw = 0.15, 0.05, math.radians(12.0)
    moved = _owned(_scene("SC", neighbours=({"side": "left", "gap": 0.1 + 0.3, "offset": (dx, dy, dyaw)},)), "cart2")
    centre = np.array([0.0, 2 * HW + 0.4])  # the rail centre before the offset
    rot = np.array([[math.cos(dyaw), -math.sin(dyaw)], [math.sin(dyaw), math.cos(dyaw)]])
    expected = (plain + (0.0, 0.3) - centre) @ rot.T + centre + (dx, dy)
    np.testing.assert_allclose(moved, expected, atol=1e-12)


def test_a_neighbour_of_other_dimensions():
    other = CartSpec(rail_gap=0.60, rail_length=1.60, leg_length=0.10)
    scene = _scene("TW", neighbours=({"side": "right", "cart": other},), wall_gap=0.1)
    cart2 = _owned(scene, "cart2")
    other_hw = 0.30 + 0.10
    assert cart2[:, 0].min() == pytest.approx(-BACK)  # mouths on one plane
    assert cart2[:, 0].max() == pytest.approx(-BACK + 1.60)
    assert cart2[:, 1].max() == pytest.approx(-(HW + 0.1))
    assert cart2[:, 1].min() == pytest.approx(-(HW + 0.1 + 2 * other_hw))
    assert _owned(scene, "wall_back")[:, 0].min() == pytest.approx(-BACK + 1.60 + 0.1)  # behind the longer cart
    assert _owned(scene, "wall_right")[:, 1].max() == pytest.approx(-(HW + 0.1 + 2 * other_hw + 0.1))


def test_objects_are_placed_where_their_pose_and_size_say():
    yaw = 0.3
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    scene = _scene("SW", objects=[{"kind": "tote", "pose": (-1.0, 0.9, yaw), "size": (0.6, 0.4)},
                                  {"kind": "pallet", "pose": (0.2, 1.0, yaw), "size": (1.0, 0.5), "thickness": 0.1}])
    tote = _owned(scene, "object0")
    corners = np.array([(-0.3, -0.2), (0.3, -0.2), (0.3, 0.2), (-0.3, 0.2)]) @ rot.T + (-1.0, 0.9)
    np.testing.assert_allclose(tote, corners, atol=1e-12)
    pallet = _owned(scene, "object1")
    for local in [(0, 0), (1.0, 0), (1.0, 0.1), (0.1, 0.5), (0, 0.5)]:  # L corners in its own frame
        point = rot @ np.array(local) + (0.2, 1.0)
        assert np.min(np.hypot(*(pallet - point).T)) < 1e-12
    kinds = {s.owner: s.kind for s in scene.solids}
    assert kinds["object0"] == "tote" and kinds["object1"] == "pallet"


@pytest.mark.parametrize("params, key", [
    ({"objects": [{"kind": "tote", "pose": (0.0, 0.0, 0.0), "size": (0.3, 0.3)}]}, r"objects\[0\].*target"),
    ({"objects": [{"kind": "tote", "pose": (-1.0, 0.3, 0.0), "size": (0.3, 0.3)}, {"kind": "tote", "pose": (
        -1.96, 0.0, 0.0), "size": (0.2, 0.2)}]}, r"start footprint overlaps object1 \(objects\[1\]\)"),
    ({"neighbours": [{"side": "left", "gap": 0.05, "offset": (0.0, 0.0, 0.5)}]}, r"neighbours\[0\]"),
])
def test_overlaps_with_the_target_or_the_start_are_refused(params, key):
    with pytest.raises(ValueError, match=key):
        _scene("SC", **params)


@pytest.mark.parametrize("params, key", [
    ({"objects": [{"kind": "tote", "pose": (-0.5, -0.55, 0.0), "size": (0.3, 0.3)}]},  # SW's wall: y <= -0.46
     r"object0 \(objects\[0\]\) overlaps wall \(the scenario's wall\)"),
    ({"objects": [{"kind": "tote", "pose": (-1.0, -0.312, 0.0), "size": (0.3, 0.3)}]}, "overlaps wall"),  # by 2 mm
    ({"objects": [{"kind": "tote", "pose": (-1.0, 1.2, 0.0), "size": (0.4, 0.4)},
                  {"kind": "tote", "pose": (-1.0, 1.5, 0.0), "size": (0.4, 0.4)}]}, r"objects\[0\].*objects\[1\]"),
    ({"neighbours": [{"side": "left", "gap": 0.05}, {"side": "left", "gap": 0.05, "offset": (0.0, -0.3, 0.0)}]},
     r"cart2 \(neighbours\[0\]\) overlaps cart3 \(neighbours\[1\]\)"),
])
def test_placed_solids_that_overlap_each_other_or_a_wall_are_refused(params, key):
    with pytest.raises(ValueError, match=key):
        _scene("SW", **params)


def test_placed_solids_may_touch_a_wall():
    """A tote whose face lies on SW's wall (inner face y = -0.46 m): touching, not overlapping."""
    scene = _scene("SW", objects=[{"kind": "tote", "pose": (-1.0, -0.31, 0.0), "size": (0.3, 0.3)}])
    assert _owned(scene, "object0")[:, 1].min() == pytest.approx(_owned(scene, "wall")[:, 1].max())


@pytest.mark.parametrize("params, key", [
    ({"wall_gap": -0.1}, "wall_gap"), ({"cart_gap": float("nan")}, "cart_gap"), ({"gap": 0}, "gap"),
    ({"side": "up"}, "side"), ({"neighbours": "left"}, "neighbours"), ({"neighbours": ["up"]}, r"neighbours\[0\]"),
    ({"neighbours": [{"gap": 0.1}]}, r"neighbours\[0\].side"),
    ({"neighbours": [{"side": "left", "gap": -1}]}, r"neighbours\[0\].gap"),
    ({"neighbours": [{"side": "left", "offset": (0, 0)}]}, r"neighbours\[0\].offset"),
    ({"neighbours": [{"side": "left", "offset": (0, 0, 10)}]}, r"neighbours\[0\].offset"),
    ({"neighbours": [{"side": "left", "cart": {"rail_gap": 1}}]}, r"neighbours\[0\].cart"),
    ({"neighbours": [{"side": "left", "colour": "red"}]}, r"neighbours\[0\].*colour"),
    ({"objects": [{"kind": "box", "pose": (1, 1, 0), "size": (1, 1)}]}, r"objects\[0\].kind"),
    ({"objects": [{"kind": "tote", "pose": (1, 1, 0), "size": (1, -1)}]}, r"objects\[0\].size\[1\]"),
    ({"objects": [{"kind": "tote", "pose": (1, 1), "size": (1, 1)}]}, r"objects\[0\].pose"),
    ({"objects": [{"kind": "tote", "size": (1, 1)}]}, r"objects\[0\].pose"),
    ({"objects": [{"kind": "tote", "pose": (1, 1, 0), "size": (1, 1), "thickness": 0.1}]}, r"objects\[0\].thickness"),
    ({"objects": [{"kind": "pallet", "pose": (1, 1, 0), "size": (1, 0.2), "thickness": 0.3}]},
     r"objects\[0\].thickness"),
    ({"walls": 2}, "valid"),
])
def test_bad_values_name_the_key(params, key):
    with pytest.raises(ValueError, match=key):
        gym.make("CartDock-v0", scenario="SC", scenario_params=params)


def test_random_takes_objects_only():
    with pytest.raises(ValueError, match="'random'.*valid: \\['objects', 'people'\\]"):
        build_scene("random", CART, np.random.default_rng(0), 1.36, gap=0.2)
    scene = build_scene("random", CART, np.random.default_rng(0), 1.36,
                        objects=[{"kind": "tote", "pose": (-1.0, 1.2, 0.0), "size": (0.4, 0.4)}])
    assert "object0" in {s.owner for s in scene.solids}


def test_the_reset_option_changes_one_episode_only():
    env = gym.make("CartDock-v0", scenario="SW", scenario_params={"wall_gap": 0.2})

    def inner_face():
        return _owned(env.unwrapped.scene, "wall")[:, 1].max()

    env.reset(seed=1)
    assert inner_face() == pytest.approx(-(HW + 0.2))
    env.reset(seed=1, options={"scenario_params": {"wall_gap": 0.4}})
    assert inner_face() == pytest.approx(-(HW + 0.4))
    env.reset(seed=1)
    assert inner_face() == pytest.approx(-(HW + 0.2))
    with pytest.raises(ValueError, match="wall_gap"):
        env.reset(seed=1, options={"scenario_params": {"wall_gap": -1}})


def test_a_tote_in_the_corridor_is_seen_and_collided_with():
    tote_x = -1.2  # centre; the robot's front starts at -1.96 + 0.30
    env = gym.make("CartDock-v0", scenario="SC", localizer=None,
                   scenario_params={"objects": [{"kind": "tote", "pose": (tote_x, 0.0, 0.0), "size": (0.2, 0.5)}]})
    env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    points = env.unwrapped.world.pose.transform_points(env.unwrapped.scan.points)
    on_face = (np.abs(points[:, 0] - (tote_x - 0.1)) < 0.02) & (np.abs(points[:, 1]) < 0.25)
    assert on_face.sum() > 20  # the tote's near face, 0.36 m ahead of the robot's front
    for _ in range(60):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0]))
        if terminated:
            break
    assert terminated and info["collision"] and not info["is_success"]
    assert "tote" in env.unwrapped.world.contact_kinds
    front = env.unwrapped.world.pose.x + 0.30
    assert front == pytest.approx(tote_x - 0.1, abs=0.03)  # stopped against the face


def test_the_reset_options_fix_the_whole_start_pose():
    env = gym.make("CartDock-v0", scenario="DC", localizer=None)
    for distance, y, yaw in [(1.36, 0.0, 0.0), (2.4, -0.12, math.radians(-18.0)), (0.8, -0.3, math.radians(25.0))]:
        _, info = env.reset(seed=5, options={"start_distance": distance, "start_offset": (y, yaw)})
        pose = env.unwrapped.world.pose
        assert (pose.x, pose.y, pose.yaw) == pytest.approx((-BACK - distance, y, yaw))  # mouth at x = -0.6
        assert info["truth"].x == pytest.approx(-BACK - distance + 0.70)  # in S, 0.70 m before the pin
        assert env.unwrapped.episode_task.start_distance == distance
    with pytest.raises(ValueError, match="start footprint overlaps target"):
        env.reset(seed=5, options={"start_distance": 0.25})  # the robot's front (0.30 m ahead) in the mouth
    with pytest.raises(ValueError, match="start footprint overlaps wall"):  # DC's wall: left, x >= -1.3
        env.reset(seed=5, options={"start_distance": 0.8, "start_offset": (0.3, math.radians(25.0))})
