"""Distances between convex polygons, and the approach corridor a scene keeps clear.

Polygons are (K, 2) vertex arrays in either orientation. Two convex polygons A and B overlap
when no edge normal of either separates them (separating axis theorem): for every edge normal n
of A or B, the intervals {a . n} and {b . n} intersect. Touching counts as overlap. Their
distance is 0 when they overlap, else the smallest distance of a vertex of one to an edge of the
other (a closest pair of disjoint convex polygons always includes a vertex).

The corridor (`corridor`) is what the robot sweeps from its start to the cart's mouth: the convex
hull of its footprint at the start pose and at the entry pose (heading along the rails, centred
between them, its front edge on the mouth plane). Driving straight from one pose to the other
while turning at a constant rate sweeps a region that leaves this hull by at most the sagitta of
a corner's arc, r (1 - cos(dpsi / 2)): 5 mm for the robot's half-diagonal r = 0.35 m and a start
yaw dpsi = 20 deg, well inside the margin `CORRIDOR_MARGIN` a clear corridor keeps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from dock_env.geometry import Pose2D
from dock_env.specs import CartSpec, RobotSpec

CORRIDOR_MARGIN = 0.10  # m: the least distance from the corridor to any solid but the target's rails


def footprint(robot: RobotSpec, pose: Pose2D) -> np.ndarray:
    """The robot's body outline (4, 2) in the world with frame R at ``pose``."""
    return pose.transform_points(np.array(robot.outline))


def entry_pose(cart: CartSpec, robot: RobotSpec) -> Pose2D:
    """Frame R with the robot centred between the rails, heading along them, front on the mouth plane."""
    return Pose2D(cart.mouth_x - robot.length / 2, cart.rail_centre.y, 0.0)


def envelope(cart: CartSpec) -> np.ndarray:
    """The target cart's envelope: the box from its mouth to its back, ``half_width`` either side of
    the rails' centre line, counter-clockwise."""
    x0, x1 = cart.mouth_x, cart.mouth_x + cart.rail_length
    y0, y1 = cart.rail_centre.y - cart.half_width, cart.rail_centre.y + cart.half_width
    return np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


def corridor(cart: CartSpec, robot: RobotSpec, start: Pose2D) -> np.ndarray:
    """The approach corridor (module docstring): a convex polygon, counter-clockwise."""
    corners = np.concatenate([footprint(robot, start), footprint(robot, entry_pose(cart, robot))])
    return corners[ConvexHull(corners).vertices]


def _normals(polygon: np.ndarray) -> np.ndarray:
    edges = np.roll(polygon, -1, axis=0) - polygon
    return np.stack([edges[:, 1], -edges[:, 0]], axis=1)


def box_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between the bounding boxes of two point sets: a lower bound of their distance."""
    low_a, high_a, low_b, high_b = a.min(axis=0), a.max(axis=0), b.min(axis=0), b.max(axis=0)
    gap = np.maximum(np.maximum(low_a - high_b, low_b - high_a), 0.0)
    return float(np.hypot(gap[0], gap[1]))


def convex_overlap(a: np.ndarray, b: np.ndarray, depth: float = 0.0) -> bool:
    """True if the convex polygons ``a`` and ``b`` overlap or touch (separating axis theorem; disjoint
    bounding boxes settle it first); with ``depth`` > 0, only if they overlap by more than ``depth``
    (m) along every edge normal of either, so that solids that touch or graze do not count."""
    if box_gap(a, b) > 0.0:
        return False
    axes = np.concatenate([_normals(a), _normals(b)])
    length = np.linalg.norm(axes, axis=1)
    axes = (axes[length > 0] / length[length > 0, None]).T  # (2, K) unit normals (a repeated vertex has none)
    pa, pb = a @ axes, b @ axes
    overlap = np.minimum(pa.max(axis=0) - pb.min(axis=0), pb.max(axis=0) - pa.min(axis=0))
    return bool(np.all(overlap > depth) if depth > 0 else np.all(overlap >= 0.0))


def _vertex_edge_distance(points: np.ndarray, polygon: np.ndarray) -> float:
    """The least distance of ``points`` (N, 2) to the edges of ``polygon``."""
    p, q = polygon, np.roll(polygon, -1, axis=0)
    e = q - p
    w = points[:, None, :] - p[None, :, :]
    along = np.clip(np.einsum("nkd,kd->nk", w, e) / np.einsum("kd,kd->k", e, e), 0.0, 1.0)
    gap = w - along[..., None] * e[None, :, :]
    return float(np.sqrt(np.einsum("nkd,nkd->nk", gap, gap).min()))


def convex_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between the convex polygons ``a`` and ``b`` (0 when they overlap)."""
    if convex_overlap(a, b):
        return 0.0
    return min(_vertex_edge_distance(a, b), _vertex_edge_distance(b, a))


def circle_overlap(centre, radius: float, polygon: np.ndarray) -> bool:
    """True if the circle meets the convex ``polygon``: its centre inside (on one side of every
    edge) or within ``radius`` of an edge."""
    c = np.asarray(centre, dtype=float)
    edges = np.roll(polygon, -1, axis=0) - polygon
    side = edges[:, 0] * (c[1] - polygon[:, 1]) - edges[:, 1] * (c[0] - polygon[:, 0])
    return bool(np.all(side >= 0) or np.all(side <= 0)) or _vertex_edge_distance(c[None, :], polygon) <= radius


def farther_than(parts, polygon: np.ndarray, distance: float) -> bool:
    """True if every one of the convex ``parts`` is at least ``distance`` from the convex ``polygon``
    (bounding boxes that far apart settle a part without the exact distance)."""
    return all(box_gap(part, polygon) >= distance or convex_distance(part, polygon) >= distance for part in parts)
