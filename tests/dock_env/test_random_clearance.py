"""`random` keeps its documented promise: the robot never starts inside or against a solid, and
no clutter comes within CORRIDOR_MARGIN of what the robot sweeps from its start to the mouth.

The check is independent of the builder's geometry (dock_env.clearance): pymunk's own collision
queries, with rounded polygons (``radius``) standing for "within a distance", against robot
footprints sampled along the straight drive from the start pose to the entry pose, which is
worked out here from the cart's dimensions."""

import math

import numpy as np
import pymunk
import pytest

from dock_env.clearance import CORRIDOR_MARGIN
from dock_env.scenarios import build_scene
from dock_env.specs import CartSpec, RobotSpec

CART, ROBOT = CartSpec(), RobotSpec()
SAGITTA = 0.005  # m: how far the turning body's corners may bulge out of the hull of its end poses (20 deg)
ENTRY = (-CART.rail_length / 2 - ROBOT.length / 2, 0.0, 0.0)  # front on the mouth plane, between the rails
AGAINST = 0.01  # m: a start closer than this to a solid is "against" it


def _box(x, y, yaw, half_length, half_width):
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * u - s * v, y + s * u + c * v)
            for u, v in ((-half_length, -half_width), (half_length, -half_width), (half_length, half_width),
                         (-half_length, half_width))]


def _problems(scene) -> list[str]:
    space = pymunk.Space()
    for solid in scene.solids:
        for part in solid.parts:
            shape = pymunk.Poly(space.static_body, [tuple(p) for p in part])
            shape.owner = solid.owner
            space.add(shape)

    def touched(vertices, radius):
        probe = pymunk.Poly(space.static_body, vertices, radius=radius)
        return {hit.shape.owner for hit in space.shape_query(probe)}

    problems = []
    start = scene.start
    hl, hw = ROBOT.length / 2, ROBOT.width / 2
    if hits := touched(_box(start.x, start.y, start.yaw, hl, hw), AGAINST):
        problems.append(f"starts against {sorted(hits)}")
    for s in np.linspace(0.0, 1.0, 21):
        pose = [a + s * (b - a) for a, b in zip((start.x, start.y, start.yaw), ENTRY, strict=True)]
        if hits := touched(_box(*pose, hl, hw), CORRIDOR_MARGIN - SAGITTA) - {"target"}:
            problems.append(f"corridor at s={s:.2f} meets {sorted(hits)}")
    envelope = _box(-CART.rail_length / 2 + CART.rail_length / 2, 0.0, 0.0, CART.rail_length / 2,
                    CART.rail_gap / 2 + CART.leg_length)
    if hits := touched(envelope, 0.0) - {"target"}:
        problems.append(f"inside the target's envelope: {sorted(hits)}")
    return problems


def _check_seeds(seeds, **kwargs):
    failures, pallets, walls = {}, 0, 0
    for seed in seeds:
        scene = build_scene("random", CART, np.random.default_rng(seed), kwargs.get("start_distance", 1.36),
                            start_offset=kwargs.get("start_offset"), robot=ROBOT)
        if problems := _problems(scene):
            failures[seed] = problems
        owners = {s.owner for s in scene.solids}
        pallets += sum(o.startswith("pallet") for o in owners)
        walls += sum(o.startswith("wall") for o in owners)
    assert not failures, f"{len(failures)} of {len(seeds)} seeds: {dict(list(failures.items())[:5])}"
    return pallets / len(seeds), walls / len(seeds)


def test_random_starts_clear_and_keeps_the_corridor_clear_over_1000_seeds():
    pallets, walls = _check_seeds(range(1000))
    # the clutter is still there: 0-4 pallets (mean 2) and 0-3 walls (mean 1.5, one fewer beside a neighbour)
    assert pallets > 1.8 and walls > 1.0


@pytest.mark.slow
def test_random_starts_clear_and_keeps_the_corridor_clear_over_10000_seeds():
    _check_seeds(range(10_000))


def test_the_rule_follows_the_actual_start():
    _check_seeds(range(200), start_distance=2.5, start_offset=(0.3, math.radians(40.0)))
    _check_seeds(range(200), start_distance=0.8, start_offset=(-0.2, math.radians(-30.0)))


def test_the_check_finds_the_old_failure_kinds():
    """The independent check flags a pallet in the corridor and a start inside a pallet."""
    blocked = build_scene("SC", CART, np.random.default_rng(0), 1.36, start_offset=(0.0, 0.0),
                          objects=[{"kind": "tote", "pose": (-1.3, 0.0, 0.0), "size": (0.2, 0.2)}])
    assert any("corridor" in p for p in _problems(blocked))
    near = build_scene("SC", CART, np.random.default_rng(0), 1.36, start_offset=(0.0, 0.0),
                       objects=[{"kind": "tote", "pose": (-1.96, 0.18 + 0.1, 0.0), "size": (0.2, 0.2)}])
    assert any("starts against" in p for p in _problems(near))  # 5 mm from the robot's side
