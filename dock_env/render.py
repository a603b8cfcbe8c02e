"""Top-down drawing of a docking scene with OpenCV, kept apart from world building.

The view is fixed to the docking bay: world x (into the cart) points right, world y up.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from dock_env.geometry import Pose2D, compose

COLOURS = {  # RGB
    "background": (245, 245, 240), "rail": (60, 60, 70), "wall": (150, 120, 90),
    "pallet": (190, 150, 80), "robot": (40, 110, 200), "points": (220, 30, 30),
    "estimate": (20, 160, 60), "stop": (160, 60, 200), "trail": (120, 170, 230),
}


class SceneView:
    """Maps world metres to pixels over a window [x_min, x_max] x [y_min, y_max]."""

    def __init__(self, x_range=(-3.4, 1.4), y_range=(-1.6, 1.6), pixels_per_m: float = 150.0):
        self.x_min, self.x_max = x_range
        self.y_min, self.y_max = y_range
        self.scale = pixels_per_m
        self.width = int(round((self.x_max - self.x_min) * pixels_per_m))
        self.height = int(round((self.y_max - self.y_min) * pixels_per_m))

    def to_pixels(self, points) -> np.ndarray:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        u = (pts[:, 0] - self.x_min) * self.scale
        v = (self.y_max - pts[:, 1]) * self.scale
        return np.round(np.stack([u, v], axis=1)).astype(np.int32)

    def draw(self, solids, robot_outline_world: np.ndarray, points_world: np.ndarray,
             estimate_world: Pose2D | None, stop_world: Pose2D, trail: np.ndarray) -> np.ndarray:
        image = np.empty((self.height, self.width, 3), dtype=np.uint8)
        image[:] = COLOURS["background"]
        for solid in solids:
            for part in solid.parts:
                cv2.fillPoly(image, [self.to_pixels(part)], COLOURS[solid.kind])
        self._frame(image, stop_world, COLOURS["stop"], 0.15)
        if len(trail) > 1:
            cv2.polylines(image, [self.to_pixels(trail)], False, COLOURS["trail"], 2, cv2.LINE_AA)
        cv2.polylines(image, [self.to_pixels(robot_outline_world)], True, COLOURS["robot"], 2,
                      cv2.LINE_AA)
        if estimate_world is not None:
            self._frame(image, estimate_world, COLOURS["estimate"], 0.3)
        px = self.to_pixels(points_world)
        inside = (px[:, 0] >= 1) & (px[:, 0] < self.width - 1) & (px[:, 1] >= 1) & (px[:, 1] < self.height - 1)
        for du in (-1, 0, 1):  # 3x3 dots, vectorised
            for dv in (-1, 0, 1):
                image[px[inside, 1] + dv, px[inside, 0] + du] = COLOURS["points"]
        return image

    def _frame(self, image: np.ndarray, pose: Pose2D, colour, length: float) -> None:
        origin = self.to_pixels([(pose.x, pose.y)])[0]
        x_tip = compose(pose, Pose2D(length, 0.0, 0.0))
        y_tip = compose(pose, Pose2D(0.0, length / 2, 0.0))
        for tip in (x_tip, y_tip):
            end = self.to_pixels([(tip.x, tip.y)])[0]
            cv2.arrowedLine(image, tuple(int(v) for v in origin), tuple(int(v) for v in end), colour, 2,
                            cv2.LINE_AA, tipLength=0.25)
        cv2.circle(image, tuple(int(v) for v in origin), 4, colour, -1, cv2.LINE_AA)


def robot_outline(pose: Pose2D, outline) -> np.ndarray:
    return pose.transform_points(np.array(outline))


def heading_label(pose: Pose2D) -> str:
    return f"x={pose.x * 1000:+.0f} mm  y={pose.y * 1000:+.0f} mm  yaw={math.degrees(pose.yaw):+.1f} deg"
