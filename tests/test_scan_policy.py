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
    with pytest.raises(ValueError, match=r"must have shape \(2, 800\)"):
        policy.predict({"ranges": np.zeros((2, 400)), "odometry": np.zeros(2), "command": np.zeros(2)})
    with pytest.raises(ValueError, match="LidarSpec.n_beams"):
        policy.wrap_env(gym.make(dock_env.ENV_ID, lidar=LidarSpec(n_beams=640)))
    with pytest.raises(ValueError, match="LidarSpec.range_max"):
        policy.wrap_env(gym.make(dock_env.ENV_ID, lidar=LidarSpec(range_max=8.0)))


def test_comparison_table_separates_the_two_ppo_studies_with_wilson_intervals():
    import pandas as pd

    from experiments.scan_comparison import comparison_markdown, comparison_table

    def row(study, controller, ok, y, ms):
        return {"study": study, "condition": "paper", "scenario": "SC", "localizer": "gr", "controller": controller,
                "success": ok, "collided": False, "x_err_mm": 1.0, "y_err_mm": y, "yaw_err_deg": 0.1,
                "time_to_stop_s": 5.0, "loc_ms_median": ms}

    rows = ([row("estimate", "ppo", True, 2.0, 3.0)] * 36 + [row("scan", "ppo", True, 10.0, 3.0)] * 9
            + [row("scan", "ppo", False, 50.0, 3.0)] * 3 + [row("estimate", "pid", True, 0.0, 2.0)] * 4)
    table = comparison_table(pd.DataFrame(rows))["paper"]
    assert set(table) == {"gr/ppo", "scan/ppo", "gr/pid"}
    z2 = 1.959963984540054 ** 2  # Wilson at k = n: lower bound n / (n + z^2), upper 1
    np.testing.assert_allclose(table["gr/ppo"]["wilson_95"], [36 / (36 + z2), 1.0])
    # 9 of 12: centre (k + z^2/2) / (n + z^2), half width z sqrt(k(n-k)/n + z^2/4) / (n + z^2)
    centre, half = (9 + z2 / 2) / (12 + z2), math.sqrt(z2) * math.sqrt(9 * 3 / 12 + z2 / 4) / (12 + z2)
    np.testing.assert_allclose(table["scan/ppo"]["wilson_95"], [centre - half, centre + half])
    assert table["scan/ppo"]["successes"] == 9 and table["scan/ppo"]["y_err_mm"]["mean"] == 10.0
    assert table["scan/ppo"]["localizer_ms_median"] == 0.0 and table["gr/pid"]["localizer_ms_median"] == 2.0
    text = comparison_markdown({"paper": table}, {"pid": 0.1, "ppo": 0.2, "scan": 1.5}, {})
    assert "| paper | scan/ppo | 9/12 (47-91 %) |" in text and "| 0.00 + 1.50 |" in text


def test_comparison_trials_pair_the_scan_policy_with_the_baselines_on_the_same_trials():
    from experiments.protocol import TrialSpec
    from experiments.scan_comparison import comparison_trials

    studies = comparison_trials("policy/model.zip", quick=True)
    assert set(studies) == {"estimate", "scan"}
    assert all(isinstance(t, TrialSpec) for specs in studies.values() for t in specs)
    scan, estimate = studies["scan"], studies["estimate"]
    assert {t.controller_path for t in scan} == {"policy/model.zip"} and {t.controller for t in scan} == {"ppo"}
    assert {t.controller for t in estimate} == {"pid", "ppo"} and {t.localizer for t in scan + estimate} == {"gr"}
    # the same trials (conditions, scenes, starts, seeds) for every controller
    key = lambda t: (t.condition, t.scenario, t.start_index, t.rep, t.seed)  # noqa: E731
    assert sorted(map(key, scan)) == sorted({key(t) for t in estimate})
    assert {"paper", "hard"} <= {t.condition for t in scan}
