"""The one name -> controller table, read by every module, the CLI and the error messages.

    controllers.make("pid", filter="ekf", kp=2.0)    # factory(**params) -> a controller with predict()
    controllers.register("mine", factory)            # then usable by name in studies and the CLI
    controllers.names()                              # every registered name

A study names a controller with an optional belief filter as one label, ``NAME[+FILTER]``
("pid", "pid+ekf", "ppo+ukf"): `parse_label` splits it into the name and ``filter=`` (the filter
names are `controllers.filters.FILTERS`, plus ``raw``: "ppo+raw" runs a policy trained on EKF
beliefs on raw ones; "pid+raw" is "pid").
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controllers.belief import RAW
from controllers.filters import FILTERS
from controllers.pid import PIDDockingController, PIDParams
from dock_env.factories import Registry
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


CONTROLLERS = Registry("controller", {"pid": _pid, "ppo": _learned("ppo"), "sac": _learned("sac")})
register = CONTROLLERS.register
names = CONTROLLERS.names


def make(name: str, **params):
    """A fresh controller ``name``; an unknown name or keyword raises ValueError listing the valid ones
    (keywords are checked against the factory's signature unless it takes ``**kwargs``)."""
    factory = CONTROLLERS.factory(name)
    signature = inspect.signature(factory).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.values()):
        unknown = sorted(set(params) - set(signature))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown} for controller {name!r}; valid: {', '.join(signature)}")
    return factory(**params)


def parse_label(label: str) -> tuple[str, dict]:
    """``"NAME[+FILTER]"`` -> (NAME, {"filter": FILTER} or {}), checked against both tables."""
    name, _, filter_name = str(label).partition("+")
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
