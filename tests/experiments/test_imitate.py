"""Imitation (`experiments.imitation.demos`, `experiments.imitation.dagger`): the Minari round trip, the
expert's labels, behaviour cloning, DAgger's aggregation, the saved policy and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import controllers
from controllers.learned import apply_deadzone
from dock_env.scan_observation import SCAN_OBSERVATION_KEYS
from experiments.imitation.config import ImitateConfig
from experiments.imitation.dagger import Data, build_model, deadzone_preimage, evaluate_loss, fit
from experiments.imitation.demos import Episode, episode_arrays, run_episode
from experiments.runner.conditions import build_trials, make_env

DATASET_ID = "cartdock/test/scan-v0"


def _specs(n: int, seed: int = 7):
    """``n`` SC trials of the paper protocol's centred start, repetitions 0..n-1 (seeds of their own)."""
    specs = build_trials(localizers=("gr",), controllers_=("pid",), scenarios=("SC",), reps=n, base_seed=seed)
    return [s for s in specs if s.start_y == 0.0 and s.start_yaw == 0.0][:n]


@pytest.fixture(scope="module")
def expert_episodes() -> list[Episode]:
    torch.set_num_threads(1)
    episodes = [run_episode(spec) for spec in _specs(4)]
    assert all(e is not None for e in episodes)
    return episodes  # type: ignore[return-value]


def _replayed_pid_labels(spec, expert_observations: np.ndarray) -> np.ndarray:
    """PID's commands, computed again: a fresh PID bound to the trial's env reads the recorded estimates."""
    env = make_env(spec)
    pid = controllers.make("pid")
    pid.bind(env)
    labels = [pid.predict(obs, episode_start=np.array([t == 0]))[0] for t, obs in enumerate(expert_observations)]
    env.close()
    return np.asarray(labels, np.float32)


def test_expert_demonstrations_dock_and_their_labels_are_pids_commands(expert_episodes):
    spec = _specs(4)[0]
    episode = expert_episodes[0]
    assert episode.success and episode.steps > 20
    labels = np.stack(episode.labels)
    # the expert acted: every executed action is its label
    np.testing.assert_array_equal(np.stack(episode.actions), labels[:-1])
    np.testing.assert_array_equal(_replayed_pid_labels(spec, np.stack(episode.expert_observations)), labels)


def test_dataset_round_trips_through_minari(expert_episodes, tmp_path):
    minari = pytest.importorskip("minari")
    from experiments.imitation.demos import datasets_root, load_dataset, write_dataset

    dataset = write_dataset(tmp_path, DATASET_ID, expert_episodes[:2], "test")
    dataset = write_dataset(tmp_path, DATASET_ID, expert_episodes[2:3], "test", dataset)  # appended
    assert dataset.total_episodes == 3
    assert dataset.total_steps == sum(e.steps for e in expert_episodes[:3])
    for loaded in (load_dataset(tmp_path, DATASET_ID),
                   minari.MinariDataset(tmp_path / DATASET_ID / "data")):  # by id, and by its local path
        for episode, data in zip(expert_episodes[:3], loaded.iterate_episodes(), strict=True):
            for key in SCAN_OBSERVATION_KEYS:
                np.testing.assert_array_equal(data.observations[key], np.stack(episode.observations[key]))
            np.testing.assert_array_equal(data.actions, np.stack(episode.actions))
            np.testing.assert_array_equal(data.infos["expert_action"], np.stack(episode.labels))
            np.testing.assert_array_equal(data.infos["expert_observation"], np.stack(episode.expert_observations))
            arrays = episode_arrays(data)
            assert len(arrays["label"]) == len(arrays["ranges"]) == episode.steps
    with datasets_root(tmp_path):
        assert DATASET_ID in minari.list_local_datasets()


def test_deadzone_preimage_is_mapped_back_to_the_command():
    a = np.array([[-1.0, -0.3], [0.0, 0.0], [1e-4, 0.5], [0.02, 1.0]])
    for width in (0.0, 0.1, 0.3):
        r = deadzone_preimage(a, width)
        np.testing.assert_allclose(apply_deadzone(r, width), a, atol=1e-12)
        assert np.all(np.abs(r[a != 0]) >= width) and np.all(r[a == 0] == 0)


def test_behaviour_cloning_drives_the_loss_down_and_reproduces_held_out_expert_actions(expert_episodes):
    torch.manual_seed(0)
    config = ImitateConfig(net_arch=(32, 32), cnn_hidden=64, learning_rate=2e-3, batch_size=64)
    model = build_model(config)
    train, held_out = Data(), Data()
    for episode in expert_episodes[:3]:
        train.add_episode(episode, config.deadzone)
    held_out.add_episode(expert_episodes[3], config.deadzone)
    train_data, test_data = train.stacked(), held_out.stacked()
    before = evaluate_loss(model, test_data)
    history = fit(model, train_data, 40, config, np.random.default_rng(0))
    assert history[-1]["train_loss"] < 0.2 * history[0]["train_loss"]
    after = evaluate_loss(model, test_data)
    baseline = float(np.mean((test_data["target"] - train_data["target"].mean(axis=0)) ** 2))  # the mean command
    assert after < 0.3 * baseline and after < 0.2 * before
    # the cloned policy's commands on the held-out episode's states, against the expert's
    with torch.no_grad():
        from experiments.imitation.dagger import mean_action

        raw = mean_action(model.policy, {k: torch.as_tensor(test_data[k]) for k in SCAN_OBSERVATION_KEYS}).numpy()
    commands = apply_deadzone(np.clip(raw, -1, 1), config.deadzone)
    expert = np.stack(expert_episodes[3].labels)[:-1]
    assert np.median(np.abs(commands - expert)) < 0.05
    assert np.mean(np.abs(commands[:, 0] - expert[:, 0])) < 0.1


def test_dagger_aggregates_the_states_the_learner_visits_with_expert_labels(expert_episodes, tmp_path):
    minari = pytest.importorskip("minari")  # noqa: F841
    from experiments.imitation.demos import write_dataset

    spec = _specs(1, seed=11)[0]
    learner = np.array([0.6, 0.1])  # drives forward and turns left whatever it sees

    def actor(obs):
        assert set(obs) == set(SCAN_OBSERVATION_KEYS)
        return learner

    episode = run_episode(spec, actor=actor, beta=0.0, rng=np.random.default_rng(0), iteration=1)
    assert episode is not None and episode.iteration == 1 and not episode.success
    np.testing.assert_array_equal(np.stack(episode.actions), np.tile(learner.astype(np.float32), (episode.steps, 1)))
    labels = np.stack(episode.labels)
    np.testing.assert_array_equal(_replayed_pid_labels(spec, np.stack(episode.expert_observations)), labels)
    assert not np.allclose(labels[1:-1], learner)  # the expert would have done otherwise
    data = Data()
    data.add_episode(expert_episodes[0], 0.1)
    before = len(data)
    data.add_episode(episode, 0.1)
    assert len(data) == before + episode.steps
    np.testing.assert_array_equal(data.stacked()["ranges"][before:], np.stack(episode.observations["ranges"])[:-1])
    np.testing.assert_allclose(data.stacked()["target"][before:], deadzone_preimage(labels[:-1], 0.1), rtol=1e-6)
    dataset = write_dataset(tmp_path, DATASET_ID, expert_episodes[:1], "test")
    steps = dataset.total_steps
    dataset = write_dataset(tmp_path, DATASET_ID, [episode], "test", dataset)
    assert dataset.total_steps == steps + episode.steps
    last = list(dataset.iterate_episodes())[-1]
    np.testing.assert_array_equal(last.infos["iteration"], 1)
    np.testing.assert_array_equal(last.infos["expert_action"], labels)


def test_a_tiny_run_saves_a_policy_that_controllers_make_loads(tmp_path):
    pytest.importorskip("minari")
    from experiments.imitation.dagger import imitate, read_record

    config = ImitateConfig(sets=("paper",), demo_episodes=3, dagger_iterations=1, dagger_episodes=1, check_episodes=1,
                           bc_epochs=2, dagger_epochs=1, net_arch=(16,), cnn_hidden=16, validation_share=0.0)
    record = imitate(config, tmp_path, progress=False, log=lambda _: None)
    # 3 demonstrations, 1 DAgger episode, 1 check episode; the check round trains nothing
    assert record["dataset"]["episodes"] == 5 and read_record(tmp_path)["dataset"] == record["dataset"]
    assert [s["iteration"] for s in record["stages"]] == [0, 1, 2] and record["stages"][2]["epochs"] == []
    measured = record["selection"]["measured"]
    assert [m["after_iteration"] for m in measured] == [0, 1] and measured[1]["measured_beta"] == 0.0
    assert record["selection"]["chosen_after_iteration"] == 1  # the only policy measured at beta <= 0.1
    assert (tmp_path / "model.zip").stat().st_size < 1_000_000
    controller = controllers.make("ppo", path=tmp_path / "model.zip")
    assert type(controller).__name__ == "ScanPolicyController"
    env = controller.wrap_env(make_env(_specs(1)[0]))
    controller.bind(env)
    obs, _ = env.reset(seed=0)
    action, _ = controller.predict(obs)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    with pytest.raises(FileExistsError, match="--force"):
        imitate(config, tmp_path, progress=False, log=lambda _: None)


@pytest.mark.parametrize(("field", "value"), [
    ("demo_episodes", 0), ("dagger_iterations", -1), ("dagger_beta", 1.5), ("validation_share", 0.5),
    ("deadzone", float("nan")), ("learning_rate", 0.0), ("lr_decay", 1.5),
    ("check_episodes", -1), ("net_arch", ()), ("cnn_channels", (8, 0)),
    ("sets", ("paper", "nope")), ("dataset_id", "no-version"), ("batch_size", True),
])
def test_bad_config_values_raise_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"ImitateConfig.{field}"):
        ImitateConfig(**{field: value})


def test_the_command_reports_bad_input_in_one_line(tmp_path, capsys):
    from experiments.cli import main

    assert main(["imitate", "--out", str(tmp_path), "--dagger-beta", "2"]) == 2
    assert "ImitateConfig.dagger_beta" in capsys.readouterr().err
    (tmp_path / "imitate.json").write_text("{}")
    assert main(["imitate", "--out", str(tmp_path), "--demo-episodes", "1", "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.slow
def test_behaviour_cloning_and_three_dagger_rounds_dock_most_paper_trials(tmp_path):
    """Training length (about 1 min here): 80 expert episodes of the paper set, three DAgger rounds; the
    policy then docks at least 8 of the 12 SC and SW paper trials (the full-size run: docs/training.md)."""
    pytest.importorskip("minari")
    from dataclasses import replace

    from experiments.imitation.dagger import imitate
    from experiments.runner.trial import run_one

    config = ImitateConfig(sets=("paper",), demo_episodes=80, dagger_iterations=3, dagger_episodes=30,
                           check_episodes=15, bc_epochs=15, dagger_epochs=6)
    record = imitate(config, tmp_path, progress=False, log=lambda _: None)
    assert record["stages"][0]["epochs"][-1]["train_loss"] < 0.3 * record["stages"][0]["epochs"][0]["train_loss"]
    specs = build_trials(localizers=("gr",), controllers_=("ppo",), scenarios=("SC", "SW"), reps=2, base_seed=0)
    docked = [run_one(replace(s, controller_path=str(tmp_path / "model.zip")))["row"]["success"] for s in specs]
    assert sum(docked) >= 8, docked
