"""SE(2) geometry: the shared vocabulary of frames.

A `Pose2D(x, y, yaw)` read as "frame B in frame A" maps a point p_B to
p_A = R(yaw) p_B + (x, y); its homogeneous matrix is

    T_A_B = [[cos -sin x],
             [sin  cos y],
             [0    0   1]].

`compose(T_A_B, T_B_C) = T_A_C` and `inverse(T_A_B) = T_B_A`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle(angle):
    """Wrap an angle (scalar or array, rad) into [-pi, pi)."""
    if isinstance(angle, float | int):  # the hot path: plain Python arithmetic, no numpy round trip
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    wrapped = (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: translation (x, y) in metres and heading yaw in radians."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        x, y, yaw = float(self.x), float(self.y), float(self.yaw)
        if not math.isfinite(x + y + yaw):  # one test on the hot path; a non-finite sum is then inspected
            for name, value in (("x", x), ("y", y), ("yaw", yaw)):
                if not math.isfinite(value):
                    raise ValueError(f"Pose2D.{name} must be finite, got {value!r}")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "yaw", yaw)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 homogeneous transform of this pose."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> Pose2D:
        """The pose of a 3x3 rigid homogeneous transform (its rotation part is trusted)."""
        m = np.asarray(matrix, dtype=float)
        if m.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {m.shape}")
        return cls(m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0]))

    def transform_points(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) points from this pose's frame into its parent frame."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, s], [-s, c]])  # R^T, so that pts @ R^T == (R pts^T)^T
        return pts @ rot + (self.x, self.y)

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


IDENTITY = Pose2D(0.0, 0.0, 0.0)


def compose(a_b: Pose2D, b_c: Pose2D) -> Pose2D:
    """T_A_C = T_A_B * T_B_C, in closed form (no matrix product)."""
    c, s = math.cos(a_b.yaw), math.sin(a_b.yaw)
    return Pose2D(
        a_b.x + c * b_c.x - s * b_c.y,
        a_b.y + s * b_c.x + c * b_c.y,
        wrap_angle(a_b.yaw + b_c.yaw),
    )


def inverse(a_b: Pose2D) -> Pose2D:
    """T_B_A = T_A_B^-1 = (R^T, -R^T t)."""
    c, s = math.cos(a_b.yaw), math.sin(a_b.yaw)
    return Pose2D(-c * a_b.x - s * a_b.y, s * a_b.x - c * a_b.y, wrap_angle(-a_b.yaw))


def relative(a_b: Pose2D, a_c: Pose2D) -> Pose2D:
    """T_B_C = T_A_B^-1 T_A_C: frame C expressed in frame B, both given in A."""
    return compose(inverse(a_b), a_c)
