"""Per-episode domain randomisation of the training envs: ranges of spec fields, drawn at every reset.

A range is written ``TARGET.FIELD=LOW:HIGH`` (``cartdock train --randomize``, `TrainConfig.randomize`):

| target          | fields                                                               | applied as          |
|-----------------|----------------------------------------------------------------------|---------------------|
| ``robot``       | numeric `RobotSpec` fields but the body and speed limits: mass,       | reset option robot  |
|                 | accel_max, alpha_max, motor_lag, odom_scale_sigma, odom_v_sigma, ...  |                     |
| ``lidar``       | numeric `LidarSpec` fields but range_max: range_sigma, dropout,       | reset option lidar  |
|                 | n_beams (angular resolution 2 pi / n_beams), mount_sigma_xy, ...       |                     |
| ``episode``     | ``start_distance`` (m, robot centre to the mouth); ``latency`` (s,    | reset option;       |
|                 | the localizer's delay, as the realism profiles' 155 ms)               | the stage's latency |
| ``task``        | ``control_dt`` (s): the control period, drawn on the grid of the      | the env of that     |
|                 | 20 ms physics step (0.1 s = 5 sub-steps, the paper's 0.2 s = 10)      | period (see below)  |

Each episode draws every range uniformly, an int field as an integer in [LOW, HIGH], from a
generator of its own (spawned from the env's reset seed after the scenario and start streams, so
turning randomisation on or off shifts no other draw, and the same seed gives the same episodes).
Scenes are randomised by the scenario mix (`TrainConfig.scenarios`: the ``random`` family draws
clutter, walls and a decoy cart at a random gap; ``DC`` has its decoy 0.10 m away) and start
offsets by ``start_y_max`` / ``start_yaw_max_deg``.

A ``task.control_dt`` range is drawn as a whole number k of physics steps h = `PHYSICS_DT` (the
default task's 0.1 s / 5 sub-steps = 20 ms, which is also the paper profile's 0.2 s / 10), uniform
over the k with k h in [LOW, HIGH]: the physics step stays the one every evaluation env uses, only
the number of sub-steps per control step changes (`CurriculumEnv` keeps one env per period drawn).
A range must hold at least one such period. ``episode.latency`` sets the localization stage's
latency (`dock_env.localization_stage`) for the episode.

With the oracle localizer (the training default) no scan is cast, so lidar ranges matter only when
training with a scan localizer (``--localizer gr``) or on scans.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from dock_env import LidarSpec, RobotSpec, TaskSpec
from dock_env.env import _FIXED_LIDAR_FIELDS, _FIXED_ROBOT_FIELDS

EPISODE_FIELDS = ("start_distance", "latency")
TASK_FIELDS = ("control_dt",)
PHYSICS_DT = TaskSpec().control_dt / TaskSpec().physics_substeps  # s, 20 ms: the physics step of every period


def _numeric_fields(spec_type: type, fixed: Sequence[str]) -> tuple[str, ...]:
    default = spec_type()
    return tuple(f.name for f in fields(spec_type) if f.name not in fixed
                 and type(getattr(default, f.name)) in (int, float))


RANDOMIZABLE = {"robot": _numeric_fields(RobotSpec, _FIXED_ROBOT_FIELDS),
                "lidar": _numeric_fields(LidarSpec, _FIXED_LIDAR_FIELDS), "episode": EPISODE_FIELDS,
                "task": TASK_FIELDS}


def substep_range(low: float, high: float) -> tuple[int, int]:
    """(k_min, k_max): the whole numbers of physics steps `PHYSICS_DT` whose period lies in [low, high]."""
    eps = 1e-9
    return max(1, math.ceil(low / PHYSICS_DT - eps)), math.floor(high / PHYSICS_DT + eps)


@dataclass(frozen=True)
class Range:
    target: str  # "robot", "lidar", "episode" or "task"
    field: str
    low: float
    high: float

    @property
    def text(self) -> str:
        return f"{self.target}.{self.field}={self.low:g}:{self.high:g}"

    @property
    def integral(self) -> bool:
        return self.target == "lidar" and isinstance(getattr(LidarSpec(), self.field), int)

    def draw(self, rng: np.random.Generator):
        if self.target == "task":  # control_dt: k physics steps, k uniform over the range's whole numbers
            k_min, k_max = substep_range(self.low, self.high)
            return round(int(rng.integers(k_min, k_max + 1)) * PHYSICS_DT, 9)
        if self.integral:
            return int(rng.integers(int(self.low), int(self.high) + 1))
        return float(rng.uniform(self.low, self.high))

    def check(self, value: float) -> None:
        """ValueError if ``value`` is not a valid value of the field (the specs check their own bounds)."""
        if self.target == "task":
            k_min, k_max = substep_range(self.low, self.high)
            if k_min > k_max:
                raise ValueError(f"randomize {self.text}: no control period k * {PHYSICS_DT:g} s (the physics step) "
                                 "lies in the range")
            return
        if self.target == "episode":
            if self.field == "latency" and value < 0:
                raise ValueError(f"randomize {self.text}: latency must be >= 0")
            if self.field == "start_distance" and value <= 0:
                raise ValueError(f"randomize {self.text}: start_distance must be > 0")
            return
        spec: Any = RobotSpec() if self.target == "robot" else LidarSpec()
        replace(spec, **{self.field: int(value) if self.integral else value})


def parse_range(text: str) -> Range:
    """``TARGET.FIELD=LOW:HIGH`` -> Range; ValueError naming what is wrong and the valid choices."""
    name, eq, bounds = str(text).partition("=")
    target, dot, field = name.strip().partition(".")
    if not (eq and dot):
        raise ValueError(f"randomize entry {text!r} must read TARGET.FIELD=LOW:HIGH, e.g. robot.motor_lag=0.02:0.2")
    if target not in RANDOMIZABLE:
        raise ValueError(f"randomize target {target!r} in {text!r}; valid: {', '.join(RANDOMIZABLE)}")
    if field not in RANDOMIZABLE[target]:
        raise ValueError(f"randomize field {field!r} of {target} in {text!r}; valid: {', '.join(RANDOMIZABLE[target])}")
    try:
        low, high = (float(v) for v in bounds.split(":"))
    except ValueError:
        raise ValueError(f"randomize entry {text!r}: LOW:HIGH must be two numbers") from None
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise ValueError(f"randomize entry {text!r}: need finite LOW <= HIGH")
    out = Range(target, field, low, high)
    for value in (low, high):  # e.g. LidarSpec.dropout must stay < 1
        out.check(value)
    return out


def parse_ranges(items: Sequence[str]) -> tuple[Range, ...]:
    """Every entry parsed; a field given twice is an error."""
    ranges = tuple(parse_range(item) for item in items)
    names = [(r.target, r.field) for r in ranges]
    twice = sorted({f"{t}.{f}" for t, f in names if names.count((t, f)) > 1})
    if twice:
        raise ValueError(f"randomize names {', '.join(twice)} more than once")
    return ranges


def draw_options(ranges: Sequence[Range], rng: np.random.Generator, robot: RobotSpec, lidar: LidarSpec) -> dict:
    """This episode's reset options: ``robot`` / ``lidar`` (the env's specs with the drawn fields),
    ``start_distance``, and the pseudo-options ``latency`` and ``control_dt`` (`CurriculumEnv` takes
    them out: they choose the env), each only if a range names it."""
    drawn: dict[str, dict] = {"robot": {}, "lidar": {}, "episode": {}, "task": {}}
    for r in ranges:
        drawn[r.target][r.field] = r.draw(rng)
    options: dict = {**drawn["episode"], **drawn["task"]}
    if drawn["robot"]:
        options["robot"] = replace(robot, **drawn["robot"])
    if drawn["lidar"]:
        options["lidar"] = replace(lidar, **drawn["lidar"])
    return options


def period_range(ranges: Sequence[Range]) -> tuple[float, float] | None:
    """(shortest, longest) control period the ranges draw (whole physics steps), None if none draws it."""
    for r in ranges:
        if r.target == "task" and r.field == "control_dt":
            k_min, k_max = substep_range(r.low, r.high)
            return round(k_min * PHYSICS_DT, 9), round(k_max * PHYSICS_DT, 9)
    return None
