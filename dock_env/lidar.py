"""The robot's lidars: beam geometry, per-beam timing, casting, and the sensor model.

Beams. Unit j is mounted at m_j = (x_j, y_j, mu_j) in frame R; its beam k (firing order) has the
local angle lambda_k of `LidarSpec` and, in R, the direction mu_j + lambda_k.

Timing. With a scan period T > 0, beam k of unit j is taken at

    t_jk = t_s + tau_jk,    tau_jk = (phi_j - min_i phi_i) + k dt,    dt = T dtheta / (2 pi),

where phi_j are the units' phase offsets. A scan delivered at time t_end is the latest complete
one: its last beam is at t_end, so the stamp (its first beam, ROS ``header.stamp``) is
t_s = t_end - max tau (beam times are evaluated as t_end - (max tau - tau_jk), so that rounding
never puts one past t_end). The robot's pose P(t) at each beam time comes from a `PoseTrack` (the
physics sub-step poses, interpolated as described there), and the beam is cast from the unit's
pose at its own time, P(t_jk) m_j, against the static scene and against the legs of any people
where they are at t_jk (`dock_env.people`). The range is then turned into a point as a real
driver does: with the unit's nominal mount and the beam's nominal angle, in
frame R at the stamp,

    p_jk = (x_j, y_j) + r_jk (cos(mu_j + lambda_k), sin(mu_j + lambda_k)),

stamped t_s, with per-point times tau_jk: the skewed cloud a robot gets without de-skew
(`dock_env.deskew` undoes it). T = 0 (the default) is an instantaneous scan of the track's last
pose, computed exactly as before timing existed.

Casting happens in frame R at the stamp, where an instantaneous scan's beams never move and
only the segments are transformed; for a timed scan each beam's origin and direction are
T_{R(t_s) R(t_jk)} applied to the mount. Beams are grouped into fans (`dock_env.raycast`):
one per unit for an instantaneous scan, one per unit and physics sub-step for a timed one.

Sensor model, per returned beam: mixed pixels, then Gaussian range noise, dropouts, the
incidence limit and the range limits (`dock_env.sensor_effects` for the optional effects).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from dock_env.geometry import Pose2D
from dock_env.people import Crowd
from dock_env.raycast import BeamFans, cast_circles, cast_fans, cast_rays
from dock_env.sensor_effects import (
    discontinuity_partner,
    incidence_dropout,
    incidence_noise_factor,
    mixed_range,
    perturbed_mounts,
)
from dock_env.specs import LidarSpec, RobotSpec
from dock_env.trajectory import PoseTrack, pose_at


@dataclass(frozen=True, eq=False)
class LidarScan:
    """One merged scan in frame R at its stamp, in the terms of ROS ``sensor_msgs/LaserScan``.

    ranges: (n_units, n_beams) metres in firing order, inf where a beam returned nothing.
    points: (N, 2) the valid returns in frame R. beam_index: (N,) flat index into ``ranges``.
    point_times: (N,) seconds after ``stamp`` at which each point was measured (zeros for an
    instantaneous scan). stamp: sim time of the first beam. time_increment: seconds between a
    unit's beams; scan_time: seconds between scans (both 0 for instantaneous scans).
    """

    ranges: np.ndarray
    points: np.ndarray
    beam_index: np.ndarray
    point_times: np.ndarray
    stamp: float
    time_increment: float
    scan_time: float


def _beam_rays(mounts: tuple[Pose2D, ...], local_angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unit directions (U n, 2) in frame R of every beam of units at ``mounts``."""
    n = len(local_angles)
    origins = np.concatenate([np.tile((m.x, m.y), (n, 1)) for m in mounts])
    directions = np.concatenate([np.stack([np.cos(m.yaw + local_angles), np.sin(m.yaw + local_angles)], axis=1)
                                 for m in mounts])
    return origins, directions


class LidarArray:
    """The robot's lidars: beam geometry in frame R and scans of world segments.

    ``mounts`` are the units' true mount poses, which cast the beams; they default to the
    spec's, which are what the driver assumes (`for_episode` draws a calibration error). The
    body blocks the beams it blocks at the nominal mounts: units sit on the body's corners, and a
    calibration error of millimetres must not move one into its own body outline.
    """

    def __init__(self, spec: LidarSpec, robot: RobotSpec, mounts: tuple[Pose2D, ...] | None = None):
        self.spec, self.robot = spec, robot
        n, n_units = spec.n_beams, len(spec.mounts)
        sign = 1.0 if spec.rotation == "ccw" else -1.0
        span, divisor = (2.0 * math.pi, n) if spec.full_circle else (spec.field_of_view, n - 1)
        self.local_angles = spec.start_angle + sign * (span * np.arange(n) / divisor)  # lambda_k
        self.origins, self.directions = _beam_rays(spec.mounts, self.local_angles)  # the driver's
        self.mounts = spec.mounts if mounts is None else tuple(mounts)
        if len(self.mounts) != n_units:
            raise ValueError(f"mounts must give one pose per unit ({n_units}), got {len(self.mounts)}")
        self._cast_origins, self._cast_directions = (
            (self.origins, self.directions) if mounts is None else _beam_rays(self.mounts, self.local_angles))
        body = np.array(robot.outline)
        body_hits, _ = cast_rays(self.origins, self.directions, body, np.roll(body, -1, axis=0))
        self.visible = ~np.isfinite(body_hits)  # beams the robot's own body lets through
        self._blocked = np.flatnonzero(~self.visible)
        self._mount_yaws = np.array([m.yaw for m in self.mounts])
        self._unit_of_beam = np.repeat(np.arange(n_units), n)
        self._beam_bearings = self._mount_yaws[self._unit_of_beam] + np.tile(self.local_angles, n_units)  # mu + lambda
        self._step = sign * spec.angle_increment
        self._instant_fans = BeamFans(
            first=np.arange(n_units) * n, count=np.full(n_units, n), centre=np.array([(m.x, m.y) for m in self.mounts]),
            bearing=self._mount_yaws + spec.start_angle, step=np.full(n_units, self._step), slack=np.zeros(n_units))
        phases = np.array(spec.unit_phases)
        self.beam_times = ((phases - phases.min())[:, None] + np.arange(n) * spec.time_increment).reshape(-1)
        self.scan_span = float(self.beam_times.max())  # max tau: from the stamp to the last beam
        self._time_to_end = self.scan_span - self.beam_times  # >= 0: a scan never reaches past its end
        self._cos_max_incidence = math.cos(spec.max_incidence)
        rays = len(self.origins)  # origins, directions, fan first (+ end), centre, bearing, step, slack
        self._timed_buffers = (np.empty((rays, 2)), np.empty((rays, 2)), np.empty(rays + 1, dtype=np.int64),
                               np.empty((rays, 2)), np.empty(rays), np.empty(rays), np.empty(rays))

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    @property
    def timed(self) -> bool:
        return self.spec.scan_period > 0

    def for_episode(self, rng: np.random.Generator) -> LidarArray:
        """The array with this episode's mount calibration error drawn from ``rng`` (itself when
        the spec has none)."""
        spec = self.spec
        if spec.mount_sigma_xy == 0 and spec.mount_sigma_yaw == 0:
            return self
        mounts = perturbed_mounts(spec.mounts, spec.mount_sigma_xy, spec.mount_sigma_yaw, rng)
        return LidarArray(spec, self.robot, mounts)

    def true_ranges(self, motion: Pose2D | PoseTrack, starts: np.ndarray, ends: np.ndarray,
                    crowd: Crowd | None = None):
        """Noise-free ranges (n_rays,) of every beam, the segment each hit (-1: none/blocked; M + k:
        leg k of ``crowd``, M = len(starts)) and the cosine of its incidence angle.

        ``starts``/``ends`` are CCW outline edges in the world frame. ``motion`` is the robot's
        pose (a robot at rest, at time 0) or its recent `PoseTrack`; a scan ends at the track's last
        time. ``crowd``'s legs are met where they are at each beam's time (`dock_env.people`).
        """
        return self._cast(motion, starts, ends, crowd)[:3]

    def scan(self, motion: Pose2D | PoseTrack, starts: np.ndarray, ends: np.ndarray,
             rng: np.random.Generator, crowd: Crowd | None = None) -> LidarScan:
        """A noisy scan (arguments as in `true_ranges`): mixed pixels, Gaussian range noise, random,
        incidence and grazing-angle dropouts, range limits.

        Draws from ``rng``, per returned beam in index order: a standard normal (range noise), a
        uniform (dropout), and with mixed pixels on two more uniforms (mixing, weight).
        """
        spec = self.spec
        ranges, index, cos_incidence, stamp = self._cast(motion, starts, ends, crowd)
        hits = np.flatnonzero(index >= 0)
        noise, drop_draw = rng.standard_normal(len(hits)), rng.random(len(hits))
        if spec.mixed_pixel_probability > 0:
            mix_draw, mix_weight = rng.random(len(hits)), rng.random(len(hits))
            partner = discontinuity_partner(ranges.reshape(len(spec.mounts), spec.n_beams), spec.full_circle,
                                            spec.mixed_pixel_min_jump)
        else:  # empty draws switch mixing off in _measure
            mix_draw = mix_weight = np.empty(0)
            partner = np.empty(0, dtype=np.int64)
        beams, measured, points = np.empty(len(hits), dtype=np.int64), np.empty(len(hits)), np.empty((len(hits), 2))
        kept = _measure(ranges, cos_incidence, hits, noise, drop_draw, mix_draw, mix_weight, partner,
                        spec.mixed_pixel_probability, spec.range_sigma, spec.range_sigma_per_m,
                        spec.incidence_noise_gain, spec.dropout, spec.incidence_dropout_gain,
                        self._cos_max_incidence, spec.range_min, spec.range_max, self.origins, self.directions,
                        beams, measured, points)
        beams, measured, points = beams[:kept], measured[:kept], points[:kept]
        all_ranges = np.full(self.n_rays, np.inf)
        all_ranges[beams] = measured
        return LidarScan(all_ranges.reshape(len(spec.mounts), spec.n_beams), points, beams, self.beam_times[beams],
                         stamp, spec.time_increment, spec.scan_period)

    def _cast(self, motion: Pose2D | PoseTrack, starts: np.ndarray, ends: np.ndarray, crowd: Crowd | None = None):
        """(ranges, index, cos_incidence, stamp) of the scan ending at the motion's last time."""
        if self.timed:
            track = motion if isinstance(motion, PoseTrack) else PoseTrack.at_rest(motion)
            stamp = track.end_time - self.scan_span
            stamp_pose, fans, origins, directions = self._timed_rays(track)
            beam_times = track.end_time - self._time_to_end
        else:
            stamp, stamp_pose = (motion.end_time, motion.end_pose) if isinstance(motion, PoseTrack) else (0.0, motion)
            fans, origins, directions = self._instant_fans, self._cast_origins, self._cast_directions
            beam_times = np.array([stamp])
        inv = _world_to_robot(stamp_pose)
        s_r, e_r = starts @ inv[0] + inv[1], ends @ inv[0] + inv[1]
        ranges, index, cos_incidence = cast_fans(fans, origins, directions, s_r, e_r)
        if crowd:
            legs = cast_circles(origins, directions, crowd.leg_centres(beam_times) @ inv[0] + inv[1], crowd.radii)
            nearer = legs[0] < ranges
            ranges[nearer], index[nearer], cos_incidence[nearer] = (legs[0][nearer], len(starts) + legs[1][nearer],
                                                                    legs[2][nearer])
        ranges[self._blocked] = np.inf
        index[self._blocked] = -1
        return ranges, index, cos_incidence, stamp

    def _timed_rays(self, track: PoseTrack):
        """The stamp pose, and each beam's fan, origin and direction in frame R at the stamp (in
        buffers that the next timed scan overwrites)."""
        origins, directions, first, centre, bearing, step, slack = self._timed_buffers
        x, y, yaw, g = _timed_rays_kernel(track.times, track.poses, self.scan_span, self._time_to_end,
                                          self.spec.time_increment, self._unit_of_beam, self._cast_origins,
                                          self._cast_directions, self._beam_bearings, self._step, origins,
                                          directions, first, centre, bearing, step, slack)
        count = np.diff(first[:g + 1])
        fans = BeamFans(first[:g], count, centre[:g], bearing[:g], step[:g], slack[:g])
        return Pose2D(x, y, yaw), fans, origins, directions


@numba.njit(cache=True)
def _timed_rays_kernel(track_times, track_poses, span, time_to_end, time_increment, unit_of_beam, mount_origins,
                       mount_directions, beam_bearings, default_step, origins, directions, first, centre, bearing,
                       step, slack):
    """Fill each beam's origin and direction in frame R at the stamp, and the fans' arrays (with
    first[G] = the number of beams); return (x, y, yaw) of the stamp pose and the number of fans G.

    Beam b at time t_b has the pose T_{R_s R(t_b)} = (dx_b, dy_b, dpsi_b) relative to the stamp pose;
    its origin is (dx_b, dy_b) + Rot(dpsi_b) m_b, its direction Rot(dpsi_b) d_b and its bearing
    dpsi_b + mu_j + lambda_k. A fan is a run of beams of one unit within one track interval, where
    the pose moves at constant velocity (vx, vy, omega): bearings are evenly spaced, and from the
    fan's first beam a on, the pose is P(t_a) + (t_b - t_a) (vx, vy, omega) and Rot(dpsi) advances
    by Rot(omega dt) from beam to beam. A fan's centre is the midpoint of its first and last
    origins, its slack the largest distance of an origin from that centre.
    """
    end = track_times[-1]
    x_s, y_s, yaw_s, _, _ = pose_at(track_times, track_poses, end - span)
    c, s = math.cos(yaw_s), math.sin(yaw_s)
    n_beams, n_fans = len(time_to_end), 0
    last_bearing = np.empty(n_beams)
    x_a = y_a = yaw_a = t_a = interval_end = vx = vy = omega = cd = sd = cos_turn = sin_turn = 0.0
    for b in range(n_beams):
        t = end - time_to_end[b]
        if b == 0 or unit_of_beam[b] != unit_of_beam[b - 1] or t > interval_end:  # a new fan
            x_a, y_a, yaw_a, interval, (vx, vy, omega) = pose_at(track_times, track_poses, t)
            t_a, interval_end = t, track_times[interval + 1]  # interval -1 (at rest) ends at the track's start
            dpsi = yaw_a - yaw_s
            cd, sd = math.cos(dpsi), math.sin(dpsi)
            cos_turn, sin_turn = math.cos(omega * time_increment), math.sin(omega * time_increment)
            first[n_fans], bearing[n_fans] = b, dpsi + beam_bearings[b]
            n_fans += 1
        else:
            cd, sd = cd * cos_turn - sd * sin_turn, sd * cos_turn + cd * sin_turn
        elapsed = t - t_a
        dx, dy = x_a + elapsed * vx - x_s, y_a + elapsed * vy - y_s
        last_bearing[n_fans - 1] = yaw_a + elapsed * omega - yaw_s + beam_bearings[b]
        mx, my = mount_origins[b, 0], mount_origins[b, 1]
        origins[b, 0] = c * dx + s * dy + cd * mx - sd * my
        origins[b, 1] = -s * dx + c * dy + sd * mx + cd * my
        ux, uy = mount_directions[b, 0], mount_directions[b, 1]
        directions[b, 0] = cd * ux - sd * uy
        directions[b, 1] = sd * ux + cd * uy
    first[n_fans] = n_beams
    for g in range(n_fans):
        a, z = first[g], first[g + 1] - 1
        step[g] = (last_bearing[g] - bearing[g]) / (z - a) if z > a else default_step
        centre[g, 0] = 0.5 * (origins[a, 0] + origins[z, 0])
        centre[g, 1] = 0.5 * (origins[a, 1] + origins[z, 1])
        farthest = 0.0
        for b in range(a, z + 1):
            farthest = max(farthest, (origins[b, 0] - centre[g, 0]) ** 2 + (origins[b, 1] - centre[g, 1]) ** 2)
        slack[g] = math.sqrt(farthest)
    return x_s, y_s, yaw_s, n_fans


@numba.njit(cache=True)
def _measure(ranges, cos_incidence, hits, noise, drop_draw, mix_draw, mix_weight, partner, mix_probability,
             range_sigma, range_sigma_per_m, noise_gain, dropout, dropout_gain, cos_max_incidence, range_min,
             range_max, origins, directions, beams, measured, points):
    """The sensor model of every hit beam b = hits[i] with true range ranges[b]: a mixed pixel (when
    mix_draw is non-empty), measured = r + noise_i sigma(r, alpha), kept unless drop_draw_i < p(alpha),
    the incidence is beyond max_incidence or the measurement outside the range limits. Writes the
    kept beams, their ranges and their points origins_b + r directions_b; returns their number."""
    kept = 0
    for i in range(len(hits)):
        b, cos_alpha = hits[i], cos_incidence[hits[i]]
        r = ranges[b]
        if len(mix_draw) and partner[b] >= 0 and mix_draw[i] < mix_probability:
            r = mixed_range(r, ranges[partner[b]], mix_weight[i])
        sigma = (range_sigma + range_sigma_per_m * r) * incidence_noise_factor(cos_alpha, noise_gain)
        m = r + noise[i] * sigma
        if (drop_draw[i] >= incidence_dropout(cos_alpha, dropout, dropout_gain) and cos_alpha >= cos_max_incidence
                and range_min <= m <= range_max):
            beams[kept], measured[kept] = b, m
            points[kept, 0] = origins[b, 0] + m * directions[b, 0]
            points[kept, 1] = origins[b, 1] + m * directions[b, 1]
            kept += 1
    return kept


def _world_to_robot(robot_pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with p_R = p_W @ A + b for row vectors."""
    c, s = math.cos(robot_pose.yaw), math.sin(robot_pose.yaw)
    a = np.array([[c, -s], [s, c]])  # p_W @ a == R^T p_W as rows
    b = -np.array([robot_pose.x, robot_pose.y]) @ a
    return a, b
