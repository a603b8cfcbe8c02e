"""What a trial changes in its env, as one canonical JSON text (`TrialSpec.env_overrides`).

Robustness families and sensitivity settings change the env's specs, its scene and its sensors.
A trial carries those changes as text, so a `TrialSpec` stays hashable, is saved as it is, and a
resumed run compares it exactly. `encode` builds the text from keyword groups and checks it at
once (every field must exist and take its value, else ValueError naming it); `env_kwargs` turns
it into ``gym.make`` arguments.

========================= ===================================================================
key                       meaning
========================= ===================================================================
``cart``                  `CartSpec` fields, e.g. ``{"rail_length": 0.8}``
``robot``                 `RobotSpec` fields, e.g. a worn drive ``{"odom_scale_sigma": 0.03}``
``lidar_preset``          a `dock_env.lidar_presets.lidar_preset` name: the lidar to start from
                          (instead of the condition's lidar)
``lidar``                 `LidarSpec` fields applied on top, e.g. ``{"n_beams": 360}``
``mount_preset``          a `dock_env.lidar_presets.mount_preset` name, placed on the trial's robot
``task``                  `TaskSpec` fields, e.g. ``{"stop_distance": 0.5}``
``scenario_params``       the scenario builder's parameters (`dock_env.scenarios.build_scene`); a
                          neighbour's ``cart`` is given as a dict of `CartSpec` fields
========================= ===================================================================

Order: the lidar starts from the preset (else the condition's lidar), then takes the ``lidar``
fields and the mount layout; the trial's realism profile applies on top of lidar and task
(`dock_env.realism.realism_kwargs`). JSON has no tuples: lists are read back as tuples, which is
what every spec field with a sequence value holds.
"""

from __future__ import annotations

import json
from dataclasses import fields, replace
from typing import Any

import numpy as np

from dock_env.lidar_presets import LIDAR_PRESETS, MOUNT_PRESETS, lidar_preset, mount_preset
from dock_env.scenarios import build_scene
from dock_env.specs import CartSpec, LidarSpec, RobotSpec, TaskSpec

SPEC_GROUPS: dict[str, type] = {"cart": CartSpec, "robot": RobotSpec, "lidar": LidarSpec, "task": TaskSpec}
NAMED_GROUPS: dict[str, tuple[str, ...]] = {"lidar_preset": tuple(LIDAR_PRESETS), "mount_preset": MOUNT_PRESETS}
KEYS = (*SPEC_GROUPS, *NAMED_GROUPS, "scenario_params")


def _tuples(value: Any) -> Any:
    """JSON lists as tuples, recursively (dicts keep their keys)."""
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


def _check(overrides: dict) -> None:
    unknown = sorted(set(overrides) - set(KEYS))
    if unknown:
        raise ValueError(f"unknown env override key(s) {unknown}; valid: {', '.join(KEYS)}")
    for key, cls in SPEC_GROUPS.items():
        group = overrides.get(key, {})
        if not isinstance(group, dict):
            raise ValueError(f"env override {key!r} must be a dict of {cls.__name__} fields, got {group!r}")
        bad = sorted(set(group) - {f.name for f in fields(cls)})
        if bad:
            raise ValueError(f"unknown {cls.__name__} field(s) {bad} in env override {key!r}; "
                             f"valid: {', '.join(f.name for f in fields(cls))}")
    for key, names in NAMED_GROUPS.items():
        if key in overrides and overrides[key] not in names:
            raise ValueError(f"unknown {key} {overrides[key]!r}; valid: {', '.join(names)}")
    if not isinstance(overrides.get("scenario_params", {}), dict):
        raise ValueError(f"env override 'scenario_params' must be a dict, got {overrides['scenario_params']!r}")


def encode(**overrides) -> str:
    """The canonical text of ``overrides`` (keys of the module table), checked by building its specs."""
    _check(overrides)
    text = json.dumps(overrides, sort_keys=True, separators=(",", ":"), allow_nan=False)
    env_kwargs(text, LidarSpec())  # raises on a value a spec refuses
    return text


def check_scene(text: str, scenario: str) -> None:
    """Raise ValueError if scenario ``scenario`` refuses the cart or scene parameters in ``text``."""
    kwargs = env_kwargs(text, LidarSpec())
    build_scene(scenario, kwargs["cart"], np.random.default_rng(0), kwargs["task"].start_distance,
                **kwargs["scenario_params"])


def decode(text: str) -> dict:
    """The overrides of an `encode` text ("" is none)."""
    if not text:
        return {}
    try:
        overrides = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"env_overrides is not JSON: {error}") from None
    if not isinstance(overrides, dict):
        raise ValueError(f"env_overrides must encode a dict, got {overrides!r}")
    _check(overrides)
    return _tuples(overrides)


def env_kwargs(text: str, lidar: LidarSpec) -> dict:
    """``cart``, ``robot``, ``lidar``, ``task`` and ``scenario_params`` for ``gym.make``: the
    overrides in ``text`` applied to the defaults and to ``lidar`` (the condition's)."""
    overrides = decode(text)
    specs = {key: replace(cls(), **overrides.get(key, {})) for key, cls in SPEC_GROUPS.items() if key != "lidar"}
    if "lidar_preset" in overrides:
        lidar = lidar_preset(overrides["lidar_preset"])
    lidar = replace(lidar, **overrides.get("lidar", {}))
    if "mount_preset" in overrides:
        lidar = replace(lidar, mounts=mount_preset(overrides["mount_preset"], specs["robot"]))
    return {**specs, "lidar": lidar, "scenario_params": _scene_params(overrides.get("scenario_params", {}))}


def _scene_params(params: dict) -> dict:
    """``params`` with each neighbour's ``cart`` dict (JSON has no CartSpec) made a `CartSpec`."""
    params = dict(params)
    neighbours = params.get("neighbours")
    if isinstance(neighbours, tuple):
        params["neighbours"] = tuple({**n, "cart": _cart(n["cart"], k)} if isinstance(n, dict) and
                                     isinstance(n.get("cart"), dict) else n for k, n in enumerate(neighbours))
    return params


def _cart(fields_: dict, k: int) -> CartSpec:
    bad = sorted(set(fields_) - {f.name for f in fields(CartSpec)})
    if bad:
        raise ValueError(f"unknown CartSpec field(s) {bad} in scenario_params neighbours[{k}].cart; "
                         f"valid: {', '.join(f.name for f in fields(CartSpec))}")
    return CartSpec(**fields_)
