"""The one name -> controller table, read by every module, the CLI and the error messages.

    controllers.make("pid", filter="ekf", kp=2.0)    # factory(**params) -> a controller with predict()
    controllers.register("mine", factory)            # then usable by name in studies and the CLI
    controllers.names()                              # every registered name
    controllers.make_from_label("mypkg.myctrl:MyController+ekf")   # MODULE:ATTRIBUTE: imported, then registered
    controllers.parse_params("pid", ["kp=2.0"])      # KEY=VALUE text -> typed keywords for make

A study names a controller with an optional belief filter as one label, ``NAME[+FILTER]``
("pid", "pid+ekf", "ppo+ukf"): `parse_label` splits it into the name and ``filter=`` (the filter
names are `controllers.filters.FILTERS`, plus ``raw``: "ppo+raw" runs a policy trained on EKF
beliefs on raw ones; "pid+raw" is "pid").
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from controllers.belief import RAW
from controllers.filter_registry import FILTERS
from controllers.graceful import make_graceful
from controllers.pid import PIDDockingController, PIDParams
from dock_env.factories import ParamsFactory, Registry
from dock_env.validation import build

ControllerFactory = Callable[..., Any]


def _pid(filter: str | None = None, filter_params: dict | None = None, path=None, **params) -> PIDDockingController:
    """PID pure pursuit; keywords are `PIDParams` fields, plus the belief ``filter`` and its ``filter_params``.

    ``path``: a saved residual policy (`controllers.learned.ResidualAction`) whose base PID to run,
    without the learned correction: its JSON's ``residual_base`` parameters (the keywords override
    them). That PID alone is the ablation that shows what the learning adds."""
    if path is not None:
        params = {**residual_base(path), **params}
    pid = build(PIDParams, params, owner="PIDParams (controller 'pid'; also filter, filter_params, path)")
    return PIDDockingController(pid, filter=filter, **(filter_params or {}))


cast(ParamsFactory, _pid).params_type = PIDParams  # the keys of parse_params

#: `PIDParams` of "pid_fast": the shipped residual policy's base PID (its JSON's ``residual_base``,
#: controllers/policies/README.md, where these three were chosen). On the paper protocol it stops in
#: 5.0 s against PID's 7.8 s, with a lateral sd of 0.10 mm against 0.08 mm.
FAST_PID = {"v_max": 0.4, "slow_distance": 0.25, "align_distance": 0.8}


def _pid_fast(filter: str | None = None, filter_params: dict | None = None, **params) -> PIDDockingController:
    """PID with `FAST_PID` (keywords override its fields): the drive's top speed, and a shorter slow-down.

    Under sensing where the far ends cannot correct odometry, the error left at the stop is
    odometry's drift from the mouth to the stop, which grows with the time that takes (white
    velocity noise: sd sigma_v sqrt(dt T)); a quicker final approach leaves less of it. The realism
    study measures it beside "pid" (docs/studies/realism.md)."""
    return _pid(filter=filter, filter_params=filter_params, **{**FAST_PID, **params})


cast(ParamsFactory, _pid_fast).params_type = PIDParams


def residual_base(path) -> dict:
    """The `PIDParams` fields a saved residual policy (model zip ``path``, its JSON beside it) runs
    on ({} for default PID); ValueError if the policy is not a residual one."""
    import json

    from controllers import policy_io

    zip_path = Path(path).with_suffix(".zip")
    config_file = policy_io.config_path(zip_path)
    if not config_file.is_file():
        raise FileNotFoundError(f"policy config not found: {config_file}")
    config = json.loads(config_file.read_text())
    if not config.get("residual"):
        raise ValueError(f"{zip_path} is not a residual policy (its JSON has no 'residual' bound): it has no base PID")
    return dict(config.get("residual_base") or {})


def _learned(algo: str) -> ControllerFactory:
    def build(path=None, device: str = "cpu", filter: str | None = None, filter_params: dict | None = None):
        from controllers.learned import LearnedController
        from controllers.scan_policy import ScanPolicyController, is_scan_cnn_policy

        if is_scan_cnn_policy(algo, path):
            if filter is not None or filter_params:
                raise ValueError(f"{path} is a scan-CNN policy: it reads lidar ranges, no belief, so filter= "
                                 "does not apply")
            return ScanPolicyController(algo, path, device=device)
        return LearnedController(algo, path, device=device, filter=filter, **(filter_params or {}))

    build.__doc__ = (f"a saved {algo.upper()} policy: path (default: the shipped one, if any), device, and the "
                     "belief filter its features are computed from (a scan-CNN policy takes none)")
    return build


CONTROLLERS = Registry("controller", {"pid": _pid, "pid_fast": _pid_fast, "ppo": _learned("ppo"),
                                      "sac": _learned("sac"), "graceful": make_graceful},
                       given=("filter",))
names = CONTROLLERS.names


def register(name: str, factory: ControllerFactory, *, replace: bool = False) -> None:
    """Add controller ``name`` to the one table; then it is usable by name and in labels
    (``NAME+ekf``) everywhere. A taken name needs ``replace=True``; names hold no spaces, '+' or ':'.
    Without registering, the label ``MODULE:ATTRIBUTE[+FILTER]`` names ``factory`` directly.

    ``factory(**params) -> controller``; a label's ``+FILTER`` arrives as ``filter=FILTER`` (a factory
    without a ``filter`` keyword takes no filter). The controller has SB3's
    ``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``, the
    action in [-1, 1]^2; `controllers.run_trial` binds it to the env's specs."""
    CONTROLLERS.register(name, factory, replace=replace)


def make(name: str, **params):
    """A fresh controller ``name`` (or ``MODULE:ATTRIBUTE`` label); an unknown name or keyword raises
    ValueError listing the valid ones (keywords are checked against the factory's signature unless it
    takes ``**kwargs``)."""
    return CONTROLLERS.make(name, **params)


def parse_params(factory_or_name, items) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> the typed keywords of controller ``factory_or_name`` (a name, a
    ``MODULE:ATTRIBUTE`` label or a factory), e.g. ``parse_params("pid", ["kp=2", "lookahead=0.5"])``;
    see `dock_env.factories.parse_params`. The keys are the factory's keywords (for "pid": the
    `PIDParams` fields, and path) less ``filter``, which a label's ``+FILTER`` gives; a label's
    ``+FILTER`` is ignored here. An unknown key or a bad value raises ValueError naming the key."""
    if isinstance(factory_or_name, str):
        factory_or_name = parse_label(factory_or_name)[0]
    return CONTROLLERS.parse_params(factory_or_name, items)


def parse_label(label: str) -> tuple[str, dict]:
    """``"NAME[+FILTER]"`` -> (NAME, {"filter": FILTER} or {}), checked against both tables; NAME may be
    a ``MODULE:ATTRIBUTE`` label."""
    name, _, filter_name = str(label).partition("+")
    if ":" in name:
        CONTROLLERS.factory(name)  # ValueError naming the module or the attribute
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r} in {label!r}; valid: {', '.join(names())} "
                         f"(optionally +{'/+'.join(FILTERS)})")
    if not filter_name:
        return name, {}
    if filter_name not in (*FILTERS, RAW):
        raise ValueError(f"unknown filter {filter_name!r} in {label!r}; valid: {', '.join((*FILTERS, RAW))}")
    return name, {"filter": filter_name}


def make_from_label(label: str, **params):
    """The controller a study label names, e.g. ``make_from_label("pid+ekf")``."""
    name, filter_params = parse_label(label)
    return make(name, **filter_params, **params)


def labels(filters: bool = True) -> tuple[str, ...]:
    """Every ``NAME[+FILTER]`` label (the CLI's choices)."""
    return tuple(f"{n}+{f}" if f else n for n in names() for f in (("",) + (FILTERS if filters else ())))
