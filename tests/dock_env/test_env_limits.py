"""Episode length (the env's own truncation and gym.make's TimeLimit) and start offset bounds."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env
from dock_env import CartSpec, TaskSpec
from dock_env.env import CartDockEnv
from dock_env.scenarios import MAX_START_YAW, build_scene

STAND_STILL = np.zeros(2, dtype=np.float32)  # never travels, so never "stops": only the step limit ends it


def _first_truncation(env, limit: int = 2000) -> int:
    env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    for step in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(STAND_STILL)
        assert not terminated
        if truncated:
            return step
    raise AssertionError(f"not truncated within {limit} steps")


def test_the_registered_step_limit_is_the_tasks():
    env = gym.make("CartDock-v0")
    assert env.spec.max_episode_steps == TaskSpec().max_steps == 400
    assert gym.spec("CartDock-v0").max_episode_steps == 400


def test_time_limit_and_the_envs_own_truncation_agree():
    wrapped = gym.make("CartDock-v0", localizer="oracle")
    assert _first_truncation(wrapped) == 400
    # the bare env (no TimeLimit) truncates at the same step by itself
    assert _first_truncation(CartDockEnv()) == 400
    without_limit = gym.make("CartDock-v0", max_episode_steps=-1)
    assert not isinstance(without_limit, gym.wrappers.TimeLimit)
    assert _first_truncation(without_limit) == 400


@pytest.mark.parametrize("steps", [30, 450])
def test_a_custom_step_limit_with_max_episode_steps(steps):
    env = gym.make("CartDock-v0", task=TaskSpec(max_steps=steps), max_episode_steps=steps)
    assert env.spec.max_episode_steps == steps
    assert _first_truncation(env) == steps


def test_a_shorter_task_limit_ends_episodes_even_without_max_episode_steps():
    assert _first_truncation(gym.make("CartDock-v0", task=TaskSpec(max_steps=30))) == 30


@pytest.mark.parametrize("yaw", [10.0, -10.0, 4.0, math.pi / 2, -3.0])
def test_a_start_yaw_beyond_pi_over_2_is_refused_as_probably_degrees(yaw):
    env = gym.make("CartDock-v0")
    with pytest.raises(ValueError, match=r"start_offset yaw is in radians.*did you mean math\.radians"):
        env.reset(seed=0, options={"start_offset": (0.05, yaw)})


def test_the_degrees_mistake_gets_the_fix_in_the_message():
    with pytest.raises(ValueError, match=r"got 10 \(did you mean math\.radians\(10\)\?\)"):
        gym.make("CartDock-v0").reset(seed=0, options={"start_offset": (0.05, 10)})


@pytest.mark.parametrize("y", [5.0, -0.5, 0.37])
def test_a_lateral_offset_outside_the_cart_is_refused(y):
    env = gym.make("CartDock-v0", scenario="SW")
    with pytest.raises(ValueError, match=r"start_offset y .*half_width"):
        env.reset(seed=0, options={"start_offset": (y, 0.0)})


def test_offsets_inside_the_bounds_start_where_asked():
    cart = CartSpec()
    rng = np.random.default_rng(0)
    for y, yaw in [(cart.half_width, MAX_START_YAW - 1e-6), (-cart.half_width, -(MAX_START_YAW - 1e-6)),
                   (0.05, math.radians(10)), (0.0, 0.0)]:
        scene = build_scene("SC", cart, rng, 1.36, start_offset=(y, yaw))
        assert (scene.start.y, scene.start.yaw) == (y, yaw)


def test_the_lateral_bound_follows_the_cart():
    wide = CartSpec(rail_gap=1.0)
    assert wide.half_width > 0.6
    scene = build_scene("SC", wide, np.random.default_rng(0), 1.36, start_offset=(0.6, 0.0))
    assert scene.start.y == 0.6
    with pytest.raises(ValueError, match="start_offset y"):
        build_scene("SC", CartSpec(), np.random.default_rng(0), 1.36, start_offset=(0.6, 0.0))


def test_every_protocol_start_is_within_the_bounds():
    from experiments.runner.conditions import HARD_OFFSET_LIMITS

    y_max, yaw_max = HARD_OFFSET_LIMITS
    assert y_max <= CartSpec().half_width and yaw_max < MAX_START_YAW
    for y, yaw in dock_env.PAPER_START_OFFSETS:
        assert abs(y) <= CartSpec().half_width and abs(yaw) < MAX_START_YAW
