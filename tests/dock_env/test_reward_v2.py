"""CartDock-v2's reward (RewardSpec docstring) against hand-computed values; v0 and v1 unchanged."""

import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env  # noqa: F401  (registers the envs)
from dock_env import TaskSpec
from dock_env.env import RewardSpec, accuracy


def _episode(env_id, actions, seed=3, **kwargs):
    """Roll ``actions`` (a callable of the step index and obs, or a controller) to the end; return the
    rewards, infos and whether the last step succeeded."""
    env = gym.make(env_id, scenario="SC", localizer="oracle", **kwargs)
    obs, info = env.reset(seed=seed, options={"start_offset": (0.03, 0.1)})
    if hasattr(actions, "bind"):
        actions.bind(env)
    rewards, infos, done, k = [], [info], False, 0
    while not done:
        a = actions.predict(obs)[0] if hasattr(actions, "predict") else actions(k, obs)
        obs, r, terminated, truncated, info = env.step(a)
        rewards.append(r)
        infos.append(info)
        done, k = terminated or truncated, k + 1
    return np.array(rewards), infos


def _d(pose, yaw_weight=0.5):
    return math.hypot(pose.x, pose.y) + yaw_weight * abs(pose.yaw)


def test_hovering_or_waiting_until_truncation_scores_below_docking():
    docked, infos = _episode("CartDock-v2", controllers.make("pid"))
    assert infos[-1]["is_success"]
    waited, w_infos = _episode("CartDock-v2", lambda k, obs: [0.0, 0.0])  # never moves: no stop ever counts
    assert len(waited) == TaskSpec().max_steps and not w_infos[-1]["is_success"]
    hovered, _ = _episode("CartDock-v2", lambda k, obs: [0.3 if (k // 5) % 2 == 0 else -0.3, 0.0])
    assert docked.sum() > max(waited.sum(), hovered.sum())
    # the timeout is charged the failure penalty on the last step only
    spec = RewardSpec()
    assert w_infos[-1]["reward_terms"]["failure"] == -spec.failure_penalty
    assert all(i["reward_terms"]["failure"] == 0 for i in w_infos[1:-1])
    # v0 lets the same wait cost only the time penalty, 400 x 0.01
    waited_v0, _ = _episode("CartDock-v0", lambda k, obs: [0.0, 0.0])
    assert waited_v0.sum() == pytest.approx(-0.01 * TaskSpec().max_steps, abs=1e-9)


def test_accuracy_is_one_at_a_perfect_stop_and_zero_at_the_tolerance_corner():
    task = TaskSpec()
    assert accuracy(0.0, 0.0, 0.0, task) == pytest.approx(1.0)
    assert accuracy(task.tol_x, -task.tol_y, task.tol_yaw, task) == pytest.approx(0.0, abs=1e-12)
    assert accuracy(0.0, task.tol_y / 2, 0.0, task) == pytest.approx(1 - 0.5 / math.sqrt(3))
    # strictly decreasing in every |error| component
    assert accuracy(0.010, 0.001, 0.01, task) > accuracy(0.010, 0.002, 0.01, task) > accuracy(0.011, 0.002, 0.01, task)


def test_a_more_accurate_stop_inside_the_tolerance_scores_strictly_more():
    task, spec = TaskSpec(), RewardSpec()
    finals = {}
    for stop_tolerance in (0.002, 0.025):  # PID stopping 2 mm vs 25 mm before S: both inside +-35 mm
        rewards, infos = _episode("CartDock-v2", controllers.make("pid", stop_tolerance=stop_tolerance))
        last = infos[-1]
        assert last["is_success"]
        e = last["truth"]
        norm = math.sqrt((e.x / task.tol_x) ** 2 + (e.y / task.tol_y) ** 2 + (e.yaw / task.tol_yaw) ** 2)
        q = 1 - norm / math.sqrt(3)
        assert last["reward_terms"]["accuracy"] == pytest.approx(spec.accuracy_bonus * q, rel=1e-9)
        finals[stop_tolerance] = (abs(e.x), last["reward_terms"]["success"] + last["reward_terms"]["accuracy"])
    assert finals[0.002][0] < finals[0.025][0]
    assert finals[0.002][1] > finals[0.025][1]


def test_v2_dense_reward_matches_the_formula_by_hand():
    spec = RewardSpec()
    rewards, infos = _episode("CartDock-v2", lambda k, obs: [0.5 * math.cos(0.3 * k), 0.4 * math.sin(0.5 * k)])
    previous = np.zeros(2)
    for k, r in enumerate(rewards):
        before, after = infos[k]["truth"], infos[k + 1]["truth"]
        a = np.array([0.5 * math.cos(0.3 * k), 0.4 * math.sin(0.5 * k)])
        expected = (10.0 * (_d(before) - _d(after)) - spec.time_penalty
                    - spec.smoothness_penalty * float(np.sum((a - previous) ** 2)))
        context = infos[k + 1]["reward_context"]
        expected -= spec.collision_penalty * context["collision"]
        expected -= spec.failure_penalty * (context["left_area"] or context["timeout"]
                                            or (context["stopped"] and not infos[k + 1]["is_success"]))
        assert r == pytest.approx(expected, abs=1e-9), k
        previous = a


@pytest.mark.parametrize("env_id", ["CartDock-v0", "CartDock-v1"])
def test_v0_and_v1_rewards_follow_the_first_release_formula(env_id):
    rewards, infos = _episode(env_id, controllers.make("pid"))
    assert infos[-1]["is_success"]
    for k, r in enumerate(rewards):
        expected = 10.0 * (_d(infos[k]["truth"]) - _d(infos[k + 1]["truth"])) - 0.01
        if k == len(rewards) - 1:
            expected += 10.0  # the success bonus
        assert r == pytest.approx(expected, abs=1e-9), k
        assert set(infos[k + 1]["reward_terms"]) == {"progress", "time", "success", "collision", "failure"}


def test_v0_goal_reward_unchanged():
    env = gym.make("CartDock-v0", scenario="SC", localizer="oracle", observation="goal")
    obs, _ = env.reset(seed=2)
    for _ in range(5):
        obs, r, *_ = env.step([0.6, 0.1])
        x, y, c, s = obs["achieved_goal"].astype(float)
        assert r == pytest.approx(-(math.hypot(x, y) + 0.5 * abs(math.atan2(s, c))) * 0.1, rel=1e-5)


def test_v2_compute_reward_equals_the_step_reward_on_recorded_transitions():
    env = gym.make("CartDock-v2", scenario="SC", localizer="oracle", observation="goal")
    pid = controllers.make("pid").bind(env)
    obs, _ = env.reset(seed=5, options={"start_offset": (-0.02, -0.05)})
    achieved, desired, infos, rewards = [], [], [], []
    done = False
    while not done:
        action = pid.predict(obs)[0] + (0.2 if len(rewards) % 7 == 3 else 0.0)  # some action changes
        obs, r, terminated, truncated, info = env.step(action)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(r)
        done = terminated or truncated
    assert infos[-1]["is_success"]
    batch = env.unwrapped.compute_reward(np.array(achieved), np.array(desired), infos)
    np.testing.assert_allclose(batch, rewards, rtol=1e-6, atol=1e-9)
    # relabelled to its own stop pose, the last transition earns the full success and accuracy bonus
    spec = env.unwrapped.reward_spec
    own = env.unwrapped.compute_reward(achieved[-1], achieved[-1], infos[-1])
    change = infos[-1]["reward_context"]["action_change"]
    assert own == pytest.approx(spec.success_bonus + spec.accuracy_bonus - spec.time_penalty
                                - spec.smoothness_penalty * change, rel=1e-6)


def test_v2_refuses_weights_that_let_a_hover_beat_a_dock():
    with pytest.raises(ValueError, match="success_bonus"):
        gym.make("CartDock-v2", reward=RewardSpec(success_bonus=0.5, failure_penalty=0.1))
    gym.make("CartDock-v1", reward=RewardSpec(success_bonus=0.5, failure_penalty=0.1))  # v1 has no such rule
    with pytest.raises(ValueError, match="fixed by the env version"):
        gym.make("CartDock-v2", reward_v2=False)
