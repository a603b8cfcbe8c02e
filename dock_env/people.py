"""People walking through a scene: two round legs, a gait, a straight path.

A `WalkingPerson` walks from ``start`` to ``end`` (world frame, metres) at ``speed`` from
``start_time`` (sim seconds since reset) on; before it they stand at the start, after arriving at
the end. With L = |end - start|, u the unit direction of the path and n = (-u_y, u_x) its left
normal, the body has walked

    d(t) = clip(speed (t - start_time), 0, L)

and leg j (0: left, 1: right) of a person with step length s and stance width w stands at

    c_j(t) = start + (d + o(p_j)) u + (1/2 - j) w n,   p_j = (d + j s) mod 2 s,   o(p) = |p - s| - s/2.

For p in [0, s) the leg is in stance: o falls as fast as d grows, so the foot stays put on the
floor; for p in [s, 2 s) it swings forward at twice the walking speed. The legs alternate (half
a cycle apart), each step moves the body s. Each leg is a circle of radius ``leg_radius`` (a
shin ~0.1 m thick at a 2D lidar's height): the lidar casts against the circles at each beam's own
time (`dock_env.raycast.cast_circles`), and pymunk collides the robot with kinematic bodies
that follow c_j(t) sub-step by sub-step (`dock_env.world`). Everything is a function of time
only: a person adds no randomness to an episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WalkingPerson:
    """One person, as in the module docstring; lengths in m, times in s (defaults assumed: a
    normal walk of 1.2 m/s with 0.7 m steps)."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed: float = 1.2
    start_time: float = 0.0
    step_length: float = 0.7
    stance_width: float = 0.2
    leg_radius: float = 0.05

    def walked(self, times) -> np.ndarray:
        """d(t) for an array of times."""
        length = math.dist(self.start, self.end)
        return np.clip(self.speed * (np.asarray(times, dtype=float) - self.start_time), 0.0, length)

    def leg_centres(self, times) -> np.ndarray:
        """c_j(t): (T, 2, 2), leg j's centre at each of the T ``times``."""
        start, end = np.asarray(self.start, dtype=float), np.asarray(self.end, dtype=float)
        length = math.dist(self.start, self.end)
        u = (end - start) / length
        n = np.array([-u[1], u[0]])
        d = self.walked(times)[:, None]  # (T, 1)
        s = self.step_length
        phase = (d + np.array([0.0, s])) % (2.0 * s)  # (T, 2)
        along = d + np.abs(phase - s) - s / 2
        across = np.array([0.5, -0.5]) * self.stance_width
        return start + along[..., None] * u + across[None, :, None] * n


class Crowd:
    """The legs of several people together: centres (T, 2 P, 2) at any times and radii (2 P,)."""

    def __init__(self, people: Sequence[WalkingPerson]):
        self.people = tuple(people)
        self.radii = np.repeat([p.leg_radius for p in self.people], 2).astype(float)

    def __bool__(self) -> bool:
        return bool(self.people)

    def leg_centres(self, times) -> np.ndarray:
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if not self.people:
            return np.zeros((len(times), 0, 2))
        return np.concatenate([p.leg_centres(times) for p in self.people], axis=1)
