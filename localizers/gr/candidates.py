"""GR with a prior (beyond the paper): every candidate cart, gated by the prior, scored by the scan.

The paper's GR keeps one rail pair, the one whose descriptors are nearest the reference's. In a bay
with two identical carts, or with pallets and walls that form the same line pairs as rails, that
pair can belong to the wrong object; with a rail partly hidden there may be no pair at all. Given a
prior, the expected pin pose mu in R with covariance Sigma (`dock_env.localization.PosePrior`),
the paper's estimate is kept when it passes the gate of step 4: that pair is then the cart the
prior expects, found at the cost of GR without a prior (`localizers.gr.localizer`). When it is
missing or the gate rejects it, every candidate is searched:

1. Candidates, each a pin pose in R (frame C; ``rail_centre`` maps it to the rail centre):
   * ``pair``: every rail pair that passes the geometric filter. With refinement, which replaces
     a seed's pose, each is placed by its four completed key points directly (`keyed_seeds`):
     the rail centre at their mean, the rails along the sum of the two completed lines'
     directions. Without it (the paper's GR, whose pose is the estimate) each is fitted on them as
     the paper fits its one matched pair (RANSAC rigid fit, `estimation`);
   * ``short_pair``: the rail pairs of the short-segment Hough pass below (near pieces of rails
     that occlusion cut shorter than h_min), placed the same way (with refinement only);
   * ``line``: every Hough line taken as the left or the right rail's inner face, when one rail
     is hidden or too sparse to form a pair. The line fixes the yaw and the lateral position; the
     position s along the rails is the one most consistent with the prior: with r(s) = r_0 + s a,
     a = (cos yaw, sin yaw, 0) and r_0 the residual at s = 0, d^2(s) = r(s)^T Sigma^-1 r(s) is
     least at s* = -(a^T Sigma^-1 r_0) / (a^T Sigma^-1 a);
   * ``legs``: every pair of short segments that can be the legs' front faces, the L's short legs,
     which face the robot and stay dense when the rails are sparse. With midpoints m_1, m_2, the
     pair qualifies when w <= |m_2 - m_1| <= w + 2t (the midpoints of any visible parts of the
     two faces, w = rail_gap, t = leg_length) and all four endpoints lie within ``band`` of the
     line through the midpoints; the rails are perpendicular to that line, pointing away from
     the robot, and the rail centre lies l/2 behind the mouth centre (m_1 + m_2) / 2. The short
     segments come from a second Hough pass tuned for them (`GRParams.leg_*`).
2. Pre-gate and merge: refinement moves a candidate mostly along the rails (the faithful far ends
   are its weak coordinate, and a ``line`` candidate has no along evidence of its own), so a seed
   is a candidate only if min_s d^2(s) <= g, the gate below; with W = Sigma^-1 that minimum is
   r^T W r - (a^T W r)^2 / (a^T W a). Seeds that refinement cannot tell apart (within ``band``
   sideways, ``MERGE_YAW`` in yaw and ``MERGE_ALONG`` along the rails of an earlier seed, in the
   order pair, short_pair, legs, line) become one candidate, the first of them.
3. Score: ``inliers``, the number of scan points within a band of the two rails' solids (long
   sections and legs, `cart_boxes`) at the candidate's unrefined pose. The band is the first
   refinement's (``coarse_band`` times ``band``), so that a seed a few centimetres or degrees off
   (a ``legs`` candidate whose faces are partly hidden, a ``line`` candidate placed along the rails
   by the prior) still counts the points refinement will collect; without refinement, where the
   ``pair`` fits are the poses estimated, it is ``band``.
4. Refine the best, then gate it (`ranked`): in the order of most inliers, ties broken by the
   smaller along-free d^2 of step 2, each candidate is refined (`localizers.gr.refine`) twice:
   first with the band ``coarse_band`` times wider, so that a seed off by a few centimetres still
   collects its rails, then with the normal band from that result. The estimate is the first whose
   rails have points and whose refined pose passes the gate d^2 = r^T Sigma^-1 r <= g =
   F^-1_chi2(3)(p), 16.27 at p = 0.999 (``gate_probability``), r = (x, y, wrap(yaw)) - mu: the true
   cart fails it in a fraction 1 - p of scans when the prior is consistent. A candidate whose rails
   have no points is dropped; one that fails the gate is kept, refined, with its d^2. When none
   passes there is no estimate (None), because a cart the prior rules out is the wrong
   cart more often than the prior is wrong. Mostly the first candidate is the estimate, so a scan
   costs one refinement whatever number of candidates it holds. Without refinement (the paper's GR)
   only ``pair`` candidates exist, and each is gated at its own pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from dock_env.geometry import Pose2D
from dock_env.localization import PosePrior
from dock_env.specs import CartSpec
from localizers.gr.hfd import index_pairs

MERGE_YAW = math.radians(1.0)  # seeds this close in yaw (and below) refine to the same candidate
MERGE_ALONG = 0.1  # m, a third of the refinement's mouth search


@dataclass(frozen=True, eq=False)
class Seeds:
    """Unrefined candidates: (S, 3) pin poses (x, y, yaw) in R, and per seed its source (``pair``,
    ``short_pair``, ``legs`` or ``line``) and the indices of the Hough lines or segments it came from."""

    poses: np.ndarray
    sources: tuple[str, ...]
    lines: tuple[tuple[int, ...], ...]

    @classmethod
    def of(cls, source: str, poses, lines) -> Seeds:
        """Seeds of one ``source`` from (S, 3) poses and S rows of line indices."""
        return cls(np.asarray(poses, dtype=float).reshape(-1, 3), (source,) * len(lines),
                   tuple(tuple(int(v) for v in idx) for idx in lines))

    def __add__(self, other: Seeds) -> Seeds:
        return Seeds(np.concatenate([self.poses, other.poses]), self.sources + other.sources,
                     self.lines + other.lines)

    def pose(self, k: int) -> Pose2D:
        return Pose2D(*(float(v) for v in self.poses[k]))


@dataclass(frozen=True, eq=False)
class Candidate:
    """One candidate cart: its pin pose in R (the seed's until it is refined), the seed (pose, source,
    line indices) and how many seeds merged into it, its covariance and refinement info (refined
    only), its inliers (step 3, at the seed) and d^2 (of the refined pose; unrefined: the along-free
    d^2 of step 2)."""

    pose: Pose2D
    seed: Pose2D
    source: str
    lines: tuple[int, ...]
    merged: int = 1
    covariance: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    inliers: int = 0
    d2: float = math.inf
    refined: bool = False

    def summary(self, gate: float) -> dict:
        """The candidate as a plain dict for ``debug["candidates"]``."""
        return {"pose": self.pose, "seed": self.seed, "source": self.source, "lines": self.lines,
                "merged": self.merged, "inliers": self.inliers, "d2": self.d2, "refined": self.refined,
                "passed": self.d2 <= gate}


def residuals(poses: np.ndarray, prior: PosePrior) -> np.ndarray:
    """(S, 3) r = (x, y, wrap(yaw)) - mu, as `PosePrior.mahalanobis2` takes it."""
    r = poses - prior.pose.as_array()
    r[:, 2] = np.remainder(r[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    return r


def _along(yaws: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(yaws), np.sin(yaws), np.zeros_like(yaws)], axis=1)


def best_along_shift(poses: np.ndarray, prior: PosePrior) -> np.ndarray:
    """(S,) s* minimising d^2 of each pose moved by s along its own x axis (module docstring, step 1)."""
    a = _along(poses[:, 2])
    wa = np.linalg.solve(prior.covariance, a.T).T
    return -np.einsum("sk,sk->s", wa, residuals(poses, prior)) / np.einsum("sk,sk->s", wa, a)


def shifted(poses: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(S, 3) poses moved by ``s`` along their own x axes (the rails)."""
    return poses + s[:, None] * _along(poses[:, 2])


def min_along_d2(poses: np.ndarray, prior: PosePrior) -> np.ndarray:
    """(S,) min over s of d^2 of each pose moved by s along the rails (module docstring, step 2)."""
    r = residuals(poses, prior)
    a = _along(poses[:, 2])
    w = np.linalg.inv(prior.covariance)
    wr, wa = r @ w, a @ w
    return np.einsum("sk,sk->s", wr, r) - np.einsum("sk,sk->s", wa, r) ** 2 / np.einsum("sk,sk->s", wa, a)


def pins_from_rail_centres(cart: CartSpec, centres: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(S, 3) pin poses of carts whose rail centres are at (S, 2) ``centres`` with the rails along
    ``yaws``: the pin lies goal_offset = (x_off, y_off) from the rail centre in the rails' axes."""
    x_off, y_off = cart.goal_offset
    c, s = np.cos(yaws), np.sin(yaws)
    return np.stack([centres[:, 0] + c * x_off - s * y_off, centres[:, 1] + s * x_off + c * y_off, yaws], axis=1)


def line_seeds(lines: np.ndarray, prior: PosePrior, cart: CartSpec) -> Seeds:
    """``line`` seeds of (K, 2, 2) lines in metres oriented away from the robot: per line, the pose
    with it as the left and as the right inner face, along the rails at s* (module docstring)."""
    d = lines[:, 1] - lines[:, 0]
    yaws = np.repeat(np.arctan2(d[:, 1], d[:, 0]), 2)
    side = np.tile([1.0, -1.0], len(lines))
    normals = np.stack([-np.sin(yaws), np.cos(yaws)], axis=1)
    centres = np.repeat(lines[:, 0], 2, axis=0) - (side * cart.rail_gap / 2)[:, None] * normals
    poses = pins_from_rail_centres(cart, centres, yaws)
    poses = shifted(poses, best_along_shift(poses, prior))
    return Seeds.of("line", poses, np.repeat(np.arange(len(lines)), 2)[:, None])


def keyed_seeds(source: str, keys: np.ndarray, sides: np.ndarray, cart: CartSpec) -> Seeds:
    """``source`` seeds (``pair`` or ``short_pair``) from (P, 4, 2) completed key points (start_L,
    end_L, start_R, end_R) in metres and their (P, 2) line indices (module docstring, step 1)."""
    direction = keys[:, 1] - keys[:, 0] + keys[:, 3] - keys[:, 2]
    poses = pins_from_rail_centres(cart, keys.mean(axis=1), np.arctan2(direction[:, 1], direction[:, 0]))
    return Seeds.of(source, poses, sides)


def leg_pair_seeds(segments: np.ndarray, cart: CartSpec, band: float) -> Seeds:
    """``legs`` seeds from (K, 2, 2) segments in metres (module docstring, step 1)."""
    i, j = index_pairs(len(segments))
    mids = segments.mean(axis=1)
    gap = mids[j] - mids[i]
    sep = np.hypot(gap[:, 0], gap[:, 1])
    ok = (sep >= cart.rail_gap) & (sep <= cart.rail_gap + 2 * cart.leg_length)
    i, j, m = i[ok], j[ok], gap[ok] / sep[ok, None]
    normal = np.stack([-m[:, 1], m[:, 0]], axis=1)
    ends = np.concatenate([segments[i], segments[j]], axis=1)  # (P, 4, 2)
    collinear = np.all(np.abs(np.einsum("pk,pek->pe", normal, ends - mids[i][:, None])) <= band, axis=1)
    i, j, normal = i[collinear], j[collinear], normal[collinear]
    mouth = (mids[i] + mids[j]) / 2
    inward = normal * np.sign(np.einsum("pk,pk->p", normal, mouth))[:, None]  # rails point away from R's origin
    centres = mouth + cart.rail_length / 2 * inward
    poses = pins_from_rail_centres(cart, centres, np.arctan2(inward[:, 1], inward[:, 0]))
    return Seeds.of("legs", poses, np.stack([i, j], axis=1))


def merge(poses: np.ndarray, lateral: float) -> np.ndarray:
    """(S,) for each seed the index of the first earlier-or-same seed it merges into: within
    ``lateral`` sideways, `MERGE_YAW` in yaw and `MERGE_ALONG` along the rails of that seed."""
    d = poses[:, None, :2] - poses[None, :, :2]  # [k, j]: seed k seen from seed j
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    along, side = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    dyaw = np.abs(np.remainder(poses[:, None, 2] - poses[None, :, 2] + math.pi, 2 * math.pi) - math.pi)
    close = (np.abs(along) <= MERGE_ALONG) & (np.abs(side) <= lateral) & (dyaw <= MERGE_YAW)
    rep = np.arange(len(poses))
    for k in range(1, len(poses)):
        heads = np.flatnonzero(close[k, :k] & (rep[:k] == np.arange(k)))
        if len(heads):
            rep[k] = heads[0]
    return rep


def cart_boxes(cart: CartSpec) -> np.ndarray:
    """(4, 4) boxes (u0, v0, u1, v1) of the rails' long sections and legs in the rail-centre frame."""
    l2, g2, th, t = cart.rail_length / 2, cart.rail_gap / 2, cart.rail_thickness, cart.leg_length
    left = [(-l2, g2, l2, g2 + th), (-l2, g2, -l2 + th, g2 + t)]
    return np.array(left + [(u0, -v1, u1, -v0) for u0, v0, u1, v1 in left])


@numba.njit(cache=True, nogil=True)
def _count_inside(points, centres, boxes, band):
    """(K,) per rail-centre pose (x, y, yaw), the points within ``band`` of any of the (u0, v0, u1, v1) boxes."""
    out = np.zeros(len(centres), dtype=np.int64)
    for k in range(len(centres)):
        c, s = math.cos(centres[k, 2]), math.sin(centres[k, 2])
        for i in range(len(points)):
            dx, dy = points[i, 0] - centres[k, 0], points[i, 1] - centres[k, 1]
            u, v = c * dx + s * dy, -s * dx + c * dy
            for b in range(len(boxes)):
                if boxes[b, 0] - band <= u <= boxes[b, 2] + band and boxes[b, 1] - band <= v <= boxes[b, 3] + band:
                    out[k] += 1
                    break
    return out


def template_inliers(points: np.ndarray, poses: list[Pose2D], cart: CartSpec, band: float) -> np.ndarray:
    """(K,) how many ``points`` lie within ``band`` (per axis) of the rails' solids at each pin pose."""
    if not poses:
        return np.zeros(0, dtype=int)
    pins = np.array([p.as_array() for p in poses])
    x_off, y_off = cart.goal_offset
    c, s = np.cos(pins[:, 2]), np.sin(pins[:, 2])
    centres = np.stack([pins[:, 0] - c * x_off + s * y_off, pins[:, 1] - s * x_off - c * y_off, pins[:, 2]], axis=1)
    return _count_inside(points, centres, cart_boxes(cart), band)


def ranked(candidates: list[Candidate]) -> list[int]:
    """Indices of ``candidates`` in the order they are refined and gated (step 4): most inliers first,
    then the smallest d^2."""
    return sorted(range(len(candidates)), key=lambda k: (-candidates[k].inliers, candidates[k].d2))
