"""``cartdock ros detect|sim|pid``: the live ROS 2 nodes on the command line (a tool of
`experiments.cli`). Nothing heavy is imported before a subcommand runs; without the ``dds`` extra
a subcommand says what to install."""

from __future__ import annotations

import argparse
import importlib.util
import math

from experiments.studies.base import controller_label, localizer_name, positive_int
from experiments.tools.commands import lidar_preset_name, scenario_name

DDS_HINT = "pip install -c constraints.txt -e '.[dds]'"


def needs_dds(command: str) -> None:
    """ValueError with the install hint when the ``dds`` extra (cyclonedds, rosbags) is missing."""
    missing = [name for name in ("cyclonedds", "rosbags") if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"cartdock ros {command} needs {' and '.join(missing)}: {DDS_HINT}")


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _topics(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


class Ros:
    """``cartdock ros``: one subparser per node."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        sub = parser.add_subparsers(dest="node", required=True, metavar="NODE",
                                    help="the node to run (cartdock ros NODE --help for its options)")
        detect = sub.add_parser("detect", help="a live dock detector: LaserScans -> detected_dock_pose "
                                               "(GR by default), for Nav2's docking server",
                                formatter_class=parser.formatter_class)
        self._detect_arguments(detect)
        detect.set_defaults(node_run=self.detect)
        sim = sub.add_parser("sim", help="the env as a ROS 2 simulator: LaserScans, /odom, /tf, /clock out, "
                                         "/cmd_vel in", formatter_class=parser.formatter_class)
        self._sim_arguments(sim)
        sim.set_defaults(node_run=self.sim)
        pid = sub.add_parser("pid", help="a docking controller node: CartDock's PID on detected_dock_pose -> "
                                         "/cmd_vel", formatter_class=parser.formatter_class)
        self._pid_arguments(pid)
        pid.set_defaults(node_run=self.pid)

    @staticmethod
    def _detect_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--localizer", default="gr", type=localizer_name, help="a registered scan localizer")
        parser.add_argument("--filter", default=None, choices=("ekf", "ukf"), help="belief filter (default: raw)")
        parser.add_argument("--scan-topics", default="/laser_0/scan,/laser_1/scan", metavar="T1,T2", type=_topics,
                            help="LaserScan topics to merge")
        parser.add_argument("--odom", default="/odom", metavar="TOPIC",
                            help="nav_msgs/Odometry topic (de-skew and belief); '' for none")
        parser.add_argument("--frame", default="base_link", help="the robot frame the scans are merged into")
        parser.add_argument("--extrinsic", action="append", default=[], metavar="FRAME=x,y,yaw",
                            help="a laser frame's pose in --frame (m, m, rad), instead of /tf_static (repeatable)")
        parser.add_argument("--no-deskew", action="store_true", help="do not de-skew rotating scans by odometry")
        parser.add_argument("--lidar-noise", default=None, metavar="PRESET", type=lidar_preset_name,
                            help="the units' range noise, dropout and incidence limit (a LaserScan does not carry "
                                 "them), from this lidar preset of dock_env.lidar_presets (default: CartDock's "
                                 "default lidar's)")
        parser.add_argument("--prior-topic", default="", metavar="TOPIC",
                            help="geometry_msgs/PoseWithCovarianceStamped of the cart in --frame (e.g. from "
                                 "navigation): GR then chooses among candidate carts the one it expects")
        parser.add_argument("--pose-topic", default="detected_dock_pose", metavar="TOPIC",
                            help="geometry_msgs/PoseStamped of the cart's pin frame in --frame, per estimate")
        parser.add_argument("--belief-topic", default="/cart/belief", metavar="TOPIC",
                            help="geometry_msgs/PoseWithCovarianceStamped belief, per odometry message")
        parser.add_argument("--diagnostics-topic", default="/diagnostics", metavar="TOPIC",
                            help="diagnostic_msgs/DiagnosticArray per merged scan (counts, latency, rate)")
        parser.add_argument("--timeout", default=10.0, type=_positive, metavar="S",
                            help="error when a subscribed topic or a laser frame's transform has not arrived after "
                                 "S seconds")

    def detect(self, args: argparse.Namespace) -> int:
        needs_dds("detect")
        from dock_env.lidar_presets import lidar_preset
        from experiments.ros.detect import DetectTopics, detector

        topics = DetectTopics(odom=args.odom, pose=args.pose_topic, belief=args.belief_topic,
                              diagnostics=args.diagnostics_topic, prior=args.prior_topic)
        node = detector(localizer=args.localizer, filter=args.filter, scan_topics=args.scan_topics,
                        frame=args.frame, extrinsics=args.extrinsic, deskew=not args.no_deskew, topics=topics,
                        lidar=lidar_preset(args.lidar_noise) if args.lidar_noise else None, timeout=args.timeout)
        summary = node.spin(ready=lambda: print(
            f"detect: DDS domain {node.node.domain}, {args.localizer} on {', '.join(args.scan_topics)} -> "
            f"{args.pose_topic} (Ctrl-C ends)", flush=True))
        print(f"detect: {summary['scans']} merged scans, {summary['estimates']} estimates; latency "
              f"{summary['latency_ms_median']:.2f} ms median, {summary['latency_ms_p95']:.2f} ms p95")
        return 0

    @staticmethod
    def _sim_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--scenario", default="DC", type=scenario_name, metavar="NAME",
                            help="a scenario of dock_env.SCENARIOS")
        parser.add_argument("--sensor-profile", default="default", choices=("default", "paper"),
                            help="the lidars: CartDock's default, or the paper's rotating units with every sensor "
                                 "effect (dock_env.lidar_presets.sensor_profile)")
        parser.add_argument("--episodes", type=positive_int, default=1,
                            help="episodes, the paper's three start poses in turn")
        parser.add_argument("--seed", type=int, default=0, help="base seed (episodes are seeded as in cartdock paper)")
        parser.add_argument("--lockstep", action="store_true",
                            help="wait for one /cmd_vel Twist after every step (reproducible runs) instead of "
                                 "running at --rate")
        parser.add_argument("--rate", type=_positive, default=1.0, metavar="X", help="real-time factor without "
                                                                                     "--lockstep")
        parser.add_argument("--timeout", default=10.0, type=_positive, metavar="S",
                            help="with --lockstep: error when no command arrives within S seconds")
        parser.add_argument("--out", default=None, metavar="FILE", help="write the episodes' outcomes as JSON")

    def sim(self, args: argparse.Namespace) -> int:
        needs_dds("sim")
        from dock_env.lidar_presets import sensor_profile
        from experiments.ros.dds import Node
        from experiments.ros.sim import Simulator, write_results

        simulator = Simulator(Node(), args.scenario, sensor_profile(args.sensor_profile), lockstep=args.lockstep,
                              rate=args.rate, timeout=args.timeout, seed=args.seed)
        print(f"sim: DDS domain {simulator.node.domain}, {args.scenario}, {args.episodes} episode(s)"
              f"{', lock-step with /cmd_vel' if args.lockstep else f', {args.rate:g} x real time'}", flush=True)
        episodes = simulator.run(args.episodes, on_episode=lambda e: print(
            f"episode {e.episode} (seed {e.seed}): {'docked' if e.success else 'FAILED'} in {e.steps} steps, stop "
            f"errors x {e.stop_errors[0] * 1e3:+.2f} mm, y {e.stop_errors[1] * 1e3:+.2f} mm, yaw "
            f"{math.degrees(e.stop_errors[2]):+.3f} deg", flush=True))
        if args.out:
            write_results(args.out, episodes)
        return 0

    @staticmethod
    def _pid_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--controller", default="pid", type=controller_label, metavar="NAME[+FILTER]",
                            help="the controller on the detector's poses, e.g. pid, pid+ekf")
        parser.add_argument("--pose-topic", default="detected_dock_pose", metavar="TOPIC",
                            help="geometry_msgs/PoseStamped of the cart in the robot frame")
        parser.add_argument("--odom", default="/odom", metavar="TOPIC", help="nav_msgs/Odometry: one control step "
                                                                              "per message")
        parser.add_argument("--cmd-vel", default="/cmd_vel", metavar="TOPIC", help="geometry_msgs/Twist out")
        parser.add_argument("--lockstep", action="store_true",
                            help="step with cartdock ros sim --lockstep: wait for the detector's answer to each "
                                 "step's scans")
        parser.add_argument("--timeout", default=10.0, type=_positive, metavar="S",
                            help="with --lockstep: error when a step's messages are not in within S seconds")

    def pid(self, args: argparse.Namespace) -> int:
        needs_dds("pid")
        from experiments.ros.dds import Node
        from experiments.ros.detect import DetectTopics
        from experiments.ros.pid import PidNode

        node = PidNode(Node(), args.controller, DetectTopics(odom=args.odom, pose=args.pose_topic), args.cmd_vel,
                       lockstep=args.lockstep, timeout=args.timeout)
        steps = node.spin(ready=lambda: print(f"pid: DDS domain {node.node.domain}, {args.controller} on "
                                              f"{args.pose_topic} -> {args.cmd_vel} (Ctrl-C ends)", flush=True))
        print(f"pid: {steps} commands sent")
        return 0

    def run(self, args: argparse.Namespace) -> int:
        return args.node_run(args)
