"""Record simulated docking episodes as a ROS 2 bag (rosbag2, MCAP storage) with ``rosbags``.

Topics (bag time = sim time, episodes one after another, each ``EPISODE_GAP`` s after the last; with
rotating lidars the first starts at a whole second after two scan periods, so that its first
scan, which began before the episode, has no negative stamp):

| topic          | type (``*_msgs/msg/``)           | content                                               |
|----------------|----------------------------------|-------------------------------------------------------|
| /laser_J/scan  | sensor LaserScan                 | unit J's scan, frame laser_J (`experiments.ros.scans`) |
| /odom          | nav Odometry                     | odom -> base_link by dead reckoning, measured twist   |
| /tf            | tf2 TFMessage                    | odom -> base_link; map -> odom from the truth         |
| /tf_static     | tf2 TFMessage (latched)          | base_link -> laser_J (LidarSpec.mounts); map -> cart  |
| /cart/estimate | geometry PoseWithCovarianceStamped | the estimate of cart in base_link, at its scan's stamp |
| /cart/belief   | geometry PoseWithCovarianceStamped | the controller's belief of cart in base_link        |
| /cmd_vel       | geometry Twist                   | the commanded (v, omega), published when issued       |

Frames (REP 103/105): ``map`` is the sim's world, which is the target cart's frame C, so ``map ->
cart`` is the identity and ``map -> base_link`` (through ``odom``) is the true robot pose, while
``odom -> base_link`` drifts with the odometry. The online localizer sees the scans through
`experiments.ros.scans.LaserScanFrontEnd`, i.e. exactly what a replay of this bag computes.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

import controllers
import dock_env
from dock_env import PAPER_START_OFFSETS, LidarSpec
from dock_env.env import CartDockEnv
from dock_env.geometry import IDENTITY, compose, inverse
from dock_env.localization_stage import scan_completed
from dock_env.robot import odometry_displacement
from experiments.ros import messages as m
from experiments.ros.scans import LaserScanFrontEnd, scan_messages, to_ns
from experiments.runner.provenance import manifest
from experiments.runner.spec import trial_seed

BASE, ODOM, MAP, CART = "base_link", "odom", "map", "cart"
ESTIMATE_TOPIC, BELIEF_TOPIC, CMD_TOPIC, ODOM_TOPIC = "/cart/estimate", "/cart/belief", "/cmd_vel", "/odom"
EPISODE_GAP = 2.0  # s of bag time between episodes (a replay restarts after a gap of 1 s)


def scan_topic(frame_id: str) -> str:
    return f"/{frame_id}/scan"


class BagSink:
    """An open rosbag2 writer with one connection per topic, added on the topic's first message."""

    def __init__(self, writer: Writer):
        self.writer, self.messages = writer, 0
        self.connections: dict[str, Any] = {}

    def write(self, topic: str, msgtype: str, t_ns: int, message, qos=()) -> None:
        connection = self.connections.get(topic)
        if connection is None:
            connection = self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=m.TYPESTORE, offered_qos_profiles=list(qos))
        self.writer.write(connection, int(t_ns), m.serialize(message, msgtype))
        self.messages += 1


class EpisodeRecorder(gym.Wrapper):
    """Writes a CartDock episode to a `BagSink` as it runs: after ``reset`` and every ``step``, the
    step's odometry, transforms, new scans and delivered estimate; before every ``step``, the
    ``controller``'s belief and the commanded twist (neither without a controller: a simulator
    whose commands come from outside). Times are shifted by ``offset`` s. ``sink``: anything with
    `BagSink`'s ``write``."""

    def __init__(self, env: gym.Env, sink, controller, offset: float):
        super().__init__(env)
        self.sink, self.controller, self.offset = sink, controller, offset
        base = cast(CartDockEnv, env.unwrapped)
        self.lidar_spec, self.robot = base.lidar_spec, base.robot
        self.end_time = offset
        self.scan_sets = 0  # steps with new scans written

    def _ns(self, t: float) -> int:
        return to_ns(self.offset + t)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._odom_pose, self._last_scan, self._now = IDENTITY, -math.inf, 0.0
        self._publish(info)
        return obs, info

    def step(self, action):
        t = self._ns(self._now)
        if self.controller is not None:
            belief = self.controller.belief
            if belief is not None:
                self.sink.write(BELIEF_TOPIC, m.POSE_COV, t, m.pose_with_covariance(t, BASE, belief, None))
            v, omega = np.clip(np.asarray(action, dtype=float).reshape(2), -1, 1) * (self.robot.v_max,
                                                                                     self.robot.omega_max)
            self.sink.write(CMD_TOPIC, m.TWIST, t, m.twist(v, omega))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._publish(info)
        return obs, reward, terminated, truncated, info

    def _publish(self, info: dict) -> None:
        now = float(info["time"])
        t, (v, omega) = self._ns(now), info["odometry"]
        if now > 0:
            self._odom_pose = compose(self._odom_pose, odometry_displacement(v, omega, now - self._now))
        self._now, self.end_time = now, self.offset + now
        self.sink.write(ODOM_TOPIC, m.ODOMETRY, t, m.odometry(t, self._odom_pose, v, omega, ODOM, BASE))
        map_odom = compose(info["pin_errors"], inverse(self._odom_pose))  # pin_errors: R in the world (= map)
        self.sink.write("/tf", m.TF_MESSAGE, t, m.tf_message([m.transform(t, MAP, ODOM, map_odom),
                                                              m.transform(t, ODOM, BASE, self._odom_pose)]))
        if scan_completed(now, self._last_scan, self.lidar_spec.scan_period):
            self._last_scan, self.scan_sets = now, self.scan_sets + 1
            for scan in scan_messages(cast(CartDockEnv, self.env.unwrapped).scan, self.lidar_spec, now, self.offset):
                self.sink.write(scan_topic(scan.frame_id), m.LASER_SCAN, t, m.laser_scan(scan))
        estimate = info["estimate"]
        if estimate is not None:
            stamp = to_ns(self.offset + estimate.stamp) if estimate.stamp is not None else t
            self.sink.write(ESTIMATE_TOPIC, m.POSE_COV, t,
                            m.pose_with_covariance(stamp, BASE, estimate.pose, estimate.covariance))


def write_static(sink, spec: LidarSpec, t_ns: int = 0) -> None:
    """/tf_static: base_link -> laser_J from the spec's mounts, and map -> cart (the identity), to
    ``sink`` (anything with `BagSink`'s ``write``)."""
    transforms = [m.transform(t_ns, BASE, f"laser_{j}", mount) for j, mount in enumerate(spec.mounts)]
    sink.write("/tf_static", m.TF_MESSAGE, t_ns, m.tf_message([*transforms, m.transform(t_ns, MAP, CART, IDENTITY)]),
               qos=m.LATCHED)


def episode_start(episode: int) -> tuple[int, int, tuple[float, float]]:
    """(start index, repetition, start offset) of episode ``episode``: the paper's starts in turn."""
    start, rep = episode % len(PAPER_START_OFFSETS), episode // len(PAPER_START_OFFSETS)
    return start, rep, PAPER_START_OFFSETS[start]


def record(out: str | os.PathLike, scenario: str = "SC", localizer: str = "gr", controller: str = "pid",
           episodes: int = 1, seed: int = 0, lidar: LidarSpec | None = None, deskew: bool = False) -> dict:
    """Run ``episodes`` paper-protocol episodes (the three start offsets in turn, seeded as the paper
    study seeds them) of ``controller`` (NAME[+FILTER]) with ``localizer`` and write them to the bag
    directory ``out`` (which must not exist; written beside it and renamed when complete). The
    bag's metadata carries the settings, git commit and package versions (custom_data "cartdock").

    Returns a summary: per episode its seed, success and online estimates (x, y, yaw per step, NaN
    where none), and the bag's size, message count and wall time.
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists already; record into a new path")
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    controllers.parse_label(controller)
    spec = lidar or LidarSpec()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-")) / out.name
    started = time.perf_counter()
    try:
        writer = Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP)
        writer.set_custom_data("cartdock", json.dumps(manifest(
            scenario=scenario, localizer=localizer, controller=controller, episodes=episodes, seed=seed,
            lidar=repr(spec), deskew=deskew)))
        sink = BagSink(writer)
        runs, offset, steps = [], float(math.ceil(2 * spec.scan_period)), 0  # no stamp before 0
        with writer:
            write_static(sink, spec)
            for episode in range(episodes):
                start, rep, start_offset = episode_start(episode)
                trial = trial_seed(seed, "paper", scenario, start, rep)
                env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer=localizer, lidar=spec, deskew=deskew,
                               front_end=LaserScanFrontEnd(spec, offset))
                policy = controllers.make_from_label(controller)
                recorder = EpisodeRecorder(env, sink, policy, offset)
                result = controllers.run_trial(recorder, policy, seed=trial, start_offset=start_offset)
                env.close()
                runs.append({"episode": episode, "seed": trial, "start_offset": list(start_offset),
                             "success": result.success, "steps": result.steps, "offset_s": offset,
                             "estimates": result.raw_estimates, "times": result.times + offset})
                steps += result.steps + 1
                offset = recorder.end_time + EPISODE_GAP
        wall = time.perf_counter() - started
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp.parent, ignore_errors=True)
    size = sum(f.stat().st_size for f in out.iterdir())
    return {"bag": str(out), "scenario": scenario, "localizer": localizer, "controller": controller,
            "episodes": runs, "steps": steps, "messages": sink.messages, "bytes": size, "wall_s": wall}
