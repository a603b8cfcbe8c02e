"""A policy trained across control periods: its randomisation, its features and where it binds."""

import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
from controllers import learned
from controllers.base import EnvBinding
from dock_env import TaskSpec
from dock_env.realism import realism_kwargs
from experiments.training import CurriculumEnv, TrainConfig, train
from experiments.training.randomization import draw_options, parse_range, parse_ranges

TINY = {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "eval_freq": 0,
        "eval_episodes": 1, "checkpoint_freq": 0, "net_arch": (16, 16), "residual": (1.0, 0.0),
        "randomize": ("task.control_dt=0.1:0.2", "episode.latency=0:0.155")}


@pytest.fixture(scope="module")
def period_policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("period")
    train(TrainConfig(**TINY), out, verbose=False)
    return out / "model.zip"


def test_control_periods_are_drawn_in_whole_physics_steps_over_the_range():
    rng = np.random.default_rng(0)
    (r,) = parse_ranges(["task.control_dt=0.1:0.2"])
    drawn = {draw_options([r], rng, None, None)["control_dt"] for _ in range(400)}
    assert drawn == {0.1, 0.12, 0.14, 0.16, 0.18, 0.2}  # 5 .. 10 steps of 20 ms, each one drawn
    with pytest.raises(ValueError, match="no control period"):
        parse_range("task.control_dt=0.11:0.115")
    with pytest.raises(ValueError, match="latency must be >= 0"):
        parse_range("episode.latency=-0.1:0.1")


def test_a_seeded_run_across_periods_repeats_itself_episode_for_episode():
    """Two CurriculumEnvs reset with one seed give the same episodes, also when a scenario's first
    episode runs at another period than the env's own and a later one at its own (then the
    scenario's env must still get its first-use seed, not start from fresh entropy)."""
    def episodes(n=12):
        env = CurriculumEnv(scenarios=("SC",), randomize=parse_ranges(["task.control_dt=0.1:0.2"]))
        starts = [env.reset(seed=7)[0]] + [env.reset()[0] for _ in range(n - 1)]
        periods = [round(env.dt, 2)]
        for _ in range(n - 1):
            env.reset()
            periods.append(round(env.dt, 2))
        env.close()
        return np.array(starts), periods

    first, periods = episodes()
    second, _ = episodes()
    assert 0.1 in periods and len(set(periods)) > 2  # the env's own period and others both occur
    np.testing.assert_array_equal(first, second)


def test_an_episode_at_the_paper_period_runs_10_physics_steps_of_20_ms_and_the_features_carry_it():
    env = CurriculumEnv(("DC",), randomize=parse_ranges(["task.control_dt=0.2:0.2", "episode.latency=0.155:0.155"]))
    wrapped = learned.PolicyAdapterWrapper(env, period=True, residual=(1.0, 0.0))
    obs, _ = wrapped.reset(seed=3)
    assert env.task.control_dt == 0.2 and env.task.physics_substeps == 10 and env.dt == 0.2
    assert env.specs[0] == TaskSpec()  # the env's own task is what a saved policy records
    assert env._stage(env.active).latency == 0.155
    assert obs.shape == (12,) and obs[-1] == pytest.approx(2.0)  # 0.2 s in units of 0.1 s
    assert wrapped.residual.pid.binding.dt == 0.2  # the residual's PID acts at the episode's period
    obs, *_ = wrapped.step(np.zeros(2))
    assert obs[-1] == pytest.approx(2.0)
    assert env.active.unwrapped.world.pose is not None


def test_the_period_feature_is_the_bound_period_in_tenths_of_a_second():
    features = learned.EstimateFeatures(EnvBinding(0.7, 0.16, 0.4, 1.0), period=True)
    obs = np.array([1.0, -1.4, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    assert features.update(obs)[-1] == pytest.approx(1.6)
    assert learned.EstimateFeatures(EnvBinding(0.7, 0.16, 0.4, 1.0)).update(obs).shape == (11,)  # without: as before


def test_a_period_policy_binds_across_its_range_and_names_the_field_outside_it(period_policy):
    policy = controllers.make("ppo", path=period_policy)
    assert policy.config["task"]["control_dt_range"] == [0.1, 0.2]
    assert policy.config["features"][-1] == "control_dt"
    for dt in (0.1, 0.15, 0.2):
        env = gym.make("CartDock-v2", scenario="SC", task=TaskSpec(control_dt=dt))
        policy.bind(env)
        obs, _ = env.reset(seed=0)
        action, _ = policy.predict(obs)
        assert action.shape == (2,) and np.all(np.isfinite(action))
    paper = gym.make("CartDock-v2", scenario="SC", **realism_kwargs("paper"))  # 5 Hz, 155 ms
    policy.bind(paper)
    for dt in (0.3, 0.05):
        with pytest.raises(ValueError, match=r"TaskSpec\.control_dt from 0\.1 to 0\.2 s, the env has " + str(dt)):
            policy.bind(gym.make("CartDock-v2", scenario="SC", task=TaskSpec(control_dt=dt)))


def test_a_single_period_policy_still_refuses_another_period(period_policy, tmp_path):
    import json
    import shutil

    zip_path = tmp_path / "fixed.zip"
    shutil.copy(period_policy, zip_path)
    config = json.loads(period_policy.with_suffix(".json").read_text())
    del config["task"]["control_dt_range"]
    zip_path.with_suffix(".json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"TaskSpec\.control_dt = 0\.1"):
        controllers.make("ppo", path=zip_path).bind(gym.make("CartDock-v2", task=TaskSpec(control_dt=0.2)))


def test_a_scan_policy_cannot_randomise_the_period():
    with pytest.raises(ValueError, match="task.control_dt needs observation"):
        TrainConfig(observation="scan", randomize=("task.control_dt=0.1:0.2",))


def test_the_time_penalty_per_second_is_kept_at_every_period():
    from dock_env.env import RewardSpec

    env = CurriculumEnv(("SC",), randomize=parse_ranges(["task.control_dt=0.2:0.2"]),
                        reward=RewardSpec(time_penalty=0.1), env_id="CartDock-v2")
    env.reset(seed=0)
    assert math.isclose(env.active.unwrapped.reward_spec.time_penalty, 0.2)


def test_the_learned_study_runs_a_period_policy_at_5_hz_and_leaves_out_one_that_cannot(period_policy):
    from experiments.runner.conditions import make_env
    from experiments.studies.learned.study import HARSH_WORN_ROBOT, PolicyEntry, learned_trials

    sets = learned_trials(localizers=("gr",), sets=("paper", "realism", "realism_prior", "worn_harsh"), quick=True,
                          policies=(PolicyEntry("", None), PolicyEntry("tiny", str(period_policy))))
    labels = {name: {t.controller_label for t in specs} for name, specs in sets.items()}
    assert {"ppo", "pid@base", "ppo@tiny", "pid@tiny.base"} <= labels["paper"]
    for name in ("realism", "realism_prior"):  # the shipped policy (0.1 s only) has no rows at 5 Hz
        assert "ppo" not in labels[name] and "pid@base" not in labels[name]
        assert {"ppo@tiny", "ppo+ekf@tiny", "pid", "pid+ekf"} <= labels[name]
        assert all(t.profile == "paper" and t.deskew and t.prior == (name == "realism_prior") for t in sets[name])
    paper = {(t.scenario, t.start_y, t.seed) for t in sets["paper"]}
    assert {(t.scenario, t.start_y, t.seed) for t in sets["realism"]} == paper  # paired with the paper set
    harsh = next(t for t in sets["worn_harsh"] if t.controller_label == "pid")
    robot = make_env(harsh).unwrapped.robot
    assert (robot.mass, robot.accel_max, robot.motor_lag) == (120.0, 0.25, 0.15) == tuple(
        HARSH_WORN_ROBOT[k] for k in ("mass", "accel_max", "motor_lag"))
    assert (robot.odom_scale_sigma, robot.odom_v_sigma, robot.odom_omega_sigma) == (0.03, 0.02, 0.02)


def test_the_residual_pid_runs_on_the_policys_belief_filter(period_policy):
    policy = controllers.make("ppo", path=period_policy, filter="ekf")
    assert policy.residual.pid.filter_name == "ekf"
    assert controllers.make("ppo", path=period_policy).residual.pid.filter_name is None


def test_the_shipped_period_policy_binds_at_5_and_10_hz_and_docks_a_paper_profile_trial():
    """controllers/policies/ppo_period.*: trained across 0.1-0.2 s, it binds at the paper's 5 Hz loop
    (which the 10 Hz policy refuses), refuses 0.3 s naming the field, and on the EKF belief docks a
    `paper`-profile trial (de-skewed, with the prior) within the paper's tolerance."""
    from dataclasses import replace

    from controllers.policy_io import POLICY_DIR
    from experiments.runner.conditions import build_trials, make_env

    path = POLICY_DIR / "ppo_period.zip"
    assert path.stat().st_size < 1_000_000
    policy = controllers.make("ppo", path=path, filter="ekf")
    assert policy.config["task"]["control_dt_range"] == [0.1, 0.2]
    assert not policy.config["training"]["git_commit"].endswith("+dirty")  # trained from a committed tree
    with pytest.raises(ValueError, match=r"TaskSpec\.control_dt"):
        controllers.make("ppo").bind(gym.make("CartDock-v2", scenario="SC", **realism_kwargs("paper")))
    with pytest.raises(ValueError, match=r"TaskSpec\.control_dt from 0\.1 to 0\.2 s"):
        policy.bind(gym.make("CartDock-v2", scenario="SC", task=TaskSpec(control_dt=0.3)))
    spec = replace(build_trials(localizers=("gr",), controllers_=("ppo+ekf",), profile="paper", deskew=True,
                                scenarios=("SW",), reps=1)[0], prior=True)
    env = make_env(spec)
    assert env.unwrapped.dt == pytest.approx(0.2)
    result = controllers.run_trial(env, policy, seed=spec.seed, start_offset=(spec.start_y, spec.start_yaw))
    assert result.success, result.stop_errors
    assert max(abs(result.stop_errors[0]), abs(result.stop_errors[1])) < 0.035
