"""Name -> localizer registry: ``make("gr" | "cl", cart=CartSpec(), **params)``.

Keyword parameters are the fields of the localizer's parameter dataclass (`GRParams`,
`CLParams`); an unknown name or keyword, or an invalid value, raises ValueError naming it.
"""

from __future__ import annotations

from dock_env.specs import CartSpec
from localizers.cl import CLLocalizer, CLParams
from localizers.common import build_params
from localizers.gr import GRLocalizer, GRParams

REGISTRY = {"gr": (GRLocalizer, GRParams), "cl": (CLLocalizer, CLParams)}
NAMES = tuple(REGISTRY)


def make(name: str, cart: CartSpec | None = None, **params):
    """A fresh localizer ``name`` for ``cart`` with parameters ``params`` (defaults otherwise)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown localizer {name!r}; valid names: {', '.join(NAMES)}")
    if cart is not None and not isinstance(cart, CartSpec):
        raise ValueError(f"cart must be a CartSpec, got {type(cart).__name__}")
    cls, params_cls = REGISTRY[name]
    return cls(cart, build_params(params_cls, name, params))
