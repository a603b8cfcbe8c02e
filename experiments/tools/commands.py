"""The command line's tools (every ``cartdock`` command that is not a study): each an object with
``add_arguments(parser)`` and ``run(args) -> exit status``, the heavy modules imported in ``run``
(or, for a name checked against the simulator's tables, by the option's type when it is given), so
the table in `experiments.cli` and a tool's ``--help`` cost nothing to read (``train``'s options
come from the training configuration, which reads them in `experiments.training`)."""

from __future__ import annotations

import argparse
import importlib.util
import math
from pathlib import Path

from experiments.studies.base import controller_label, localizer_name, positive_int


def scenario_name(text: str) -> str:
    """An argparse type: a scenario of `dock_env.SCENARIOS`."""
    import dock_env

    if text not in dock_env.SCENARIOS:
        raise argparse.ArgumentTypeError(f"unknown scenario {text!r}; valid: {', '.join(dock_env.SCENARIOS)}")
    return text


def lidar_preset_name(text: str) -> str:
    """An argparse type: a lidar preset of `dock_env.lidar_presets.LIDAR_PRESETS`."""
    from dock_env.lidar_presets import LIDAR_PRESETS

    if text not in LIDAR_PRESETS:
        raise argparse.ArgumentTypeError(f"unknown lidar preset {text!r}; valid: {', '.join(sorted(LIDAR_PRESETS))}")
    return text


class Demo:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", default="results/demo", metavar="DIR",
                            help="writes DIR/demo.png, demo.gif, demo.json")
        parser.add_argument("--scenario", default="DC", type=scenario_name, metavar="NAME",
                            help="a scenario of dock_env.SCENARIOS (paper Fig. 1/9; random: a seeded cluttered "
                                 "scene)")
        parser.add_argument("--localizer", default="oracle", type=localizer_name,
                            help="a registered localizer name (oracle: the truth plus noise)")
        parser.add_argument("--seed", type=int, default=0, help="episode seed (scene, sensor noise, odometry drift)")
        parser.add_argument("--start-y-mm", type=float, default=50.0, help="lateral start offset, mm")
        parser.add_argument("--start-yaw-deg", type=float, default=10.0, help="yaw start offset, degrees")

    def run(self, args: argparse.Namespace) -> int:
        from experiments.tools.demo import run_demo

        summary = run_demo(args.out, scenario=args.scenario, localizer=args.localizer, seed=args.seed,
                           start_offset=(args.start_y_mm / 1000, math.radians(args.start_yaw_deg)))
        verdict = "docked" if summary["success"] else "FAILED"
        print(f"{verdict} in {summary['steps']} steps: x_err {summary['x_err_mm']:+.1f} mm, "
              f"y_err {summary['y_err_mm']:+.1f} mm, yaw_err {summary['yaw_err_deg']:+.2f} deg")
        print(f"wrote {args.out}/demo.png, demo.gif, demo.json")
        return 0 if summary["success"] else 1


def _needs_rosbags(command: str) -> None:
    """ValueError with the install hint when the optional ``rosbags`` package is missing."""
    if importlib.util.find_spec("rosbags") is None:
        raise ValueError(f"cartdock {command} needs the rosbags package: pip install 'cartdock[ros]'")


class Record:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", required=True, metavar="BAG", help="the bag directory to write (must not exist)")
        parser.add_argument("--scenario", default="SC", type=scenario_name, metavar="NAME",
                            help="a scenario of dock_env.SCENARIOS")
        parser.add_argument("--localizer", default="gr", type=localizer_name, help="a registered localizer name")
        parser.add_argument("--controller", default="pid", type=controller_label, metavar="NAME[+FILTER]",
                            help="the controller, e.g. pid, pid+ekf, ppo")
        parser.add_argument("--episodes", type=positive_int, default=1,
                            help="episodes, the paper's three start poses in turn")
        parser.add_argument("--seed", type=int, default=0, help="base seed (episodes are seeded as in cartdock paper)")

    def run(self, args: argparse.Namespace) -> int:
        _needs_rosbags("record")
        from experiments.ros.record import record

        summary = record(args.out, scenario=args.scenario, localizer=args.localizer, controller=args.controller,
                         episodes=args.episodes, seed=args.seed)
        docked = sum(run["success"] for run in summary["episodes"])
        print(f"recorded {len(summary['episodes'])} episodes ({docked} docked, {summary['steps']} steps, "
              f"{summary['messages']} messages, {summary['bytes'] / 1e6:.1f} MB) in {summary['wall_s']:.1f} s")
        print(f"wrote {args.out}")
        return 0


class Replay:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", metavar="BAG", help="a ROS 2 bag directory (sqlite3 or MCAP) or a ROS 1 .bag file")
        parser.add_argument("--out", required=True, metavar="DIR", help="results folder")
        parser.add_argument("--localizer", default="gr", type=localizer_name, help="a registered scan localizer")
        parser.add_argument("--filter", default=None, choices=("ekf", "ukf"),
                            help="belief filter (default: raw belief)")
        parser.add_argument("--scan-topics", default=None, metavar="T1,T2",
                            help="LaserScan topics to merge (default: every LaserScan topic)")
        parser.add_argument("--frame", default="base_link", help="the robot frame the scans are merged into")
        parser.add_argument("--extrinsic", action="append", default=[], metavar="FRAME=x,y,yaw",
                            help="a laser frame's pose in --frame (m, m, rad), instead of /tf_static (repeatable)")
        parser.add_argument("--odom", default="/odom", metavar="TOPIC", help="nav_msgs/Odometry topic")
        parser.add_argument("--no-deskew", action="store_true", help="do not de-skew rotating scans by odometry")
        parser.add_argument("--lidar-noise", default=None, metavar="PRESET", type=lidar_preset_name,
                            help="the units' range noise, dropout and incidence limit, which a LaserScan does not "
                                 "carry, from this lidar preset of dock_env.lidar_presets (default: CartDock's "
                                 "default lidar's); the beams and mounts are read from the bag")

    def run(self, args: argparse.Namespace) -> int:
        _needs_rosbags("replay")
        from dock_env.lidar_presets import lidar_preset
        from experiments.ros.replay import replay

        topics = [t for t in args.scan_topics.split(",") if t] if args.scan_topics else None
        noise = lidar_preset(args.lidar_noise) if args.lidar_noise else None
        summary = replay(args.bag, args.out, localizer=args.localizer, filter=args.filter, scan_topics=topics,
                         frame=args.frame, extrinsics=args.extrinsic, deskew=not args.no_deskew,
                         odom_topic=args.odom, lidar=noise)
        print(f"replayed {summary['scans']} scans from {', '.join(summary['scan_topics'])}: {summary['estimates']} "
              f"estimates, {summary['beliefs']} beliefs, {summary['scans_per_s']:.0f} scans/s")
        print(f"wrote {args.out}/: estimates.csv, {'beliefs.csv, ' if summary['beliefs'] else ''}replay.png, "
              "replay.json, bag/")
        return 0


class Train:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        from experiments.training import add_train_arguments

        add_train_arguments(parser)

    def run(self, args: argparse.Namespace) -> int:
        from experiments.training import main_train

        return main_train(args)


class Report:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("dir", metavar="DIR", help="a study's results folder; writes DIR/report.html and "
                                                       "DIR/report.md")

    def run(self, args: argparse.Namespace) -> int:
        from experiments import studies
        from experiments.reporting.report import write_report

        print(f"wrote {write_report(args.dir, studies.of_folder(args.dir))}")
        return 0


class Bench:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", default="results/bench", metavar="DIR", help="writes DIR/bench.json")
        parser.add_argument("--quick", action="store_true", help="fewer steps and repeats (a smoke test)")
        parser.add_argument("--sweep", action="store_true",
                            help="instead: sweep trials/s on the local pool and on Ray (2 workers each) and Ray's "
                                 "start-up cost; writes DIR/bench_sweep.json")

    def run(self, args: argparse.Namespace) -> int:
        from experiments.runner.files import write_json
        from experiments.runner.provenance import manifest

        if args.sweep:
            from experiments.tools.sweep_bench import bench_sweep, format_sweep_bench

            result = bench_sweep(n_trials=12) if args.quick else bench_sweep()
            write_json(Path(args.out) / "bench_sweep.json", manifest(quick=args.quick, sweep=result))
            print(format_sweep_bench(result))
            print(f"wrote {args.out}/bench_sweep.json")
            return 0
        from experiments.tools.bench import format_bench, run_bench

        print(format_bench(run_bench(args.out, quick=args.quick)))
        print(f"wrote {args.out}/bench.json")
        return 0


class Docs:
    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("results", nargs="+", metavar="[NAME=]DIR",
                            help="results folders: a study's (its manifest names the study; it fills every "
                                 "block of that study), a bench folder, or NAME=DIR for one block of "
                                 "experiments.reporting.docs_tables.TABLES (that block alone)")
        parser.add_argument("--docs", default="docs", metavar="DIR",
                            help="the documentation folder (the README.md beside it is updated too)")

    def run(self, args: argparse.Namespace) -> int:
        from experiments.reporting.docs_tables import update_docs

        named = [_named_folder(text) for text in args.results]
        changed = update_docs({name: folder for name, folder, block in named if not block}, Path(args.docs),
                              blocks={name: folder for name, folder, block in named if block})
        print(f"updated {len(changed)} page(s): {', '.join(str(p) for p in changed) or 'none changed'}")
        return 0


def _named_folder(text: str) -> tuple[str, Path, bool]:
    """``NAME=DIR`` -> (NAME, DIR, True: one block); ``DIR`` -> (the study its manifest names, or
    "bench", DIR, False)."""
    import json

    from experiments.runner.outputs import MANIFEST_JSON

    name, sep, named = text.partition("=")
    if sep:
        return name, Path(named), True
    folder = Path(text)
    if (folder / MANIFEST_JSON).is_file():
        return json.loads((folder / MANIFEST_JSON).read_text())["study"], folder, False
    if (folder / "bench.json").is_file():
        return "bench", folder, False
    raise FileNotFoundError(f"{folder} holds neither {MANIFEST_JSON} nor bench.json: name its table as NAME=DIR")
