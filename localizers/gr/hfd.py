"""GR step 2, the Hough-transform-based Feature Detector (paper IV-C-2, Fig. 6b and 7b-d).

All quantities are in pixels of one `PixelGrid`; a line is a (2, 2) array (start, end) of (u, v).

* Hough Transform: ``cv2.HoughLinesP`` keeps segments at least ``h_min`` long (paper: 0.4 l)
  whose points are at most ``gap_max`` apart (paper: 0.3 l).
* Orientation: a segment's start is the endpoint nearer the viewpoint (the robot), its end the
  farther one, so "start" is the rail's mouth end and "end" its back end. HoughLinesP returns the
  two endpoints in no particular order; the paper does not say how it orders them.
* Descriptor Combinations: for every pair (i, j), i the longer line with start s_i, unit direction
  a_i and left normal n_i = (-a_i,y, a_i,x), and j the shorter one,
      d_start = |n_i . (s_j - s_i)|,   d_end = |n_i . (e_j - s_i)|,
      theta_diff = angle between the two lines as undirected lines, in [0, pi/2].
* Geometric Filter: keep a pair when w_min <= d_start, d_end <= w_max, theta_diff <= theta_max
  (paper: "orientation relationships") and h_min <= |line| <= h_max for both lines (the detected,
  not yet completed, lengths). The paper filters after completing the rails; the filter reads
  only descriptors and detected lengths, so filtering first gives the same result with less work.
  Beyond the paper (``same_direction``, used with a prior): both lines must point the same way.
  The rails of a cart seen from its mouth both run away from the robot; an antiparallel pair (the
  robot between two lines, one ahead and one behind) has no common direction to complete the
  rails along, and the paper's filter, which compares undirected lines, lets it through.
* Complete Rails: of the pair, the left line is the one on the left of the longer line's direction.
  A frame sits at the end (back) point of each line with its x-axis along the line; the primary
  frame is the one farther along the rails (the mean direction of the pair), the secondary end
  slides along its own line until its x-coordinate in the primary frame is 0, and both lines are
  re-grown backward from their ends to the rail length l. The paper says "farther" without a
  measure; along the rails is what makes the primary frame "better represent the end of the rail".
  An antiparallel pair has no mean direction; its first line is then the primary one.
  Key points, per pair: (start_L, end_L, start_R, end_R).

Readings (`HFDConfig` fields; the first value of each is the default, the reading above). Where
the paper's words admit more than one reading, each is a choice here, so that its effect can be
measured (README, "Auditing the paper's GR"):

* ``descriptor_points`` (``shorter``, ``longer``): d_start, d_end at the shorter line's endpoints,
  measured to the longer line; or at the longer line's endpoints, measured to the shorter line.
* ``length_filter`` (``detected``, ``completed``): h_min <= length <= h_max on the detected lines;
  or on the completed ones (always l, so the test never removes a pair).
* ``complete_anchor`` (``end``, ``start``): the frames sit at the lines' far (back) ends and the
  lines grow backward to l; or at their near (mouth) ends, the primary frame being the nearer
  one, and the lines grow forward to l.
* ``primary_frame`` (``along``, ``range``): "farther" (or, with ``start``, "nearer") measured along
  the pair's mean direction; or as the distance from the robot.
* ``secondary_shift`` (``along_line``, ``perpendicular``): the secondary anchor slides along its own
  line to x = 0 in the primary frame; or moves to the foot of the perpendicular from the primary
  anchor onto its line.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numba
import numpy as np


@dataclass(frozen=True)
class HFDConfig:
    """HFD thresholds in pixels and radians (see the module docstring)."""

    h_min: float
    h_max: float
    gap_max: float
    w_min: float
    w_max: float
    theta_max: float
    rail_length: float
    votes: int
    theta_step: float
    max_lines: int
    same_direction: bool = False  # keep only pairs whose lines point the same way (beyond the paper)
    descriptor_points: str = "shorter"  # readings: see the module docstring's table
    length_filter: str = "detected"
    complete_anchor: str = "end"
    primary_frame: str = "along"
    secondary_shift: str = "along_line"


#: The readings of the ambiguous HFD steps: HFDConfig field -> its values, the default first.
READINGS = {"descriptor_points": ("shorter", "longer"), "length_filter": ("detected", "completed"),
            "complete_anchor": ("end", "start"), "primary_frame": ("along", "range"),
            "secondary_shift": ("along_line", "perpendicular")}


@dataclass(frozen=True, eq=False)
class HFDResult:
    """lines (K, 2, 2); pairs (P, 2) line indices (longer, shorter); descriptors (P, 3);
    kept (P,) filter mask; keys (Pk, 4, 2) completed key points of the kept pairs and
    sides (Pk, 2) their (left, right) line indices."""

    lines: np.ndarray
    pairs: np.ndarray
    descriptors: np.ndarray
    kept: np.ndarray
    keys: np.ndarray
    sides: np.ndarray


def detect_lines(image: np.ndarray, cfg: HFDConfig) -> np.ndarray:
    """Hough segments of a binary image as (K, 2, 2) float (u, v) endpoints, at most ``max_lines``
    of them, longest first."""
    found = cv2.HoughLinesP(image, 1.0, cfg.theta_step, cfg.votes, minLineLength=cfg.h_min,
                            maxLineGap=cfg.gap_max)
    if found is None:
        return np.zeros((0, 2, 2))
    lines = found.reshape(-1, 2, 2).astype(float)
    lengths = _length(lines[:, 1] - lines[:, 0])
    return lines[np.argsort(-lengths, kind="stable")[: cfg.max_lines]]


def orient_lines(lines: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """Swap endpoints so that each line starts at the endpoint nearer ``viewpoint``."""
    near = _length(lines - viewpoint)
    swap = near[:, 1] < near[:, 0]
    out = lines.copy()
    out[swap] = lines[swap, ::-1]
    return out


@functools.cache
def index_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, k=1)``, read-only and built once per n (it costs more than the descriptors)."""
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _length(v: np.ndarray) -> np.ndarray:
    return np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / _length(v)[..., None]


def _left_normal(a: np.ndarray) -> np.ndarray:
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


def pair_descriptors(lines: np.ndarray, points: str = "shorter") -> tuple[np.ndarray, np.ndarray]:
    """All pairs (longer, shorter) of (K, 2, 2) lines and their (P, 3) descriptors
    (d_start, d_end, theta_diff); ``points`` is the line whose endpoints the distances are taken at
    (``descriptor_points``: "shorter", measured to the longer line, or "longer", to the shorter)."""
    i, j = index_pairs(len(lines))
    lengths = _length(lines[:, 1] - lines[:, 0])
    units = _unit(lines[:, 1] - lines[:, 0])
    swap = lengths[j] > lengths[i]
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    a, b = units[i], units[j]
    base, at = (i, j) if points == "shorter" else (j, i)
    n = _left_normal(units[base])
    d_start = np.abs(np.einsum("pk,pk->p", n, lines[at, 0] - lines[base, 0]))
    d_end = np.abs(np.einsum("pk,pk->p", n, lines[at, 1] - lines[base, 0]))
    theta = np.arccos(np.clip(np.abs(np.einsum("pk,pk->p", a, b)), 0.0, 1.0))
    return np.stack([i, j], axis=1), np.stack([d_start, d_end, theta], axis=1)


def geometric_filter(lines: np.ndarray, pairs: np.ndarray, descriptors: np.ndarray, cfg: HFDConfig) -> np.ndarray:
    """Mask of the pairs whose descriptors and detected lengths fit a cart's rails (and, with
    ``same_direction``, whose lines point the same way)."""
    if cfg.length_filter == "detected":
        lengths = _length(lines[:, 1] - lines[:, 0])[pairs]
    else:  # the completed lines, every one l long
        lengths = np.full(pairs.shape, cfg.rail_length)
    d = descriptors[:, :2]
    kept = (np.all((d >= cfg.w_min) & (d <= cfg.w_max), axis=1) & (descriptors[:, 2] <= cfg.theta_max)
            & np.all((lengths >= cfg.h_min) & (lengths <= cfg.h_max), axis=1))
    if cfg.same_direction:
        directions = lines[:, 1] - lines[:, 0]
        kept &= np.einsum("pk,pk->p", directions[pairs[:, 0]], directions[pairs[:, 1]]) > 0
    return kept


@numba.njit(cache=True, nogil=True)
def _complete(lines, pairs, rail_length, anchor, by_range, perpendicular, viewpoint):
    """complete_rails' arithmetic, one pair at a time (each expression as numpy evaluates it).
    ``anchor`` 1: frames at the end points, 0: at the start points (the nearer is primary);
    ``by_range``: farther/nearer as the distance from ``viewpoint``; ``perpendicular``: the
    secondary anchor moves to the foot of the perpendicular from the primary anchor."""
    keys = np.empty((len(pairs), 4, 2))
    sides = np.empty((len(pairs), 2), dtype=np.int64)
    dirs = np.empty((2, 2))
    ends = np.empty((2, 2))
    for p in range(len(pairs)):
        first, second = pairs[p, 0], pairs[p, 1]
        fx, fy = lines[first, 1, 0] - lines[first, 0, 0], lines[first, 1, 1] - lines[first, 0, 1]
        length = np.sqrt(fx**2 + fy**2)
        ax, ay = fx / length, fy / length
        mid_dx = (lines[second, 0, 0] + lines[second, 1, 0]) / 2 - (lines[first, 0, 0] + lines[first, 1, 0]) / 2
        mid_dy = (lines[second, 0, 1] + lines[second, 1, 1]) / 2 - (lines[first, 0, 1] + lines[first, 1, 1]) / 2
        second_is_left = -ay * mid_dx + ax * mid_dy > 0
        sides[p, 0], sides[p, 1] = (second, first) if second_is_left else (first, second)
        for k in range(2):
            line = sides[p, k]
            dx, dy = lines[line, 1, 0] - lines[line, 0, 0], lines[line, 1, 1] - lines[line, 0, 1]
            length = np.sqrt(dx**2 + dy**2)
            dirs[k, 0], dirs[k, 1] = dx / length, dy / length
            ends[k, 0], ends[k, 1] = lines[line, anchor, 0], lines[line, anchor, 1]
        if by_range:
            far = [np.sqrt((ends[k, 0] - viewpoint[0]) ** 2 + (ends[k, 1] - viewpoint[1]) ** 2) for k in range(2)]
        else:
            sx, sy = dirs[0, 0] + dirs[1, 0], dirs[0, 1] + dirs[1, 1]
            norm = np.sqrt(sx**2 + sy**2)
            # an antiparallel pair (the paper's filter lets it through) has no mean direction: the first line is primary
            mx, my = (sx / norm, sy / norm) if norm > 0 else (0.0, 0.0)
            far = [mx * ends[k, 0] + my * ends[k, 1] for k in range(2)]
        primary = 1 if (far[1] > far[0] if anchor == 1 else far[1] < far[0]) else 0
        other = 1 - primary
        shift = (dirs[primary, 0] * (ends[primary, 0] - ends[other, 0])
                 + dirs[primary, 1] * (ends[primary, 1] - ends[other, 1]))
        if perpendicular:
            shift = (dirs[other, 0] * (ends[primary, 0] - ends[other, 0])
                     + dirs[other, 1] * (ends[primary, 1] - ends[other, 1]))
        else:
            shift = shift / (dirs[primary, 0] * dirs[other, 0] + dirs[primary, 1] * dirs[other, 1])
        ends[other, 0] = ends[other, 0] + shift * dirs[other, 0]
        ends[other, 1] = ends[other, 1] + shift * dirs[other, 1]
        grow = -rail_length if anchor == 1 else rail_length
        for k in range(2):
            keys[p, 2 * k + 1 - anchor, 0] = ends[k, 0] + grow * dirs[k, 0]
            keys[p, 2 * k + 1 - anchor, 1] = ends[k, 1] + grow * dirs[k, 1]
            keys[p, 2 * k + anchor, 0], keys[p, 2 * k + anchor, 1] = ends[k, 0], ends[k, 1]
    return keys, sides


def complete_rails(lines: np.ndarray, pairs: np.ndarray, rail_length: float, anchor: str = "end",
                   primary_frame: str = "along", secondary_shift: str = "along_line",
                   viewpoint=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Completed key points (P, 4, 2) = (start_L, end_L, start_R, end_R) and (P, 2) (left, right) indices.

    With unit directions a_p (primary) and a_s (secondary) and end points e_p, e_s, the secondary
    end moves to e_s + s a_s with s = a_p . (e_p - e_s) / (a_p . a_s), which puts it at x = 0 in
    the primary frame (``secondary_shift="perpendicular"``: s = a_s . (e_p - e_s), the foot of the
    perpendicular from e_p); each start is then end - l a. With ``anchor="start"`` the same holds
    for the start points (the nearer is primary) and each end is start + l a. ``primary_frame="range"``
    measures farther/nearer as the distance from ``viewpoint`` instead of along the mean direction.
    """
    if len(pairs) == 0:
        return np.zeros((0, 4, 2)), np.zeros((0, 2), dtype=int)
    return _complete(np.ascontiguousarray(lines, dtype=float), np.ascontiguousarray(pairs, dtype=np.int64),
                     float(rail_length), 1 if anchor == "end" else 0, primary_frame == "range",
                     secondary_shift == "perpendicular", np.asarray(viewpoint, dtype=float).reshape(2))


def hfd(image: np.ndarray, viewpoint: np.ndarray, cfg: HFDConfig) -> HFDResult:
    """Hough lines, descriptor combinations, geometric filter and completed rails of one image."""
    return describe(detect_lines(image, cfg), viewpoint, cfg)


def describe(found: np.ndarray, viewpoint: np.ndarray, cfg: HFDConfig) -> HFDResult:
    """The HFD after the Hough transform: ``found`` (K, 2, 2) as `detect_lines` returns them, oriented,
    paired, filtered and completed with ``cfg`` (whose Hough settings found them)."""
    lines = orient_lines(found, viewpoint)
    pairs, descriptors = pair_descriptors(lines, cfg.descriptor_points)
    kept = geometric_filter(lines, pairs, descriptors, cfg)
    keys, sides = complete_rails(lines, pairs[kept], cfg.rail_length, cfg.complete_anchor, cfg.primary_frame,
                                 cfg.secondary_shift, viewpoint)
    return HFDResult(lines, pairs, descriptors, kept, keys, sides)
