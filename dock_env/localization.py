"""The localizer contract, the one name -> localizer table, and the oracle.

A localizer maps a scan, (N, 2) points in frame R, to a `CartEstimate` of frame C in frame R,
or None when it finds no cart. The oracle instead reads the true pose (it declares
``uses_truth = True``) and adds noise: it lets controllers and policies be built and trained
without a real localizer in the loop.

## The registry
``LOCALIZERS`` maps a name to a factory ``factory(cart: CartSpec, **params) -> Localizer``; every
module, the CLI and every error message read it (through `localizer_names` and `make_localizer`).
A name may also be a label ``MODULE:ATTRIBUTE`` ("mypkg.myloc:MyLocalizer"): the module is
imported, the attribute is the factory, and it is registered under the label
(`dock_env.factories`); `parse_localizer_params` types ``KEY=VALUE`` text for any factory.
This package registers only "oracle". Scan-based localizers come from packages that declare an
entry point in the group ``cartdock.localizers`` (the `localizers` package declares one for
"gr", "gr_faithful" and "cl" in pyproject.toml): the entry point names a module whose import
calls `register_localizer`. They are loaded on the first lookup, so ``dock_env`` itself imports
no localizer package, and a third party can plug in either way: an entry point in its own
distribution, or ``localizers.register(name, factory)`` (the same table) at run time.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from importlib import import_module, metadata
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dock_env.factories import Registry
from dock_env.geometry import Pose2D, inverse, wrap_angle
from dock_env.specs import CartSpec, LidarSpec

ENTRY_POINT_GROUP = "cartdock.localizers"


@dataclass(frozen=True, eq=False)
class CartEstimate:
    """An estimate of frame C in frame R (the paper's A_robot^cart), taken from the scan stamped ``stamp``
    (sim time, s; None when the producer did not say)."""

    pose: Pose2D
    covariance: np.ndarray | None = None  # 3x3 over (x, y, yaw), or None if unknown
    debug: dict[str, Any] = field(default_factory=dict)
    stamp: float | None = None

    @property
    def matrix(self) -> np.ndarray:
        """T_robot_cart, 3x3."""
        return self.pose.matrix

    def inverse(self) -> np.ndarray:
        """T_cart_robot = T_robot_cart^-1, 3x3 (the paper's A_cart^robot)."""
        return inverse(self.pose).matrix

    def __eq__(self, other: object) -> bool:
        """Equal pose and covariance; ``debug`` and ``stamp`` describe the estimate and are not compared."""
        if not isinstance(other, CartEstimate):
            return NotImplemented
        if self.covariance is None or other.covariance is None:
            return self.pose == other.pose and self.covariance is other.covariance
        return self.pose == other.pose and bool(np.array_equal(self.covariance, other.covariance))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class PosePrior:
    """What the robot expects before it looks: frame C in frame R with a 3x3 covariance over
    (x, y, yaw), e.g. the navigation stack's hand-over pose or the belief carried forward by odometry.
    A localizer that takes ``estimate(points, prior=...)`` uses it to choose among candidate carts."""

    pose: Pose2D
    covariance: np.ndarray

    def __post_init__(self) -> None:
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
            raise ValueError(f"PosePrior.covariance must be a finite 3x3 array, got shape {cov.shape}")
        if np.max(np.abs(cov - cov.T)) > 1e-12 * max(1.0, float(np.max(np.abs(cov)))) or \
                np.min(np.linalg.eigvalsh(0.5 * (cov + cov.T))) <= 0:
            raise ValueError("PosePrior.covariance must be symmetric positive definite")
        object.__setattr__(self, "covariance", 0.5 * (cov + cov.T))

    def mahalanobis2(self, pose: Pose2D) -> float:
        """d^2 = r^T Sigma^-1 r with r = (x, y, wrap(yaw)) of ``pose`` minus the prior's."""
        r = np.array([pose.x - self.pose.x, pose.y - self.pose.y, wrap_angle(pose.yaw - self.pose.yaw)])
        return float(r @ np.linalg.solve(self.covariance, r))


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


def _load_plugins() -> None:
    """Import every module named by a ``cartdock.localizers`` entry point (once)."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        import_module(entry.value.split(":")[0])


_plugins_loaded = False
LOCALIZERS = Registry("localizer", {"oracle": OracleLocalizer}, on_lookup=_load_plugins, given=("cart", "lidar"))


def register_localizer(name: str, factory, *, replace: bool = False) -> None:
    """Add localizer ``name`` to the one table; then it is usable by name everywhere (``localizers.make``,
    ``gym.make("CartDock-v2", localizer=name)``, the CLI, studies, training). A taken name needs
    ``replace=True``; names hold no spaces, '+' or ':'. Without registering, the label
    ``MODULE:ATTRIBUTE`` names ``factory`` directly (it is imported and registered under the label).

    ``factory(cart: CartSpec, **params) -> localizer``, e.g. the localizer's class. The env's stage
    calls it with the env's `CartSpec` and, if the factory declares a ``lidar`` keyword, the env's
    `LidarSpec`; ``params`` are its own keywords (`parse_localizer_params` types them from text).
    The localizer it returns has:

    - ``estimate(points) -> CartEstimate | None``: ``points`` is the scan in frame R, a float
      ndarray of shape (N, 2) in metres, any N >= 0 (an empty or degenerate scan must give None,
      not raise). It returns frame C (the docking goal) in frame R, ``CartEstimate(pose=Pose2D(x,
      y, yaw), covariance=..., debug={...})``, or None when it finds no cart. The stage stamps the
      estimate with the scan's sim time unless ``stamp`` is set.
    - optionally ``estimate(points, prior=None)``: a ``prior`` keyword makes the stage (with
      ``prior=True``) pass a `PosePrior` of C in R, or None, to choose among candidate carts.
    - ``reset()``: forget any tracking state; called at every episode start.

    ``CartEstimate.covariance`` is the 3x3 covariance of the estimate's error over (x, y, yaw), in
    m^2, m rad and rad^2, yaw wrapped; None means unknown, and the belief filters then use their own
    default measurement noise (`controllers.filters`). It is the filters' measurement covariance R
    and their gate, so a too small one makes them reject good estimates, a too large one makes them
    slow."""
    LOCALIZERS.register(name, factory, replace=replace)


def parse_localizer_params(factory_or_name, items) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> the typed keywords of localizer ``factory_or_name`` (a name, a
    ``MODULE:ATTRIBUTE`` label or a factory), e.g. ``parse_localizer_params("gr", ["votes=6",
    "refine=false"]) == {"votes": 6, "refine": False}``; see `dock_env.factories.parse_params`. The
    keys are the factory's keywords (for "gr", "cl": the `GRParams`, `CLParams` fields) less cart and
    lidar; an unknown key or a bad value raises ValueError naming the key."""
    return LOCALIZERS.parse_params(factory_or_name, items)


def localizer_names() -> tuple[str, ...]:
    """Every registered localizer name, plugins included; ``label in localizer_names()`` also holds
    for a ``MODULE:ATTRIBUTE`` label that resolves (`dock_env.factories.Names`)."""
    return LOCALIZERS.names()


def takes_lidar(name: str) -> bool:
    """Whether the factory of localizer ``name`` declares a ``lidar`` keyword (it derives parameters
    from the sensor's `LidarSpec`)."""
    return "lidar" in inspect.signature(LOCALIZERS.factory(name)).parameters


def make_localizer(name: str, cart: CartSpec | None = None, lidar: LidarSpec | None = None, **params):
    """A fresh localizer ``name`` (or ``MODULE:ATTRIBUTE`` label) for ``cart`` (and, if its factory
    takes one, ``lidar``); unknown names raise ValueError listing the valid ones, a keyword the
    factory lacks and a lidar for a factory without one ValueError too."""
    LOCALIZERS.factory(name)
    if cart is not None and not isinstance(cart, CartSpec):
        raise ValueError(f"cart must be a CartSpec, got {type(cart).__name__}")
    if lidar is not None:
        if not takes_lidar(name):
            raise ValueError(f"localizer {name!r} takes no lidar (its factory has no lidar keyword)")
        params["lidar"] = lidar
    return LOCALIZERS.make(name, cart or CartSpec(), **params)


def resolve_localizer(localizer, cart: CartSpec, lidar: LidarSpec | None = None):
    """The env's ``localizer`` argument as an object (or None): a registered name (made for ``cart``
    and, if its factory takes one, the env's ``lidar``), an object with ``estimate(points)`` (or the
    oracle's ``estimate_from_truth``), or None."""
    if localizer is None or isinstance(localizer, OracleLocalizer):
        return localizer
    if isinstance(localizer, str):
        return make_localizer(localizer, cart, lidar if lidar is not None and takes_lidar(localizer) else None)
    if not hasattr(localizer, "estimate"):
        raise ValueError(f"localizer must be a name ({', '.join(localizer_names())}), an object with "
                         f"estimate(points), or None; got {type(localizer).__name__}")
    return localizer
