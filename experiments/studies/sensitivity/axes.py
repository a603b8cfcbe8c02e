"""The assumptions of the sensitivity study (``cartdock sensitivity``) and the trials of its settings.

Each axis is one sensor, geometry or timing assumption the paper does not pin down. A *setting*
moves one axis (or, in the joint grid, two) away from CartDock's default; every other assumption
stays at its default, and no localizer or controller parameter ever moves. A setting becomes
trials through `TrialSpec.env_overrides` (`experiments.runner.env_overrides`) and the realism profile.

===================== ========================== ========= =================================================
axis                  values                      default   why these values (source or reasoning)
===================== ========================== ========= =================================================
``max_incidence_deg`` 75, 80, 85, 89              85        the incidence beyond which a ray returns no echo;
                                                            datasheets give none: grazing returns off dark,
                                                            smooth rails vanish somewhere here (70 is left
                                                            out: at 75 GR already finds no cart, and a
                                                            lower cut-off only removes more returns)
``n_beams``           360, 800, 1600              800       beams per turn: 1.0, 0.45 (the paper's A2) and
                                                            0.225 deg steps
``lidar``             rplidar_s2                  A2-like   a datasheet unit of `dock_env.lidar_presets`
                                                            (3200 beams, sigma 10 mm); instantaneous scans
                                                            here (timing is the ``realism`` axis)
``range_noise``       1, 4 x the default          1         sigma(r) = k (2 mm + 0.2 % r): 4 x is 16 mm at
                                                            1 m, a triangulation unit on a dark rail (the A2
                                                            quotes a resolution of < 1 % of range only)
``mounts``            front_corners, diagonal     front     `dock_env.lidar_presets.mount_preset`; the
                                                            paper shows two units but not where
``rail_length_m``     0.8, 1.2, 1.6               1.2       the paper gives no rail length l
``leg_length_m``      0.15, 0.25                  0.15      nor the L's short leg t (longer legs: a larger
                                                            L-shape bias of CL's cluster centre)
``stop_distance_m``   0.5, 0.7, 0.9               0.7       the paper's stop point is 70 cm before the pin
                                                            (V-A); how far the rails reach past the lidars
                                                            at the stop depends on it
``realism``           ideal, paper                ideal     `dock_env.realism`: every sensing and timing
                                                            effect off, or all on (A2 sweeps, 5 Hz, 155 ms)
===================== ========================== ========= =================================================

Every value costs 216 trials (36 per method); the study's values are the few that bracket each
assumption within the 15-minute budget of the full run (README, "Sensitivity").

The joint grid (`GRID_AXES`) crosses the two axes that moved success most in the one-at-a-time
sweep (README, "Sensitivity"), at the values of `GRID_VALUES`. Trials run in the order of
`study_settings`: the grid's axes, the grid, then the other axes in `AXES` order.

Seeds come from `experiments.runner.trial.build_trials` and do not depend on the setting: every
setting replays the same scenes, starts and noise draws, so settings are compared paired. The
default setting has no variant, so its trials are the paper study's trials.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from dock_env.lidar_presets import LIDAR_PRESETS, MOUNT_PRESETS
from dock_env.realism import PROFILES, realism_kwargs
from dock_env.specs import LidarSpec
from experiments.runner import env_overrides
from experiments.runner.conditions import build_trials
from experiments.runner.spec import TrialSpec

#: The methods of the study: localizer x belief (PID on raw estimates and on the EKF).
LOCALIZERS = ("gr", "gr_faithful", "cl")
CONTROLLERS = ("pid", "pid+ekf")
_NOISE = LidarSpec()
#: Profiles whose scans rotate: the only ones de-skew changes (``realism`` values ``<profile>_deskew``).
_ROTATING = tuple(p for p in PROFILES if realism_kwargs(p)["lidar"].scan_period > 0)


def _lidar(fields: dict) -> dict:
    return {"lidar": fields}


# axis -> what a value changes: (env override groups, realism profile, de-skew)
_APPLY: dict[str, Callable[[Any], tuple[dict, str, bool]]] = {
    "lidar": lambda v: ({"lidar_preset": v, "lidar": {"scan_period": 0.0}}, "ideal", False),
    "n_beams": lambda v: (_lidar({"n_beams": v}), "ideal", False),
    "max_incidence_deg": lambda v: (_lidar({"max_incidence": math.radians(v)}), "ideal", False),
    "range_noise": lambda v: (_lidar({"range_sigma": _NOISE.range_sigma * v,
                                      "range_sigma_per_m": _NOISE.range_sigma_per_m * v}), "ideal", False),
    "mounts": lambda v: ({"mount_preset": v}, "ideal", False),
    "rail_length_m": lambda v: ({"cart": {"rail_length": v}}, "ideal", False),
    "leg_length_m": lambda v: ({"cart": {"leg_length": v}}, "ideal", False),
    "stop_distance_m": lambda v: ({"task": {"stop_distance": v}}, "ideal", False),
    "realism": lambda v: ({}, v.removesuffix("_deskew"), v.endswith("_deskew")),
}


@dataclass(frozen=True)
class Axis:
    """One assumption: its default, the values the study runs (default included), the few of ``--quick``."""

    name: str
    label: str  # axis title of the figures, with the unit
    default: Any
    values: tuple
    quick: tuple
    choices: tuple = ()  # the valid values of a categorical axis (empty: numeric)

    @property
    def categorical(self) -> bool:
        return bool(self.choices)


#: The one table of assumption names (module docstring).
AXES: dict[str, Axis] = {a.name: a for a in (
    Axis("max_incidence_deg", "max incidence [deg]", 85.0, (75.0, 80.0, 85.0, 89.0), (75.0, 85.0)),
    Axis("n_beams", "beams per turn", 800, (360, 800, 1600), (360, 800)),
    Axis("leg_length_m", "leg length t [m]", 0.15, (0.15, 0.25), (0.15, 0.25)),
    Axis("range_noise", "range noise [x default]", 1.0, (1.0, 4.0), (1.0, 4.0)),
    Axis("lidar", "lidar unit", "default", ("default", "rplidar_s2"), ("default", "rplidar_s2"),
         ("default", *LIDAR_PRESETS)),
    Axis("stop_distance_m", "stop distance [m]", 0.7, (0.5, 0.7, 0.9), (0.5, 0.7)),
    Axis("rail_length_m", "rail length l [m]", 1.2, (0.8, 1.2, 1.6), (0.8, 1.2)),
    Axis("mounts", "lidar mounts", "front_corners", ("front_corners", "diagonal"), ("front_corners", "diagonal"),
         MOUNT_PRESETS),
    Axis("realism", "realism profile", "ideal", ("ideal", "paper"), ("ideal", "paper"),
         (*PROFILES, *(f"{p}_deskew" for p in _ROTATING))),
)}
#: The joint grid: the two strongest axes of the one-at-a-time sweep, crossed at these values.
GRID_AXES = ("max_incidence_deg", "n_beams")
GRID_VALUES: dict[str, tuple] = {"max_incidence_deg": (80.0, 85.0), "n_beams": (360, 800, 1600)}
QUICK_GRID_VALUES: dict[str, tuple] = {"max_incidence_deg": (75.0, 85.0), "n_beams": (360, 800)}


def check_axis(name: str) -> Axis:
    """The axis ``name``; ValueError listing the valid names otherwise."""
    if name not in AXES:
        raise ValueError(f"unknown sensitivity axis {name!r}; valid: {', '.join(AXES)}")
    return AXES[name]


def _value_text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Setting:
    """Values of one or more axes; every other axis at its default. Build with `setting`."""

    values: tuple[tuple[str, Any], ...]  # ((axis, value), ...) in AXES order

    @property
    def name(self) -> str:
        """``axis=value`` pairs joined by ``, `` (``default`` when every axis is at its default)."""
        moved = [(a, v) for a, v in self.values if v != AXES[a].default]
        return ", ".join(f"{a}={_value_text(v)}" for a, v in moved) or "default"

    @property
    def variant(self) -> str:
        """The trials' `TrialSpec.variant`: ``axis.value`` pairs joined by ``.`` ("" for the default,
        so its trials are the paper study's; a profile-only change is named by the profile)."""
        moved = [(a, v) for a, v in self.values if v != AXES[a].default and a != "realism"]
        return ".".join(f"{a}.{_value_text(v)}" for a, v in moved)

    def apply(self) -> tuple[str, str, bool]:
        """(env_overrides text, realism profile, de-skew) of this setting."""
        groups: dict[str, Any] = {}
        profile, deskew = "ideal", False
        for axis, value in self.values:
            if value == AXES[axis].default:
                continue
            changes, p, d = _APPLY[axis](value)
            profile, deskew = (p, d) if axis == "realism" else (profile, deskew)
            for key, change in changes.items():
                groups[key] = {**groups.get(key, {}), **change} if isinstance(change, dict) else change
        return (env_overrides.encode(**groups) if groups else ""), profile, deskew

    def value(self, axis: str) -> Any:
        return dict(self.values).get(axis, AXES[axis].default)

    @property
    def key(self) -> tuple[str, str, bool]:
        """`setting_key` of this setting's trials."""
        _, profile, deskew = self.apply()
        return setting_key(self.variant, profile, deskew)


def setting(**values: Any) -> Setting:
    """The setting with these axis values, checked: an unknown axis or categorical value gives a
    ValueError listing the valid ones, a value a spec refuses one naming the axis and the field."""
    for name, value in values.items():
        axis = check_axis(name)
        if axis.categorical and value not in axis.choices:
            raise ValueError(f"unknown value {value!r} of sensitivity axis {name!r}; valid: {', '.join(axis.choices)}")
        if not axis.categorical and not (isinstance(value, int | float) and not isinstance(value, bool)
                                         and math.isfinite(value)):
            raise ValueError(f"sensitivity axis {name!r} takes a finite number, got {value!r}")
    ordered = tuple((name, values[name]) for name in AXES if name in values)
    result = Setting(ordered)
    try:
        result.apply()
    except ValueError as error:
        raise ValueError(f"sensitivity setting {result.name}: {error}") from None
    return result


def one_at_a_time(axes: Sequence[str] = tuple(AXES), quick: bool = False) -> list[Setting]:
    """The default, then every non-default value of each axis alone."""
    settings = [setting()]
    for name in axes:
        axis = check_axis(name)
        settings += [setting(**{name: v}) for v in (axis.quick if quick else axis.values) if v != axis.default]
    return settings


def joint_grid(quick: bool = False) -> list[Setting]:
    """Every pair of `GRID_VALUES` of the two `GRID_AXES` (those with one axis at its default are
    one-at-a-time settings too, and appear once in `study_settings`)."""
    grid = QUICK_GRID_VALUES if quick else GRID_VALUES
    a, b = GRID_AXES
    return [setting(**{a: x, b: y}) for x, y in itertools.product(grid[a], grid[b])]


def study_settings(axes: Sequence[str] = tuple(AXES), quick: bool = False, grid: bool = True) -> list[Setting]:
    """One-at-a-time settings of ``axes`` and (``grid``) the joint grid, each once: the grid's two
    axes first, then the grid, then the other axes (the order the trials run in)."""
    first = [a for a in axes if a in GRID_AXES]
    ordered = one_at_a_time(first, quick) + (joint_grid(quick) if grid else []) + \
        one_at_a_time([a for a in axes if a not in GRID_AXES], quick)
    out: dict[str, Setting] = {}
    for s in ordered:
        out.setdefault(s.name, s)
    return list(out.values())


def setting_trials(settings: Sequence[Setting], reps: int = 3, base_seed: int = 0, quick: bool = False,
                   localizers: Sequence[str] = LOCALIZERS) -> list[TrialSpec]:
    """The paper protocol (4 scenarios x 3 starts x ``reps``) x ``localizers`` x `CONTROLLERS` per
    setting; ``quick``: the first start (+50 mm, +10 deg) and one repetition."""
    specs = []
    for s in settings:
        text, profile, deskew = s.apply()
        base = build_trials(localizers=localizers, controllers_=CONTROLLERS, reps=1 if quick else reps,
                            base_seed=base_seed, starts=1 if quick else None, profile=profile, deskew=deskew)
        specs += [replace(t, variant=s.variant, env_overrides=text) for t in base]
    return specs


def setting_key(variant: str, profile: str, deskew: bool) -> tuple[str, str, bool]:
    """What tells the trials of two settings apart in a trials table: (variant, profile, de-skew)."""
    return str(variant if isinstance(variant, str) else ""), str(profile), bool(deskew)
