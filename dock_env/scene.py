"""Static scene geometry: solids (rails, walls, pallets) as polygons in the world frame.

A `Solid` is a closed, counter-clockwise outline (what the lidar sees) together with the
convex parts whose union it is (what pymunk collides with). The world frame is frame C of the
target cart, so the target's pin is the world origin and its rails point along +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dock_env.geometry import IDENTITY, Pose2D
from dock_env.people import WalkingPerson
from dock_env.specs import CartSpec

KINDS = ("rail", "wall", "pallet", "tote")


@dataclass(frozen=True, eq=False)
class Solid:
    """A static obstacle: ``kind`` in KINDS, ``owner`` names the cart or object it belongs to."""

    kind: str
    owner: str
    outline: np.ndarray  # (K, 2), counter-clockwise, world frame
    parts: tuple[np.ndarray, ...]  # convex (Ki, 2) polygons whose union is the outline

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Solid.kind must be one of {KINDS}, got {self.kind!r}")


def _placed(pose: Pose2D, polygon: np.ndarray) -> np.ndarray:
    return pose.transform_points(polygon)


def rectangle(kind: str, owner: str, x0: float, y0: float, x1: float, y1: float,
              pose: Pose2D = IDENTITY) -> Solid:
    """An axis-aligned box [x0, x1] x [y0, y1] in the frame ``pose``."""
    box = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=float)
    outline = _placed(pose, box)
    return Solid(kind, owner, outline, (outline,))


def l_solid(kind: str, owner: str, length: float, leg: float, thickness: float,
            pose: Pose2D = IDENTITY) -> Solid:
    """An L: a bar x in [0, length], y in [0, thickness] and a leg x in [0, thickness], y in [0, leg].

    The corner of the L is the origin of ``pose``; the leg points along +y.
    """
    outline = np.array([(0, 0), (length, 0), (length, thickness), (thickness, thickness),
                        (thickness, leg), (0, leg)], dtype=float)
    bar = np.array([(0, 0), (length, 0), (length, thickness), (0, thickness)], dtype=float)
    arm = np.array([(0, 0), (thickness, 0), (thickness, leg), (0, leg)], dtype=float)
    return Solid(kind, owner, _placed(pose, outline), (_placed(pose, bar), _placed(pose, arm)))


def transformed(solid: Solid, pose: Pose2D) -> Solid:
    """A solid given in the frame ``pose``, expressed in that frame's parent."""
    return Solid(solid.kind, solid.owner, _placed(pose, solid.outline),
                 tuple(_placed(pose, p) for p in solid.parts))


def mirrored_y(solid: Solid) -> Solid:
    """The mirror image y -> -y of a solid (vertex order reversed to stay counter-clockwise)."""
    def mirror(poly: np.ndarray) -> np.ndarray:
        return (poly * (1.0, -1.0))[::-1].copy()
    return Solid(solid.kind, solid.owner, mirror(solid.outline), tuple(mirror(p) for p in solid.parts))


def cart_solids(cart: CartSpec, pose: Pose2D = IDENTITY, owner: str = "target") -> tuple[Solid, Solid]:
    """The (left, right) rails of a cart whose frame C is ``pose`` in the world."""
    rc = cart.rail_centre
    left_corner = Pose2D(rc.x - cart.rail_length / 2, cart.rail_gap / 2, 0.0)
    left_rail = l_solid("rail", owner, cart.rail_length, cart.leg_length, cart.rail_thickness,
                        left_corner)
    rails_in_c = (transformed(left_rail, Pose2D(0.0, rc.y, 0.0)),
                  transformed(mirrored_y(left_rail), Pose2D(0.0, rc.y, 0.0)))
    return tuple(transformed(r, pose) for r in rails_in_c)  # type: ignore[return-value]


def outline_segments(solids) -> tuple[np.ndarray, np.ndarray]:
    """Edges of all outlines as start points (M, 2) and end points (M, 2)."""
    if not solids:
        empty = np.zeros((0, 2))
        return empty, empty
    starts = np.concatenate([s.outline for s in solids])
    ends = np.concatenate([np.roll(s.outline, -1, axis=0) for s in solids])
    return starts, ends


@dataclass(frozen=True, eq=False)
class Scene:
    """A docking scene: the solids, the target cart's pose (world = its frame C) and the start."""

    name: str
    cart: CartSpec
    solids: tuple[Solid, ...]
    start: Pose2D  # robot frame R in the world at reset
    params: dict
    people: tuple[WalkingPerson, ...] = ()  # moving obstacles (dock_env.people), not solids
