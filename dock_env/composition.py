"""What a user composes into a scene: ``scenario_params`` read, validated and typed.

`read_composition` turns the ``scenario_params`` mapping of ``gym.make`` (or of the reset option
of that name) into a `Composition`; the keys and their meaning are tabled in
`dock_env.scenarios`. Every bad value raises ValueError naming the key, e.g.
"scenario_params neighbours[1].gap must be a finite number > 0, got -0.1".
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from dock_env.geometry import IDENTITY, Pose2D
from dock_env.people import WalkingPerson
from dock_env.scene import Solid, l_solid, rectangle
from dock_env.specs import CartSpec

SIDES = ("left", "right")
OBJECT_KINDS = ("pallet", "tote")
SCENE_KEYS = ("gap", "wall_gap", "cart_gap", "side", "neighbours", "objects", "people")
RANDOM_SCENE_KEYS = ("objects", "people")  # `random` draws its own gaps, side and neighbours
NEIGHBOUR_KEYS = ("side", "gap", "offset", "cart")
OBJECT_KEYS = ("kind", "pose", "size", "thickness")
PERSON_KEYS = ("start", "end", "speed", "start_time", "step_length", "stance_width", "leg_radius")
DEFAULT_GAP = 0.10
PALLET_THICKNESS = 0.08  # m, the bar and leg width of an L-shaped pallet (assumed)


@dataclass(frozen=True)
class Neighbour:
    """A cart beside the target: on ``side``, envelopes ``gap`` apart, then moved by ``offset``
    (about its rail centre, in world axes); ``cart`` None means the target's own spec."""

    side: str
    gap: float
    offset: Pose2D = IDENTITY
    cart: CartSpec | None = None


@dataclass(frozen=True)
class PlacedObject:
    """A pallet (an L: bar ``size[0]``, leg ``size[1]``, both ``thickness`` wide, its outer corner at
    ``pose``, the bar along the pose's x and the leg along its y) or a tote (a box ``size[0]`` x
    ``size[1]`` centred at ``pose``, ``size[0]`` along its x)."""

    kind: str
    pose: Pose2D
    size: tuple[float, float]
    thickness: float = PALLET_THICKNESS

    def solid(self, owner: str) -> Solid:
        length, width = self.size
        if self.kind == "pallet":
            return l_solid("pallet", owner, length, width, self.thickness, self.pose)
        return rectangle("tote", owner, -length / 2, -width / 2, length / 2, width / 2, self.pose)


@dataclass(frozen=True)
class Composition:
    """A scene's user parameters (`dock_env.scenarios` tables them); ``neighbours`` None means the
    scenario's own (DC: one on ``side``; the others: none)."""

    gap: float = DEFAULT_GAP
    wall_gap: float = DEFAULT_GAP
    cart_gap: float = DEFAULT_GAP
    side: str = "right"
    neighbours: tuple[Neighbour, ...] | None = None
    objects: tuple[PlacedObject, ...] = ()
    people: tuple[WalkingPerson, ...] = ()


def _number(value, key: str, lower: float | None = None, strict: bool = True) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lower is not None:
        ok = value > lower if strict else value >= lower
    if not ok:
        bound = "" if lower is None else f" {'>' if strict else '>='} {lower:g}"
        raise ValueError(f"scenario_params {key} must be a finite number{bound}, got {value!r}")
    return float(value)


def _side(value, key: str) -> str:
    if value not in SIDES:
        raise ValueError(f"scenario_params {key} must be one of {SIDES}, got {value!r}")
    return value


def _sequence(value, key: str, length: int | None = None) -> Sequence:
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence):
        raise ValueError(f"scenario_params {key} must be a list or tuple, got {value!r}")
    if length is not None and len(value) != length:
        raise ValueError(f"scenario_params {key} must have {length} entries, got {value!r}")
    return value


def _pose(value, key: str) -> Pose2D:
    x, y, yaw = (_number(v, f"{key}[{i}]") for i, v in enumerate(_sequence(value, key, 3)))
    if abs(yaw) > math.pi:
        raise ValueError(f"scenario_params {key} yaw is in radians and must be within +-pi, got {yaw:g}")
    return Pose2D(x, y, yaw)


def _entry(value, key: str, valid: tuple[str, ...]) -> Mapping:
    if not isinstance(value, Mapping):
        raise ValueError(f"scenario_params {key} must be a dict with keys {valid}, got {value!r}")
    unknown = sorted(set(value) - set(valid))
    if unknown:
        raise ValueError(f"scenario_params {key} has unknown key(s) {unknown}; valid: {list(valid)}")
    return value


def _neighbour(value, key: str, cart_gap: float) -> Neighbour:
    if isinstance(value, str):
        return Neighbour(_side(value, key), cart_gap)
    entry = _entry(value, key, NEIGHBOUR_KEYS)
    if "side" not in entry:
        raise ValueError(f"scenario_params {key}.side is required (one of {SIDES})")
    cart = entry.get("cart")
    if cart is not None and not isinstance(cart, CartSpec):
        raise ValueError(f"scenario_params {key}.cart must be a CartSpec, got {cart!r}")
    return Neighbour(_side(entry["side"], f"{key}.side"), _number(entry.get("gap", cart_gap), f"{key}.gap", 0.0),
                     _pose(entry.get("offset", (0.0, 0.0, 0.0)), f"{key}.offset"), cart)


def _object(value, key: str) -> PlacedObject:
    entry = _entry(value, key, OBJECT_KEYS)
    for required in ("kind", "pose", "size"):
        if required not in entry:
            raise ValueError(f"scenario_params {key}.{required} is required")
    if entry["kind"] not in OBJECT_KINDS:
        raise ValueError(f"scenario_params {key}.kind must be one of {OBJECT_KINDS}, got {entry['kind']!r}")
    size = tuple(_number(v, f"{key}.size[{i}]", 0.0) for i, v in enumerate(_sequence(entry["size"], f"{key}.size", 2)))
    thickness = PALLET_THICKNESS
    if "thickness" in entry:
        if entry["kind"] != "pallet":
            raise ValueError(f"scenario_params {key}.thickness applies to pallets only")
        thickness = _number(entry["thickness"], f"{key}.thickness", 0.0)
        if thickness > min(size):
            raise ValueError(f"scenario_params {key}.thickness must be <= both sizes {size}, got {thickness:g}")
    return PlacedObject(entry["kind"], _pose(entry["pose"], f"{key}.pose"), size, thickness)  # type: ignore[arg-type]


def _person(value, key: str) -> WalkingPerson:
    entry = _entry(value, key, PERSON_KEYS)
    for required in ("start", "end"):
        if required not in entry:
            raise ValueError(f"scenario_params {key}.{required} is required")
    start, end = (tuple(_number(v, f"{key}.{name}[{i}]")
                        for i, v in enumerate(_sequence(entry[name], f"{key}.{name}", 2)))
                  for name in ("start", "end"))
    if start == end:
        raise ValueError(f"scenario_params {key}.end must differ from {key}.start, got {end!r}")
    default = WalkingPerson(start, end)  # type: ignore[arg-type]
    values = {name: _number(entry.get(name, getattr(default, name)), f"{key}.{name}", 0.0, strict)
              for name, strict in (("speed", True), ("start_time", False), ("step_length", True),
                                   ("stance_width", False), ("leg_radius", True))}
    return WalkingPerson(start, end, **values)  # type: ignore[arg-type]


def read_composition(name: str, params: Mapping | None) -> Composition:
    """``params`` (scenario_params) of scenario ``name`` as a validated `Composition`."""
    params = dict(params or {})
    valid = RANDOM_SCENE_KEYS if name == "random" else SCENE_KEYS
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"unknown scenario_params {unknown} for scenario {name!r}; valid: {list(valid)}")
    gap = _number(params.get("gap", DEFAULT_GAP), "gap", 0.0)
    cart_gap = _number(params.get("cart_gap", gap), "cart_gap", 0.0)
    neighbours = params.get("neighbours")
    if neighbours is not None:
        neighbours = tuple(_neighbour(v, f"neighbours[{i}]", cart_gap)
                           for i, v in enumerate(_sequence(neighbours, "neighbours")))
    objects = tuple(_object(v, f"objects[{i}]") for i, v in enumerate(_sequence(params.get("objects", ()), "objects")))
    people = tuple(_person(v, f"people[{i}]") for i, v in enumerate(_sequence(params.get("people", ()), "people")))
    return Composition(gap, _number(params.get("wall_gap", gap), "wall_gap", 0.0), cart_gap,
                       _side(params.get("side", "right"), "side"), neighbours, objects, people)
