"""The GR localizer: PCPP -> HFD -> Geometric Matcher -> Cart Estimation (paper IV-C, Fig. 6a),
with an optional refinement stage (`localizers.gr.refine`) on top.

Parameters the paper leaves open are assumptions, marked "(assumed)" in `GRParams`; lengths are
metres or fractions of the rail length l and become pixels only inside the pipeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate
from dock_env.specs import CartSpec
from localizers.common import check_params, clean_points, positive, positive_int
from localizers.gr.estimation import pixel_to_metric, ransac_rigid
from localizers.gr.hfd import HFDConfig, HFDResult, hfd
from localizers.gr.matcher import match_descriptors, matched_keypoints
from localizers.gr.pcpp import PixelGrid, reference_polylines, render, sample_polylines
from localizers.gr.refine import RefineConfig, refine

_PAD = 4  # pixels of margin around the points in every image


@dataclass(frozen=True)
class GRParams:
    """GR settings. Paper values: h_min = 0.4 l, gap_max = 0.3 l; everything else is assumed."""

    resolution: float = 0.01  # m per pixel of img_ref and img_act (assumed; 0.005 loses ~2 % of sparse rails)
    dot_radius: int = 0  # pixels of dilation around each scan point (assumed; 0 = one pixel per point)
    h_min: float = 0.4  # minimum Hough line length, fraction of l (paper)
    gap_max: float = 0.3  # maximum gap inside a Hough line, fraction of l (paper)
    h_max: float = 1.2  # maximum detected rail length, fraction of l (assumed)
    width_tolerance: float = 0.04  # m: w_min, w_max = rail_gap -+ this (assumed)
    theta_max: float = math.radians(5.0)  # largest angle between the two rails of a pair (assumed)
    votes: int = 10  # Hough accumulator threshold (assumed)
    theta_step: float = math.radians(0.5)  # Hough angular resolution (assumed)
    max_lines: int = 40  # longest Hough lines kept; bounds the pair count on cluttered input (assumed)
    ransac_threshold: float = 0.03  # m, inlier distance of a key point (assumed)
    max_hypotheses: int = 500  # RANSAC two-point hypotheses (all of them when fewer exist)
    min_inliers: int = 3  # key points that must agree with the fitted transform (of 4 per matched pair)
    max_range: float = 6.0  # m, points farther from the robot are ignored (assumed)
    max_points: int = 5000  # larger scans are thinned by a regular stride
    refine: bool = True  # run the refinement stage (beyond the paper)
    band: float = 0.02  # refinement: m, a rail point lies this close to its inner-face line
    mouth_window: float = 0.03  # refinement: m, half-width of the window holding the legs' front faces
    mouth_search: float = 0.3  # refinement: m, how far past the faithful rail ends to look for rails and legs
    min_leg_points: int = 3  # refinement: leg front-face points needed to use a leg
    seed: int = 0  # RANSAC sampling seed, used only when hypotheses are drawn

    def __post_init__(self) -> None:
        frac = ("a fraction of rail_length in (0, 2]", lambda v: positive(v) and v <= 2)
        check_params(self, {
            "resolution": ("in (0, 0.1] m", lambda v: positive(v) and v <= 0.1),
            "dot_radius": ("an int >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
            "h_min": frac, "gap_max": frac, "h_max": frac,
            "width_tolerance": ("> 0", positive),
            "theta_max": ("in (0, pi/2]", lambda v: positive(v) and v <= math.pi / 2),
            "votes": ("an int >= 1", positive_int),
            "theta_step": ("in (0, 0.1] rad", lambda v: positive(v) and v <= 0.1),
            "max_lines": ("an int >= 2", lambda v: positive_int(v) and v >= 2),
            "ransac_threshold": ("> 0", positive), "max_hypotheses": ("an int >= 1", positive_int),
            "min_inliers": ("an int in [2, 4]", lambda v: positive_int(v) and 2 <= v <= 4),
            "max_range": ("> 0", positive), "max_points": ("an int >= 2", lambda v: positive_int(v) and v >= 2),
            "refine": ("a bool", lambda v: isinstance(v, bool)),
            "band": ("> 0", positive), "mouth_window": ("> 0", positive), "mouth_search": ("> 0", positive),
            "min_leg_points": ("an int >= 1", positive_int), "seed": ("an int", lambda v: isinstance(v, int)),
        })
        if self.h_max <= self.h_min:
            raise ValueError(f"GRParams.h_max must be > h_min ({self.h_min}), got {self.h_max!r}")


def hfd_config(cart: CartSpec, p: GRParams) -> HFDConfig:
    """The HFD thresholds of ``p`` for ``cart``, in pixels."""
    px = 1.0 / p.resolution
    return HFDConfig(h_min=p.h_min * cart.rail_length * px, h_max=p.h_max * cart.rail_length * px,
                     gap_max=p.gap_max * cart.rail_length * px, w_min=(cart.rail_gap - p.width_tolerance) * px,
                     w_max=(cart.rail_gap + p.width_tolerance) * px, theta_max=p.theta_max,
                     rail_length=cart.rail_length * px, votes=p.votes, theta_step=p.theta_step,
                     max_lines=p.max_lines)


@dataclass(frozen=True, eq=False)
class Reference:
    """img_ref's grid and its HFD result (des_ref, key_ref), built once per cart."""

    grid: PixelGrid
    features: HFDResult


def build_reference(cart: CartSpec, p: GRParams, cfg: HFDConfig) -> Reference:
    """Render the reference pattern (one pixel wide: it is exact) and describe it with the HFD."""
    points = sample_polylines(reference_polylines(cart), p.resolution / 2)
    grid = PixelGrid.around(points, p.resolution, _PAD)
    viewpoint = grid.to_pixels(np.array([cart.mouth_x - cart.rail_length, -cart.goal_offset[1]]))
    features = hfd(render(points, grid, 0), viewpoint, cfg)
    if len(features.keys) != 1:
        raise ValueError(f"GRParams: the HFD finds {len(features.keys)} rail pairs in the reference pattern "
                         "instead of 1; check h_min, h_max, width_tolerance and resolution against the cart")
    return Reference(grid, features)


class GRLocalizer:
    """Geometric-registration localizer (paper IV-C); ``estimate(points) -> CartEstimate | None``.

    ``debug`` holds, in metres and frame R: ``lines`` (K, 2, 2) all Hough lines, ``kept`` (K,)
    whether a line belongs to a pair that passed the geometric filter, ``matched_lines`` (left,
    right) indices, ``keypoints_act``/``keypoints_ref`` the matched key points (the latter mapped
    into R by the estimate), ``inliers`` the RANSAC mask, ``faithful_pose`` the paper's estimate
    and, when refining, ``refine`` (what evidence fixed the along-rail position).
    """

    name = "gr"

    def __init__(self, cart: CartSpec | None = None, params: GRParams | None = None):
        self.cart = cart or CartSpec()
        self.params = params or GRParams()
        self.config = hfd_config(self.cart, self.params)
        self.reference = build_reference(self.cart, self.params, self.config)
        p = self.params
        self.refine_config = RefineConfig(p.band, p.mouth_window, p.mouth_search, p.min_leg_points,
                                          p.gap_max * self.cart.rail_length)

    def reset(self) -> None:
        """GR keeps no state between scans."""

    def estimate(self, points) -> CartEstimate | None:
        p = self.params
        pts = clean_points(points, p.max_range, p.max_points)
        if len(pts) < 4:
            return None
        grid = PixelGrid.around(pts, p.resolution, _PAD)
        act = hfd(render(pts, grid, p.dot_radius), grid.to_pixels(np.zeros(2)), self.config)
        ref = self.reference.features
        best, _ = match_descriptors(act.descriptors[act.kept], ref.descriptors[ref.kept])
        if len(best) == 0:
            return None
        key_act, key_ref = matched_keypoints(act.keys, ref.keys, best)
        fit = ransac_rigid(key_ref, key_act, p.ransac_threshold / p.resolution, p.max_hypotheses,
                           np.random.default_rng(p.seed))
        if fit is None or fit[1].sum() < p.min_inliers:
            return None
        transform_px, inliers = fit
        pose = Pose2D.from_matrix(pixel_to_metric(transform_px, self.reference.grid, grid))
        lines = grid.to_metres(act.lines.reshape(-1, 2)).reshape(-1, 2, 2)
        kept = np.zeros(len(lines), dtype=bool)
        kept[act.pairs[act.kept].ravel()] = True
        debug = {"variant": "refined" if p.refine else "faithful", "lines": lines, "kept": kept,
                 "matched_lines": act.sides[best[0]], "keypoints_act": grid.to_metres(key_act),
                 "keypoints_ref": pose.transform_points(self.reference.grid.to_metres(key_ref)),
                 "inliers": inliers, "faithful_pose": pose}
        covariance = None
        if p.refine:
            refined = refine(pts, pose, self.cart, self.refine_config)
            if refined is not None:
                pose, covariance, debug["refine"] = refined
        return CartEstimate(pose, covariance, debug)
