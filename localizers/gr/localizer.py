"""The GR localizer: PCPP -> HFD -> Geometric Matcher -> Cart Estimation (paper IV-C, Fig. 6a),
with an optional refinement stage (`localizers.gr.refine`) on top, and, given a prior, a choice
among every candidate cart (`localizers.gr.candidates`) instead of the matcher's one pair.

Parameters the paper leaves open are assumptions, marked "(assumed)" in `GRParams`; lengths are
metres or fractions of the rail length l and become pixels only inside the pipeline.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate, PosePrior
from dock_env.specs import CartSpec, LidarSpec
from localizers.common import check_params, clean_points, positive, positive_int
from localizers.gr.beams import beam_model
from localizers.gr.candidates import (
    Candidate,
    Seeds,
    keyed_seeds,
    leg_pair_seeds,
    line_seeds,
    merge,
    min_along_d2,
    ranked,
    template_inliers,
)
from localizers.gr.estimation import pixel_to_metric, ransac_rigid
from localizers.gr.hfd import READINGS, HFDConfig, HFDResult, describe, detect_lines, hfd
from localizers.gr.matcher import match_descriptors, matched_keypoints
from localizers.gr.pcpp import PixelGrid, reference_polylines, render, sample_polylines
from localizers.gr.refine import RefineConfig, refine

_PAD = 4  # pixels of margin around the points in every image
TRANSFORMS = ("rigid", "similarity")  # GRParams.transform: the Cart Estimation readings, the default first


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
    lidar: LidarSpec | None = None  # refinement: the sensor whose beams see the rails' far ends (None: LidarSpec())
    gate_probability: float = 0.999  # with a prior: chi-square(3) probability of the Mahalanobis gate (assumed)
    coarse_band: float = 2.0  # with a prior: the first refinement's band, in multiples of band (assumed)
    leg_min_length: float = 0.4  # with a prior: shortest leg-face segment, fraction of leg_length (assumed)
    leg_gap: float = 0.04  # with a prior: m, largest gap inside a leg-face segment (assumed)
    leg_votes: int = 6  # with a prior: Hough accumulator threshold of the leg-face pass (assumed)
    # readings of the paper's ambiguous steps (`localizers.gr.hfd.READINGS`, `TRANSFORMS`); defaults: ours
    descriptor_points: str = "shorter"  # HFD: whose endpoints d_start, d_end are taken at
    length_filter: str = "detected"  # Geometric Filter: h_min/h_max on the detected or the completed lines
    complete_anchor: str = "end"  # Complete Rails: frames at the lines' far ends, or at their near ends
    primary_frame: str = "along"  # Complete Rails: "farther" along the rails, or by distance from the robot
    secondary_shift: str = "along_line"  # Complete Rails: how the secondary frame is moved to x = 0
    transform: str = "rigid"  # Cart Estimation: RANSAC rigid fit, or similarity (estimateAffinePartial2D)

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
            "gate_probability": ("in (0, 1)", lambda v: positive(v) and v < 1),
            "coarse_band": (">= 1", lambda v: positive(v) and v >= 1),
            "leg_min_length": ("a fraction of leg_length in (0, 1]", lambda v: positive(v) and v <= 1),
            "leg_gap": ("> 0", positive), "leg_votes": ("an int >= 1", positive_int),
            "lidar": ("a LidarSpec or None", lambda v: v is None or isinstance(v, LidarSpec)),
        })
        for name, choices in {**READINGS, "transform": TRANSFORMS}.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"GRParams.{name} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        if self.h_max <= self.h_min:
            raise ValueError(f"GRParams.h_max must be > h_min ({self.h_min}), got {self.h_max!r}")


def hfd_config(cart: CartSpec, p: GRParams) -> HFDConfig:
    """The HFD thresholds of ``p`` for ``cart``, in pixels."""
    px = 1.0 / p.resolution
    return HFDConfig(h_min=p.h_min * cart.rail_length * px, h_max=p.h_max * cart.rail_length * px,
                     gap_max=p.gap_max * cart.rail_length * px, w_min=(cart.rail_gap - p.width_tolerance) * px,
                     w_max=(cart.rail_gap + p.width_tolerance) * px, theta_max=p.theta_max,
                     rail_length=cart.rail_length * px, votes=p.votes, theta_step=p.theta_step,
                     max_lines=p.max_lines, **{name: getattr(p, name) for name in READINGS})


def prior_configs(cart: CartSpec, p: GRParams) -> tuple[HFDConfig, HFDConfig]:
    """The HFD thresholds GR uses with a prior, in pixels: the paper's pass, and the short-segment
    pass that finds the legs' front faces and rail pieces; both keep only same-direction pairs."""
    px = 1.0 / p.resolution
    paper = dataclasses.replace(hfd_config(cart, p), same_direction=True)
    return paper, dataclasses.replace(paper, h_min=p.leg_min_length * cart.leg_length * px, gap_max=p.leg_gap * px,
                                      votes=p.leg_votes)


@dataclass(frozen=True, eq=False)
class View:
    """One scan as GR sees it: img_act's grid, img_act and its Hough lines (pixels, as `detect_lines`)."""

    grid: PixelGrid
    image: np.ndarray
    lines: np.ndarray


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
    """Geometric-registration localizer (paper IV-C);
    ``estimate(points, prior=None) -> CartEstimate | None``.

    Without a prior, ``debug`` holds, in metres and frame R: ``lines`` (K, 2, 2) all Hough lines,
    ``kept`` (K,) whether a line belongs to a pair that passed the geometric filter,
    ``matched_lines`` (left, right) indices, ``keypoints_act``/``keypoints_ref`` the matched key
    points (the latter mapped into R by the estimate), ``inliers`` the RANSAC mask,
    ``faithful_pose`` the paper's estimate and, when refining, ``refine`` (what evidence fixed the
    along-rail position).

    With a prior, when the estimate without it passes the prior's gate it is the estimate, its
    ``debug`` as above plus ``prior``, ``gate`` and ``source`` = ``"matched"``: the cart the prior
    expects, found by the paper's own pair at the cost of GR without a prior. Otherwise
    (`localizers.gr.candidates`): ``lines`` and ``kept`` as above, ``segments`` the
    short-segment pass's lines, ``candidates`` one dict per candidate (``pose``, ``seed`` its
    unrefined pose, ``source``, ``lines``, ``merged``, ``inliers``, ``d2``, ``refined``,
    ``passed``; only those tried before the estimate are refined, the rest keep their seed),
    ``chosen`` the index of the estimate among them, ``source`` its source, ``gate`` the d^2
    threshold, ``prior``, and ``refine`` when refining. When no candidate passes the gate the
    estimate is None; `candidates` returns the unrefined list to look at.
    """

    name = "gr"

    def __init__(self, cart: CartSpec | None = None, params: GRParams | None = None):
        self.cart = cart or CartSpec()
        self.params = params or GRParams()
        self.config = hfd_config(self.cart, self.params)
        self.reference = build_reference(self.cart, self.params, self.config)
        p = self.params
        lidar = p.lidar or LidarSpec()
        self.refine_config = RefineConfig(p.band, p.mouth_window, p.mouth_search, p.min_leg_points,
                                          p.gap_max * self.cart.rail_length, beam_model(lidar),
                                          lidar.mount_sigma_xy, lidar.mount_sigma_yaw, lidar.mixed_pixel_probability)
        self.coarse_refine_config = dataclasses.replace(self.refine_config, band=p.coarse_band * p.band)
        self.score_band = p.coarse_band * p.band if p.refine else p.band  # candidates' inliers at their seeds
        self.prior_config, self.leg_config = prior_configs(self.cart, p)
        self.gate = float(chi2.ppf(p.gate_probability, 3))

    def reset(self) -> None:
        """GR keeps no state between scans."""

    def _view(self, pts: np.ndarray) -> View:
        """img_act's grid, img_act and its Hough lines, found once for the paper's pass and the prior's
        (the same Hough settings; they differ in which pairs they keep)."""
        grid = PixelGrid.around(pts, self.params.resolution, _PAD)
        image = render(pts, grid, self.params.dot_radius)
        return View(grid, image, detect_lines(image, self.config))

    @staticmethod
    def _described(view: View, cfg: HFDConfig) -> HFDResult:
        """The HFD result of ``view``'s Hough lines with thresholds ``cfg``."""
        return describe(view.lines, view.grid.to_pixels(np.zeros(2)), cfg)

    def _fit_pair(self, key_act: np.ndarray, grid: PixelGrid) -> tuple[Pose2D, np.ndarray, np.ndarray] | None:
        """(faithful pose, reference key points, inlier mask) of the RANSAC fit of the reference's key
        points to ``key_act`` (one pair's four completed key points), or None if too few agree."""
        p = self.params
        key_ref = self.reference.features.keys.reshape(-1, 2)
        fit = ransac_rigid(key_ref, key_act, p.ransac_threshold / p.resolution, p.max_hypotheses, p.seed,
                           scale=p.transform == "similarity")
        if fit is None or fit[1].sum() < p.min_inliers:
            return None
        pose = Pose2D.from_matrix(pixel_to_metric(fit[0], self.reference.grid, grid))
        return pose, key_ref, fit[1]

    def estimate(self, points, prior: PosePrior | None = None) -> CartEstimate | None:
        """The cart in ``points`` ((N, 2) metres, frame R), or None. Without ``prior``: the paper's GR
        (its one best-matching rail pair), refined. With it: that estimate if the prior's gate admits
        it, else the best-supported candidate the gate admits (`localizers.gr.candidates`), with
        ``debug["candidates"]``."""
        if prior is not None and not isinstance(prior, PosePrior):
            raise ValueError(f"prior must be a PosePrior or None, got {type(prior).__name__}")
        p = self.params
        pts = clean_points(points, p.max_range, p.max_points)
        if len(pts) < 4:
            return None
        view = self._view(pts)
        matched = self._matched(pts, view)
        if prior is None:
            return matched
        if matched is not None and prior.mahalanobis2(matched.pose) <= self.gate:
            matched.debug.update({"prior": prior, "gate": self.gate, "source": "matched"})
            return matched
        return self._estimate_with_prior(pts, prior, view)

    def _matched(self, pts: np.ndarray, view: View) -> CartEstimate | None:
        """The paper's GR on cleaned points: its best-matching rail pair, fitted and (refining) refined."""
        p = self.params
        grid, act = view.grid, self._described(view, self.config)
        ref = self.reference.features
        best, _ = match_descriptors(act.descriptors[act.kept], ref.descriptors[ref.kept])
        if len(best) == 0:
            return None
        key_act, key_ref = matched_keypoints(act.keys, ref.keys, best)
        fit = self._fit_pair(key_act, grid)
        if fit is None:
            return None
        pose, key_ref, inliers = fit
        debug = {"variant": self._variant, **self._line_debug(act, grid),
                 "matched_lines": act.sides[best[0]], "keypoints_act": grid.to_metres(key_act),
                 "keypoints_ref": pose.transform_points(self.reference.grid.to_metres(key_ref)),
                 "inliers": inliers, "faithful_pose": pose}
        covariance = None
        if p.refine:
            refined = refine(pts, pose, self.cart, self.refine_config)
            if refined is not None:
                pose, covariance, debug["refine"] = refined
        return CartEstimate(pose, covariance, debug)

    @property
    def _variant(self) -> str:
        return "refined" if self.params.refine else "faithful"

    @staticmethod
    def _line_debug(act: HFDResult, grid: PixelGrid) -> dict:
        """``lines`` (K, 2, 2) every Hough line in metres and ``kept`` (K,) whether it is in a kept pair."""
        lines = grid.to_metres(act.lines.reshape(-1, 2)).reshape(-1, 2, 2)
        kept = np.zeros(len(lines), dtype=bool)
        kept[act.pairs[act.kept].ravel()] = True
        return {"lines": lines, "kept": kept}

    def candidates(self, points, prior: PosePrior) -> list[Candidate]:
        """Every candidate cart in ``points`` that passes the pre-gate of ``prior``, unrefined and scored
        (`localizers.gr.candidates`, steps 1-3): what `estimate` refines, best first, until one passes."""
        if not isinstance(prior, PosePrior):
            raise ValueError(f"prior must be a PosePrior, got {type(prior).__name__}")
        p = self.params
        pts = clean_points(points, p.max_range, p.max_points)
        return self._candidates(pts, prior, self._view(pts))[0] if len(pts) >= 4 else []

    def _seeds(self, prior: PosePrior, view: View) -> tuple[Seeds, dict]:
        """The scan's unrefined candidates (pairs; with refinement also short pairs, legs and lines) and its line
        debug."""
        grid, act = view.grid, self._described(view, self.prior_config)
        debug = self._line_debug(act, grid)
        if not self.params.refine:
            return self._fitted_pair_seeds(act, grid), debug
        short = hfd(view.image, grid.to_pixels(np.zeros(2)), self.leg_config)
        segments = grid.to_metres(short.lines.reshape(-1, 2)).reshape(-1, 2, 2)
        seeds = (keyed_seeds("pair", self._metric_keys(act, grid), act.sides, self.cart)
                 + keyed_seeds("short_pair", self._metric_keys(short, grid), short.sides, self.cart)
                 + leg_pair_seeds(segments, self.cart, self.params.band)
                 + line_seeds(debug["lines"], prior, self.cart))
        debug["segments"] = segments
        return seeds, debug

    @staticmethod
    def _metric_keys(result: HFDResult, grid: PixelGrid) -> np.ndarray:
        """(P, 4, 2) completed key points of ``result``'s kept pairs, in metres."""
        return grid.to_metres(result.keys.reshape(-1, 2)).reshape(-1, 4, 2)

    def _fitted_pair_seeds(self, act: HFDResult, grid: PixelGrid) -> Seeds:
        """One seed per rail pair of ``act`` that the RANSAC fit accepts."""
        fits = [self._fit_pair(keys, grid) for keys in act.keys]
        fitted = [(k, fit) for k, fit in enumerate(fits) if fit is not None]
        return Seeds.of("pair", [fit[0].as_array() for _, fit in fitted], act.sides[[k for k, _ in fitted]])

    def _candidates(self, pts: np.ndarray, prior: PosePrior, view: View) -> tuple[list[Candidate], dict]:
        """The merged seeds that pass the pre-gate, unrefined, with their inliers and along-free d^2, and
        the line debug."""
        seeds, debug = self._seeds(prior, view)
        d2 = min_along_d2(seeds.poses, prior)
        passed = np.flatnonzero(d2 <= self.gate)
        heads, merged = np.unique(merge(seeds.poses[passed], self.params.band), return_counts=True)
        firsts = [int(k) for k in passed[heads]]
        poses = [seeds.pose(k) for k in firsts]
        inliers = template_inliers(pts, poses, self.cart, self.score_band)
        return [Candidate(pose, pose, seeds.sources[k], seeds.lines[k], int(m), inliers=int(n), d2=float(d2[k]))
                for k, m, pose, n in zip(firsts, merged, poses, inliers, strict=True)], debug

    def _final(self, pts: np.ndarray, candidate: Candidate, prior: PosePrior) -> Candidate | None:
        """``candidate`` as an estimate would be: refined twice (coarse band, then the normal band from
        that result) when the variant refines, with the d^2 of its pose; None if its rails have no points."""
        if not self.params.refine:
            return dataclasses.replace(candidate, d2=prior.mahalanobis2(candidate.pose))
        first = refine(pts, candidate.seed, self.cart, self.coarse_refine_config)
        second = None if first is None else refine(pts, first[0], self.cart, self.refine_config)
        if second is None:
            return None
        pose, covariance, info = second
        return dataclasses.replace(candidate, pose=pose, covariance=covariance, info=info,
                                   d2=prior.mahalanobis2(pose), refined=True)

    def _estimate_with_prior(self, pts: np.ndarray, prior: PosePrior, view: View) -> CartEstimate | None:
        candidates, debug = self._candidates(pts, prior, view)
        tried: dict[int, Candidate | None] = {}
        chosen = None
        for k in ranked(candidates):
            final = tried[k] = self._final(pts, candidates[k], prior)
            if final is not None and final.d2 <= self.gate:
                chosen = final
                break
        if chosen is None:
            return None
        shown = [c for c in (tried.get(k, c) for k, c in enumerate(candidates)) if c is not None]
        debug.update({"variant": self._variant, "prior": prior, "gate": self.gate,
                      "candidates": [c.summary(self.gate) for c in shown], "chosen": shown.index(chosen),
                      "source": chosen.source})
        if chosen.info:
            debug["refine"] = chosen.info
        return CartEstimate(chosen.pose, chosen.covariance, debug)
