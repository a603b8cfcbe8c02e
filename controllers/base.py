"""What every controller shares: the specs bound from its env, per-environment episode slots, and
the one check of what ``predict`` is given (`checked_observation`).

A controller acts in the env it is bound to: ``controller.bind(env)`` (``run_trial`` does it)
reads that env's stop distance, control period and drive limits (`EnvBinding`) and its observation
space, so nothing is a copy of a default spec. ``predict`` follows stable-baselines3's
``PolicyPredictor``: one observation or a batch, with one episode slot per batch row, cleared by
``reset()`` or by ``episode_start`` flags, so ``predict(..., state=None)`` is always valid.

Valid input is a member of the bound env's observation space (or a batch of members); anything
else raises ValueError naming what is wrong, and for every valid input the command is finite and
in [-1, 1]^2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces

from controllers.lidar_view import DEFAULT_VIEW, LidarView
from dock_env.geometry import Pose2D

# the 'estimate' vector's fields by index (`dock_env.env`'s table; est_age only in CartDock-v1)
ESTIMATE_FIELDS = ("est_valid", "cart_x", "cart_y", "cart_cos_yaw", "cart_sin_yaw", "odom_v", "odom_omega", "est_age")


def checked_observation(value, space: spaces.Box[np.floating], name: str = "observation",
                        fields: tuple[str, ...] = ()) -> tuple[np.ndarray, bool]:
    """``value`` as a float64 batch of shape (n, *space.shape), n >= 1, and whether it was a single
    observation (then n = 1); ValueError naming the first thing that makes it no member of the
    float Box ``space`` (or a batch of members):

    - its type: None, or anything numpy does not read as an array of real numbers (bool, int, float);
    - its shape: neither ``space.shape`` nor (n, *space.shape);
    - a non-finite value: NaN, +-inf, or a magnitude above the largest number of ``space.dtype``
      (float32: 3.4e38; 1e308 is finite in float64 but overflows to inf in the space's dtype);
    - a value outside [space.low, space.high] once rounded to ``space.dtype`` (the env clips what it
      reports to these bounds).

    The message gives the entry's batch row (batches only), its index and, for a 1-D space, its name
    ``fields[index]``, e.g. "observation holds a non-finite value at index 2 (cart_y = 1e+308, which
    overflows float32, the observation space's dtype)".
    """
    try:
        obs = np.asarray(value)
    except ValueError:  # ragged nesting
        raise ValueError(f"{name} must be an array of numbers, got a ragged {type(value).__name__} (rows of "
                         "different lengths)") from None
    if obs.dtype.kind not in "biuf":
        got = type(value).__name__ if obs.ndim == 0 else f"{type(value).__name__} of dtype {obs.dtype}"
        raise ValueError(f"{name} must be an array of numbers, got {got}")
    shape = tuple(space.shape)
    single = obs.shape == shape
    if not single and not (obs.ndim == len(shape) + 1 and obs.shape[1:] == shape and len(obs) > 0):
        raise ValueError(f"{name} has shape {obs.shape}, expected {shape} or a batch (n, {', '.join(map(str, shape))}) "
                         f"with n >= 1")
    batch = obs.reshape((1, *shape)).astype(np.float64) if single else obs.astype(np.float64)

    def entry(where: np.ndarray) -> tuple[str, float]:
        index = tuple(int(i) for i in where[1:])
        at = f"index {index[0]}" if len(index) == 1 else f"index {index}"
        at = at if single else f"row {int(where[0])}, {at}"
        named = len(index) == 1 and index[0] < len(fields)
        label = fields[index[0]] if named else f"{name}[{', '.join(map(str, index))}]"
        return f"{at} ({label}", float(batch[tuple(where)])

    largest = float(np.finfo(space.dtype).max)
    bad = ~(np.abs(batch) <= largest)  # NaN compares false
    if bad.any():
        at, v = entry(np.argwhere(bad)[0])
        why = f", which overflows {np.dtype(space.dtype).name}, the observation space's dtype" if np.isfinite(v) else ""
        raise ValueError(f"{name} holds a non-finite value at {at} = {v!r}{why})")
    rounded = batch.astype(space.dtype)
    low, high = np.broadcast_to(space.low, shape), np.broadcast_to(space.high, shape)
    outside = (rounded < low) | (rounded > high)
    if outside.any():
        where = np.argwhere(outside)[0]
        at, v = entry(where)
        index = tuple(where[1:])
        raise ValueError(f"{name} is outside the observation space at {at} = {v!r}, bounds "
                         f"[{float(low[index]):g}, {float(high[index]):g}])")
    return batch, single


@dataclass(frozen=True)
class EnvBinding:
    """The env facts a controller acts on: S lies ``stop_distance`` before the pin, one call every
    ``dt`` s, actions in [-1, 1] scaled by ``v_max`` (m/s) and ``omega_max`` (rad/s); ``view``: where
    the env's lidars and the cart's mouth are (the far-end filter reads it)."""

    stop_distance: float
    dt: float
    v_max: float
    omega_max: float
    view: LidarView = DEFAULT_VIEW

    @classmethod
    def of(cls, env) -> EnvBinding:
        """The binding of a CartDock env (any wrapper of one; an env without cart and lidar specs, such
        as a training curriculum of several, gets the default specs' view)."""
        base = env.unwrapped
        binding = cls.from_specs(base.task, base.robot)
        if hasattr(base, "cart") and hasattr(base, "lidar_spec"):
            binding = replace(binding, view=LidarView.of(base.cart, base.lidar_spec))
        return binding

    @classmethod
    def from_specs(cls, task, robot) -> EnvBinding:
        """The binding of an env with this `TaskSpec` and `RobotSpec`."""
        return cls(task.stop_distance, task.control_dt, robot.v_max, robot.omega_max)


class BatchedController:
    """Base of the shipped controllers: ``bind``, ``reset``, ``predict`` and the first slot's ``belief``.

    Subclasses implement ``_new_slot()`` (one episode's state) and ``_act(slots, batch,
    deterministic) -> (n, 2)`` actions for a batch of checked observations; one whose input is not
    the env's 'estimate' vector overrides ``_observation_space(env)`` and ``observation_fields``.
    """

    observation_fields: tuple[str, ...] = ESTIMATE_FIELDS

    def __init__(self) -> None:
        self.binding: EnvBinding | None = None
        self.observation_space: spaces.Space | None = None
        self._slots: list[Any] = []

    def bind(self, env) -> BatchedController:
        """Act in ``env`` from now on (its specs and observation space); forgets every episode slot."""
        self.binding = EnvBinding.of(env)
        self._check_binding(self.binding)
        self.observation_space = self._observation_space(env)
        self.reset()
        return self

    def _observation_space(self, env) -> spaces.Space:
        """The space ``predict``'s input (each batch row) must lie in: the env's 'estimate' vector
        (in goal mode, its Dict's ``observation``)."""
        return env.unwrapped.estimate_space

    @property
    def bound(self) -> EnvBinding:
        """The binding; ValueError if ``bind(env)`` was never called."""
        if self.binding is None:
            raise ValueError(f"{type(self).__name__} is not bound to an env: call controller.bind(env) first "
                             "(controllers.run_trial does)")
        return self.binding

    def _check_binding(self, binding: EnvBinding) -> None:
        """Raise ValueError if this controller cannot act under ``binding`` (default: any binding works)."""

    def reset(self) -> None:
        self._slots = []

    @property
    def belief(self) -> Pose2D | None:
        """The pose of C in R the last command of the first slot was computed from."""
        if not self._slots or self._slots[0].belief.pose is None:
            return None
        return Pose2D(*self._slots[0].belief.pose)

    @property
    def belief_covariance(self) -> np.ndarray | None:
        """The 3x3 covariance of ``belief`` (x, y, yaw of C in R) when the first slot's belief stage
        filters, else None (raw beliefs carry none)."""
        if not self._slots or self._slots[0].belief.filter is None:
            return None
        return self._slots[0].belief.filter.covariance

    @property
    def belief_nis(self) -> float | None:
        """The NIS y^T S^-1 y of the last update of the first slot's filter (`controllers.filters.PoseFilter.nis`;
        None without a filter, or when that update had no measurement)."""
        if not self._slots or self._slots[0].belief.filter is None:
            return None
        return self._slots[0].belief.filter.nis

    def observation_batch(self, observation) -> tuple[np.ndarray, bool]:
        """`checked_observation` of ``observation`` (a goal-mode Dict: its ``"observation"``) against the
        bound env's space; ValueError if unbound."""
        self.bound  # noqa: B018 (raises if unbound)
        if isinstance(observation, dict):
            if "observation" not in observation:
                raise ValueError(f"observation is a dict without the key 'observation' (goal mode's estimate "
                                 f"vector); its keys: {sorted(map(str, observation))}")
            observation = observation["observation"]
        space = self.observation_space
        assert isinstance(space, spaces.Box)  # bind set it: a Box for every controller that reads it here
        return checked_observation(observation, space, fields=self.observation_fields)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        batch, single = self.observation_batch(observation)
        n = len(batch)
        if len(self._slots) != n:
            self._slots = [self._new_slot() for _ in range(n)]
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
        for i in np.flatnonzero(np.broadcast_to(starts, (n,))):
            self._slots[i] = self._new_slot()
        actions = np.asarray(self._act(self._slots, batch, deterministic), dtype=np.float32)
        return (actions[0] if single else actions), state

    def _new_slot(self) -> Any:
        raise NotImplementedError

    def _act(self, slots: list, batch: np.ndarray, deterministic: bool) -> np.ndarray:
        raise NotImplementedError


class BeliefController(BatchedController):
    """A controller that acts, per env, on that env's belief stage of C in R
    (`controllers.belief.BeliefStage`: raw estimates held by odometry through dropouts, or EKF/UKF)
    and goes through phases from "approach" to "stop": what PID and the graceful controller share.

    Subclasses set ``episode`` (the class of one env's state, made around its belief stage, with a
    ``phase``) and implement ``_act_one(episode, observation) -> (2,) action``; their ``params``
    carry ``estimate_timeout`` (s without an estimate before the belief counts as lost).
    """

    episode: type

    def __init__(self, params: Any, filter: str | None = None, **filter_params):
        super().__init__()
        self.params = params
        self.filter_name = filter
        self._filter_params = filter_params
        self._new_slot()  # validate the filter and its parameters now, not at the first step

    def _new_slot(self) -> Any:
        from controllers.belief import BeliefStage

        view = self.binding.view if self.binding is not None else None
        return self.episode(BeliefStage(self.filter_name, self.params.estimate_timeout, view=view,
                                        **self._filter_params))

    @property
    def phase(self) -> str:
        return self._slots[0].phase if self._slots else "approach"

    def _act(self, slots: list, batch: np.ndarray, deterministic: bool) -> np.ndarray:
        return np.stack([self._act_one(ep, row) for ep, row in zip(slots, batch, strict=True)])

    def _act_one(self, episode: Any, observation: np.ndarray) -> np.ndarray:
        raise NotImplementedError

