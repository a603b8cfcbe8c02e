"""GR and CL on the simulator's scans: the paper's nine start poses in SC, SW, DC and TW, and
docking approaches in the loop. Expectations come from the simulator's truth (the true cart
pose and which solid every point belongs to), never from the localizers themselves."""

import collections
import functools
import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401  (registers CartDock-v0)
import localizers
from dock_env.geometry import inverse, wrap_angle
from dock_env.scenarios import PAPER_SCENARIOS, PAPER_START_OFFSETS
from dock_env.specs import CartSpec
from localizers.scans import ScanSimulator

DISTANCES = (1.36, 0.9, 0.45)  # robot centre before the mouth: the start and two points of the approach
SEEDS = range(3)
VARIANTS = {"gr": {}, "gr_faithful": {"refine": False}, "cl": {}}


@functools.cache
def scans(scenario):
    sim = ScanSimulator(scenario)
    return [sim.scan(sim.pose_before_mouth(d, off), np.random.default_rng([seed, k]))
            for seed in SEEDS for k, (d, off) in enumerate((d, off) for d in DISTANCES for off in PAPER_START_OFFSETS)]


@functools.cache
def results(scenario, variant):
    name = "cl" if variant == "cl" else "gr"
    loc = localizers.make(name, **VARIANTS[variant])
    return [(s, loc.estimate(s.points)) for s in scans(scenario)]


def errors(scan, est):
    """(position error m, along, lateral, yaw error rad), along/lateral in the true cart's axes."""
    t, p = scan.truth, est.pose
    dx, dy = p.x - t.x, p.y - t.y
    c, s = math.cos(t.yaw), math.sin(t.yaw)
    return math.hypot(dx, dy), c * dx + s * dy, -s * dx + c * dy, wrap_angle(p.yaw - t.yaw)


def matched_target_rails(scan, est) -> bool:
    """Whether GR's two matched Hough lines lie on the target's inner rail faces, left and right:
    in the true frame C, each line's midpoint within 2 cm of y = +-rail_gap/2 and its direction
    within 2 degrees of the rails (not a wall, not the second cart, not a gap between carts)."""
    cart, sides = CartSpec(), []
    for line in est.debug["lines"][est.debug["matched_lines"]]:
        a, b = inverse(scan.truth).transform_points(line)
        mid, d = (a + b) / 2, b - a
        on_face = abs(abs(mid[1]) - cart.rail_gap / 2) < 0.02 and abs(mid[0]) < cart.rail_length / 2
        parallel = abs(d[1]) < math.sin(math.radians(2.0)) * np.linalg.norm(d)
        sides.append(np.sign(mid[1]) if on_face and parallel else 0)
    return sides == [1, -1]


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_gr_finds_the_target_cart_with_millimetre_accuracy(scenario):
    res = results(scenario, "gr")
    assert all(est is not None for _, est in res)
    assert all(matched_target_rails(scan, est) for scan, est in res)
    err = np.array([errors(s, e) for s, e in res])
    assert np.median(err[:, 0]) <= 0.010
    assert np.median(np.abs(err[:, 3])) <= math.radians(1.0)
    assert np.max(err[:, 0]) <= 0.035 and np.max(np.abs(err[:, 3])) <= math.radians(4.0)  # the docking tolerance


@pytest.mark.parametrize("scenario", PAPER_SCENARIOS)
def test_faithful_gr_recognises_the_target_and_its_error_is_along_the_rails(scenario):
    res = results(scenario, "gr_faithful")
    assert all(est is not None and matched_target_rails(s, est) for s, est in res)
    err = np.array([errors(s, e) for s, e in res])
    assert np.median(np.abs(err[:, 2])) <= 0.005  # lateral: within a pixel
    assert np.median(np.abs(err[:, 3])) <= math.radians(1.0)
    refined = np.array([errors(s, e) for s, e in results(scenario, "gr")])
    # the far endpoints are the faithful variant's weak point; the refinement removes most of it
    assert np.median(np.abs(err[:, 1])) > 2 * np.median(np.abs(refined[:, 1]))


def test_gr_covariance_is_consistent_with_its_errors():
    """Normalised estimation error squared over (x, y, yaw): a consistent covariance keeps most
    samples below the chi-square(3) 99 % bound of 11.3."""
    nees = []
    for scenario in PAPER_SCENARIOS:
        for scan, est in results(scenario, "gr"):
            e = np.array([est.pose.x - scan.truth.x, est.pose.y - scan.truth.y,
                          wrap_angle(est.pose.yaw - scan.truth.yaw)])
            nees.append(e @ np.linalg.solve(est.covariance, e))
    assert np.mean(np.array(nees) <= 11.3) >= 0.8


def test_cl_works_in_the_single_cart_scene():
    res = results("SC", "cl")
    assert all(est is not None for _, est in res)
    err = np.array([errors(s, e) for s, e in res])
    assert np.median(err[:, 0]) <= 0.06 and np.median(np.abs(err[:, 3])) <= math.radians(1.0)


def selected_owners(scan, est):
    labels = est.debug["labels"]
    return [collections.Counter(f"{k}/{o}" for k, o in zip(scan.kinds[labels == c], scan.owners[labels == c],
                                                            strict=True)) for c in est.debug["selected"]]


@pytest.mark.parametrize("scenario", ["SW", "DC"])
def test_cl_merges_rails_with_the_wall_or_the_second_cart(scenario):
    """Paper VI-A, cluster merging: with eps = 30 cm a leg 10 cm from a wall joins it."""
    res = results(scenario, "cl")
    merged = [any(set(c) - {"rail/target"} for c in selected_owners(s, e)) for s, e in res if e is not None]
    assert np.mean(merged) >= 0.8
    cl = np.array([errors(s, e) for s, e in res if e is not None])
    gr = np.array([errors(s, e) for s, e in results(scenario, "gr")])
    assert np.median(np.abs(cl[:, 3])) > 10 * np.median(np.abs(gr[:, 3]))
    assert np.median(cl[:, 0]) > 3 * np.median(gr[:, 0])


def test_cl_fails_between_three_walls():
    """TW: walls on three sides chain every rail into one cluster (merging), so CL finds no cart
    or a wrong one, never the target."""
    for scan, est in results("TW", "cl"):
        assert est is None or any(set(c) - {"rail/target"} for c in selected_owners(scan, est))


@pytest.mark.parametrize("scenario,offset", [("DC", PAPER_START_OFFSETS[0]), ("TW", PAPER_START_OFFSETS[1])])
def test_gr_in_the_loop_along_a_docking_approach(scenario, offset):
    """Drive from the start to the stop point on GR's own estimates; every estimate is checked
    against the truth, including after the robot's front has passed the mouth."""
    env = gym.make("CartDock-v0", scenario=scenario, localizer="gr")
    _, info = env.reset(seed=1, options={"start_offset": offset})
    errs, phases = [], set()
    for _ in range(120):
        est = info["estimate"]
        assert est is not None
        t = info["truth_cart"]
        errs.append((math.hypot(est.pose.x - t.x, est.pose.y - t.y), abs(wrap_angle(est.pose.yaw - t.yaw))))
        phases.add(info["phase"])
        stop = inverse(est.pose)  # R in C; the stop point is at x = -0.70 in C
        remaining = -0.70 - stop.x
        if remaining < 0.005:
            break
        heading = math.atan2(-stop.y, 0.5) - stop.yaw  # aim at the rail axis 0.5 m ahead
        _, _, term, trunc, info = env.step([float(np.clip(remaining * 3, 0.1, 0.5)), float(np.clip(heading, -1, 1))])
        assert not (term and info["collision"])
    err = np.array(errs)
    assert "entering" in phases
    assert np.median(err[:, 0]) <= 0.010 and np.median(err[:, 1]) <= math.radians(1.0)
    assert np.max(err[:, 0]) <= 0.035
