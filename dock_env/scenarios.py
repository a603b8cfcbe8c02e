"""Named, seeded scenario builders (paper Fig. 1 and 9) and a randomised family.

| name     | what surrounds the target cart                                                  |
|----------|---------------------------------------------------------------------------------|
| `SC`     | nothing (single cart)                                                           |
| `SW`     | one wall beside the cart (``side``: "right" by default)                        |
| `DC`     | a wall on one side, a second identical cart on the other (paper: "two carts")  |
| `TW`     | walls left, right and behind the cart                                           |
| `random` | 0-3 walls, 0-4 L-shaped pallets, maybe a second cart, random gaps and wide starts, |
|          | the approach corridor kept clear (below)                                        |

Assumptions (the paper gives no figure): walls are 2.0 m long boards 0.05 m thick whose far end
lies ``wall_gap`` behind the backmost cart; every gap between the cart's envelope (outer tips of
the legs) and a wall or another cart defaults to 0.10 m ("no more than 100 mm", paper III-1).

## Composing a scene: ``scenario_params``
``gym.make("CartDock-v0", scenario=..., scenario_params={...})`` (or ``build_scene(...,
**params)``); the reset option ``scenario_params`` updates them, key by key, for one episode.
Lengths in metres, angles in radians; a bad value raises ValueError naming the key.

| key          | default          | meaning                                                              |
|--------------|------------------|----------------------------------------------------------------------|
| `gap`        | 0.10             | the default of ``wall_gap`` and ``cart_gap``                         |
| `wall_gap`   | ``gap``          | from whatever stands on a wall's side (the target's envelope, or the |
|              |                  | outermost point of the neighbours there) to the wall's inner face;   |
|              |                  | the back wall and the walls' far ends are this far behind the        |
|              |                  | backmost cart                                                         |
| `cart_gap`   | ``gap``          | between the envelopes of neighbouring carts (a neighbour's default)  |
| `side`       | "right"          | SW: the wall's side; DC: the neighbour's side (its wall: the other)  |
| `neighbours` | DC: ``(side,)``; | carts beside the target, in any scenario but `random`: each "left",  |
|              | else ``()``      | "right" or a dict ``{"side", "gap": cart_gap, "offset": (dx, dy,     |
|              |                  | dyaw) = 0, "cart": CartSpec = the target's}``; several on one side   |
|              |                  | stand in a row outward (`place_neighbours` has the formula)          |
| `objects`    | ``()``           | pallets and totes: dicts ``{"kind": "pallet" or "tote", "pose": (x,  |
|              |                  | y, yaw), "size": (a, b), "thickness": 0.08 (pallets only)}``, see    |
|              |                  | `dock_env.composition.PlacedObject`; owners "object0", "object1", ...|
| `people`     | ``()``           | people walking through: dicts ``{"start": (x, y), "end": (x, y),     |
|              |                  | "speed": 1.2, "start_time": 0, "step_length": 0.7, "stance_width":   |
|              |                  | 0.2, "leg_radius": 0.05}`` (`dock_env.people`): seen by the lidar at |
|              |                  | each beam's time; touching a leg is a collision                      |

The scenario's walls keep their sides (SW: ``side``; DC: the side opposite ``side``; TW: both and
the back) and stand ``wall_gap`` beyond the neighbours on their side. A neighbour or object that
overlaps the target's envelope (`envelope`: mouth to back, ``half_width`` either side of the rails'
centre line), or any solid that overlaps the robot's start footprint, raises ValueError naming
the entry, and so does a person whose leg stands on the start footprint at time 0, and two placed
neighbours or objects, or one and a wall, that overlap by more than 1 mm (touching is allowed).
`random` takes ``objects`` and ``people`` only (it draws its own gaps, side and neighbours); there
the user's objects are checked against each other, not against its own clutter.
With the defaults SC, SW, DC and TW are the paper's scenes, exactly.

The robot starts ``start_distance`` (paper: 1.36 m) in front of the mouth, at lateral offset y and
yaw offset from the cart axis given by ``start_offset = (y, yaw)``, in metres and radians. Without
one, the paper scenes draw it uniformly from +-50 mm x +-10 deg (the paper's SLAM accuracy) and
``random`` from +-100 mm x +-20 deg. Bounds (ValueError beyond them, naming the field):

- y: within ``CartSpec.half_width`` (0.36 m by default) of the rails' centre line: the robot's
  centre in front of the cart's envelope, clear of the walls and carts beside it, which stand
  outside it; the paper's starts are +-50 mm, the harder set's up to +-100 mm;
- yaw: ``abs(yaw) < MAX_START_YAW`` (pi/2), facing the cart; a larger value is almost surely
  degrees given by mistake.

A start whose footprint overlaps a solid raises ValueError (in the paper scenes only a very
short ``start_distance`` or a user's object can do that).

## `random` keeps the approach clear
The corridor is the convex hull of the robot's footprint at its start and at the entry pose
(centred between the rails, heading along them, front on the mouth plane): what a straight drive
from one to the other sweeps, to within 5 mm (`dock_env.clearance`). Clear means every solid of
the clutter (walls, pallets, the neighbour cart) lies at least ``CORRIDOR_MARGIN`` (0.10 m) from
that corridor and outside the target's envelope; the start footprint, inside the corridor, is
then 0.10 m from every solid. The main stream of the seed decides which items exist; each item
(its gap, or a pallet's place, size and heading) is drawn from its own stream, seeded from the
main one, by rejection: the first of ``RANDOM_ATTEMPTS`` (100) candidates that is clear, or
none. The scene is a function of the seed and the start (``start_distance``, ``start_offset``):
another start changes an item only where it changes which of the item's candidates is the first
clear one, and never the others. Objects and people a user adds to `random` stand where they are
put (only the rule on the target's envelope and the start applies to them).
"""

from __future__ import annotations

import math

import numpy as np

from dock_env.clearance import (
    CORRIDOR_MARGIN,
    circle_overlap,
    convex_overlap,
    corridor,
    envelope,
    farther_than,
    footprint,
)
from dock_env.composition import PALLET_THICKNESS, SIDES, Composition, Neighbour, read_composition
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.scene import Scene, Solid, cart_solids, l_solid, rectangle
from dock_env.specs import CartSpec, RobotSpec

PAPER_SCENARIOS = ("SC", "SW", "DC", "TW")
SCENARIOS = (*PAPER_SCENARIOS, "random")
# The paper's start offsets (V-A): (lateral m, yaw rad).
PAPER_START_OFFSETS = ((0.05, math.radians(10.0)), (-0.05, math.radians(-10.0)), (0.0, 0.0))

MAX_START_YAW = math.pi / 2  # rad: |yaw| of a start offset stays below it

WALL_THICKNESS = 0.05
WALL_LENGTH = 2.0


def _side_sign(side: str) -> float:
    return 1.0 if side == "left" else -1.0


def side_wall(cart: CartSpec, side: str, inner: float, back: float, owner: str = "wall") -> Solid:
    """A wall parallel to the rails, its inner face ``inner`` beside the rails' centre line, its far
    end at x = ``back``."""
    sign = _side_sign(side)
    rc = cart.rail_centre
    y0, y1 = sorted((rc.y + sign * inner, rc.y + sign * (inner + WALL_THICKNESS)))
    return rectangle("wall", owner, back - WALL_LENGTH, y0, back, y1)


def back_wall(cart: CartSpec, front: float, left: float, right: float) -> Solid:
    """A wall across the back, its front face at x = ``front``, reaching the outer faces of side
    walls whose inner faces are ``left`` and ``right`` beside the rails' centre line."""
    rc = cart.rail_centre
    return rectangle("wall", "wall_back", front, rc.y - (right + WALL_THICKNESS), front + WALL_THICKNESS,
                     rc.y + (left + WALL_THICKNESS))


def place_neighbours(cart: CartSpec, neighbours) -> list[tuple[Solid, Solid]]:
    """The rails of each `Neighbour`, owners "cart2", "cart3", ... in order.

    Neighbour k on side s (sign +1 left, -1 right) with spec n (the target's when None) has its
    mouth on the target's mouth plane and its rail centre

        y_k = y_rc + s (R_s + w_n + gap_k),    R_s <- R_s + gap_k + 2 w_n,

    with w the half width of an envelope and R_s, the reach of side s, starting at the target's
    w: neighbours on one side stand in a row outward. Then its ``offset`` (dx, dy, dyaw) moves
    it: its rail centre by (dx, dy), its heading by dyaw about that centre (the others stay put).
    """
    reach = {"left": cart.half_width, "right": cart.half_width}
    placed = []
    for k, neighbour in enumerate(neighbours):
        other = neighbour.cart or cart
        lateral = reach[neighbour.side] + other.half_width + neighbour.gap
        reach[neighbour.side] = lateral + other.half_width
        nominal = Pose2D(cart.mouth_x - other.mouth_x,
                         cart.rail_centre.y - other.rail_centre.y + _side_sign(neighbour.side) * lateral, 0.0)
        centre = compose(nominal, other.rail_centre)
        moved = Pose2D(centre.x + neighbour.offset.x, centre.y + neighbour.offset.y, neighbour.offset.yaw)
        placed.append(cart_solids(other, compose(moved, inverse(other.rail_centre)), owner=f"cart{k + 2}"))
    return placed


def start_pose(cart: CartSpec, start_distance: float, start_offset) -> Pose2D:
    """Robot frame R in the world for a lateral/yaw offset (y, yaw) from the cart axis."""
    y, yaw = _offset_pair(start_offset, cart)
    return Pose2D(cart.mouth_x - start_distance, y, yaw)


def _offset_pair(start_offset, cart: CartSpec) -> tuple[float, float]:
    """``start_offset`` as floats (y m, yaw rad), within the bounds of the module docstring."""
    try:
        y, yaw = (float(v) for v in start_offset)
    except (TypeError, ValueError):
        raise ValueError(f"start_offset must be a pair (y m, yaw rad), got {start_offset!r}") from None
    if not (math.isfinite(y) and math.isfinite(yaw)):
        raise ValueError(f"start_offset must be finite, got {start_offset!r}")
    if abs(yaw) >= MAX_START_YAW:
        raise ValueError(f"start_offset yaw is in radians and must be within +-pi/2; got {yaw:g} "
                         f"(did you mean math.radians({yaw:g})?)")
    centre = cart.rail_centre.y
    if abs(y - centre) > cart.half_width:
        raise ValueError(f"start_offset y must put the robot in front of the cart, within "
                         f"{centre - cart.half_width:+.3f} .. {centre + cart.half_width:+.3f} m "
                         f"(CartSpec.half_width {cart.half_width:g} m around the rails' centre line); "
                         f"got {y:g} m (it is in metres: {y * 1000:g} mm)")
    return y, yaw


def _uniform_offset(rng: np.random.Generator, y_max: float, yaw_max: float) -> tuple[float, float]:
    return float(rng.uniform(-y_max, y_max)), float(rng.uniform(-yaw_max, yaw_max))


def _reach(cart: CartSpec, neighbours: list[tuple[Solid, Solid]], side: str) -> float:
    """How far beside the rails' centre line side ``side`` is occupied: the target's envelope or
    the outermost outline point of a neighbour there."""
    sign, centre = _side_sign(side), cart.rail_centre.y
    outer = [float(np.max(sign * (rail.outline[:, 1] - centre))) for rails in neighbours for rail in rails]
    return max([cart.half_width, *outer])


def _back_reach(cart: CartSpec, neighbours: list[tuple[Solid, Solid]]) -> float:
    """The x of the backmost point of the target cart and its neighbours."""
    backs = [float(rail.outline[:, 0].max()) for rails in neighbours for rail in rails]
    return max([cart.rail_centre.x + cart.rail_length / 2, *backs])


def _paper_solids(name: str, cart: CartSpec, composition: Composition) -> tuple[list[Solid], list[Solid]]:
    """The target, the scenario's walls ``wall_gap`` beyond whatever stands on their side (and
    behind every cart's back) and the neighbours; and the neighbours' rails alone."""
    side = composition.side
    other = "left" if side == "right" else "right"
    neighbours = composition.neighbours
    if neighbours is None:
        neighbours = (Neighbour(side, composition.cart_gap),) if name == "DC" else ()
    carts = place_neighbours(cart, neighbours)
    gap = composition.wall_gap
    beside = {s: [c for c, n in zip(carts, neighbours, strict=True) if n.side == s] for s in SIDES}
    inner = {s: _reach(cart, beside[s], s) + gap for s in SIDES}
    back = _back_reach(cart, carts) + gap
    solids = list(cart_solids(cart))
    if name == "SW":
        solids.append(side_wall(cart, side, inner[side], back))
    elif name == "DC":
        solids.append(side_wall(cart, other, inner[other], back))
    elif name == "TW":
        solids += [side_wall(cart, "left", inner["left"], back, "wall_left"),
                   side_wall(cart, "right", inner["right"], back, "wall_right"),
                   back_wall(cart, back, inner["left"], inner["right"])]
    neighbour_rails = [rail for rails in carts for rail in rails]
    return solids + neighbour_rails, neighbour_rails


def _check_placement(solids: list[Solid], placed: list[Solid], cart: CartSpec, start_footprint: np.ndarray) -> None:
    """ValueError if one of the ``placed`` solids (neighbours, objects) overlaps the target's envelope,
    or any solid the robot's start footprint."""
    box = envelope(cart)
    for solid in placed:
        if any(convex_overlap(part, box) for part in solid.parts):
            raise ValueError(f"scenario_params: {solid.owner} ({_key_of(solid.owner)}) overlaps the target "
                             f"cart's envelope")
    for solid in solids:
        if any(convex_overlap(part, start_footprint) for part in solid.parts):
            what = _key_of(solid.owner) if solid in placed else (
                "the target cart" if solid.owner == "target" else "the scenario's own solid")
            raise ValueError(f"the robot's start footprint overlaps {solid.owner} ({what}); "
                             f"move it or change start_distance / start_offset")


PLACEMENT_DEPTH = 0.001  # m: solids the user places may touch each other and the scene, not overlap by more


def _check_overlaps(placed: list[Solid], others: list[Solid]) -> None:
    """ValueError if a ``placed`` solid (a neighbour or object) overlaps, by more than PLACEMENT_DEPTH, a
    solid of another owner among ``placed`` and ``others``: two things cannot stand in one place."""
    for k, solid in enumerate(placed):
        for other in placed[k + 1:] + others:
            if other.owner != solid.owner and any(convex_overlap(a, b, PLACEMENT_DEPTH)
                                                  for a in solid.parts for b in other.parts):
                what = _key_of(other.owner) if other in placed else f"the scenario's {other.owner}"
                raise ValueError(f"scenario_params: {solid.owner} ({_key_of(solid.owner)}) overlaps {other.owner} "
                                 f"({what}); move one of them")


def _check_people(people, start_footprint: np.ndarray) -> None:
    """ValueError if a leg stands within its radius of the robot's start footprint at time 0."""
    for k, person in enumerate(people):
        for centre in person.leg_centres([0.0])[0]:
            if circle_overlap(centre, person.leg_radius, start_footprint):
                raise ValueError(f"scenario_params people[{k}] stands on the robot's start footprint at time 0; "
                                 f"move its start or change start_distance / start_offset")


def _key_of(owner: str) -> str:
    """The scenario_params entry that made the neighbour ("cart2", ...) or object ("object0", ...) ``owner``."""
    prefix, key, first = ("cart", "neighbours", 2) if owner.startswith("cart") else ("object", "objects", 0)
    return f"{key}[{int(owner[len(prefix):]) - first}]"


RANDOM_ATTEMPTS = 100  # candidates drawn for one item of `random` clutter before it is left out


def keeps_clear(cart: CartSpec, robot: RobotSpec, start: Pose2D):
    """The rule `random` clutter obeys, as a test of one solid: at least CORRIDOR_MARGIN from the
    approach corridor of ``start`` (`dock_env.clearance.corridor`) and outside the target's envelope."""
    lane, box = corridor(cart, robot, start), envelope(cart)

    def clear(solid: Solid) -> bool:
        return (farther_than(solid.parts, lane, CORRIDOR_MARGIN)
                and not any(convex_overlap(part, box) for part in solid.parts))
    return clear


def _first_clear(rng: np.random.Generator, draw, clear) -> tuple[list[Solid], object] | None:
    """The first of RANDOM_ATTEMPTS candidates ``draw(stream) -> (solids, record)`` whose solids are
    all ``clear``, drawn from a stream of the item's own seeded from ``rng`` (one draw of ``rng``
    whatever the number of attempts), or None."""
    stream = np.random.default_rng(int(rng.integers(2**63)))
    for _ in range(RANDOM_ATTEMPTS):
        solids, record = draw(stream)
        if all(clear(solid) for solid in solids):
            return solids, record
    return None


def _random_solids(cart: CartSpec, rng: np.random.Generator, clear) -> tuple[list[Solid], dict]:
    """Random clutter, every item ``clear`` (`keeps_clear`): maybe a neighbour cart (gap 0.05-0.40 m),
    0-3 walls (left, right, back; gap 0.05-0.60 m; none where the neighbour stands), 0-4 L-shaped
    pallets (0.4-1.2 m bars, legs 0.3-1 of that, anywhere 0.5-2.0 m beside the envelope from 2 m
    before the mouth to the back, any heading). The main stream ``rng`` draws which items exist;
    each item's shape is drawn by rejection from its own stream (`_first_clear`), so an item that
    blocks one start's corridor is redrawn without moving the others."""
    solids = list(cart_solids(cart))
    params: dict = {}
    sides = ["left", "right"]
    rng.shuffle(sides)
    back = cart.rail_centre.x + cart.rail_length / 2

    def neighbour(stream):
        gap = float(stream.uniform(0.05, 0.40))
        return list(place_neighbours(cart, [Neighbour(sides[0], gap)])[0]), (sides[0], gap)

    def wall(side, owner):
        def draw(stream):
            gap = float(stream.uniform(0.05, 0.60))
            if side == "back":
                return [back_wall(cart, back + gap, cart.half_width + gap, cart.half_width + gap)], gap
            return [side_wall(cart, side, cart.half_width + gap, back + gap, owner=owner)], gap
        return draw

    def pallet(owner):
        def draw(stream):
            sign = stream.choice([-1.0, 1.0])
            x = float(stream.uniform(cart.mouth_x - 2.0, cart.mouth_x + cart.rail_length))
            y = sign * float(stream.uniform(cart.half_width + 0.5, cart.half_width + 2.0))
            size = float(stream.uniform(0.4, 1.2))
            pose = Pose2D(x, y, float(stream.uniform(-math.pi, math.pi)))
            return [l_solid("pallet", owner, size, size * float(stream.uniform(0.3, 1.0)), PALLET_THICKNESS,
                            pose)], (x, y)
        return draw

    items = []
    if rng.random() < 0.5:
        items.append(("cart2", neighbour))
    n_walls = int(rng.integers(0, 4))
    items += [(f"wall{k}", wall(side, f"wall{k}")) for k, side in enumerate(["left", "right", "back"][:n_walls])
              if side == "back" or not (items and items[0][0] == "cart2" and sides[0] == side)]
    items += [(f"pallet{k}", pallet(f"pallet{k}")) for k in range(int(rng.integers(0, 5)))]
    for name, draw in items:
        found = _first_clear(rng, draw, clear)
        if found is not None:
            solids.extend(found[0])
            params[name] = found[1]
    return solids, params


def build_scene(name: str, cart: CartSpec, rng: np.random.Generator, start_distance: float,
                start_offset=None, robot: RobotSpec | None = None, **scenario_params) -> Scene:
    """Build scenario ``name`` (one of SCENARIOS) for ``cart`` with the ``scenario_params`` of the
    module docstring, drawing randomness from ``rng``; ``robot`` (default `RobotSpec()`) gives the
    footprint that must start clear of every solid."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    composition = read_composition(name, scenario_params)
    robot = robot or RobotSpec()
    bound = (0.10, math.radians(20.0)) if name == "random" else (0.05, math.radians(10.0))
    default_offset = _uniform_offset(rng, *bound)
    offset = default_offset if start_offset is None else _offset_pair(start_offset, cart)
    start = start_pose(cart, start_distance, offset)
    objects = [o.solid(f"object{k}") for k, o in enumerate(composition.objects)]
    if name == "random":
        solids, params = _random_solids(cart, rng, keeps_clear(cart, robot, start))
        placed: list[Solid] = []
    else:
        solids, placed = _paper_solids(name, cart, composition)
        params = {"gap": composition.gap, "wall_gap": composition.wall_gap, "cart_gap": composition.cart_gap,
                  "side": composition.side}
    solids, placed = solids + objects, placed + objects
    params["start_offset"] = offset
    _check_placement(solids, placed, cart, footprint(robot, start))
    _check_overlaps(placed, [] if name == "random" else [s for s in solids if s not in placed])
    _check_people(composition.people, footprint(robot, start))
    return Scene(name, cart, tuple(solids), start, params, composition.people)


__all__ = ["PAPER_SCENARIOS", "PAPER_START_OFFSETS", "SCENARIOS", "build_scene", "place_neighbours",
           "start_pose"]
