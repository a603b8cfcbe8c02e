"""Vectorised 2D lidar: ray casting against segments, noise, dropouts, self-occlusion.

Ray i starts at o_i with unit direction d_i; segment j runs from p_j along e_j = q_j - p_j.
The hit o + t d = p + u e solves, with cross(a, b) = a_x b_y - a_y b_x,

    den_ij = cross(d_i, e_j)
    t_ij   = cross(p_j - o_i, e_j) / den_ij      (range along the ray, t > 0)
    u_ij   = cross(p_j - o_i, d_i) / den_ij      (position on the segment, 0 <= u <= 1)

Expanding the crosses, every (rays x segments) term is a product of a fixed (rays x 2) matrix
and a (2 x segments) matrix, so one scan is a handful of BLAS products and no Python loop:
den = D @ [e_y; -e_x], cross(p - o, e) = cross(p, e) - O @ [e_y; -e_x],
cross(p - o, d) = D @ [-p_y; p_x] - cross(o, d). Casting happens in frame R, where the beams'
origins O and directions D never change, so only the segments are moved each step.
Segments whose outward normal faces away from every lidar cannot be a first hit and are culled.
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


def facing_segments(origins: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Mask of counter-clockwise outline edges whose outside faces at least one origin.

    The outward normal of a CCW edge e is (e_y, -e_x); the edge faces o when
    cross(e, o - p) < 0, i.e. o lies on its right-hand (outer) side.
    """
    edges = ends - starts
    side = edges[None, :, 0] * (origins[:, None, 1] - starts[None, :, 1]) - \
        edges[None, :, 1] * (origins[:, None, 0] - starts[None, :, 0])
    return np.any(side < 0.0, axis=0)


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
        self._vis_origins = self.origins[self.visible]
        self._vis_directions = self.directions[self.visible]
        self._vis_index = np.flatnonzero(self.visible)
        self._mount_origins = np.array([(m.x, m.y) for m in spec.mounts])
        self._cos_max_incidence = math.cos(spec.max_incidence)

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    def true_ranges(self, robot_pose: Pose2D, starts: np.ndarray, ends: np.ndarray):
        """Noise-free ranges (n_rays,) of every beam and the segment each hit (-1: none/blocked).

        ``starts``/``ends`` are CCW outline edges in the world frame; the robot is at ``robot_pose``.
        """
        inv = _world_to_robot(robot_pose)
        s_r, e_r = starts @ inv[0] + inv[1], ends @ inv[0] + inv[1]
        keep = np.flatnonzero(facing_segments(self._mount_origins, s_r, e_r))
        ranges = np.full(self.n_rays, np.inf)
        index = np.full(self.n_rays, -1)
        r_vis, i_vis = cast_rays(self._vis_origins, self._vis_directions, s_r[keep], e_r[keep])
        ranges[self._vis_index] = r_vis
        index[self._vis_index] = np.where(i_vis >= 0, keep[np.maximum(i_vis, 0)], -1)
        return ranges, index, s_r, e_r

    def scan(self, robot_pose: Pose2D, starts: np.ndarray, ends: np.ndarray,
             rng: np.random.Generator) -> LidarScan:
        """A noisy scan: Gaussian range noise, random and grazing-angle dropouts, range limits."""
        spec = self.spec
        ranges, index, s_r, e_r = self.true_ranges(robot_pose, starts, ends)
        hit = index >= 0
        edges = (e_r - s_r)[np.maximum(index, 0)]
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        cos_incidence = np.abs(cross2(self.directions, edges)) / np.maximum(lengths, _EPS)
        true_range = np.where(hit, ranges, 0.0)
        sigma = spec.range_sigma + spec.range_sigma_per_m * true_range
        measured = true_range + rng.standard_normal(self.n_rays) * sigma
        dropped = rng.random(self.n_rays) < spec.dropout
        valid = hit & ~dropped & (cos_incidence >= self._cos_max_incidence)
        valid &= (measured >= spec.range_min) & (measured <= spec.range_max)
        measured = np.where(valid, measured, np.inf)
        beams = np.flatnonzero(valid)
        points = self.origins[beams] + measured[beams, None] * self.directions[beams]
        return LidarScan(measured.reshape(len(spec.mounts), spec.n_beams), points, beams)


def _world_to_robot(robot_pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with p_R = p_W @ A + b for row vectors."""
    c, s = math.cos(robot_pose.yaw), math.sin(robot_pose.yaw)
    a = np.array([[c, -s], [s, c]])  # p_W @ a == R^T p_W as rows
    b = -np.array([robot_pose.x, robot_pose.y]) @ a
    return a, b
