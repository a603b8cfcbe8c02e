"""The success rule and the stop frame against the paper's numbers (sec. V-A), not against the code.

Success: the robot stops without a collision with |x_err|, |y_err| <= 35 mm and |yaw_err| <= 4 deg,
the errors being the pose of R in the stop frame S, which is C shifted by 0.70 m along -x. Every
expected value below is written down from those definitions (and CartSpec's mouth plane at
x = -rail_length / 2 = -0.60 m in C), not taken from a run of the code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dock_env.env import CartDockEnv
from dock_env.geometry import Pose2D
from dock_env.specs import TaskSpec

TOL_M = 0.035  # paper V-A
TOL_RAD = math.radians(4.0)  # paper V-A
MOUTH_X = -0.60  # CartSpec(): rail_length 1.20, goal_offset (0, 0): the mouth plane in C


def just_past(bound: float) -> float:
    """The next float above ``bound``: the smallest error a correct rule must refuse."""
    return float(np.nextafter(bound, math.inf))


# ------------------------------------------------------------------------------- TaskSpec.within_tolerance

def test_the_default_tolerances_are_the_papers():
    task = TaskSpec()
    assert (task.tol_x, task.tol_y, task.tol_yaw) == (TOL_M, TOL_M, TOL_RAD)
    assert task.stop_distance == 0.70


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_within_tolerance_holds_at_each_bound_and_fails_just_past_it(axis, sign):
    task = TaskSpec()
    bound = (TOL_M, TOL_M, TOL_RAD)[axis]
    at, past = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    at[axis], past[axis] = sign * bound, sign * just_past(bound)
    assert bool(task.within_tolerance(*at)) is True
    assert bool(task.within_tolerance(*past)) is False


def test_within_tolerance_needs_all_three_errors_inside():
    task = TaskSpec()
    inside = (0.02, -0.02, math.radians(2.0))
    assert bool(task.within_tolerance(*inside))
    for axis, value in ((0, 0.05), (1, -0.05), (2, math.radians(-5.0))):
        errors = list(inside)
        errors[axis] = value
        assert not bool(task.within_tolerance(*errors)), errors


def test_within_tolerance_broadcasts_over_arrays():
    task = TaskSpec()
    x = np.array([0.0, 0.035, -0.036, 0.0, 0.0, 0.01])
    y = np.array([0.0, -0.035, 0.0, 0.036, 0.0, 0.01])
    yaw = np.radians([0.0, 4.0, 0.0, 0.0, -4.1, -3.9])
    assert task.within_tolerance(x, y, yaw).tolist() == [True, True, False, False, False, True]


def test_a_wider_tolerance_is_read_from_the_task():
    task = TaskSpec(tol_x=0.05, tol_y=0.01, tol_yaw=math.radians(1.0))
    assert bool(task.within_tolerance(0.049, 0.0, 0.0))
    assert not bool(task.within_tolerance(0.0, 0.011, 0.0))
    assert not bool(task.within_tolerance(0.0, 0.0, math.radians(1.1)))


# ------------------------------------------------------------------------------- the env's success decision

# S 1.50 m before the pin: the robot stands at S clear of the rails (its front at x = -1.20 < -0.60),
# so a lateral error past the tolerance is judged by the rule, not by a collision with a rail.
FAR_STOP = 1.50


def stop_at(env: CartDockEnv, x_err: float, y_err: float, yaw_err: float):
    """Place the robot at (x_err, y_err, yaw_err) in S and take one zero-command step (a stop there).

    The start lies start_distance before the mouth: world x = MOUTH_X - start_distance, and S is at
    x = -stop_distance in C, so x_err = MOUTH_X - start_distance + stop_distance."""
    start_distance = MOUTH_X + env.task.stop_distance - x_err
    _, info0 = env.reset(seed=0, options={"start_distance": start_distance, "start_offset": (y_err, yaw_err)})
    assert info0["truth"].as_array() == pytest.approx([x_err, y_err, yaw_err], abs=1e-12)
    _, _, terminated, truncated, info = env.step(np.zeros(2))
    return terminated, truncated, info


@pytest.fixture(scope="module")
def far_env():
    return CartDockEnv(task=TaskSpec(stop_distance=FAR_STOP, min_travel=0.0))


INSIDE = [(0.034, 0.0, 0.0), (-0.034, 0.0, 0.0), (0.0, 0.034, 0.0), (0.0, -0.034, 0.0),
          (0.0, 0.0, math.radians(3.9)), (0.0, 0.0, math.radians(-3.9)),
          (0.030, -0.030, math.radians(3.5)), (0.0, 0.0, 0.0)]
OUTSIDE = [(0.036, 0.0, 0.0), (-0.036, 0.0, 0.0), (0.0, 0.036, 0.0), (0.0, -0.036, 0.0),
           (0.0, 0.0, math.radians(4.1)), (0.0, 0.0, math.radians(-4.1)), (0.20, 0.0, 0.0)]


@pytest.mark.parametrize("errors", INSIDE)
def test_a_stop_inside_the_tolerance_is_a_success(far_env, errors):
    terminated, truncated, info = stop_at(far_env, *errors)
    assert not info["collision"]
    assert terminated and not truncated
    assert info["is_success"] is True
    assert info["phase"] == "docked"
    assert info["stop_errors"].as_array() == pytest.approx(errors, abs=1e-9)


@pytest.mark.parametrize("errors", OUTSIDE)
def test_a_stop_just_outside_the_tolerance_is_a_failure_that_ends_the_episode(far_env, errors):
    terminated, truncated, info = stop_at(far_env, *errors)
    assert not info["collision"]
    assert terminated and not truncated  # the paper's misrecognition: a stop elsewhere ends the trial
    assert info["is_success"] is False
    assert info["phase"] == "failed"
    assert info["reward_terms"]["failure"] < 0


def test_the_tolerance_scale_option_widens_the_rule(far_env):
    start_distance = MOUTH_X + FAR_STOP - 0.050
    far_env.reset(seed=0, options={"start_distance": start_distance, "start_offset": (0.0, 0.0),
                                   "tolerance_scale": 1.5})  # 52.5 mm
    _, _, terminated, _, info = far_env.step(np.zeros(2))
    assert terminated and info["is_success"] is True


def test_at_the_papers_stop_point_a_stop_inside_the_rails_is_a_success():
    env = CartDockEnv(task=TaskSpec(min_travel=0.0))
    for errors, success in (((0.0, 0.0, 0.0), True), ((0.030, 0.0, math.radians(3.5)), True),
                            ((-0.040, 0.0, 0.0), False), ((0.0, 0.0, math.radians(-4.5)), False)):
        terminated, _, info = stop_at(env, *errors)
        assert terminated and not info["collision"]
        assert info["is_success"] is success, errors


def test_no_stop_is_judged_before_the_robot_has_travelled_min_travel():
    env = CartDockEnv()  # min_travel 0.02 m: standing still at S is waiting, not a stop
    terminated, truncated, info = stop_at(env, 0.0, 0.0, 0.0)
    assert not terminated and not truncated
    assert info["is_success"] is False
    assert info["stop_errors"] is None


def test_a_moving_robot_inside_the_tolerance_has_not_stopped(far_env):
    far_env.reset(seed=0, options={"start_distance": MOUTH_X + FAR_STOP, "start_offset": (0.0, 0.0)})
    _, _, terminated, _, info = far_env.step(np.array([0.1, 0.0]))  # 0.04 m/s commanded > stop_speed 0.01
    assert not terminated and info["is_success"] is False


# ------------------------------------------------------------------------------- the stop frame S

@pytest.mark.parametrize("y, yaw_deg", [(0.05, 10.0), (-0.05, -10.0), (0.0, 0.0), (0.12, -25.0)])
def test_the_start_pose_in_s_follows_from_the_protocols_geometry(y, yaw_deg):
    """Robot at (MOUTH_X - 1.36, y, yaw) in C; S = C shifted by 0.70 m along -x has C's axes, so R in
    S is (MOUTH_X - 1.36 + 0.70, y, yaw) = (-1.26, y, yaw), and C in R is the inverse of R in C."""
    env = CartDockEnv()
    yaw = math.radians(yaw_deg)
    _, info = env.reset(seed=3, options={"start_offset": (y, yaw)})
    assert info["truth"].as_array() == pytest.approx([-1.26, y, yaw], abs=1e-12)
    assert info["errors"] == pytest.approx((-1.26, y, yaw), abs=1e-12)
    x_c = MOUTH_X - 1.36
    assert info["pin_errors"].as_array() == pytest.approx([x_c, y, yaw], abs=1e-12)
    c, s = math.cos(yaw), math.sin(yaw)
    cart_in_r = [-(c * x_c + s * y), -(-s * x_c + c * y), -yaw]  # R^T (0 - p), -yaw
    assert info["truth_cart"].as_array() == pytest.approx(cart_in_r, abs=1e-12)


def test_a_robot_short_of_s_has_a_negative_x_error_and_one_past_it_a_positive_one():
    env = CartDockEnv(task=TaskSpec(stop_distance=FAR_STOP))
    for x_err in (-0.25, 0.25):
        _, info = env.reset(seed=0, options={"start_distance": MOUTH_X + FAR_STOP - x_err,
                                             "start_offset": (0.0, 0.0)})
        pin = info["pin_errors"]
        assert pin.x == pytest.approx(-FAR_STOP + x_err, abs=1e-12)
        assert info["truth"].x == pytest.approx(x_err, abs=1e-12)


def test_the_stop_frame_is_the_task_stop_distance_before_the_pin():
    assert TaskSpec().stop_in_cart == Pose2D(-0.70, 0.0, 0.0)
    assert TaskSpec(stop_distance=0.9).stop_in_cart == Pose2D(-0.9, 0.0, 0.0)
    env = CartDockEnv(task=TaskSpec(stop_distance=0.9))
    _, info = env.reset(seed=0, options={"start_offset": (0.02, 0.1)})
    assert info["truth"].x == pytest.approx(MOUTH_X - 1.36 + 0.9, abs=1e-12)


def test_a_robot_still_coasting_after_a_zero_command_has_not_stopped(far_env):
    """Two full-speed steps from rest reach 2 x 0.05 = 0.10 m/s (a_max 0.5 m/s^2); a zero command then
    brakes by at most 0.05 m/s per step, so the robot still moves at 0.05 m/s > stop_speed: no stop yet."""
    far_env.reset(seed=0, options={"start_distance": MOUTH_X + FAR_STOP + 0.06, "start_offset": (0.0, 0.0)})
    for _ in range(2):
        far_env.step(np.array([1.0, 0.0]))
    _, _, terminated, _, info = far_env.step(np.zeros(2))
    assert far_env.world.velocity[0] == pytest.approx(0.05, rel=1e-6)
    assert not terminated and info["is_success"] is False
    # one more braking step: 0.05 -> 0.04 -> 0.03 (rate-limited) -> 0.0201 -> 0.0135 -> 0.0090 m/s (lag)
    _, _, terminated, _, info = far_env.step(np.zeros(2))
    assert far_env.world.velocity[0] == pytest.approx(0.0090358, abs=1e-6)
    assert terminated  # below stop_speed 0.01 m/s: the stop is judged now
