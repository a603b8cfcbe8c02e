"""Frozen, validated specifications of the cart, the robot, the lidars and the docking task.

Every field is SI (m, rad, s). Values the paper gives are marked "(paper)"; the rest are
assumptions of this project, kept as parameters. An invalid value raises ValueError naming
the field, e.g. ``CartSpec(rail_gap=-1)`` -> "CartSpec.rail_gap must be > 0, got -1".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dock_env.geometry import Pose2D
from dock_env.validation import bounded, require, validate


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class CartSpec:
    """The passive cart: two mirrored L-shaped rails (paper Fig. 3a, 7a).

    In the rail-centre frame (x from the mouth to the back, y left) the left rail is the union of
    its long section x in [-l/2, l/2], y in [g/2, g/2 + thickness] and its short leg at the mouth
    x in [-l/2, -l/2 + thickness], y in [g/2, g/2 + t]: the leg points outward and its length t
    is measured from the rail's inner face. The right rail is the mirror image. The pin (origin of
    frame C) is the rail centre plus ``goal_offset`` = (x_off, y_off).
    """

    rail_gap: float = bounded(0.42, gt=0)  # g, inner distance between the long sections (paper: 420 mm)
    rail_length: float = bounded(1.20, gt=0)  # l (assumed)
    leg_length: float = bounded(0.15, gt=0)  # t (assumed)
    rail_thickness: float = bounded(0.03, gt=0)  # (assumed)
    goal_offset: tuple[float, float] = (0.0, 0.0)  # (x_off, y_off) of the pin from the rail centre

    def __post_init__(self) -> None:
        validate(self)
        require(self, "leg_length", self.leg_length >= self.rail_thickness, ">= rail_thickness")
        require(self, "goal_offset", len(self.goal_offset) == 2 and all(_finite(v) for v in self.goal_offset),
                "a pair of finite numbers (x_off, y_off)")
        object.__setattr__(self, "goal_offset", tuple(float(v) for v in self.goal_offset))

    @property
    def half_width(self) -> float:
        """Half the width of the cart's envelope (outer tip of the legs)."""
        return self.rail_gap / 2 + self.leg_length

    @property
    def rail_centre(self) -> Pose2D:
        """The rail centre in frame C (the pin is the rail centre plus goal_offset)."""
        return Pose2D(-self.goal_offset[0], -self.goal_offset[1], 0.0)

    @property
    def mouth_x(self) -> float:
        """x of the mouth plane (front faces of the legs) in frame C."""
        return -self.goal_offset[0] - self.rail_length / 2


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive robot with a rectangular body (paper: 350 mm wide)."""

    width: float = bounded(0.35, gt=0)  # (paper)
    length: float = bounded(0.60, gt=0)  # (assumed)
    mass: float = bounded(60.0, gt=0)  # kg (assumed)
    v_max: float = bounded(0.40, gt=0)  # m/s forward/backward (assumed)
    omega_max: float = bounded(1.0, gt=0)  # rad/s (assumed)
    accel_max: float = bounded(0.5, gt=0)  # m/s^2 (assumed)
    alpha_max: float = bounded(2.0, gt=0)  # rad/s^2 (assumed)
    motor_lag: float = bounded(0.05, ge=0)  # s, first-order time constant of the drive (assumed)
    odom_scale_sigma: float = bounded(0.005, ge=0)  # per-episode relative scale error of odometry (assumed)
    odom_scale_bias: float = bounded(0.0, gt=-1)  # a fixed relative scale error on top (a worn drive: e.g. 0.03)
    odom_v_sigma: float = bounded(0.005, ge=0)  # m/s white noise on measured v (assumed)
    odom_omega_sigma: float = bounded(0.005, ge=0)  # rad/s white noise on measured omega (assumed)

    def __post_init__(self) -> None:
        validate(self)

    @property
    def outline(self) -> tuple[tuple[float, float], ...]:
        """Body corners in frame R, counter-clockwise."""
        hl, hw = self.length / 2, self.width / 2
        return ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))


def _front_corner_mounts() -> tuple[Pose2D, Pose2D]:
    robot = RobotSpec()
    hl, hw = robot.length / 2, robot.width / 2
    return (Pose2D(hl, hw, math.pi / 4), Pose2D(hl, -hw, -math.pi / 4))


ROTATIONS = ("ccw", "cw")


@dataclass(frozen=True)
class LidarSpec:
    """Identical 2D scanners at ``mounts``, merged into frame R.

    Beams. Unit j, mounted at m_j = (x_j, y_j, mu_j) in R, fires n = ``n_beams`` beams; beam k (firing
    order) points at mu_j + lambda_k with lambda_k = ``start_angle`` + s k dtheta, s = +1 for a
    counter-clockwise (``rotation="ccw"``) and -1 for a clockwise unit. A full-circle unit
    (``field_of_view`` = 2 pi) has dtheta = 2 pi / n; one with a smaller field of view spans it with
    both ends included, dtheta = fov / (n - 1) (a 270-degree Hokuyo: 1081 beams at 0.25 deg).

    Timing (ROS ``sensor_msgs/LaserScan`` terms). ``scan_period`` T is one revolution (scan_time);
    T = 0, the default, makes every scan instantaneous: all beams at one instant, the robot's pose
    at the end of the step. With T > 0 beams are dt = T dtheta / (2 pi) apart (time_increment) and
    unit j starts its sweep ``phase_offsets[j]`` = phi_j in [0, T) later than a unit at phase 0
    (empty: all in phase); see `dock_env.lidar` for how each beam's time sets its pose.

    Noise. Gaussian range noise sigma(r) = range_sigma + range_sigma_per_m * r; a return is dropped
    with probability ``dropout``, and always when the ray meets the surface at more than
    ``max_incidence`` from its normal (grazing rays return no echo). Rays blocked by the robot's
    own body never return. The effects below are off by default; their models are in
    `dock_env.sensor_effects`: mixed pixels at depth jumps larger than ``mixed_pixel_min_jump``
    (probability ``mixed_pixel_probability``), noise and dropout growing with the incidence angle
    (``incidence_noise_gain``, ``incidence_dropout_gain``), and a per-episode error of each unit's
    mount pose (``mount_sigma_xy`` m, ``mount_sigma_yaw`` rad).

    The defaults are two RPLiDAR-A2-like 360-degree units at the body's front corners facing
    +-45 degrees, scanning instantaneously; `dock_env.lidar_presets` has datasheet units.
    """

    n_beams: int = bounded(800, ge=8)  # 0.45 deg resolution (paper: RPLiDAR A2)
    range_min: float = bounded(0.15, gt=0)
    range_max: float = bounded(12.0, gt=0)
    range_sigma: float = bounded(0.002, ge=0)  # m (assumed)
    range_sigma_per_m: float = bounded(0.002, ge=0)  # m per m of range (assumed)
    dropout: float = bounded(0.02, ge=0, lt=1)  # (assumed)
    max_incidence: float = bounded(math.radians(85.0), gt=0, le=math.pi / 2)  # (assumed)
    mounts: tuple[Pose2D, ...] = field(default_factory=_front_corner_mounts)
    field_of_view: float = bounded(2.0 * math.pi, gt=0, le=2.0 * math.pi)  # rad, in (0, 2 pi]
    rotation: str = "ccw"  # direction of the sweep, "ccw" or "cw" seen from above
    start_angle: float = bounded(0.0, ge=-math.pi, le=math.pi)  # rad, lambda_0: the first beam's angle (unit frame)
    scan_period: float = bounded(0.0, ge=0)  # s per revolution; 0: instantaneous scans
    phase_offsets: tuple[float, ...] = ()  # s, per mount, each in [0, scan_period); empty: all 0
    mixed_pixel_probability: float = bounded(0.0, ge=0, le=1)
    mixed_pixel_min_jump: float = bounded(0.10, gt=0)  # m
    incidence_noise_gain: float = bounded(0.0, ge=0)
    incidence_dropout_gain: float = bounded(0.0, ge=0)
    mount_sigma_xy: float = bounded(0.0, ge=0)  # m
    mount_sigma_yaw: float = bounded(0.0, ge=0)  # rad

    def __post_init__(self) -> None:
        validate(self)
        require(self, "range_max", self.range_max > self.range_min, "> range_min")
        require(self, "mounts", len(self.mounts) >= 1 and all(isinstance(m, Pose2D) for m in self.mounts),
                "a non-empty tuple of Pose2D")
        require(self, "rotation", self.rotation in ROTATIONS, f"one of {ROTATIONS}")
        require(self, "phase_offsets", len(self.phase_offsets) in (0, len(self.mounts))
                and all(_finite(p) for p in self.phase_offsets),
                f"empty or one finite number per mount ({len(self.mounts)})")
        in_period = all(0 <= p < self.scan_period or p == 0 for p in self.phase_offsets)
        require(self, "phase_offsets", in_period, f"in [0, scan_period) (0 when scan_period is 0), "
                 f"scan_period = {self.scan_period}")
        object.__setattr__(self, "phase_offsets", tuple(float(p) for p in self.phase_offsets))

    @property
    def full_circle(self) -> bool:
        return self.field_of_view == 2 * math.pi

    @property
    def angle_increment(self) -> float:
        """dtheta (rad, > 0): 2 pi / n_beams for a full circle, else field_of_view / (n_beams - 1)."""
        return 2 * math.pi / self.n_beams if self.full_circle else self.field_of_view / (self.n_beams - 1)

    @property
    def time_increment(self) -> float:
        """dt = scan_period * dtheta / (2 pi): seconds between two beams of a unit (0: instantaneous)."""
        return self.scan_period * self.angle_increment / (2 * math.pi)

    @property
    def unit_phases(self) -> tuple[float, ...]:
        """phi_j of every mount (zeros when ``phase_offsets`` is empty)."""
        return self.phase_offsets or (0.0,) * len(self.mounts)


@dataclass(frozen=True)
class TaskSpec:
    """The docking task and its success criterion (paper V-A)."""

    stop_distance: float = bounded(0.70, gt=0)  # S is C shifted by this along -x (paper: 70 cm before the pin)
    tol_x: float = bounded(0.035, gt=0)  # (paper)
    tol_y: float = bounded(0.035, gt=0)  # (paper)
    tol_yaw: float = bounded(math.radians(4.0), gt=0)  # (paper)
    start_distance: float = bounded(1.36, gt=0)  # robot centre to the cart mouth at the start (paper: 1360 mm)
    control_dt: float = bounded(0.1, gt=0)  # s, one env step = one lidar scan at 10 Hz
    physics_substeps: int = bounded(5, ge=1)  # pymunk steps per env step
    max_steps: int = bounded(400, ge=1)  # truncation (40 s)
    stop_speed: float = bounded(0.01, gt=0)  # m/s: below this (and stop_omega), commanded and measured: stopped
    stop_omega: float = bounded(0.02, gt=0)  # rad/s
    min_travel: float = bounded(0.02, ge=0)  # m: a stop counts only after the robot has moved this far
    dock_to_pin: bool = bounded(False)  # after stopping at S, go on to the pin by odometry (paper "odometry mode")
    area_radius: float = bounded(3.0, gt=0)  # m from the stop point: leaving it ends the episode
    # the navigation stack's hand-over pose of the cart (SLAM accuracy, paper: +-50 mm / +-10 deg at 1.36 m),
    # taken as 1-sigma at the paper's start distance and growing in proportion to the start distance (assumed)
    prior_sigma_xy: float = bounded(0.05, gt=0)  # m
    prior_sigma_yaw: float = bounded(math.radians(10.0), gt=0)  # rad

    def __post_init__(self) -> None:
        validate(self)

    @property
    def stop_in_cart(self) -> Pose2D:
        """Frame S in frame C."""
        return Pose2D(-self.stop_distance, 0.0, 0.0)

    def within_tolerance(self, x_err, y_err, yaw_err):
        """|x_err| <= tol_x and |y_err| <= tol_y and |yaw_err| <= tol_yaw (arrays broadcast)."""
        return (abs(x_err) <= self.tol_x) & (abs(y_err) <= self.tol_y) & (abs(yaw_err) <= self.tol_yaw)
