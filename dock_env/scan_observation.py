"""`ScanObservation`: a CartDock env observed as raw lidar ranges plus odometry and the last command.

A wrapper that changes only the observation (Gymnasium's ``ObservationWrapper`` pattern, with the
action passed on unchanged): whatever the wrapped env's own observation mode, the policy sees

| key        | shape                | unit          | meaning                                              |
|------------|----------------------|---------------|------------------------------------------------------|
| ranges     | (n_units, n_beams)   | m             | this step's scan (``env.unwrapped.scan``), unit after |
|            |                      |               | unit in firing order; no return reads ``range_max`` |
| odometry   | (2,)                 | m/s, rad/s    | (v, omega) measured over the last step               |
| command    | (2,)                 | 1             | the action this wrapper last passed on, clipped to   |
|            |                      |               | [-1, 1] (zeros after reset): the drive lags it       |

Ranges are exactly the env's ``observation="scan"`` vector, reshaped: reading the scan never
shifts another random draw (`CartDockEnv.scan`), so wrapping an env changes no trajectory. The
command is kept because a differential drive with a motor lag and acceleration limits moves on
what it was told a moment ago; the odometry alone does not say what it was told. Any localizer
of the wrapped env still runs (its estimate stays in ``info``, its wall time on the stage's
``last_loc_ms``); a policy on this observation never reads them.
"""

from __future__ import annotations

from typing import cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dock_env.env import CartDockEnv

SCAN_OBSERVATION_KEYS = ("ranges", "odometry", "command")


class ScanObservation(gym.Wrapper):
    """Observe a CartDock env (any wrapper of `CartDockEnv`) as the Dict of the module table."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, CartDockEnv):
            raise ValueError(f"ScanObservation wraps a CartDock env, got {type(base).__name__}")
        spec, robot = base.lidar_spec, base.robot
        self.range_max = float(spec.range_max)
        self.scan_shape = (len(spec.mounts), spec.n_beams)
        self._odometry_high = np.array([2 * robot.v_max, 2 * robot.omega_max], dtype=np.float32)
        self.observation_space = spaces.Dict({
            "ranges": spaces.Box(0.0, self.range_max, self.scan_shape, np.float32),
            "odometry": spaces.Box(-self._odometry_high, self._odometry_high, dtype=np.float32),
            "command": spaces.Box(-1.0, 1.0, (2,), np.float32),
        })
        self._command = np.zeros(2, dtype=np.float32)

    @property
    def sensing(self) -> CartDockEnv:
        return cast(CartDockEnv, self.env.unwrapped)

    def _observe(self, info: dict) -> dict:
        ranges = self.sensing.scan.ranges
        odometry = np.clip(np.asarray(info["odometry"], dtype=np.float32), -self._odometry_high,
                           self._odometry_high)
        return {"ranges": np.where(np.isfinite(ranges), ranges, self.range_max).astype(np.float32),
                "odometry": odometry, "command": self._command.copy()}

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        self._command = np.zeros(2, dtype=np.float32)
        return self._observe(info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._command = np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)
        return self._observe(info), reward, terminated, truncated, info
