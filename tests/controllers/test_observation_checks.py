"""Bad input to every controller's predict raises ValueError naming what is wrong; every observation
of the bound env's space gets a finite command in [-1, 1]^2."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3 import PPO

import controllers
import dock_env
from controllers import policy_io
from controllers.filter_registry import FILTERS
from controllers.scan_cnn import extractor_record, policy_kwargs
from dock_env.scan_observation import ScanObservation
from dock_env.specs import LidarSpec

V0 = gym.make("CartDock-v0")  # the 'estimate' vector: 7 fields, odometry bounds 2 v_max = 0.8, 2 omega_max = 2
V1 = gym.make("CartDock-v1")  # ... plus est_age (index 7) in [0, 10] s
VALID = np.array([1, 1.9, 0.02, 1, 0, 0, 0], np.float32)
LABELS = [n for n in controllers.names() if n != "sac"]  # sac: no shipped policy
LABELS += [f"{n}+{f}" for n in LABELS for f in FILTERS]


@pytest.fixture(scope="module", params=LABELS)
def controller(request):
    return controllers.make_from_label(request.param).bind(V0)


@pytest.mark.parametrize("bad, message", [
    (None, "observation must be an array of numbers, got NoneType"),
    ("1.9", "observation must be an array of numbers, got str"),
    ([1, 1.9, [0.0, 1]], "observation must be an array of numbers, got a ragged list"),
    (np.zeros(7, complex), "observation must be an array of numbers, got ndarray of dtype complex128"),
    (np.zeros(3), r"observation has shape \(3,\), expected \(7,\) or a batch \(n, 7\)"),
    (np.zeros(8), r"observation has shape \(8,\), expected \(7,\)"),  # a v1 vector in a v0 env
    (np.zeros((0, 7)), r"has shape \(0, 7\).*n >= 1"),
    (np.zeros((2, 3, 7)), r"has shape \(2, 3, 7\)"),
    ({"achieved_goal": VALID}, "without the key 'observation'"),
    ([1, 1.9, np.nan, 1, 0, 0, 0], r"non-finite value at index 2 \(cart_y = nan\)"),
    ([1, 1.9, 0, 1, 0, -np.inf, 0], r"non-finite value at index 5 \(odom_v = -inf\)"),
    ([1, 1.9, 1e308, 1, 0, 0, 0], r"index 2 \(cart_y = 1e\+308, which overflows float32"),
    ([1, 1.9, 0, 1, 0, 0, 3.0], r"outside the observation space at index 6 \(odom_omega = 3.0, bounds \[-2, 2\]\)"),
    ([2, 1.9, 0, 1, 0, 0, 0], r"index 0 \(est_valid = 2.0, bounds \[0, 1\]\)"),
    ([1, 25.0, 0, 1, 0, 0, 0], r"index 1 \(cart_x = 25.0, bounds \[-20, 20\]\)"),
    ([VALID, [1, 1.9, 0, 1, 0, 0, np.nan]], r"at row 1, index 6 \(odom_omega = nan\)"),
], ids=["none", "str", "ragged", "complex", "short", "v1-in-v0", "empty-batch", "3d", "dict", "nan", "-inf",
        "1e308", "odom-omega", "est-valid", "cart-x", "batch-row"])
def test_bad_observations_raise_naming_what_is_wrong(controller, bad, message):
    with pytest.raises(ValueError, match=message):
        controller.predict(bad, state=None, episode_start=None, deterministic=True)


def test_a_bad_observation_leaves_the_episode_as_it_was(controller):
    controller.reset()
    first, _ = controller.predict(VALID, episode_start=[True])
    with pytest.raises(ValueError):
        controller.predict(np.full(7, np.nan))
    again, _ = controller.predict(VALID)
    assert np.all(np.isfinite(again)) and controller.belief is not None
    assert np.all(np.isfinite(first))


def test_v1_observations_are_checked_against_v1_bounds():
    pid = controllers.make("pid").bind(V1)
    action, _ = pid.predict(np.array([1, 1.9, 0, 1, 0, 0, 0, 10.0], np.float32))  # est_age at its bound
    assert action.shape == (2,) and np.all(np.isfinite(action))
    with pytest.raises(ValueError, match=r"index 7 \(est_age = -0.5, bounds \[0, 10\]\)"):
        pid.predict(np.array([1, 1.9, 0, 1, 0, 0, 0, -0.5]))
    with pytest.raises(ValueError, match=r"expected \(8,\)"):
        pid.predict(VALID)


def _edges() -> list[np.ndarray]:
    """Observations on the space's edges: every bound, no direction (cos, sin) = (0, 0), no estimate."""
    low, high = V0.unwrapped.estimate_space.low, V0.unwrapped.estimate_space.high
    edges = [low.copy(), high.copy(), np.zeros(7, np.float32), np.r_[1, 0, 0, 0, 0, 0, 0].astype(np.float32),
             np.r_[1, 0.7, 0, 1, 0, 0, 0].astype(np.float32),  # at the stop point
             np.r_[1, -20, 20, -1, 1, 0.8, -2].astype(np.float32), np.r_[1, 20, -20, 1e-30, -1e-30, -0.8, 2]
             .astype(np.float32)]
    return edges


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1, width=32), min_size=7, max_size=7), st.sampled_from(LABELS))
def test_every_observation_of_the_space_gets_a_finite_command_in_bounds(unit, label):
    """Each controller, fed the edge observations and then points of the Box (low + u (high - low)),
    returns float32 commands in [-1, 1]^2 and never NaN."""
    space = V0.unwrapped.estimate_space
    controller = _bound(label)
    controller.reset()
    for k, obs in enumerate([*_edges(), space.low + np.asarray(unit, np.float32) * (space.high - space.low)]):
        obs = np.clip(obs, space.low, space.high)
        action, _ = controller.predict(obs, episode_start=[k == 0])
        assert action.shape == (2,) and action.dtype == np.float32
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1), (label, obs, action)


_CONTROLLERS: dict[str, object] = {}


def _bound(label: str):
    if label not in _CONTROLLERS:
        _CONTROLLERS[label] = controllers.make_from_label(label).bind(V0)
    return _CONTROLLERS[label]


# ----------------------------------------------------------------------- the scan-CNN policy
@pytest.fixture(scope="module")
def scan_policy(tmp_path_factory):
    """An untrained scan-CNN PPO saved as a policy (zip and JSON), loaded by controllers.make."""
    torch.manual_seed(0)
    lidar = LidarSpec()
    env = ScanObservation(gym.make(dock_env.ENV_ID))
    record = extractor_record(lidar, (16, 16), -1.0)
    model = PPO("MultiInputPolicy", env, n_steps=16, batch_size=16, policy_kwargs=policy_kwargs(record), device="cpu")
    task, robot = env.unwrapped.task, env.unwrapped.robot
    stem = tmp_path_factory.mktemp("scan_policy") / "model"
    policy_io.write_policy(stem, model, {"algo": "ppo", "features_extractor": record, "deadzone": 0.3,
                                         "task": dataclasses.asdict(task), "robot": dataclasses.asdict(robot)})
    controller = controllers.make("ppo", path=f"{stem}.zip")
    return controller.bind(env), env


def test_the_scan_policy_checks_every_key(scan_policy):
    controller, env = scan_policy
    obs, _ = env.reset(seed=0)
    action, _ = controller.predict(obs)
    assert action.shape == (2,) and np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1)
    ranges = obs["ranges"].copy()
    ranges[1, 17] = np.inf
    with pytest.raises(ValueError, match=r"observation\['ranges'\] holds a non-finite value at index \(1, 17\)"):
        controller.predict({**obs, "ranges": ranges})
    with pytest.raises(ValueError, match=r"observation\['odometry'\] is outside the observation space at index 1"):
        controller.predict({**obs, "odometry": np.array([0.0, 50.0])})
    with pytest.raises(ValueError, match=r"observation\['command'\] has shape \(3,\)"):
        controller.predict({**obs, "command": np.zeros(3)})
    with pytest.raises(ValueError, match="not the same number of observations"):
        controller.predict({**obs, "odometry": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="ScanObservation Dict"):
        controller.predict(None)
    batch = {key: np.stack([value, value]) for key, value in obs.items()}
    actions, _ = controller.predict(batch)
    assert actions.shape == (2, 2) and np.all(np.abs(actions) <= 1)
