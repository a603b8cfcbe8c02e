"""The pipeline scan -> localizer -> belief -> controller: its shape, its tables, and specs that flow from the env."""

import ast
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import controllers
import dock_env
import localizers
from controllers.base import EnvBinding
from dock_env import PAPER_START_OFFSETS, CartEstimate, LocalizationStage, Pose2D, RobotSpec, TaskSpec, compose, inverse
from experiments.cli import main as cartdock

ROOT = Path(__file__).resolve().parents[2]


def _imported_modules(path: Path) -> set[str]:
    """Every module an `import` or `from ... import` anywhere in the file names (function bodies included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_dock_env_imports_none_of_the_packages_built_on_it():
    files = sorted((ROOT / "dock_env").rglob("*.py"))
    assert len(files) >= 10
    for path in files:
        upward = {m for m in _imported_modules(path) if m.split(".")[0] in ("localizers", "controllers", "experiments")}
        assert not upward, f"{path.relative_to(ROOT)} imports {sorted(upward)}"


def test_the_env_senses_and_the_stage_localizes():
    env = gym.make("CartDock-v0", scenario="DC", localizer="gr")
    stage, base = env.get_wrapper_attr("localizer"), env.unwrapped
    assert isinstance(stage, localizers.GRLocalizer)
    obs, info = env.reset(seed=3)
    # the sensing env alone leaves the estimate fields empty; the stage's estimate is GR's on the env's scan
    raw = base._observation()
    assert raw[0] == 0 and np.all(raw[1:5] == 0)
    expected = localizers.make("gr").estimate(base.scan.points)
    assert info["estimate"] == expected and info["estimate"].stamp == 0.0
    assert obs[0] == 1 and obs[1:3] == pytest.approx([expected.pose.x, expected.pose.y], abs=1e-6)
    obs, _, _, _, info = env.step([0.5, 0.0])
    assert info["time"] == pytest.approx(base.dt) and info["estimate"].stamp == info["time"]
    # a wrapper built by hand over the bare class means the same as gym.make's
    by_hand = LocalizationStage(dock_env.env.CartDockEnv(scenario="DC"), "gr")
    by_hand.reset(seed=3)
    np.testing.assert_array_equal(by_hand.step([0.5, 0.0])[0], obs)


class MirrorLocalizer:
    """A third-party localizer: GR on the scan mirrored about the robot's x axis, mirrored back."""

    def __init__(self, cart):
        self.gr = localizers.make("gr", cart=cart)

    def reset(self):
        self.gr.reset()

    def estimate(self, points):
        est = self.gr.estimate(np.asarray(points) * [1.0, -1.0])
        if est is None:
            return None
        return CartEstimate(Pose2D(est.pose.x, -est.pose.y, -est.pose.yaw))


@pytest.fixture
def mirror_registered():
    localizers.register("mirror_gr", MirrorLocalizer)
    yield "mirror_gr"
    dock_env.localization.LOCALIZERS.unregister("mirror_gr")


def test_a_registered_localizer_is_usable_by_name_in_gym_make_and_cartdock_paper(mirror_registered, tmp_path):
    name = mirror_registered
    assert name in dock_env.localizer_names() and name in localizers.names()
    with pytest.raises(ValueError, match="already registered"):
        localizers.register(name, lambda cart: None)
    env = gym.make("CartDock-v0", scenario="SC", localizer=name)
    _, info = env.reset(seed=0, options={"start_offset": PAPER_START_OFFSETS[0]})
    truth = info["truth_cart"]
    assert info["estimate"].pose.y == pytest.approx(truth.y, abs=0.01)  # the mirror is undone: the right side
    assert cartdock(["paper", "--quick", "--jobs", "1", "--no-progress", "--localizer", name,
                     "--out", str(tmp_path)]) == 0
    trials = pd.read_csv(tmp_path / "trials.csv")
    mine = trials[trials["localizer"] == name]
    assert len(mine) == 8 and mine["success"].all()


def test_a_registered_controller_is_usable_by_label_and_names_are_one_table():
    controllers.register("pid_slow", lambda filter=None: controllers.make("pid", filter=filter, v_max=0.15))
    try:
        slow = controllers.make_from_label("pid_slow+ekf")
        assert slow.filter_name == "ekf" and slow.params.v_max == 0.15
        with pytest.raises(ValueError, match="unknown filter 'pf'"):
            controllers.parse_label("pid_slow+pf")
    finally:
        controllers.registry.CONTROLLERS.unregister("pid_slow")
    with pytest.raises(ValueError, match="no sac policy ships"):
        controllers.make("sac")


@pytest.mark.parametrize("specs", [{"task": TaskSpec(stop_distance=0.5)},
                                   {"robot": RobotSpec(v_max=0.3, omega_max=0.8)}], ids=["stop0.5", "vmax0.3"])
@pytest.mark.parametrize("filter_name", [None, "ekf"])
@pytest.mark.parametrize("scenario", ["SC", "DC"])
def test_pid_docks_at_the_stop_point_of_the_env_it_runs_in(specs, filter_name, scenario):
    env = gym.make("CartDock-v0", scenario=scenario, localizer="gr", **specs)
    task = env.unwrapped.task
    for k, offset in enumerate(PAPER_START_OFFSETS):
        result = controllers.run_trial(env, controllers.make("pid", filter=filter_name), seed=k, start_offset=offset)
        assert result.success and not result.collided
        # independently of the env's own verdict: the robot (world frame = C) ends stop_distance before the pin
        x_c, y_c, yaw_c = result.pin_errors
        assert abs(x_c + task.stop_distance) <= task.tol_x and abs(y_c) <= task.tol_y
        assert abs(yaw_c) <= task.tol_yaw
        assert np.all(np.abs(result.actions) <= 1.0)


def test_actions_are_scaled_by_the_bound_robots_limits():
    slow = gym.make("CartDock-v0", robot=RobotSpec(v_max=0.3, omega_max=0.8))
    fast = gym.make("CartDock-v0")
    obs = np.array([1, 1.9, 0.0, 1, 0, 0, 0], np.float32)  # far away: PID cruises at its own 0.30 m/s
    a_slow, _ = controllers.make("pid").bind(slow).predict(obs)
    a_fast, _ = controllers.make("pid").bind(fast).predict(obs)
    assert a_slow[0] * 0.3 == pytest.approx(0.30) and a_fast[0] * 0.4 == pytest.approx(0.30)


def test_the_learned_policy_adapts_to_the_stop_point_and_refuses_other_drive_limits():
    env = gym.make("CartDock-v0", scenario="SC", localizer="oracle", task=TaskSpec(stop_distance=0.5))
    policy = controllers.make("ppo")
    for k, offset in enumerate(PAPER_START_OFFSETS):
        result = controllers.run_trial(env, policy, seed=k, start_offset=offset)
        assert result.success and abs(result.pin_errors[0] + 0.5) <= 0.035
    with pytest.raises(ValueError, match=r"RobotSpec\.v_max = 0\.4, the env has 0\.3"):
        policy.bind(gym.make("CartDock-v0", robot=RobotSpec(v_max=0.3)))
    with pytest.raises(ValueError, match=r"TaskSpec\.control_dt"):
        policy.bind(gym.make("CartDock-v0", task=TaskSpec(control_dt=0.2)))


@pytest.mark.parametrize("filter_name", ["ekf", "ukf"])
def test_the_learned_policy_acts_on_a_filtered_belief(filter_name):
    env = gym.make("CartDock-v0", scenario="SC", localizer="gr")
    raw, filtered = controllers.make("ppo"), controllers.make("ppo", filter=filter_name)
    assert filtered.filter_name == filter_name
    a = controllers.run_trial(env, raw, seed=0, start_offset=PAPER_START_OFFSETS[0])
    b = controllers.run_trial(env, filtered, seed=0, start_offset=PAPER_START_OFFSETS[0])
    assert a.success and b.success
    # the filter's belief is not the raw estimate it was fed: it lags and smooths
    assert not np.allclose(a.beliefs[:20], b.beliefs[:20], equal_nan=True)


def test_raw_forces_the_raw_belief_on_a_policy_trained_on_ekf_beliefs(tmp_path):
    """A copy of the shipped (raw-belief) policy whose JSON says it was trained on EKF beliefs acts
    on the EKF by default; with ``filter="raw"`` (label ``ppo+raw``) it drives exactly like the
    shipped policy, the same weights on the same raw belief."""
    import json
    import shutil

    from controllers.policy_io import SHIPPED, config_path

    shipped = SHIPPED["ppo"]
    copy = tmp_path / "ekf_trained.zip"
    shutil.copy(shipped, copy)
    record = json.loads(config_path(shipped).read_text())
    assert record.get("belief") is None  # the shipped policy was trained on raw beliefs
    config_path(copy).write_text(json.dumps({**record, "belief": "ekf"}))
    assert controllers.make("ppo", path=copy).filter_name == "ekf"
    forced = controllers.make_from_label("ppo+raw", path=copy)
    assert forced.filter_name is None and controllers.parse_label("pid+raw") == ("pid", {"filter": "raw"})
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr")
    a = controllers.run_trial(env, controllers.make("ppo"), seed=0, start_offset=PAPER_START_OFFSETS[0])
    b = controllers.run_trial(env, forced, seed=0, start_offset=PAPER_START_OFFSETS[0])
    c = controllers.run_trial(env, controllers.make("ppo", path=copy), seed=0, start_offset=PAPER_START_OFFSETS[0])
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.allclose(a.beliefs[:20], c.beliefs[:20], equal_nan=True)  # the EKF it was told it had
    with pytest.raises(ValueError, match="raw"):
        controllers.parse_label("pid+kalman")  # the error lists raw among the valid filters


def test_belief_stage_raw_holds_by_odometry_and_is_lost_after_its_timeout():
    stage = controllers.BeliefStage(lost_after=0.3)
    stage.update((2.0, 0.0, 0.0), 0.0, 0.0, 0.1)
    assert stage.fresh and stage.age == 0 and not stage.lost
    for k in range(1, 5):
        stage.update(None, 1.0, 0.0, 0.1)  # 0.1 m forward per step: the cart comes 0.1 m closer
        assert stage.pose[0] == pytest.approx(2.0 - 0.1 * k) and not stage.fresh
        assert stage.lost == (k > 3)
    with pytest.raises(ValueError, match="lost_after"):
        controllers.BeliefStage(lost_after=0)
    with pytest.raises(ValueError, match="valid: ekf, ukf"):
        controllers.BeliefStage(filter="pf")


def test_an_unbound_controller_says_so_and_bindings_read_the_env():
    env = gym.make("CartDock-v0", task=TaskSpec(stop_distance=0.55, control_dt=0.05),
                   robot=RobotSpec(v_max=0.35, omega_max=0.9))
    assert EnvBinding.of(env) == EnvBinding(0.55, 0.05, 0.35, 0.9)
    with pytest.raises(ValueError, match="not bound"):
        controllers.make("pid").predict(np.zeros(7))
    assert math.isclose(controllers.make("pid").bind(env).binding.dt, 0.05)


def test_cartdock_demo_docks_and_writes_its_frames(tmp_path):
    assert cartdock(["demo", "--out", str(tmp_path), "--scenario", "SC"]) == 0
    for name in ("demo.png", "demo.gif", "demo.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_realism_profiles_change_only_what_they_name():
    from dock_env.realism import PROFILES, realism_kwargs

    ideal = realism_kwargs("ideal")
    assert ideal == {"lidar": dock_env.LidarSpec(), "task": TaskSpec(), "latency": 0.0}
    paper = realism_kwargs("paper")
    assert paper["lidar"].scan_period == 0.1 and paper["task"].control_dt == 0.2 and paper["latency"] == 0.155
    for name in PROFILES[1:-1]:
        k = realism_kwargs(name)
        changed = {key for key in ("lidar", "task", "latency") if k[key] != ideal[key]}
        assert len(changed) == 1, (name, changed)
    with pytest.raises(ValueError, match="valid: ideal, skew"):
        realism_kwargs("foggy")


def test_with_a_pure_delay_the_belief_is_the_truth_now_not_then():
    """Noise-free oracle estimates delivered k control periods late: a belief stage that reads est_age
    (CartDock-v1) carries them to the present; without it (v0) the belief lags the truth."""
    robot = RobotSpec(odom_scale_sigma=0.0, odom_v_sigma=0.0, odom_omega_sigma=0.0)
    exact = dock_env.OracleLocalizer(sigma_xy=0.0, sigma_yaw=0.0)
    for k in (2, 3):
        for filter_name in (None, "ekf", "ukf", "ukf_scale"):
            errors = {}
            for env_id in ("CartDock-v1", "CartDock-v0"):
                env = gym.make(env_id, scenario="SC", localizer=exact, robot=robot, latency=k * 0.1)
                result = controllers.run_trial(env, controllers.make("pid", filter=filter_name), seed=0,
                                               start_offset=PAPER_START_OFFSETS[0])
                assert result.success or env_id == "CartDock-v0"
                err = result.belief_errors[20:-1]  # after 2 s; the last row is the belief before the last step
                errors[env_id] = np.nanmax(np.abs(err[:, :2]))
            assert errors["CartDock-v1"] < 0.001 and errors["CartDock-v0"] > 0.02, (k, filter_name, errors)


class PriorRecorder:
    """GR that records the prior it was handed."""

    def __init__(self, cart):
        self.gr, self.priors = localizers.make("gr", cart=cart), []

    def reset(self):
        self.priors.clear()

    def estimate(self, points, prior=None):
        self.priors.append(prior)
        return self.gr.estimate(points)


def test_the_navigation_prior_is_the_truth_plus_its_stated_error():
    env = gym.make("CartDock-v1", scenario="SC", task=TaskSpec(start_distance=2.72))  # twice the paper's
    z = []
    for seed in range(300):
        _, info = env.reset(seed=seed)
        prior, truth = info["navigation_prior"], info["truth_cart"]
        sigma = np.sqrt(np.diag(prior.covariance))
        np.testing.assert_allclose(sigma, [0.10, 0.10, math.radians(20.0)], rtol=1e-9)
        z.append(np.array([prior.pose.x - truth.x, prior.pose.y - truth.y, prior.pose.yaw - truth.yaw]) / sigma)
    z = np.array(z)
    # 900 standard normals: the mean square lies within chi2(900)/900 bounds, the mean near 0
    assert 0.86 < np.mean(z**2) < 1.14 and np.all(np.abs(z.mean(axis=0)) < 0.2)


def test_the_stage_hands_a_tracked_prior_to_localizers_that_take_one():
    recorder = PriorRecorder(dock_env.CartSpec())
    env = gym.make("CartDock-v1", scenario="SC", localizer=recorder, prior=True)
    _, info = env.reset(seed=2, options={"start_offset": PAPER_START_OFFSETS[0]})
    assert recorder.priors[0] is info["navigation_prior"] and info["prior"] is info["navigation_prior"]
    first = info["estimate"]
    _, _, _, _, info = env.step([0.5, 0.0])
    handed = recorder.priors[1]
    # the first estimate carried by the step's odometry, with the tracking covariance grown by one step
    expected = compose(inverse(dock_env.robot.odometry_displacement(*info["odometry"], 0.1)), first.pose)
    assert handed.pose == expected
    np.testing.assert_allclose(np.sqrt(np.diag(handed.covariance)),
                               np.sqrt(LocalizationStage.TRACK_SIGMA**2 + 0.1 * LocalizationStage.PRIOR_WALK**2))
    plain = gym.make("CartDock-v1", scenario="SC", localizer=MirrorLocalizer(dock_env.CartSpec()), prior=True)
    _, info = plain.reset(seed=2)  # a localizer without a prior keyword runs as before
    assert info["estimate"] is not None and "prior" not in info


@pytest.mark.parametrize("filter_name", [None, "ekf"])
def test_with_the_navigation_prior_pid_docks_past_the_neighbour_cart_from_2_m(filter_name):
    """The decoy at range: a DC bay from 2.0 m with up to +-100 mm / +-15 deg. Without a prior GR's first
    estimates can be of the identical neighbour cart: of these 12 starts, 2 and 10 fail raw, 0, 1, 4, 8
    and 10 with the EKF; with the stage's tracked prior every start docks (these four are checked)."""
    rng = np.random.default_rng(7)
    offsets = [(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-1, 1) * math.radians(15))) for _ in range(12)]
    env = gym.make(dock_env.ENV_ID, scenario="DC", localizer="gr", prior=True, task=TaskSpec(start_distance=2.0))
    for k in (0, 2, 8, 10):
        controller = controllers.make("pid", filter=filter_name)
        result = controllers.run_trial(env, controller, seed=k, start_offset=offsets[k])
        assert result.success and not result.collided, (k, result.final_phase, result.stop_errors)
