"""The RL Baselines3 Zoo hyperparameter file: it states the shipped policy's training, and its
wrapper builds the env ``cartdock train`` trains in."""

import json

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401 (registers CartDock-v2, as the Zoo's --gym-packages dock_env does)
from controllers.learned import PolicyAdapterWrapper
from controllers.policy_io import SHIPPED, config_path
from experiments.training import zoo
from experiments.training.build import make_env_fn
from experiments.training.config import TrainConfig


def _shipped_train_config() -> dict:
    return json.loads(config_path(SHIPPED["ppo"]).read_text())["train_config"]


def test_the_zoo_file_states_the_shipped_policys_training():
    from experiments.training.config import train_config_record

    stated = train_config_record(zoo.conf_train_config(zoo.load_conf()))
    shipped = _shipped_train_config()
    # seed: the Zoo's --seed; evaluation and checkpoints: the Zoo's own callbacks
    differ = {k for k in stated if stated[k] != shipped[k]}
    assert differ <= {"seed", "eval_freq", "checkpoint_freq"}, {k: (stated[k], shipped[k]) for k in differ}


PERIOD_CONF = zoo.ZOO_CONF.with_name("zoo_ppo_period.yml")


@pytest.mark.parametrize(("conf", "n_features"), [(zoo.ZOO_CONF, 11), (PERIOD_CONF, 12)])
def test_the_zoo_wrapper_is_the_cartdock_train_env(conf, n_features):
    hyperparams = zoo.load_conf(conf)
    options = zoo.wrapper_options(hyperparams)
    env = zoo.CartDockTraining(gym.make(zoo.ZOO_ENV_ID), **options)
    reference = make_env_fn(zoo.train_config(**options), zoo.train_config(**options).scenarios, 0, True)()
    assert env.observation_space == reference.observation_space
    assert env.observation_space.shape == (n_features,)  # 12: the control period among the features
    adapter = env.env
    while not isinstance(adapter, PolicyAdapterWrapper):
        adapter = adapter.env
    assert adapter.residual is not None and adapter.residual.bound.tolist() == [1.0, 0.0]
    assert adapter.residual.pid.params.v_max == 0.4 and adapter.deadzone == 0.3
    for seed in (0, 5):  # same seed, same episode: same scene, start, drive and control period
        obs, _ = env.reset(seed=seed)
        ref, _ = reference.reset(seed=seed)
        np.testing.assert_array_equal(obs, ref)
        for _ in range(5):
            step, ref_step = env.step(np.zeros(2)), reference.step(np.zeros(2))
            np.testing.assert_array_equal(step[0], ref_step[0])
            assert step[1] == ref_step[1]


def test_the_period_file_trains_across_the_paper_loop():
    config = zoo.conf_train_config(zoo.load_conf(PERIOD_CONF))
    assert "task.control_dt=0.1:0.2" in config.randomize and "episode.latency=0:0.155" in config.randomize
    assert "robot.mass=40:120" in config.randomize and "robot.accel_max=0.25:0.6" in config.randomize
    shipped = zoo.conf_train_config(zoo.load_conf())
    # the PPO settings are the shipped policy's, only the randomisation and the length differ
    assert {k for k in TrainConfig.__dataclass_fields__ if getattr(config, k) != getattr(shipped, k)} == {
        "randomize", "timesteps"}


def test_the_zoo_wrapper_names_an_unknown_option():
    with pytest.raises(ValueError, match="unknown TrainConfig field"):
        zoo.CartDockTraining(gym.make(zoo.ZOO_ENV_ID), residaul=[1.0, 0.0])


def test_the_zoo_resolves_the_wrapper_by_its_name():
    utils = pytest.importorskip("rl_zoo3.utils")  # the zoo extra
    wrapper = utils.get_wrapper_class(zoo.load_conf())
    env = wrapper(gym.make(zoo.ZOO_ENV_ID))
    assert isinstance(env, zoo.CartDockTraining)


def test_the_export_records_the_zoo_runs_seed(tmp_path):
    from collections import OrderedDict

    import yaml

    assert zoo.run_seed(tmp_path) == 0  # no args.yml
    (tmp_path / zoo.ZOO_ENV_ID).mkdir()
    with open(tmp_path / zoo.ZOO_ENV_ID / "args.yml", "w") as handle:  # as rl_zoo3's train writes it
        yaml.dump(OrderedDict([("algo", "ppo"), ("seed", 2)]), handle)
    assert zoo.run_seed(tmp_path) == 2
