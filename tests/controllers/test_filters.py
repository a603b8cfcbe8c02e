"""Pose filters (controllers.filters): consistency (NEES), gating, angle wrap, dropouts, accuracy, SPD.

The simulation here is independent of the filter's motion model: the true robot is integrated
with many small Euler steps in the world frame, and odometry is measured as `dock_env.robot.Odometry`
does (forward component and yaw change of the true step over dt, plus white noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.stats import chi2

from controllers.filter_registry import FILTERS, make_filter
from controllers.filters import PoseFilterParams
from dock_env.geometry import Pose2D, relative, wrap_angle
from dock_env.localization import CartEstimate

DT = 0.1
SIGMA_V = SIGMA_OMEGA = 0.005  # the filter's defaults, as in dock_env.specs.RobotSpec
WALK_XY, WALK_YAW = 0.002, math.radians(0.2)  # the filter's default random walk
# measurement noise with correlated x/y and y/yaw terms, passed to update() as the covariance
_SD = np.array([0.005, 0.004, math.radians(0.5)])
_CORR = np.array([[1.0, 0.3, 0.0], [0.3, 1.0, 0.4], [0.0, 0.4, 1.0]])
R_MEAS = _CORR * np.outer(_SD, _SD)
R_DEFAULT = PoseFilterParams().default_measurement_covariance


@dataclass
class Run:
    truth: np.ndarray  # (n, 3) true C in R at each step
    odom: np.ndarray  # (n, 2) measured (v, omega) over the step that ENDS at step k (row 0 unused)
    z: np.ndarray  # (n, 3) measurements, yaw wrapped


def _integrate(pose: Pose2D, v: float, omega: float, dt: float, substeps: int = 5) -> Pose2D:
    x, y, yaw = pose.x, pose.y, pose.yaw
    h = dt / substeps
    for _ in range(substeps):  # midpoint Euler
        mid = yaw + 0.5 * omega * h
        x, y, yaw = x + v * h * math.cos(mid), y + v * h * math.sin(mid), yaw + omega * h
    return Pose2D(x, y, wrap_angle(yaw))


CART = Pose2D(1.6, 0.05, 0.1)


def simulate(rng: np.random.Generator, n: int, *, cart: Pose2D = CART, robot: Pose2D | None = None,
             v=lambda t, ph: 0.2 + 0.1 * math.sin(0.3 * t + ph), omega=lambda t, ph: 0.4 * math.sin(0.5 * t + ph),
             meas_cov: np.ndarray = R_MEAS, walk: bool = True) -> Run:
    """A cart (static up to a small random walk in O) seen by a moving robot; measurements = truth + N(0, meas_cov)."""
    robot = robot or Pose2D(0.0, 0.0, 0.0)
    phase = rng.uniform(0, 2 * math.pi)
    chol = np.linalg.cholesky(meas_cov)
    truth, odom, z = np.zeros((n, 3)), np.zeros((n, 2)), np.zeros((n, 3))
    for k in range(n):
        if k > 0:
            t = k * DT
            after = _integrate(robot, v(t, phase), omega(t, phase), DT)
            step = relative(robot, after)
            noise = rng.standard_normal(2) * (SIGMA_V, SIGMA_OMEGA)
            odom[k] = (step.x / DT + noise[0], step.yaw / DT + noise[1])
            robot = after
            if walk:
                dw = math.sqrt(DT) * rng.standard_normal(3) * (WALK_XY, WALK_XY, WALK_YAW)
                cart = Pose2D(cart.x + dw[0], cart.y + dw[1], wrap_angle(cart.yaw + dw[2]))
        truth[k] = relative(robot, cart).as_array()
        z[k] = truth[k] + chol @ rng.standard_normal(3)
        z[k, 2] = wrap_angle(z[k, 2])
    return Run(truth, odom, z)


def err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def run_filter(f, run: Run, cov=R_MEAS, skip=None):
    """Feed one run; returns estimates (n, 3), covariances (n, 3, 3), accepted flags (n,)."""
    n = len(run.z)
    xs, Ps, accepted = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros(n, dtype=bool)
    for k in range(n):
        if k > 0:
            f.predict(*run.odom[k], DT)
        accepted[k] = f.update(None if skip is not None and skip[k] else Pose2D(*run.z[k]), cov)
        xs[k], Ps[k] = f.pose.as_array(), f.covariance
    return xs, Ps, accepted


@pytest.fixture(scope="module")
def nees_runs():
    rng = np.random.default_rng(np.random.SeedSequence(20240401))
    return [simulate(rng, 80) for _ in range(25)]


@pytest.fixture(scope="module")
def nees_results(nees_runs):
    return {name: [run_filter(make_filter(name), run) for run in nees_runs] for name in FILTERS}


# --------------------------------------------------------------------------- consistency and accuracy


@pytest.mark.parametrize("name", FILTERS)
def test_nees_inside_chi2_band(name, nees_runs, nees_results):
    m = len(nees_runs)
    nees = np.array([[e @ np.linalg.solve(P, e) for e, P in zip(err(xs, run.truth), Ps, strict=True)]
                     for run, (xs, Ps, _) in zip(nees_runs, nees_results[name], strict=True)])
    per_step = nees.mean(axis=0)  # average over the m Monte Carlo runs, per time step
    lo, hi = chi2.ppf(0.025, 3 * m) / m, chi2.ppf(0.975, 3 * m) / m  # 95 % two-sided band of the m-run average
    inside = np.mean((per_step >= lo) & (per_step <= hi))
    print(f"{name}: mean NEES {per_step.mean():.3f} (band [{lo:.3f}, {hi:.3f}], dof 3), "
          f"{100 * inside:.1f} % of steps inside")
    assert lo <= per_step.mean() <= hi
    assert inside >= 0.85  # 95 % expected for a consistent filter; steps are correlated in time


@pytest.mark.parametrize("name", FILTERS)
def test_filtered_error_below_raw_error(name, nees_runs, nees_results):
    warm = 20
    raw = np.concatenate([err(run.z, run.truth)[warm:] for run in nees_runs])
    filt = np.concatenate([err(xs, run.truth)[warm:] for run, (xs, _, _) in zip(nees_runs, nees_results[name],
                                                                                strict=True)])
    ratio = np.sqrt((filt**2).mean(axis=0) / (raw**2).mean(axis=0))
    print(f"{name}: RMS filtered / raw (x, y, yaw) = {np.round(ratio, 3)}")
    assert np.all(ratio < 0.6)


def test_ekf_and_ukf_agree(nees_runs, nees_results):
    # the prediction is affine in (x, y) and the measurement linear: the two filters nearly coincide
    diff = max(np.max(np.abs(err(a[0], b[0]))) for a, b in zip(nees_results["ekf"], nees_results["ukf"], strict=True))
    assert diff < 1e-3


@pytest.mark.parametrize("name", FILTERS)
def test_static_cart_error_shrinks_like_sigma_over_sqrt_n(name):
    """No motion and no process noise: the filter is the running mean, std = sigma / sqrt(n accepted)."""
    rng = np.random.default_rng(np.random.SeedSequence(7))
    n, m = 12, 150
    sigma = np.sqrt(np.diag(R_DEFAULT))
    truth = CART.as_array()
    final_err, n_acc, final_sd = np.zeros((m, 3)), np.zeros(m), np.zeros((m, 3))
    for i in range(m):
        z = truth + sigma * rng.standard_normal((n, 3))
        f = make_filter(name, sigma_v=0.0, sigma_omega=0.0, walk_xy=0.0, walk_yaw=0.0)
        for k in range(n):
            f.predict(0.0, 0.0, DT)
            n_acc[i] += f.update(z[k])
        final_err[i], final_sd[i] = err(f.pose.as_array(), truth), np.sqrt(np.diag(f.covariance))
    expected = sigma * np.mean(1.0 / np.sqrt(n_acc))
    ratio = final_err.std(axis=0) / expected
    pooled = np.sqrt(np.mean((final_err / expected) ** 2))  # 3 m samples: relative sd ~ 1 / sqrt(6 m) = 3 %
    print(f"{name}: final error std / (sigma/sqrt(n)) = {np.round(ratio, 3)} (pooled {pooled:.3f}), "
          f"mean accepted {n_acc.mean():.2f} of {n}: raw / filtered std = {np.round(sigma / final_err.std(axis=0), 2)}")
    assert abs(pooled - 1.0) < 0.1
    assert np.all(np.abs(ratio - 1.0) < 0.2)
    assert np.allclose(final_sd, sigma / np.sqrt(n_acc)[:, None], rtol=1e-6)  # P = R / n exactly


# --------------------------------------------------------------------------- gating


def _inject_outliers(rng, run: Run, rate: float) -> np.ndarray:
    is_out = rng.random(len(run.z)) < rate
    is_out[0] = False  # the unfiltered first measurement initialises the state
    for k in np.flatnonzero(is_out):
        kind = rng.integers(3)  # position only, yaw only, both
        if kind != 1:
            a = rng.uniform(0, 2 * math.pi)
            run.z[k, :2] += 0.5 * np.array([math.cos(a), math.sin(a)])
        if kind != 0:
            run.z[k, 2] = wrap_angle(run.z[k, 2] + rng.choice([-1, 1]) * math.radians(20))
    return is_out


@pytest.mark.parametrize("name", FILTERS)
def test_gate_rejects_gross_outliers_and_few_good_ones(name):
    rng = np.random.default_rng(np.random.SeedSequence(11))
    gate_probability = 0.99
    rejected_out = n_out = rejected_good = n_good = 0
    for _ in range(15):
        run = simulate(rng, 150)
        is_out = _inject_outliers(rng, run, 0.10)
        f = make_filter(name, gate_probability=gate_probability)
        _, _, accepted = run_filter(f, run)
        assert f.reinitialisations == 0
        good = ~is_out
        good[0] = False  # the initialising measurement is never gated
        rejected_out += np.sum(~accepted & is_out)
        n_out += np.sum(is_out)
        rejected_good += np.sum(~accepted & good)
        n_good += np.sum(good)
    rejection, false_rejection = rejected_out / n_out, rejected_good / n_good
    print(f"{name}: outliers rejected {rejected_out}/{n_out} = {rejection:.4f}; "
          f"good rejected {rejected_good}/{n_good} = {false_rejection:.4f} (nominal {1 - gate_probability:.2f})")
    assert rejection >= 0.95
    # nominal 1 %; with ~2000 good measurements the binomial sd is ~0.22 %: accept 0.3 % .. 2 %
    assert 0.003 <= false_rejection <= 0.02


@pytest.mark.parametrize("name", FILTERS)
def test_gate_threshold_is_chi2_quantile(name):
    f = make_filter(name, gate_probability=0.95)
    assert f.update(Pose2D(1.0, 0.0, 0.0))
    S = f.covariance + R_DEFAULT  # no predict: S = P + R with P = R
    threshold = chi2.ppf(0.95, 3)
    for scale, expect in ((0.99, True), (1.01, False)):
        # an innovation along x with NIS = scale * threshold
        dx = math.sqrt(scale * threshold * S[0, 0])
        g = make_filter(name, gate_probability=0.95)
        g.update(Pose2D(1.0, 0.0, 0.0))
        assert g.update(Pose2D(1.0 + dx, 0.0, 0.0)) is expect
        assert g.nis == pytest.approx(scale * threshold, rel=1e-9)
    h = make_filter(name, gate_probability=1.0)  # no gate
    h.update(Pose2D(1.0, 0.0, 0.0))
    assert h.update(Pose2D(100.0, 0.0, 3.0))


@pytest.mark.parametrize("name", FILTERS)
def test_wrong_initial_lock_is_dropped_after_max_rejections(name):
    rng = np.random.default_rng(np.random.SeedSequence(3))
    run = simulate(rng, 60)
    wrong = run.z.copy()
    wrong[0, :2] += (0.0, 0.5)  # a neighbouring cart, 0.5 m to the side
    run.z = wrong
    f = make_filter(name, max_rejections=10)
    _, _, accepted = run_filter(f, run)
    assert accepted[0] and not accepted[1:11].any() and accepted[11]
    assert f.reinitialisations == 1
    assert np.all(np.abs(err(f.pose.as_array(), run.truth[-1])) < (0.01, 0.01, math.radians(1)))
    stuck = make_filter(name, max_rejections=None)
    _, _, accepted = run_filter(stuck, run)
    assert not accepted[1:].any() and stuck.reinitialisations == 0


# --------------------------------------------------------------------------- angles


@pytest.mark.parametrize("name", FILTERS)
def test_yaw_continuous_across_pi(name):
    rng = np.random.default_rng(np.random.SeedSequence(5))
    # the robot yaw rocks in [0, 1] rad, so the cart yaw in R swings in [pi - 0.5, pi + 0.5]
    cart = Pose2D(-1.5, 0.0, wrap_angle(math.pi + 0.5))
    run = simulate(rng, 200, cart=cart, v=lambda t, ph: 0.0, omega=lambda t, ph: 0.4 * math.sin(0.8 * t),
                   meas_cov=R_DEFAULT)
    assert run.z[:, 2].max() > 3.0 and run.z[:, 2].min() < -3.0
    xs, _, accepted = run_filter(make_filter(name), run, cov=None)
    yaw = xs[:, 2]
    assert yaw.max() > 3.0 and yaw.min() < -3.0  # the estimate itself wraps
    assert np.max(np.abs(np.diff(np.unwrap(yaw)))) < 0.1  # no jump of ~2 pi
    assert np.max(np.abs(err(xs, run.truth)[:, 2])) < math.radians(2)
    assert accepted.mean() > 0.95


def test_pose_is_wrapped():
    f = make_filter("ekf")
    f.update((0.0, 0.0, 3 * math.pi + 0.1))
    assert f.pose.yaw == pytest.approx(wrap_angle(math.pi + 0.1))


# --------------------------------------------------------------------------- dropouts and bad input


def _twins(name):
    a, b = make_filter(name), make_filter(name)
    for f in (a, b):
        f.update(Pose2D(1.2, 0.1, 0.05))
        f.predict(0.2, 0.1, DT)
        f.update(Pose2D(1.18, 0.09, 0.04))
        f.predict(0.2, 0.1, DT)
    return a, b


@pytest.mark.parametrize("name", FILTERS)
@pytest.mark.parametrize("bad", [
    (None, None),
    ((math.nan, 0.1, 0.0), None),
    ((1.0, math.inf, 0.0), None),
    ((1.0, 0.1, -math.inf), None),
    (Pose2D(1.18, 0.1, 0.05), np.full((3, 3), math.nan)),
    (CartEstimate(Pose2D(1.18, 0.1, 0.05), np.diag([1e-4, 1e-4, math.inf])), None),
], ids=["none", "nan-x", "inf-y", "inf-yaw", "nan-cov", "inf-cov-estimate"])
def test_dropout_skips_the_update(name, bad):
    f, twin = _twins(name)
    nrej = f.consecutive_rejections
    assert f.update(*bad) is False
    assert f.nis is None and f.consecutive_rejections == nrej
    assert f.pose == twin.pose
    np.testing.assert_array_equal(f.covariance, twin.covariance)
    # and the filter goes on as if nothing had happened
    for g in (f, twin):
        g.predict(0.2, 0.0, DT)
        assert g.update(Pose2D(1.15, 0.08, 0.03))
    assert f.pose == twin.pose


@pytest.mark.parametrize("name", FILTERS)
def test_life_cycle(name):
    f = make_filter(name)
    assert f.pose is None and f.covariance is None and f.nis is None
    f.predict(0.3, 0.2, DT)  # nothing to predict yet
    assert f.update(None) is False and f.pose is None
    assert f.update((math.nan, 0.0, 0.0)) is False and f.pose is None
    est = CartEstimate(Pose2D(1.0, 0.0, 0.1), np.diag([1e-4, 4e-4, 1e-3]))
    assert f.update(est) is True and f.nis is None  # the first measurement initialises, unfiltered
    assert np.allclose(f.pose.as_array(), est.pose.as_array(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(f.covariance, est.covariance)
    cov = f.covariance
    cov[0, 0] = 99.0  # a copy
    assert f.covariance[0, 0] != 99.0
    f.predict(0.3, 0.2, DT)
    assert f.update(Pose2D(0.97, -0.005, 0.08)) and f.nis is not None
    z = np.array([0.96, -0.004, 0.08 + 2 * math.pi])
    assert f.update(z) and z[2] == 0.08 + 2 * math.pi  # the caller's array is not modified
    f.reset()
    assert f.pose is None and f.covariance is None and f.nis is None


@pytest.mark.parametrize("name", FILTERS)
def test_prediction_follows_robot_motion(name):
    # the robot drives 0.5 m straight at a cart 1.5 m ahead: the cart is then 1.0 m ahead
    f = make_filter(name)
    f.update(Pose2D(1.5, 0.0, 0.0))
    for _ in range(10):
        f.predict(0.5, 0.0, DT)
    assert np.allclose(f.pose.as_array(), (1.0, 0.0, 0.0), atol=1e-12)
    # turning in place by +theta rotates the cart by -theta in R
    g = make_filter(name)
    g.update(Pose2D(1.0, 0.0, 0.0))
    g.predict(0.0, 1.0, DT)
    expected = relative(Pose2D(0.0, 0.0, 0.1), Pose2D(1.0, 0.0, 0.0))
    assert np.allclose(g.pose.as_array(), expected.as_array(), atol=1e-9)
    # an arc: agrees with the composed true step
    h = make_filter(name)
    h.update(Pose2D(1.2, 0.3, 0.2))
    step = _integrate(Pose2D(0.0, 0.0, 0.0), 0.4, 0.8, DT, substeps=1000)
    h.predict(step.x / DT, step.yaw / DT, DT)  # odometry as dock_env.robot.Odometry measures it
    truth = relative(step, Pose2D(1.2, 0.3, 0.2))  # C in the new R
    assert np.allclose(h.pose.as_array(), truth.as_array(), atol=1e-7)


@pytest.mark.parametrize("name", FILTERS)
def test_covariance_stays_symmetric_positive_definite(name):
    rng = np.random.default_rng(np.random.SeedSequence(13))
    f = make_filter(name)
    truth = Pose2D(1.5, 0.2, 0.1)
    f.update(truth)
    worst_asym, worst_eig = 0.0, math.inf
    for k in range(1000):
        v, w = rng.uniform(-0.4, 0.4), rng.uniform(-1.0, 1.0)
        f.predict(v, w, DT)
        u = rng.random()
        if u < 0.1:
            f.update(None)
            continue
        scale = 10.0 ** rng.uniform(-4, 2)  # very sure to very unsure localizer
        cov = scale * R_MEAS
        z = truth.as_array() + rng.normal(0, 0.3, 3) if u > 0.95 else f.pose.as_array() + rng.normal(0, 0.005, 3)
        f.update(z, cov)
        P = f.covariance
        worst_asym = max(worst_asym, float(np.max(np.abs(P - P.T))))
        worst_eig = min(worst_eig, float(np.linalg.eigvalsh(P)[0]))
        np.linalg.cholesky(P)
        assert k % 500 or np.all(np.isfinite(P))
    assert worst_asym <= 1e-12
    assert worst_eig > 0


def test_make_filter_names_and_params():
    with pytest.raises(ValueError, match="ekf, ukf"):
        make_filter("kalman")
    for name in FILTERS:
        for field, value in [("sigma_v", -0.1), ("sigma_omega", math.nan), ("walk_xy", math.inf), ("walk_yaw", -1),
                             ("sigma_xy", 0.0), ("sigma_yaw", -1e-3), ("gate_probability", 0.0),
                             ("gate_probability", 1.5), ("max_rejections", -1), ("max_rejections", 2.5),
                             ("max_rejections", True), ("sigma_v", "big")]:
            with pytest.raises(ValueError, match=field):
                make_filter(name, **{field: value})
        with pytest.raises(ValueError, match="no_such_field"):
            make_filter(name, no_such_field=1.0)
    with pytest.raises(ValueError, match="alpha"):
        make_filter("ekf", alpha=0.5)  # a UKF-only parameter
    for field, value in [("alpha", 0.0), ("alpha", 2.0), ("beta", -1.0), ("kappa", -3.0)]:
        with pytest.raises(ValueError, match=field):
            make_filter("ukf", **{field: value})
    assert make_filter("ukf", alpha=0.5, max_rejections=None).params.alpha == 0.5


@pytest.mark.parametrize("name", FILTERS)
def test_bad_calls_raise(name):
    f = make_filter(name)
    f.update(Pose2D(1.0, 0.0, 0.0))
    for args, field in [((math.nan, 0.0, DT), "v"), ((0.0, math.inf, DT), "omega"), ((0.0, 0.0, 0.0), "dt"),
                        ((0.0, 0.0, -DT), "dt"), ((0.0, 20.0, DT), "omega"), ((None, 0.0, DT), "v")]:
        with pytest.raises(ValueError, match=field):
            f.predict(*args)
    with pytest.raises(ValueError, match="shape"):
        f.update((1.0, 0.0))
    with pytest.raises(ValueError, match="3x3"):
        f.update(Pose2D(1.0, 0.0, 0.0), np.eye(2))
    with pytest.raises(ValueError, match="symmetric"):
        f.update(Pose2D(1.0, 0.0, 0.0), np.array([[1e-4, 1e-5, 0], [0, 1e-4, 0], [0, 0, 1e-4]]))
    with pytest.raises(ValueError, match="positive semi-definite"):
        f.update(Pose2D(1.0, 0.0, 0.0), np.diag([1e-4, -1e-4, 1e-4]))
