"""The odometry-gain filters (controllers.filters "ekf_scale", "ukf_scale") on drives with a scale error.

The truth is closed form and independent of the filters' model: the robot drives exact arcs in the
world frame (constant v, omega per step), odometry reports (1 + e) times the arc's forward component
and yaw change over dt plus white noise, as `dock_env.robot.Odometry` does, with one e per run such
that the true gain s = 1 / (1 + e) is drawn from the filters' prior N(1, scale_sigma^2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from controllers.filter_registry import make_filter
from controllers.filters import ScaleFilterParams
from dock_env.geometry import Pose2D, relative, wrap_angle

DT = 0.1
SIGMA_ODOM = 0.005  # m/s and rad/s, the filters' sigma_v, sigma_omega
WALK = (0.002, 0.002, math.radians(0.2))  # the filters' walk_xy, walk_xy, walk_yaw
R_MEAS = np.diag([0.005**2, 0.005**2, math.radians(0.5) ** 2])
SCALE_SIGMA = ScaleFilterParams().scale_sigma


def arc(pose: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """The exact end of a constant-(v, omega) arc from ``pose`` (world frame)."""
    if abs(omega) < 1e-12:
        return Pose2D(pose.x + v * dt * math.cos(pose.yaw), pose.y + v * dt * math.sin(pose.yaw), pose.yaw)
    r, yaw1 = v / omega, pose.yaw + omega * dt
    return Pose2D(pose.x + r * (math.sin(yaw1) - math.sin(pose.yaw)),
                  pose.y - r * (math.cos(yaw1) - math.cos(pose.yaw)), wrap_angle(yaw1))


def simulate(rng: np.random.Generator, n: int, turn: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(truth (n, 4): C in R and the true gain, odometry (n, 2), measurements (n, 3)); ``turn`` is the
    amplitude of omega (rad/s)."""
    s_true = 1.0 + SCALE_SIGMA * rng.standard_normal()
    e = 1.0 / s_true - 1.0
    cart, robot, phase = Pose2D(1.6, 0.05, 0.1), Pose2D(0.0, 0.0, 0.0), rng.uniform(0, 2 * math.pi)
    chol = np.linalg.cholesky(R_MEAS)
    truth, odom, z = np.zeros((n, 4)), np.zeros((n, 2)), np.zeros((n, 3))
    for k in range(n):
        if k > 0:
            t = k * DT
            v, omega = 0.25 + 0.1 * math.sin(0.3 * t + phase), turn * math.sin(0.5 * t + phase)
            forward = v * DT if abs(omega) < 1e-12 else v / omega * math.sin(omega * DT)
            robot = arc(robot, v, omega, DT)
            odom[k] = (1 + e) * np.array([forward / DT, omega]) + SIGMA_ODOM * rng.standard_normal(2)
            walk = math.sqrt(DT) * rng.standard_normal(3) * WALK
            cart = Pose2D(cart.x + walk[0], cart.y + walk[1], wrap_angle(cart.yaw + walk[2]))
        truth[k, :3], truth[k, 3] = relative(robot, cart).as_array(), s_true
        z[k] = truth[k, :3] + chol @ rng.standard_normal(3)
    return truth, odom, z


def run(name: str, odom: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States (n, dim) and state covariances (n, dim, dim) of filter ``name`` fed one drive."""
    f = make_filter(name)
    xs, Ps = [], []
    for k in range(len(z)):
        if k:
            f.predict(*odom[k], DT)
        f.update(Pose2D(*z[k]))
        xs.append(f.state)
        Ps.append(f.state_covariance)
    return np.array(xs), np.array(Ps)


def error(x: np.ndarray, truth: np.ndarray) -> np.ndarray:
    d = x - truth[:, : x.shape[1]]
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return d


@pytest.fixture(scope="module")
def drives():
    """25 drives of 10 s, turning up to 1 rad/s (the robot's omega_max)."""
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    return [simulate(rng, 100, 1.0) for _ in range(25)]


@pytest.fixture(scope="module")
def results(drives):
    return {name: [run(name, odom, z) for _, odom, z in drives] for name in ("ekf", "ukf", "ekf_scale", "ukf_scale")}


def mean_nees(drives, runs) -> np.ndarray:
    """Per step, the NEES e^T P^-1 e averaged over the drives."""
    return np.mean([[e @ np.linalg.solve(P, e) for e, P in zip(error(xs, truth), Ps, strict=True)]
                    for (truth, _, _), (xs, Ps) in zip(drives, runs, strict=True)], axis=0)


@pytest.mark.parametrize("name", ["ekf_scale", "ukf_scale"])
def test_scale_filter_nees_inside_chi2_band(name, drives, results):
    m, dof = len(drives), 4
    per_step = mean_nees(drives, results[name])
    lo, hi = chi2.ppf(0.025, dof * m) / m, chi2.ppf(0.975, dof * m) / m
    inside = np.mean((per_step >= lo) & (per_step <= hi))
    print(f"{name}: mean NEES {per_step.mean():.3f} (band [{lo:.3f}, {hi:.3f}], dof 4), {100 * inside:.0f} % of "
          f"steps inside")
    assert lo <= per_step.mean() <= hi
    assert inside >= 0.85


def test_scale_is_learned_and_the_pose_filters_are_not_consistent_without_it(drives, results):
    s_err = np.array([xs[-1, 3] - truth[-1, 3] for (truth, _, _), (xs, _) in zip(drives, results["ukf_scale"],
                                                                                  strict=True)])
    pose_nees = mean_nees(drives, results["ekf"]).mean()
    print(f"final gain error rms {np.sqrt(np.mean(s_err**2)):.4f} (prior sd {SCALE_SIGMA}); 3-state EKF mean NEES "
          f"{pose_nees:.1f} (dof 3)")
    assert np.sqrt(np.mean(s_err**2)) < SCALE_SIGMA / 5
    assert pose_nees > chi2.ppf(0.975, 3 * len(drives)) / len(drives)  # the scale error breaks the 3-state model


def test_ekf_and_ukf_differ_with_the_gain_state_only(drives, results):
    old = max(float(np.max(np.abs(error(xa, xb)))) for (xa, _), (xb, _) in zip(results["ekf"], results["ukf"],
                                                                                strict=True))
    pos = [np.abs(xa[:, :2] - xb[:, :2]) for (xa, _), (xb, _) in zip(results["ekf_scale"], results["ukf_scale"],
                                                                    strict=True)]
    gain = [np.abs(xa[:, 3] - xb[:, 3]) for (xa, _), (xb, _) in zip(results["ekf_scale"], results["ukf_scale"],
                                                                   strict=True)]
    print(f"EKF vs UKF: 3-state max {old:.1e}; gain state: position max {1e3 * np.max(pos):.3f} mm, rms "
          f"{1e3 * np.sqrt(np.mean(np.square(pos))):.4f} mm; gain max {np.max(gain):.1e}")
    assert old < 1e-9
    assert np.max(pos) > 1e-5  # more than 10 micrometres: the sigma points see the s-rotation coupling
    assert np.max(pos) < 0.01  # the same estimate otherwise


def test_ekf_and_ukf_scale_agree_driving_straight():
    """omega = 0: theta = 0 and p' = p - s v dt (1, 0) is linear in the state again (odometry noise
    still turns the robot a little, hence not to the last digit)."""
    rng = np.random.default_rng(np.random.SeedSequence(9))
    _, odom, z = simulate(rng, 100, 0.0)
    a, b = run("ekf_scale", odom, z)[0], run("ukf_scale", odom, z)[0]
    print(f"straight: EKF vs UKF position max {np.max(np.abs(a[:, :2] - b[:, :2])):.1e} m")
    assert np.max(np.abs(a[:, :2] - b[:, :2])) < 1e-6


def test_process_jacobian_matches_finite_differences():
    f = make_filter("ekf_scale")
    x, (v, omega) = np.array([1.3, 0.2, 0.15, 0.97]), (0.3, 0.8)
    F, _ = f.process_model(x, v, omega, DT)
    h = 1e-7
    numeric = np.column_stack([(f.state_transition(x + h * e, v, omega, DT) - f.state_transition(x - h * e, v, omega,
                                                                                                  DT)) / (2 * h)
                               for e in np.eye(4)])
    np.testing.assert_allclose(F, numeric, atol=1e-7)


def test_scale_filter_parameters_and_labels():
    import controllers

    for field, value in (("scale_sigma", 0.0), ("walk_scale", -1.0)):
        with pytest.raises(ValueError, match=field):
            make_filter("ukf_scale", **{field: value})
    with pytest.raises(ValueError, match="scale_sigma"):
        make_filter("ukf", scale_sigma=0.1)
    assert controllers.make("pid", filter="ukf_scale").filter_name == "ukf_scale"
    assert controllers.parse_label("pid+ekf_scale") == ("pid", {"filter": "ekf_scale"})
