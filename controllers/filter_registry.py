"""The belief filters by name: `FILTERS` and `make_filter`.

``ekf`` and ``ukf`` (C in R), ``ekf_scale`` and ``ukf_scale`` (plus the odometry gain), all in
`controllers.filters`; ``ekf_far_end`` (plus the bias of GR's far-end readings,
`controllers.far_end_filter`), which also needs to know where the lidars and the cart's mouth
are (a `LidarView`, from the env's specs).
"""

from __future__ import annotations

from controllers.far_end_filter import FarEndEKF
from controllers.filters import PoseEKF, PoseFilter, PoseUKF, ScaleEKF, ScaleUKF
from controllers.lidar_view import LidarView

_REGISTRY: dict[str, type[PoseFilter]] = {"ekf": PoseEKF, "ukf": PoseUKF, "ekf_scale": ScaleEKF,
                                          "ukf_scale": ScaleUKF, "ekf_far_end": FarEndEKF}
FILTERS = tuple(_REGISTRY)


def make_filter(name: str, view: LidarView | None = None, **params) -> PoseFilter:
    """A new filter by name (`FILTERS`); params override the fields of its params class
    (`controllers.filters.PoseFilterParams` and its subclasses). ``view`` (where the lidars and the
    mouth are; None: the default specs') goes to the filters that use it and is ignored by the others."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown filter {name!r}; valid: {', '.join(FILTERS)}")
    cls = _REGISTRY[name]
    return cls(view=view, **params) if getattr(cls, "uses_view", False) else cls(**params)
