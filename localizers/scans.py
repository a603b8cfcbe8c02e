"""Simulated scans at chosen robot poses, with the ground truth a localizer is judged against.

A `LabelledScan` holds the points (frame R), the true T_robot_cart and, per point, the
(kind, owner) of the solid its beam hit, e.g. ("rail", "target"), ("rail", "cart2"), ("wall", ...).
Scans come from the env's own scene builder and lidar model, so they are what
``CartDock-v0`` produces at that pose; poses along an approach are given by the robot centre's
distance before the cart mouth and an (y, yaw) offset from the cart axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dock_env.geometry import Pose2D, inverse
from dock_env.lidar import LidarArray
from dock_env.scenarios import build_scene
from dock_env.scene import Scene, outline_segments
from dock_env.specs import CartSpec, LidarSpec, RobotSpec


@dataclass(frozen=True, eq=False)
class LabelledScan:
    points: np.ndarray  # (N, 2) metres, frame R
    truth: Pose2D  # frame C in frame R
    kinds: np.ndarray  # (N,) str
    owners: np.ndarray  # (N,) str
    robot: Pose2D  # frame R in the world (= target's frame C)


class ScanSimulator:
    """Scans of one scenario's scene (built once from ``scene_seed``) at any robot pose."""

    def __init__(self, scenario: str, cart: CartSpec | None = None, lidar: LidarSpec | None = None,
                 robot: RobotSpec | None = None, scene_seed: int = 0, **scene_params):
        self.cart = cart or CartSpec()
        self.scene: Scene = build_scene(scenario, self.cart, np.random.default_rng(scene_seed), 1.0,
                                        start_offset=(0.0, 0.0), **scene_params)
        self.lidar = LidarArray(lidar or LidarSpec(), robot or RobotSpec())
        self._starts, self._ends = outline_segments(self.scene.solids)
        sizes = [len(s.outline) for s in self.scene.solids]
        self._solid_of_segment = np.repeat(np.arange(len(sizes)), sizes)

    def pose_before_mouth(self, distance: float, offset: tuple[float, float]) -> Pose2D:
        """Robot frame R in the world with its centre ``distance`` before the mouth, offset (y, yaw)."""
        return Pose2D(self.cart.mouth_x - distance, offset[0], offset[1])

    def scan(self, robot: Pose2D, rng: np.random.Generator) -> LabelledScan:
        """One noisy scan at ``robot`` (world frame) and the owner of every point."""
        scan = self.lidar.scan(robot, self._starts, self._ends, rng)
        _, segment, _ = self.lidar.true_ranges(robot, self._starts, self._ends)
        solids = [self.scene.solids[k] for k in self._solid_of_segment[segment[scan.beam_index]]]
        kinds = np.array([s.kind for s in solids], dtype=object)
        owners = np.array([s.owner for s in solids], dtype=object)
        return LabelledScan(scan.points, inverse(robot), kinds, owners, robot)


def resample(points: np.ndarray, size: int) -> np.ndarray:
    """``size`` points: a regular stride through ``points`` (kept in beam order), repeated if too few."""
    index = np.floor(np.arange(size) * len(points) / size).astype(int)
    return points[index]
