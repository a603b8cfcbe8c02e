"""CL, the paper's clustering baseline (IV-B, Fig. 5): DBSCAN -> line modelling -> cart estimation.

1. Clustering: DBSCAN (scikit-learn) with eps = gap_max (paper: 30 cm, the largest gap between
   points of one rail seen at an angle) groups the scan. With eps that large a dense scan gives
   every point hundreds of neighbours, so by default DBSCAN runs on the occupied cells of a grid
   of ``cell`` metres (their mean points), each weighted by its point count (``sample_weight``):
   core-point counts stay those of the points, and memberships can differ from point-level
   DBSCAN only for gaps within a cell diagonal of eps. ``cell = 0`` clusters the points
   themselves (exact, slower). Of the clusters with at least
   ``min_cluster_size`` points, the two with the highest point density are cluster_L and cluster_R,
   left being the one with the larger mean y. The paper does not define density; it is read here
   as the number of points of the cluster (DBSCAN clusters are density-connected sets, and the
   paper's reason for the rule, "their proximity to the robot", is a point count argument).
2. Line modelling: ordinary least squares y = m x + c on each cluster (frame R, x forward),
       m = cov(x, y) / var(x),   c = y_bar - m x_bar,
   then the Average Regression m_mean = (m_L + m_R) / 2, c_mean = (c_L + c_R) / 2.
3. Cart estimation: theta = atan(m_mean); x_mean = (x_L,max + x_R,max) / 2, the mean of the
   clusters' largest x ("vertical coordinates of the farthest points"); y_mean = m_mean x_mean +
   c_mean. That is the rails' end frame A_robot^end = (x_mean, y_mean, theta); the pin lies
   l/2 - x_off before the end along the rails and y_off beside it: C = end (+) (x_off - l/2, y_off).

With a prior (`dock_env.localization.PosePrior`, the expected pin pose mu with covariance Sigma):
every pair of clusters of at least ``min_cluster_size`` points is a candidate (left = the larger
mean y), modelled and estimated as above; a candidate passes when d^2 = r^T Sigma^-1 r <=
F^-1_chi2(3)(gate_probability) with r = (x, y, wrap(yaw)) - mu, and the estimate is the passing
pair with the most points (CL's own rule), ties broken by the smaller d^2; none passing -> None.
``debug["candidates"]`` lists every pair's labels, point count, pose and d^2. The prior picks the
right clusters; it cannot undo a merge (a rail and a wall in one cluster stay one cluster).

Known failure modes, kept on purpose (paper VI-A): a wall within eps of a leg merges with the
rail's cluster (cluster merging); a wall or a neighbouring cart with more points than a rail is
selected instead (cluster swapping); the leg's points tilt each rail's regression line, which the
average cancels only when both L's are seen alike (the L-shape bias). CL gives no covariance:
its errors are biases of the model, not noise a regression variance would describe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import sklearn
from scipy.stats import chi2
from sklearn.cluster import DBSCAN

from dock_env.geometry import Pose2D, compose
from dock_env.localization import CartEstimate, PosePrior
from dock_env.specs import CartSpec
from localizers.common import check_params, clean_points, positive, positive_int


@dataclass(frozen=True)
class CLParams:
    """CL settings; gap_max is the paper's, the others are assumed."""

    gap_max: float = 0.30  # m, DBSCAN eps (paper: 30 cm)
    cell: float = 0.03  # m (eps / 10), grid cell DBSCAN runs on; 0 = on the points themselves (assumed)
    min_samples: int = 3  # DBSCAN core-point neighbourhood size (assumed)
    min_cluster_size: int = 5  # smaller clusters are never rails (assumed)
    max_range: float = 6.0  # m, points farther from the robot are ignored (assumed)
    max_points: int = 4000  # larger scans are thinned by a regular stride (bounds DBSCAN's memory)
    gate_probability: float = 0.999  # with a prior: chi-square(3) probability of the Mahalanobis gate (assumed)

    def __post_init__(self) -> None:
        check_params(self, {
            "gap_max": ("> 0", positive),
            "cell": (">= 0 and < gap_max / 2", lambda v: 0 <= v < self.gap_max / 2),
            "min_samples": ("an int >= 1", positive_int),
            "min_cluster_size": ("an int >= 2", lambda v: positive_int(v) and v >= 2),
            "max_range": ("> 0", positive), "max_points": ("an int >= 2", lambda v: positive_int(v) and v >= 2),
            "gate_probability": ("in (0, 1)", lambda v: positive(v) and v < 1),
        })


def cluster_points(points: np.ndarray, eps: float, min_samples: int, cell: float) -> np.ndarray:
    """DBSCAN labels (N,), -1 for noise; on weighted grid cells when ``cell`` > 0 (see the module docstring).

    The inputs are validated here already, so scikit-learn's own per-call validation is skipped.
    """
    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        dbscan = DBSCAN(eps=eps, min_samples=min_samples)
        if cell <= 0:
            return dbscan.fit_predict(points)
        ij = np.floor(points / cell).astype(np.int64)
        ij -= ij.min(axis=0)
        _, cell_of, counts = np.unique(ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1], return_inverse=True,
                                       return_counts=True)
        centres = np.stack([np.bincount(cell_of, points[:, k]) for k in range(2)], axis=1) / counts[:, None]
        return dbscan.fit_predict(centres, sample_weight=counts)[cell_of]


def select_clusters(points: np.ndarray, labels: np.ndarray, min_size: int) -> tuple[int, int] | None:
    """(left, right) labels of the two largest clusters of at least ``min_size`` points, or None."""
    counts = np.bincount(labels[labels >= 0])
    ids = np.flatnonzero(counts >= min_size)
    if len(ids) < 2:
        return None
    a, b = ids[np.argsort(-counts[ids], kind="stable")[:2]]
    return left_right(points, labels, int(a), int(b))


def left_right(points: np.ndarray, labels: np.ndarray, a: int, b: int) -> tuple[int, int]:
    """Clusters ``a`` and ``b`` ordered (left, right): left has the larger mean y."""
    mean_y = [points[labels == k, 1].mean() for k in (a, b)]
    return (a, b) if mean_y[0] >= mean_y[1] else (b, a)


def cluster_pairs(points: np.ndarray, labels: np.ndarray, min_size: int) -> list[tuple[int, int]]:
    """Every (left, right) pair of clusters of at least ``min_size`` points."""
    counts = np.bincount(labels[labels >= 0])
    ids = [int(k) for k in np.flatnonzero(counts >= min_size)]
    return [left_right(points, labels, a, b) for i, a in enumerate(ids) for b in ids[i + 1:]]


def fit_line(points: np.ndarray) -> tuple[float, float] | None:
    """Least-squares (m, c) of y = m x + c, or None if the points have no spread in x."""
    x, y = points[:, 0], points[:, 1]
    dx = x - x.mean()
    sxx = float(dx @ dx)
    if sxx <= 1e-12 * max(len(x), 1):
        return None
    m = float(dx @ (y - y.mean())) / sxx
    return m, float(y.mean() - m * x.mean())


def cart_from_lines(m_mean: float, c_mean: float, x_far: tuple[float, float], cart: CartSpec) -> Pose2D:
    """The pin frame C in R from the mean regression line and the clusters' largest x."""
    x_mean = 0.5 * (x_far[0] + x_far[1])
    end = Pose2D(x_mean, m_mean * x_mean + c_mean, math.atan(m_mean))
    return compose(end, Pose2D(cart.goal_offset[0] - cart.rail_length / 2, cart.goal_offset[1], 0.0))


class CLLocalizer:
    """Clustering localizer (paper IV-B); ``estimate(points) -> CartEstimate | None``.

    ``debug``: ``labels`` (N,) DBSCAN labels of ``points`` (the cleaned scan, metres), ``selected``
    (left, right) labels, ``lines`` (3, 2, 2) the left, right and mean regression lines drawn over
    the clusters' x spans, ``slopes``/``intercepts`` (m_L, m_R, m_mean) and (c_L, c_R, c_mean).
    """

    name = "cl"

    def __init__(self, cart: CartSpec | None = None, params: CLParams | None = None):
        self.cart = cart or CartSpec()
        self.params = params or CLParams()

    def reset(self) -> None:
        """CL keeps no state between scans."""

    def estimate(self, points, prior: PosePrior | None = None) -> CartEstimate | None:
        """The cart in ``points`` ((N, 2) metres, frame R), or None; with ``prior``, the passing cluster
        pair with most points (module docstring)."""
        if prior is not None and not isinstance(prior, PosePrior):
            raise ValueError(f"prior must be a PosePrior or None, got {type(prior).__name__}")
        p = self.params
        pts = clean_points(points, p.max_range, p.max_points)
        if len(pts) < 2 * p.min_cluster_size:
            return None
        labels = cluster_points(pts, p.gap_max, p.min_samples, p.cell)
        if prior is None:
            selected = select_clusters(pts, labels, p.min_cluster_size)
            return None if selected is None else self._estimate_pair(pts, labels, selected)
        return self._estimate_with_prior(pts, labels, prior)

    def _estimate_pair(self, pts: np.ndarray, labels: np.ndarray, selected: tuple[int, int]) -> CartEstimate | None:
        """Line modelling and cart estimation (steps 2-3) on the (left, right) clusters ``selected``."""
        clusters = [pts[labels == k] for k in selected]
        fits = [fit_line(c) for c in clusters]
        left, right = fits
        if left is None or right is None:
            return None
        (m_l, c_l), (m_r, c_r) = left, right
        m_mean, c_mean = 0.5 * (m_l + m_r), 0.5 * (c_l + c_r)
        x_far = (float(clusters[0][:, 0].max()), float(clusters[1][:, 0].max()))
        pose = cart_from_lines(m_mean, c_mean, x_far, self.cart)
        spans = [(c[:, 0].min(), c[:, 0].max()) for c in clusters]
        spans.append((min(s[0] for s in spans), max(x_far)))
        lines = np.array([[(x0, m * x0 + c), (x1, m * x1 + c)]
                          for (x0, x1), m, c in zip(spans, (m_l, m_r, m_mean), (c_l, c_r, c_mean), strict=True)])
        debug = {"points": pts, "labels": labels, "selected": selected, "lines": lines,
                 "slopes": (m_l, m_r, m_mean), "intercepts": (c_l, c_r, c_mean)}
        return CartEstimate(pose, None, debug)

    def _estimate_with_prior(self, pts: np.ndarray, labels: np.ndarray, prior: PosePrior) -> CartEstimate | None:
        gate = float(chi2.ppf(self.params.gate_probability, 3))
        candidates: list[tuple[CartEstimate, dict[str, Any]]] = []
        for pair in cluster_pairs(pts, labels, self.params.min_cluster_size):
            est = self._estimate_pair(pts, labels, pair)
            if est is not None:
                size = int(np.count_nonzero(np.isin(labels, pair)))
                candidates.append((est, {"selected": pair, "points": size, "pose": est.pose,
                                         "d2": prior.mahalanobis2(est.pose)}))
        passing = [c for c in candidates if c[1]["d2"] <= gate]
        if not passing:
            return None
        est, _ = max(passing, key=lambda c: (c[1]["points"], -c[1]["d2"]))
        est.debug.update({"prior": prior, "gate": gate, "candidates": [c[1] for c in candidates]})
        return est
