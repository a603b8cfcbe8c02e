"""The localizer contract shared by the env and the `localizers` package, and the oracle.

A localizer maps a scan, (N, 2) points in frame R, to a `CartEstimate` of frame C in frame R,
or None when it finds no cart. The oracle instead reads the true pose (it declares
``uses_truth = True``) and adds noise: it lets controllers and policies be built and trained
without a real localizer in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dock_env.geometry import Pose2D, inverse
from dock_env.specs import CartSpec


@dataclass(frozen=True, eq=False)
class CartEstimate:
    """An estimate of frame C in frame R (the paper's A_robot^cart)."""

    pose: Pose2D
    covariance: np.ndarray | None = None  # 3x3 over (x, y, yaw), or None if unknown
    debug: dict[str, Any] = field(default_factory=dict)

    @property
    def matrix(self) -> np.ndarray:
        """T_robot_cart, 3x3."""
        return self.pose.matrix

    def inverse(self) -> np.ndarray:
        """T_cart_robot = T_robot_cart^-1, 3x3 (the paper's A_cart^robot)."""
        return inverse(self.pose).matrix

    def __eq__(self, other: object) -> bool:
        """Equal pose and covariance; ``debug`` is diagnostic and not compared."""
        if not isinstance(other, CartEstimate):
            return NotImplemented
        if self.covariance is None or other.covariance is None:
            return self.pose == other.pose and self.covariance is other.covariance
        return self.pose == other.pose and bool(np.array_equal(self.covariance, other.covariance))

    __hash__ = None  # type: ignore[assignment]


@runtime_checkable
class Localizer(Protocol):
    def estimate(self, points: np.ndarray) -> CartEstimate | None: ...

    def reset(self) -> None: ...


class OracleLocalizer:
    """Truth plus Gaussian noise (sigma_xy m, sigma_yaw rad) and random dropouts (None)."""

    uses_truth = True

    def __init__(self, cart: CartSpec | None = None, sigma_xy: float = 0.003,
                 sigma_yaw: float = math.radians(0.3), dropout: float = 0.0):
        for name, value in (("sigma_xy", sigma_xy), ("sigma_yaw", sigma_yaw)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"OracleLocalizer.{name} must be >= 0, got {value!r}")
        if not (math.isfinite(dropout) and 0 <= dropout <= 1):
            raise ValueError(f"OracleLocalizer.dropout must be in [0, 1], got {dropout!r}")
        self.cart = cart or CartSpec()
        self.sigma_xy, self.sigma_yaw, self.dropout = sigma_xy, sigma_yaw, dropout
        self.covariance = np.diag([sigma_xy**2, sigma_xy**2, sigma_yaw**2])

    def estimate_from_truth(self, truth: Pose2D, rng: np.random.Generator) -> CartEstimate | None:
        """A noisy copy of the true T_robot_cart; the rng is always advanced by 4 draws."""
        draw_drop, nx, ny, nyaw = rng.random(), *rng.standard_normal(3)
        if draw_drop < self.dropout:
            return None
        pose = Pose2D(truth.x + self.sigma_xy * nx, truth.y + self.sigma_xy * ny,
                      truth.yaw + self.sigma_yaw * nyaw)
        return CartEstimate(pose, self.covariance.copy(), {"truth": truth})

    def reset(self) -> None:
        """The oracle keeps no state."""


LOCALIZER_NAMES = ("gr", "gr_faithful", "cl", "oracle")  # the scan-based ones live in `localizers`


def resolve_localizer(localizer, cart: CartSpec):
    """Turn the env's ``localizer`` argument into an object (or None).

    "oracle" is built here; "gr" and "cl" come from the `localizers` package, imported on
    first use because that package itself builds on this one.
    """
    if localizer is None or isinstance(localizer, OracleLocalizer):
        return localizer
    if isinstance(localizer, str):
        if localizer == "oracle":
            return OracleLocalizer(cart)
        if localizer in LOCALIZER_NAMES:
            import localizers

            return localizers.make(localizer, cart=cart)
        raise ValueError(f"unknown localizer {localizer!r}; valid: {', '.join(LOCALIZER_NAMES)}, "
                         "a Localizer object or None")
    if not hasattr(localizer, "estimate"):
        raise ValueError(f"localizer must be a name ({', '.join(LOCALIZER_NAMES)}), an object with "
                         f"estimate(points), or None; got {type(localizer).__name__}")
    return localizer
