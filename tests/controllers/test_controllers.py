import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controllers
import dock_env
from controllers.belief import carry_forward, robot_in_stop
from controllers.pid import pursuit_curvature
from dock_env import PAPER_START_OFFSETS, Pose2D, compose, inverse
from dock_env.robot import Odometry, odometry_displacement

# nine start poses: the paper's three offsets at its start distance (1.36 m) and at two closer points
NINE_STARTS = [(offset, distance) for offset in PAPER_START_OFFSETS for distance in (1.36, 1.2, 1.0)]
DEFAULT_ENV = gym.make("CartDock-v0")  # the default specs, for controllers driven by hand


def bound(controller):
    return controller.bind(DEFAULT_ENV)


@pytest.mark.parametrize("filter_name", [None, "ekf"])
@pytest.mark.parametrize("scenario", dock_env.PAPER_SCENARIOS)
def test_oracle_pid_docks_from_the_nine_start_poses(scenario, filter_name):
    for k, (offset, distance) in enumerate(NINE_STARTS):
        env = gym.make("CartDock-v0", scenario=scenario, localizer="oracle",
                       task=dock_env.TaskSpec(start_distance=distance))
        result = controllers.run_trial(env, controllers.make("pid", filter=filter_name), seed=k,
                                       start_offset=offset)
        assert result.success, (scenario, offset, distance, result.final_phase, result.stop_errors)
        x, y, yaw = result.stop_errors
        assert abs(x) <= 0.035 and abs(y) <= 0.035 and abs(yaw) <= math.radians(4)


def test_pure_pursuit_curvature_closed_form():
    # robot on the axis, heading along it: the goal point is straight ahead -> no curvature
    assert pursuit_curvature(Pose2D(-1.0, 0.0, 0.0), 0.5) == 0.0
    # robot 0.1 m left of the axis, heading along it: goal at (L, -0.1) in R -> kappa = 2(-0.1)/(L^2 + 0.01)
    kappa = pursuit_curvature(Pose2D(-1.0, 0.1, 0.0), 0.5)
    assert math.isclose(kappa, -0.2 / 0.26, rel_tol=1e-12)
    # the arc of that curvature through the robot passes through the goal point
    r = 1 / kappa
    assert math.isclose(0.5**2 + (-0.1 - r) ** 2, r**2, rel_tol=1e-9)


def test_robot_in_stop_is_the_inverse_chain():
    cart_in_robot = Pose2D(1.9, 0.05, math.radians(-10))
    in_s = Pose2D(*robot_in_stop((cart_in_robot.x, cart_in_robot.y, cart_in_robot.yaw), 0.7))
    # R = C * S^-1... checked through matrices: T_S_R = (T_R_C T_C_S)^-1
    expected = np.linalg.inv(cart_in_robot.matrix @ Pose2D(-0.7, 0.0, 0.0).matrix)
    np.testing.assert_allclose(in_s.matrix, expected, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-1, 1))
def test_carry_forward_keeps_the_cart_fixed_in_the_world(v, omega):
    robot_world = Pose2D(-1.5, 0.1, 0.2)
    cart_world = Pose2D(0.0, 0.0, 0.0)
    cart_in_robot = compose(inverse(robot_world), cart_world)
    moved = compose(robot_world, odometry_displacement(v, omega, 0.1))
    carried = Pose2D(*carry_forward((cart_in_robot.x, cart_in_robot.y, cart_in_robot.yaw), v, omega, 0.1))
    np.testing.assert_allclose(compose(moved, carried).matrix, cart_world.matrix, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.01, 0.4), st.floats(-1, 1), st.floats(-0.5, 0.5))
def test_odometry_displacement_inverts_noise_free_odometry_on_an_arc(v, omega, heading):
    """A robot on an arc of speed v and rate omega (closed-form circle), measured by Odometry
    without noise, is recovered exactly by odometry_displacement."""
    dt = 0.1
    start = Pose2D(0.3, -0.2, heading)
    turn = omega * dt
    chord = (v * dt if abs(turn) < 1e-12 else 2 * v / omega * math.sin(turn / 2))
    end = compose(start, Pose2D(chord * math.cos(turn / 2), chord * math.sin(turn / 2), turn))
    odometry = Odometry(dock_env.RobotSpec(odom_scale_sigma=0, odom_v_sigma=0, odom_omega_sigma=0),
                        np.random.default_rng(0))
    v_meas, omega_meas = odometry.measure(start, end, dt, np.random.default_rng(1))
    recovered = compose(start, odometry_displacement(v_meas, omega_meas, dt))
    np.testing.assert_allclose(recovered.matrix, end.matrix, atol=1e-12)


def test_dropouts_are_carried_by_odometry_and_time_out_to_a_stop():
    controller = bound(controllers.make("pid", estimate_timeout=0.3))
    valid = np.array([1, 1.9, 0.0, 1, 0, 0, 0], dtype=np.float32)
    a0, _ = controller.predict(valid, episode_start=[True])
    assert a0[0] > 0
    lost = np.array([0, 0, 0, 0, 0, 0.2, 0.0], dtype=np.float32)
    a1, _ = controller.predict(lost)
    assert a1[0] > 0  # still driving on the carried belief
    assert math.isclose(controller.belief.x, 1.9 - 0.02, abs_tol=1e-6)
    for _ in range(3):
        a, _ = controller.predict(lost)
    assert controller.phase == "lost" and np.all(a == 0)


def test_batched_predict_keeps_one_state_per_env():
    controller = bound(controllers.make("pid"))
    obs = np.array([[1, 1.9, 0.0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]], np.float32)
    actions, _ = controller.predict(obs, episode_start=[True, True])
    assert actions.shape == (2, 2) and actions[0, 0] > 0 and np.all(actions[1] == 0)


def test_bad_controller_arguments():
    with pytest.raises(ValueError, match="valid: pid"):
        controllers.make("mpc")
    with pytest.raises(ValueError, match="lookahed"):
        controllers.make("pid", lookahed=0.3)
    with pytest.raises(ValueError, match="PIDParams.lookahead"):
        controllers.make("pid", lookahead=-1.0)
    with pytest.raises(ValueError, match="ekf"):
        controllers.make("pid", filter="particle")
    with pytest.raises(ValueError, match="shape"):
        bound(controllers.make("pid")).predict(np.zeros(5))
    with pytest.raises(ValueError, match="not bound to an env"):
        controllers.make("pid").predict(np.zeros(7))


@pytest.mark.parametrize("scenario", ["SC", "TW"])
def test_odometry_mode_docks_at_the_pin_after_the_stop_point(scenario):
    env = gym.make("CartDock-v0", scenario=scenario, localizer="oracle", task=dock_env.TaskSpec(dock_to_pin=True))
    result = controllers.run_trial(env, controllers.make("pid", to_pin=True), seed=3,
                                   start_offset=PAPER_START_OFFSETS[0])
    assert result.success and result.final_phase == "docked"
    # stopped once at S (0.70 m before the pin), then again at the pin, both within tolerance
    stop_x = result.truth_in_stop[:, 0]
    assert np.any(np.abs(stop_x) < 0.035) and abs(stop_x[-1] - 0.70) < 0.035
    for errors in (result.stop_errors, result.pin_errors):
        assert abs(errors[0]) <= 0.035 and abs(errors[1]) <= 0.035 and abs(errors[2]) <= math.radians(4)
    # the last 0.7 m used odometry alone: in pin mode the estimates after the stop do not matter
    assert np.allclose(np.array(result.pin_errors[:2]), result.truth_in_stop[-1, :2] - (0.70, 0.0), atol=1e-9)


def test_pin_mode_without_the_odometry_phase_fails_at_the_stop_point():
    env = gym.make("CartDock-v0", scenario="SC", localizer="oracle", task=dock_env.TaskSpec(dock_to_pin=True))
    result = controllers.run_trial(env, controllers.make("pid"), seed=0, start_offset=(0.0, 0.0))
    assert not result.success and not result.terminated  # parked at S until the time limit


def test_gr_pid_docks_in_every_trial_of_the_paper_protocol(tmp_path):
    """Paper V-A with GR: 4 scenarios x 3 start poses x 3 repetitions, all within +-35 mm / +-4 deg."""
    from experiments.runner.conditions import build_trials
    from experiments.runner.run import run_trials

    trials = run_trials(build_trials(localizers=["gr"]), tmp_path, jobs=2, progress=False)
    assert len(trials) == 36
    failed = trials[~trials["success"]]
    assert failed.empty, failed[["trial_id", "final_phase", "x_err_mm", "y_err_mm", "yaw_err_deg"]]
    assert (trials[["x_err_mm", "y_err_mm"]].abs() <= 35).all().all()
    assert (trials["yaw_err_deg"].abs() <= 4).all()


def test_pid_fast_is_the_shipped_residual_policys_base_pid_and_takes_overrides():
    """"pid_fast" runs the PID the shipped residual policy was trained on (its JSON's residual_base, read
    here directly), keywords overriding it, and a label's filter."""
    import json

    from controllers.pid import PIDParams
    from controllers.policy_io import SHIPPED

    recorded = json.loads(SHIPPED["ppo"].with_suffix(".json").read_text())["residual_base"]
    assert controllers.make("pid_fast").params == PIDParams(**recorded)
    assert controllers.make("pid_fast", kp=2.0).params == PIDParams(**{**recorded, "kp": 2.0})
    assert controllers.make_from_label("pid_fast+ekf_far_end").filter_name == "ekf_far_end"
    with pytest.raises(ValueError, match="v_maxx"):
        controllers.make("pid_fast", v_maxx=0.5)


def test_pid_fast_docks_a_paper_profile_trial_sooner_than_pid_on_the_same_seed():
    """The same paper-profile trial (de-skewed, with the prior, the far-end filter): the faster PID
    docks too, and stops at least a second sooner than PID at its defaults (0.4 against 0.3 m/s and a
    slow-down over 0.25 m instead of 0.4 m)."""
    from dataclasses import replace

    from experiments.runner.conditions import build_trials, make_env

    times = {}
    for name in ("pid", "pid_fast"):
        spec = replace(build_trials(localizers=("gr",), controllers_=(f"{name}+ekf_far_end",), profile="paper",
                                    deskew=True, scenarios=("SC",), reps=1)[0], prior=True)
        result = controllers.run_trial(make_env(spec), controllers.make_from_label(spec.controller), seed=spec.seed,
                                       start_offset=(spec.start_y, spec.start_yaw))
        assert result.success, name
        times[name] = result.times[result.steps]
    assert times["pid_fast"] < times["pid"] - 1.0
