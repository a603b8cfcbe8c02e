"""Domain randomisation, per-episode specs, the belief and residual options of training, and what the
policy JSON records."""

import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env  # noqa: F401
from controllers.learned import PolicyAdapterWrapper, ResidualAction
from controllers.pid import PIDParams
from dock_env import LidarSpec, RobotSpec
from experiments.training import CurriculumEnv, TrainConfig
from experiments.training.randomization import draw_options, parse_ranges

RANGES = ("robot.motor_lag=0.02:0.2", "robot.odom_scale_sigma=0:0.04", "lidar.n_beams=400:800",
          "episode.start_distance=1.0:1.8")


def test_randomize_entries_are_checked_with_the_valid_choices():
    with pytest.raises(ValueError, match="valid: robot, lidar, episode"):
        parse_ranges(["wheel.radius=1:2"])
    with pytest.raises(ValueError, match="motor_lag"):
        parse_ranges(["robot.v_max=0.1:0.2"])  # the action scale: fixed, so not offered
    with pytest.raises(ValueError, match="LOW <= HIGH"):
        parse_ranges(["robot.mass=90:40"])
    with pytest.raises(ValueError, match="dropout"):
        parse_ranges(["lidar.dropout=0:1.5"])  # LidarSpec.dropout must be < 1
    with pytest.raises(ValueError, match="more than once"):
        parse_ranges(["robot.mass=40:50", "robot.mass=60:70"])
    with pytest.raises(ValueError, match="TARGET.FIELD=LOW:HIGH"):
        TrainConfig(randomize=("motor_lag",))


def test_draws_stay_in_range_and_repeat_with_the_seed():
    ranges = parse_ranges(RANGES)
    first = [draw_options(ranges, np.random.default_rng(7), RobotSpec(), LidarSpec()) for _ in range(2)]
    assert first[0] == first[1]
    rng = np.random.default_rng(1)
    for _ in range(200):
        o = draw_options(ranges, rng, RobotSpec(), LidarSpec())
        assert 0.02 <= o["robot"].motor_lag <= 0.2 and 0 <= o["robot"].odom_scale_sigma <= 0.04
        assert isinstance(o["lidar"].n_beams, int) and 400 <= o["lidar"].n_beams <= 800
        assert 1.0 <= o["start_distance"] <= 1.8
        assert o["robot"].mass == RobotSpec().mass  # fields not named keep the env's value


def test_randomised_episodes_are_deterministic_and_shift_no_other_draw():
    def episodes(randomize):
        env = CurriculumEnv(("SC", "random"), randomize=parse_ranges(randomize))
        out = []
        for k in range(4):
            env.reset(seed=11 if k == 0 else None)
            inner = env.active.unwrapped
            out.append((env._active, inner.scene.params["start_offset"], inner.episode_robot,
                        inner.episode_task.start_distance))
        return out

    plain, rand, again, drive = episodes(()), episodes(RANGES), episodes(RANGES), episodes(RANGES[:3])
    assert rand == again
    assert [p[:2] for p in plain] == [r[:2] for r in drive]  # scenario and start offset unchanged
    assert all(r[2].motor_lag != RobotSpec().motor_lag for r in rand)
    assert all(1.0 <= r[3] <= 1.8 for r in rand) and all(p[3] == dock_env.TaskSpec().start_distance for p in plain)
    # a drawn start distance scales the offset range by (d / 1.36)^2, from the same uniform draws
    assert [p[0] for p in plain] == [r[0] for r in rand]
    for p, r in zip(plain, rand, strict=True):
        scale = (r[3] / dock_env.TaskSpec().start_distance) ** 2
        assert r[1][0] == pytest.approx(p[1][0] * scale) and r[1][1] == pytest.approx(p[1][1] * scale)


def test_episode_specs_change_the_drive_and_the_lidar_for_one_episode_only():
    env = gym.make("CartDock-v2", scenario="SC", localizer=None)
    env.reset(seed=0, options={"robot": RobotSpec(motor_lag=0.3), "lidar": LidarSpec(n_beams=200)})
    assert env.unwrapped.scan.ranges.shape == (2, 200) and env.unwrapped.world.drive.robot.motor_lag == 0.3
    env.reset(seed=0)
    assert env.unwrapped.scan.ranges.shape == (2, 800) and env.unwrapped.episode_robot == RobotSpec()
    # a slower drive: the same command covers less ground (tau 1 s: below the acceleration limit)
    lengths = []
    for lag in (0.05, 1.0):
        env.reset(seed=0, options={"robot": RobotSpec(motor_lag=lag), "start_offset": (0.0, 0.0)})
        env.step([1.0, 0.0])
        lengths.append(env.unwrapped.world.pose.x)
    assert lengths[1] < lengths[0]
    with pytest.raises(ValueError, match="v_max"):
        env.reset(options={"robot": RobotSpec(v_max=1.0)})
    with pytest.raises(ValueError, match="RobotSpec"):
        env.reset(options={"robot": {"motor_lag": 0.1}})
    scan = gym.make("CartDock-v2", scenario="SC", localizer=None, observation="scan")
    with pytest.raises(ValueError, match="n_beams"):
        scan.reset(options={"lidar": LidarSpec(n_beams=200)})


def test_a_residual_policy_without_correction_drives_exactly_like_pid():
    """Outputs inside the dead zone add nothing: the wrapped env follows PID's own commands."""
    pid_env = gym.make("CartDock-v2", scenario="DC", localizer="gr")
    pid = controllers.make("pid")
    result = controllers.run_trial(pid_env, pid, seed=4, start_offset=(0.05, math.radians(10)))
    assert result.success
    env = PolicyAdapterWrapper(gym.make("CartDock-v2", scenario="DC", localizer="gr"), residual=(0.5, 0.1))
    env.reset(seed=4, options={"start_offset": (0.05, math.radians(10))})
    done, steps, rng = False, 0, np.random.default_rng(0)
    while not done:
        _, _, terminated, truncated, info = env.step(rng.uniform(-0.29, 0.29, 2))  # inside the 0.3 dead zone
        done, steps = terminated or truncated, steps + 1
    assert steps == result.steps and info["is_success"]
    assert info["truth"].y == pytest.approx(result.stop_errors[1], abs=1e-12)


def test_residual_bound_is_checked_and_holds_pid_at_its_stop():
    with pytest.raises(ValueError, match="residual bound"):
        ResidualAction((0.5,))
    with pytest.raises(ValueError, match="residual bound"):
        ResidualAction((0.0, 0.0))
    with pytest.raises(ValueError, match="residual bound"):
        ResidualAction((0.5, -0.1))
    with pytest.raises(ValueError, match="estimate"):
        TrainConfig(residual=(0.5, 0.1), observation="scan")


def test_a_zero_angular_bound_leaves_the_steering_to_pid_and_the_base_takes_its_own_parameters():
    """a = clip(a_pid + b a', -1, 1) by its closed form: with b_omega = 0 the angular command is PID's
    whatever the policy outputs; the base PID is the one of the given PIDParams."""
    env = gym.make("CartDock-v2", scenario="SC", localizer="oracle")
    base = PIDParams(v_max=0.4, slow_distance=0.25)
    residual = ResidualAction((0.5, 0.0), base)
    residual.bind(env)
    assert residual.pid.params == base
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(1)
    for k in range(40):
        pid = residual.base(obs[None], episode_start=np.array([k == 0])).copy()
        correction = rng.uniform(-1, 1, (1, 2))
        action = residual.combine(correction)
        assert action[0, 1] == pid[0, 1]
        assert action[0, 0] == pytest.approx(np.clip(pid[0, 0] + 0.5 * correction[0, 0], -1, 1)) or np.all(
            action == pid)  # held: PID's own command once it has stopped
        obs, *_ = env.step(action[0])


def test_residual_base_overrides_are_checked():
    with pytest.raises(ValueError, match="needs residual"):
        TrainConfig(residual_base=("v_max=0.4",))
    with pytest.raises(ValueError, match="unknown PIDParams.*vmax.*valid: v_max"):
        TrainConfig(residual=(1.0, 0.0), residual_base=("vmax=0.4",))
    with pytest.raises(ValueError, match="FIELD=NUMBER"):
        TrainConfig(residual=(1.0, 0.0), residual_base=("v_max",))
    with pytest.raises(ValueError, match="v_min"):
        TrainConfig(residual=(1.0, 0.0), residual_base=("v_max=0.01",))  # below v_min


def test_policy_json_records_what_it_was_trained_on(tmp_path):
    from experiments.training import train

    config = TrainConfig(timesteps=256, n_envs=2, n_steps=64, batch_size=64, eval_freq=0, checkpoint_freq=0,
                         residual=(0.5, 0.1), belief="ekf", randomize=RANGES[:2], reward=("time_penalty=0.03",),
                         seed=5, residual_base=("v_max=0.4", "align_distance=0.8"))
    record = train(config, tmp_path / "run", verbose=False)
    import json

    saved = json.loads((tmp_path / "run" / "model.json").read_text())
    assert saved["env"]["id"] == "CartDock-v2" and saved["belief"] == "ekf" and saved["residual"] == [0.5, 0.1]
    assert saved["env"]["randomize"] == list(RANGES[:2]) and saved["env"]["reward"]["time_penalty"] == 0.03
    assert saved["train_config"]["seed"] == 5 and saved["training"]["timesteps"] == record["timesteps"] >= 256
    policy = controllers.make("ppo", path=tmp_path / "run" / "model.zip")
    assert policy.filter_name == "ekf" and policy.residual is not None  # acts as it was trained
    assert saved["residual_base"]["v_max"] == 0.4 and saved["residual_base"]["kp"] == PIDParams().kp
    assert policy.residual.pid.params == PIDParams(v_max=0.4, align_distance=0.8)
