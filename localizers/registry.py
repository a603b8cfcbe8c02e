"""GR, the paper's GR and CL in the one localizer table (`dock_env.localization.LOCALIZERS`).

    localizers.make("gr" | "gr_faithful" | "cl" | "oracle" | any registered name, cart=CartSpec(), **params)
    localizers.register("mine", factory)      # factory(cart, **params) -> object with estimate(points)
    localizers.make("mypkg.myloc:MyLocalizer", cart=CartSpec())   # MODULE:ATTRIBUTE: imported, then registered
    localizers.parse_params("gr", ["votes=6", "refine=false"])    # -> {"votes": 6, "refine": False}

"gr_faithful" is GR exactly as the paper describes it (``refine=False``); "gr" adds the
refinement stage. ``GR_READINGS`` names the other readings of the paper's ambiguous GR steps
(README, "Auditing the paper's GR"), each ``gr_faithful`` with one `GRParams` field changed:

| name | GRParams |
|---|---|
| ``gr_faithful_longer`` | ``descriptor_points="longer"`` |
| ``gr_faithful_completed`` | ``length_filter="completed"`` |
| ``gr_faithful_start`` | ``complete_anchor="start"`` |
| ``gr_faithful_range`` | ``primary_frame="range"`` |
| ``gr_faithful_perpendicular`` | ``secondary_shift="perpendicular"`` |
| ``gr_faithful_similarity`` | ``transform="similarity"`` |
 Keyword parameters are the fields of the localizer's parameter dataclass
(`GRParams`, `CLParams`); an unknown name or keyword, or an invalid value, raises ValueError
naming it. The GR factories also take ``lidar=LidarSpec`` (the env's localization stage passes its
own): the parameters that are properties of the sensor (`localizers.gr.sensor`) are then derived
from it, and an explicit keyword still overrides them. CL takes no lidar: its one sensor-bound
parameter, the DBSCAN eps, is the paper's 30 cm. This module is the ``cartdock.localizers`` entry
point of the distribution, so the env finds these names without importing this package itself.
"""

from __future__ import annotations

from typing import cast

from dock_env.factories import ParamsFactory
from dock_env.localization import localizer_names, make_localizer, parse_localizer_params, register_localizer
from dock_env.specs import CartSpec, LidarSpec
from dock_env.validation import build
from localizers.cl import CLLocalizer, CLParams
from localizers.gr import GRLocalizer, GRParams
from localizers.gr.sensor import sensor_params


def _factory(cls, params_cls, name: str, derive=None, **defaults):
    """factory(cart, **params) -> cls(cart, params_cls(**defaults, **params)), validated. With
    ``derive`` (lidar -> params) the factory also takes ``lidar=LidarSpec``: the parameters derived
    from it come first, so ``defaults`` and ``params`` override them."""

    owner = f"{params_cls.__name__} (localizer {name!r})"

    def make_one(cart: CartSpec, **params):
        return cls(cart, build(params_cls, {**defaults, **params}, owner=owner))

    def make_for_lidar(cart: CartSpec, lidar: LidarSpec | None = None, **params):
        return make_one(cart, **{**({} if lidar is None else derive(lidar)), **params})

    settings = ", ".join(f"{k}={v!r}" for k, v in defaults.items())
    make_one.__doc__ = f"{cls.__name__} with {params_cls.__name__}({settings})"
    for factory in (make_one, make_for_lidar):  # the keys of parse_params
        cast(ParamsFactory, factory).params_type = params_cls
    if derive is None:
        return make_one
    make_for_lidar.__doc__ = f"{make_one.__doc__}; lidar=LidarSpec sets {derive.__name__}(lidar) first"
    return make_for_lidar


register_localizer("gr", _factory(GRLocalizer, GRParams, "gr", sensor_params), replace=True)
register_localizer("gr_faithful", _factory(GRLocalizer, GRParams, "gr_faithful", sensor_params, refine=False),
                   replace=True)
register_localizer("cl", _factory(CLLocalizer, CLParams, "cl"), replace=True)

#: The other readings of the paper's GR: localizer name -> the GRParams it changes from gr_faithful's.
GR_READINGS = {"gr_faithful_longer": {"descriptor_points": "longer"},
               "gr_faithful_completed": {"length_filter": "completed"},
               "gr_faithful_start": {"complete_anchor": "start"},
               "gr_faithful_range": {"primary_frame": "range"},
               "gr_faithful_perpendicular": {"secondary_shift": "perpendicular"},
               "gr_faithful_similarity": {"transform": "similarity"}}
for _name, _reading in GR_READINGS.items():
    register_localizer(_name, _factory(GRLocalizer, GRParams, _name, sensor_params, refine=False, **_reading),
                       replace=True)

make = make_localizer
register = register_localizer
names = localizer_names
parse_params = parse_localizer_params
