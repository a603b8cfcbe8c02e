"""The ``--tune`` options of ``cartdock train`` and their command (`tune_sweep.run_tune`)."""

from __future__ import annotations

import argparse
import json

from experiments.training.config import TrainConfig

TUNE_OPTIONS = ("space", "jobs", "address", "metric")  # meaningful with --tune only
JOBS = 2


def add_tune_arguments(parser: argparse.ArgumentParser) -> None:
    from experiments.training.tune_sweep import RANK_METRICS

    group = parser.add_argument_group(
        "training sweeps (Ray Tune; pip install -e '.[ray]')",
        "--tune trains one policy per trial of the search space, the options above giving every\n"
        "trial's base config; DIR gets tune_trials.csv, best_policy.zip/.json, tune.json and tune/\n"
        "(Tune's experiment: re-running the same command resumes it)")
    group.add_argument("--tune", action="store_true", help="run a Ray Tune sweep over --space instead of one training")
    group.add_argument("--space", default=None, metavar="FILE",
                       help="search space, JSON or YAML: TrainConfig fields -> a value, a list (grid) or "
                            "{choice|uniform|loguniform|randint: [...]}, and samples: N (format: "
                            "experiments/training/tune_space.py; default: seeds 0-1 x 3 draws of learning_rate, "
                            "gamma, net_arch)")
    group.add_argument("--jobs", type=int, default=None, help=f"trials run at once, one CPU each (default: {JOBS})")
    group.add_argument("--address", default=None, metavar="ADDR",
                       help="an existing Ray cluster (HOST:6379); without it a local Ray of --jobs CPUs is started")
    group.add_argument("--metric", default=None, choices=RANK_METRICS,
                       help=f"what ranks the trials (their last evaluation; default: {RANK_METRICS[0]}); the other "
                            "breaks ties")


def check_tune_options(args: argparse.Namespace) -> None:
    """ValueError for --tune options without --tune, or options --tune does not take."""
    if args.tune:
        if args.export or args.throughput:
            raise ValueError("--export and --throughput do not go with --tune (the sweep writes DIR/best_policy.*)")
        if args.jobs is not None and args.jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
        return
    given = [f"--{name}" for name in TUNE_OPTIONS if getattr(args, name) not in (None, False)]
    if given:
        raise ValueError(f"{', '.join(given)}: only with --tune")


def main_tune(args: argparse.Namespace, base: TrainConfig) -> int:
    """``cartdock train --tune``."""
    from experiments.training.tune_space import DEFAULT_SPACE, load_space, space_from_dict
    from experiments.training.tune_sweep import RANK_METRICS, TRIALS_TABLE, run_tune

    space = load_space(args.space, base) if args.space else space_from_dict(DEFAULT_SPACE, base)
    jobs, metric = args.jobs or JOBS, args.metric or RANK_METRICS[0]
    print(f"tune: {space.n_trials()} trials of {base.timesteps} steps, {jobs} at a time; space "
          f"{json.dumps(space.record())}")
    record = run_tune(args.out, base, space, jobs=jobs, address=args.address, metric=metric, force=args.force)
    print(f"{record['finished']} of {record['trials']} trials finished ({record['errors']} errors) in "
          f"{record['wall_time_this_run_s']:.0f} s")
    best = record.get("best")
    if best:
        values = ", ".join(f"{k}={best[k]}" for k in space.names)
        print(f"best: {best['trial_id']} ({values}): {metric} {best[metric]:.3f} at "
              f"{best['eval_timesteps']} steps")
        print(f"wrote {args.out}/best_policy.zip, best_policy.json, {TRIALS_TABLE}, tune.json, tune/")
    else:
        print(f"no trial finished; wrote {args.out}/{TRIALS_TABLE}, tune.json, tune/")
    return 0 if best else 1
