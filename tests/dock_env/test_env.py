import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import dock_env
from dock_env import CartSpec, RobotSpec, TaskSpec
from dock_env.env import OBSERVATION_MODES

SCENARIOS = dock_env.SCENARIOS


@pytest.mark.parametrize("observation", OBSERVATION_MODES)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_env_checkers_pass_without_warnings(scenario, observation):
    env = gym.make("CartDock-v0", scenario=scenario, observation=observation, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # check_env renders render_mode="human" too: on a headless machine that rightly warns it shows nothing
        warnings.filterwarnings("ignore", message=".*render_mode='human' draws in a matplotlib window")
        check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env.unwrapped, warn=True)


def _rollout(env, seed, actions):
    records = []
    obs, _ = env.reset(seed=seed)
    records.append(obs)
    for k, action in enumerate(actions):
        obs, reward, terminated, truncated, _ = env.step(action)
        records.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + k + 1)
            records.append(obs)
    return records


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, tuple):
            np.testing.assert_array_equal(x[0], y[0])
            assert x[1:] == y[1:]
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("observation", ["estimate", "scan"])
def test_same_seed_same_actions_identical_for_500_steps(observation):
    actions = np.random.default_rng(1).uniform(-1, 1, (500, 2))
    actions[:, 0] = np.abs(actions[:, 0])  # mostly forward, so episodes reach the cart
    runs = [_rollout(gym.make("CartDock-v0", scenario="random", observation=observation), 5, actions)
            for _ in range(2)]
    _assert_same(*runs)


def test_used_env_reset_matches_fresh_env():
    actions = np.full((40, 2), (0.8, 0.3))
    used = gym.make("CartDock-v0", scenario="DC")
    _rollout(used, 11, actions)
    _assert_same(_rollout(used, 3, actions), _rollout(gym.make("CartDock-v0", scenario="DC"), 3, actions))


def test_sync_and_async_vector_envs_agree():
    def make(i):
        return lambda: gym.make("CartDock-v0", scenario=SCENARIOS[i % len(SCENARIOS)])

    actions = np.random.default_rng(2).uniform(-0.2, 1, (60, 3, 2))
    results = []
    for cls in (SyncVectorEnv, AsyncVectorEnv):
        envs = cls([make(i) for i in range(3)])
        obs, _ = envs.reset(seed=21)
        trace = [obs]
        for a in actions:
            obs, rew, term, trunc, _ = envs.step(a)
            trace += [obs, rew, term, trunc]
        envs.close()
        results.append(trace)
    for x, y in zip(*results, strict=True):
        np.testing.assert_array_equal(x, y)


def test_env_pickles_mid_episode_and_continues_identically():
    env = gym.make("CartDock-v0", scenario="TW", observation="scan")
    env.reset(seed=4)
    for _ in range(7):
        env.step([0.6, -0.2])
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a, b = env.step([0.7, 0.1]), copy.step([0.7, 0.1])
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]


@pytest.mark.parametrize("bad", [[float("nan"), 0.0], [0.0, float("inf")], [1.0], [[1.0, 0.0]], [1, 2, 3], "go"])
def test_bad_actions_raise_value_error(bad):
    env = gym.make("CartDock-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_out_of_range_actions_act_as_clipped():
    big = np.array([[3.0, -7.0], [-2.0, 0.5], [1.5, 1.5]])
    runs = []
    for actions in (big, np.clip(big, -1, 1)):
        env = gym.make("CartDock-v0", scenario="SW")
        runs.append(_rollout(env, 9, np.repeat(actions, 5, axis=0)))
    _assert_same(*runs)


def test_unknown_names_list_valid_choices():
    with pytest.raises(ValueError, match="SC, SW, DC, TW, random"):
        gym.make("CartDock-v0", scenario="XX")
    with pytest.raises(ValueError, match="oracle, gr, gr_faithful, cl"):
        gym.make("CartDock-v0", localizer="icp")
    with pytest.raises(ValueError, match="estimate, scan, goal"):
        gym.make("CartDock-v0", observation="image")
    with pytest.raises(ValueError, match="start_offset"):
        gym.make("CartDock-v0").reset(seed=0, options={"start_offset": (0.1,)})
    valid = r"valid: \['start_offset', 'start_distance', 'tolerance_scale', 'scenario_params', 'robot', 'lidar'\]"
    with pytest.raises(ValueError, match=valid):
        gym.make("CartDock-v0").reset(seed=0, options={"start": 1})


def test_invalid_config_names_the_field():
    with pytest.raises(ValueError, match="RobotSpec.width"):
        gym.make("CartDock-v0", robot=RobotSpec(width=-0.35))
    with pytest.raises(ValueError, match="gap"):
        gym.make("CartDock-v0", scenario="SW", scenario_params={"gap": -0.1})


def _drive(env, offset, policy, max_steps=400):
    obs, info = env.reset(seed=0, options={"start_offset": offset})
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        if terminated or truncated:
            break
    return info


def test_full_speed_into_a_rail_is_a_collision_not_a_tunnel():
    cart, task = CartSpec(), TaskSpec()
    env = gym.make("CartDock-v0", scenario="SC")
    # aimed at the front face of the left rail's leg, 0.30 m left of the axis
    info = _drive(env, (0.30, 0.0), lambda obs, info: [1.0, 0.0])
    assert info["collision"] and not info["is_success"]
    robot_front = info["truth"].x - task.stop_distance + RobotSpec().length / 2  # x in frame C
    assert robot_front < cart.mouth_x + 0.01  # stopped at the face, not through it


def test_full_speed_into_a_side_rail_is_a_collision():
    env = gym.make("CartDock-v0", scenario="SC")
    # enters the cart steering hard left: the body meets the left rail's long section
    info = _drive(env, (0.0, 0.0), lambda obs, info: [1.0, 0.35 if info["phase"] == "entering" else 0.0])
    assert info["collision"]
    in_cart_y = info["truth"].y
    assert abs(in_cart_y) < CartSpec().rail_gap / 2  # the centre never crossed the rail


def test_oracle_guided_straight_drive_docks():
    env = gym.make("CartDock-v0", scenario="TW", localizer="oracle")
    stop = TaskSpec().stop_distance

    def straight(obs, info):
        remaining = obs[1] - stop  # estimated distance of S ahead along x
        return [float(np.clip(remaining / 0.25, 0.0, 1.0)) if remaining > 0.003 else 0.0, 0.0]

    info = _drive(env, (0.0, 0.0), straight)
    assert info["is_success"], info
    x_err, y_err, yaw_err = info["errors"]
    assert abs(x_err) < 0.035 and abs(y_err) < 0.035 and abs(yaw_err) < math.radians(4)


def test_reward_terms_sum_to_reward_and_info_is_consistent():
    env = gym.make("CartDock-v0", scenario="SW")
    env.reset(seed=2)
    _, reward, _, _, info = env.step([0.5, 0.0])
    assert math.isclose(reward, sum(info["reward_terms"].values()))
    truth, cart = info["truth"], info["truth_cart"]
    # R in S and C in R describe the same robot pose: x_S = -(stop) + x_C where x_C = -R^T t
    in_cart = dock_env.inverse(cart)
    assert math.isclose(truth.x, in_cart.x + TaskSpec().stop_distance, abs_tol=1e-9)
    assert math.isclose(truth.y, in_cart.y, abs_tol=1e-9)


def test_goal_reward_matches_step_reward_and_vectorises():
    env = gym.make("CartDock-v0", scenario="SC", observation="goal")
    obs, info = env.reset(seed=1)
    goals, desired, infos, rewards = [], [], [], []
    for _ in range(5):
        obs, reward, _, _, info = env.step([0.6, 0.1])
        goals.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    batch = env.unwrapped.compute_reward(np.array(goals), np.array(desired), infos)
    np.testing.assert_allclose(batch, rewards, rtol=1e-6)
    at_goal = env.unwrapped.compute_reward(desired[0], desired[0], None)
    assert at_goal == pytest.approx(env.unwrapped.reward_spec.success_bonus)


def test_render_rgb_array_draws_the_scene():
    env = gym.make("CartDock-v0", scenario="DC", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # rails, walls, robot, points, frames


def test_human_render_mode_runs_headless():
    import matplotlib

    matplotlib.use("Agg")  # no display here: the frame goes to an off-screen figure
    env = gym.make("CartDock-v0", scenario="SC", render_mode="human")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="(?i)backend is 'agg'.*nothing will appear") as record:
        for _ in range(3):
            env.step([0.5, 0.0])
    assert len(record) == 1  # said once, at the first frame
    window = env.unwrapped._window
    assert window is not None and window.get_array().shape == env.unwrapped.render_frame().shape
    env.close()
    assert env.unwrapped._window is None
