"""GR step 4, Cart Estimation (paper IV-C-3): a RANSAC rigid fit and the pixel-to-metre map.

Rigid fit (2D Kabsch/Umeyama without scale). For correspondences p_k -> q_k with weights w_k,
centroids p_bar, q_bar and centred a_k = p_k - p_bar, b_k = q_k - q_bar, the rotation minimising
sum w_k |R a_k - b_k|^2 is

    theta = atan2( sum w_k (a_k x b_k), sum w_k (a_k . b_k) ),    t = q_bar - R(theta) p_bar.

The paper's "Affine Transformation" is meant to be rigid ("without introducing scaling"), so by
default no scale is estimated at all. The other reading (``scale=True``, GRParams ``transform =
"similarity"``) is what OpenCV's estimateAffinePartial2D computes: rotation, translation and one
uniform scale s = sqrt(C^2 + S^2) / sum w_k |a_k|^2 with C = sum w_k (a_k . b_k) and S = sum w_k
(a_k x b_k), t = q_bar - s R(theta) p_bar; the pose is then where the similarity takes frame C's
origin and x axis.

RANSAC: every hypothesis comes from two correspondences (the minimal sample for SE(2)); with at
most ``max_hypotheses`` possible pairs all of them are tried (deterministic), otherwise that many
are drawn from ``rng``. The hypothesis with the most inliers (|R p + t - q| <= threshold; ties go
to the smaller squared residual) wins, and the final transform is the Kabsch fit on its inliers.

Pixel to Cartesian: with M_ref and M_act the metres -> pixels maps of the reference grid (frame C)
and the scan grid (frame R), a pixel transform A_px (reference pixels -> scan pixels) is the
metric transform T_robot_cart = M_act^-1 A_px M_ref.
"""

from __future__ import annotations

import numpy as np

from localizers.gr.hfd import index_pairs
from localizers.gr.pcpp import PixelGrid


def rigid_matrix(theta, tx, ty, scale=1.0) -> np.ndarray:
    """3x3 homogeneous rigid (or, with ``scale``, similarity) transforms, stacked over the leading
    axes of the arguments."""
    c, s = scale * np.cos(theta), scale * np.sin(theta)
    zero, one = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, -s, tx], -1), np.stack([s, c, ty], -1), np.stack([zero, zero, one], -1)], -2)


def kabsch_2d(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, scale: bool = False) -> np.ndarray:
    """The 3x3 rigid transform T minimising the weighted squared distances |T src_k - dst_k|^2
    (with ``scale``, the similarity doing so)."""
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    p_bar, q_bar = w @ src, w @ dst
    a, b = src - p_bar, dst - q_bar
    cross, dot = w @ (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), w @ np.einsum("ij,ij->i", a, b)
    theta = np.arctan2(cross, dot)
    k = np.hypot(cross, dot) / (w @ np.einsum("ij,ij->i", a, a)) if scale else 1.0
    c, s = k * np.cos(theta), k * np.sin(theta)
    t = q_bar - np.array([c * p_bar[0] - s * p_bar[1], s * p_bar[0] + c * p_bar[1]])
    return rigid_matrix(theta, t[0], t[1], k)


def _two_point_hypotheses(src: np.ndarray, dst: np.ndarray, i: np.ndarray, j: np.ndarray, scale: bool):
    """(c, s, tx, ty) arrays of the rigid transforms (with ``scale``, similarities: c, s carry the scale)
    taking the midpoint of src[i], src[j] to that of dst[i], dst[j] and the direction src[i] -> src[j]
    to dst[i] -> dst[j]."""
    ds, dd = src[j] - src[i], dst[j] - dst[i]
    theta = np.arctan2(dd[:, 1], dd[:, 0]) - np.arctan2(ds[:, 1], ds[:, 0])
    c, s = np.cos(theta), np.sin(theta)
    if scale:
        k = np.hypot(dd[:, 0], dd[:, 1]) / np.hypot(ds[:, 0], ds[:, 1])
        c, s = k * c, k * s
    mid_s, mid_d = (src[i] + src[j]) / 2, (dst[i] + dst[j]) / 2
    return c, s, mid_d[:, 0] - (c * mid_s[:, 0] - s * mid_s[:, 1]), mid_d[:, 1] - (s * mid_s[:, 0] + c * mid_s[:, 1])


def ransac_rigid(src: np.ndarray, dst: np.ndarray, threshold: float, max_hypotheses: int,
                 rng: np.random.Generator | int, scale: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """(T, inlier mask) of the RANSAC rigid fit src -> dst (with ``scale``, the similarity fit), or None
    with fewer than 2 usable points. ``rng`` is a Generator or the seed of one, made only when
    hypotheses are drawn."""
    n = len(src)
    if n < 2:
        return None
    i, j = index_pairs(n)
    if len(i) > max_hypotheses:
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        pick = rng.choice(len(i), size=max_hypotheses, replace=False)
        i, j = i[pick], j[pick]
    d = src[j] - src[i]
    keep = d[:, 0] ** 2 + d[:, 1] ** 2 > 1e-18
    if not keep.any():
        return None
    c, s, tx, ty = (h[:, None] for h in _two_point_hypotheses(src, dst, i[keep], j[keep], scale))
    ex = c * src[:, 0] - s * src[:, 1] + tx - dst[:, 0]
    ey = s * src[:, 0] + c * src[:, 1] + ty - dst[:, 1]
    sq = ex * ex + ey * ey  # (hypotheses, points)
    inliers = sq <= threshold * threshold
    score = inliers.sum(axis=1) - np.where(inliers, sq, 0.0).sum(axis=1) / (threshold * threshold * n + 1.0)
    best = inliers[int(np.argmax(score))]
    return kabsch_2d(src[best], dst[best], scale=scale), best


def pixel_to_metric(transform_px: np.ndarray, grid_ref: PixelGrid, grid_act: PixelGrid) -> np.ndarray:
    """T_robot_cart = M_act^-1 A_px M_ref (see the module docstring)."""
    return np.linalg.solve(grid_act.matrix, transform_px @ grid_ref.matrix)
