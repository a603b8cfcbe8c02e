import math
import pickle
import shlex

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env
from controllers import learned, policy_io
from controllers.base import EnvBinding
from dock_env import PAPER_START_OFFSETS
from experiments.cli import build_parser
from experiments.training import CurriculumEnv, TrainConfig, config_from_args, train

DEFAULT_ENV = gym.make("CartDock-v0")  # the default specs, for controllers driven by hand
TINY = {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "eval_freq": 128,
        "eval_episodes": 1, "checkpoint_freq": 128, "net_arch": (16, 16)}


@pytest.fixture(scope="module")
def tiny_ppo(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    record = train(TrainConfig(**TINY), out, export=out / "exported", verbose=False)
    return out, record


def _valid_actions(actions, shape):
    assert actions.shape == shape and actions.dtype == np.float32
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)


def test_training_smoke_saves_and_reloads_a_model_that_predicts_valid_actions(tiny_ppo):
    out, record = tiny_ppo
    assert not (out / "exported.vecnormalize.pkl").exists()
    for name in ("model.zip", "model.json", "model.vecnormalize.pkl", "train.json", "logs/progress.csv",
                 "best/best_model.zip", "best/best_model.json", "eval/evaluations.npz", "exported.zip",
                 "exported.json"):
        assert (out / name).is_file(), name
    checkpoints = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    assert checkpoints
    for path in (checkpoints[0], out / "best" / "best_model.zip"):
        controllers.make("ppo", path=path).bind(DEFAULT_ENV).predict(np.zeros(7, np.float32))
    assert record["timesteps"] >= 256 and record["command"].startswith("cartdock train --algo ppo")
    env = gym.make("CartDock-v0", scenario="SC")
    policy = controllers.make("ppo", path=out / "model.zip").bind(env)
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs, episode_start=[True])
    _valid_actions(action, (2,))
    assert state is None
    batch, _ = policy.predict(np.stack([obs, obs, obs]), episode_start=np.ones(3, bool))
    _valid_actions(batch, (3, 2))
    np.testing.assert_array_equal(batch[0], batch[2])
    # the same stem without ".zip" names the same policy
    again, _ = controllers.make("ppo", path=out / "exported").bind(env).predict(obs, episode_start=[True])
    np.testing.assert_array_equal(action, again)


@pytest.mark.parametrize("observation, her", [("estimate", False), ("goal", True)])
def test_sac_smoke_with_and_without_her(tmp_path, observation, her):
    config = TrainConfig(algo="sac", observation=observation, her=her, timesteps=450 if her else 200,
                         n_envs=1 if her else 2, learning_starts=400 if her else 64,
                         sac_batch_size=32, eval_freq=0, checkpoint_freq=0, net_arch=(16, 16),
                         normalize=not her)
    train(config, tmp_path, verbose=False)
    policy = controllers.make("sac", path=tmp_path / "model.zip")
    env = gym.make("CartDock-v0", scenario="SW")
    result = controllers.run_trial(env, policy, seed=1, start_offset=PAPER_START_OFFSETS[0], max_steps=20)
    assert np.all(np.isfinite(result.actions)) and np.all(np.abs(result.actions) <= 1)


def test_the_controller_sees_what_the_policy_saw_in_training(tiny_ppo):
    """LearnedController on the raw env == the model on the training wrapper (same features, dead zone,
    normalisation)."""
    out, _ = tiny_ppo
    policy = controllers.make("ppo", path=out / "model.zip").bind(DEFAULT_ENV)
    with open(out / "model.vecnormalize.pkl", "rb") as handle:
        vecnormalize = pickle.load(handle)  # SB3's own transform, against the JSON statistics
    vecnormalize.training = False
    raw = gym.make("CartDock-v0", scenario="DC")
    wrapped = learned.PolicyAdapterWrapper(gym.make("CartDock-v0", scenario="DC"), policy.deadzone)
    obs_raw, _ = raw.reset(seed=3)
    obs_w, _ = wrapped.reset(seed=3)
    start = True
    for _ in range(30):
        action, _ = policy.predict(obs_raw, episode_start=[start])
        start = False
        model_action, _ = policy.model.predict(vecnormalize.normalize_obs(obs_w[None]), deterministic=True)
        np.testing.assert_allclose(action, learned.apply_deadzone(model_action[0], policy.deadzone), atol=1e-6)
        obs_raw, _, term, trunc, _ = raw.step(action)
        obs_w, _, term_w, trunc_w, _ = wrapped.step(model_action[0])
        assert (term, trunc) == (term_w, trunc_w)
        if term or trunc:
            break


def test_evaluation_with_a_fixed_policy_and_seed_is_deterministic():
    policy = controllers.make("ppo")
    env = gym.make("CartDock-v0", scenario="TW")
    a = controllers.run_trial(env, policy, seed=7, start_offset=PAPER_START_OFFSETS[1])
    b = controllers.run_trial(env, controllers.make("ppo"), seed=7, start_offset=PAPER_START_OFFSETS[1])
    assert a.steps == b.steps and a.success == b.success
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.truth_in_stop, b.truth_in_stop)


class RandomPolicy:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.rng.uniform(-1, 1, 2).astype(np.float32), state


def test_the_shipped_policy_loads_and_docks_better_than_a_random_policy():
    policy = controllers.make("ppo")
    assert policy.path == policy_io.SHIPPED["ppo"] and policy.path.stat().st_size < 1_000_000
    assert not policy_io.vecnormalize_path(policy.path).exists()  # the zip and the JSON are the whole policy
    assert "command" in policy.config["training"]
    env = gym.make("CartDock-v0", scenario="SC", localizer="oracle")
    shipped = [controllers.run_trial(env, policy, seed=k, start_offset=o).success
               for k, o in enumerate(PAPER_START_OFFSETS)]
    random = [controllers.run_trial(env, RandomPolicy(k), seed=k, start_offset=o, max_steps=150).success
              for k, o in enumerate(PAPER_START_OFFSETS)]
    assert sum(shipped) >= 2 and sum(shipped) > sum(random)


def test_bad_arguments_give_clear_errors(tmp_path, tiny_ppo):
    with pytest.raises(ValueError, match="pid, pid_fast, ppo, sac"):
        controllers.make("dqn")
    with pytest.raises(ValueError, match="valid: ppo, sac"):
        policy_io.resolve_policy_path("dqn")
    with pytest.raises(ValueError, match="no sac policy ships"):
        controllers.make("sac")
    missing = tmp_path / "nope.zip"
    with pytest.raises(FileNotFoundError, match="nope.zip"):
        controllers.make("ppo", path=missing)
    out, _ = tiny_ppo
    lonely = tmp_path / "lonely.zip"
    lonely.write_bytes((out / "model.zip").read_bytes())
    with pytest.raises(FileNotFoundError, match=r"lonely\.json"):
        controllers.make("ppo", path=lonely)
    with pytest.raises(ValueError, match="holds a 'ppo' policy"):
        controllers.make("sac", path=out / "model.zip")
    with pytest.raises(ValueError, match="unknown parameter.*temperature.*for controller 'ppo'"):
        controllers.make("ppo", path=out / "model.zip", temperature=2)
    with pytest.raises(ValueError, match="unknown algo 'dqn'"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="her needs"):
        TrainConfig(algo="ppo", her=True)
    with pytest.raises(ValueError, match="unknown scenario"):
        TrainConfig(scenarios=("SC", "XX"))
    with pytest.raises(SystemExit):
        build_parser("train").parse_args(["train", "--algo", "dqn", "--out", str(tmp_path)])
    policy = controllers.make("ppo", path=out / "model.zip").bind(DEFAULT_ENV)
    for bad in (np.zeros(6), np.zeros((2, 9)), np.zeros((2, 3, 7))):
        with pytest.raises(ValueError, match="shape"):
            policy.predict(bad)


def test_train_command_round_trips_through_the_cli(tmp_path):
    config = TrainConfig(timesteps=1234, seed=5, scenarios=("SC", "TW"), curriculum=False, deadzone=0.25,
                         net_arch=(32, 32), learning_rate=1e-3)
    argv = shlex.split(config.command(tmp_path))[1:]
    assert config_from_args(build_parser("train").parse_args(argv)) == config


def test_the_policy_waits_for_its_first_estimate_and_stops_when_lost(tiny_ppo):
    policy = controllers.make("ppo", path=tiny_ppo[0] / "model.zip").bind(DEFAULT_ENV)

    class FullSpeed:  # a model that always says "full ahead"
        def predict(self, obs, deterministic=True):
            return np.ones((len(obs), 2), np.float32), None

    policy.model = FullSpeed()
    none = np.array([0, 0, 0, 0, 0, 0, 0], np.float32)
    action, _ = policy.predict(none, episode_start=[True])
    assert np.all(action == 0) and policy.belief is None
    policy.predict(np.array([1, 1.9, 0.02, 1, 0, 0.1, 0], np.float32))
    for k in range(11):
        action, _ = policy.predict(none)
        assert np.all(action == 0) == (k == 10)  # lost after more than 1 s (10 steps) without an estimate
    features = learned.EstimateFeatures(EnvBinding.of(DEFAULT_ENV))
    features.update(none)
    assert features.must_wait


def test_dead_zone_maps_small_outputs_to_an_exact_stop():
    a = learned.apply_deadzone(np.array([0.05, -0.29, 0.3, 1.0, -2.0]), 0.3)
    np.testing.assert_allclose(a, [0, 0, 0, 1, -1])
    x = np.linspace(-1, 1, 101)
    assert np.all(np.diff(learned.apply_deadzone(x, 0.3)) >= 0)  # monotone
    np.testing.assert_array_equal(learned.apply_deadzone(x, 0.0), x)


def test_curriculum_env_moves_starts_out_widens_offsets_and_unlocks_scenarios():
    env = CurriculumEnv(("SC", "TW"), start_y_max=0.1, start_yaw_max=0.3, curriculum=True, curriculum_fraction=0.5,
                        curriculum_start=0.2, distance_start=0.5, tolerance_start=3.0, tolerance_end=0.5,
                        progress=0.0)
    paper = dock_env.TaskSpec()
    env.reset(seed=0)
    task = env.active.unwrapped.episode_task
    assert env.offset_scale() == pytest.approx(0.2) and env.scenario_choices() == (0,)
    assert task.tol_x == pytest.approx(3 * paper.tol_x) and task.start_distance == pytest.approx(0.5)
    y, yaw = env.active.unwrapped.scene.params["start_offset"]
    assert abs(y) <= 0.1 * 0.2 * (0.5 / 1.36) ** 2 + 1e-12
    env.set_progress(0.25)
    env.reset()
    assert env.tolerance_scale() == pytest.approx(1.75) and env.offset_scale() == pytest.approx(0.6)
    assert 0.5 <= env.active.unwrapped.episode_task.start_distance <= 0.5 + 0.5 * (paper.start_distance - 0.5) + 1e-9
    env.set_progress(1.0)
    assert env.offset_scale() == 1.0 and env.scenario_choices() == (0, 1)
    seen, distances = set(), []
    for _ in range(30):
        _, info = env.reset()
        seen.add(info["scenario"])
        y, yaw = env.active.unwrapped.scene.params["start_offset"]
        assert abs(y) <= 0.1 and abs(yaw) <= 0.3
        task = env.active.unwrapped.episode_task
        assert task.tol_yaw == pytest.approx(0.5 * paper.tol_yaw) and task.stop_distance == paper.stop_distance
        distances.append(task.start_distance)
    assert seen == {"SC", "TW"} and paper.start_distance in distances and min(distances) < 1.0
    flat = CurriculumEnv(("SC",), curriculum=False, tolerance_end=0.7)
    flat.reset(seed=1)
    assert flat.active.unwrapped.episode_task.start_distance == paper.start_distance
    assert flat.active.unwrapped.episode_task.tol_x == pytest.approx(0.7 * paper.tol_x)


def test_learned_table_wilson_interval_spread_time_and_path_length():
    import pandas as pd

    from experiments.studies.learned.study import learned_markdown, learned_table, path_lengths

    rows = [{"trial_id": f"t{k}", "condition": "paper", "scenario": s, "localizer": "gr", "controller": c,
             "success": ok, "collided": False, "x_err_mm": x, "y_err_mm": 1.0, "yaw_err_deg": 0.1,
             "time_to_stop_s": t, "path_length_m": 1.0 + k}
            for k, (s, c, ok, x, t) in enumerate([("SC", "ppo", True, 2.0, 4.0), ("SC", "ppo", False, -50.0, 3.0),
                                                  ("SW", "ppo", True, 4.0, 5.0), ("SC", "pid", True, 0.0, 8.0)])]
    table = learned_table(pd.DataFrame(rows), {f"t{k}": "paper" for k in range(4)})
    ppo = table["paper"]["gr"]["ppo"]
    assert ppo["successes"] == 2 and ppo["n"] == 3 and ppo["by_scenario"] == {"SC": 0.5, "SW": 1.0}
    z, n, p = 1.959963984540054, 3, 2 / 3  # Wilson score interval by its closed form
    centre, half = (p + z * z / (2 * n)) / (1 + z * z / n), z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n
                                                                                           + z * z / (4 * n * n))
    assert ppo["ci_low"] == pytest.approx(centre - half) and ppo["ci_high"] == pytest.approx(centre + half)
    assert ppo["sd_x_err_mm"] == pytest.approx(math.sqrt(2.0))  # successful trials only: 2 and 4 mm
    assert ppo["median_time_to_stop_s"] == 4.5 and ppo["median_path_length_m"] == 2.0  # (1 + 3) / 2
    text = learned_markdown(table)
    assert "| gr | ppo | 66.7 % (2/3) |" in text and "| gr | pid | 100.0 % (1/1) |" in text
    trajectory = pd.DataFrame({"trial_id": ["a"] * 3, "t_s": [0.0, 0.1, 0.2], "x_mm": [0.0, 3.0, 3.0],
                               "y_mm": [0.0, 4.0, 10.0]})
    assert path_lengths(trajectory)["a"] == pytest.approx(0.011)  # 5 mm + 6 mm


def test_a_trial_set_outside_the_table_is_refused():
    from experiments.studies.learned.study import learned_trials

    with pytest.raises(ValueError, match="paper, hard, worn, robustness"):
        learned_trials(sets=["sensitivity"])
    with pytest.raises(ValueError, match="add the trial set 'robustness'"):
        learned_trials(sets=["paper"], families=["wall_gap"])
    with pytest.raises(ValueError, match="unknown family.*valid: start_distance"):
        learned_trials(sets=["robustness"], families=["wall_gaps"], quick=True)


def test_the_robustness_set_gives_every_controller_the_suites_draws(tiny_ppo):
    """The robustness set is the suite's trials (experiments.studies.robustness.families.family_draws), the same for
    the baselines and every policy, with the navigation prior as `cartdock robustness` runs them."""
    from controllers.policy_io import SHIPPED
    from experiments.studies.learned.study import PolicyEntry, learned_trials
    from experiments.studies.robustness import QUICK_N
    from experiments.studies.robustness.families import family_draws

    families = ["wall_gap", "start_offset"]
    other = str(tiny_ppo[0] / "model.zip")
    specs = learned_trials(localizers=("gr",), sets=["robustness"], quick=True, families=families,
                           policies=[PolicyEntry("", None), PolicyEntry("other", other)])["robustness"]
    trials = {}
    for t in specs:
        trials.setdefault(t.controller_label, set()).add(
            (t.variant, t.start_index, t.scenario, t.start_y, t.start_yaw, t.start_distance, t.seed, t.env_overrides))
    assert set(trials) == {"pid", "pid+ekf", "graceful", "ppo", "ppo@other", "pid@base"}  # the shipped one is residual
    first = trials["pid"]
    assert all(found == first for found in trials.values()) and len(first) == len(families) * QUICK_N
    expected = {(f, k, d.scenario, d.start_y, d.start_yaw, d.start_distance)
                for f in families for k, d in enumerate(family_draws(f, QUICK_N))}
    assert {t[:6] for t in first} == expected
    assert all(t.prior and t.condition == "robustness" for t in specs)
    assert {t.controller_path for t in specs if t.policy_label} == {other, str(SHIPPED["ppo"])}
    assert {t.controller_path for t in specs if not t.policy_label} == {""}  # the shipped policy and PID
    assert len({t.trial_id for t in specs}) == len(specs)


def test_policies_are_parsed_into_unique_labels():
    from experiments.studies.learned.study import PolicyEntry, parse_policies

    assert parse_policies([]) == [PolicyEntry("", None)]
    assert parse_policies(["shipped", "runs/a/model_200000_steps.zip", "fast=runs/b/model.zip"]) == [
        PolicyEntry("", None), PolicyEntry("model_200000_steps", "runs/a/model_200000_steps.zip"),
        PolicyEntry("fast", "runs/b/model.zip")]
    with pytest.raises(ValueError, match="model given twice"):
        parse_policies(["runs/a/model.zip", "runs/b/model.zip"])
    with pytest.raises(ValueError, match="shipped given twice"):
        parse_policies(["shipped", "shipped"])
    with pytest.raises(ValueError, match="LABEL=PATH"):
        parse_policies(["my-run=runs/a/model.zip"])
    with pytest.raises(ValueError, match="LABEL=PATH"):
        parse_policies(["fast="])
    args = build_parser("learned").parse_args(["learned", "--set", "paper,robustness", "--families", "wall_gap,clutter",
                                      "--policy", "shipped", "--policy", "a=x.zip"])
    assert args.set == ["paper", "robustness"] and args.families == ["wall_gap", "clutter"]
    assert args.policy == ["shipped", "a=x.zip"]


def test_a_labelled_policy_is_its_own_method_in_ids_and_rows():
    from experiments.runner.spec import TrialSpec

    spec = TrialSpec("paper", "SC", "gr", "ppo", 0, 0.05, 0.17, 1, 7, controller_path="run/model.zip",
                     policy_label="fast")
    assert spec.controller_label == "ppo@fast" and spec.trial_id == "paper-SC-gr-ppo@fast-s0-r1"
    assert TrialSpec("paper", "SC", "gr", "ppo", 0, 0.05, 0.17, 1, 7).trial_id == "paper-SC-gr-ppo-s0-r1"
    with pytest.raises(ValueError, match="policy_label"):
        TrialSpec("paper", "SC", "gr", "ppo", 0, 0.05, 0.17, 1, 7, policy_label="fast")  # no path
    with pytest.raises(ValueError, match="policy_label"):
        TrialSpec("paper", "SC", "gr", "ppo", 0, 0.05, 0.17, 1, 7, controller_path="m.zip", policy_label="a-b")


def test_a_residual_policys_base_pid_runs_alone_and_joins_the_comparison(tiny_ppo):
    """``pid`` with a residual policy's path is PID with the JSON's residual_base (read here directly);
    the learned study adds it as ``pid@base`` for the shipped residual policy, not for a plain one."""
    import json

    from controllers.pid import PIDParams
    from controllers.policy_io import SHIPPED
    from experiments.studies.learned.study import PolicyEntry, learned_trials

    shipped = SHIPPED["ppo"]
    recorded = json.loads(shipped.with_suffix(".json").read_text())
    assert recorded["residual"] and recorded["residual_base"]
    assert controllers.make("pid", path=shipped).params == PIDParams(**recorded["residual_base"])
    assert controllers.make("pid", path=shipped, kp=2.0).params.kp == 2.0  # a keyword overrides the record
    out, _ = tiny_ppo
    with pytest.raises(ValueError, match="not a residual policy"):
        controllers.make("pid", path=out / "model.zip")
    trials = learned_trials(localizers=("gr",), sets=("paper",), quick=True,
                            policies=(PolicyEntry("", None), PolicyEntry("tiny", str(out / "model.zip"))))["paper"]
    labels = [t.controller_label for t in trials]
    assert set(labels) == {"pid", "pid+ekf", "graceful", "ppo", "ppo@tiny", "pid@base"}
    assert labels.count("pid@base") == labels.count("pid")
    base = [t for t in trials if t.controller_label == "pid@base"]
    assert [(t.scenario, t.start_y, t.seed) for t in base] == [(t.scenario, t.start_y, t.seed) for t in trials
                                                              if t.controller_label == "pid"]  # paired


def test_the_robustness_set_is_broken_down_by_family():
    import pandas as pd

    from experiments.studies.learned.study import learned_markdown, learned_table

    rows = [{"trial_id": f"r{k}", "condition": "robustness", "scenario": "DC", "localizer": "gr", "controller": "ppo",
             "variant": family, "success": ok, "collided": False, "x_err_mm": 1.0, "y_err_mm": 0.5,
             "yaw_err_deg": 0.1, "time_to_stop_s": 5.0, "path_length_m": 1.3}
            for k, (family, ok) in enumerate([("wall_gap", True), ("wall_gap", False), ("clutter", True)])]
    table = learned_table(pd.DataFrame(rows), {f"r{k}": "robustness" for k in range(3)})
    ppo = table["robustness"]["gr"]["ppo"]
    assert ppo["by_family"] == {"wall_gap": 0.5, "clutter": 1.0} and "by_scenario" not in ppo
    assert ppo["successes"] == 2 and ppo["n"] == 3
    assert "| wall_gap 50 clutter 100 |" in learned_markdown(table)


@pytest.mark.slow
def test_cartdock_learned_quick_writes_the_comparison(tmp_path):
    from experiments.cli import main

    assert main(["learned", "--quick", "--out", str(tmp_path), "--jobs", "2", "--no-progress",
                 "--localizer", "oracle"]) == 0
    for name in ("trials.csv", "learned.json", "learned.md", "learned.csv", "summary.json", "summary_hard.json",
                 "summary_worn.json", "report.html", "figures_learned/learned.png"):
        assert (tmp_path / name).is_file(), name


@pytest.mark.slow
def test_the_shipped_policy_docks_in_at_least_99_percent_of_the_paper_protocol_with_gr():
    """Issue target: >= 99 % of the 36 paper-protocol trials with GR (all 36), as `cartdock learned` runs them."""
    from experiments.runner.conditions import build_trials
    from experiments.runner.trial import run_one

    specs = build_trials(localizers=("gr",), controllers_=("ppo",))
    assert len(specs) == 36
    docked = [run_one(spec)["row"]["success"] for spec in specs]
    assert sum(docked) >= 0.99 * len(specs)


def test_a_built_model_learns_without_writing_to_the_temp_directory(tmp_path, monkeypatch):
    """SB3's default logger makes an empty SB3-<date> folder in the temp directory on every learn();
    a model from `build_model` must not (torch's own cache folders are not ours to judge)."""
    import tempfile

    from experiments.training.build import build_model, build_vec_env

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    config = TrainConfig(**{**TINY, "timesteps": 128})
    model = build_model(config, build_vec_env(config, 2))
    model.learn(total_timesteps=128)
    assert model.num_timesteps >= 128
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []
