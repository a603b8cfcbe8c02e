"""The step ``info`` contract: reproducible from the seed (Gymnasium's check_env, every localizer and
scenario), the localizer's wall time kept on the stage, and ``stop_errors`` = R in S where the drive
to S ended, in every mode."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import controllers
import dock_env
from dock_env import PAPER_START_OFFSETS, Pose2D, TaskSpec, compose, inverse
from dock_env.env import CartDockEnv
from dock_env.localization_stage import localization_stage


@pytest.mark.parametrize("scenario", dock_env.SCENARIOS)
@pytest.mark.parametrize("localizer", dock_env.localizer_names())
def test_check_env_passes_with_the_localization_stage(localizer, scenario):
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=localizer)
    with warnings.catch_warnings():
        # the stage is what is checked here, so the env is checked with its wrappers on
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize("localizer", ["gr", "oracle"])
def test_the_localizer_wall_time_is_on_the_stage_not_in_info(localizer):
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer=localizer)
    stage = localization_stage(env)
    _, info = env.reset(seed=0)
    times = [stage.last_loc_ms]
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(2))
        times.append(stage.last_loc_ms)
        assert "loc_ms" not in info
    result = controllers.run_trial(env, controllers.make("pid"), seed=0, max_steps=3)
    assert len(result.loc_ms) == 4
    measured = localizer != "oracle"  # the oracle reads the truth: nothing to time
    assert all((t > 0) == measured for t in [*times, *result.loc_ms])


def test_a_bare_env_has_no_stage():
    with pytest.raises(ValueError, match="no LocalizationStage"):
        localization_stage(CartDockEnv())
    with pytest.raises(ValueError, match="no LocalizationStage"):
        controllers.run_trial(CartDockEnv(), controllers.make("pid"), seed=0)


def _robot_in_stop(env) -> Pose2D:
    """R in S from the robot's world pose: the world is frame C, S is C moved -stop_distance along x."""
    stop = Pose2D(-env.unwrapped.task.stop_distance, 0.0, 0.0)
    return compose(inverse(stop), env.unwrapped.world.pose)


def _drive(env, controller, seed, start_offset):
    """Steps of ``controller`` until the episode ends: (info, R in S) per step."""
    controller.bind(env)
    obs, info = env.reset(seed=seed, options={"start_offset": start_offset})
    assert info["stop_errors"] is None
    steps, done = [], False
    while not done:
        action, _ = controller.predict(obs, state=None, episode_start=np.array([not steps]), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        steps.append((info, _robot_in_stop(env)))
        done = terminated or truncated
    return steps


def _close(a: Pose2D, b: Pose2D) -> bool:
    return np.allclose((a.x, a.y, a.yaw), (b.x, b.y, b.yaw), rtol=0, atol=1e-12)


@pytest.mark.parametrize("scenario", ["SC", "DC"])
def test_stop_errors_is_the_pose_in_s_where_the_robot_stops(scenario):
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer="oracle")
    steps = _drive(env, controllers.make("pid"), 2, PAPER_START_OFFSETS[1])
    assert all(info["stop_errors"] is None for info, _ in steps[:-1])
    info, expected = steps[-1]
    assert info["is_success"] and _close(info["stop_errors"], expected)
    result = controllers.run_trial(env, controllers.make("pid"), seed=2, start_offset=PAPER_START_OFFSETS[1])
    assert result.steps == len(steps)
    assert result.stop_errors == (expected.x, expected.y, expected.yaw)


def test_stop_errors_in_pin_mode_keeps_the_stop_at_s():
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="oracle", task=TaskSpec(dock_to_pin=True))
    steps = _drive(env, controllers.make("pid", to_pin=True), 3, PAPER_START_OFFSETS[0])
    first = next(k for k, (info, _) in enumerate(steps) if info["stop_errors"] is not None)
    info, expected = steps[first]
    assert info["phase"] == "to_pin" and _close(info["stop_errors"], expected)
    assert all(later["stop_errors"] == info["stop_errors"] for later, _ in steps[first:])
    last, at_end = steps[-1]
    assert last["phase"] == "docked" and abs(at_end.x - env.unwrapped.task.stop_distance) < 0.035


def test_stop_errors_is_set_when_the_episode_ends_without_a_stop():
    env = gym.make(dock_env.ENV_ID, localizer="oracle", task=TaskSpec(max_steps=5), max_episode_steps=5)
    env.reset(seed=1)
    for _ in range(4):
        info = env.step(np.array([0.5, 0.0]))[-1]
        assert info["stop_errors"] is None
    _, _, terminated, truncated, info = env.step(np.array([0.5, 0.0]))
    assert truncated and not terminated and _close(info["stop_errors"], _robot_in_stop(env))


def test_stop_errors_is_nan_when_the_trial_is_cut_before_the_end():
    env = gym.make(dock_env.ENV_ID, localizer="oracle")
    result = controllers.run_trial(env, controllers.make("pid"), seed=0, max_steps=3)
    assert np.isnan(result.stop_errors).all() and math.isfinite(result.pin_errors[0])
