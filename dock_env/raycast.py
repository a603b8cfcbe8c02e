"""Ray casting against segments: arbitrary rays (`cast_rays`) and fans of evenly spaced beams
(`cast_fans`).

Ray i starts at o_i with unit direction d_i; segment j runs from p_j along e_j = q_j - p_j.
The hit o + t d = p + u e solves, with cross(a, b) = a_x b_y - a_y b_x,

    den_ij = cross(d_i, e_j)
    t_ij   = cross(p_j - o_i, e_j) / den_ij      (range along the ray, t > 0)
    u_ij   = cross(p_j - o_i, d_i) / den_ij      (position on the segment, 0 <= u <= 1)

`cast_rays` evaluates every (ray, segment) pair with a few BLAS products; it serves arbitrary
rays (the body's self-occlusion mask is computed once with it).

`cast_circles` adds round obstacles that move (people's legs): each beam meets each circle where
it is at that beam's own time, in closed form.

`cast_fans` serves scans. Its beams come in fans (`BeamFans`): fan g holds beams
b = first_g + i, i = 0 .. count_g - 1, whose bearings are a_g + i s_g and whose origins lie
within slack_g of a common point c_g. An instantaneous scan is one fan per lidar unit with
slack 0; a scan taken while the robot moves is one fan per (unit, physics sub-step), over
which the pose changes linearly, so bearings stay evenly spaced and origins stay close.
A segment subtends less than pi from c_g, so the beams that can meet it are one contiguous
range of i found in closed form from its endpoints' bearings: in the fan's angular coordinate
phi = sign(s_g) (bearing - a_g) mod 2 pi, the segment spans [phi_start, phi_start + width],
widened by asin(slack_g / r_min) on each side (r_min: the segment's distance from c_g), since
a hit seen from the beam's own origin and from c_g differ in bearing by at most that much.
Beams i = floor(phi_lo / |s_g|) .. floor(phi_hi / |s_g|) + 1 (one spare against rounding),
and the same range shifted by +-2 pi for arcs that wrap, are then tested exactly with each
beam's own origin and direction: a few tests per beam instead of one per segment.

Outline edges are counter-clockwise, so the outward normal of e = q - p is (e_y, -e_x): a ray
can only enter a solid through an edge it meets from outside, den = cross(d, e) < 0, and an
edge whose line has every origin of the fan behind it (cross(e, c - p) >= slack |e|) is culled.
The kernel is compiled with numba (cached on disk after the first run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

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


def cast_circles(origins: np.ndarray, directions: np.ndarray, centres: np.ndarray,
                 radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each beam against circles: beam b leaves origins[b] along the unit directions[b]
    (B, 2) and meets circle c at centres[b, c] (B or 1, C, 2) of radius radii[c] (C,).

    With w = o - c and beta = d . w, the point o + t d lies on the circle where
    t^2 + 2 beta t + |w|^2 - r^2 = 0; the beam enters at t = -beta - sqrt(D), D = beta^2 - |w|^2 + r^2,
    if D >= 0 and t > 0 (a beam that starts inside a circle sees none of it). The outward normal there
    is (w + t d) / r, so the cosine of the incidence angle is -d . n = sqrt(D) / r.
    Returns (ranges (B,), circle index (B,), cos_incidence (B,)) as `cast_fans` does (inf, -1, NaN
    where no circle is hit).
    """
    n = len(origins)
    if centres.shape[1] == 0:
        return np.full(n, np.inf), np.full(n, -1), np.full(n, np.nan)
    w = origins[:, None, :] - centres  # (B, C, 2)
    beta = np.einsum("bd,bcd->bc", directions, w)
    disc = beta**2 - np.einsum("bcd,bcd->bc", w, w) + radii**2
    root = np.sqrt(np.maximum(disc, 0.0))
    t = np.where((disc >= 0.0) & (-beta - root > _EPS), -beta - root, np.inf)
    index = np.argmin(t, axis=1)
    rows = np.arange(n)
    ranges = t[rows, index]
    hit = np.isfinite(ranges)
    return ranges, np.where(hit, index, -1), np.where(hit, root[rows, index] / radii[index], np.nan)


@dataclass(frozen=True, eq=False)
class BeamFans:
    """Fans of beams, as in the module docstring: fan g is beams first[g] .. first[g] + count[g] - 1
    at bearings bearing[g] + i step[g] (step signed: > 0 counter-clockwise), leaving from within
    slack[g] metres of centre[g]. Arrays of length G (centre: (G, 2))."""

    first: np.ndarray
    count: np.ndarray
    centre: np.ndarray
    bearing: np.ndarray
    step: np.ndarray
    slack: np.ndarray


def cast_fans(fans: BeamFans, origins: np.ndarray, directions: np.ndarray, starts: np.ndarray,
              ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hits of the beams of ``fans``; beam b leaves origins[b] along directions[b] (B, 2).

    ``starts``/``ends``: counter-clockwise outline edges (M, 2). Returns, as `cast_rays` does,
    (ranges (B,), segment index (B,)) and the cosine of each hit's incidence angle,
    |cross(d, e)| / |e| (NaN where nothing is hit). Where two segments tie for a beam's nearest
    hit, the later segment wins.
    """
    n = len(directions)
    ranges, index, cos_incidence = np.full(n, np.inf), np.full(n, -1), np.full(n, np.nan)
    _cast_fans_kernel(fans.first, fans.count, fans.centre, fans.bearing, fans.step, fans.slack,
                      origins, directions, np.ascontiguousarray(starts), np.ascontiguousarray(ends),
                      ranges, index, cos_incidence)
    return ranges, index, cos_incidence


@numba.njit(cache=True)
def _cast_fans_kernel(first, count, centre, bearing, step, slack, origins, directions, starts, ends,
                      ranges, index, cos_incidence):
    two_pi = 2.0 * math.pi
    for g in range(len(first)):
        cx, cy = centre[g, 0], centre[g, 1]
        spacing = abs(step[g])
        sign = 1.0 if step[g] > 0.0 else -1.0
        for m in range(len(starts)):
            px, py = starts[m, 0] - cx, starts[m, 1] - cy
            ex, ey = ends[m, 0] - starts[m, 0], ends[m, 1] - starts[m, 1]
            length = math.hypot(ex, ey)
            if ex * (-py) - ey * (-px) >= slack[g] * length:  # cross(e, c - p): the fan is behind the edge
                continue
            qx, qy = ends[m, 0] - cx, ends[m, 1] - cy
            bearing_p = ((math.atan2(py, px) - bearing[g]) * sign) % two_pi
            bearing_q = ((math.atan2(qy, qx) - bearing[g]) * sign) % two_pi
            if (px * qy - py * qx > 0.0) == (sign > 0.0):  # p comes first in the fan's direction
                arc_start, width = bearing_p, (bearing_q - bearing_p) % two_pi
            else:
                arc_start, width = bearing_q, (bearing_p - bearing_q) % two_pi
            margin = 0.0
            if slack[g] > 0.0:
                along = min(max(-(px * ex + py * ey) / (length * length), 0.0), 1.0)
                r_min = math.hypot(px + along * ex, py + along * ey)
                margin = math.asin(slack[g] / r_min) + _EPS if slack[g] < r_min else math.pi
            for shift in (0.0, -two_pi, two_pi):
                lo = max(math.floor((arc_start - margin + shift) / spacing), 0)
                hi = min(math.floor((arc_start + width + margin + shift) / spacing) + 1, count[g] - 1)
                for i in range(lo, hi + 1):
                    b = first[g] + i
                    dx, dy = directions[b, 0], directions[b, 1]
                    den = dx * ey - dy * ex
                    if den >= -_EPS:  # parallel, or leaving through the edge
                        continue
                    wx, wy = starts[m, 0] - origins[b, 0], starts[m, 1] - origins[b, 1]
                    t = (wx * ey - wy * ex) / den
                    u = (wx * dy - wy * dx) / den
                    if t > _EPS and u >= 0.0 and u <= 1.0 and t <= ranges[b]:
                        ranges[b] = t
                        index[b] = m
                        cos_incidence[b] = -den / length
