"""The trial conditions: the paper's protocol (V-A), a harder set and a worn-drive set, as trial
lists (`build_trials`) and as the env each trial runs in (`make_env`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import gymnasium as gym
import numpy as np

import controllers
import dock_env
from dock_env import PAPER_SCENARIOS, PAPER_START_OFFSETS, CartSpec, LidarSpec
from dock_env.localization import make_localizer, parse_localizer_params, takes_lidar
from dock_env.realism import PROFILES, realism_kwargs
from experiments.runner import env_overrides
from experiments.runner.spec import TrialSpec, check_choices, name_key, trial_seed

CONDITIONS = ("paper", "hard", "worn")
# The harder set: noisier, lossier lidars and starts up to +-100 mm / +-20 deg.
HARD_LIDAR: dict = {"range_sigma": 0.005, "range_sigma_per_m": 0.005, "dropout": 0.10}
# The worn-drive set: the harder set with a worn drive, odometry reading 3 % long (RobotSpec.odom_scale_bias,
# on top of the default per-episode error) and a motor lag of 0.15 s (assumed figures for a worn, loaded drive)
WORN_ROBOT: dict = {"odom_scale_bias": 0.03, "motor_lag": 0.15}
HARD_OFFSET_LIMITS = (0.10, math.radians(20.0))


def build_trials(localizers: Sequence[str] = ("gr", "cl"), controllers_: Sequence[str] = ("pid",),
                 scenarios: Sequence[str] = PAPER_SCENARIOS, reps: int = 3, base_seed: int = 0,
                 condition: str = "paper", starts: int | None = None,
                 controller_paths: dict[str, str] | None = None, profile: str = "ideal",
                 deskew: bool = False) -> list[TrialSpec]:
    """The trial list: scenarios x starts x reps x localizers x controllers.

    condition "paper": the paper's three start offsets (``starts`` limits them to the first n).
    condition "hard": ``starts`` (default 3) offsets drawn uniformly within HARD_OFFSET_LIMITS,
    the same for every scenario, with noisier lidars (HARD_LIDAR); condition "worn": the same
    offsets and lidars with a worn drive (WORN_ROBOT). ``controller_paths`` maps a
    learned controller's name ("ppo", "sac") to the saved policy its trials load. ``profile`` (a
    `dock_env.realism` profile) and ``deskew`` apply to every trial and leave the seeds as they are:
    the same trial under another profile faces the same scene, start and noise draws.
    """
    check_choices("localizer", localizers, dock_env.localizer_names())
    if not list(controllers_):
        raise ValueError(f"no controller given; valid: {', '.join(controllers.names())} (optionally +FILTER)")
    for label in controllers_:
        controllers.parse_label(label)
    check_choices("scenario", scenarios, dock_env.SCENARIOS)
    check_choices("condition", [condition], CONDITIONS)
    check_choices("realism profile", [profile], PROFILES)
    if not isinstance(deskew, bool):
        raise ValueError(f"deskew must be a bool, got {deskew!r}")
    if not (isinstance(reps, int) and reps >= 1):
        raise ValueError(f"reps must be an int >= 1, got {reps!r}")
    if condition == "paper":
        offsets = list(PAPER_START_OFFSETS[: starts or len(PAPER_START_OFFSETS)])
    else:
        rng = np.random.default_rng(np.random.SeedSequence(base_seed, spawn_key=(name_key("hard-starts"),)))
        y_max, yaw_max = HARD_OFFSET_LIMITS
        offsets = [(float(rng.uniform(-y_max, y_max)), float(rng.uniform(-yaw_max, yaw_max)))
                   for _ in range(starts or 3)]
    paths = dict(controller_paths or {})
    seeded = "hard" if condition == "worn" else condition  # worn trials face the hard trials' scenes and noise
    return [TrialSpec(condition, scenario, loc, ctrl, k, y, yaw, rep,
                      trial_seed(base_seed, seeded, scenario, k, rep), str(paths.get(ctrl, "")), profile, deskew)
            for scenario in scenarios for k, (y, yaw) in enumerate(offsets) for rep in range(reps)
            for loc in localizers for ctrl in controllers_]


def make_env(spec: TrialSpec):
    """The env of a trial: its scenario and localizer, the condition's lidar and drive, the trial's env
    overrides (`experiments.runner.env_overrides`), the realism profile on top. Without the navigation
    prior the localization stage keeps to the target it acquired (``track=True``,
    `dock_env.localization_stage`): a robot docks to the cart it set out for, and under incidence
    dropouts the paper's GR alone returns the identical neighbour wherever it misses the target's rails."""
    lidar = LidarSpec(**HARD_LIDAR) if spec.condition in ("hard", "worn") else LidarSpec()
    specs = env_overrides.env_kwargs(spec.env_overrides, lidar)
    lidar, task = specs.pop("lidar"), specs.pop("task")
    if spec.condition == "worn":
        specs["robot"] = replace(specs["robot"], **WORN_ROBOT)
    kwargs = {**specs, **realism_kwargs(spec.profile, lidar=lidar, task=task)}
    return gym.make(dock_env.ENV_ID, scenario=spec.scenario, localizer=trial_localizer(spec, kwargs),
                    deskew=spec.deskew, prior=spec.prior, track=True, **kwargs)


def trial_localizer(spec: TrialSpec, env_kwargs: dict):
    """The ``localizer`` argument of a trial's env: its name, or with `TrialSpec.localizer_params` the
    localizer made with them for the env's cart and lidar (as the env makes a named one)."""
    if not spec.localizer_params:
        return spec.localizer
    params = parse_localizer_params(spec.localizer, spec.localizer_params.split(";"))
    cart, lidar = env_kwargs.get("cart") or CartSpec(), env_kwargs.get("lidar")
    return make_localizer(spec.localizer, cart, lidar if lidar is not None and takes_lidar(spec.localizer) else None,
                          **params)

