"""Trial protocols: the paper's 72-trial study (V-A), a harder set, and a resumable parallel runner.

A trial is one closed-loop docking attempt, fully named by a `TrialSpec`. Its seed comes from
``numpy.random.SeedSequence(base_seed, spawn_key=(condition, scenario, start, rep))`` and does
not depend on the localizer or controller: GR and CL (or raw and filtered) face the very same
scene, start, sensor noise and odometry drift, which makes the comparison paired.

Each finished trial is written atomically to ``DIR/trials/<trial_id>.json`` (its row and its
trajectory); a re-run skips trials whose file exists (refusing one saved from another spec), so an
interrupted study resumes where it stopped and never reads a half-written file. Ctrl-C (SIGINT)
stops a run within a fraction of a second: the worker processes ignore it, the driver cancels the
queued trials, ends the workers and raises `StudyInterrupted` with the number saved.
``trials.csv`` and ``trajectories.csv`` are then rebuilt, atomically, from those files, sorted by
trial id, so a serial run and a parallel run write the same bytes (except the wall-clock column
``loc_ms_median``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import zlib
from collections.abc import Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

import controllers
import dock_env
from controllers import belief
from dock_env import PAPER_SCENARIOS, PAPER_START_OFFSETS, LidarSpec, TaskSpec
from dock_env.realism import PROFILES, realism_kwargs
from experiments import env_overrides
from experiments.backends import check_backend
from experiments.io import TRAJECTORIES_CSV, TRIALS_CSV, TRIALS_DIR, write_atomic

CONDITIONS = ("paper", "hard", "worn")
# The harder set: noisier, lossier lidars and starts up to +-100 mm / +-20 deg.
HARD_LIDAR: dict = {"range_sigma": 0.005, "range_sigma_per_m": 0.005, "dropout": 0.10}
# The worn-drive set: the harder set with a worn drive, odometry reading 3 % long (RobotSpec.odom_scale_bias,
# on top of the default per-episode error) and a motor lag of 0.15 s (assumed figures for a worn, loaded drive)
WORN_ROBOT: dict = {"odom_scale_bias": 0.03, "motor_lag": 0.15}
HARD_OFFSET_LIMITS = (0.10, math.radians(20.0))
TRIAL_COLUMNS = ["trial_id", "condition", "scenario", "localizer", "controller", "start_y_mm", "start_yaw_deg",
                 "rep", "seed", "success", "collided", "final_phase", "x_err_mm", "y_err_mm", "yaw_err_deg",
                 "steps", "time_to_stop_s", "est_rate", "est_y_jitter_mm", "est_yaw_jitter_deg",
                 "belief_y_jitter_mm", "belief_yaw_jitter_deg", "loc_ms_median", "profile", "deskew",
                 "start_distance_m", "variant", "prior"]
TRAJECTORY_COLUMNS = ["trial_id", "scenario", "localizer", "controller", "t_s", "x_mm", "y_mm", "yaw_deg",
                      "est_x_mm", "est_y_mm", "est_yaw_deg"]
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
    env_overrides: str = ""  # changes to the env's specs and scene (experiments.env_overrides.encode)
    prior: bool = False  # the localization stage tracks the navigation prior (dock_env.localization_stage)
    policy_label: str = ""  # tells a saved policy from the controller's others ("": none): see controller_label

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
        if self.policy_label and not (self.controller_path and _is_name(self.policy_label)):
            raise ValueError("TrialSpec.policy_label must be letters, digits, '_' or '.' and needs a "
                             f"controller_path, got {self.policy_label!r}")

    @property
    def controller_label(self) -> str:
        """The controller's name in ids and the trials.csv column: ``controller``, or
        ``CONTROLLER@POLICY_LABEL`` for a labelled saved policy (two policies of one algorithm, e.g. the
        shipped PPO and a scan-CNN PPO, are then two methods of one study)."""
        return f"{self.controller}@{self.policy_label}" if self.policy_label else self.controller

    @property
    def trial_id(self) -> str:
        """Unique per trial; the ideal profile without de-skew, variant or prior at the task's start
        distance adds nothing (ids of earlier studies hold); another distance adds ``-d<mm>``."""
        extra = ("" if self.profile == "ideal" else f"-{self.profile}") + ("-deskew" if self.deskew else "")
        extra += (f"-{self.variant}" if self.variant else "") + ("-prior" if self.prior else "")
        if self.start_distance != DEFAULT_START_DISTANCE:
            extra += f"-d{round(self.start_distance * 1000)}"
        return (f"{self.condition}-{self.scenario}-{self.localizer}-{self.controller_label}{extra}"
                f"-s{self.start_index}-r{self.rep}")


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


def _check_choices(kind: str, given: Iterable[str], valid: Sequence[str]) -> list[str]:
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


def build_trials(localizers: Sequence[str] = ("gr", "cl"), controllers_: Sequence[str] = ("pid",),
                 scenarios: Sequence[str] = PAPER_SCENARIOS, reps: int = 3, base_seed: int = 0,
                 condition: str = "paper", starts: int | None = None,
                 controller_paths: dict[str, str] | None = None, profile: str = "ideal",
                 deskew: bool = False) -> list[TrialSpec]:
    """The trial list: scenarios x starts x reps x localizers x controllers.

    condition "paper": the paper's three start offsets (``starts`` limits them to the first n).
    condition "hard": ``starts`` (default 3) offsets drawn uniformly within HARD_OFFSET_LIMITS,
    the same for every scenario, with noisier lidars (HARD_LIDAR); condition "worn": the same
    offsets and lidars with a worn drive (WORN_ROBOT). ``controller_paths`` maps a
    learned controller's name ("ppo", "sac") to the saved policy its trials load. ``profile`` (a
    `dock_env.realism` profile) and ``deskew`` apply to every trial and leave the seeds as they are:
    the same trial under another profile faces the same scene, start and noise draws.
    """
    _check_choices("localizer", localizers, dock_env.localizer_names())
    if not list(controllers_):
        raise ValueError(f"no controller given; valid: {', '.join(controllers.names())} (optionally +FILTER)")
    for label in controllers_:
        controllers.parse_label(label)
    _check_choices("scenario", scenarios, dock_env.SCENARIOS)
    _check_choices("condition", [condition], CONDITIONS)
    _check_choices("realism profile", [profile], PROFILES)
    if not isinstance(deskew, bool):
        raise ValueError(f"deskew must be a bool, got {deskew!r}")
    if not (isinstance(reps, int) and reps >= 1):
        raise ValueError(f"reps must be an int >= 1, got {reps!r}")
    if condition == "paper":
        offsets = list(PAPER_START_OFFSETS[: starts or len(PAPER_START_OFFSETS)])
    else:
        rng = np.random.default_rng(np.random.SeedSequence(base_seed, spawn_key=(name_key("hard-starts"),)))
        y_max, yaw_max = HARD_OFFSET_LIMITS
        offsets = [(float(rng.uniform(-y_max, y_max)), float(rng.uniform(-yaw_max, yaw_max)))
                   for _ in range(starts or 3)]
    paths = dict(controller_paths or {})
    seeded = "hard" if condition == "worn" else condition  # worn trials face the hard trials' scenes and noise
    return [TrialSpec(condition, scenario, loc, ctrl, k, y, yaw, rep,
                      trial_seed(base_seed, seeded, scenario, k, rep), str(paths.get(ctrl, "")), profile, deskew)
            for scenario in scenarios for k, (y, yaw) in enumerate(offsets) for rep in range(reps)
            for loc in localizers for ctrl in controllers_]


def make_env(spec: TrialSpec):
    """The env of a trial: its scenario and localizer, the condition's lidar and drive, the trial's env
    overrides (`experiments.env_overrides`), the realism profile on top."""
    lidar = LidarSpec(**HARD_LIDAR) if spec.condition in ("hard", "worn") else LidarSpec()
    specs = env_overrides.env_kwargs(spec.env_overrides, lidar)
    lidar, task = specs.pop("lidar"), specs.pop("task")
    if spec.condition == "worn":
        specs["robot"] = replace(specs["robot"], **WORN_ROBOT)
    return gym.make(dock_env.ENV_ID, scenario=spec.scenario, localizer=spec.localizer, deskew=spec.deskew,
                    prior=spec.prior, **specs, **realism_kwargs(spec.profile, lidar=lidar, task=task))


def _jitter(errors: np.ndarray) -> float:
    finite = errors[np.isfinite(errors)]
    return float(np.std(finite)) if len(finite) > 1 else float("nan")


def run_one(spec: TrialSpec) -> dict:
    """Run one trial; return its CSV row and its trajectory (true pose in S, estimate in S)."""
    env = make_env(spec)
    params = {"path": spec.controller_path} if spec.controller_path else {}
    controller = controllers.make_from_label(spec.controller, **params)
    result = controllers.run_trial(env, controller, seed=spec.seed, start_offset=(spec.start_y, spec.start_yaw),
                                   start_distance=spec.start_distance)
    env.close()
    x_err, y_err, yaw_err = result.stop_errors
    est_err, belief_err = result.estimate_errors, result.belief_errors
    finite_ms = result.loc_ms[1:][result.loc_ms[1:] > 0]
    row = {
        "trial_id": spec.trial_id, "condition": spec.condition, "scenario": spec.scenario,
        "localizer": spec.localizer, "controller": spec.controller_label,
        "start_y_mm": round(spec.start_y * 1000, 6), "start_yaw_deg": round(math.degrees(spec.start_yaw), 6),
        "rep": spec.rep, "seed": spec.seed, "success": result.success, "collided": result.collided,
        "final_phase": result.final_phase, "x_err_mm": x_err * 1000, "y_err_mm": y_err * 1000,
        "yaw_err_deg": math.degrees(yaw_err), "steps": result.steps,
        "time_to_stop_s": result.steps * env.unwrapped.dt if result.terminated else float("nan"),
        "est_rate": float(np.mean(np.isfinite(result.raw_estimates[:, 0]))),
        "est_y_jitter_mm": _jitter(est_err[:, 1]) * 1000, "est_yaw_jitter_deg": math.degrees(_jitter(est_err[:, 2])),
        "belief_y_jitter_mm": _jitter(belief_err[:, 1]) * 1000,
        "belief_yaw_jitter_deg": math.degrees(_jitter(belief_err[:, 2])),
        "loc_ms_median": float(np.median(finite_ms)) if len(finite_ms) else 0.0,
        "profile": spec.profile, "deskew": spec.deskew, "start_distance_m": spec.start_distance,
        "variant": spec.variant, "prior": spec.prior,
    }
    estimate_in_s = _estimates_in_stop(result.raw_estimates, env.unwrapped.task.stop_distance)
    trajectory = {
        "t_s": result.times.tolist(), "x_mm": (result.truth_in_stop[:, 0] * 1000).tolist(),
        "y_mm": (result.truth_in_stop[:, 1] * 1000).tolist(),
        "yaw_deg": np.degrees(result.truth_in_stop[:, 2]).tolist(),
        "est_x_mm": (estimate_in_s[:, 0] * 1000).tolist(), "est_y_mm": (estimate_in_s[:, 1] * 1000).tolist(),
        "est_yaw_deg": np.degrees(estimate_in_s[:, 2]).tolist(),
    }
    return {"spec": asdict(spec), "row": row, "trajectory": trajectory}


def _estimates_in_stop(cart_in_robot: np.ndarray, stop_distance: float) -> np.ndarray:
    """Robot pose in S (``stop_distance`` before the pin) implied by each C-in-R estimate (NaN rows stay NaN)."""
    out = np.full_like(cart_in_robot, np.nan)
    for i, (x, y, yaw) in enumerate(cart_in_robot):
        if np.isfinite(x):
            out[i] = belief.robot_in_stop((float(x), float(y), float(yaw)), stop_distance)
    return out


def _trial_path(out: Path, trial_id: str) -> Path:
    return out / TRIALS_DIR / f"{trial_id}.json"


def _save_trial(out: Path, record: dict) -> None:
    write_atomic(_trial_path(out, record["row"]["trial_id"]), json.dumps(record, allow_nan=True))


class StudyInterrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C) stopped `run_trials`: ``saved`` of ``total`` trials are saved in ``out``,
    complete; the others are not. Running the same trial list into ``out`` again resumes."""

    def __init__(self, saved: int, total: int, out: str | Path):
        self.saved, self.total, self.out = saved, total, Path(out)
        super().__init__(self.message)

    @property
    def message(self) -> str:
        return f"{self.saved}/{self.total} trials saved in {self.out}; re-run the same command to resume"


def pending_trials(specs: Sequence[TrialSpec], out: str | Path) -> list[TrialSpec]:
    """The specs without a saved trial in ``out``.

    Raises ValueError if a saved trial of the same id was made from another spec (another seed,
    start offset or policy): ``out`` then holds another study, and resuming would mix the two."""
    out = Path(out)
    todo = []
    for spec in specs:
        path = _trial_path(out, spec.trial_id)
        if not path.exists():
            todo.append(spec)
            continue
        saved, wanted = spec_record(json.loads(path.read_text()).get("spec") or {}), spec_record(spec)
        if saved != wanted:
            differs = sorted(k for k in {**wanted, **saved} if saved.get(k) != wanted.get(k))
            raise ValueError(f"{path} was made for another trial ({', '.join(differs)} differ); "
                             "use another output folder, or delete its trials to start over")
    return todo


class _SigintGuard:
    """Turn SIGINT into a request the runner acts on at a safe point.

    While active (in the main thread), SIGINT sets ``requested``. With ``immediate`` it also raises
    KeyboardInterrupt at once, except inside ``deferred()`` (saving a trial), where it is raised on
    leaving. Elsewhere (another thread) signals keep their handlers and only KeyboardInterrupt counts.
    """

    def __init__(self, immediate: bool):
        self.immediate, self.requested, self._deferring = immediate, False, False
        self._previous: Any = None  # the SIGINT handler to restore

    def _handle(self, signum, frame) -> None:
        self.requested = True
        if self.immediate and not self._deferring:
            raise KeyboardInterrupt

    def __enter__(self) -> _SigintGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    @contextlib.contextmanager
    def deferred(self):
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self.requested:
            raise KeyboardInterrupt


def _worker_init() -> None:
    """Pool initializer: `init_worker`, and workers ignore SIGINT (Ctrl-C reaches the whole process
    group); the driver alone handles it and stops them."""
    init_worker()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # POSIX
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def _sigint_blocked():
    """Block SIGINT while workers are forked, so none starts before its initializer ignores it;
    a SIGINT meanwhile reaches the driver when this ends."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX: nothing to block
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the worker processes now (not after their current trial)."""
    pool.shutdown(wait=False, cancel_futures=True)
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
    else:  # no public API before 3.14: the executor's own table of its processes
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join()
    pool.shutdown(wait=True)


def _run_parallel(todo: Sequence[TrialSpec], jobs: int, save, guard: _SigintGuard) -> None:
    """Run ``todo`` on ``jobs`` worker processes, at most 2 x jobs trials in flight, saving each
    result in the driver as it arrives; stop within a poll period of a SIGINT."""
    queue = iter(todo)
    running: set = set()
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), initializer=_worker_init)

    def fill() -> None:
        while len(running) < 2 * jobs:
            spec = next(queue, None)
            if spec is None:
                return
            running.add(pool.submit(run_one, spec))

    try:
        with _sigint_blocked():
            fill()  # the first submit starts the workers
        while running:
            done, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
            for future in done:
                running.discard(future)
                save(future.result())
            if guard.requested:
                raise KeyboardInterrupt
            fill()
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown(wait=True)


def run_trials(specs: Sequence[TrialSpec], out: str | Path, jobs: int = 1, progress: bool = True,
               backend: str = "local", address: str | None = None) -> pd.DataFrame:
    """Run every spec not finished yet in ``out``; rebuild and return the trials table.

    ``backend`` "local": ``jobs`` worker processes on this machine (one job: in this process);
    "ray": Ray tasks (`experiments.ray_backend`) on a local instance of ``jobs`` CPUs, or on the
    cluster at ``address``. Either way the driver saves each record, and the rows are the same.

    SIGINT (Ctrl-C, to this process or its whole process group) stops the run within a fraction of
    a second: the workers are stopped, every finished trial is saved (complete files only) and
    `StudyInterrupted` (a KeyboardInterrupt) says how many; the same call resumes.
    """
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be an int >= 1, got {jobs!r}")
    check_backend(backend, address)
    out = Path(out)
    todo = pending_trials(specs, out)
    saved, bar = len(specs) - len(todo), None

    def save(record: dict) -> None:
        nonlocal saved, bar
        _save_trial(out, record)
        saved += 1
        if bar is None:  # made once a trial is back, after the workers are forked: no thread to fork
            bar = _progress(len(specs), saved - 1, progress)
        bar.update(1)

    serial = backend == "local" and (jobs == 1 or len(todo) <= 1)
    try:
        with _SigintGuard(immediate=serial) as guard:
            if serial:
                for spec in todo:
                    record = run_one(spec)
                    with guard.deferred():
                        save(record)
            elif backend == "ray" and todo:
                from experiments.ray_backend import run_on_ray

                run_on_ray(todo, jobs, save, guard, address)
            elif todo:
                _run_parallel(todo, jobs, save, guard)
    except KeyboardInterrupt:
        raise StudyInterrupted(saved, len(specs), out) from None
    finally:
        if bar is not None:
            bar.close()
    return write_tables(out, [s.trial_id for s in specs])


def init_worker() -> None:
    """Set up a worker process of the trial pool: one torch thread (the pool is the parallelism).

    A forked worker that inherits a parent's torch thread pool can hang at its first parallel
    torch operation (GNU OpenMP is not fork-safe), so the worker limits torch to one thread
    before any: through torch itself if the parent had imported it, else through OMP_NUM_THREADS
    for a later import. Both change this worker process only.
    """
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    else:
        os.environ.setdefault("OMP_NUM_THREADS", "1")


def _progress(total: int, done: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, desc="trials", unit="trial", disable=not enabled, leave=False)


def load_records(out: Path, trial_ids: Sequence[str]) -> list[dict]:
    return [json.loads(_trial_path(out, t).read_text()) for t in sorted(trial_ids)]


def write_tables(out: str | Path, trial_ids: Sequence[str]) -> pd.DataFrame:
    """trials.csv and trajectories.csv from the per-trial files, sorted by trial id."""
    out = Path(out)
    records = load_records(out, trial_ids)
    trials = pd.DataFrame([r["row"] for r in records], columns=TRIAL_COLUMNS)
    frames = []
    for r in records:
        traj = pd.DataFrame(r["trajectory"])
        for key in ("trial_id", "scenario", "localizer", "controller"):
            traj[key] = r["row"][key]
        frames.append(traj)
    trajectories = pd.concat(frames, ignore_index=True)[TRAJECTORY_COLUMNS] if frames else \
        pd.DataFrame(columns=TRAJECTORY_COLUMNS)
    write_atomic(out / TRIALS_CSV, trials.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / TRAJECTORIES_CSV, trajectories.to_csv(index=False, float_format="%.6g"))
    return trials
