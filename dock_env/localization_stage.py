"""The localization stage: the env's sensing in, the cart estimate out, on the sim's clock.

    env (scene, pymunk, robot, lidars) --scan, odometry, time--> LocalizationStage --estimate--> agent

`CartDockEnv` senses: it casts the lidar scan (``env.scan``, computed on first read), measures
odometry and reports the truth and the sim time in ``info``. It never localizes: its 'estimate'
observation leaves the estimate fields empty (est_valid = 0). This wrapper runs a localizer on
the scans (the oracle reads ``info["truth_cart"]`` instead and draws its noise from the env's
``np_random``, as before the split), writes the estimate into the observation (fields 0-4 of the
'estimate' vector, and ``est_age`` in CartDock-v1; also inside the goal Dict) and adds to ``info``:

| key        | value                                                                          |
|------------|--------------------------------------------------------------------------------|
| estimate   | the CartEstimate delivered this step (frame C in frame R at ``stamp``) or None |
| prior      | with ``prior=True``: the PosePrior handed to the localizer this step, or None  |

Everything in ``info`` follows from the seed and the actions, so a seeded run reproduces it.
The localizer's measured wall time does not, so it stays out of ``info``: it is the stage's
``last_loc_ms`` (ms on the scan of the latest reset or step; 0 for the oracle, no localizer, or
a step without a new scan), which the evaluation loop (`controllers.evaluation.run_trial`) reads
through `localization_stage`, the function that finds the stage among an env's wrappers.

## The prior (``prior=True``)
A real robot knows roughly where the cart is before it looks: navigation hands over an expected
pose (``info["navigation_prior"]`` at reset). With ``prior=True`` the stage keeps a prior of C in
R and passes it to localizers whose ``estimate`` takes a ``prior`` keyword (others are called as
before): at reset the navigation prior; after each estimate that estimate with covariance
``TRACK_SIGMA``^2 (the prior only has to tell carts apart, not to be precise); between estimates
it is carried by the step's odometry, T <- inverse(Delta) T, with its covariance grown by
``dt * PRIOR_WALK``^2 per step. Without ``prior=True`` every localizer runs as the paper's, on
each scan alone, unless ``track=True`` (below).

## The track (``track=True``, without the prior; every trial of a study runs with it)
Without a navigation prior the stage can still know where the cart it has seen should be: the
same tracked prior, started from its first estimate instead of navigation's pose. A localizer that
returns one cart per scan (the paper's GR takes the best-matching rail pair) returns the
neighbour's when the target's rails are too sparse to form a pair (incidence dropouts) and the
neighbour's are not; a robot steering by that estimate turns towards the neighbour. So:
- **acquisition**: before the first estimate is taken, an estimate counts only if the robot stands
  in front of that cart, as every docking start does (`dock_env.scenarios`): R's origin within
  ``half_width`` of the rails' centre line in C and R facing the mouth (|yaw of R in C| < 90 deg).
  The identical neighbour 0.82 m aside fails it;
- **the gate**: after it, an estimate is delivered only if its d^2 against the tracked prior is at
  most ``TRACK_GATE`` (the 0.999 quantile of chi-square(3)); one outside it is dropped, a missing
  estimate as far as the agent can tell;
- **recognition on the track**: when the estimate is missing or dropped and the localizer takes a
  ``prior`` keyword, it is asked once more with the tracked prior, which makes it choose among
  every candidate the one on the track (`localizers.gr.candidates`).
Where the localizer's own estimate stays on the track (every scan of ideal sensing) the stage
delivers what it would without the track.

A localizer given by name is made for the env's cart and, if its factory takes a ``lidar``
keyword (GR does: `localizers.gr.sensor`), for the env's `LidarSpec`, so its sensor-bound
parameters follow the lidar the env simulates.

## Timing (all in sim time; the measured wall time, ``last_loc_ms``, is kept aside, never used)
- **Scans.** With an instantaneous lidar (``LidarSpec.scan_period = 0``) every control step has a
  new scan. A rotating lidar completes a scan every ``scan_period``; a control step localizes the
  newest scan completed during it, if any (a 10 Hz lidar with 5 Hz control localizes every other
  scan: the stack works on the newest data; with 20 Hz control every other step has no new scan).
- **Stamps.** An estimate is stamped with its scan's stamp (the first beam's time, ROS's
  ``header.stamp``; its points are in R at that time), or, with ``deskew=True``, with the time the
  scan completed: its points are first moved into R at that time by `dock_env.deskew.deskew` with
  the odometry twist of the step (constant velocity over the scan).
- **The sweep's covariance.** A timed scan's estimate has its covariance grown by what the sweep
  leaves in it (`dock_env.sweep_covariance`): without de-skew the motion over the sweep, with it
  the odometry's error over the sweep (the drive's noise, `RobotSpec`); the localizer cannot
  know either. The pose is left as the localizer made it.
- **Latency.** An estimate computed at step time t is delivered at the first step at or after
  ``t + latency`` (the localizer's compute time, e.g. the paper's 155 ms for GR); when several
  are due, the newest is delivered and older ones are dropped. ``est_age`` = now - stamp.

With the defaults (instantaneous lidar, ``latency=0``, ``deskew=False``) every step delivers the
estimate of its own scan, stamped with that step's time: what CartDock-v0 has always done.

## Front end
How a scan becomes the localizer's points is the ``front_end``: a callable
``front_end(scan, odometry, now, deskew) -> (points, stamp)``. The default, `driver_points`, takes
the driver's points as above; another one may rebuild them from what a robot would publish (e.g.
float32 ``LaserScan`` messages, so a recorded bag replays to the same estimates).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dock_env.deskew import deskew as deskew_points
from dock_env.geometry import compose, inverse
from dock_env.lidar import LidarScan
from dock_env.localization import CartEstimate, PosePrior, resolve_localizer
from dock_env.robot import odometry_displacement
from dock_env.specs import CartSpec, LidarSpec, RobotSpec
from dock_env.sweep_covariance import sweep_covariance, twist_covariance

_EPS = 1e-9  # s: sim-time comparisons

FrontEnd = Callable[..., tuple[np.ndarray, float]]


def scan_completed(now: float, last_time: float, scan_period: float) -> bool:
    """A scan completed in (last_time, now]: always for an instantaneous lidar (scan_period 0) or the
    first step (last_time -inf), else when now passed a multiple of scan_period."""
    if scan_period <= 0 or last_time == -math.inf:
        return True
    return math.floor(now / scan_period + _EPS) > math.floor(last_time / scan_period + _EPS)


def driver_points(scan, odometry: tuple[float, float], now: float, deskew: bool) -> tuple[np.ndarray, float]:
    """The driver's points of ``scan`` (frame R at its stamp; an instantaneous scan is stamped ``now``),
    moved into R at ``now`` by `dock_env.deskew` with the step's odometry twist when ``deskew`` and the
    scan is timed (then stamped ``now``)."""
    points, stamp = scan.points, (scan.stamp if scan.scan_time > 0 else now)
    if deskew and scan.scan_time > 0 and len(points):
        points = deskew_points(points, scan.point_times, odometry, reference_time=now - scan.stamp)
        stamp = now
    return points, stamp


class SensingEnv(Protocol):
    """What the stage reads from the env it wraps (`dock_env.env.CartDockEnv`) and what it sets there."""

    cart: CartSpec
    lidar_spec: LidarSpec
    robot: RobotSpec
    estimate_space: spaces.Box
    observation_mode: str
    estimate_age: bool
    render_in_step: bool
    shown_estimate: CartEstimate | None
    dt: float

    @property
    def scan(self) -> LidarScan: ...


class LocalizationStage(gym.Wrapper):
    """Wrap a `CartDockEnv` with a localizer (a registered name, an object, "oracle" or None), a
    localizer ``latency`` (s, >= 0), optional ``deskew`` of rotating scans by odometry, the
    ``front_end`` that turns a scan into points (default `driver_points`), the navigation ``prior``
    and, without it, the ``track`` (module docstring).

    ``last_loc_ms``: the localizer's wall time on the scan of the latest reset or step, ms (0 for
    the oracle, no localizer, or a step without a new scan); measured, so never in ``info``."""

    TRACK_SIGMA = np.array([0.03, 0.03, math.radians(3.0)])  # m, m, rad: the prior after an estimate
    PRIOR_WALK = np.array([0.05, 0.05, math.radians(5.0)])  # per sqrt(s): growth between estimates
    TRACK_GATE = 16.266  # d^2 of an estimate the track keeps: chi-square(3)'s 0.999 quantile

    def __init__(self, env: gym.Env, localizer="oracle", latency: float = 0.0, deskew: bool = False,
                 prior: bool = False, front_end: FrontEnd = driver_points, track: bool = False):
        super().__init__(env)
        base = self.sensing
        if not (isinstance(latency, int | float) and not isinstance(latency, bool) and math.isfinite(latency)
                and latency >= 0):
            raise ValueError(f"LocalizationStage.latency must be a number of seconds >= 0, got {latency!r}")
        for name, flag in (("deskew", deskew), ("prior", prior), ("track", track)):
            if not isinstance(flag, bool):
                raise ValueError(f"LocalizationStage.{name} must be a bool, got {flag!r}")
        if not callable(front_end):
            raise ValueError(f"LocalizationStage.front_end must be callable, got {front_end!r}")
        self.front_end = front_end
        self.localizer = resolve_localizer(localizer, base.cart, base.lidar_spec)
        self.latency, self.deskew = float(latency), deskew
        estimate_fn = getattr(self.localizer, "estimate", None)
        takes_prior = estimate_fn is not None and "prior" in inspect.signature(estimate_fn).parameters
        self.use_prior = prior and takes_prior
        self.tracks = track and not self.use_prior and self.localizer is not None \
            and not getattr(self.localizer, "uses_truth", False)
        self._asks_on_track = self.tracks and takes_prior
        self.prior: PosePrior | None = None
        self.scan_period = float(base.lidar_spec.scan_period)
        self.estimate: CartEstimate | None = None
        self._bounds = base.estimate_space.low[:5], base.estimate_space.high[:5]
        self._writes_estimate = base.observation_mode != "scan"  # 'scan' observes ranges only
        self._writes_age = self._writes_estimate and base.estimate_age
        self._pending: deque[tuple[float, CartEstimate]] = deque()
        self._last_time = -math.inf
        self.last_loc_ms = 0.0
        base.render_in_step = False  # this stage renders once its estimate is known

    @property
    def sensing(self) -> SensingEnv:
        """The wrapped CartDock env (``unwrapped``), as the stage sees it."""
        return cast(SensingEnv, self.env.unwrapped)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.localizer is not None and hasattr(self.localizer, "reset"):
            self.localizer.reset()
        self._pending.clear()
        self._last_time = -math.inf
        self.prior = info.get("navigation_prior") if self.use_prior else None
        return self._localize(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.prior is not None:
            self.prior = self._carried(self.prior, *info["odometry"], self.sensing.dt)
        obs, info = self._localize(obs, info)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------------------ the clock
    def _localize(self, obs, info: dict):
        now = float(info["time"])
        loc_ms, handed = 0.0, self.prior
        if scan_completed(now, self._last_time, self.scan_period):
            estimate, loc_ms = self._run_localizer(info, now)
            if estimate is not None:
                self._pending.append((now + self.latency, estimate))
        self._last_time = now
        estimate = self._deliver(now)
        self.estimate, self.last_loc_ms = estimate, loc_ms
        self.sensing.shown_estimate = estimate
        info["estimate"] = estimate
        if self.use_prior:
            info["prior"] = handed
        if estimate is not None and self._writes_estimate:
            vector = obs["observation"] if isinstance(obs, dict) else obs
            p = estimate.pose
            fields = np.array([1.0, p.x, p.y, math.cos(p.yaw), math.sin(p.yaw)], dtype=np.float32)
            vector[:5] = np.clip(fields, *self._bounds)
            if self._writes_age:
                age = now - (now if estimate.stamp is None else estimate.stamp)
                vector[7] = min(max(age, 0.0), float(self.sensing.estimate_space.high[7]))
        return obs, info

    def _deliver(self, now: float) -> CartEstimate | None:
        """The newest pending estimate due by ``now`` (older due ones are dropped), or None."""
        due = None
        while self._pending and self._pending[0][0] <= now + _EPS:
            due = self._pending.popleft()[1]
        return due

    # --------------------------------------------------------------------------- the localizer
    def _run_localizer(self, info: dict, now: float) -> tuple[CartEstimate | None, float]:
        localizer = self.localizer
        if localizer is None:
            return None, 0.0
        if getattr(localizer, "uses_truth", False):
            return _stamped(localizer.estimate_from_truth(info["truth_cart"], self.np_random), now), 0.0
        points, stamp = self.front_end(self.sensing.scan, info["odometry"], now, self.deskew)
        start = time.perf_counter()
        estimate = localizer.estimate(points, prior=self.prior) if self.use_prior else localizer.estimate(points)
        estimate = estimate if isinstance(estimate, CartEstimate) else None
        if self.tracks:
            estimate = self._on_track(estimate, points)
        loc_ms = (time.perf_counter() - start) * 1000.0
        estimate = self._with_sweep(estimate, info["odometry"], now)
        if (self.use_prior or self.tracks) and estimate is not None:
            self.prior = PosePrior(estimate.pose, np.diag(self.TRACK_SIGMA**2))
        return _stamped(estimate, stamp), loc_ms

    def _with_sweep(self, estimate: CartEstimate | None, odometry, now: float) -> CartEstimate | None:
        """``estimate`` with its covariance grown by what the sweep of a timed scan leaves in it
        (`dock_env.sweep_covariance`: the whole motion without de-skew, odometry's error with it);
        unchanged for an instantaneous scan or an estimate without a covariance."""
        scan = self.sensing.scan
        if estimate is None or estimate.covariance is None or scan.scan_time <= 0 or not len(scan.points):
            return estimate
        v, omega = odometry
        reference = now - scan.stamp if self.deskew else 0.0
        grown = estimate.covariance + sweep_covariance(
            scan.points, scan.point_times, reference, estimate.pose, self.sensing.cart,
            twist_covariance(v, omega, self.deskew, self.sensing.robot))
        return dataclasses.replace(estimate, covariance=grown)

    def _on_track(self, estimate: CartEstimate | None, points: np.ndarray) -> CartEstimate | None:
        """The estimate the track keeps (module docstring, "The track"): before the first one, ``estimate``
        if the robot stands in front of its cart; after it, ``estimate`` if inside the gate, else the
        localizer's estimate with the tracked prior (when it takes one), else None."""
        if self.prior is None:
            return estimate if estimate is not None and self._in_front(estimate) else None
        if estimate is not None and self.prior.mahalanobis2(estimate.pose) <= self.TRACK_GATE:
            return estimate
        if not self._asks_on_track:
            return None
        tracked = self.localizer.estimate(points, prior=self.prior)
        return tracked if isinstance(tracked, CartEstimate) else None

    def _in_front(self, estimate: CartEstimate) -> bool:
        """R's origin within ``half_width`` of the estimated cart's rails' centre line, facing its mouth."""
        robot = inverse(estimate.pose)  # R in C
        cart = self.sensing.cart
        return abs(robot.y + cart.goal_offset[1]) <= cart.half_width and abs(robot.yaw) < math.pi / 2

    def _carried(self, prior: PosePrior, v: float, omega: float, dt: float) -> PosePrior:
        """The prior in the robot's next frame: inverse(Delta) T_R_C, covariance + dt PRIOR_WALK^2."""
        pose = compose(inverse(odometry_displacement(v, omega, dt)), prior.pose)
        return PosePrior(pose, prior.covariance + dt * np.diag(self.PRIOR_WALK**2))


def localization_stage(env: gym.Env) -> LocalizationStage:
    """The `LocalizationStage` that is ``env`` or one of the wrappers inside it (``gym.make`` puts
    every CartDock env in one; wrappers such as `dock_env.scan_observation.ScanObservation` may sit
    on top); ValueError when there is none (e.g. a bare `dock_env.env.CartDockEnv`)."""
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, LocalizationStage):
            return inner
        inner = inner.env
    raise ValueError(f"{env} has no LocalizationStage among its wrappers; make it with "
                     "gym.make('CartDock-v2', localizer=...) or wrap it in dock_env.LocalizationStage")


def _stamped(estimate: CartEstimate | None, stamp: float) -> CartEstimate | None:
    if estimate is None or estimate.stamp is not None:
        return estimate
    return CartEstimate(estimate.pose, estimate.covariance, estimate.debug, stamp)
