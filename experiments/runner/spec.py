"""`TrialSpec`: one closed-loop docking attempt, fully named, and its seed.

A trial's seed comes from ``numpy.random.SeedSequence(base_seed, spawn_key=(condition, scenario,
start, rep))`` and does not depend on the localizer or controller: GR and CL (or raw and filtered)
face the very same scene, start, sensor noise and odometry drift, which makes every comparison
paired. `spec_record` is a spec as saved (trial files, the study manifest): fields at their
defaults are left out, so a field added later leaves earlier results folders resumable.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, asdict, dataclass, fields

import numpy as np

from dock_env import TaskSpec
from dock_env.realism import PROFILES
from experiments.runner import env_overrides

DEFAULT_START_DISTANCE = TaskSpec().start_distance  # m (paper V-A: 1.36)


@dataclass(frozen=True)
class TrialSpec:
    condition: str
    scenario: str
    localizer: str  # a registered localizer name (dock_env.localizer_names())
    controller: str  # a controller label NAME[+FILTER] (controllers.parse_label)
    start_index: int
    start_y: float  # m
    start_yaw: float  # rad
    rep: int
    seed: int
    controller_path: str = ""  # a saved policy for a learned controller ("": the shipped one)
    profile: str = "ideal"  # a realism profile (dock_env.realism.PROFILES)
    deskew: bool = False  # de-skew rotating scans by odometry before localizing
    start_distance: float = DEFAULT_START_DISTANCE  # m, robot centre to the cart mouth at the start
    variant: str = ""  # names what env_overrides change (a robustness family, a sensitivity setting)
    env_overrides: str = ""  # changes to the env's specs and scene (experiments.runner.env_overrides.encode)
    prior: bool = False  # the localization stage tracks the navigation prior (dock_env.localization_stage)
    policy_label: str = ""  # tells a saved policy from the controller's others ("": none): see controller_label
    localizer_params: str = ""  # KEY=VALUE;... for the localizer's factory ("": its defaults): see localizer_label
    docking: str = ""  # "": one approach; else the docking behaviour's KEY=VALUE;... (controllers.docking.make_params)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"unknown realism profile {self.profile!r}; valid: {', '.join(PROFILES)}")
        if not isinstance(self.prior, bool):
            raise ValueError(f"TrialSpec.prior must be a bool, got {self.prior!r}")
        if self.env_overrides and not self.variant:
            raise ValueError("TrialSpec.env_overrides needs a variant: the name that keeps its trial ids apart")
        if self.variant and not _is_name(self.variant):
            raise ValueError(f"TrialSpec.variant must be letters, digits, '_' or '.', got {self.variant!r}")
        if self.env_overrides:
            env_overrides.check_scene(self.env_overrides, self.scenario)
        if self.localizer_params != canonical_params(self.localizer_params.split(";")):
            raise ValueError("TrialSpec.localizer_params must be KEY=VALUE items joined by ';', sorted by key "
                             f"(canonical_params), got {self.localizer_params!r}")
        if self.docking:
            from controllers.docking import make_params

            make_params(self.docking)  # ValueError naming a bad key or value
            if self.docking != canonical_params(self.docking.split(";")):
                raise ValueError("TrialSpec.docking must be KEY=VALUE items joined by ';', sorted by key "
                                 f"(canonical_params), got {self.docking!r}")
        if self.policy_label and not (self.controller_path and _is_name(self.policy_label)):
            raise ValueError("TrialSpec.policy_label must be letters, digits, '_' or '.' and needs a "
                             f"controller_path, got {self.policy_label!r}")

    @property
    def localizer_label(self) -> str:
        """The localizer's name in ids and the trials.csv column: ``localizer``, or ``LOCALIZER@p<crc>``
        with the CRC-32 of its parameters (the same localizer with other parameters is another method)."""
        if not self.localizer_params:
            return self.localizer
        return f"{self.localizer}@p{zlib.crc32(self.localizer_params.encode()):08x}"

    @property
    def controller_label(self) -> str:
        """The controller's name in ids and the trials.csv column: ``controller``, or
        ``CONTROLLER@POLICY_LABEL`` for a labelled saved policy (two policies of one algorithm, e.g. the
        shipped PPO and a scan-CNN PPO, are then two methods of one study)."""
        return f"{self.controller}@{self.policy_label}" if self.policy_label else self.controller

    @property
    def trial_id(self) -> str:
        """Unique per trial; the ideal profile without de-skew, variant or prior at the task's start
        distance adds nothing (ids of earlier studies hold); another distance adds ``-d<mm>``. A
        ``MODULE:ATTRIBUTE`` label's ':' reads '..' (never in a module path), so an id is a file name
        on every system."""
        extra = ("" if self.profile == "ideal" else f"-{self.profile}") + ("-deskew" if self.deskew else "")
        extra += (f"-{self.variant}" if self.variant else "") + ("-prior" if self.prior else "")
        if self.docking:  # "max_retries=3;verify_scale=0.5" -> "-dock-max_retries3-verify_scale0.5"
            extra += "-dock-" + self.docking.replace("=", "").replace(";", "-")
        if self.start_distance != DEFAULT_START_DISTANCE:
            extra += f"-d{round(self.start_distance * 1000)}"
        methods = f"{self.localizer_label}-{self.controller_label}".replace(":", "..")
        return f"{self.condition}-{self.scenario}-{methods}{extra}-s{self.start_index}-r{self.rep}"


def canonical_params(items) -> str:
    """``KEY=VALUE`` texts as `TrialSpec.localizer_params` holds them: stripped, sorted by key, joined
    by ';' ("" for none)."""
    pairs = [tuple(part.strip() for part in str(item).partition("=")[::2]) for item in items if str(item).strip()]
    return ";".join(f"{k}={v}" for k, v in sorted(pairs))


def spec_record(spec: TrialSpec | dict) -> dict:
    """A trial's fields as saved (its trial file's ``spec``, the study manifest's trial list), less
    those at their defaults: a field added to `TrialSpec` later, with a default that keeps the old
    behaviour, leaves the records of earlier results folders as they were, so they still resume."""
    record = asdict(spec) if isinstance(spec, TrialSpec) else dict(spec)
    return {k: v for k, v in record.items() if k not in _SPEC_DEFAULTS or v != _SPEC_DEFAULTS[k]}


def _is_name(text: str) -> bool:
    """Letters, digits, '_' or '.': safe in a trial id and a file name."""
    return text.replace("_", "").replace(".", "").isalnum()


_SPEC_DEFAULTS = {f.name: f.default for f in fields(TrialSpec) if f.default is not MISSING}


def check_choices(kind: str, given: Iterable[str], valid: Sequence[str]) -> list[str]:
    given = list(given)
    bad = [g for g in given if g not in valid]
    if bad or not given:
        raise ValueError(f"unknown {kind} {bad or '(none given)'}; valid: {', '.join(valid)}")
    return given


def name_key(name: str) -> int:
    """A stable integer for a name, for SeedSequence spawn keys."""
    return zlib.crc32(name.encode())


def trial_seed(base_seed: int, condition: str, scenario: str, start_index: int, rep: int) -> int:
    key = (name_key(condition), name_key(scenario), start_index, rep)
    return int(np.random.SeedSequence(base_seed, spawn_key=key).generate_state(1)[0])

