import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import controllers
import dock_env
from controllers.learned import apply_deadzone
from controllers.scan_cnn import ScanCNN, cnn_parameter_count, extractor_kwargs
from controllers.scan_policy import ScanPolicyController
from dock_env import LidarSpec
from dock_env.scan_observation import ScanObservation
from experiments.training import TrainConfig, train

TINY = {"observation": "scan", "features": "cnn1d", "timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64,
        "n_epochs": 1, "eval_freq": 0, "checkpoint_freq": 0, "net_arch": (16, 16), "scenarios": ("SC", "DC")}


@pytest.fixture(scope="module")
def tiny_scan_ppo(tmp_path_factory):
    """A few hundred training steps of the scan CNN; returns the output folder."""
    out = tmp_path_factory.mktemp("scan_ppo")
    torch.set_num_threads(1)
    train(TrainConfig(**TINY), out, verbose=False)
    return out


def _space(n_beams=800):
    """The ScanObservation space of the default env with ``n_beams`` per unit."""
    return ScanObservation(gym.make(dock_env.ENV_ID, lidar=LidarSpec(n_beams=n_beams))).observation_space


def test_extractor_shape_and_parameter_count_match_the_documented_architecture():
    space = _space()
    net = ScanCNN(space, **extractor_kwargs(LidarSpec()))
    # the docstring's table, layer by layer: conv1 136, conv2 528, conv3 1,040, conv4 520, fc 12,864
    assert sum(p.numel() for p in net.parameters()) == 136 + 528 + 1040 + 520 + 12864 == 15088
    obs = {k: torch.as_tensor(np.stack([v.sample(), v.sample(), v.sample()])) for k, v in space.spaces.items()}
    assert net.conv(net.scaled(obs["ranges"])).shape == (3, 8, 25)
    assert net(obs).shape == (3, 64 + 2 + 2) and net.features_dim == 68
    # the closed form against torch's own count for two layers (total stride 8: 320 beams -> 40)
    other = ScanCNN(_space(n_beams=320), **extractor_kwargs(LidarSpec(n_beams=320), channels=(4, 6), hidden=10))
    assert sum(p.numel() for p in other.parameters()) == cnn_parameter_count(2, 320, (4, 6), 10) \
        == (2 * 8 + 1) * 4 + (4 * 4 + 1) * 6 + (6 * 40 + 1) * 10


def test_the_log_range_map_sends_range_limits_to_0_and_1_and_is_monotone():
    net = ScanCNN(_space(), **extractor_kwargs(LidarSpec()))
    r = torch.tensor([0.0, 0.15, math.sqrt(0.15 * 12.0), 12.0, 50.0])
    np.testing.assert_allclose(net.scaled(r).numpy(), [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("shift_outputs", [1, 3, 24])
def test_circular_padding_makes_the_trunk_translation_equivariant(shift_outputs):
    """Rolling every unit's ranges by 32 m beams (the total stride) rolls the conv features by m."""
    torch.manual_seed(0)
    net = ScanCNN(_space(), **extractor_kwargs(LidarSpec()))
    ranges = torch.rand(2, 2, 800) * 12.0
    features = net.conv(net.scaled(ranges))
    rolled = net.conv(net.scaled(torch.roll(ranges, 32 * shift_outputs, dims=-1)))
    torch.testing.assert_close(rolled, torch.roll(features, shift_outputs, dims=-1), rtol=1e-5, atol=1e-6)


def test_zero_padding_is_not_equivariant_at_the_ends():
    """A lidar without a full circle pads with zeros: beam 0 has no neighbour at beam n - 1."""
    torch.manual_seed(0)
    net = ScanCNN(_space(), **{**extractor_kwargs(LidarSpec()), "circular": False})
    ranges = torch.rand(1, 2, 800) * 12.0
    rolled = net.conv(net.scaled(torch.roll(ranges, 32, dims=-1)))
    expected = torch.roll(net.conv(net.scaled(ranges)), 1, dims=-1)
    assert not torch.allclose(rolled[..., :2], expected[..., :2], atol=1e-4)
    torch.testing.assert_close(rolled[..., 3:-3], expected[..., 3:-3], rtol=1e-5, atol=1e-6)


def test_scan_observation_ranges_are_the_envs_scan_vector_and_change_no_trajectory():
    seed, offset, actions = 5, (0.03, math.radians(5)), [(0.6, 0.1), (0.3, -0.4), (0.0, 0.0)]
    scan_env = gym.make(dock_env.ENV_ID, scenario="DC", observation="scan")
    wrapped = ScanObservation(gym.make(dock_env.ENV_ID, scenario="DC"))
    plain = gym.make(dock_env.ENV_ID, scenario="DC")
    a, _ = scan_env.reset(seed=seed, options={"start_offset": offset})
    b, _ = wrapped.reset(seed=seed, options={"start_offset": offset})
    c, _ = plain.reset(seed=seed, options={"start_offset": offset})
    np.testing.assert_array_equal(b["ranges"].reshape(-1), a)
    np.testing.assert_array_equal(b["command"], [0, 0])
    for action in actions:
        a, *_ = scan_env.step(action)
        b, _, _, _, info_b = wrapped.step(action)
        c, _, _, _, info_c = plain.step(action)
        np.testing.assert_array_equal(b["ranges"].reshape(-1), a)
        np.testing.assert_array_equal(b["command"], np.float32(action))
        np.testing.assert_allclose(b["odometry"], c[5:7])
        assert info_b["truth"] == info_c["truth"]


def test_tiny_training_run_records_the_extractor_and_loads_as_a_scan_policy(tiny_scan_ppo):
    out = tiny_scan_ppo
    for name in ("model.zip", "model.json", "train.json", "logs/progress.csv"):
        assert (out / name).is_file(), name
    policy = controllers.make("ppo", path=out / "model.zip")
    assert isinstance(policy, ScanPolicyController)
    assert policy.config["features_extractor"]["parameters"] == 15088
    assert policy.config["features_extractor"]["kwargs"]["circular"] is True
    assert policy.config["train_config"]["features"] == "cnn1d"
    env = gym.make(dock_env.ENV_ID, scenario="SC")  # an estimate-observation study env: run_trial wraps it
    result = controllers.run_trial(env, policy, seed=0, max_steps=5)
    assert result.steps == 5 and np.all(np.isfinite(result.actions)) and np.all(np.abs(result.actions) <= 1)
    assert np.isnan(result.beliefs).all()  # no belief: the policy reads ranges


def test_saved_and_loaded_policy_gives_the_trained_models_actions(tmp_path):
    """The model in memory (its own VecNormalize statistics) and the policy read back from the files."""
    from experiments.training.build import build_model, build_vec_env, normalize
    from experiments.training.run import save_policy

    config = TrainConfig(**TINY)
    venv = normalize(config, build_vec_env(config, 2), training=True)
    model = build_model(config, venv)
    model.learn(total_timesteps=128)  # moves the weights and the odometry statistics off their start
    save_policy(tmp_path / "policy", model, venv, config)
    policy = controllers.make("ppo", path=tmp_path / "policy.zip")
    env = ScanObservation(gym.make(dock_env.ENV_ID, scenario="DC"))
    policy.bind(env)
    obs, _ = env.reset(seed=3)
    venv.training = False
    for step in range(6):
        expected, _ = model.predict(venv.normalize_obs({k: v[None] for k, v in obs.items()}), deterministic=True)
        action, _ = policy.predict(obs)
        np.testing.assert_array_equal(action, apply_deadzone(expected[0], config.deadzone).astype(np.float32))
        obs, *_ = env.step(action if step % 2 else np.array([0.8, -0.3], np.float32))
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    actions, _ = policy.predict(batch)
    assert actions.shape == (2, 2)
    np.testing.assert_array_equal(actions[0], policy.predict(obs)[0])


def test_bad_scan_policy_input_gives_clear_errors(tiny_scan_ppo):
    with pytest.raises(ValueError, match="observation='scan' and algo='ppo'"):
        TrainConfig(features="cnn1d")
    with pytest.raises(ValueError, match="unknown features 'cnn'; valid: mlp, cnn1d"):
        TrainConfig(observation="scan", features="cnn")
    with pytest.raises(ValueError, match="cnn_channels"):
        TrainConfig(observation="scan", features="cnn1d", cnn_channels=())
    with pytest.raises(ValueError, match="filter= does not apply"):
        controllers.make("ppo", path=tiny_scan_ppo / "model.zip", filter="ekf")
    with pytest.raises(ValueError, match="divisible by its total stride 32"):
        ScanCNN(_space(n_beams=808), **extractor_kwargs(LidarSpec(n_beams=808)))
    policy = controllers.make("ppo", path=tiny_scan_ppo / "model.zip")
    env = gym.make(dock_env.ENV_ID)
    policy.bind(env)
    with pytest.raises(ValueError, match="ScanObservation Dict with keys"):
        policy.predict(np.zeros(8, np.float32))
    with pytest.raises(ValueError, match=r"has shape \(2, 400\), expected \(2, 800\)"):
        policy.predict({"ranges": np.zeros((2, 400)), "odometry": np.zeros(2), "command": np.zeros(2)})
    with pytest.raises(ValueError, match="LidarSpec.n_beams"):
        policy.wrap_env(gym.make(dock_env.ENV_ID, lidar=LidarSpec(n_beams=640)))
    with pytest.raises(ValueError, match="LidarSpec.range_max"):
        policy.wrap_env(gym.make(dock_env.ENV_ID, lidar=LidarSpec(range_max=8.0)))


def test_learned_trials_pair_a_scan_policy_with_the_shipped_one_and_the_baselines(tiny_scan_ppo):
    from experiments.studies.learned.study import learned_trials, parse_policies

    path = str(tiny_scan_ppo / "model.zip")
    by_set = learned_trials(localizers=("gr",), baselines=("pid",), quick=True, sets=("paper", "hard"),
                            policies=parse_policies(["shipped", f"scan={path}"]))
    specs = [t for trials in by_set.values() for t in trials]
    scan = [t for t in specs if t.controller_label == "ppo@scan"]
    assert {t.controller_path for t in scan} == {path}
    assert {t.controller_label for t in specs} == {"pid", "ppo", "ppo@scan", "pid@base"}  # the shipped one's base
    assert {t.localizer for t in specs} == {"gr"}
    key = lambda t: (t.condition, t.scenario, t.start_index, t.rep, t.seed)  # noqa: E731
    assert all(sorted(map(key, scan)) == sorted(key(t) for t in specs if t.controller_label == label)
               for label in ("pid", "ppo", "pid@base"))
    assert {"paper", "hard"} == {t.condition for t in scan}


@pytest.mark.slow
def test_cartdock_learned_runs_a_scan_policy_on_its_scan_observation(tiny_scan_ppo, tmp_path):
    """`cartdock learned --policy scan=PATH`: the study's rows are those of the same trials run by hand
    through `controllers.run_trial` with the scan controller (a second path to the same numbers)."""
    import json

    import pandas as pd

    from experiments.cli import main
    from experiments.runner.conditions import make_env
    from experiments.studies.learned.study import learned_trials, parse_policies

    model, out = tiny_scan_ppo / "model.zip", tmp_path / "study"
    assert main(["learned", "--quick", "--set", "paper", "--localizer", "gr", "--policy", f"scan={model}",
                 "--out", str(out), "--no-progress", "--jobs", "1"]) == 0
    trials = pd.read_csv(out / "trials.csv").set_index("trial_id")
    assert set(trials["controller"]) == {"pid", "pid+ekf", "graceful", "ppo@scan"}
    record = json.loads((out / "learned.json").read_text())
    assert record["policy_records"]["ppo@scan"]["observation"] == "scan"
    assert record["table"]["paper"]["gr"]["ppo@scan"]["n"] == 8  # 4 scenarios x 1 start x 2 reps
    spec = next(t for t in learned_trials(localizers=("gr",), quick=True, sets=("paper",), baselines=(),
                                          policies=parse_policies([f"scan={model}"]))["paper"])
    result = controllers.run_trial(make_env(spec), ScanPolicyController(path=model), seed=spec.seed,
                                   start_offset=(spec.start_y, spec.start_yaw), start_distance=spec.start_distance)
    row = trials.loc[spec.trial_id]
    assert row["steps"] == result.steps and bool(row["success"]) == result.success
    assert row["y_err_mm"] == pytest.approx(result.stop_errors[1] * 1000)


def test_the_shipped_imitation_policy_loads_docks_a_paper_trial_and_says_how_it_was_trained():
    import json

    from controllers.policy_io import POLICY_DIR

    path = POLICY_DIR / "scan_imitation.zip"
    assert path.stat().st_size < 1_000_000  # the limit for a shipped policy
    policy = controllers.make("ppo", path=path)
    assert isinstance(policy, ScanPolicyController)
    env = gym.make(dock_env.ENV_ID, scenario="SW", localizer="gr", prior=True)
    result = controllers.run_trial(env, policy, seed=5, start_offset=(0.05, math.radians(10)))
    env.close()
    assert result.success, result.stop_errors
    assert max(abs(result.stop_errors[0]), abs(result.stop_errors[1])) < 0.035  # the paper's tolerance
    record = json.loads((POLICY_DIR / "scan_imitation.training.json").read_text())
    assert record["expert"] == "gr/pid" and record["dataset"]["transitions"] > 100_000
    assert record["wall_time_s"] <= 3600  # trained in an hour or less on this machine
