"""GR's mouth beside an occluder (robustness suite, ``occlusion``): a tote's or a person's feet's face
in the legs' band is not a leg (`localizers.gr.refine`, step 3), and GR's covariance stays honest there.

Constructed scans are built in the rail-centre frame C (u along the rails, v to the left) from the
cart's dimensions, so the expected mouth is the cart's own, u = -l/2, with no localizer involved.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

import localizers
from dock_env.clearance import convex_overlap, footprint
from dock_env.geometry import Pose2D, wrap_angle
from dock_env.specs import CartSpec
from experiments.runner.run import run_trials
from experiments.studies.robustness import families as robustness
from localizers.gr.refine import refine
from localizers.robustness import navigation_prior, outcome, pose_error
from localizers.scans import ScanSimulator

CART = CartSpec()
HALF, MOUTH, TIP = CART.rail_gap / 2, CART.mouth_x, CART.rail_gap / 2 + CART.leg_length
CART_POSE = Pose2D(1.5, 0.02, 0.05)  # frame C in R
FAITHFUL = Pose2D(1.53, 0.03, 0.055)  # the paper's estimate the refinement starts from: 3 cm long, 1 cm aside
NOISE = 0.001  # m, on every constructed point


def face(u0: float, v0: float, u1: float, v1: float, step: float) -> np.ndarray:
    """Points every ``step`` on the segment (u0, v0) - (u1, v1), both ends included."""
    n = int(round(math.hypot(u1 - u0, v1 - v0) / step)) + 1
    return np.linspace((u0, v0), (u1, v1), n)


def rail(side: float, start: float, step: float = 0.02) -> np.ndarray:
    """Side ``side``'s inner face from ``start`` to the back end."""
    return face(start, side * HALF, MOUTH + CART.rail_length, side * HALF, step)


def leg(side: float, v_from: float = HALF, v_to: float = TIP, step: float = 0.005) -> np.ndarray:
    """The visible part |v| in [v_from, v_to] of side ``side``'s front face at the mouth."""
    return face(MOUTH, side * v_from, MOUTH, side * v_to, step)


def refined(parts: list[np.ndarray], seed: int = 0):
    """(along error of the pin, refinement info) for the points in ``parts`` (frame C) seen from R."""
    pts = np.concatenate(parts)
    pts = CART_POSE.transform_points(pts + np.random.default_rng(seed).normal(0.0, NOISE, pts.shape))
    pose, _, info = refine(pts, FAITHFUL, CART, localizers.make("gr").refine_config)
    return pose_error(pose, CART_POSE)[0], info


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_feet_face_beside_the_mouth_is_not_the_mouth(side):
    """The lidars 5 cm before the mouth, past a person standing 0.27 - 0.39 m beside the axis on
    side ``side``: their feet's face toward the cart, 0.20 m before the mouth, is right beside the
    lidars (a point every 2 mm), the legs' faces are seen edge-on (a point every 2 cm). The feet
    fill the leg band from 0.27 m to the tip with more points than both legs together, so the
    densest window alone takes them (the mouth 0.20 m short); the rail line v = s w/2 holds nothing
    until the corner 0.20 m on, so they are dropped and the mouth is the legs': u = -l/2."""
    feet = face(MOUTH - 0.20, side * 0.27, MOUTH - 0.20, side * 0.39, 0.002)
    legs = [leg(s, HALF, TIP, 0.02) for s in (1.0, -1.0)]
    along, info = refined([rail(1.0, MOUTH), rail(-1.0, MOUTH), *legs, feet])
    assert info["evidence"] == "legs" and info["legs"] == (1, -1)
    assert abs(along) < 0.002


def test_one_leg_hidden_behind_a_tote_the_other_gives_the_mouth():
    """A tote 0.25 m beside the axis hides the left leg beyond its corner region (|v| > w/2 + 1 cm)
    and shows its face toward the robot, 0.25 m before the mouth, across the leg band: the right
    leg alone gives the mouth, u = -l/2, and the one-sided evidence shows in the covariance's
    along-yaw term (k = mean v of the right leg, about -(w/2 + t/2))."""
    tote = face(MOUTH - 0.25, 0.25, MOUTH - 0.25, 0.45, 0.003)
    along, info = refined([rail(1.0, MOUTH), rail(-1.0, MOUTH), leg(-1.0), leg(1.0, HALF, HALF + 0.01), tote])
    assert info["evidence"] == "legs" and info["legs"] == (-1,)
    assert abs(along) < 0.002


@pytest.mark.parametrize("turn_deg", [0.0, 20.0])
def test_a_totes_far_face_seen_from_past_it_is_not_the_mouth(turn_deg):
    """The lidars at the mouth plane: the legs' front faces are edge-on (no points), and the tote's
    face toward the cart, 0.15 m before the mouth and 0.30 m beside the axis, turned by ``turn_deg``,
    is the only face in the leg band (as in the suite's trials that stopped 114 - 166 mm short).
    Its rail begins 0.15 m on, so it is not a leg: no leg evidence, and the along position comes
    from the rails' far ends, within the docking tolerance (35 mm) rather than 0.15 m short."""
    turn = math.radians(turn_deg)
    tote = face(MOUTH - 0.15, 0.30, MOUTH - 0.15 - 0.3 * math.sin(turn), 0.30 + 0.3 * math.cos(turn), 0.004)
    along, info = refined([rail(1.0, MOUTH), rail(-1.0, MOUTH), tote])
    assert info["evidence"] == "far_ends" and info["legs"] == ()
    assert abs(along) < 0.035


def test_a_leg_whose_corner_is_sparsely_sampled_is_kept():
    """A coarse lidar: the legs' faces from 0.25 m out only (their inner ends between samples) and
    each rail's first sample 5 cm behind the corner, then every 8 cm. The first rail-line point lies
    within the mouth window plus the line's spacing of each face, so both legs give the mouth,
    u = -l/2."""
    parts = [rail(s, MOUTH + 0.05, 0.08) for s in (1.0, -1.0)] + [leg(s, 0.25, TIP, 0.02) for s in (1.0, -1.0)]
    along, info = refined(parts)
    assert info["evidence"] == "legs" and info["legs"] == (1, -1)
    assert abs(along) < 0.002


# ------------------------------------------------------------------ the suite's trials that failed on main
FAILED_ON_MAIN = (5, 9, 15)  # gr/pid: stopped 157, 166 and 114 mm short (a tote's far face read as a leg)


def test_gr_pid_docks_in_the_occlusion_trials_that_failed_on_main(tmp_path):
    specs = [s for s in robustness.suite_trials(["occlusion"], ["gr/pid"], max(FAILED_ON_MAIN) + 1)
             if s.start_index in FAILED_ON_MAIN]
    trials = run_trials(specs, tmp_path, progress=False)
    assert len(trials) == len(FAILED_ON_MAIN)
    assert trials["success"].all(), trials[["trial_id", "final_phase", "x_err_mm", "y_err_mm"]]


# ------------------------------------------------------------------ covariance under occlusion
N = 150  # scans


def occlusion_scans(n: int, distance: tuple[float, float], seed: int = 11):
    """Scans of the first ``n`` scenes of the suite's ``occlusion`` family (a DC bay, the tote or the
    feet beside the mouth on the neighbour's side), one each from a robot ``distance`` before the
    mouth with the paper's offsets (+-50 mm, +-10 deg; redrawn where its body would overlap the
    occluder), with the navigation prior for that distance."""
    rng = np.random.default_rng(seed)
    out = []
    for draw in robustness.family_draws("occlusion", n):
        sim = ScanSimulator(draw.scenario, **draw.overrides["scenario_params"])
        while True:
            d = float(rng.uniform(*distance))
            robot = sim.pose_before_mouth(d, (rng.uniform(-0.05, 0.05), math.radians(rng.uniform(-10.0, 10.0))))
            body = footprint(sim.robot, robot)
            if not any(convex_overlap(part, body) for s in sim.scene.solids for part in s.parts):
                break
        scan = sim.scan(robot, rng)
        out.append((scan, navigation_prior(scan.truth, d, rng)))
    return out


def test_covariance_is_calibrated_beside_an_occluder():
    """The robot 0.4 - 1.6 m before the mouth (the legs in view, one of them partly behind the tote or
    the feet): every estimate is within spec, and the mean NEES over n independent scans lies in the
    chi-square(3 n) / n band (95 %) of a consistent covariance."""
    gr = localizers.make("gr")
    nees = []
    for scan, prior in occlusion_scans(N, (0.4, 1.6)):
        est = gr.estimate(scan.points, prior=prior)
        assert outcome(est, scan.truth, CART) == "within"
        t = scan.truth
        e = np.array([est.pose.x - t.x, est.pose.y - t.y, wrap_angle(est.pose.yaw - t.yaw)])
        nees.append(e @ np.linalg.solve(est.covariance, e))
    mean = float(np.mean(nees))
    assert chi2.ppf(0.025, 3 * N) / N <= mean <= chi2.ppf(0.975, 3 * N) / N, mean
