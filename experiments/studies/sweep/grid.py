"""Declarative sweeps of docking trials (``cartdock sweep``): a grid file -> a trial list -> a results folder.

A grid file (JSON, or YAML when PyYAML is installed) names the axes; every key is optional except
``methods``, unknown keys are refused:

================== ========================================================== ==================
key                meaning                                                    default
================== ========================================================== ==================
``methods``        ``LOCALIZER/CONTROLLER[+FILTER]`` labels, e.g. ``gr/pid+ekf`` (required)
``scenarios``      scenario names                                             ``["SC"]``
``start_y_mm``     lateral start offsets, mm (a list; with ``sample``: [min, max]) ``[0]``
``start_yaw_deg``  yaw start offsets, degrees (idem)                          ``[0]``
``start_distance_m`` start distances to the cart mouth, m                     ``[1.36]`` (the task's)
``profiles``       realism profiles (`dock_env.realism.PROFILES`)              ``["ideal"]``
``reps``           repetitions per start                                      ``1``
``sample``         draw this many (y, yaw) starts uniformly in the ranges     (a full grid)
                   instead of the full grid
``base_seed``      base seed of the per-trial SeedSequence                    ``0``
``name``           a label for the report                                      the file's stem
================== ========================================================== ==================

Trials: profiles x scenarios x starts (distance x y x yaw, or the samples) x reps x methods. A
trial's seed is ``SeedSequence(base_seed, spawn_key=("sweep", scenario, start index, rep))``, the
same for every method and profile (paired comparisons), whatever backend or worker count runs it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import controllers
import dock_env
from dock_env.realism import PROFILES
from experiments.runner.files import read_mapping_file
from experiments.runner.spec import DEFAULT_START_DISTANCE, TrialSpec, name_key, trial_seed

CONDITION = "sweep"
GRIDS_DIR = Path(__file__).resolve().parent / "grids"
DEFAULT_GRID, QUICK_GRID = GRIDS_DIR / "envelope.json", GRIDS_DIR / "quick.json"
SAMPLE_CELLS = (7, 5)  # (y, yaw) cells of a sampled grid's envelope maps


@dataclass(frozen=True)
class Grid:
    methods: tuple[str, ...]
    scenarios: tuple[str, ...] = ("SC",)
    start_y_mm: tuple[float, ...] = (0.0,)
    start_yaw_deg: tuple[float, ...] = (0.0,)
    start_distance_m: tuple[float, ...] = (DEFAULT_START_DISTANCE,)
    profiles: tuple[str, ...] = ("ideal",)
    reps: int = 1
    sample: int = 0
    base_seed: int = 0
    name: str = "sweep"

    def __post_init__(self) -> None:
        for key in ("methods", "scenarios", "profiles"):
            values = getattr(self, key)
            if not values or not all(isinstance(v, str) for v in values):
                raise ValueError(f"grid key {key!r}: expected a non-empty list of names, got {list(values)!r}")
        for label in self.methods:
            split_method(label)
        _check_names("scenarios", self.scenarios, dock_env.SCENARIOS)
        _check_names("profiles", self.profiles, PROFILES)
        for key in ("reps", "sample", "base_seed"):
            value = getattr(self, key)
            if not isinstance(value, int) or isinstance(value, bool) or value < (1 if key == "reps" else 0):
                raise ValueError(f"grid key {key!r}: expected an integer >= {1 if key == 'reps' else 0}, got {value!r}")
        for key in ("start_y_mm", "start_yaw_deg", "start_distance_m"):
            values = getattr(self, key)
            if not values or not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
                raise ValueError(f"grid key {key!r}: expected a non-empty list of finite numbers, got {list(values)!r}")
        if any(d <= 0 for d in self.start_distance_m):
            raise ValueError(f"grid key 'start_distance_m': distances must be > 0, got {list(self.start_distance_m)}")
        if any(abs(v) >= 90 for v in self.start_yaw_deg):
            raise ValueError(f"grid key 'start_yaw_deg': |yaw| must be < 90 deg, got {list(self.start_yaw_deg)}")
        if self.sample:
            for key in ("start_y_mm", "start_yaw_deg"):
                values = getattr(self, key)
                if len(values) != 2 or values[0] > values[1]:
                    raise ValueError(f"grid key {key!r}: with 'sample', give a range [min, max], got {list(values)}")

    @property
    def y_cells(self) -> tuple[float, ...]:
        """The y values (mm) of the envelope maps: the grid's, or SAMPLE_CELLS[0] centres over the range."""
        return _cells(self.start_y_mm, SAMPLE_CELLS[0]) if self.sample else tuple(sorted(set(self.start_y_mm)))

    @property
    def yaw_cells(self) -> tuple[float, ...]:
        return _cells(self.start_yaw_deg, SAMPLE_CELLS[1]) if self.sample else tuple(sorted(set(self.start_yaw_deg)))

    def starts(self) -> list[tuple[float, float, float]]:
        """(distance m, y m, yaw rad) of every start, in start-index order."""
        if self.sample:
            rng = np.random.default_rng(np.random.SeedSequence(self.base_seed, spawn_key=(name_key("sweep-sample"),)))
            (y_lo, y_hi), (yaw_lo, yaw_hi) = self.start_y_mm, self.start_yaw_deg
            offsets = [(float(rng.uniform(y_lo, y_hi)), float(rng.uniform(yaw_lo, yaw_hi))) for _ in range(self.sample)]
        else:
            offsets = [(y, yaw) for y in self.start_y_mm for yaw in self.start_yaw_deg]
        return [(float(d), y / 1000.0, math.radians(yaw)) for d in self.start_distance_m for y, yaw in offsets]

    def trials(self) -> list[TrialSpec]:
        starts = self.starts()
        return [TrialSpec(CONDITION, scenario, loc, ctrl, k, y, yaw, rep,
                          trial_seed(self.base_seed, CONDITION, scenario, k, rep), profile=profile,
                          start_distance=distance)
                for profile in self.profiles for scenario in self.scenarios
                for k, (distance, y, yaw) in enumerate(starts) for rep in range(self.reps)
                for loc, ctrl in map(split_method, self.methods)]

    def config(self) -> dict:
        """What the manifest records and compares (the trial list is compared too); the name is a
        label, so a renamed copy of a grid file resumes the same sweep."""
        return {k: v for k, v in asdict(self).items() if k != "name"}


def _check_names(key: str, given, valid) -> None:
    bad = [g for g in given if g not in valid]
    if bad:
        raise ValueError(f"grid key {key!r}: unknown {bad}; valid: {', '.join(valid)}")


def _cells(bounds, n: int) -> tuple[float, ...]:
    lo, hi = bounds
    return tuple(float(v) for v in np.linspace(lo, hi, n)) if hi > lo else (float(lo),)


def split_method(label: str) -> tuple[str, str]:
    """``"gr/pid+ekf"`` -> ("gr", "pid+ekf"); ValueError naming the grid key for anything else."""
    loc, sep, ctrl = label.partition("/") if isinstance(label, str) else ("", "", "")
    if not sep:
        raise ValueError(f"grid key 'methods': {label!r} is not LOCALIZER/CONTROLLER (e.g. gr/pid+ekf)")
    if loc not in dock_env.localizer_names():
        raise ValueError(f"grid key 'methods': unknown localizer {loc!r} in {label!r}; "
                         f"valid: {', '.join(dock_env.localizer_names())}")
    try:
        controllers.parse_label(ctrl)
    except ValueError as error:
        raise ValueError(f"grid key 'methods': {label!r}: {error}") from None
    return loc, ctrl


_LISTS = ("methods", "scenarios", "start_y_mm", "start_yaw_deg", "start_distance_m", "profiles")


def grid_from_dict(data: dict, name: str = "sweep") -> Grid:
    """A Grid from a parsed grid file; ValueError naming an unknown or missing key."""
    if not isinstance(data, dict):
        raise ValueError(f"a grid is a mapping of keys to values, got {type(data).__name__}")
    known = {f for f in Grid.__dataclass_fields__}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown grid key(s) {unknown}; valid: {', '.join(sorted(known))}")
    if "methods" not in data:
        raise ValueError("grid key 'methods' is missing (LOCALIZER/CONTROLLER labels, e.g. gr/pid)")
    fields = {"name": name, **data}
    for key in _LISTS:
        if key in fields:
            value = fields[key]
            fields[key] = tuple(value) if isinstance(value, list | tuple) else (value,)
    return Grid(**fields)


def load_grid(path: str | Path) -> Grid:
    """Read a grid file: ``.json``, or ``.yaml``/``.yml`` (needs PyYAML)."""
    path = Path(path)
    data = read_mapping_file(path, "grid")
    return grid_from_dict(data, name=path.stem)
