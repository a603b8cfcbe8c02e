"""GR (and CL) with a navigation prior on hard scenes (`localizers.robustness`), and the paper's
behaviour without one kept bit for bit. Every expectation comes from the simulator's truth (the
true cart pose, the neighbour's pose), never from the localizers themselves.

Rates are over fixed seeds, so each test is deterministic; the thresholds leave room for a few
scans to flip on another machine's floating point.
"""

from __future__ import annotations

import collections
import functools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

import localizers
from dock_env.geometry import Pose2D, wrap_angle
from dock_env.localization import CartEstimate, PosePrior
from dock_env.specs import CartSpec
from localizers.gr.pcpp import reference_polylines, sample_polylines
from localizers.robustness import case_scans, navigation_prior, outcome, template_icp
from localizers.scans import ScanSimulator

N = 150  # scans per case
CART = CartSpec()

GOLDEN = Path(__file__).parent / "data" / "no_prior_golden.npz"


def golden_scans():
    """tests/data/no_prior_golden.npz: 30 scans (the paper's four bays at 1.36 m and 0.45 m, DC from
    2.0 m; points rounded to float32) and main's estimates of them (``commit`` in the file)."""
    golden = np.load(GOLDEN)
    return golden, [golden[f"scan{k}"] for k in range(len(golden["gr_pose"]))]


#: How far a pose may move with the BLAS kernel numpy picks for the machine (AVX2 or AVX-512
#: OpenBLAS kernels round CL's line-fit dot products differently in the last bit: 4e-16 seen).
BLAS_ATOL = 1e-12


@pytest.mark.parametrize("variant", ["gr_faithful", "cl"])
def test_the_papers_localizers_without_a_prior_are_bit_identical_to_main(variant):
    """Bit for bit for GR as the paper writes it; CL, whose line fit goes through BLAS, to BLAS_ATOL."""
    golden, scans = golden_scans()
    loc = localizers.make("cl") if variant == "cl" else localizers.make("gr", refine=False)
    for k, points in enumerate(scans):
        est, pose = loc.estimate(points), golden[f"{variant}_pose"][k]
        assert (est is None) == bool(np.isnan(pose[0])), k
        if est is not None:
            if variant == "cl":
                np.testing.assert_allclose(est.pose.as_array(), pose, rtol=0, atol=BLAS_ATOL, err_msg=str(k))
            else:
                assert est.pose.as_array().tobytes() == pose.tobytes(), k
            assert est.covariance is None


def test_refined_gr_without_a_prior_starts_from_the_papers_estimate_bit_for_bit():
    """The refinement reads the mouth again after refitting the rails and takes the far ends'
    spacing from a median of gaps (both more accurate, see `localizers.gr.refine`), so its pose
    moves by millimetres from main's; the paper's estimate it starts from does not move at all."""
    golden, scans = golden_scans()
    loc = localizers.make("gr")
    for k, points in enumerate(scans):
        est, main_refined = loc.estimate(points), golden["gr_pose"][k]
        assert (est is None) == bool(np.isnan(main_refined[0])), k
        if est is not None:
            assert est.debug["faithful_pose"].as_array().tobytes() == golden["gr_faithful_pose"][k].tobytes(), k
            moved = est.pose.as_array() - main_refined
            assert np.hypot(*moved[:2]) < 0.006 and abs(moved[2]) < 1e-3, k


# ------------------------------------------------------------------ outcomes over the cases
@functools.cache
def scans(case: str, prior_scale: float = 1.0, n: int = N):
    return case_scans(case, n, seed=2024, prior_scale=prior_scale)


@functools.cache
def estimates(case: str, prior_scale: float = 1.0, with_prior: bool = True, variant: str = "gr", n: int = N):
    loc = localizers.make("gr", refine=False) if variant == "gr_faithful" else localizers.make(variant)
    return [loc.estimate(s.scan.points, prior=s.prior if with_prior else None) for s in scans(case, prior_scale, n)]


def rates(case: str, **kw) -> collections.Counter:
    n = kw.get("n", N)
    found = zip(scans(case, kw.get("prior_scale", 1.0), n), estimates(case, **kw), strict=True)
    return collections.Counter({k: v / n for k, v in collections.Counter(
        outcome(est, s.scan.truth, CART) for s, est in found).items()})


def neighbour_pin(truth: Pose2D) -> np.ndarray:
    """The DC neighbour's pin in frame R: the second cart sits 2 half-widths + 0.10 m to the right."""
    return truth.transform_points(np.array([[0.0, -(2 * CART.half_width + 0.10)]]))[0]


@pytest.mark.parametrize("prior_scale", [1.0, 2.0])
@pytest.mark.parametrize("variant", ["gr", "gr_faithful"])
def test_decoy_at_range_with_the_prior_never_takes_the_neighbour(variant, prior_scale):
    """DC from 2.0 m, +-100 mm, +-15 deg: the neighbour is often seen better than the target."""
    found = list(zip(scans("decoy_at_range", prior_scale, 60), estimates("decoy_at_range", prior_scale, True,
                                                                      variant, 60), strict=True))
    for s, est in found:
        if est is not None:
            assert np.hypot(*(est.pose.as_array()[:2] - neighbour_pin(s.scan.truth))) > 0.3
    r = rates("decoy_at_range", prior_scale=prior_scale, variant=variant, n=60)
    assert r["wrong_target"] == 0
    if variant == "gr":
        assert r["within"] >= 0.95


def test_decoy_at_range_without_a_prior_finds_little_and_sometimes_the_neighbour():
    """The paper's GR alone, from 2.0 m: the target's far rail is too sparse for a Hough pair in
    most scans (no estimate), and where the neighbour's rails make the better pair it is taken."""
    r = rates("decoy_at_range", with_prior=False, n=60)
    assert r["none"] >= 0.5 and r["wrong_target"] > 0


@pytest.mark.parametrize("prior_scale", [1.0, 2.0])
def test_legs_between_the_robot_and_a_rail(prior_scale):
    r = rates("legs", prior_scale=prior_scale)
    assert r["within"] >= 0.97 and r["wrong_target"] == 0


def test_a_tote_in_front_of_the_mouth():
    r = rates("tote")
    assert r["within"] >= 0.95 and r["wrong_target"] == 0


def test_l_pallets_in_a_three_wall_bay():
    """Pallet bars a rail gap from the walls and from each other form rail pairs; without the prior
    GR takes some of them."""
    assert rates("pallet_bay", with_prior=False)["wrong_target"] > 0.1
    r = rates("pallet_bay")
    assert r["within"] >= 0.97 and r["wrong_target"] == 0


@pytest.mark.parametrize("case", ["near_ends_out", "far_ends_out"])
def test_near_or_far_ends_out_of_view(case):
    r = rates(case)
    assert r["within"] >= 0.97 and r["wrong_target"] == 0


def nees(case: str) -> np.ndarray:
    out = []
    for s, est in zip(scans(case), estimates(case), strict=True):
        if est is not None and outcome(est, s.scan.truth, CART) != "wrong_target":
            t = s.scan.truth
            e = np.array([est.pose.x - t.x, est.pose.y - t.y, wrap_angle(est.pose.yaw - t.yaw)])
            out.append(e @ np.linalg.solve(est.covariance, e))
    return np.array(out)


@pytest.mark.parametrize("case", ["legs", "tote"])
def test_covariance_is_calibrated_under_occlusion(case):
    """Mean NEES over n independent noisy scans: n * mean ~ chi-square(3 n) for a consistent
    covariance, so the mean lies in [chi2(3n).ppf(0.025), .ppf(0.975)] / n in 95 % of runs."""
    values = nees(case)
    n = len(values)
    assert n >= 0.95 * N
    assert chi2.ppf(0.025, 3 * n) / n <= values.mean() <= chi2.ppf(0.975, 3 * n) / n


@pytest.mark.parametrize("case", ["decoy_at_range", "legs", "tote", "pallet_bay", "near_ends_out", "far_ends_out"])
def test_gr_with_the_prior_beats_a_template_icp_with_the_same_prior(case):
    n = 40
    icp = collections.Counter()
    for s in scans(case, 1.0, n):
        pose = template_icp(s.scan.points, s.prior, CART)
        icp[outcome(None if pose is None else CartEstimate(pose), s.scan.truth, CART)] += 1 / n
    gr = rates(case, n=n)
    assert gr["within"] >= icp["within"] and gr["wrong_target"] <= icp["wrong_target"]


# ------------------------------------------------------------------ the candidates and the gate
def test_with_a_prior_the_papers_pair_is_kept_where_the_gate_admits_it():
    """A single cart in front of the robot: the paper's pair is the cart, the prior admits it, and GR
    with the prior returns it as found without the prior; its error is within the docking tolerance."""
    sim, rng = ScanSimulator("SC"), np.random.default_rng(5)
    gr = localizers.make("gr")
    for _ in range(10):
        s = sim.scan(sim.pose_before_mouth(1.36, (rng.uniform(-0.05, 0.05), math.radians(rng.uniform(-10, 10)))), rng)
        est = gr.estimate(s.points, prior=navigation_prior(s.truth, 1.36, rng))
        assert est.debug["source"] == "matched" and est.pose == gr.estimate(s.points).pose
        assert outcome(est, s.truth, CART) == "within"


def test_debug_lists_every_candidate_and_the_chosen_one_wins():
    s = scans("decoy_at_range", 1.0, 60)[0]
    est = estimates("decoy_at_range", 1.0, True, "gr", 60)[0]
    assert est.debug["source"] != "matched"  # the paper's pair is missing or off the prior: the candidates decide
    cands = est.debug["candidates"]
    chosen = cands[est.debug["chosen"]]
    assert set(chosen) >= {"pose", "seed", "source", "lines", "merged", "inliers", "d2", "passed"}
    assert chosen["passed"] and chosen["pose"] == est.pose
    assert chosen["d2"] == pytest.approx(s.prior.mahalanobis2(est.pose))
    assert est.debug["gate"] == pytest.approx(chi2.ppf(0.999, 3))
    assert all(c["inliers"] <= chosen["inliers"] for c in cands if c["passed"])


def test_a_prior_that_rules_out_every_cart_gives_no_estimate():
    s = scans("legs")[0]
    wrong = PosePrior(Pose2D(s.scan.truth.x, s.scan.truth.y + 1.0, s.scan.truth.yaw), np.diag([1e-4, 1e-4, 1e-3]))
    gr = localizers.make("gr")
    assert gr.estimate(s.scan.points, prior=wrong) is None
    candidates = gr.candidates(s.scan.points, s.prior)
    assert candidates and not any(c.d2 <= gr.gate for c in gr.candidates(s.scan.points, wrong))


@pytest.mark.parametrize("name", ["gr", "cl"])
def test_a_prior_of_the_wrong_type_is_refused(name):
    s = scans("legs")[0]
    with pytest.raises(ValueError, match="prior"):
        localizers.make(name).estimate(s.scan.points, prior=s.prior.pose)
    with pytest.raises(ValueError, match="gate_probability"):
        localizers.make(name, gate_probability=1.0)


def test_cl_with_the_prior_keeps_to_the_target_cart():
    """DC with the neighbour 0.5 m away (no cluster merging across carts): CL's two largest clusters
    are often one rail of each cart; with the prior it takes a pair that lies where the target is."""
    sim, rng = ScanSimulator("DC", gap=0.5), np.random.default_rng(3)
    cl, alone, guided = localizers.make("cl"), collections.Counter(), collections.Counter()
    for _ in range(40):
        s = sim.scan(sim.pose_before_mouth(1.36, (rng.uniform(-0.05, 0.05), math.radians(rng.uniform(-10, 10)))), rng)
        prior = navigation_prior(s.truth, 1.36, rng)
        alone[outcome(cl.estimate(s.points), s.truth, CART)] += 1
        guided[outcome(cl.estimate(s.points, prior=prior), s.truth, CART)] += 1
    assert alone["wrong_target"] >= 20 and guided["wrong_target"] == 0


# ------------------------------------------------------------------ the covariance follows the evidence
CART_POSE = Pose2D(1.8, 0.02, 0.05)


def noisy_cart(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A cart at CART_POSE in R: its inner faces (2 cm spacing) and its legs' front faces (5 mm),
    with 2 mm noise; also, per point, its part (0, 1 the left and right faces, 2, 3 the left and
    right legs) and, on a face, how far from the mouth it lies (0 to 1)."""
    polylines = reference_polylines(CART)  # per side: leg tip -> corner -> back end, frame C
    pts, part, along = [], [], []
    for k in range(2):
        face = sample_polylines(polylines[k:k + 1, 1:], 0.02)
        leg = sample_polylines(polylines[k:k + 1, :2], 0.005)
        pts += [face, leg]
        part += [np.full(len(face), k), np.full(len(leg), 2 + k)]
        along += [(face[:, 0] - face[:, 0].min()) / np.ptp(face[:, 0]), np.zeros(len(leg))]
    pts = np.concatenate(pts)
    return (CART_POSE.transform_points(pts + rng.normal(0.0, 0.002, pts.shape)), np.concatenate(part),
            np.concatenate(along))


def rail_axes_covariance(est: CartEstimate) -> np.ndarray:
    c, s = math.cos(CART_POSE.yaw), math.sin(CART_POSE.yaw)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot @ est.covariance @ rot.T


def test_covariance_grows_with_fewer_points_a_shorter_extent_and_one_sided_evidence():
    """The same scan, with the far half of both faces or with the right leg taken out."""
    gr = localizers.make("gr")
    pts, part, along = noisy_cart(np.random.default_rng(8))
    full = rail_axes_covariance(gr.estimate(pts))
    short = rail_axes_covariance(gr.estimate(pts[(part >= 2) | (along <= 0.5)]))
    one_leg = rail_axes_covariance(gr.estimate(pts[part != 3]))
    # half the extent with the same spacing: half the points over half the length, var(yaw) ~ 1 / (n L^2)
    assert short[2, 2] > 4 * full[2, 2] and short[1, 1] > full[1, 1]
    # one leg: the mouth from half the points, and a yaw error now moves it (k = w/2 + t/2)
    assert one_leg[0, 0] > 1.5 * full[0, 0]
    assert abs(one_leg[0, 2]) > 10 * abs(full[0, 2])
