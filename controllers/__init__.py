"""Controllers: observation -> action, all with stable-baselines3's ``predict`` shape.

``controllers.make("pid")``, ``make("pid", filter="ekf" | "ukf")``, and the learned policies
``make("ppo")`` / ``make("sac")`` (the policy shipped with the package, or ``path=...``).
"""

from __future__ import annotations

from dataclasses import fields

from controllers.evaluation import TrialResult, run_trial
from controllers.pid import PIDDockingController, PIDParams

CONTROLLERS = ("pid", "ppo", "sac")


def make(name: str, **params):
    """Build a controller by name; PID keyword arguments are PIDParams fields plus ``filter``;
    "ppo"/"sac" take ``path`` (default: the shipped policy), ``torch_threads`` and ``device``."""
    if name == "pid":
        filter_name = params.pop("filter", None)
        filter_params = params.pop("filter_params", {})
        valid = {f.name for f in fields(PIDParams)}
        unknown = sorted(set(params) - valid)
        if unknown:
            raise ValueError(f"unknown PID parameter(s) {unknown}; valid: {sorted(valid)} plus filter, filter_params")
        return PIDDockingController(PIDParams(**params), filter=filter_name, **filter_params)
    if name in ("ppo", "sac"):
        from controllers.learned import load_learned

        return load_learned(name, **params)
    raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")


__all__ = ["CONTROLLERS", "PIDDockingController", "PIDParams", "TrialResult", "make", "run_trial"]
