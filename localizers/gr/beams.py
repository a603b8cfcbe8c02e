"""A lidar's beams against a rail face: where each unit's next beams beyond a point would hit the
face's line, and how likely each of them was to return (the far-end model of
`localizers.gr.refine`, step 4, whose kernel ``_next_beam_hits`` computes what follows; it lives
there because a cached numba kernel is not recompiled when a kernel it calls from another module
changes).

Geometry, in a frame whose u axis runs along the face line v = f (the refinement's rail frame).
Unit j sits at (m_u, m_v) facing psi_j; its beam k leaves at beta_k = psi_j + lambda_0 + s k dtheta
(s = +1 for a counter-clockwise unit, -1 for a clockwise one; `dock_env.specs.LidarSpec`). A ray at
beta from the unit meets the line at range t = (f - m_v) / sin beta (a hit only for t > 0), at

    u(beta) = m_u + (f - m_v) cot beta,   du / dbeta = -(f - m_v) / sin^2 beta,

so along the face the hits move away from the robot as beta turns toward the line's direction,
and the spacing of successive hits is r^2 dtheta / |f - m_v| = r dtheta / sin g with g the grazing
angle. The face's normal is the v axis, so the incidence from the normal has cos alpha = |sin beta|.

A beam is *censored* (it could not have returned, whatever the rail does) when it does not exist
(outside a partial field of view), meets the line behind the unit, arrives beyond
``max_incidence`` (cos alpha < cos max_incidence), or at a range outside [range_min, range_max];
a unit on the far side of the face (f - m_v of the wrong sign) sees the face's back and censors
every beam. Otherwise it returns with probability 1 - p(alpha), the lidar's dropout model
(`dock_env.sensor_effects.incidence_dropout`): p(alpha) = p_0 + (1 - p_0)(1 - exp(-g (sec alpha - 1))).

Which beam saw a point. The driver turns a range into a point from the nominal mount along the
beam's nominal direction, so a point's bearing from the unit that measured it lies on that unit's
beam grid: its fractional index phi = s wrap(bearing - psi_j - lambda_0) / dtheta is an integer
k_0. The next beams along the face are k_0 + d, k_0 + 2 d, ... with d = -s sign(f - m_v) (the sign
of du / dk). For a unit that did not see the point, k_0 = round(phi) is its nearest beam, and the
beams counted from k_0 + d can only lie farther along the face than its true next beam: that
widens, never narrows, the interval the refinement derives. Assumptions: the unit is at rest
during the scan (a de-skewed point is moved off its beam by the robot's motion over the sweep,
under a beam here, and a skewed scan's faces are where the sweep saw them) and nothing between
the unit and the face blocks the next beams.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from dock_env.specs import LidarSpec


class BeamModel(NamedTuple):
    """What the far-end model reads from a `LidarSpec`: the nominal mounts (J, 3) (x, y, yaw in frame
    R), the beam grid, the censoring limits and the dropout and range-noise models (a named tuple, so
    the compiled refinement reads its fields)."""

    mounts: np.ndarray
    step: float  # dtheta, rad
    start: float  # lambda_0, rad
    sweep: float  # s = +1 (ccw) or -1 (cw)
    n_beams: int
    full_circle: bool
    cos_max_incidence: float
    range_min: float
    range_max: float
    dropout: float
    dropout_gain: float
    range_sigma: float
    range_sigma_per_m: float
    noise_gain: float


MOUNT_DIGITS = 9  # mounts are read to 1 nm / 1 nrad (`beam_model`)


def beam_model(lidar: LidarSpec) -> BeamModel:
    """The `BeamModel` of ``lidar``. Its mounts are rounded to ``MOUNT_DIGITS`` decimals (1 nm,
    1 nrad, far below any calibration), so that a unit rebuilt from a bag's transforms (a
    quaternion round trip, 1e-16 off: `experiments.ros.scans.lidar_spec_from_scans`) gives the
    estimates made online bit for bit."""
    if not isinstance(lidar, LidarSpec):
        raise ValueError(f"lidar must be a LidarSpec, got {type(lidar).__name__}")
    mounts = np.round(np.array([[m.x, m.y, m.yaw] for m in lidar.mounts], dtype=float), MOUNT_DIGITS)
    return BeamModel(mounts, float(lidar.angle_increment), float(lidar.start_angle),
                     1.0 if lidar.rotation == "ccw" else -1.0, int(lidar.n_beams), bool(lidar.full_circle),
                     math.cos(lidar.max_incidence), float(lidar.range_min), float(lidar.range_max),
                     float(lidar.dropout), float(lidar.incidence_dropout_gain), float(lidar.range_sigma),
                     float(lidar.range_sigma_per_m), float(lidar.incidence_noise_gain))
