"""Name -> localizer registry: ``make("gr" | "gr_faithful" | "cl", cart=CartSpec(), **params)``.

"gr_faithful" is GR exactly as the paper describes it (``refine=False``); "gr" adds the
refinement stage.

Keyword parameters are the fields of the localizer's parameter dataclass (`GRParams`,
`CLParams`); an unknown name or keyword, or an invalid value, raises ValueError naming it.
"""

from __future__ import annotations

from dock_env.specs import CartSpec
from localizers.cl import CLLocalizer, CLParams
from localizers.common import build_params
from localizers.gr import GRLocalizer, GRParams

# name -> (class, parameter dataclass, defaults that differ from the dataclass's)
REGISTRY = {"gr": (GRLocalizer, GRParams, {}), "gr_faithful": (GRLocalizer, GRParams, {"refine": False}),
            "cl": (CLLocalizer, CLParams, {})}
NAMES = tuple(REGISTRY)


def make(name: str, cart: CartSpec | None = None, **params):
    """A fresh localizer ``name`` for ``cart`` with parameters ``params`` (defaults otherwise)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown localizer {name!r}; valid names: {', '.join(NAMES)}")
    if cart is not None and not isinstance(cart, CartSpec):
        raise ValueError(f"cart must be a CartSpec, got {type(cart).__name__}")
    cls, params_cls, defaults = REGISTRY[name]
    return cls(cart, build_params(params_cls, name, {**defaults, **params}))
