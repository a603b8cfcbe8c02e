"""The drive model against the maths of `dock_env.robot`'s docstring, solved by hand.

A first-order motor lag with time constant tau tracks a step command v_cmd from rest as
v(t) = v_cmd (1 - exp(-t / tau)); the docstring's update per step of dt,
dv = (v_cmd - v)(1 - exp(-dt / tau)), is that response sampled exactly: v_n = v_cmd (1 - exp(-n dt / tau)).
The acceleration limit caps |dv| at a_max dt; with tau = 0 the response is immediate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dock_env.env import CartDockEnv
from dock_env.robot import Drive
from dock_env.specs import RobotSpec

FAST = {"accel_max": 1e3, "alpha_max": 1e3}  # limits far above any step here: the lag alone shapes the response


def step_response(drive: Drive, v_cmd: float, w_cmd: float, n: int) -> list[tuple[float, float]]:
    v, w, out = 0.0, 0.0, []
    for _ in range(n):
        v, w = drive.respond(v, w, v_cmd, w_cmd)
        out.append((v, w))
    return out


@pytest.mark.parametrize("tau, dt", [(0.05, 0.02), (0.2, 0.01), (0.05, 0.001)])
def test_the_lag_follows_the_first_order_step_response(tau, dt):
    drive = Drive(RobotSpec(motor_lag=tau, **FAST), dt)
    v_cmd, w_cmd = 0.3, -0.8
    for n, (v, w) in enumerate(step_response(drive, v_cmd, w_cmd, 60), start=1):
        t = n * dt
        assert v == pytest.approx(v_cmd * (1 - math.exp(-t / tau)), rel=1e-9, abs=1e-12)
        assert w == pytest.approx(w_cmd * (1 - math.exp(-t / tau)), rel=1e-9, abs=1e-12)


def test_after_one_time_constant_the_velocity_is_63_percent_of_the_command():
    drive = Drive(RobotSpec(motor_lag=0.1, **FAST), 0.001)
    v, _ = step_response(drive, 0.2, 0.0, 100)[-1]  # t = tau
    assert v == pytest.approx(0.2 * 0.6321205588, rel=1e-8)


def test_without_lag_the_command_is_reached_in_one_step():
    drive = Drive(RobotSpec(motor_lag=0.0, **FAST), 0.02)
    assert drive.respond(0.0, 0.0, 0.3, -0.8) == (0.3, -0.8)
    assert drive.respond(0.3, -0.8, -0.1, 0.5) == pytest.approx((-0.1, 0.5))


def test_the_acceleration_limit_caps_each_step():
    robot = RobotSpec(motor_lag=0.0, accel_max=0.5, alpha_max=2.0)
    drive = Drive(robot, 0.02)  # a_max dt = 0.01 m/s, alpha_max dt = 0.04 rad/s per step
    response = step_response(drive, 0.4, -1.0, 50)
    for n, (v, w) in enumerate(response, start=1):
        assert v == pytest.approx(min(0.01 * n, 0.4))
        assert w == pytest.approx(max(-0.04 * n, -1.0))


def test_commands_are_clipped_to_the_velocity_limits():
    drive = Drive(RobotSpec(v_max=0.4, omega_max=1.0), 0.02)
    assert drive.limit(0.9, -3.0) == (0.4, -1.0)
    assert drive.limit(-0.9, 3.0) == (-0.4, 1.0)
    assert drive.limit(0.1, -0.2) == (0.1, -0.2)


# ------------------------------------------------------------------------------- in the env's world

def one_step(robot: RobotSpec, action) -> tuple[CartDockEnv, dict, dict]:
    env = CartDockEnv(robot=robot)
    _, before = env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    _, _, _, _, after = env.step(np.asarray(action, dtype=float))
    return env, before, after


def test_the_world_applies_the_lag_over_a_control_step():
    """One env step is 0.1 s in 5 sub-steps: from rest v = v_cmd (1 - exp(-0.1 / tau)), and the distance
    driven is the integral v_cmd (T - tau (1 - exp(-T / tau))) up to the sub-step's integration error."""
    tau, T, h = 0.05, 0.1, 0.02
    robot = RobotSpec(motor_lag=tau, **FAST)
    v_cmd, w_cmd = 0.05 * robot.v_max, 0.0
    env, before, after = one_step(robot, [0.05, 0.0])
    v, w = env.world.velocity
    assert v == pytest.approx(v_cmd * (1 - math.exp(-T / tau)), rel=1e-9)
    assert w == pytest.approx(w_cmd, abs=1e-12)
    travelled = after["pin_errors"].x - before["pin_errors"].x
    ideal = v_cmd * (T - tau * (1 - math.exp(-T / tau)))
    assert abs(travelled - ideal) <= v_cmd * h * (1 - math.exp(-T / tau)) + 1e-6  # right-sum error bound
    assert travelled < 0.75 * v_cmd * T  # clearly short of the lag-free distance


def test_the_world_turns_with_the_same_lag():
    tau, T = 0.05, 0.1
    robot = RobotSpec(motor_lag=tau, **FAST)
    env, _, _ = one_step(robot, [0.0, 0.1])
    _, w = env.world.velocity
    assert w == pytest.approx(0.1 * robot.omega_max * (1 - math.exp(-T / tau)), rel=1e-9)


def test_without_lag_the_world_drives_at_the_command_at_once():
    robot = RobotSpec(motor_lag=0.0, **FAST)
    v_cmd = 0.05 * robot.v_max
    env, before, after = one_step(robot, [0.05, 0.0])
    assert env.world.velocity == pytest.approx((v_cmd, 0.0))
    travelled = after["pin_errors"].x - before["pin_errors"].x
    # the body follows the driven control body through a joint: at most one sub-step (0.02 s) behind
    assert abs(travelled - v_cmd * 0.1) <= 1.01 * v_cmd * 0.02
    assert travelled > 0.75 * v_cmd * 0.1


def test_the_default_robot_has_a_lag_and_a_rate_limit():
    """Default RobotSpec: tau = 0.05 s, a_max = 0.5 m/s^2. A full-speed command from rest is rate-limited
    to 0.5 m/s^2 x 0.1 s = 0.05 m/s after one step (the lag alone would allow 0.4 (1 - e^-2) = 0.346)."""
    env, _, _ = one_step(RobotSpec(), [1.0, 0.0])
    v, _ = env.world.velocity
    assert v == pytest.approx(0.05, rel=1e-9)
    slow, _, _ = one_step(RobotSpec(), [0.02, 0.0])  # 0.008 m/s: below the rate limit, lag-shaped
    assert slow.world.velocity[0] == pytest.approx(0.008 * (1 - math.exp(-0.1 / 0.05)), rel=1e-9)
