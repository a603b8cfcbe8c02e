"""`LidarView`: where the cart's mouth is in C and where the lidars are in R, from the env's specs:
what decides whether GR reads the along-rail position from the legs or from the far ends."""

from __future__ import annotations

from dataclasses import dataclass

from dock_env.specs import CartSpec, LidarSpec


@dataclass(frozen=True)
class LidarView:
    """``mouth_x``: x of the mouth plane in C (m); ``lidars``: (x, y) of each unit in R (m)."""

    mouth_x: float
    lidars: tuple[tuple[float, float], ...]

    @classmethod
    def of(cls, cart: CartSpec, lidar: LidarSpec) -> LidarView:
        return cls(cart.mouth_x, tuple((m.x, m.y) for m in lidar.mounts))


DEFAULT_VIEW = LidarView.of(CartSpec(), LidarSpec())
