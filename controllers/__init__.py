"""Controllers: observation -> action, all with stable-baselines3's ``predict`` shape.

    controllers.make("pid")                       # PID pure pursuit on the raw belief
    controllers.make("pid", filter="ekf")         # ... on the EKF belief ("ukf", "ekf_scale", "ukf_scale" likewise)
    controllers.make("ppo", filter="ekf")         # the shipped PPO policy (path=... loads another)
    controllers.run_trial(env, controller, seed=0, start_offset=(0.05, 0.17))   # binds the env's specs

Every controller holds the shared belief stage (`controllers.belief.BeliefStage`) and acts on
the specs of the env it is bound to (`controllers.base`). Names live in one table
(`controllers.registry`): ``controllers.register(name, factory)`` adds one, a label
``MODULE:ATTRIBUTE`` names a factory without registering it, and ``controllers.parse_params(name,
["KEY=VALUE", ...])`` types its keywords from text.
"""

from __future__ import annotations

from controllers.belief import BeliefStage
from controllers.evaluation import TrialResult, run_trial
from controllers.pid import PIDDockingController, PIDParams
from controllers.registry import make, make_from_label, names, parse_label, parse_params, register

__all__ = ["BeliefStage", "PIDDockingController", "PIDParams", "TrialResult", "make", "make_from_label", "names",
           "parse_label", "parse_params", "register", "run_trial"]
