"""The docking behaviour (`controllers.docking`): its state machine on scripted estimates, worked
by hand step by step; its reverse law against hand-worked values; and closed loops in the env."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env
from controllers.docking import DockingBehaviour, DockingParams, make_params, reverse_command, run_docking

DT, V_MAX = 0.1, 0.40  # the default env's control period and RobotSpec.v_max


class Scripted:
    """An inner controller that replays actions and records the episode_start flags it was given."""

    def __init__(self, actions):
        self.actions, self.starts = list(actions), []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.starts.append(bool(np.asarray(episode_start).reshape(-1)[0]))
        return np.asarray(self.actions.pop(0), dtype=np.float32), state


def obs(cart_x: float | None, odom_v: float = 0.0) -> np.ndarray:
    """An 'estimate' vector (CartDock-v2): the cart straight ahead at cart_x m (None: no estimate)."""
    if cart_x is None:
        return np.array([0, 0, 0, 0, 0, odom_v, 0, 0], dtype=np.float32)
    return np.array([1, cart_x, 0, 1, 0, odom_v, 0, 0], dtype=np.float32)


@pytest.fixture(scope="module")
def env():
    made = gym.make(dock_env.ENV_ID, scenario="SC", localizer="oracle")
    yield made
    made.close()


def bound(env, inner, **params) -> DockingBehaviour:
    behaviour = DockingBehaviour(inner, DockingParams(**params)).bind(env)
    assert behaviour.binding.dt == DT and behaviour.binding.v_max == V_MAX
    return behaviour


def test_no_estimate_fails_at_the_perception_timeout(env):
    """No estimate ever: zero commands while detecting; at t = 5.0 s (call 50) failed, dock_not_detected."""
    behaviour = bound(env, Scripted([]))
    for k in range(50):
        action, _ = behaviour.predict(obs(None))
        assert behaviour.state == "detect" and not action.any(), k
    behaviour.predict(obs(None))
    assert (behaviour.state, behaviour.failure_reason, behaviour.attempts) == ("failed", "dock_not_detected", [])


def test_out_of_tolerance_stop_backs_out_then_docks(env):
    """Hand-worked: S is 0.70 m before the pin, so a cart at x in R puts the robot at x_s = 0.70 - x in S.

    call 0: estimate -> approach, inner [1, 0] (episode start)     call 1: inner [1, 0] (0.04 m travelled)
    call 2: inner 0, odometry still 0.4 m/s -> moving              call 3: at rest, 0.08 m travelled: stopped;
            x_s = 0.70 - 0.75 = -50 mm, outside 35 mm: out_of_tolerance -> back_out
    call 4: in P (-0.7 m in S) x = 0.65: v = -min(1.0 * 0.65, 0.15) = -0.15 m/s -> action -0.375
    call 5: x_s = -0.70, at P -> detect -> estimate -> approach, the inner episode started afresh, [1, 0]
    call 6: inner 0, moving         call 7: at rest, 0.04 m travelled, x_s = -10 mm: verified, done."""
    inner = Scripted([[1, 0], [1, 0], [0, 0], [0, 0], [1, 0], [0, 0], [0, 0]])
    behaviour = bound(env, inner)
    script = [(obs(1.26), "approach", 1.0), (obs(1.22, V_MAX), "approach", 1.0), (obs(1.18, V_MAX), "approach", 0.0),
              (obs(0.75), "back_out", 0.0), (obs(0.75), "back_out", -0.15 / V_MAX), (obs(1.40), "approach", 1.0),
              (obs(1.36, V_MAX), "approach", 0.0), (obs(0.71), "done", 0.0)]
    for k, (o, state, v) in enumerate(script):
        action, _ = behaviour.predict(o)
        assert behaviour.state == state, k
        assert action[0] == pytest.approx(v) and action[1] == 0.0, k
    assert inner.starts == [True, False, False, False, True, False, False]
    first, second = behaviour.attempts
    assert (first.start_s, first.end_s, first.reason) == (0.0, pytest.approx(0.3), "out_of_tolerance")
    assert first.estimated[0] == pytest.approx(-0.05, abs=1e-6)
    assert (second.start_s, second.end_s, second.reason) == (pytest.approx(0.5), pytest.approx(0.7), "")
    assert second.estimated[0] == pytest.approx(-0.01, abs=1e-6)


def test_retries_exhausted_fail_with_the_last_reason(env):
    """max_retries 1: two stops 50 mm short, each after 0.04 m of travel; after the second, failed."""
    inner = Scripted([[1, 0], [0, 0], [0, 0]] * 2)
    behaviour = bound(env, inner, max_retries=1)
    for o in (obs(1.26), obs(1.22, V_MAX), obs(0.75)):
        behaviour.predict(o)
    assert behaviour.state == "back_out"
    for o in (obs(1.40), obs(1.36, V_MAX), obs(0.75)):
        behaviour.predict(o)
    assert (behaviour.state, behaviour.failure_reason) == ("failed", "out_of_tolerance")
    assert [a.reason for a in behaviour.attempts] == ["out_of_tolerance"] * 2


def test_lost_detection_at_the_stop(env):
    """The estimates stop after call 1 while the inner controller drives on; it stops at call 13, 1.3 s
    after the last estimate (> external_detection_timeout 1.0 s): detection_lost, no retry left."""
    inner = Scripted([[1, 0]] * 12 + [[0, 0]] * 2)
    behaviour = bound(env, inner, max_retries=0)
    behaviour.predict(obs(1.26))
    for k in range(1, 13):
        behaviour.predict(obs(None, V_MAX))
        assert behaviour.state == "approach", k
    behaviour.predict(obs(None))
    assert (behaviour.state, behaviour.failure_reason) == ("failed", "detection_lost")
    assert behaviour.attempts[0].end_s == pytest.approx(1.3)


def test_approach_timeout_then_retry(env):
    """An inner controller that never stops: the attempt ends at dock_approach_timeout (2.0 s here)."""
    inner = Scripted([[0.5, 0]] * 21)
    behaviour = bound(env, inner, dock_approach_timeout=2.0)
    for _ in range(20):
        behaviour.predict(obs(1.2, V_MAX / 2))
    assert behaviour.state == "approach"
    behaviour.predict(obs(1.2, V_MAX / 2))
    assert behaviour.state == "back_out" and behaviour.attempts[0].reason == "approach_timeout"


def test_reverse_law_hand_worked():
    p = DockingParams()
    assert reverse_command((0.65, 0.0, 0.0), p) == pytest.approx((-0.15, 0.0))
    # 0.1 m ahead of P, 10 mm left: v = -0.1, yaw* = atan(2 * 0.01), omega = 2 yaw*
    assert reverse_command((0.1, 0.01, 0.0), p) == pytest.approx((-0.1, 2 * math.atan(0.02)))
    # 20 mm past P (behind it): forward at 0.02 m/s, yaw* = -atan(0.02)
    assert reverse_command((-0.02, 0.01, 0.0), p) == pytest.approx((0.02, -2 * math.atan(0.02)))
    # a large heading error saturates the turn rate at 0.5 rad/s
    assert reverse_command((0.3, 0.0, 1.0), p)[1] == pytest.approx(-0.5)


def test_params_are_validated_naming_the_field():
    with pytest.raises(ValueError, match="DockingParams.max_retries"):
        DockingParams(max_retries=-1)
    with pytest.raises(ValueError, match="DockingParams.max_retries"):
        make_params("max_retries=1.5")
    with pytest.raises(ValueError, match="DockingParams.staging_x_offset"):
        DockingParams(staging_x_offset=0.2)
    with pytest.raises(ValueError, match="unknown DockingParams field.*valid: staging_x_offset"):
        make_params("retries=2")
    assert make_params("max_retries=0;verify_scale=0.5") == DockingParams(max_retries=0, verify_scale=0.5)


def test_refuses_a_scan_policy_and_a_batch(env):
    class ScanPolicy:
        def wrap_env(self, env):
            return env

    with pytest.raises(ValueError, match="estimate"):
        DockingBehaviour(ScanPolicy())
    behaviour = bound(env, Scripted([]))
    with pytest.raises(ValueError, match="batch of 2"):
        behaviour.predict(np.stack([obs(1.2), obs(1.2)]))


def test_closed_loop_docks_and_undocks_to_the_staging_pose():
    """PID + GR in DC from (+50 mm, +10 deg): docked on the first approach, the true stop within the
    paper's tolerance; the undock leaves the robot at P = 0.70 m before S within 50 mm and 0.05 rad."""
    env = gym.make(dock_env.ENV_ID, scenario="DC", localizer="gr")
    behaviour = DockingBehaviour(controllers.make("pid"))
    result = run_docking(env, behaviour, seed=3, start_offset=(0.05, math.radians(10)), undock=True)
    env.close()
    assert result.success and result.first_success and result.failure_reason == ""
    assert len(result.attempts) == 1
    x, y, yaw = result.true_stops[0]
    assert abs(x) <= 0.035 and abs(y) <= 0.035 and abs(yaw) <= math.radians(4)
    assert result.undocked and behaviour.state == "undocked"
    truth = result.trial.truth_in_stop[-1]  # R in S at the end
    assert math.hypot(truth[0] + 0.70, truth[1]) <= 0.05 and abs(truth[2]) <= 0.05
    assert result.time_s == pytest.approx(result.attempts[0].end_s)


def test_closed_loop_retries_back_out_along_the_axis():
    """PID told to stop 50 mm before S (its stop_tolerance): each stop is 48-50 mm short, outside the
    35 mm box (PID creeps in at v_min 0.02 m/s, 2 mm a step); the robot backs out to about 0.70 m before
    S, approaches again, and after max_retries 1 fails for good with out_of_tolerance."""
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr")
    behaviour = DockingBehaviour(controllers.make("pid", stop_tolerance=0.05), DockingParams(max_retries=1))
    result = run_docking(env, behaviour, seed=1, start_offset=(-0.05, -math.radians(10)))
    env.close()
    assert not result.success and not result.first_success and result.failure_reason == "out_of_tolerance"
    assert [a.reason for a in result.attempts] == ["out_of_tolerance"] * 2
    assert all(-0.06 <= x <= -0.035 for x, _, _ in result.true_stops)
    first_end, second_end = (round(a.end_s / DT) for a in result.attempts)
    assert result.trial.truth_in_stop[first_end:second_end, 0].min() == pytest.approx(-0.70, abs=0.05)
