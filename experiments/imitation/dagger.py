"""A scan policy by imitation (``cartdock imitate``): behaviour cloning of the GR + PID expert, then DAgger.

1. Demonstrations: ``demo_episodes`` episodes driven by the expert (`experiments.imitation.demos`),
   saved as a Minari dataset (``OUT/datasets/<dataset_id>``).
2. Behaviour cloning: the policy's mean action regresses the expert's command for each scan
   observation, ``bc_epochs`` passes of Adam over the data (mean squared error, minibatches of
   ``batch_size``).
3. DAgger (Ross et al., 2011), ``dagger_iterations`` rounds: ``dagger_episodes`` episodes in which
   each step the expert's command is executed with probability beta_i = ``dagger_beta`` ** i and the
   policy's otherwise; the expert labels every visited state; the episodes join the data set (and
   the Minari dataset) and the policy trains ``dagger_epochs`` more passes on all of it, at the
   learning rate ``learning_rate`` * ``lr_decay`` ** i.
4. Selection: each round's episodes measure the policy that drove them (the previous round's);
   a last round of ``check_episodes`` episodes at beta = 0 measures the final one (its episodes
   join the dataset, labelled, but are not trained on). The saved policy is the one that docked
   the largest share of the episodes it drove at beta <= `SELECT_MAX_BETA` (ties: the later; none
   measured so: the final one). The measuring episodes are training draws (seeds 1000 + ...), not
   the studies' trials. Without it a run's last policy was a lottery here: the share docked by
   successive rounds' policies went 34, 86, 57, 29, 88 % (one run, 100 episodes each).

The policy: a stable-baselines3 PPO ``MultiInputPolicy`` with the `controllers.scan_cnn.ScanCNN`
extractor, saved in the project's policy format (`controllers.policy_io.write_policy`, a JSON with
``features_extractor``), so ``controllers.make("ppo", path=OUT/model.zip)`` loads it as a
`controllers.scan_policy.ScanPolicyController` and ``cartdock learned --policy`` compares it. Only the
actor is trained (the value head stays as built: a PPO fine-tune would start from it).

Targets. The controller passes the policy's output r through the dead zone a = sign(r) max(|r| - w,
0) / (1 - w) (`controllers.learned.apply_deadzone`, w = ``deadzone``). The regression target of an
expert command a is its preimage nearest to zero, r = sign(a) (w + (1 - w) |a|) (0 for a = 0): the
policy reproduces the expert exactly where it regresses exactly, and a stop (a = 0) is any output
within +-w. The odometry is not normalised (m/s and rad/s are of order 1; commands are in [-1, 1]);
the ranges go through ScanCNN's log map. The policy observes an env with another beam count or
range through `controllers.scan_policy.ResampledScan` (``"scan_adapter": "resample"`` in its JSON),
as its demonstrations were collected.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from controllers.learned import apply_deadzone
from dock_env.scan_observation import SCAN_OBSERVATION_KEYS
from experiments.imitation.config import EXPERT, ImitateConfig
from experiments.imitation.demos import Episode, demo_specs, run_episode

IMITATE_OUTPUTS = ("model.zip", "model.json", "imitate.json", "datasets")
SELECT_MAX_BETA = 0.1  # a round measures its policy if the expert drove at most this share of its steps


# ------------------------------------------------------------------------------------------ targets
def deadzone_preimage(action, width: float) -> np.ndarray:
    """r = sign(a) (w + (1 - w) |a|): the output nearest zero that `apply_deadzone` maps to ``action``."""
    a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
    return np.where(a == 0.0, 0.0, np.sign(a) * (width + (1.0 - width) * np.abs(a)))


class Data:
    """The aggregated data set in memory: each `ScanObservation` key and the regression targets."""

    def __init__(self) -> None:
        self.parts: list[dict[str, np.ndarray]] = []

    def add(self, arrays: dict[str, np.ndarray]) -> None:
        self.parts.append(arrays)

    def add_episode(self, episode: Episode, width: float) -> None:
        arrays = {k: v[: episode.steps] for k, v in episode.arrays().items()}
        arrays["target"] = deadzone_preimage(arrays.pop("label"), width).astype(np.float32)
        self.add(arrays)

    def __len__(self) -> int:
        return sum(len(p["target"]) for p in self.parts)

    def stacked(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate([p[k] for p in self.parts]) for k in (*SCAN_OBSERVATION_KEYS, "target")}


# -------------------------------------------------------------------------------------------- model
def extractor_record(config: ImitateConfig) -> dict:
    from controllers.scan_cnn import extractor_record as record
    from dock_env.specs import LidarSpec

    return record(LidarSpec(), config.net_arch, -1.0, tuple(config.cnn_channels), config.cnn_hidden)


def build_model(config: ImitateConfig):
    """A PPO model with the ScanCNN policy of ``config`` on the default env's `ScanObservation` spaces."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import dock_env
    from controllers.scan_cnn import policy_kwargs
    from dock_env.scan_observation import ScanObservation

    env = ScanObservation(gym.make(dock_env.ENV_ID, localizer=None))
    model = PPO("MultiInputPolicy", env, policy_kwargs=policy_kwargs(extractor_record(config)), device="cpu",
                seed=config.seed, verbose=0, n_steps=64, batch_size=64)
    env.close()
    return model


def mean_action(policy, batch: dict):
    """The policy's deterministic (mean) action for a batch of torch observations, with its graph."""
    features = policy.extract_features(batch, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def make_actor(model, width: float):
    """The policy as `experiments.imitation.demos.Actor`: a ScanObservation Dict -> the dead-zoned command."""
    import torch

    def act(obs: dict) -> np.ndarray:
        batch = {k: torch.as_tensor(np.asarray(obs[k], np.float32)[None]) for k in SCAN_OBSERVATION_KEYS}
        with torch.no_grad():
            raw = mean_action(model.policy, batch).numpy()[0]
        return apply_deadzone(np.clip(raw, -1.0, 1.0), width)

    return act


def actor_optimizer(model, config: ImitateConfig):
    """Adam over the actor's parameters (extractor, policy layers, action head); the value head and the
    log std stay as built."""
    import torch

    parameters = [p for name, p in model.policy.named_parameters()
                  if not name.startswith(("value_net", "log_std", "mlp_extractor.value_net"))]
    return torch.optim.Adam(parameters, lr=config.learning_rate)


def fit(model, data: dict[str, np.ndarray], epochs: int, config: ImitateConfig, rng: np.random.Generator,
        validation: dict[str, np.ndarray] | None = None, progress=None, optimizer=None) -> list[dict]:
    """``epochs`` passes of ``optimizer`` (default: a new `actor_optimizer`; pass one to keep Adam's state
    across DAgger rounds) on the mean squared error of the policy's mean action to ``data["target"]``;
    one record per epoch (training loss, validation loss if ``validation``)."""
    import torch

    policy = model.policy
    policy.set_training_mode(True)
    optimizer = optimizer if optimizer is not None else actor_optimizer(model, config)
    tensors = {k: torch.as_tensor(v) for k, v in data.items()}
    n, history = len(tensors["target"]), []
    for _ in range(epochs):
        order = torch.as_tensor(rng.permutation(n))
        total = 0.0
        for start in range(0, n, config.batch_size):
            index = order[start:start + config.batch_size]
            batch = {k: tensors[k][index] for k in SCAN_OBSERVATION_KEYS}
            loss = torch.mean((mean_action(policy, batch) - tensors["target"][index]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(index)
        record = {"train_loss": total / n}
        if validation is not None and len(validation["target"]):
            record["validation_loss"] = evaluate_loss(model, validation)
        history.append(record)
        if progress is not None:
            progress(record)
    policy.set_training_mode(False)
    return history


def evaluate_loss(model, data: dict[str, np.ndarray], batch_size: int = 1024) -> float:
    """Mean squared error of the policy's mean action to ``data["target"]``."""
    import torch

    total, n = 0.0, len(data["target"])
    with torch.no_grad():
        for start in range(0, n, batch_size):
            batch = {k: torch.as_tensor(data[k][start:start + batch_size]) for k in SCAN_OBSERVATION_KEYS}
            out = mean_action(model.policy, batch)
            total += float(((out - torch.as_tensor(data["target"][start:start + batch_size])) ** 2).sum()) / 2
    return total / max(n, 1)


def policy_record(config: ImitateConfig, command: str | None) -> dict:
    """The policy JSON (`controllers.policy_io`) of an imitation run: the default env's specs."""
    from controllers.policy_io import FEATURES_VERSION
    from dock_env.specs import RobotSpec, TaskSpec

    robot, task = RobotSpec(), TaskSpec()
    return {"features_extractor": extractor_record(config), "algo": "ppo", "observation": "scan",
            "features_version": FEATURES_VERSION, "features": "ScanObservation: ranges, odometry, command",
            "deadzone": config.deadzone, "normalize": False, "scan_adapter": "resample", "her": False,
            "net_arch": list(config.net_arch),
            "task": {"stop_distance": task.stop_distance, "control_dt": task.control_dt},
            "robot": {"v_max": robot.v_max, "omega_max": robot.omega_max}, "belief": None, "residual": None,
            "residual_base": None, "trained_by": "imitation: behaviour cloning then DAgger of " + EXPERT,
            "imitate_config": _jsonable(asdict(config)), "command": command}


def _jsonable(record: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in record.items()}


# ---------------------------------------------------------------------------------------------- run
def previous_run(out: Path) -> list[str]:
    return [name for name in IMITATE_OUTPUTS if (out / name).exists()]


def imitate(config: ImitateConfig, out: str | Path, *, force: bool = False, progress: bool = True,
            export: str | Path | None = None, command: str | None = None, log=print) -> dict:
    """Run the three stages of the module docstring into ``out``; returns the training record (also
    written to ``out/imitate.json``). ``export``: also write the policy to EXPORT.zip / EXPORT.json."""
    import torch
    from tqdm import tqdm

    from controllers.policy_io import write_policy
    from experiments.imitation.demos import write_dataset
    from experiments.runner.files import write_json
    from experiments.runner.provenance import manifest

    if not isinstance(config, ImitateConfig):
        raise ValueError(f"config must be an ImitateConfig, got {type(config).__name__}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is a file, not a folder")
    found = previous_run(out)
    if found and not force:
        raise FileExistsError(f"{out} holds a previous imitation run ({', '.join(found)}); pass --force to replace it")
    for name in found:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(25,)))
    started = time.perf_counter()
    model = build_model(config)
    optimizer = actor_optimizer(model, config)
    stages: list[dict] = []
    record: dict = {"config": _jsonable(asdict(config)), "expert": EXPERT, "command": command, "stages": stages}
    description = ("CartDock-v2 episodes observed as ScanObservation (2 lidars x 800 ranges, odometry, last command), "
                   f"labelled by the expert {EXPERT} with the navigation prior (infos['expert_action']); trials "
                   f"from the sets {', '.join(config.sets)} (experiments.imitation.demos).")

    def episodes(count: int, iteration: int, beta: float, actor) -> list[Episode]:
        specs = demo_specs(config.sets, count, base_seed=1000 + 100 * config.seed + iteration, rng=rng)
        got: list[Episode] = []
        bar = tqdm(total=count, desc=f"episodes (iteration {iteration})", unit="ep", leave=False,
                   disable=not progress, dynamic_ncols=True)
        for spec in specs:
            episode = run_episode(spec, actor=actor, beta=beta, rng=rng, iteration=iteration)
            if episode is not None:
                got.append(episode)
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([e.success for e in got]) if got else 0:.2f}")
        bar.close()
        return got

    def epochs_bar(total: int, label: str):
        bar = tqdm(total=total, desc=label, unit="epoch", leave=False, disable=not progress, dynamic_ncols=True)

        def step(epoch: dict) -> None:
            bar.update(1)
            bar.set_postfix({k: f"{v:.4f}" for k, v in epoch.items()})

        return bar, step

    train, validation = Data(), Data()
    dataset = None
    snapshots: list[dict] = []  # the policy after each fit, and what its next round measured
    last_round = config.dagger_iterations + (1 if config.check_episodes else 0)
    for iteration in range(last_round + 1):
        stage_start = time.perf_counter()
        checking = iteration > config.dagger_iterations
        beta = 1.0 if iteration == 0 else 0.0 if checking else config.dagger_beta ** iteration
        actor = None if iteration == 0 else make_actor(model, config.deadzone)
        count = (config.demo_episodes if iteration == 0 else config.check_episodes if checking
                 else config.dagger_episodes)
        new = episodes(count, iteration, beta, actor)
        if not new:
            raise ValueError(f"ImitateConfig.sets {config.sets}: no episode with the default lidar was collected")
        if snapshots:
            snapshots[-1].update(measured_beta=beta, measured_success=float(np.mean([e.success for e in new])))
        if checking:
            dataset = write_dataset(out / "datasets", config.dataset_id, new, description, dataset)
            stages.append({"iteration": iteration, "beta": beta, "episodes": len(new), "check": True,
                           "steps": int(sum(e.steps for e in new)), "epochs": [],
                           "episode_success_rate": float(np.mean([e.success for e in new])),
                           "train_transitions": len(train), "collect_s": time.perf_counter() - stage_start})
            log(f"check: {len(new)} episodes driven by the final policy, "
                f"{100 * stages[-1]['episode_success_rate']:.0f} % docked")
            break
        for group in optimizer.param_groups:
            group["lr"] = config.learning_rate * config.lr_decay ** iteration
        every = max(round(1 / config.validation_share), 2) if config.validation_share > 0 else 0
        for k, episode in enumerate(new):  # every `every`-th episode is held out
            held_out = every > 0 and len(new) > 1 and (k + 1) % every == 0
            (validation if held_out else train).add_episode(episode, config.deadzone)
        collect_s = time.perf_counter() - stage_start
        dataset = write_dataset(out / "datasets", config.dataset_id, new, description, dataset)
        epochs = config.bc_epochs if iteration == 0 else config.dagger_epochs
        bar, step = epochs_bar(epochs, "behaviour cloning" if iteration == 0 else f"DAgger {iteration}")
        history = fit(model, train.stacked(), epochs, config, rng, validation.stacked() if validation.parts else None,
                      progress=step, optimizer=optimizer)
        bar.close()
        stage: dict[str, Any] = {"iteration": iteration, "beta": beta, "episodes": len(new),
                                 "steps": int(sum(e.steps for e in new)),
                                 "expert_executed_share": None if iteration == 0 else beta,
                                 "episode_success_rate": float(np.mean([e.success for e in new])),
                                 "train_transitions": len(train), "validation_transitions": len(validation),
                                 "epochs": history, "collect_s": collect_s,
                                 "fit_s": time.perf_counter() - stage_start - collect_s}
        stages.append(stage)
        snapshots.append({"after_iteration": iteration, "state": copy.deepcopy(model.policy.state_dict())})
        last = history[-1] if history else {}
        log(f"{'BC' if iteration == 0 else f'DAgger {iteration}'}: {len(new)} episodes "
            f"({stage['steps']} steps, executed {'expert' if iteration == 0 else f'beta={beta:.3f}'}, "
            f"{100 * stage['episode_success_rate']:.0f} % docked), data {len(train)} + {len(validation)} held out; "
            f"loss {last.get('train_loss', float('nan')):.4f}, "
            f"held out {last.get('validation_loss', float('nan')):.4f}; "
            f"{stage['collect_s']:.0f} s collecting, {stage['fit_s']:.0f} s fitting")
    assert dataset is not None
    measured = [s for s in snapshots if s.get("measured_beta", 1.0) <= SELECT_MAX_BETA]
    chosen = max(measured, key=lambda s: (s["measured_success"], s["after_iteration"])) if measured else snapshots[-1]
    model.policy.load_state_dict(chosen["state"])
    record["selection"] = {"chosen_after_iteration": chosen["after_iteration"], "max_beta": SELECT_MAX_BETA,
                           "measured": [{k: v for k, v in s.items() if k != "state"} for s in snapshots]}
    after = chosen["after_iteration"]
    log(f"saved the policy after {'BC' if after == 0 else f'DAgger {after}'}"
        + (f" ({100 * chosen['measured_success']:.0f} % docked at beta {chosen['measured_beta']:.3f})"
           if "measured_success" in chosen else ""))
    wall = time.perf_counter() - started
    transitions = int(dataset.total_steps)
    size = sum(p.stat().st_size for p in (out / "datasets").rglob("*") if p.is_file())
    record.update(wall_time_s=wall, dataset={"id": config.dataset_id, "root": str(out / "datasets"),
                                             "episodes": int(dataset.total_episodes), "transitions": transitions,
                                             "bytes": size},
                  gradient_steps=int(sum(math.ceil(s["train_transitions"] / config.batch_size) * len(s["epochs"])
                                         for s in stages)))
    env_steps = int(sum(s["steps"] for s in stages))  # the expert's and the learner's, collecting
    policy = {**policy_record(config, command),
              "training": {"command": command, "timesteps": env_steps, "wall_time_s": wall,
                           "steps_per_s": env_steps / wall, "dataset_transitions": transitions,
                           "dataset_bytes": size, "gradient_steps": record["gradient_steps"]}}
    write_policy(out / "model", model, policy)
    if export:
        write_policy(Path(export), model, policy)
    write_json(out / "imitate.json", manifest(**record))
    return record


def read_record(out: str | Path) -> dict:
    return json.loads((Path(out) / "imitate.json").read_text())
