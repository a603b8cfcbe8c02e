"""Vectorised 2D lidar: ray casting against segments, noise, dropouts, self-occlusion.

Ray i starts at o_i with unit direction d_i; segment j runs from p_j along e_j = q_j - p_j.
The hit o + t d = p + u e solves, with cross(a, b) = a_x b_y - a_y b_x,

    den_ij = cross(d_i, e_j)
    t_ij   = cross(p_j - o_i, e_j) / den_ij      (range along the ray, t > 0)
    u_ij   = cross(p_j - o_i, d_i) / den_ij      (position on the segment, 0 <= u <= 1)

`cast_rays` evaluates every (ray, segment) pair with a few BLAS products; it serves arbitrary
rays (the body's self-occlusion mask is computed once with it). Scans use `cast_fans`, which
exploits that a unit's beams are evenly spaced: a segment that faces the unit subtends less than
pi, so the beams that can meet it are one contiguous index range [k0, k1] found in closed form
from its endpoints' bearings. Only those (beam, segment) pairs are tested, a few per beam
instead of one per segment, and the nearest hit per beam is a `np.minimum.at` reduction.
Casting happens in frame R, where the beams never move; only the segments are transformed.
Edges whose outward normal faces away from a unit cannot be its first hit and are culled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dock_env.geometry import Pose2D
from dock_env.specs import LidarSpec, RobotSpec

_EPS = 1e-9


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise 2D cross product a_x b_y - a_y b_x."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def cast_rays(origins: np.ndarray, directions: np.ndarray, starts: np.ndarray,
              ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray against a set of segments.

    origins, directions: (R, 2), directions of unit length. starts, ends: (M, 2).
    Returns (ranges (R,), segment index (R,)); a ray that hits nothing has range inf and index -1.
    """
    n_rays = len(origins)
    if len(starts) == 0:
        return np.full(n_rays, np.inf), np.full(n_rays, -1)
    edges = ends - starts
    e_perp = np.stack([edges[:, 1], -edges[:, 0]])  # (2, M): d @ e_perp = cross(d, e)
    den = directions @ e_perp
    num_t = cross2(starts, edges)[None, :] - origins @ e_perp
    num_u = directions @ np.stack([-starts[:, 1], starts[:, 0]]) - cross2(origins, directions)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t / den
        u = num_u / den
    hit = (np.abs(den) > _EPS) & (t > _EPS) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf)
    index = np.argmin(t, axis=1)
    ranges = t[np.arange(n_rays), index]
    return ranges, np.where(np.isfinite(ranges), index, -1)


def cast_fans(origins: np.ndarray, yaws: np.ndarray, directions: np.ndarray, starts: np.ndarray,
              ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hits of U fans of n evenly spaced beams: beam k of unit j leaves origins[j] along
    directions[j n + k], at bearing yaws[j] + k 2 pi / n.

    ``starts``/``ends``: counter-clockwise outline edges (M, 2). The outward normal of edge
    e = q - p is (e_y, -e_x), so it faces origin o when cross(e, o - p) < 0; every facing
    (unit, edge) pair is handled at once. With bearings a_p, a_q of the edge's endpoints relative
    to the unit's yaw, it spans the counter-clockwise arc from a_start (the endpoint with
    cross(p - o, q - o) > 0 first) over width (a_end - a_start) mod 2 pi; beams
    k0 = floor(a_start / step) .. floor((a_start + width) / step) + 1 are tested (one spare on
    each side against rounding; the exact u-test decides). Returns (ranges, segment index) over
    all U n beams, as `cast_rays` does, and the cosine of each hit's incidence angle,
    |cross(d, e)| / |e| (NaN where nothing is hit).
    """
    n_units = len(origins)
    n_beams = len(directions) // n_units
    step = 2.0 * math.pi / n_beams
    ranges = np.full(len(directions), np.inf)
    index = np.full(len(directions), -1)
    cos_incidence = np.full(len(directions), np.nan)
    edges = ends - starts
    rel_p = starts[None, :, :] - origins[:, None, :]  # (U, M, 2)
    unit, edge = np.nonzero(cross2(edges[None], -rel_p) < 0.0)  # facing pairs
    if len(unit) == 0:
        return ranges, index, cos_incidence
    rel_p = rel_p[unit, edge]
    rel_q = ends[edge] - origins[unit]
    two_pi = 2.0 * math.pi
    bearing_p = (np.arctan2(rel_p[:, 1], rel_p[:, 0]) - yaws[unit]) % two_pi
    bearing_q = (np.arctan2(rel_q[:, 1], rel_q[:, 0]) - yaws[unit]) % two_pi
    ccw = cross2(rel_p, rel_q) > 0.0
    arc_start = np.where(ccw, bearing_p, bearing_q)
    width = (np.where(ccw, bearing_q, bearing_p) - arc_start) % two_pi
    k0 = np.floor(arc_start / step).astype(np.int64)
    count = np.floor((arc_start + width) / step).astype(np.int64) - k0 + 2
    pair = np.repeat(np.arange(len(k0)), count)
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    beam = unit[pair] * n_beams + (k0[pair] + offset) % n_beams
    d, e, w = directions[beam], edges[edge[pair]], rel_p[pair]
    den = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        u = (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / den
    ok = (np.abs(den) > _EPS) & (t > _EPS) & (u >= 0.0) & (u <= 1.0)
    beam, t, pair, den = beam[ok], t[ok], pair[ok], den[ok]
    np.minimum.at(ranges, beam, t)
    nearest = t == ranges[beam]
    won, hit_edge = beam[nearest], edge[pair[nearest]]
    index[won] = hit_edge
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    cos_incidence[won] = np.abs(den[nearest]) / lengths[hit_edge]
    return ranges, index, cos_incidence


@dataclass(frozen=True, eq=False)
class LidarScan:
    """One merged scan in frame R.

    ranges: (n_units, n_beams) metres, inf where a beam returned nothing.
    points: (N, 2) the valid returns in frame R. beam_index: (N,) flat index into ``ranges``.
    """

    ranges: np.ndarray
    points: np.ndarray
    beam_index: np.ndarray


class LidarArray:
    """The robot's lidars: fixed beam geometry in frame R, scans against world segments."""

    def __init__(self, spec: LidarSpec, robot: RobotSpec):
        self.spec = spec
        n = spec.n_beams
        local = 2.0 * math.pi * np.arange(n) / n
        origins, directions = [], []
        for mount in spec.mounts:
            origins.append(np.tile((mount.x, mount.y), (n, 1)))
            directions.append(np.stack([np.cos(mount.yaw + local), np.sin(mount.yaw + local)], axis=1))
        self.origins = np.concatenate(origins)
        self.directions = np.concatenate(directions)
        body = np.array(robot.outline)
        body_hits, _ = cast_rays(self.origins, self.directions, body, np.roll(body, -1, axis=0))
        self.visible = ~np.isfinite(body_hits)  # beams not blocked by the robot's own body
        self._blocked = np.flatnonzero(~self.visible)
        self._mount_origins = np.array([(m.x, m.y) for m in spec.mounts])
        self._mount_yaws = np.array([m.yaw for m in spec.mounts])
        self._cos_max_incidence = math.cos(spec.max_incidence)

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    def true_ranges(self, robot_pose: Pose2D, starts: np.ndarray, ends: np.ndarray):
        """Noise-free ranges (n_rays,) of every beam, the segment each hit (-1: none/blocked) and
        the cosine of its incidence angle.

        ``starts``/``ends`` are CCW outline edges in the world frame; the robot is at ``robot_pose``.
        """
        inv = _world_to_robot(robot_pose)
        s_r, e_r = starts @ inv[0] + inv[1], ends @ inv[0] + inv[1]
        ranges, index, cos_incidence = cast_fans(self._mount_origins, self._mount_yaws, self.directions, s_r, e_r)
        ranges[self._blocked] = np.inf
        index[self._blocked] = -1
        return ranges, index, cos_incidence

    def scan(self, robot_pose: Pose2D, starts: np.ndarray, ends: np.ndarray,
             rng: np.random.Generator) -> LidarScan:
        """A noisy scan: Gaussian range noise, random and grazing-angle dropouts, range limits."""
        spec = self.spec
        ranges, index, cos_incidence = self.true_ranges(robot_pose, starts, ends)
        beams = np.flatnonzero(index >= 0)
        cos_incidence = cos_incidence[beams]
        true_range = ranges[beams]
        measured = true_range + rng.standard_normal(len(beams)) * (
            spec.range_sigma + spec.range_sigma_per_m * true_range)
        valid = (rng.random(len(beams)) >= spec.dropout) & (cos_incidence >= self._cos_max_incidence)
        valid &= (measured >= spec.range_min) & (measured <= spec.range_max)
        beams, measured = beams[valid], measured[valid]
        all_ranges = np.full(self.n_rays, np.inf)
        all_ranges[beams] = measured
        points = self.origins[beams] + measured[:, None] * self.directions[beams]
        return LidarScan(all_ranges.reshape(len(spec.mounts), spec.n_beams), points, beams)


def _world_to_robot(robot_pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with p_R = p_W @ A + b for row vectors."""
    c, s = math.cos(robot_pose.yaw), math.sin(robot_pose.yaw)
    a = np.array([[c, -s], [s, c]])  # p_W @ a == R^T p_W as rows
    b = -np.array([robot_pose.x, robot_pose.y]) @ a
    return a, b
