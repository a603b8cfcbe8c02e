"""Top-down drawing of a docking scene with OpenCV, kept apart from world building.

The view is fixed to the docking bay: world x (into the cart) points right, world y up. The world
frame is the target cart's frame C, so the true C is drawn at the world origin. A legend (bottom
left) names every mark and a scale bar (bottom right) gives the metres; the top left is left free
for a caption.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from dock_env.geometry import IDENTITY, Pose2D, compose

COLOURS = {  # RGB
    "background": (245, 245, 240), "rail": (60, 60, 70), "wall": (150, 120, 90),
    "pallet": (190, 150, 80), "tote": (90, 150, 170), "person": (230, 120, 40),
    "robot": (40, 110, 200), "points": (220, 30, 30),
    "estimate": (20, 160, 60), "truth": (20, 20, 20), "stop": (160, 60, 200), "trail": (120, 170, 230),
    "text": (20, 20, 20), "panel": (255, 255, 255),
}
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.45
#: (swatch kind, colour key, text) of each legend row, top to bottom.
LEGEND = (("box", "rail", "cart rails"), ("box", "wall", "walls"), ("box", "pallet", "pallets"),
          ("box", "tote", "totes"), ("box", "person", "people's legs"),
          ("outline", "robot", "robot, heading"), ("line", "trail", "path so far"),
          ("dots", "points", "lidar returns"), ("frame", "stop", "stop frame S"),
          ("frame", "truth", "cart frame C, true"), ("frame", "estimate", "cart frame C, estimated"))


def _point(p) -> tuple[int, int]:
    return int(p[0]), int(p[1])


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
             estimate_world: Pose2D | None, stop_world: Pose2D, trail: np.ndarray,
             legs: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The scene as an RGB image. ``robot_outline_world`` is :func:`robot_outline`'s polygon
        (RobotSpec.outline's corners, counter-clockwise from the rear right, so the front edge
        runs from corner 1 to corner 2); ``legs``: people's leg centres (K, 2) and radii (K,)."""
        image = np.empty((self.height, self.width, 3), dtype=np.uint8)
        image[:] = COLOURS["background"]
        for solid in solids:
            for part in solid.parts:
                cv2.fillPoly(image, [self.to_pixels(part)], COLOURS[solid.kind])
        for centre, radius in zip(*(legs or ((), ())), strict=True):
            cv2.circle(image, _point(self.to_pixels(centre)[0]), max(1, round(radius * self.scale)),
                       COLOURS["person"], -1, cv2.LINE_AA)
        if len(trail) > 1:
            cv2.polylines(image, [self.to_pixels(trail)], False, COLOURS["trail"], 2, cv2.LINE_AA)
        self._robot(image, self.to_pixels(robot_outline_world))
        self._frame(image, stop_world, "stop", 0.15)
        if estimate_world is not None:
            self._frame(image, estimate_world, "estimate", 0.3)
        self._frame(image, IDENTITY, "truth", 0.3)
        self._dots(image, self.to_pixels(points_world))
        self._legend(image)
        self._scale_bar(image)
        return image

    def _dots(self, image: np.ndarray, px: np.ndarray) -> None:
        inside = (px[:, 0] >= 1) & (px[:, 0] < image.shape[1] - 1) & (px[:, 1] >= 1) & (px[:, 1] < image.shape[0] - 1)
        for du in (-1, 0, 1):  # 3x3 dots, vectorised
            for dv in (-1, 0, 1):
                image[px[inside, 1] + dv, px[inside, 0] + du] = COLOURS["points"]

    @staticmethod
    def _robot(image: np.ndarray, corners: np.ndarray) -> None:
        """The body outline and, at its front edge, a filled triangle pointing the heading."""
        cv2.polylines(image, [corners], True, COLOURS["robot"], 2, cv2.LINE_AA)
        front = corners[1:3].astype(float)
        nose = front.mean(axis=0)
        back = nose + 0.3 * (corners.mean(axis=0) - nose)
        triangle = np.array([back + 0.3 * (front[0] - nose), nose, back + 0.3 * (front[1] - nose)])
        triangle = triangle.round().astype(np.int32)
        cv2.fillPoly(image, [triangle], COLOURS["robot"], cv2.LINE_AA)

    def _frame(self, image: np.ndarray, pose: Pose2D, kind: str, length: float) -> None:
        """x (long) and y (half length) axes of ``pose``; the true C thin with a hollow origin, so
        an estimate drawn under it still shows."""
        colour = COLOURS[kind]
        thin = kind == "truth"
        origin = _point(self.to_pixels([(pose.x, pose.y)])[0])
        for tip in (compose(pose, Pose2D(length, 0.0, 0.0)), compose(pose, Pose2D(0.0, length / 2, 0.0))):
            end = _point(self.to_pixels([(tip.x, tip.y)])[0])
            cv2.arrowedLine(image, origin, end, colour, 1 if thin else 3, cv2.LINE_AA, tipLength=0.25)
        cv2.circle(image, origin, 6 if thin else 4, colour, 1 if thin else -1, cv2.LINE_AA)

    def _legend(self, image: np.ndarray) -> None:
        row, pad, swatch = 16, 6, 22
        width = swatch + 3 * pad + max(cv2.getTextSize(t, FONT, FONT_SCALE, 1)[0][0] for *_, t in LEGEND)
        top = image.shape[0] - pad - row * len(LEGEND) - 2 * pad
        cv2.rectangle(image, (pad, top), (pad + width, image.shape[0] - pad), COLOURS["panel"], -1)
        cv2.rectangle(image, (pad, top), (pad + width, image.shape[0] - pad), (180, 180, 180), 1)
        for k, (shape, key, text) in enumerate(LEGEND):
            y = top + pad + row * k + row // 2
            x0, x1 = 2 * pad, 2 * pad + swatch
            self._swatch(image, shape, key, x0, x1, y)
            cv2.putText(image, text, (x1 + pad, y + 4), FONT, FONT_SCALE, COLOURS["text"], 1, cv2.LINE_AA)

    @staticmethod
    def _swatch(image: np.ndarray, shape: str, key: str, x0: int, x1: int, y: int) -> None:
        colour = COLOURS[key]
        if shape == "box":
            cv2.rectangle(image, (x0, y - 4), (x1, y + 4), colour, -1)
        elif shape == "outline":
            cv2.rectangle(image, (x0, y - 5), (x1, y + 5), colour, 2)
            cv2.fillPoly(image, [np.array([(x1 - 8, y - 4), (x1 - 2, y), (x1 - 8, y + 4)], np.int32)], colour)
        elif shape == "line":
            cv2.line(image, (x0, y), (x1, y), colour, 2, cv2.LINE_AA)
        elif shape == "dots":
            for x in range(x0 + 2, x1, 6):
                cv2.rectangle(image, (x - 1, y - 1), (x + 1, y + 1), colour, -1)
        else:  # frame
            thin = key == "truth"
            cv2.arrowedLine(image, (x0 + 3, y + 3), (x1, y + 3), colour, 1 if thin else 2, cv2.LINE_AA, tipLength=0.3)
            cv2.arrowedLine(image, (x0 + 3, y + 3), (x0 + 3, y - 6), colour, 1 if thin else 2, cv2.LINE_AA,
                            tipLength=0.4)

    def _scale_bar(self, image: np.ndarray, metres: float = 0.5) -> None:
        length = int(round(metres * self.scale))
        x1, y = image.shape[1] - 16, image.shape[0] - 16
        x0 = x1 - length
        cv2.line(image, (x0, y), (x1, y), COLOURS["text"], 2)
        for x in (x0, x1):
            cv2.line(image, (x, y - 5), (x, y + 5), COLOURS["text"], 2)
        text = f"{metres:g} m"
        (w, _), _ = cv2.getTextSize(text, FONT, FONT_SCALE, 1)
        cv2.putText(image, text, ((x0 + x1 - w) // 2, y - 8), FONT, FONT_SCALE, COLOURS["text"], 1, cv2.LINE_AA)


def robot_outline(pose: Pose2D, outline) -> np.ndarray:
    return pose.transform_points(np.array(outline))


def format_signed(value: float, digits: int = 0) -> str:
    """``value`` with an explicit sign and ``digits`` decimals; a value that rounds to zero prints
    as +0 (never -0)."""
    rounded = round(float(value), digits) + 0.0  # -0.0 + 0.0 is +0.0
    return f"{rounded:+.{digits}f}"


def heading_label(pose: Pose2D) -> str:
    return (f"x={format_signed(pose.x * 1000)} mm  y={format_signed(pose.y * 1000)} mm  "
            f"yaw={format_signed(math.degrees(pose.yaw), 1)} deg")
