"""One closed-loop trial of any controller with ``predict`` (PID, filtered PID, SB3 policies)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dock_env.geometry import Pose2D, inverse
from dock_env.localization_stage import localization_stage

_NAN_POSE = (np.nan, np.nan, np.nan)
_NAN_COVARIANCE = np.full((3, 3), np.nan)


def _row(pose: Pose2D | None) -> tuple[float, float, float]:
    return _NAN_POSE if pose is None else (pose.x, pose.y, pose.yaw)


@dataclass(frozen=True, eq=False)
class TrialResult:
    """What one docking attempt produced; poses are (x m, y m, yaw rad) rows, one per observation.

    ``truth_in_stop``: the true robot pose in S. ``truth_cart`` / ``raw_estimates`` /
    ``beliefs``: true, localizer-estimated (NaN: none) and controller-believed (NaN: none, or a
    controller without a ``belief``) pose of C in R. ``stop_errors``: the env's last
    ``info["stop_errors"]``, the robot in S where its drive to S ended (its stop at S, in pin mode
    ``TaskSpec(dock_to_pin=True)`` the first one; or the step a collision, leaving the area or the
    env's timeout ended the episode); NaN when the trial was cut before that (``max_steps``, or a
    TimeLimit shorter than the task's). ``pin_errors``: the robot in C at the end. ``loc_ms``: the
    localizer's measured wall time per observation, ms (the stage's ``last_loc_ms``; 0 without a
    new scan or for the oracle). ``belief_covariances``: the controller's ``belief_covariance``
    (3x3 per observation; NaN: none, as for raw beliefs and controllers without one).
    ``estimate_stamps`` / ``estimate_covariances`` / ``estimate_evidence``: the delivered
    estimate's scan stamp (sim s; its pose is C in R at that time), its covariance (3x3) and what
    fixed its along-rail position (GR's ``debug["refine"]["evidence"]``: ``"legs"`` or
    ``"far_ends"``; ``""`` when the localizer does not say), NaN / ``""`` without an estimate.
    ``belief_nis``: the controller's ``belief_nis`` (the NIS of the update its belief made at that
    observation; NaN without one).
    """

    success: bool
    collided: bool
    terminated: bool
    steps: int
    final_phase: str
    stop_errors: tuple[float, float, float]
    pin_errors: tuple[float, float, float]
    times: np.ndarray
    truth_in_stop: np.ndarray
    truth_cart: np.ndarray
    raw_estimates: np.ndarray
    beliefs: np.ndarray
    actions: np.ndarray
    loc_ms: np.ndarray
    belief_covariances: np.ndarray
    estimate_stamps: np.ndarray
    estimate_covariances: np.ndarray
    estimate_evidence: np.ndarray
    belief_nis: np.ndarray

    def truth_at(self, stamps: np.ndarray) -> np.ndarray:
        """The true pose of C in R at sim times ``stamps`` (NaN rows for NaN stamps): R's pose in C
        (the inverse of ``truth_cart``) linearly interpolated between observations, then inverted
        (exact for straight steps; a step turning by dyaw errs by about step length x dyaw / 8)."""
        robot = np.array([_row(inverse(Pose2D(*row))) for row in self.truth_cart])
        robot[:, 2] = np.unwrap(robot[:, 2])
        stamps = np.asarray(stamps, dtype=float)
        out = np.full((len(stamps), 3), np.nan)
        finite = np.isfinite(stamps)
        if not finite.any():
            return out
        at = np.column_stack([np.interp(stamps[finite], self.times, robot[:, i]) for i in range(3)])
        out[finite] = [_row(inverse(Pose2D(*row))) for row in at]
        return out

    @property
    def scan_errors(self) -> np.ndarray:
        """Each delivered estimate minus the truth at its scan's stamp (NaN where none), yaw wrapped:
        the localizer's own error, whatever the latency and the sweep (``estimate_errors`` compares
        with the truth at delivery)."""
        return _pose_difference(self.raw_estimates, self.truth_at(self.estimate_stamps))

    @property
    def scan_nees(self) -> np.ndarray:
        """e^T Sigma^-1 e per delivered estimate, e its `scan_errors` row and Sigma the localizer's
        covariance (NaN without either): chi-square with 3 degrees of freedom if Sigma is honest."""
        return _quadratic_forms(self.scan_errors, self.estimate_covariances)

    @property
    def estimate_errors(self) -> np.ndarray:
        """raw estimate minus truth per step (NaN where no estimate), yaw wrapped."""
        return _pose_difference(self.raw_estimates, self.truth_cart)

    @property
    def belief_errors(self) -> np.ndarray:
        return _pose_difference(self.beliefs, self.truth_cart)

    @property
    def belief_nees(self) -> np.ndarray:
        """e^T P^-1 e per observation, e the belief's error and P its covariance (NaN without either):
        chi-square with 3 degrees of freedom for a consistent filter."""
        return _quadratic_forms(self.belief_errors, self.belief_covariances)


def _quadratic_forms(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """e_k^T P_k^-1 e_k per row (NaN where e_k or P_k is not finite)."""
    out = np.full(len(errors), np.nan)
    for k in np.flatnonzero(np.isfinite(errors).all(axis=1) & np.isfinite(covariances).all(axis=(1, 2))):
        out[k] = float(errors[k] @ np.linalg.solve(covariances[k], errors[k]))
    return out


def _pose_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    diff = a - b
    diff[:, 2] = (diff[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return diff


def run_trial(env, controller, seed: int, start_offset=None, max_steps: int | None = None,
              start_distance: float | None = None) -> TrialResult:
    """Bind ``controller`` to ``env`` (its ``bind(env)``, if it has one: SB3 models do not), reset
    ``env`` with ``seed`` (and ``start_offset`` = (y m, yaw rad), ``start_distance`` m if given) and
    run ``controller`` until the episode ends (or ``max_steps``). A controller that observes the env
    through a wrapper of its own (``controller.wrap_env(env)``, e.g. the scan policy's
    `dock_env.scan_observation.ScanObservation`) runs in that wrapper; ``info`` is the env's either way.
    ``env`` must hold a `dock_env.LocalizationStage` (as ``gym.make`` builds it), else ValueError."""
    if hasattr(controller, "wrap_env"):
        env = controller.wrap_env(env)
    stage = localization_stage(env)
    if hasattr(controller, "bind"):
        controller.bind(env)
    elif hasattr(controller, "reset"):
        controller.reset()
    given = {"start_offset": start_offset, "start_distance": start_distance}
    options = {key: value for key, value in given.items() if value is not None} or None
    obs, info = env.reset(seed=seed, options=options)
    recorder = TrialRecorder(stage, env.unwrapped.dt)
    recorder.record(info)
    terminated = truncated = False
    episode_start = True
    while not (terminated or truncated) and (max_steps is None or len(recorder.actions) < max_steps):
        action, _ = controller.predict(obs, state=None, episode_start=np.array([episode_start]),
                                       deterministic=True)
        episode_start = False
        recorder.act(controller, action)
        obs, _, terminated, truncated, info = env.step(action)
        recorder.record(info)
    return recorder.result(info, success=bool(info["is_success"]), collided=bool(info["collision"]),
                           terminated=bool(terminated), final_phase=str(info["phase"]),
                           stop_errors=_row(info["stop_errors"]))


class TrialRecorder:
    """What a closed loop keeps of each step, for its `TrialResult`: ``record(info)`` after the reset
    and after every step, ``act(controller, action)`` before each step (the controller's ``belief``,
    if it has one, and the action); ``result(...)`` at the end."""

    def __init__(self, stage, dt: float):
        self.stage, self.dt = stage, dt
        self.truth: list = []
        self.cart: list = []
        self.raw: list = []
        self.loc_ms: list = []
        self.beliefs: list = []
        self.covariances: list = []
        self.actions: list = []
        self.stamps: list = []
        self.estimate_covariances: list = []
        self.evidence: list = []
        self.nis: list = []

    def record(self, info) -> None:
        self.truth.append(_row(info["truth"]))
        self.cart.append(_row(info["truth_cart"]))
        estimate = info["estimate"]
        self.raw.append(_row(estimate.pose if estimate is not None else None))
        self.loc_ms.append(self.stage.last_loc_ms)
        stamp = None if estimate is None else (info["time"] if estimate.stamp is None else estimate.stamp)
        self.stamps.append(np.nan if stamp is None else float(stamp))
        covariance = None if estimate is None else estimate.covariance
        self.estimate_covariances.append(_NAN_COVARIANCE if covariance is None else np.asarray(covariance, float))
        refine = {} if estimate is None else estimate.debug.get("refine") or {}
        self.evidence.append(str(refine.get("evidence", "")))

    def act(self, controller, action) -> None:
        self.beliefs.append(_row(getattr(controller, "belief", None)))
        covariance = getattr(controller, "belief_covariance", None)
        self.covariances.append(_NAN_COVARIANCE if covariance is None else np.asarray(covariance, dtype=float))
        self.actions.append(np.asarray(action, dtype=float).reshape(2))
        nis = getattr(controller, "belief_nis", None)
        self.nis.append(np.nan if nis is None else float(nis))

    def result(self, info, success: bool, collided: bool, terminated: bool, final_phase: str,
               stop_errors: tuple[float, float, float]) -> TrialResult:
        """The `TrialResult` of the steps recorded; ``info``: the last step's."""
        steps = len(self.actions)
        beliefs = [*self.beliefs, self.beliefs[-1] if self.beliefs else _NAN_POSE]
        covariances = [*self.covariances, self.covariances[-1] if self.covariances else _NAN_COVARIANCE]
        return TrialResult(
            success=success, collided=collided, terminated=terminated, steps=steps, final_phase=final_phase,
            stop_errors=stop_errors, pin_errors=_row(info["pin_errors"]), times=np.arange(steps + 1) * self.dt,
            truth_in_stop=np.array(self.truth), truth_cart=np.array(self.cart), raw_estimates=np.array(self.raw),
            beliefs=np.array(beliefs), actions=np.array(self.actions).reshape(-1, 2), loc_ms=np.array(self.loc_ms),
            belief_covariances=np.array(covariances).reshape(-1, 3, 3), estimate_stamps=np.array(self.stamps),
            estimate_covariances=np.array(self.estimate_covariances).reshape(-1, 3, 3),
            estimate_evidence=np.array(self.evidence, dtype=str),
            belief_nis=np.array([*self.nis, np.nan]))
