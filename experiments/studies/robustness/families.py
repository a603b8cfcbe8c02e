"""The robustness suite (``cartdock robustness``): docking beyond the paper's protocol, family by family.

The paper starts every trial 1.36 m before the mouth with +-50 mm / +-10 deg (V-A). A factory
does not: each *family* below changes one thing a robot meets there, draws every trial's value of
it from a seed, and runs every method on the same draws (paired). Unless a family says otherwise
a trial starts 1.36 m before the mouth of a DC bay (a wall on one side, an identical cart 0.10 m
away on the other, the paper's hardest scene), its start offset (y, yaw) uniform in +-50 mm x
+-10 deg (the paper's SLAM accuracy), with the default sensors, drive and cart.

``start_distance``
    Varies: start distance to the mouth; range: 0.8 - 2.5 m. Hard: far: fewer points per
    rail, the neighbour seen as well as the target; near: 0.7 m to correct 10 deg. 0.8 m
    leaves the robot 0.7 m to S.
``start_offset``
    Varies: lateral and yaw start offset; range: +-150 mm x +-20 deg. Hard: the target
    off the axis, the neighbour nearer the line of sight; 1.26 m to turn. Source: a SLAM
    hand-over three times the paper's.
``decoy_range``
    Varies: DC from afar: distance, offset and the neighbour's gap and side; range: 1.8 - 2.5 m,
    +-100 mm x +-15 deg, gap 0.05 - 0.40 m. Hard: the identical neighbour 0.5 - 0.8 m
    aside is as visible as the target. Source: a start from afar (2.0 m, 100 mm, 15 deg)
    beside an identical neighbour at any gap from 0.05 to 0.40 m.
``tight_walls``
    Varies: TW bay gap (walls left, right, back); range: 0.02 - 0.10 m. Hard: walls
    parallel to the rails and close: they merge with the rails' outer faces. Source: the
    paper's "no more than 100 mm" down to a hand's width.
``wall_gap``
    Varies: SW: the wall's gap and side; range: 0.05 - 0.40 m. Hard: at 0.30 m the wall
    and the near rail form a line pair one rail gap apart: a false cart. Source: the
    neighbours' gap range (``decoy_range``).
``clutter``
    Varies: the ``random`` scene (0-3 walls, 0-4 L-pallets, maybe a neighbour cart); range: its
    own draws; start +-100 mm x +-20 deg. Hard: L-pallets and walls form rail-like line
    pairs anywhere. Source: `dock_env.scenarios` (``random``).
``noisy_lidar``
    Varies: range noise sigma = a + b r, dropout; range: a 5 - 10 mm, b 0.2 - 0.5 %, dropout 2 -
    8 %. Hard: wider lines, fewer points per rail. Source: a worn or cheaper unit, up to
    sigma 10 mm and 8 % dropouts.
``coarse_lidar``
    Varies: beams per revolution of each unit; range: 200 - 400 (1.8 - 0.9 deg). Hard because
    few points per rail at range: short Hough segments. Source: cheaper units (an RPLiDAR A1
    has ~1 deg at 5.5 Hz); the default A2 has 800.
``short_range``
    Varies: the lidars' maximum range, start distance; range: 2.0 - 3.0 m; 1.36 - 2.0 m. Hard
    because the far ends of the rails out of range at the start. Source: the localizers'
    ``far_ends_out`` case (range 2.0 m).
``worn_drive``
    Varies: odometry scale error (per episode, Gaussian), motor lag, acceleration; range: sigma
    3 %; lag 0.05 - 0.20 s; accel 0.25 - 0.50 m/s^2. Hard: the prior and the EKF carried
    by odometry drift; the drive answers late. Source: worn wheels (3 % scale error) and a
    slow motor controller; accel down to half the default.
``cart_dims``
    Varies: the cart: rail gap, rail length, leg length (the neighbour alike); range: 0.40 -
    0.50 m, 0.8 - 1.6 m, 0.08 - 0.20 m. Hard: other line-pair spacings and lengths (the
    localizers read the env's cart spec). Source: carts of other makes; 0.40 m leaves the
    0.35 m robot 25 mm a side.
``rotating_lidar``
    Varies: the paper's sensing: rotating A2 scans (profile ``skew``), mixed pixels, incidence
    effects, mount errors; range: profile ``skew`` + mixed pixels, incidence, mount errors;
    start 1.36 - 2.0 m. Hard: skewed scans (10 Hz sweeps half a turn apart), mixed pixels at
    depth jumps, mount errors. Source: `dock_env.realism` ``paper`` (the paper's robot) at 10 Hz
    control: the shipped learned policy refuses the 5 Hz loop. The scans are *not* de-skewed
    (`TrialSpec.deskew` stays False), although a robot with odometry would de-skew them: the
    suite looks for what the localizers cannot take, the paper reports no de-skew, GR's far-end
    model assumes a unit at rest during a scan (`localizers.gr.beams`) and this family is what
    prices that assumption, and de-skew is measured on its own by ``cartdock realism`` and the
    sensitivity axis ``realism`` (``<profile>_deskew``).
``decoys_both``
    Varies: identical carts on both sides: each one's gap; start distance and offset; range:
    gaps 0.05 - 0.40 m each; 1.36 - 2.5 m; +-100 mm x +-15 deg. Hard: two decoys, one
    either side, each 0.5 - 0.8 m aside. Source: a bay in the middle of a row of carts.
``decoy_moved``
    Varies: DC's neighbour shifted along the rails, turned, half the time of another make; start
    distance and offset; range: gap 0.05 - 0.40 m, shift +-0.4 m, turn +-10 deg; other cart as
    ``cart_dims``; 1.36 - 2.5 m. Hard: its rails no longer line up with the target's: it
    can look nearer, or more like the expected pose. Source: neighbours parked askew, and carts
    of other makes; redrawn when it would turn into the target's envelope.
``occlusion``
    Varies: a 0.6 x 0.4 m tote (turned +-20 deg) or a standing person's feet (0.12 m, 0.15 -
    0.25 m apart) by the mouth, on the neighbour's side; range: from 0.25 - 0.35 m beside the
    axis, 0.25 - 0.7 m before the mouth. Hard: one leg and the near end of one rail
    hidden. Source: the localizers' ``tote`` and ``legs`` cases, moved clear of the robot's
    path.
``pallet_bay``
    Varies: 2 - 4 L-pallets (bars 0.6 - 1.2 m, legs 0.1 - 0.3 m) in front of a TW bay; start
    distance; range: a rail gap (+-1 cm) beyond the wall or the previous pallet, 0.9 - 2.4 m
    out; 1.0 - 2.0 m. Hard: wall and pallet faces one rail gap apart: line pairs like a
    cart's rails. Source: the localizers' ``pallet_bay`` case.
``walking_person``
    Varies: a person (`dock_env.people`) crossing between the robot and the cart; start
    distance; range: 0.9 - 1.15 m before the mouth, 1.2 - 1.5 m/s; 2.0 - 2.5 m. Hard because
    legs moving through the view while the robot first looks. Source: people crossing the
    aisle; timed to be out of the robot's way.

A family's scene must be buildable (no solid over the robot's start, no neighbour or object in
the target's envelope): a draw that is not is redrawn from the same stream (`MAX_REDRAWS`), which
only ``decoy_moved`` needs. The ranges are the stated ones; whatever in them a method cannot do is
a failure of that method, reported as such.

Seeds. Trial k of family F draws its parameters from ``SeedSequence(base_seed, spawn_key=(crc32
("robustness"), crc32(F), k))`` and runs with the env seed `experiments.runner.trial.trial_seed` of
(condition "robustness", F, k): both depend on nothing else, so every method, backend and worker
count sees the same trials.

Methods (labels ``LOCALIZER/CONTROLLER[+FILTER]`` as in `experiments.studies.sweep.grid`): ``gr/pid``,
``gr/pid+ekf``, ``gr/graceful`` (`controllers.graceful`), ``gr/ppo`` (the shipped learned policy, fed GR's
estimates) and ``cl/pid``. The
suite runs with the navigation prior (`TrialSpec.prior`): the localization stage hands every
localizer that takes one (GR and CL both do: ``estimate(points, prior=...)``) the navigation
stack's expected cart pose, then its own track of it; ``prior=False`` runs the paper's
prior-free localizers.

Outcomes, metrics and the figure are in `experiments.studies.robustness.summary`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dock_env.composition import PALLET_THICKNESS
from dock_env.lidar_presets import sensor_profile
from dock_env.scenarios import build_scene
from dock_env.specs import CartSpec, LidarSpec
from experiments.runner import env_overrides
from experiments.runner.spec import DEFAULT_START_DISTANCE, TrialSpec, check_choices, name_key, trial_seed
from experiments.studies.robustness import DEFAULT_N, METHODS
from experiments.studies.sweep.grid import split_method

CONDITION = "robustness"
PAPER_OFFSET = (0.05, math.radians(10.0))  # (y m, yaw rad) bounds of the paper's start offsets


@dataclass(frozen=True)
class Draw:
    """One trial's parameters: scenario, start and what it changes in the env."""

    scenario: str
    start_y: float  # m
    start_yaw: float  # rad
    start_distance: float = DEFAULT_START_DISTANCE  # m
    overrides: dict | None = None  # `experiments.runner.env_overrides.encode` keyword groups
    profile: str = "ideal"


def _offset(rng: np.random.Generator, bounds: tuple[float, float] = PAPER_OFFSET) -> tuple[float, float]:
    y_max, yaw_max = bounds
    return float(rng.uniform(-y_max, y_max)), float(rng.uniform(-yaw_max, yaw_max))


def _side(rng: np.random.Generator) -> str:
    return str(rng.choice(("left", "right")))


def _start_distance(rng):
    return Draw("DC", *_offset(rng), start_distance=float(rng.uniform(0.8, 2.5)))


def _start_offset(rng):
    return Draw("DC", *_offset(rng, (0.15, math.radians(20.0))))


def _decoy_range(rng):
    y, yaw = _offset(rng, (0.10, math.radians(15.0)))
    return Draw("DC", y, yaw, float(rng.uniform(1.8, 2.5)),
                {"scenario_params": {"gap": float(rng.uniform(0.05, 0.40)), "side": _side(rng)}})


def _tight_walls(rng):
    return Draw("TW", *_offset(rng), overrides={"scenario_params": {"gap": float(rng.uniform(0.02, 0.10))}})


def _wall_gap(rng):
    return Draw("SW", *_offset(rng), overrides={"scenario_params": {"gap": float(rng.uniform(0.05, 0.40)),
                                                                    "side": _side(rng)}})


def _clutter(rng):
    return Draw("random", *_offset(rng, (0.10, math.radians(20.0))))


def _noisy_lidar(rng):
    lidar = {"range_sigma": float(rng.uniform(0.005, 0.010)), "range_sigma_per_m": float(rng.uniform(0.002, 0.005)),
             "dropout": float(rng.uniform(0.02, 0.08))}
    return Draw("DC", *_offset(rng), overrides={"lidar": lidar})


def _coarse_lidar(rng):
    return Draw("DC", *_offset(rng), overrides={"lidar": {"n_beams": int(rng.integers(200, 401))}})


def _short_range(rng):
    y, yaw = _offset(rng)
    return Draw("DC", y, yaw, float(rng.uniform(1.36, 2.0)), {"lidar": {"range_max": float(rng.uniform(2.0, 3.0))}})


WORN_ODOM_SCALE_SIGMA = 0.03  # a 3 % odometry scale error, as one sigma of the per-episode scale


def _worn_drive(rng):
    robot = {"odom_scale_sigma": WORN_ODOM_SCALE_SIGMA, "motor_lag": float(rng.uniform(0.05, 0.20)),
             "accel_max": float(rng.uniform(0.25, 0.50))}
    return Draw("DC", *_offset(rng), overrides={"robot": robot})


def _cart_dims(rng):
    cart = {"rail_gap": float(rng.uniform(0.40, 0.50)), "rail_length": float(rng.uniform(0.8, 1.6)),
            "leg_length": float(rng.uniform(0.08, 0.20))}
    return Draw("DC", *_offset(rng), overrides={"cart": cart})


# the paper profile's sensing effects (`dock_env.lidar_presets.sensor_profile("paper")`) without its 5 Hz loop
PAPER_SENSING = {key: getattr(sensor_profile("paper"), key) for key in (
    "mixed_pixel_probability", "mixed_pixel_min_jump", "incidence_noise_gain", "incidence_dropout_gain",
    "mount_sigma_xy", "mount_sigma_yaw")}


def _rotating_lidar(rng):
    y, yaw = _offset(rng)
    return Draw("DC", y, yaw, float(rng.uniform(1.36, 2.0)), {"lidar": PAPER_SENSING}, profile="skew")


def _decoys_both(rng):
    y, yaw = _offset(rng, (0.10, math.radians(15.0)))
    neighbours = [{"side": side, "gap": float(rng.uniform(0.05, 0.40))} for side in ("left", "right")]
    return Draw("SC", y, yaw, float(rng.uniform(1.36, 2.5)), {"scenario_params": {"neighbours": neighbours}})


OTHER_CART = {"rail_gap": (0.40, 0.50), "rail_length": (0.8, 1.6), "leg_length": (0.08, 0.20)}  # m, ranges


def _decoy_moved(rng):
    y, yaw = _offset(rng, (0.10, math.radians(15.0)))
    side = _side(rng)
    neighbour = {"side": side, "gap": float(rng.uniform(0.05, 0.40)),
                 "offset": (float(rng.uniform(-0.4, 0.4)), 0.0, float(rng.uniform(-1, 1) * math.radians(10.0)))}
    if rng.random() < 0.5:
        neighbour["cart"] = {key: float(rng.uniform(*bounds)) for key, bounds in OTHER_CART.items()}
    return Draw("DC", y, yaw, float(rng.uniform(1.36, 2.5)),
                {"scenario_params": {"side": side, "neighbours": [neighbour]}})


CORRIDOR_CLEARANCE = (0.25, 0.35)  # m from the rails' centre line to an occluder's nearest point


def _beside_corridor(rng, side: float, x: float, size: tuple[float, float], yaw: float) -> dict:
    """A tote ``size`` turned by ``yaw`` at ``x`` whose nearest point lies CORRIDOR_CLEARANCE from the axis."""
    half_y = 0.5 * (size[0] * abs(math.sin(yaw)) + size[1] * abs(math.cos(yaw)))
    centre = side * (float(rng.uniform(*CORRIDOR_CLEARANCE)) + half_y)
    return {"kind": "tote", "pose": (x, centre, yaw), "size": size}


def _occlusion(rng):
    """DC, the occluder on the neighbour's side (the wall on the other reaches past the mouth)."""
    mouth = -CartSpec().rail_length / 2
    neighbour_side = _side(rng)
    side = 1.0 if neighbour_side == "left" else -1.0
    if rng.random() < 0.5:  # a tote by one side of the mouth
        objects = [_beside_corridor(rng, side, mouth - float(rng.uniform(0.35, 0.6)), (0.6, 0.4),
                                    float(rng.uniform(-1, 1) * math.radians(20.0)))]
    else:  # a person standing there: two feet 0.15 - 0.25 m apart along the axis
        x, step = mouth - float(rng.uniform(0.25, 0.7)), float(rng.uniform(0.15, 0.25))
        first = _beside_corridor(rng, side, x, (0.12, 0.12), 0.0)
        second = {**first, "pose": (x - step, first["pose"][1], 0.0)}
        objects = [first, second]
    return Draw("DC", *_offset(rng), overrides={"scenario_params": {"side": neighbour_side, "objects": objects}})


def _pallet(x0: float, side: float, face: float, length: float, leg: float, leg_out: bool) -> dict:
    """An L-pallet whose bar (along the axis, x in [x0, x0 + length]) has its corridor-side face ``face``
    from the axis on ``side``, its leg pointing out of (``leg_out``) or into the corridor
    (`dock_env.scene.l_solid`: the bar along the pose's x, the leg along its y)."""
    thick = PALLET_THICKNESS
    if (side > 0) == leg_out:  # leg along +y: the pose unturned, its corner on the bar's lower face
        pose = (x0, face if side > 0 else -face - thick, 0.0)
    else:  # leg along -y: turned by pi, its corner at the bar's far end, upper face
        pose = (x0 + length, face + thick if side > 0 else -face, math.pi)
    return {"kind": "pallet", "pose": pose, "size": (length, leg), "thickness": thick}


def _pallet_bay(rng):
    cart = CartSpec()
    y, yaw = _offset(rng)
    faces = {1.0: cart.half_width + 0.10, -1.0: cart.half_width + 0.10}  # the TW walls' inner faces
    objects = []
    for _ in range(int(rng.integers(2, 5))):
        side = float(rng.choice((-1.0, 1.0)))
        face = faces[side] + cart.rail_gap + float(rng.uniform(-0.01, 0.01))
        objects.append(_pallet(cart.mouth_x - float(rng.uniform(0.9, 2.4)), side, face, float(rng.uniform(0.6, 1.2)),
                               float(rng.uniform(0.1, 0.3)), bool(rng.random() < 0.5)))
        faces[side] = face + PALLET_THICKNESS
    return Draw("TW", y, yaw, float(rng.uniform(1.0, 2.0)), {"scenario_params": {"objects": objects}})


def _walking_person(rng):
    """DC from 2.0 - 2.5 m: a person crosses between the robot and the cart, 0.9 - 1.15 m before the
    mouth (in front of the wall's end), from beyond the neighbour to 2 m past the axis, at 1.2 -
    1.5 m/s: they are in the robot's view while it first looks, and out of its way (about 1.5 s
    at most) long before its front gets there (2.5 s or more)."""
    mouth = -CartSpec().rail_length / 2
    neighbour_side = _side(rng)
    sign = 1.0 if neighbour_side == "left" else -1.0
    x = mouth - float(rng.uniform(0.9, 1.15))
    person = {"start": (x, sign * 1.0), "end": (x, -sign * 2.0), "speed": float(rng.uniform(1.2, 1.5))}
    y, yaw = _offset(rng)
    return Draw("DC", y, yaw, float(rng.uniform(2.0, 2.5)),
                {"scenario_params": {"side": neighbour_side, "people": [person]}})


@dataclass(frozen=True)
class Family:
    """A family of the module table: its name and how trial parameters are drawn."""

    name: str
    draw: Callable[[np.random.Generator], Draw]


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("start_distance", _start_distance), Family("start_offset", _start_offset),
    Family("decoy_range", _decoy_range), Family("tight_walls", _tight_walls), Family("wall_gap", _wall_gap),
    Family("clutter", _clutter), Family("noisy_lidar", _noisy_lidar), Family("coarse_lidar", _coarse_lidar),
    Family("short_range", _short_range), Family("worn_drive", _worn_drive), Family("cart_dims", _cart_dims),
    Family("rotating_lidar", _rotating_lidar), Family("decoys_both", _decoys_both),
    Family("decoy_moved", _decoy_moved), Family("occlusion", _occlusion), Family("pallet_bay", _pallet_bay),
    Family("walking_person", _walking_person),
)}


def family_draws(family: str, n: int, base_seed: int = 0) -> list[Draw]:
    """The first ``n`` draws of ``family`` (module docstring: Seeds)."""
    check_choices("family", [family], tuple(FAMILIES))
    keys = (name_key(CONDITION), name_key(family))
    return [_feasible_draw(family, np.random.default_rng(np.random.SeedSequence(base_seed, spawn_key=(*keys, k))))
            for k in range(n)]


MAX_REDRAWS = 50


def _feasible_draw(family: str, rng: np.random.Generator) -> Draw:
    """The family's first draw from ``rng`` whose scene can be built (a neighbour turned into the
    target's envelope or a solid over the robot's start is redrawn, from the same stream)."""
    for _ in range(MAX_REDRAWS):
        d = FAMILIES[family].draw(rng)
        specs = env_overrides.env_kwargs(env_overrides.encode(**(d.overrides or {})), LidarSpec())
        try:
            build_scene(d.scenario, specs["cart"], np.random.default_rng(0), d.start_distance,
                        start_offset=(d.start_y, d.start_yaw), robot=specs["robot"], **specs["scenario_params"])
        except ValueError:
            continue
        return d
    raise RuntimeError(f"family {family!r}: no buildable scene in {MAX_REDRAWS} draws")


def suite_trials(families: Sequence[str] = tuple(FAMILIES), methods: Sequence[str] = METHODS, n: int = DEFAULT_N,
                 base_seed: int = 0, prior: bool = True) -> list[TrialSpec]:
    """families x n draws x methods, as `TrialSpec` (variant = the family's name)."""
    check_choices("family", families, tuple(FAMILIES))
    if not list(methods):
        raise ValueError(f"no method given; e.g. {', '.join(METHODS)} (LOCALIZER/CONTROLLER[+FILTER])")
    split = [split_method(m) for m in methods]
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"n (trials per family) must be an int >= 1, got {n!r}")
    if not isinstance(prior, bool):
        raise ValueError(f"prior must be a bool, got {prior!r}")
    specs = []
    for family in families:
        for k, d in enumerate(family_draws(family, n, base_seed)):
            seed = trial_seed(base_seed, CONDITION, family, k, 0)
            text = env_overrides.encode(**(d.overrides or {}))
            specs += [TrialSpec(CONDITION, d.scenario, loc, ctrl, k, d.start_y, d.start_yaw, 0, seed,
                                profile=d.profile, start_distance=d.start_distance, variant=family,
                                env_overrides=text, prior=prior)
                      for loc, ctrl in split]
    return specs
