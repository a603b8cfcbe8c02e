"""The ``cartdock`` command line: ``cartdock --help`` lists the commands, ``cartdock CMD --help``
their options.

Errors in the input (a ValueError, or a missing, misplaced or clashing file or folder) print one
line ``cartdock: error: ...`` and exit with 2 (``--traceback`` shows the traceback instead).
SIGINT (Ctrl-C) stops a study, keeping every finished trial: it prints ``N/M trials saved in DIR;
re-run the same command to resume`` and exits with 130.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import dock_env
from controllers.policy_io import ALGOS
from dock_env.lidar_presets import LIDAR_PRESETS, lidar_preset


def _demo(args: argparse.Namespace) -> int:
    from experiments.demo import run_demo

    summary = run_demo(args.out, scenario=args.scenario, localizer=args.localizer, seed=args.seed,
                       start_offset=(args.start_y_mm / 1000, math.radians(args.start_yaw_deg)))
    verdict = "docked" if summary["success"] else "FAILED"
    print(f"{verdict} in {summary['steps']} steps: x_err {summary['x_err_mm']:+.1f} mm, "
          f"y_err {summary['y_err_mm']:+.1f} mm, yaw_err {summary['yaw_err_deg']:+.2f} deg")
    print(f"wrote {args.out}/demo.png, demo.gif, demo.json")
    return 0 if summary["success"] else 1


def _needs_rosbags(command: str) -> None:
    """ValueError with the install hint when the optional ``rosbags`` package is missing."""
    import importlib.util

    if importlib.util.find_spec("rosbags") is None:
        raise ValueError(f"cartdock {command} needs the rosbags package: pip install 'cartdock[ros]'")


def _record(args: argparse.Namespace) -> int:
    _needs_rosbags("record")
    from experiments.ros.record import record

    summary = record(args.out, scenario=args.scenario, localizer=args.localizer, controller=args.controller,
                     episodes=args.episodes, seed=args.seed)
    docked = sum(run["success"] for run in summary["episodes"])
    print(f"recorded {len(summary['episodes'])} episodes ({docked} docked, {summary['steps']} steps, "
          f"{summary['messages']} messages, {summary['bytes'] / 1e6:.1f} MB) in {summary['wall_s']:.1f} s")
    print(f"wrote {args.out}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    _needs_rosbags("replay")
    from experiments.ros.replay import replay

    topics = [t for t in args.scan_topics.split(",") if t] if args.scan_topics else None
    noise = lidar_preset(args.lidar_noise) if args.lidar_noise else None
    summary = replay(args.bag, args.out, localizer=args.localizer, filter=args.filter, scan_topics=topics,
                     frame=args.frame, extrinsics=args.extrinsic, deskew=not args.no_deskew, odom_topic=args.odom,
                     lidar=noise)
    print(f"replayed {summary['scans']} scans from {', '.join(summary['scan_topics'])}: {summary['estimates']} "
          f"estimates, {summary['beliefs']} beliefs, {summary['scans_per_s']:.0f} scans/s")
    print(f"wrote {args.out}/: estimates.csv, {'beliefs.csv, ' if summary['beliefs'] else ''}replay.png, "
          "replay.json, bag/")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _localizer_name(text: str) -> str:
    """A registered localizer name (the table is read when the command line is parsed)."""
    names = dock_env.localizer_names()
    if text not in names:
        raise argparse.ArgumentTypeError(f"unknown localizer {text!r}; valid: {', '.join(names)}")
    return text


def _controller_label(text: str) -> str:
    """A registered controller name with an optional belief filter, NAME[+FILTER]."""
    import controllers

    try:
        controllers.parse_label(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def _paper(args: argparse.Namespace) -> int:
    from experiments import stats
    from experiments.paper import run_paper

    _start_study(args)
    summary = run_paper(args.out, reps=args.reps, jobs=args.jobs, localizers=args.localizer,
                        controllers=args.controller, base_seed=args.seed, quick=args.quick,
                        progress=not args.no_progress, backend=args.backend, address=args.address)
    print(stats.format_comparison(summary))
    print("\n" + _study_closing(args))
    return 0


def _table_study(args: argparse.Namespace, run, format_table) -> int:
    """A study whose ``run(out, reps=, jobs=, base_seed=, quick=, progress=)`` returns a table: run it,
    print the table and what it wrote."""
    _start_study(args)
    where = {"backend": args.backend, "address": args.address} if hasattr(args, "backend") else {}
    table = run(args.out, reps=args.reps, jobs=args.jobs, base_seed=args.seed, quick=args.quick,
                progress=not args.no_progress, **where)
    print(format_table(table))
    print("\n" + _study_closing(args))
    return 0


def _filters(args: argparse.Namespace) -> int:
    from experiments.filter_study import format_filter_table
    from experiments.paper import run_filters

    return _table_study(args, run_filters, format_filter_table)


def _realism(args: argparse.Namespace) -> int:
    from experiments.realism_study import format_realism_table, run_realism

    return _table_study(args, run_realism, format_realism_table)


def _sensitivity(args: argparse.Namespace) -> int:
    from experiments.io import SENSITIVITY_JSON
    from experiments.sensitivity_study import format_success_grid, run_sensitivity

    _start_study(args)
    table = run_sensitivity(args.out, reps=args.reps, jobs=args.jobs, base_seed=args.seed, quick=args.quick,
                            progress=not args.no_progress, backend=args.backend, address=args.address, axes=args.axis,
                            localizers=args.localizer)
    print(format_success_grid(table))
    print("\n" + _study_closing(args, json.loads((Path(args.out) / SENSITIVITY_JSON).read_text())))
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from experiments.envelope import envelope_markdown
    from experiments.sweep import DEFAULT_GRID, QUICK_GRID, load_grid, run_sweep

    if args.grid and args.quick:
        raise ValueError("--grid and --quick exclude each other (--quick is the grid experiments/grids/quick.json)")
    grid = load_grid(args.grid or (QUICK_GRID if args.quick else DEFAULT_GRID))
    _start_study(args)
    summary = run_sweep(args.out, grid, args.jobs, progress=not args.no_progress, backend=args.backend,
                        address=args.address)
    print(envelope_markdown(summary))
    print(_study_closing(args, summary))
    return 0


def _robustness(args: argparse.Namespace) -> int:
    from experiments.robustness_cli import run_command

    return run_command(args)


def _report(args: argparse.Namespace) -> int:
    from experiments.report import write_report

    print(f"wrote {write_report(args.dir)}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from experiments.bench import format_bench, run_bench

    if args.sweep:
        from experiments.io import manifest, write_json
        from experiments.sweep_bench import bench_sweep, format_sweep_bench

        result = bench_sweep(n_trials=12 if args.quick else 32)
        write_json(Path(args.out) / "bench_sweep.json", manifest(quick=args.quick, sweep=result))
        print(format_sweep_bench(result))
        print(f"wrote {args.out}/bench_sweep.json")
        return 0
    print(format_bench(run_bench(args.out, quick=args.quick)))
    print(f"wrote {args.out}/bench.json")
    return 0


def _train(args: argparse.Namespace) -> int:
    from experiments.training import main_train

    return main_train(args)


def _learned(args: argparse.Namespace) -> int:
    from experiments.learned import TRIAL_SETS, run_learned

    _start_study(args)
    run_learned(args.out, algo=args.algo, path=args.policy, localizers=args.localizer or ["oracle", "gr"],
                reps=args.reps, jobs=args.jobs, base_seed=args.seed, quick=args.quick, progress=not args.no_progress,
                sets=args.set or list(TRIAL_SETS))
    print((Path(args.out) / "learned.md").read_text())
    print(_study_closing(args))
    return 0


def _start_study(args: argparse.Namespace) -> None:
    from experiments.io import clear_results

    if args.force:
        removed = clear_results(args.out)
        if removed:
            print(f"--force: deleted {removed} result files from {args.out}", file=sys.stderr)


def _study_closing(args: argparse.Namespace, summary: dict | None = None) -> str:
    """What the run did and wrote, from ``summary`` (default: the summary it wrote; any condition:
    all carry the run's times)."""
    from experiments.io import written_outputs

    if summary is None:
        summary = json.loads(sorted(Path(args.out).glob("summary*.json"))[0].read_text())
    n, k = summary["study_trials"], summary["trials_run_this_run"]
    total = (f"; {summary['wall_time_s']:.1f} s over the {summary['runs']} runs of this study"
             if summary["runs"] > 1 else "")
    backend = getattr(args, "backend", "local")
    where = f"{args.jobs} jobs" + ("" if backend == "local" else f", {backend} backend")
    return (f"ran {k} of {n} trials in {summary['wall_time_this_run_s']:.1f} s ({n - k} already saved; "
            f"{where}){total}\nwrote {args.out}/: {', '.join(written_outputs(args.out))}")


DESCRIPTION = """\
CartDock: a factory robot docks under a passive cart from 2D lidar scans (a pymunk
simulation of Chinchilla et al., RA-L 2025). Runs the paper's study (GR vs CL localization),
an EKF/UKF filter study, a learned policy against PID, benchmarks and reports."""
EPILOG = """what each command writes (DIR is its --out):
  paper      DIR/ with, for the paper's 72 trials (4 scenarios x 3 starts x 3 repetitions,
             GR and CL with PID):
{study_files}
  filters    the same files (summary_hard.json, figures_hard/: the harder set) and filters.csv
  learned    the same files and learned.json, learned.md, learned.csv, figures_learned/
  realism    the same files per realism profile (summary_profile-<name>.json) and realism.csv,
             figures/realism_success.png, figures/realism_errors.png
  sensitivity  trials files, sensitivity.csv, .md, .json (claims, the paper region) and
             figures/sensitivity_*.png (success and max |x| against each assumption, claims, grid)
  sweep      the same files for a grid of starts and methods, envelope.json, envelope.md and
             figures/envelope_*.png (success maps over y and yaw, success vs distance, error maps)
  robustness DIR/robustness.json, robustness.md, robustness_failures.csv, figures/robustness_success.png,
             report.html and the trial files: families of hard trials (experiments/robustness.py) x methods
  train      DIR/model.zip, model.json, train.json, logs/, eval/, best/, checkpoints/
             (--tune: DIR/tune_trials.csv, best_policy.zip/.json, tune.json, tune/)
  bench      DIR/bench.json (--sweep: DIR/bench_sweep.json, local pool vs Ray)
  report     DIR/report.html and DIR/report.md, rebuilt from the folder's results
  demo       DIR/demo.png, demo.gif, demo.json
  record     BAG/, a ROS 2 bag (MCAP): scans, odometry, TF, estimates, beliefs, commands
  replay     DIR/estimates.csv, beliefs.csv, replay.png, replay.json and bag/ (the input plus /replay/*)

paper, filters, learned, realism, sensitivity, sweep and robustness resume: re-running the same command
skips the trials saved in DIR (Ctrl-C keeps them); a DIR made with other settings is refused unless --force
starts it over.

examples:
  cartdock paper --out results/paper          # the study on its defaults (as `make run`)
  cartdock paper --out results/quick --quick  # 16 trials, a minute
  cartdock report results/paper
  cartdock paper --help

exit status: 0 done, 1 the demo did not dock, 2 bad input, 130 interrupted"""


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the epilog's layout; appends "(default: X)" to every option with a meaningful default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text, default = action.help or "", action.default
        hidden = default is None or default is False or default == [] or default == argparse.SUPPRESS
        if hidden or not action.option_strings or "%(default)" in text or "(default:" in text:
            return text
        if isinstance(default, tuple):
            default = ",".join(map(str, default))
        return f"{text} (default: {str(default).replace('%', '%%')})"


def _add_study_arguments(parser: argparse.ArgumentParser, out: str) -> None:
    parser.add_argument("--out", default=out, metavar="DIR",
                        help="results folder: created if missing; a re-run resumes the trials saved there")
    parser.add_argument("--reps", type=_positive_int, default=3, help="repetitions per start pose (paper: 3)")
    parser.add_argument("--jobs", type=_positive_int, default=2, help="parallel worker processes")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the per-trial SeedSequence")
    parser.add_argument("--quick", action="store_true",
                        help="one start pose and fewer repetitions (a smoke test; CI)")
    _add_run_arguments(parser, "a study made with other settings")


def _add_run_arguments(parser: argparse.ArgumentParser, other: str) -> None:
    """--no-progress and --force of a resumable command; ``other``: what a refused DIR holds."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (on stderr) while trials run")
    parser.add_argument("--force", action="store_true",
                        help=f"delete the results already in DIR and run every trial again (needed when DIR "
                             f"holds {other})")


def _add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    from experiments.backends import BACKENDS

    parser.add_argument("--backend", default="local", choices=BACKENDS,
                        help="where trials run: local worker processes, or Ray tasks (pip install -e '.[ray]'); "
                             "the rows are the same")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="with --backend ray: an existing Ray cluster (HOST:6379, as `ray start --head` "
                             "prints); without it a local Ray instance of --jobs CPUs is started")


# Help for the options defined without one, per command (the tables above them stay as they are).
_OPTION_HELP = {
    "demo": {"out": "writes DIR/demo.png, demo.gif, demo.json",
             "scenario": "scenario (paper Fig. 1/9; random: a seeded cluttered scene)",
             "localizer": "localizer (oracle: the truth plus noise)",
             "seed": "episode seed (scene, sensor noise, odometry drift)",
             "start_y_mm": "lateral start offset, mm", "start_yaw_deg": "yaw start offset, degrees"},
    "learned": {"algo": "the learned policy's algorithm"},
}


def _epilog() -> str:
    from experiments.io import OUTPUTS

    files = "\n".join(f"             {pattern.split('/')[0] + ('/' if '/' in pattern else ''):17s} {what}"
                      for pattern, what in OUTPUTS[:8])
    return EPILOG.format(study_files=files)


def _describe(sub: argparse._SubParsersAction) -> None:
    """Every command: its help line as description, defaults shown, help for every option."""
    for choice in sub._choices_actions:
        parser = sub.choices[choice.dest]
        parser.formatter_class = _HelpFormatter
        summary = choice.help or ""
        parser.description = parser.description or summary[:1].upper() + summary[1:] + "."
        for action in parser._actions:
            text = _OPTION_HELP.get(choice.dest, {}).get(action.dest)
            if text and not action.help:
                action.help = text
            if action.dest == "out" and action.metavar is None:
                action.metavar = "DIR"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cartdock", description=DESCRIPTION, epilog=_epilog(),
                                     formatter_class=_HelpFormatter)
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, show the full traceback instead of one line")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands (cartdock COMMAND --help for its options)")
    demo = sub.add_parser("demo", help="one docking episode written as PNG + GIF")
    demo.add_argument("--out", default="results/demo")
    demo.add_argument("--scenario", default="DC", choices=dock_env.SCENARIOS)
    demo.add_argument("--localizer", default="oracle", type=_localizer_name,
                      help="a registered localizer name (default: oracle)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--start-y-mm", type=float, default=50.0)
    demo.add_argument("--start-yaw-deg", type=float, default=10.0)
    demo.set_defaults(func=_demo)

    paper = sub.add_parser("paper", help="the paper's 72-trial study for GR and CL, statistics, figures, report")
    _add_study_arguments(paper, "results/paper")
    _add_backend_arguments(paper)
    paper.add_argument("--localizer", action="append", default=[], type=_localizer_name, metavar="NAME",
                       help="an extra localizer (repeatable; any registered name, e.g. gr_faithful, oracle); "
                            "GR and CL always run")
    paper.add_argument("--controller", action="append", default=[], type=_controller_label, metavar="NAME[+FILTER]",
                       help="an extra controller (repeatable; e.g. pid+ekf, pid+ukf, ppo, ppo+ekf); PID always runs")
    paper.set_defaults(func=_paper)

    filters = sub.add_parser("filters", help="raw vs EKF/UKF-filtered estimates, paper protocol and a harder set")
    _add_study_arguments(filters, "results/filters")
    _add_backend_arguments(filters)
    filters.set_defaults(func=_filters)

    realism = sub.add_parser("realism", help="each sensing and timing effect alone and all together, for GR, the "
                                             "paper's GR and CL with raw, EKF, UKF and scale-UKF beliefs, "
                                             "with and without de-skew")
    _add_study_arguments(realism, "results/realism")
    realism.set_defaults(func=_realism)

    sensitivity = sub.add_parser("sensitivity", help="each sensor, geometry and timing assumption alone, then two "
                                                     "jointly: where the paper's GR/CL numbers hold")
    _add_study_arguments(sensitivity, "results/sensitivity")
    _add_backend_arguments(sensitivity)
    sensitivity.add_argument("--axis", action="append", default=[], metavar="NAME",
                             help="run only this assumption (repeatable; experiments.sensitivity_axes.AXES)")
    sensitivity.add_argument("--localizer", action="append", default=[], type=_localizer_name, metavar="NAME",
                             help="an extra localizer (repeatable; any registered name); GR, the paper's GR and CL "
                                  "always run")
    sensitivity.set_defaults(func=_sensitivity)

    sweep = sub.add_parser("sweep", help="a grid of start offsets, distances, scenarios and methods: the docking "
                                         "envelope")
    sweep.add_argument("--out", default="results/sweep", metavar="DIR",
                       help="results folder: created if missing; a re-run resumes the trials saved there")
    sweep.add_argument("--grid", default=None, metavar="FILE",
                       help="a grid file, .json or .yaml (keys: experiments/sweep.py; default: "
                            "experiments/grids/envelope.json, 1,260 trials)")
    sweep.add_argument("--quick", action="store_true", help="the 12-trial grid experiments/grids/quick.json (CI)")
    sweep.add_argument("--jobs", type=_positive_int, default=2, help="parallel workers (local processes or Ray CPUs)")
    _add_run_arguments(sweep, "a sweep of another grid")
    _add_backend_arguments(sweep)
    sweep.set_defaults(func=_sweep)

    from experiments.robustness_cli import add_parser as add_robustness
    from experiments.training import add_train_arguments

    add_robustness(sub).set_defaults(func=_robustness)

    train = sub.add_parser("train", help="train a stable-baselines3 docking policy (PPO or SAC)")
    add_train_arguments(train)
    train.set_defaults(func=_train)

    learned = sub.add_parser("learned", help="a learned policy vs PID (raw, EKF) on the paper and the harder set")
    _add_study_arguments(learned, "results/learned")
    learned.add_argument("--algo", default="ppo", choices=ALGOS, help="the learned policy's algorithm (default: ppo)")
    learned.add_argument("--policy", default=None, help="a saved model zip (default: the shipped policy)")
    learned.add_argument("--localizer", action="append", default=[], type=_localizer_name, metavar="NAME",
                         help="localizers to run (repeatable; default: oracle and gr)")
    learned.add_argument("--set", action="append", default=[], choices=("paper", "hard", "worn"), metavar="NAME",
                         help="a trial set: paper, hard, worn (repeatable; default: all)")
    learned.set_defaults(func=_learned)

    rep = sub.add_parser("report", help="one self-contained HTML report of a results folder")
    rep.add_argument("dir", metavar="DIR", help="a results folder (of paper, filters or learned); "
                                                "writes DIR/report.html and DIR/report.md")
    rep.set_defaults(func=_report)

    bench = sub.add_parser("bench", help="env steps/s and localizer ms per scan, beside references")
    bench.add_argument("--out", default="results/bench", help="writes DIR/bench.json")
    bench.add_argument("--quick", action="store_true", help="fewer steps and repeats (a smoke test)")
    bench.add_argument("--sweep", action="store_true",
                       help="instead: sweep trials/s on the local pool and on Ray (2 workers each) and Ray's "
                            "start-up cost; writes DIR/bench_sweep.json")
    bench.set_defaults(func=_bench)

    record = sub.add_parser("record", help="record simulated episodes as a ROS 2 bag (MCAP)")
    record.add_argument("--out", required=True, metavar="BAG", help="the bag directory to write (must not exist)")
    record.add_argument("--scenario", default="SC", choices=dock_env.SCENARIOS, help="scenario")
    record.add_argument("--localizer", default="gr", type=_localizer_name, help="a registered localizer name")
    record.add_argument("--controller", default="pid", type=_controller_label, metavar="NAME[+FILTER]",
                        help="the controller, e.g. pid, pid+ekf, ppo")
    record.add_argument("--episodes", type=_positive_int, default=1,
                        help="episodes, the paper's three start poses in turn")
    record.add_argument("--seed", type=int, default=0, help="base seed (episodes are seeded as in cartdock paper)")
    record.set_defaults(func=_record)

    replay = sub.add_parser("replay", help="localize the laser scans of any ROS 1/2 bag offline")
    replay.add_argument("bag", metavar="BAG", help="a ROS 2 bag directory (sqlite3 or MCAP) or a ROS 1 .bag file")
    replay.add_argument("--out", required=True, metavar="DIR", help="results folder")
    replay.add_argument("--localizer", default="gr", type=_localizer_name, help="a registered scan localizer")
    replay.add_argument("--filter", default=None, choices=("ekf", "ukf"), help="belief filter (default: raw belief)")
    replay.add_argument("--scan-topics", default=None, metavar="T1,T2",
                        help="LaserScan topics to merge (default: every LaserScan topic)")
    replay.add_argument("--frame", default="base_link", help="the robot frame the scans are merged into")
    replay.add_argument("--extrinsic", action="append", default=[], metavar="FRAME=x,y,yaw",
                        help="a laser frame's pose in --frame (m, m, rad), instead of /tf_static (repeatable)")
    replay.add_argument("--odom", default="/odom", metavar="TOPIC", help="nav_msgs/Odometry topic")
    replay.add_argument("--no-deskew", action="store_true", help="do not de-skew rotating scans by odometry")
    replay.add_argument("--lidar-noise", default=None, metavar="PRESET", choices=sorted(LIDAR_PRESETS),
                        help="the units' range noise, dropout and incidence limit, which a LaserScan does not carry, "
                             "from this lidar preset (default: CartDock's default lidar's); the beams and mounts "
                             "are read from the bag")
    replay.set_defaults(func=_replay)
    _describe(sub)
    return parser


# What the commands raise for bad input: one line, exit status 2 (anything else is a bug: traceback).
INPUT_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, FileExistsError)
RESUMABLE_COMMANDS = ("paper", "filters", "learned", "realism", "sensitivity", "sweep", "robustness")


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return str(exc)


def _interrupted_text(args: argparse.Namespace | None, exc: KeyboardInterrupt) -> str:
    message = getattr(exc, "message", None)  # a protocol.StudyInterrupted knows what it saved
    if message:
        return message
    if args is not None and args.command in RESUMABLE_COMMANDS:
        from experiments.paper import saved_trials

        saved, total = saved_trials(args.out)
        return f"{saved}{f'/{total}' if total else ''} trials saved in {args.out}; re-run the same command to resume"
    return "cartdock: interrupted"


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except KeyboardInterrupt as exc:
        print(_interrupted_text(args, exc), file=sys.stderr)
        return 130
    except INPUT_ERRORS as exc:
        if args is None or args.traceback:
            raise
        print(f"cartdock: error: {_error_text(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
