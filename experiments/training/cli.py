"""``cartdock train``: one option per `TrainConfig` field, plus --out, --force, --no-progress, --export
and --throughput."""

from __future__ import annotations

import argparse
from dataclasses import asdict, fields
from pathlib import Path

import gymnasium as gym

from controllers.policy_io import ALGOS
from dock_env.env import OBSERVATION_MODES
from experiments.runner.files import write_json
from experiments.runner.provenance import manifest
from experiments.studies.base import comma_tuple
from experiments.training.config import FEATURE_NETWORKS, TrainConfig
from experiments.training.run import train
from experiments.training.throughput import measure_throughput
from experiments.training.tune_cli import add_tune_arguments, check_tune_options, main_tune

_HELP = {
    "algo": "stable-baselines3 algorithm",
    "env_id": "the CartDock version trained on (its reward; CartDock-v2: accuracy, smoothness, timeout)",
    "reward": "comma-separated RewardSpec overrides FIELD=VALUE, e.g. time_penalty=0.03,accuracy_bonus=5",
    "randomize": "comma-separated per-episode ranges TARGET.FIELD=LOW:HIGH (targets robot, lidar, episode, task), e.g. "
                 "task.control_dt=0.1:0.2 (the control period, in 20 ms physics steps; the policy then sees it and "
                 "binds across the range), episode.latency=0:0.155, "
                 "robot.motor_lag=0.02:0.2,robot.odom_scale_sigma=0:0.04 (experiments/training/randomization.py)",
    "belief": "the belief stage the policy's features come from: raw, or a filter (ekf, ukf, ekf_scale, ukf_scale)",
    "residual": "b_v,b_omega: a residual policy, PID's command plus a correction bounded by these (action units)",
    "residual_base": "comma-separated PIDParams overrides FIELD=VALUE of the residual policy's PID, e.g. "
                     "v_max=0.4,slow_distance=0.25 (controllers/pid.py)",
    "timesteps": "total training env steps (with --throughput: steps per timed run)",
    "seed": "seed of the model, the training envs and (+10000) the evaluation env",
    "n_envs": "training envs stepped together",
    "vec_env": "dummy (all envs in this process) or subproc (one process per env)",
    "scenarios": "comma-separated training scenarios (the curriculum starts with the first)",
    "eval_scenarios": "comma-separated scenarios of the evaluation during training",
    "localizer": "oracle (fast; noise below) or gr/cl (slow: a scan per step)",
    "oracle_sigma_xy": "m, oracle estimate noise in x and y",
    "oracle_sigma_yaw_deg": "deg, oracle estimate noise in yaw",
    "oracle_dropout": "share of steps without an oracle estimate",
    "lidar_range_sigma": "m, lidar range noise (matters for gr/cl)",
    "lidar_dropout": "share of lidar beams without a return (matters for gr/cl)",
    "start_y_max": "m, largest lateral start offset",
    "start_yaw_max_deg": "deg, largest yaw start offset",
    "curriculum": "widen start offsets, shrink the success tolerance and unlock scenarios over the first "
                  "curriculum_fraction of training",
    "curriculum_fraction": "share of the timesteps the curriculum lasts",
    "curriculum_start": "share of the full start-offset range drawn at the start of the curriculum",
    "distance_start": "m, the closest start distance (robot centre to the mouth) early in the curriculum",
    "tolerance_start": "success tolerance multiplier at the start of the curriculum",
    "tolerance_end": "success tolerance multiplier once the curriculum is done (evaluation: 1)",
    "her": "HerReplayBuffer (needs --algo sac --obs goal)",
    "normalize": "VecNormalize observations",
    "deadzone": "action dead zone width (stop = outputs within it)",
    "net_arch": "comma-separated hidden layer sizes of the policy (and value) network",
    "features": "policy input network: mlp, or cnn1d (a 1-D CNN over the ranges of ScanObservation, with "
                "odometry and the last command; needs --obs scan --algo ppo; controllers/scan_cnn.py)",
    "cnn_channels": "cnn1d: comma-separated output channels of the conv layers (the first strides 4, the others 2)",
    "cnn_hidden": "cnn1d: width of the layer after the convolutions",
    "learning_rate": "initial learning rate",
    "lr_schedule": "linear (decay to 0) or constant",
    "gamma": "discount factor",
    "n_steps": "PPO: steps per env per rollout",
    "batch_size": "PPO: minibatch size",
    "n_epochs": "PPO: epochs per rollout",
    "gae_lambda": "PPO: GAE lambda",
    "ent_coef": "PPO: entropy coefficient",
    "clip_range": "PPO: clip range",
    "log_std_init": "PPO: initial log standard deviation of the actions",
    "buffer_size": "SAC: replay buffer size",
    "learning_starts": "SAC: steps before learning starts",
    "sac_batch_size": "SAC: minibatch size",
    "train_freq": "SAC: env steps between updates",
    "gradient_steps": "SAC: gradient steps per update",
    "eval_freq": "timesteps between evaluations (0: off; default: a tenth of --timesteps, about 10 evaluations)",
    "eval_episodes": "episodes per evaluation",
    "checkpoint_freq": "timesteps between checkpoints (0: off)",
    "torch_threads": "torch CPU threads",
}


def _observation_help(env_id: str) -> str:
    """The --obs help, with the length of ``env_id``'s estimate observation read from the env."""
    env = gym.make(env_id, observation="estimate", localizer=None)
    shape = env.observation_space.shape
    assert shape is not None  # the estimate observation is a Box
    size = shape[0]
    env.close()
    return f"env observation mode: estimate ({size} floats in {env_id}), scan (lidar ranges) or goal (Dict, for HER)"


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per TrainConfig field (``--obs`` for ``observation``), plus --out, --force,
    --no-progress, --export and --throughput (and the --tune group)."""
    parser.add_argument("--out", required=True,
                        help="output directory: model.zip, model.json, train.json, logs/ (progress.csv, and "
                             "TensorBoard event files with the tensorboard extra installed), eval/, best/, "
                             "checkpoints/; one that holds a previous run's is refused unless --force")
    parser.add_argument("--force", action="store_true",
                        help="delete a previous run's outputs in --out first (only those files and folders); "
                             "with --tune: delete the sweep already in --out and start over (needed when it "
                             "holds another one)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (on stderr) while training")
    parser.add_argument("--export", default=None, metavar="STEM",
                        help="also write the policy to STEM.zip and STEM.json, e.g. "
                             "controllers/policies/ppo_cartdock")
    parser.add_argument("--throughput", type=int, default=0, metavar="REPEATS",
                        help="instead of training, time REPEATS short runs of --timesteps steps; "
                             "writes OUT/throughput.json")
    defaults = TrainConfig()
    for f in fields(TrainConfig):
        default = getattr(defaults, f.name)
        flag = "--obs" if f.name == "observation" else "--" + f.name.replace("_", "-")
        kwargs = {"dest": f.name, "default": default, "help": _HELP.get(f.name, "")}
        if f.name == "algo":
            kwargs["choices"] = ALGOS
        elif f.name == "observation":
            kwargs["choices"] = OBSERVATION_MODES
            kwargs["help"] = _observation_help(defaults.env_id)
        elif f.name == "features":
            kwargs["choices"] = FEATURE_NETWORKS
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
        elif isinstance(default, tuple):
            kind = {"net_arch": int, "cnn_channels": int, "residual": float}.get(f.name, str)
            parser.add_argument(flag, type=comma_tuple(kind), **kwargs)
        else:  # a None default: eval_freq, an int
            parser.add_argument(flag, type=int if default is None else type(default), **kwargs)
    add_tune_arguments(parser)
    parser.epilog = ("The shipped policy: see controllers/policies/README.md for its exact command.")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})


def main_train(args: argparse.Namespace) -> int:
    """``cartdock train``."""
    import torch

    check_tune_options(args)
    config = config_from_args(args)
    if args.tune:
        return main_tune(args, config)  # each trial sets its own torch threads, in its worker
    torch.set_num_threads(config.torch_threads)  # this process is the command's own
    if args.throughput:
        record = measure_throughput(config, timesteps=config.timesteps, repeats=args.throughput)
        write_json(Path(args.out) / "throughput.json", manifest(**record, config=asdict(config)))
        print(f"{config.algo}: median {record['train_steps_per_s_median']:.0f} training env steps/s over "
              f"{args.throughput} runs of {config.timesteps} steps ({record['train_steps_per_s']}); "
              f"env alone {record['env_steps_per_s_median']:.0f} steps/s")
        return 0
    record = train(config, args.out, export=args.export, force=args.force, progress=not args.no_progress)
    success = record["final_eval_success_rate"]
    print(f"trained {record['timesteps']} steps in {record['wall_time_s']:.0f} s "
          f"({record['steps_per_s']:.0f} steps/s; evaluations {record['eval_time_s']:.0f} s of it); "
          "last evaluation success rate: "
          f"{'-' if success is None else f'{100 * success:.0f} %'}")
    best = Path(args.out) / "best" / "best_model.zip"
    print(f"wrote {args.out}/model.zip, model.json" + (", model.vecnormalize.pkl" if config.normalize else "")
          + (", best/best_model.zip (the best evaluation's policy)" if best.is_file() else "")
          + (f"; exported {args.export}.zip" if args.export else ""))
    return 0
