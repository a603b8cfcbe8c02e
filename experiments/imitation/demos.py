"""Demonstrations for imitation: episodes of CartDock observed as scans, labelled by the GR + PID expert,
and their storage in Farama Minari's dataset format.

The expert is what the studies call ``gr/pid`` with the navigation prior (as the robustness suite runs
it): the env's localization stage runs GR on every scan (``prior=True, track=True``,
`experiments.runner.conditions.make_env`) and `controllers.pid` acts on its estimate vector. The
learner sees the same env through `dock_env.scan_observation.ScanObservation` (ranges, odometry,
last command) and never the estimate. In every episode the expert runs beside whoever acts: each
step it reads the estimate vector of that step and returns its command, the label of that step's
scan observation. PID's state (its belief, its phase and stop latch) is a function of the estimates
and odometry it has read, not of its own commands, so it labels the states a learner drives into
as it would label its own (DAgger's relabelling). ``beta`` is the probability, drawn per step, that
the expert's command is the one executed (1: expert demonstrations; 0: the learner drives).

Episodes come from `experiments.runner.spec.TrialSpec` lists built as the studies build theirs
(`demo_specs`: the paper protocol's starts, the hard set's, the robustness families'), from seeds of
their own (``base_seed``; the studies' default is 0). A trial whose lidar has another beam count or
range than the default `LidarSpec` (``coarse_lidar``, ``short_range``) is observed through
`controllers.scan_policy.ResampledScan` at the default shape and range, as the policy will observe it
(its JSON's ``scan_adapter``); one with another number of units or field of view is left out.

Minari layout (`write_dataset`, arrow storage): one Minari episode per CartDock episode, with

| field                         | shape        | what                                                      |
|-------------------------------|--------------|-----------------------------------------------------------|
| observations[key]             | (T + 1, ...) | the `ScanObservation` Dict: ranges (2, 800), odometry, command |
| actions                       | (T, 2)       | the command executed (expert's or learner's)               |
| rewards, terminations, truncations | (T,)    | the env's                                                 |
| infos["expert_action"]        | (T + 1, 2)   | the expert's command for observation t (the label)        |
| infos["expert_observation"]   | (T + 1, 7)   | the env's estimate vector the expert read at t            |
| infos["iteration"]            | (T + 1,)     | 0: demonstrations; i >= 1: DAgger round i (the last: the  |
|                               |              | check round, `experiments.imitation.dagger`)              |
| infos["seed"]                 | (T + 1,)     | the episode's env seed                                    |

Minari writes the dataset's files itself, not atomically: a run stopped while writing leaves a
partial dataset (``cartdock imitate --force`` starts over). The env spec is not recorded
(``env_spec`` None): the episodes mix scenarios and env settings, which ``infos`` and the
dataset's description name; re-create an env with
`experiments.runner.conditions.make_env` of the trial, not with ``recover_environment``.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

from controllers.scan_policy import ResampledScan
from dock_env.scan_observation import SCAN_OBSERVATION_KEYS, ScanObservation
from dock_env.specs import LidarSpec
from experiments.imitation.config import DEFAULT_DATASET_ID, DEMO_SETS, EXPERT


class LastObservation(gym.Wrapper):
    """Keeps the wrapped env's own latest observation (``last``): the estimate vector the expert reads
    while an outer `ScanObservation` hands the learner the scan."""

    last: np.ndarray

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.last = obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.last = obs
        return obs, reward, terminated, truncated, info


@dataclass
class Episode:
    """One episode as the learner saw it (observations t = 0..T) with the expert's label at each t."""

    observations: dict[str, list] = field(default_factory=lambda: {k: [] for k in SCAN_OBSERVATION_KEYS})
    expert_observations: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    terminations: list = field(default_factory=list)
    truncations: list = field(default_factory=list)
    success: bool = False
    seed: int = 0
    iteration: int = 0

    def add_observation(self, obs: dict, expert_obs, label) -> None:
        for key in SCAN_OBSERVATION_KEYS:
            self.observations[key].append(np.asarray(obs[key], np.float32))
        self.expert_observations.append(np.asarray(expert_obs, np.float32))
        self.labels.append(np.asarray(label, np.float32).reshape(2))

    @property
    def steps(self) -> int:
        return len(self.actions)

    def arrays(self) -> dict[str, np.ndarray]:
        """Observations (T + 1 of each key) and labels (T + 1, 2) stacked."""
        out = {key: np.stack(v) for key, v in self.observations.items()}
        out["label"] = np.stack(self.labels)
        return out

    def buffer(self, episode_id: int):
        """This episode as a Minari ``EpisodeBuffer`` (the module table)."""
        from minari.data_collector import EpisodeBuffer

        n = self.steps + 1
        infos = {"expert_action": np.stack(self.labels), "expert_observation": np.stack(self.expert_observations),
                 # lists, not 1-D arrays: Minari 0.5.4's arrow storage writes a 1-D info array but cannot read it
                 "iteration": [int(self.iteration)] * n, "seed": [int(self.seed)] * n}
        return EpisodeBuffer(id=episode_id, observations={k: np.stack(v) for k, v in self.observations.items()},
                             actions=np.stack(self.actions).astype(np.float32),
                             rewards=np.asarray(self.rewards, np.float64),
                             terminations=np.asarray(self.terminations, bool),
                             truncations=np.asarray(self.truncations, bool), infos=infos)


def default_scan_shape() -> tuple[int, int]:
    spec = LidarSpec()
    return len(spec.mounts), int(spec.n_beams)


def demo_specs(sets: Sequence[str], count: int, base_seed: int, rng: np.random.Generator) -> list:
    """``count`` trials (`TrialSpec`, method `EXPERT`, with the prior) drawn without replacement (then
    again, if more are asked than the sets hold) from the ``sets``: ``paper`` (the protocol's 3 starts x
    4 scenarios, 3 repetitions), ``hard`` (3 drawn starts within +-100 mm, +-20 deg, 5 scenarios, noisier
    lidars, 3 repetitions) and ``robustness`` (the 17 families, 4 draws each), all from ``base_seed``."""
    from dataclasses import replace

    from experiments.runner.conditions import build_trials
    from experiments.studies.robustness.families import suite_trials

    unknown = [s for s in sets if s not in DEMO_SETS]
    if unknown or not sets:
        raise ValueError(f"ImitateConfig.sets: unknown or no demonstration sets {unknown}; "
                         f"valid: {', '.join(DEMO_SETS)}")
    pool: list = []
    for name in sets:
        if name == "robustness":
            pool += suite_trials(n=4, methods=[EXPERT], base_seed=base_seed, prior=True)
        else:
            scenarios = ("SC", "SW", "DC", "TW") if name == "paper" else ("SC", "SW", "DC", "TW", "random")
            pool += [replace(s, prior=True) for s in build_trials(localizers=("gr",), controllers_=("pid",),
                                                                   scenarios=scenarios, reps=3,
                                                                   base_seed=base_seed, condition=name)]
    chosen: list = []
    while len(chosen) < count:
        chosen += [pool[i] for i in rng.permutation(len(pool))[: count - len(chosen)]]
    return chosen


Actor = Callable[[dict], np.ndarray]  # a ScanObservation Dict -> the command in [-1, 1]^2


def run_episode(spec, actor: Actor | None = None, beta: float = 1.0, rng: np.random.Generator | None = None,
                iteration: int = 0) -> Episode | None:
    """One episode of trial ``spec``: each step the expert (PID on GR) labels the scan observation, and its
    command is executed with probability ``beta`` (drawn per step from ``rng``), ``actor``'s otherwise
    (``actor`` None: always the expert's). None if the trial's lidar has another number of units or
    field of view than the default (module docstring)."""
    import controllers
    from experiments.runner.conditions import make_env

    env = make_env(spec)
    try:
        shadow = LastObservation(env)
        try:
            scan_env = ResampledScan(shadow, default_scan_shape(), LidarSpec().range_max, LidarSpec().full_circle)
        except ValueError:  # another number of units or field of view
            return None
        expert = controllers.make("pid")
        expert.bind(env)
        rng = rng if rng is not None else np.random.default_rng(spec.seed)
        options = {"start_offset": (spec.start_y, spec.start_yaw)}
        if spec.start_distance is not None:
            options["start_distance"] = spec.start_distance
        obs, info = scan_env.reset(seed=spec.seed, options=options)
        episode = Episode(seed=int(spec.seed), iteration=iteration)
        start, done = True, False
        while True:
            label, _ = expert.predict(shadow.last, episode_start=np.array([start]), deterministic=True)
            label = np.asarray(label, np.float64).reshape(2)
            episode.add_observation(obs, shadow.last, label)
            if done:
                break
            start = False
            action = label if actor is None or rng.random() < beta else np.asarray(actor(obs), np.float64).reshape(2)
            obs, reward, terminated, truncated, info = scan_env.step(action)
            episode.actions.append(np.asarray(action, np.float32))
            episode.rewards.append(float(reward))
            episode.terminations.append(bool(terminated))
            episode.truncations.append(bool(truncated))
            done = terminated or truncated
        episode.success = bool(info["is_success"])
        return episode
    finally:
        env.close()


# ------------------------------------------------------------------------------------------- Minari
@contextlib.contextmanager
def datasets_root(root: str | Path):
    """Minari's datasets folder (``MINARI_DATASETS_PATH``) set to ``root`` while inside, restored after:
    Minari writes and loads datasets by id under that folder."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def dataset_spaces() -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """The observation (`ScanObservation`'s) and action spaces of the default CartDock env."""
    import dock_env

    env = ScanObservation(gym.make(dock_env.ENV_ID, localizer=None))
    observation_space, action_space = env.observation_space, env.action_space
    env.close()
    assert isinstance(observation_space, gym.spaces.Dict) and isinstance(action_space, gym.spaces.Box)
    return observation_space, action_space


def write_dataset(root: str | Path, dataset_id: str, episodes: Sequence[Episode], description: str,
                  dataset=None):
    """Write ``episodes`` as Minari dataset ``dataset_id`` under ``root`` (arrow storage), or append them
    to ``dataset`` (a `minari.MinariDataset` this function returned before); returns the dataset."""
    import minari

    start = 0 if dataset is None else int(dataset.total_episodes)
    buffers = [e.buffer(start + i) for i, e in enumerate(episodes)]
    if dataset is not None:
        dataset.update_dataset_from_buffer(buffers)
        return dataset
    observation_space, action_space = dataset_spaces()
    with datasets_root(root), warnings.catch_warnings():
        for text in ("env_spec is None", "eval_env", "code_permalink", "author"):
            warnings.filterwarnings("ignore", message=f".*{text}.*", category=UserWarning)
        return minari.create_dataset_from_buffers(
            dataset_id, buffers, observation_space=observation_space, action_space=action_space,
            algorithm_name="GR + PID expert (gr/pid with the navigation prior), DAgger relabelling",
            description=description, data_format="arrow", requirements=["cartdock"])


def load_dataset(root: str | Path, dataset_id: str = DEFAULT_DATASET_ID):
    """``minari.load_dataset(dataset_id)`` from the datasets folder ``root``."""
    import minari

    with datasets_root(root):
        return minari.load_dataset(dataset_id)


def episode_arrays(episode_data) -> dict[str, np.ndarray]:
    """One Minari ``EpisodeData`` as the training arrays: observations t = 0..T-1 of each key and their
    labels (``infos["expert_action"]``)."""
    steps = len(episode_data.actions)
    out = {key: np.asarray(episode_data.observations[key][:steps], np.float32) for key in SCAN_OBSERVATION_KEYS}
    out["label"] = np.asarray(episode_data.infos["expert_action"][:steps], np.float32)
    return out
