"""GR's along-rail position from the rails' far ends (refinement step 4, `localizers.gr.beams`),
checked on scans cast here by hand: rays of the lidar's own beam grid against the rails' inner
faces, so the last hit of each rail and the next beam's hit on the face's line are known in
closed form."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

import localizers
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.lidar_presets import sensor_profile
from dock_env.sensor_effects import incidence_dropout
from dock_env.specs import CartSpec, LidarSpec, RobotSpec
from localizers.gr.refine import refine

CART = CartSpec()
HALF_L, HALF_W = CART.rail_length / 2, CART.rail_gap / 2


def _beams(lidar: LidarSpec, robot: Pose2D):
    """(origins (B, 2), angles (B,)) of every beam of every unit in the cart frame, robot at ``robot``."""
    origins, angles = [], []
    k = np.arange(lidar.n_beams)
    for m in lidar.mounts:
        unit = compose(robot, m)
        origins.append(np.tile([unit.x, unit.y], (len(k), 1)))
        angles.append(unit.yaw + lidar.start_angle + k * lidar.angle_increment)
    return np.concatenate(origins), np.concatenate(angles)


def _face_hits(origins, angles, face):
    """Range t and u of each ray's hit on the line v = face (t = inf where it never meets it), and cos
    of its incidence."""
    sin_b = np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (face - origins[:, 1]) / sin_b
    t = np.where(t > 0, t, np.inf)
    return t, origins[:, 0] + np.where(np.isfinite(t), t, 0.0) * np.cos(angles), np.abs(sin_b)


def cast(lidar: LidarSpec, robot: Pose2D, rng=None):
    """Points (frame R) of the rails' inner faces seen from ``robot`` (its pose in the cart frame):
    each beam's first hit on a face within u in [-l/2, l/2] and ahead of the robot's front (its body
    hides the rails beside and behind it), within the incidence cut-off and the range limits; with
    ``rng``, Gaussian range noise sigma(r) and dropouts as `LidarSpec` says.
    Also returns, per face, the u of its first hit, its last hit and the nearest hit of any beam on
    the face's line beyond the last (inf: none)."""
    origins, angles = _beams(lidar, robot)
    best_t = np.full(len(angles), np.inf)
    best_u, best_cos = np.zeros(len(angles)), np.ones(len(angles))
    ok_any = np.zeros(len(angles), dtype=bool)
    truth = {}
    for side in (1.0, -1.0):
        t, u, cos_a = _face_hits(origins, angles, side * HALF_W)
        visible = np.isfinite(t) & (cos_a >= math.cos(lidar.max_incidence)) & (t >= lidar.range_min) \
            & (t <= lidar.range_max)
        on_rail = visible & (np.abs(u) <= HALF_L) & (u >= robot.x + RobotSpec().length / 2)
        nearer = on_rail & (t < best_t)
        best_t[nearer], best_u[nearer], best_cos[nearer], ok_any[nearer] = t[nearer], u[nearer], cos_a[nearer], True
        last = u[on_rail].max()
        beyond = u[visible & (u > last + 1e-9)]
        truth[side] = (u[on_rail].min(), last, beyond.min() if len(beyond) else math.inf)
    ranges = best_t[ok_any]
    if rng is not None:
        ranges = ranges + rng.standard_normal(len(ranges)) * (lidar.range_sigma + lidar.range_sigma_per_m * ranges)
    lost = incidence_dropout(best_cos[ok_any], lidar.dropout, lidar.incidence_dropout_gain)
    keep = np.ones(len(ranges), dtype=bool) if rng is None else rng.random(len(ranges)) >= lost
    o, a = origins[ok_any][keep], angles[ok_any][keep]
    cart_points = o + ranges[keep, None] * np.c_[np.cos(a), np.sin(a)]
    return inverse(robot).transform_points(cart_points), truth


def refined_along(lidar: LidarSpec, robot: Pose2D, points: np.ndarray):
    """(along-rail error of GR's refined pin, its sigma along, the refine info) from the true pose as seed."""
    loc = localizers.make("gr", cart=CART, lidar=lidar)
    truth = inverse(robot)  # the cart in frame R
    pose, cov, info = refine(points, truth, CART, loc.refine_config)
    error = compose(inverse(truth), pose)
    return error.x, info["sigma_along"], info


def old_far_end(points_cart: np.ndarray) -> float:
    """The previous end model, by hand: per rail, last point + half the median of its last 4 gaps,
    variance s^2 / 12; the rails weighted by inverse variance."""
    ends, weights = [], []
    for side in (1.0, -1.0):
        u = np.sort(points_cart[np.abs(points_cart[:, 1] - side * HALF_W) < 0.02, 0])
        s = np.median(np.diff(u[-5:]))
        ends.append(u[-1] + s / 2)
        weights.append(12 / s**2)
    return float(np.average(ends, weights=weights))


COARSE = LidarSpec(n_beams=218, dropout=0.0)
PAPER_DROPOUT_GAIN = sensor_profile("paper").incidence_dropout_gain
POSITIONS = np.linspace(-0.88, -0.72, 17)  # robot centre in the cart frame: both lidars past the mouth


@pytest.mark.parametrize("robot_u", POSITIONS)
def test_far_end_is_the_middle_of_the_last_hit_and_the_next_beams_hit(robot_u):
    """Noise- and dropout-free: the end lies between the farther last hit and the nearer of the
    next-beam hits and the first hits + l (no rail is longer than l); the estimate is that
    interval's middle, sigma its width / sqrt 12, and the truth inside."""
    robot = Pose2D(robot_u, 0.004, math.radians(0.3))
    points, truth = cast(COARSE, robot)
    lo = max(last for _, last, _ in truth.values())
    hi = min(min(nxt, first + CART.rail_length) for first, _, nxt in truth.values())
    assert lo <= HALF_L < hi
    error, sigma, info = refined_along(COARSE, robot, points)
    assert info["evidence"] == "far_ends" and not info["far_end_unseen"]
    assert error == pytest.approx((lo + hi) / 2 - HALF_L, abs=1e-3)
    noise = COARSE.range_sigma + COARSE.range_sigma_per_m * 1.6  # the last point's range noise, at most
    assert (hi - lo) ** 2 / 12 <= sigma**2 <= (hi - lo) ** 2 / 12 + noise**2
    assert abs(error) <= math.sqrt(3) * sigma + 1e-3  # a uniform error never exceeds sqrt(3) sigma


def test_the_old_end_model_reads_the_end_short_and_the_new_one_does_not():
    """Over an approach, last + median-gap / 2 is short on average (the spacing grows along the
    rail, so the last gaps are smaller than the next one) by more than its claimed sigma / 2; the
    new estimate's mean error is under a tenth of its sigma."""
    old, new, sigmas = [], [], []
    for robot_u in POSITIONS:
        robot = Pose2D(robot_u, 0.004, math.radians(0.3))
        points, _ = cast(COARSE, robot)
        old.append(old_far_end(robot.transform_points(points)) - HALF_L)
        error, sigma, _ = refined_along(COARSE, robot, points)
        new.append(error)
        sigmas.append(sigma)
    sigma = float(np.mean(sigmas))
    assert np.mean(old) < -0.5 * sigma < 0
    assert abs(np.mean(new)) < 0.1 * sigma


@pytest.mark.parametrize("dropout_gain", [0.0, PAPER_DROPOUT_GAIN])
def test_far_end_nees_over_noisy_casts_is_in_its_chi_square_band(dropout_gain):
    """Range noise, 2 % dropouts (and, with the paper profile's gain, up to ~20 % at the far ends'
    incidence), 200 - 400 beams, poses along the last 0.16 m: the mean NEES of the along-rail
    error lies in the 99 % chi-square band of its number of casts."""
    rng = np.random.default_rng(12)
    nees = []
    for _ in range(300):
        lidar = LidarSpec(n_beams=int(rng.integers(200, 401)), incidence_dropout_gain=dropout_gain)
        robot = Pose2D(rng.uniform(-0.88, -0.72), rng.uniform(-0.02, 0.02), math.radians(rng.uniform(-1, 1)))
        points, _ = cast(lidar, robot, rng)
        error, sigma, _ = refined_along(lidar, robot, points)
        nees.append((error / sigma) ** 2)
    n = len(nees)
    assert chi2.ppf(0.005, n) / n <= np.mean(nees) <= chi2.ppf(0.995, n) / n


def test_a_far_end_no_beam_could_see_keeps_the_seed_and_widens_sigma():
    """Range 1.0 m: past the last points every beam is out of range, so the end is only bounded
    (between the last point and the nearest point plus l): the along position stays the seed's and
    sigma covers that interval."""
    lidar = LidarSpec(n_beams=400, dropout=0.0, range_max=1.0)
    robot = Pose2D(-0.80, 0.0, 0.0)
    points, _ = cast(lidar, robot)
    error, sigma, info = refined_along(lidar, robot, points)
    assert info["far_end_unseen"]
    assert error == pytest.approx(0.0, abs=1e-9)
    u = robot.transform_points(points)[:, 0]
    assert sigma >= (u.min() + CART.rail_length - u.max()) / math.sqrt(12) - 1e-9


# trials of the robustness suite where gr/pid stopped 55-66 mm short on main, the legs behind the
# lidars and the far ends read as last point + half the median gap (README, "Robustness suite")
FAILED_ON_MAIN = [("coarse_lidar", 5), ("coarse_lidar", 6), ("rotating_lidar", 0)]


def test_robustness_trials_that_stopped_short_on_main_now_dock(tmp_path):
    from experiments.runner.run import run_trials
    from experiments.studies.robustness import families as robustness

    specs = [robustness.suite_trials([family], ["gr/pid"], k + 1)[k] for family, k in FAILED_ON_MAIN]
    trials = run_trials(specs, tmp_path, progress=False)
    assert trials["success"].all(), trials[["trial_id", "final_phase", "x_err_mm"]]
