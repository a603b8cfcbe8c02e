"""``cartdock ros detect|sim|pid``: the live ROS 2 nodes on the command line (a tool of
`experiments.cli`). Nothing heavy is imported before a subcommand runs; without the ``dds`` extra
a subcommand says what to install."""

from __future__ import annotations

import argparse
import importlib.util

from experiments.studies.base import localizer_name
from experiments.tools.commands import _lidar_preset_name

DDS_HINT = "pip install -c constraints.txt -e '.[dds]'"


def needs_dds(command: str) -> None:
    """ValueError with the install hint when the ``dds`` extra (cyclonedds, rosbags) is missing."""
    missing = [name for name in ("cyclonedds", "rosbags") if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"cartdock ros {command} needs {' and '.join(missing)}: {DDS_HINT}")


def _timeout(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {text!r}")
    return value


def _topics(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


class Ros:
    """``cartdock ros``: one subparser per node."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        sub = parser.add_subparsers(dest="node", required=True, metavar="NODE")
        detect = sub.add_parser("detect", help="a live dock detector: LaserScans -> detected_dock_pose "
                                               "(GR by default), for Nav2's docking server",
                                formatter_class=parser.formatter_class)
        self._detect_arguments(detect)
        detect.set_defaults(node_run=self.detect)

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
        parser.add_argument("--lidar-noise", default=None, metavar="PRESET", type=_lidar_preset_name,
                            help="the units' range noise, dropout and incidence limit (a LaserScan does not carry "
                                 "them), from this lidar preset of dock_env.lidar_presets (default: CartDock's "
                                 "default lidar's)")
        parser.add_argument("--pose-topic", default="detected_dock_pose", metavar="TOPIC",
                            help="geometry_msgs/PoseStamped of the cart's pin frame in --frame, per estimate")
        parser.add_argument("--belief-topic", default="/cart/belief", metavar="TOPIC",
                            help="geometry_msgs/PoseWithCovarianceStamped belief, per odometry message")
        parser.add_argument("--diagnostics-topic", default="/diagnostics", metavar="TOPIC",
                            help="diagnostic_msgs/DiagnosticArray per merged scan (counts, latency, rate)")
        parser.add_argument("--timeout", default=10.0, type=_timeout, metavar="S",
                            help="error when a subscribed topic or a laser frame's transform has not arrived after "
                                 "S seconds")

    def detect(self, args: argparse.Namespace) -> int:
        needs_dds("detect")
        from dock_env.lidar_presets import lidar_preset
        from experiments.ros.detect import DetectTopics, detector

        topics = DetectTopics(odom=args.odom, pose=args.pose_topic, belief=args.belief_topic,
                              diagnostics=args.diagnostics_topic)
        node = detector(localizer=args.localizer, filter=args.filter, scan_topics=args.scan_topics,
                        frame=args.frame, extrinsics=args.extrinsic, deskew=not args.no_deskew, topics=topics,
                        lidar=lidar_preset(args.lidar_noise) if args.lidar_noise else None, timeout=args.timeout)
        summary = node.spin(ready=lambda: print(
            f"detect: DDS domain {node.node.domain}, {args.localizer} on {', '.join(args.scan_topics)} -> "
            f"{args.pose_topic} (Ctrl-C ends)", flush=True))
        print(f"detect: {summary['scans']} merged scans, {summary['estimates']} estimates; latency "
              f"{summary['latency_ms_median']:.2f} ms median, {summary['latency_ms_p95']:.2f} ms p95")
        return 0

    def run(self, args: argparse.Namespace) -> int:
        return args.node_run(args)
