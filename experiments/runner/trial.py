"""One trial run end to end (`run_one`): its env, its controller, the closed loop, and what is
kept of it: one row of ``trials.csv`` (`TRIAL_COLUMNS`) and its trajectory in the stop frame
(`TRAJECTORY_COLUMNS`). A trial's outcome depends on its `TrialSpec` alone.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict

import numpy as np
from scipy.stats import chi2

import controllers
from controllers import belief
from experiments.runner.conditions import make_env
from experiments.runner.spec import TrialSpec

TRIAL_COLUMNS = ["trial_id", "condition", "scenario", "localizer", "controller", "start_y_mm", "start_yaw_deg",
                 "rep", "seed", "success", "collided", "final_phase", "x_err_mm", "y_err_mm", "yaw_err_deg",
                 "steps", "time_to_stop_s", "est_rate", "est_y_jitter_mm", "est_yaw_jitter_deg",
                 "belief_y_jitter_mm", "belief_yaw_jitter_deg", "loc_ms_median", "profile", "deskew",
                 "start_distance_m", "variant", "prior", "belief_nees_mean", "belief_nees_within_95",
                 "belief_nis_mean", *(f"scan_{measure}_{evidence}" for evidence in ("legs", "far_ends")
                                      for measure in ("count", "nees_mean", "along_lag1"))]
# a docking trial's columns besides those (TrialSpec.docking; controllers.docking.DockingResult); times in sim s
DOCKING_COLUMNS = ["docking", "attempts", "attempt_s", "dock_time_s", "retry_cost_s", "first_success",
                   "failure_reason", "dock_state"]
NEES_95 = float(chi2.ppf(0.95, 3))  # 7.81: a consistent belief's NEES lies below it 95 % of the time
TRAJECTORY_COLUMNS = ["trial_id", "scenario", "localizer", "controller", "t_s", "x_mm", "y_mm", "yaw_deg",
                      "est_x_mm", "est_y_mm", "est_yaw_deg"]



def _consistency(nees: np.ndarray) -> dict:
    """The belief's mean NEES over the trial and the share of its steps within the chi-square (3 dof)
    95 % bound, 7.81 (0.95 for a consistent filter); NaN for a belief without a covariance."""
    finite = nees[np.isfinite(nees)]
    if not len(finite):
        return {"belief_nees_mean": float("nan"), "belief_nees_within_95": float("nan")}
    return {"belief_nees_mean": float(finite.mean()), "belief_nees_within_95": float(np.mean(finite <= NEES_95))}


def _scan_consistency(result) -> dict:
    """Per evidence class of the localizer's estimates (``legs``, ``far_ends``: what fixed the
    along-rail position, `controllers.evaluation.TrialResult.estimate_evidence`): how many were
    delivered, their mean NEES against the truth at their scan's stamp (`TrialResult.scan_nees`;
    NaN without a covariance) and the lag-1 autocorrelation of their along-rail error e (in C's
    axis), r1 = sum e_k e_k+1 / sqrt(sum e_k^2 sum e_k+1^2) over consecutive estimates of that
    class, taken about 0 rather than the trial's mean, so a bias that lasts the approach counts as
    correlation (NaN with fewer than 3 pairs). And the belief's mean NIS (NaN without a filter)."""
    errors, nees = result.scan_errors, result.scan_nees
    yaw = result.truth_at(result.estimate_stamps)[:, 2]
    along = np.cos(yaw) * errors[:, 0] + np.sin(yaw) * errors[:, 1]
    nis = result.belief_nis[np.isfinite(result.belief_nis)]
    out = {"belief_nis_mean": float(nis.mean()) if len(nis) else float("nan")}
    for evidence in ("legs", "far_ends"):
        mine = (result.estimate_evidence == evidence) & np.isfinite(along)
        finite = nees[mine & np.isfinite(nees)]
        e = along[mine]
        pairs = len(e) - 1
        r1 = (float(np.sum(e[:-1] * e[1:]) / math.sqrt(np.sum(e[:-1] ** 2) * np.sum(e[1:] ** 2)))
              if pairs >= 3 and np.sum(e[:-1] ** 2) > 0 and np.sum(e[1:] ** 2) > 0 else float("nan"))
        out |= {f"scan_count_{evidence}": int(mine.sum()),
                f"scan_nees_mean_{evidence}": float(finite.mean()) if len(finite) else float("nan"),
                f"scan_along_lag1_{evidence}": r1}
    return out


def _jitter(errors: np.ndarray) -> float:
    finite = errors[np.isfinite(errors)]
    return float(np.std(finite)) if len(finite) > 1 else float("nan")


def run_one(spec: TrialSpec) -> dict:
    """Run one trial; return its CSV row and its trajectory (true pose in S, estimate in S)."""
    env = make_env(spec)
    params = {"path": spec.controller_path} if spec.controller_path else {}
    controller = controllers.make_from_label(spec.controller, **params)
    offset = (spec.start_y, spec.start_yaw)
    docking = None
    if spec.docking:
        from controllers.docking import DockingBehaviour, make_params, run_docking

        docking = run_docking(env, DockingBehaviour(controller, make_params(spec.docking)), seed=spec.seed,
                              start_offset=offset, start_distance=spec.start_distance)
        result = docking.trial
    else:
        result = controllers.run_trial(env, controller, seed=spec.seed, start_offset=offset,
                                       start_distance=spec.start_distance)
    env.close()
    x_err, y_err, yaw_err = result.stop_errors
    est_err, belief_err = result.estimate_errors, result.belief_errors
    finite_ms = result.loc_ms[1:][result.loc_ms[1:] > 0]
    row = {
        "trial_id": spec.trial_id, "condition": spec.condition, "scenario": spec.scenario,
        "localizer": spec.localizer_label, "controller": spec.controller_label,
        "start_y_mm": round(spec.start_y * 1000, 6), "start_yaw_deg": round(math.degrees(spec.start_yaw), 6),
        "rep": spec.rep, "seed": spec.seed, "success": result.success, "collided": result.collided,
        "final_phase": result.final_phase, "x_err_mm": x_err * 1000, "y_err_mm": y_err * 1000,
        "yaw_err_deg": math.degrees(yaw_err), "steps": result.steps,
        "time_to_stop_s": result.steps * env.unwrapped.dt if result.terminated else float("nan"),
        "est_rate": float(np.mean(np.isfinite(result.raw_estimates[:, 0]))),
        "est_y_jitter_mm": _jitter(est_err[:, 1]) * 1000, "est_yaw_jitter_deg": math.degrees(_jitter(est_err[:, 2])),
        "belief_y_jitter_mm": _jitter(belief_err[:, 1]) * 1000,
        "belief_yaw_jitter_deg": math.degrees(_jitter(belief_err[:, 2])),
        "loc_ms_median": float(np.median(finite_ms)) if len(finite_ms) else 0.0,
        "profile": spec.profile, "deskew": spec.deskew, "start_distance_m": spec.start_distance,
        "variant": spec.variant, "prior": spec.prior, **_consistency(result.belief_nees),
        **_scan_consistency(result),
    }
    if docking is not None:
        row |= docking_columns(spec.docking, docking)
    estimate_in_s = _estimates_in_stop(result.raw_estimates, env.unwrapped.task.stop_distance)
    trajectory = {
        "t_s": result.times.tolist(), "x_mm": (result.truth_in_stop[:, 0] * 1000).tolist(),
        "y_mm": (result.truth_in_stop[:, 1] * 1000).tolist(),
        "yaw_deg": np.degrees(result.truth_in_stop[:, 2]).tolist(),
        "est_x_mm": (estimate_in_s[:, 0] * 1000).tolist(), "est_y_mm": (estimate_in_s[:, 1] * 1000).tolist(),
        "est_yaw_deg": np.degrees(estimate_in_s[:, 2]).tolist(),
    }
    return {"spec": asdict(spec), "row": row, "trajectory": trajectory}


def docking_columns(text: str, docking) -> dict:
    """The `DOCKING_COLUMNS` of a `controllers.docking.DockingResult` run with parameters ``text``:
    ``attempt_s`` joins each attempt's duration (detection to its end) with ';', ``retry_cost_s`` is
    the mean time from one attempt's end to the next one's (back out, detect, approach; NaN without a
    retry), ``dock_time_s`` the time from the start to done or failed."""
    ends = [a.end_s for a in docking.attempts]
    gaps = np.diff(ends)
    return {"docking": text, "attempts": len(docking.attempts),
            "attempt_s": ";".join(f"{a.end_s - a.start_s:.1f}" for a in docking.attempts),
            "dock_time_s": docking.time_s, "retry_cost_s": float(np.mean(gaps)) if len(gaps) else float("nan"),
            "first_success": docking.first_success, "failure_reason": docking.failure_reason,
            "dock_state": docking.trial.final_phase}


def _estimates_in_stop(cart_in_robot: np.ndarray, stop_distance: float) -> np.ndarray:
    """Robot pose in S (``stop_distance`` before the pin) implied by each C-in-R estimate (NaN rows stay NaN)."""
    out = np.full_like(cart_in_robot, np.nan)
    for i, (x, y, yaw) in enumerate(cart_in_robot):
        if np.isfinite(x):
            out[i] = belief.robot_in_stop((float(x), float(y), float(yaw)), stop_distance)
    return out


def init_worker() -> None:
    """Set up a worker process of the trial pool: one torch thread (the pool is the parallelism).

    A forked worker that inherits a parent's torch thread pool can hang at its first parallel
    torch operation (GNU OpenMP is not fork-safe), so the worker limits torch to one thread
    before any: through torch itself if the parent had imported it, else through OMP_NUM_THREADS
    for a later import. Both change this worker process only.
    """
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")


