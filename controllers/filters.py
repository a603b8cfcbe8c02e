"""Pose filters for the localizer's cart estimate: an EKF and a UKF (filterpy) with outlier gating.

The paper feeds raw GR estimates to the controller and names an extended or unscented Kalman filter
as future work (VI-B, "Noise effect"). These filters fuse the estimates of the cart frame C in the
robot frame R with wheel odometry.

## State and motion model
The state is x = (x, y, yaw), the pose of C in the CURRENT robot frame R: what the localizer
measures and what the controller needs. The cart is static in the odometry frame O, so x changes
only because the robot moves. If the robot moves by delta = (dx, dy, theta) (frame R_{k+1} in R_k),

    x_{k+1} = delta^-1 o x_k:   p' = Rot(-theta) (p - d),   yaw' = wrap(yaw - theta),

with p = (x, y) and d = (dx, dy). The displacement comes from odometry (v, omega) over dt with the
unicycle model (constant v and omega, i.e. an arc). `dock_env.robot.Odometry` reports v as the
forward component of the step divided by dt and omega as the yaw change divided by dt; the arc with
that forward component and yaw change theta ends at r (sin theta, 1 - cos theta), so

    theta = omega dt,   d = (v dt, v dt tan(theta / 2)).

(If v is the arc speed instead, dx is off by the factor 1 - theta^2 / 6, under 0.2 % for the robot's
|omega dt| <= 0.1 rad.) Jacobians, with c = cos theta, s = sin theta, J = [[0, 1], [-1, 0]]:

    F = dx'/dx = [[c, s, 0], [-s, c, 0], [0, 0, 1]]            (independent of x)
    G = dx'/d(v, omega):  dp'/dv     = -Rot(-theta) dt (1, tan(theta / 2))
                          dp'/domega = dt Rot(-theta) (J (p - d) - (0, v dt / (2 cos^2(theta / 2))))
                          dyaw'/dv = 0,  dyaw'/domega = -dt
    Q = G diag(sigma_v^2, sigma_omega^2) G^T + dt diag(walk_xy^2, walk_xy^2, walk_yaw^2).

The J (p - d) term is the lever arm: yaw-rate noise moves a cart at distance |p| sideways by
|p| sigma_omega dt. The random-walk term (walk_xy, walk_yaw) absorbs what white odometry noise does
not model (per-episode scale error, slip, localizer bias that drifts with the view).

## Measurement model and gating
z = x + n, n ~ N(0, R), so H = I; R is the estimate's covariance when given, else
diag(sigma_xy^2, sigma_xy^2, sigma_yaw^2). Innovation y = z - x with the yaw wrapped, S = P + R,
NIS = y^T S^-1 y ~ chi2(3) for a consistent filter. A measurement is accepted iff
NIS <= chi2.ppf(gate_probability, 3) (11.34 for the default 0.99); the update is then applied
(filterpy computes y and S; a gated update is rolled back). The first finite measurement
initialises x = z, P = R without a gate. After `max_rejections` consecutive gate rejections the
next rejected measurement re-initialises the filter instead (update returns True), so a wrong
initial lock (or a moved cart) cannot persist; None disables this. A None measurement, or one with
a NaN or inf value in the pose or the covariance, is a dropout: no update, returns False, and does
not count as a rejection.

## Why this state
The alternative, the cart pose in O, has a trivial prediction but a measurement
h = relative(T_O_R, x) through the dead-reckoned robot pose, whose error grows without bound and
is shared by all measurements: a consistent filter then needs the robot pose in the state too
(6 states, two angles). With C in R the filter has 3 states, a linear measurement (H = I, the
EKF update is exact), a prediction that is affine in (x, y), and odometry noise entering once per
step as process noise, which is what it physically is. Angles stay continuous across +-pi because
every angle operation is on the circle: residuals and sigma-point offsets are wrapped, the yaw is
wrapped after each step, and the UKF averages angles as atan2(sum w sin, sum w cos).

## Keeping P symmetric positive definite
filterpy's EKF uses the Joseph form. After every predict and update P <- (P + P^T) / 2 (exactly
symmetric in floating point), and if a Cholesky factorisation fails the eigenvalues are clipped
to a small floor. The UKF defaults to alpha = 1, beta = 2, kappa = 0: all weights are
non-negative (Wm0 = 0, Wc0 = 2), so the unscented covariance is a positive combination. Its sigma
points are regenerated from (x, P) before each update (filterpy 1.4.5 keeps the propagated ones,
which miss Q).

## Worn drives: the odometry-gain state ("ekf_scale", "ukf_scale")
A worn tyre or a wrong wheel radius scales what odometry reports: `dock_env.robot.Odometry` reports
(1 + e) times the true (v, omega), one e per episode. The 3-state filters can only absorb that in
their random walk. The scale filters estimate it: the state is x = (x, y, yaw, s), C in R and the
odometry gain s (true motion = s times measured, s = 1 / (1 + e)), with the motion model

    theta = s omega dt,   d = s v dt (1, tan(theta / 2)),   p' = Rot(-theta) (p - d),
    yaw' = wrap(yaw - theta),   s' = s + w_s,   w_s ~ N(0, walk_scale^2 dt),

i.e. the 3-state model driven by the odometry s (v, omega). This model is no longer affine in the
state: s multiplies the rotation angle and the displacement, so p' holds the products
Rot(-s omega dt) p and s v dt. Its Jacobian (with F3, G3 the 3-state F and G at (s v, s omega)):

    F = [[F3, G3 (v, omega)^T], [0, 1]],
    Q = [[s^2 G3 diag(sigma_v^2, sigma_omega^2) G3^T + dt diag(walk_xy^2, walk_xy^2, walk_yaw^2), 0],
         [0, walk_scale^2 dt]]

(the odometry's white noise is scaled by s like the motion itself). The measurement is the pose
part, h(x) = (x, y, yaw), H = [I3 0], still linear; the first measurement initialises
x = (z, 1), P = blockdiag(R, scale_sigma^2). A measurement carried over its age (`extrapolate`)
moves by the odometry times the current estimate of s.

What the EKF drops and the UKF keeps: with e = x - x_mean, the second-order term of the
predicted mean of p' is, with omega dt = phi and Rot' = d Rot(-theta) / d theta = J Rot(-theta),

    E[p'] - f(x_mean) ~ phi Rot' (P_ps - d P_ss / s) - (phi^2 / 2) Rot(-theta) (p - d) P_ss
    (second order in e, leading order in phi; J = [[0, 1], [-1, 0]], P_ps the covariance of p and s,
    P_ss the variance of s),

the lever arm of a yaw error that the gain error causes while turning. The EKF propagates
f(x_mean) and F P F^T and drops it; the UKF's sigma points pass through the nonlinear model and
capture it (and the matching covariance terms) to second order. It grows with the turn per step
phi, the distance |p| to the cart and the gain uncertainty: zero when the robot drives straight
or s is known, largest right after the first measurement (P_ss = scale_sigma^2) while the robot
turns toward the cart axis. The 3-state filters' prediction is affine in (x, y), so their EKF and
UKF agree to rounding. At this robot's turn per step (|omega dt| <= 0.1 rad at 10 Hz) phi is
small and the linearisation nearly exact; what the gain state buys is consistency: a gain error e
moves every predicted step by e times the odometry, a bias the 3-state filters' white noise does
not model, so their NEES exceeds its chi-square mean while the scale filters' stays at it.

## Use with CartDock-v0
Each step: ``f.predict(obs[5], obs[6], env.unwrapped.dt)`` (odometry over the step just taken),
then ``f.update(estimate_or_None)``; ``f.pose`` is then C in the current R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.stats import chi2

from dock_env.geometry import Pose2D
from dock_env.localization import CartEstimate
from dock_env.robot import odometry_displacement
from dock_env.validation import bounded, build, validate

_EIG_FLOOR = 1e-12  # m^2 / rad^2: the smallest variance P may hold (1 micrometre, 1 microradian)


# --------------------------------------------------------------------------- models (pure)


def displacement(v: float, omega: float, dt: float) -> np.ndarray:
    """(dx, dy, theta) of the robot over dt, as an array (`dock_env.robot.odometry_displacement`)."""
    return odometry_displacement(v, omega, dt).as_array()


def motion_model(x: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """C in R after the robot moved by (v, omega, dt): delta^-1 o x, yaw wrapped."""
    dx, dy, theta = displacement(v, omega, dt)
    c, s = math.cos(theta), math.sin(theta)
    px, py = x[0] - dx, x[1] - dy
    return np.array([c * px + s * py, -s * px + c * py, _wrap(float(x[2]) - theta)])


def scaled_motion_model(x: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """(C in R, s) after the robot moved by s (v, omega) over dt: the scale filters' model."""
    s = float(x[3])
    return np.append(motion_model(x[:3], s * v, s * omega, dt), s)


def motion_jacobians(x: np.ndarray, v: float, omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """F = d motion / d x (3x3) and G = d motion / d (v, omega) (3x2), at x."""
    dx, dy, theta = displacement(v, omega, dt)
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, s], [-s, c]])  # Rot(-theta)
    F = np.eye(3)
    F[:2, :2] = rot
    t = math.tan(0.5 * theta)
    lever = np.array([x[1] - dy, -(x[0] - dx)])  # J (p - d)
    dd_dtheta = np.array([0.0, 0.5 * v * dt / math.cos(0.5 * theta) ** 2])
    G = np.zeros((3, 2))
    G[:2, 0] = -rot @ np.array([dt, dt * t])
    G[:2, 1] = dt * (rot @ (lever - dd_dtheta))
    G[2, 1] = -dt
    return F, G


def _wrap(angle: float) -> float:
    """`dock_env.geometry.wrap_angle` for a Python float, without the numpy overhead (hot path)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b for poses (x, y, yaw), any shape with 3 elements, the yaw difference wrapped."""
    d = np.subtract(a, b, dtype=float)
    d.flat[2] = _wrap(float(d.flat[2]))
    return d


def pose_mean(sigmas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean of poses (rows of sigmas): linear in (x, y), atan2 of summed sin/cos in yaw."""
    mean = weights @ sigmas
    mean[2] = math.atan2(weights @ np.sin(sigmas[:, 2]), weights @ np.cos(sigmas[:, 2]))
    return mean


def condition_covariance(P: np.ndarray) -> np.ndarray:
    """P made exactly symmetric; if it is then not positive definite, its eigenvalues are clipped to a floor."""
    P = 0.5 * (P + P.T)
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
    P = (V * np.maximum(w, _EIG_FLOOR)) @ V.T
    return 0.5 * (P + P.T)


def _cholesky_upper(A: np.ndarray) -> np.ndarray:
    """Upper factor U with U^T U = A, as filterpy's sigma points expect (numpy, cheaper than scipy)."""
    return np.linalg.cholesky(A).T


# --------------------------------------------------------------------------- parameters


def _finite(name: str, value) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = math.nan
    if isinstance(value, bool) or not math.isfinite(out):
        raise ValueError(f"predict: {name} must be a finite number, got {value!r}")
    return out


@dataclass(frozen=True)
class PoseFilterParams:
    """Noise model and gating of a pose filter (SI units; defaults match `dock_env.specs.RobotSpec`)."""

    sigma_v: float = bounded(0.005, ge=0)  # m/s, white noise of odometry v
    sigma_omega: float = bounded(0.005, ge=0)  # rad/s, white noise of odometry omega
    walk_xy: float = bounded(0.002, ge=0)  # m/sqrt(s), random walk of the cart position in R
    walk_yaw: float = bounded(math.radians(0.2), ge=0)  # rad/sqrt(s), random walk of the cart yaw in R
    sigma_xy: float = bounded(0.005, gt=0)  # m, measurement noise when the estimate has no covariance
    sigma_yaw: float = bounded(math.radians(0.5), gt=0)  # rad, idem
    gate_probability: float = bounded(0.99, gt=0, le=1)  # chi-square gate; 1.0 accepts everything
    max_rejections: int | None = bounded(10, ge=0, optional=True)  # consecutive rejections before re-initialising

    def __post_init__(self) -> None:
        validate(self)

    @property
    def gate(self) -> float:
        """The NIS threshold chi2.ppf(gate_probability, 3) (inf when gate_probability = 1)."""
        return math.inf if self.gate_probability >= 1.0 else float(chi2.ppf(self.gate_probability, 3))

    @property
    def default_measurement_covariance(self) -> np.ndarray:
        return np.diag([self.sigma_xy**2, self.sigma_xy**2, self.sigma_yaw**2])


@dataclass(frozen=True)
class UKFParams(PoseFilterParams):
    """`PoseFilterParams` plus the Merwe scaled sigma points' alpha, beta, kappa."""

    alpha: float = bounded(1.0, gt=0, le=1)
    beta: float = bounded(2.0, ge=0)
    kappa: float = bounded(0.0, gt=-3)


@dataclass(frozen=True)
class ScaleFilterParams(PoseFilterParams):
    """`PoseFilterParams` plus the odometry gain's prior and random walk (the scale filters)."""

    scale_sigma: float = bounded(0.03, gt=0)  # prior sd of the odometry gain s around 1 (worn drives: a few %)
    walk_scale: float = bounded(1e-4, ge=0)  # 1/sqrt(s), random walk of s (wear and load change slowly)


@dataclass(frozen=True)
class ScaleUKFParams(ScaleFilterParams, UKFParams):
    """`ScaleFilterParams` plus the sigma points' alpha, beta, kappa."""


def pose_process_model(params: PoseFilterParams, x: np.ndarray, v: float, omega: float, dt: float,
                       gain: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F, G (`motion_jacobians` at the true motion gain (v, omega)) and
    Q = gain^2 G diag(sigma_v^2, sigma_omega^2) G^T + dt diag(walk^2) of one 3-state odometry step at x."""
    F, G = motion_jacobians(x, gain * v, gain * omega, dt)
    Q = gain**2 * (G @ np.diag([params.sigma_v**2, params.sigma_omega**2]) @ G.T)
    Q += dt * np.diag([params.walk_xy**2, params.walk_xy**2, params.walk_yaw**2])
    return F, G, 0.5 * (Q + Q.T)


# --------------------------------------------------------------------------- filters


class PoseFilter:
    """Filter of the pose of C in R: the life cycle common to the EKF and the UKF.

    ``pose`` (Pose2D | None) and ``covariance`` (3x3 copy | None) are the current estimate, None
    until the first finite measurement. ``nis`` is y^T S^-1 y of the last `update` call's innovation
    (also when it was gated out), None after a dropout, an initialisation or `reset`.
    ``consecutive_rejections`` counts gate rejections since the last accepted measurement and
    ``reinitialisations`` the re-locks forced by ``max_rejections``. ``state`` and
    ``state_covariance`` are the whole state (the pose, then any further states) and its covariance.
    """

    params_class: type[PoseFilterParams] = PoseFilterParams
    dim_x = 3  # the state: C in R

    def __init__(self, params: PoseFilterParams | None = None, **overrides):
        if params is not None and overrides:
            raise ValueError("give either params or keyword overrides, not both")
        self.params = params if params is not None else build(self.params_class, overrides)
        if not isinstance(self.params, self.params_class):
            raise ValueError(f"params must be a {self.params_class.__name__}, got {type(self.params).__name__}")
        self._gate = self.params.gate
        self.reset()

    # -- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the state: no pose until the next finite measurement."""
        self._kf = None
        self.nis: float | None = None
        self.consecutive_rejections = 0
        self.reinitialisations = 0

    @property
    def initialized(self) -> bool:
        return self._kf is not None

    @property
    def pose(self) -> Pose2D | None:
        """Filtered pose of C in the current R, or None before the first measurement."""
        if self._kf is None:
            return None
        x = np.asarray(self._kf.x, dtype=float).ravel()
        return Pose2D(x[0], x[1], x[2])

    @property
    def covariance(self) -> np.ndarray | None:
        """The 3x3 covariance of ``pose`` (a copy), None before the first measurement."""
        return None if self._kf is None else np.array(self._kf.P, dtype=float)[:3, :3]

    @property
    def state(self) -> np.ndarray | None:
        return None if self._kf is None else np.asarray(self._kf.x, dtype=float).ravel().copy()

    @property
    def state_covariance(self) -> np.ndarray | None:
        return None if self._kf is None else np.array(self._kf.P, dtype=float)

    @property
    def odometry_gain(self) -> float:
        """True motion per unit of measured odometry: 1 for the 3-state filters."""
        return 1.0

    # -- predict / update ------------------------------------------------------------------------------
    def predict(self, v: float, omega: float, dt: float) -> None:
        """Move the state by the robot motion measured by odometry over dt (no-op before initialisation)."""
        v, omega, dt = (_finite(name, value) for name, value in (("v", v), ("omega", omega), ("dt", dt)))
        if dt <= 0:
            raise ValueError(f"predict: dt must be > 0, got {dt!r}")
        if abs(omega * dt) >= 0.5 * math.pi:
            raise ValueError(f"predict: |omega * dt| must be < pi/2 (one step), got {omega * dt!r}")
        if self._kf is None:
            return
        x = np.asarray(self._kf.x, dtype=float).ravel()
        F, Q = self.process_model(x, v, omega, dt)
        self._predict(F, Q, v, omega, dt)

    @staticmethod
    def state_transition(x: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
        """The state after one odometry step (`motion_model`)."""
        return motion_model(x, v, omega, dt)

    def process_model(self, x: np.ndarray, v: float, omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q of one odometry step at x (`pose_process_model`)."""
        F, _, Q = pose_process_model(self.params, x, v, omega, dt)
        return F, Q

    def _initial_state(self, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x and P from the first measurement: x = z, P = R."""
        return z, R

    def extrapolate(self, z: np.ndarray, R: np.ndarray, odometry) -> tuple[np.ndarray, np.ndarray]:
        """A measurement (z, R) of C in the robot frame of an earlier time, moved into the current R
        through the odometry steps ``odometry`` [(v, omega, dt), ...] taken since (oldest first):

            z <- f(z, v, omega, dt),   R <- F R F^T + Q(z, v, omega, dt)   per step.

        This is measurement extrapolation (the delayed-measurement method of propagating the
        measurement to now with the motion model): exact for the mean; it neglects the correlation
        between the odometry noise added to R and the same noise already in the predicted state, so
        with long delays it is slightly optimistic. Used by ``update(..., since=...)``. The odometry
        is scaled by ``odometry_gain`` (the scale filters' current estimate of s; 1 otherwise).
        """
        z, R = np.array(z, dtype=float), np.array(R, dtype=float)
        gain = self.odometry_gain
        for v, omega, dt in odometry:
            F, _, Q = pose_process_model(self.params, z, v, omega, dt, gain)
            z = motion_model(z, gain * v, gain * omega, dt)
            R = condition_covariance(F @ R @ F.T + Q)
        return z, R

    def update(self, measurement, covariance: np.ndarray | None = None, since=()) -> bool:
        """Fuse one estimate of C in R; True if it was used, False for a dropout or a gated outlier.

        measurement: Pose2D, CartEstimate (its covariance is used unless one is given), a sequence
        (x, y, yaw), or None. covariance: 3x3 over (x, y, yaw), or None for the default. since: the
        odometry steps [(v, omega, dt), ...] between the measurement's time and now (empty: it is
        current), through which it is first moved (`extrapolate`).
        """
        self.nis = None
        if isinstance(measurement, CartEstimate):
            if covariance is None:
                covariance = measurement.covariance
            measurement = measurement.pose
        if measurement is None:
            return False
        if isinstance(measurement, Pose2D):
            z = measurement.as_array()
        else:
            z = np.array(measurement, dtype=float)  # a copy: the yaw is wrapped in place below
            if z.shape != (3,):
                raise ValueError(f"measurement must be a Pose2D, CartEstimate, (x, y, yaw) or None; got shape "
                                 f"{z.shape}")
        R = self._measurement_covariance(covariance)
        if R is None or not np.all(np.isfinite(z)):
            return False
        if len(since):
            z, R = self.extrapolate(z, R, since)
        z[2] = _wrap(float(z[2]))
        if self._kf is None:
            self._initialise(z, R)
            return True
        saved = self._snapshot()
        y, S = self._update(z, R)
        self.nis = float(y @ np.linalg.solve(S, y))
        if self.nis <= self._gate:
            self.consecutive_rejections = 0
            return True
        self._restore(saved)
        n = self.params.max_rejections
        if n is not None and self.consecutive_rejections >= n:
            self._initialise(z, R)
            self.reinitialisations += 1
            return True
        self.consecutive_rejections += 1
        return False

    def _measurement_covariance(self, covariance) -> np.ndarray | None:
        """A validated 3x3 R, or None if it holds NaN/inf (treated as a dropout)."""
        if covariance is None:
            return self.params.default_measurement_covariance
        R = np.asarray(covariance, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f"covariance must be 3x3, got shape {R.shape}")
        if not np.all(np.isfinite(R)):
            return None
        scale = max(1.0, float(np.max(np.abs(R))))
        if np.max(np.abs(R - R.T)) > 1e-9 * scale:
            raise ValueError("covariance must be symmetric")
        R = 0.5 * (R + R.T)
        if np.min(np.linalg.eigvalsh(R)) < -1e-12 * scale:
            raise ValueError("covariance must be positive semi-definite")
        return R

    def _initialise(self, z: np.ndarray, R: np.ndarray) -> None:
        x, P = self._initial_state(z, condition_covariance(R))
        self._kf = self._new_filter(x, P)
        self.consecutive_rejections = 0

    # -- per-filter hooks -----------------------------------------------------------------------------
    def _snapshot(self) -> tuple:
        kf = self._kf
        assert kf is not None  # called only once initialised
        return np.copy(kf.x), np.copy(kf.P)

    def _restore(self, saved: tuple) -> None:
        kf = self._kf
        assert kf is not None
        kf.x, kf.P = saved

    def _new_filter(self, x: np.ndarray, P: np.ndarray):
        raise NotImplementedError

    def _predict(self, F: np.ndarray, Q: np.ndarray, v: float, omega: float, dt: float) -> None:
        raise NotImplementedError

    def _update(self, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply the update; return the innovation y (3,) and its covariance S (3x3)."""
        raise NotImplementedError


class _OdometryEKF(ExtendedKalmanFilter):
    """filterpy's EKF with a nonlinear motion model as its state prediction (u = (transition, v, omega, dt))."""

    def predict_x(self, u=0):
        transition, v, omega, dt = u
        self.x = transition(self.x.ravel(), v, omega, dt).reshape(-1, 1)


def _pose_part(x):
    """h(x): the measured part of the state, (x, y, yaw) (the whole state of the 3-state filters)."""
    return np.asarray(x, dtype=float)[:3]


class PoseEKF(PoseFilter):
    """Extended Kalman filter of C in R (filterpy `ExtendedKalmanFilter`, Joseph-form update)."""

    def _new_filter(self, x, P):
        kf = _OdometryEKF(dim_x=self.dim_x, dim_z=3)
        kf.x = x.reshape(-1, 1).copy()
        kf.P = P
        return kf

    def _predict(self, F, Q, v, omega, dt):
        kf = self._kf
        kf.F, kf.Q = F, Q
        kf.predict(u=(self.state_transition, v, omega, dt))
        kf.P = condition_covariance(kf.P)

    def _update(self, z, R):
        kf = self._kf
        H = np.eye(3, self.dim_x)
        kf.update(z.reshape(3, 1), lambda x: H, _pose_part, R=R, residual=residual)
        kf.x[2, 0] = _wrap(float(kf.x[2, 0]))
        kf.P = condition_covariance(kf.P)
        return np.asarray(kf.y, dtype=float).reshape(3), np.asarray(kf.S, dtype=float)


def _ukf_motion(x, dt, transition=motion_model, v=0.0, omega=0.0):
    return transition(x, v, omega, dt)


class PoseUKF(PoseFilter):
    """Unscented Kalman filter of C in R (filterpy `UnscentedKalmanFilter`, `MerweScaledSigmaPoints`)."""

    params_class = UKFParams

    def _new_filter(self, x, P):
        p, n = self.params, self.dim_x
        points = MerweScaledSigmaPoints(n, alpha=p.alpha, beta=p.beta, kappa=p.kappa, sqrt_method=_cholesky_upper,
                                        subtract=residual)
        kf = UnscentedKalmanFilter(dim_x=n, dim_z=3, dt=1.0, hx=_pose_part, fx=_ukf_motion, points=points,
                                   x_mean_fn=pose_mean, z_mean_fn=pose_mean, residual_x=residual,
                                   residual_z=residual, sqrt_fn=_cholesky_upper)
        kf.x = x.copy()
        kf.P = P
        return kf

    def _predict(self, F, Q, v, omega, dt):
        kf = self._kf
        kf.Q = Q
        kf.predict(dt=dt, transition=self.state_transition, v=v, omega=omega)
        kf.x[2] = _wrap(float(kf.x[2]))
        kf.P = condition_covariance(kf.P)

    def _update(self, z, R):
        kf = self._kf
        # sigma points from the current (x, P): they then include Q (filterpy 1.4.5 keeps the propagated
        # points, which do not) and are right after a rolled-back update or two updates in a row
        kf.sigmas_f = kf.points_fn.sigma_points(kf.x, kf.P)
        kf.update(z, R=R)
        kf.x[2] = _wrap(float(kf.x[2]))
        kf.P = condition_covariance(kf.P)
        return np.asarray(kf.y, dtype=float).reshape(3), np.asarray(kf.S, dtype=float)


class _OdometryGainState:
    """The scale filters' model (module docstring): state (x, y, yaw, s), s the odometry gain."""

    _kf: Any  # the filter it is mixed into holds the filterpy filter (None before the first measurement)

    dim_x = 4
    state_transition = staticmethod(scaled_motion_model)

    @property
    def odometry_gain(self) -> float:
        """The estimated odometry gain s (1, the prior mean, before the first measurement)."""
        return 1.0 if self._kf is None else float(np.ravel(self._kf.x)[3])

    def process_model(self, x, v, omega, dt):
        """F = [[F3, G3 (v, omega)^T], [0, 1]] and Q = blockdiag(Q3, walk_scale^2 dt), F3, G3, Q3 at the
        true motion s (v, omega) (`pose_process_model` with gain s)."""
        p, s = self.params, float(x[3])
        F3, G3, Q3 = pose_process_model(p, x[:3], v, omega, dt, s)
        F = np.eye(4)
        F[:3, :3] = F3
        F[:3, 3] = G3 @ np.array([v, omega])
        Q = np.zeros((4, 4))
        Q[:3, :3] = Q3
        Q[3, 3] = p.walk_scale**2 * dt
        return F, Q

    def _initial_state(self, z, R):
        """x = (z, 1), P = blockdiag(R, scale_sigma^2)."""
        P = np.zeros((4, 4))
        P[:3, :3] = R
        P[3, 3] = self.params.scale_sigma**2
        return np.append(z, 1.0), P


class ScaleEKF(_OdometryGainState, PoseEKF):
    """EKF of C in R and the odometry gain (module docstring, "Worn drives")."""

    params_class = ScaleFilterParams


class ScaleUKF(_OdometryGainState, PoseUKF):
    """UKF of C in R and the odometry gain: sigma points through the bilinear model (module docstring)."""

    params_class = ScaleUKFParams
