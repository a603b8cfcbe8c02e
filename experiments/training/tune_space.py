"""The search space of ``cartdock train --tune``: `TrainConfig` fields mapped to values or distributions.

A space file is JSON (or YAML with PyYAML); every key but ``samples`` is a `TrainConfig` field
(the ``cartdock train`` option without its dashes), and its value says how trials set that field:

| value                      | trials take                                   | Ray Tune          |
|----------------------------|-----------------------------------------------|-------------------|
| ``3e-4``                   | this value                                    | a constant        |
| ``[0, 1, 2]``              | each value in turn (a grid axis)              | ``grid_search``   |
| ``{"choice": [a, b]}``     | one value drawn per trial                     | ``choice``        |
| ``{"uniform": [lo, hi]}``  | a float drawn uniformly in [lo, hi]           | ``uniform``       |
| ``{"loguniform": [lo, hi]}`` | a float whose log is uniform in [log lo, log hi] (lo > 0) | ``loguniform`` |
| ``{"randint": [lo, hi]}``  | an integer lo <= k < hi, uniformly            | ``randint``       |

``"samples": N`` (default 1) runs the grid N times, each time with fresh draws (Tune's
``num_samples``), so a sweep has N x (product of the grid axes' lengths) trials. A field whose value
is itself a list (``net_arch``, ``scenarios``, ``eval_scenarios``) takes one as a constant,
``"net_arch": [128, 128]``; its grid is a list of lists, ``"net_arch": [[64, 64], [128, 128]]``,
and its choice ``{"choice": [[64, 64], [128, 128]]}``. Fields not in the space keep the value of
the ``cartdock train`` options given beside ``--tune``.

Fields that fix how trials are measured or run are not tunable (:data:`FIXED_FIELDS`): every
trial is evaluated alike (``eval_freq``, ``eval_episodes``), runs on ``torch_threads`` CPUs in one
process (``vec_env``) and keeps no checkpoints of its own beside Tune's (``checkpoint_freq`` is 0 in
every trial).
Every constant, grid value, choice and range end is checked by building a `TrainConfig` from it
before a trial starts, so a bad value is a ValueError naming the field, not a failed trial.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from experiments.runner.files import read_mapping_file
from experiments.training.config import TrainConfig

FIXED_FIELDS = ("eval_freq", "eval_episodes", "checkpoint_freq", "torch_threads", "vec_env")
TUNABLE_FIELDS = tuple(f.name for f in fields(TrainConfig) if f.name not in FIXED_FIELDS)
LIST_FIELDS = tuple(f.name for f in fields(TrainConfig) if isinstance(getattr(TrainConfig(), f.name), tuple))
DISTRIBUTIONS = ("choice", "uniform", "loguniform", "randint")
SAMPLES_KEY = "samples"

# What a sweep with no space file tries: the learning rate, the discount and the net width, on
# two seeds (2 x 3 draws = 6 trials). Every key serves PPO and SAC alike.
DEFAULT_SPACE = {
    "seed": [0, 1],
    "learning_rate": {"loguniform": [1e-4, 1e-3]},
    "gamma": {"choice": [0.98, 0.99, 0.995]},
    "net_arch": {"choice": [[64, 64], [128, 128]]},
    SAMPLES_KEY: 3,
}


@dataclass(frozen=True)
class SearchSpace:
    """A parsed, checked space: ``entries`` maps a field to ("constant" | "grid" | a distribution,
    its argument) and ``samples`` is Tune's num_samples."""

    entries: tuple[tuple[str, str, Any], ...]
    samples: int = 1

    @property
    def names(self) -> tuple[str, ...]:
        """The fields the space sets, in file order."""
        return tuple(name for name, _, _ in self.entries)

    def n_trials(self) -> int:
        """samples x the product of the grid axes' lengths."""
        return self.samples * math.prod(len(arg) for _, kind, arg in self.entries if kind == "grid")

    def record(self) -> dict:
        """The space as it reads in a space file (what a results folder records)."""
        data = {name: arg if kind in ("constant", "grid") else {kind: arg} for name, kind, arg in self.entries}
        return {**data, SAMPLES_KEY: self.samples}

    def param_space(self) -> dict:
        """Tune's ``param_space``: the same entries as ``ray.tune`` constants, grids and samplers."""
        from ray import tune

        make = {"grid": tune.grid_search, "choice": tune.choice, "uniform": lambda a: tune.uniform(*a),
                "loguniform": lambda a: tune.loguniform(*a), "randint": lambda a: tune.randint(*a)}
        return {name: arg if kind == "constant" else make[kind](arg) for name, kind, arg in self.entries}


def trial_config(base: TrainConfig, values: dict) -> TrainConfig:
    """``base`` with a trial's values (lists of list fields as tuples; only the space's fields)."""
    unknown = sorted(set(values) - set(TUNABLE_FIELDS))
    if unknown:
        raise ValueError(f"unknown or fixed search-space key(s) {unknown}; valid: {', '.join(TUNABLE_FIELDS)}, "
                         f"{SAMPLES_KEY}")
    changes: dict[str, Any] = {k: tuple(v) if k in LIST_FIELDS else v for k, v in values.items()}
    return replace(base, **changes)


def _check_value(base: TrainConfig, name: str, value, what: str) -> None:
    if name in LIST_FIELDS and not isinstance(value, list | tuple):
        raise ValueError(f"search-space key {name!r}: {what} must be a list (the field's value is a list), "
                         f"got {value!r}")
    try:
        trial_config(base, {name: value})
    except (ValueError, TypeError) as error:
        raise ValueError(f"search-space key {name!r}: {what} {value!r} is refused: {error}") from None


def _entry(base: TrainConfig, name: str, value) -> tuple[str, str, Any]:
    is_list = name in LIST_FIELDS
    if isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
            raise ValueError(f"search-space key {name!r}: a distribution is one of {{{', '.join(DISTRIBUTIONS)}: "
                             f"...}}, got {value!r}")
        kind, arg = next(iter(value.items()))
        if not isinstance(arg, list) or not arg:
            raise ValueError(f"search-space key {name!r}: {kind} takes a non-empty list, got {arg!r}")
        if kind == "choice":
            for v in arg:
                _check_value(base, name, v, "choice")
            return name, kind, arg
        if is_list or len(arg) != 2 or not arg[0] < arg[1]:
            raise ValueError(f"search-space key {name!r}: {kind} takes [lo, hi] with lo < hi for a numeric field, "
                             f"got {arg!r}")
        if kind == "randint" and not all(isinstance(v, int) and not isinstance(v, bool) for v in arg):
            raise ValueError(f"search-space key {name!r}: randint takes integer bounds, got {arg!r}")
        if kind != "randint" and isinstance(getattr(base, name), int):
            raise ValueError(f"search-space key {name!r} is an integer field: use randint, choice or a list")
        if kind == "loguniform" and arg[0] <= 0:
            raise ValueError(f"search-space key {name!r}: loguniform needs lo > 0, got {arg!r}")
        _check_value(base, name, arg[0], "range end")
        _check_value(base, name, arg[1] - 1 if kind == "randint" else arg[1], "range end")
        return name, kind, arg
    if isinstance(value, list) and (not is_list or (value and all(isinstance(v, list) for v in value))):
        if not value:
            raise ValueError(f"search-space key {name!r}: a grid needs at least one value")
        for v in value:
            _check_value(base, name, v, "grid value")
        return name, "grid", value
    _check_value(base, name, value, "value")
    return name, "constant", value


def space_from_dict(data: dict, base: TrainConfig | None = None) -> SearchSpace:
    """A checked SearchSpace from a parsed space file; every value is tried on ``base`` (default:
    TrainConfig()); ValueError naming the key for an unknown key or a bad value."""
    if not isinstance(data, dict):
        raise ValueError(f"a search space is a mapping of keys to values, got {type(data).__name__}")
    base = base or TrainConfig()
    unknown = sorted(set(data) - set(TUNABLE_FIELDS) - {SAMPLES_KEY})
    if unknown:
        fixed = sorted(set(unknown) & set(FIXED_FIELDS))
        note = f" ({', '.join(fixed)}: fixed for every trial, set by the cartdock train option)" if fixed else ""
        raise ValueError(f"unknown search-space key(s) {unknown}{note}; valid: {', '.join(TUNABLE_FIELDS)}, "
                         f"{SAMPLES_KEY}")
    samples = data.get(SAMPLES_KEY, 1)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"search-space key {SAMPLES_KEY!r} must be a positive integer, got {samples!r}")
    entries = tuple(_entry(base, name, value) for name, value in data.items() if name != SAMPLES_KEY)
    return SearchSpace(entries, samples)


def load_space(path: str | Path, base: TrainConfig | None = None) -> SearchSpace:
    """Read a space file (``.json``, or ``.yaml``/``.yml`` with PyYAML)."""
    return space_from_dict(read_mapping_file(path, "search space"), base)
