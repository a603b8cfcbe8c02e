"""`cartdock ros sim`: the CartDock env as a ROS 2 simulator over DDS.

Runs paper-protocol episodes (the three start offsets in turn, seeded as `cartdock paper` and
`cartdock record` seed them) of ``scenario`` and publishes every step what `cartdock record`
writes into a bag (`experiments.ros.record.EpisodeRecorder`, the same code, on DDS instead):

| topic               | type                        | QoS         | content                                  |
|---------------------|-----------------------------|-------------|------------------------------------------|
| /laser_J/scan       | sensor_msgs/LaserScan       | sensor data | unit J's scan when it completes          |
| /odom               | nav_msgs/Odometry           | sensor data | odom -> base_link, the measured twist    |
| /tf                 | tf2_msgs/TFMessage          | sensor data | odom -> base_link; map -> odom (truth)   |
| /tf_static          | tf2_msgs/TFMessage          | latched     | base_link -> laser_J; map -> cart        |
| /clock              | rosgraph_msgs/Clock         | sensor data | sim time (``use_sim_time``)              |
| /cartdock/truth     | geometry_msgs/PoseStamped   | default     | the true robot R in the stop frame S     |
| /cartdock/sim       | diagnostic_msgs/DiagnosticArray | default | the step's status, after its messages |

The status's values: ``step``, ``stamp_ns`` (sim time), ``scan_sets`` (steps with new scans so far,
over all episodes), ``phase`` and ``outcome`` (running, docked, failed).

and takes ``geometry_msgs/Twist`` on /cmd_vel: (v, omega) in m/s and rad/s, applied as the
action (v / v_max, omega / omega_max), clipped to [-1, 1] as every action is. Time is sim time on
a clock that runs on across episodes (each ``EPISODE_GAP`` s after the last, so a detector resets).

Stepping: with ``lockstep`` the sim publishes a step and waits (up to ``timeout`` s, then
ValueError) for exactly one Twist before the next step, also after an episode's last step, whose
command is dropped: a run is reproducible whatever the machine's speed. Without it the sim steps
at ``rate`` x real time and applies the newest Twist received (zero until one arrives).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np

import dock_env
from dock_env.env import CartDockEnv
from dock_env.specs import LidarSpec
from experiments.ros import idl
from experiments.ros import messages as m
from experiments.ros.dds import DEFAULT, LATCHED, SENSOR_DATA, Node, take_samples
from experiments.ros.record import EPISODE_GAP, ODOM_TOPIC, EpisodeRecorder, episode_start, scan_topic, write_static
from experiments.ros.scans import laser_frame, to_ns
from experiments.runner.spec import trial_seed

CMD_TOPIC, CLOCK_TOPIC, TRUTH_TOPIC, STATUS_TOPIC = "/cmd_vel", "/clock", "/cartdock/truth", "/cartdock/sim"
STATUS_NAME = "cartdock: simulator"
_SENSOR_TYPES = (m.LASER_SCAN, m.ODOMETRY, m.TF_MESSAGE, m.CLOCK)


class DdsSink:
    """`experiments.ros.record.BagSink`'s ``write`` on DDS: a writer per topic, made on its first
    message (QoS: latched /tf_static, sensor data for scans, odometry, /tf and /clock, else default)."""

    def __init__(self, node: Node):
        self.node, self.messages = node, 0
        self.writers: dict[str, Any] = {}

    def writer(self, topic: str, msgtype: str):
        if topic not in self.writers:
            qos = LATCHED if topic == "/tf_static" else SENSOR_DATA if msgtype in _SENSOR_TYPES else DEFAULT
            self.writers[topic] = self.node.writer(topic, idl.TYPES[msgtype], qos)
        return self.writers[topic]

    def write(self, topic: str, msgtype: str, t_ns: int, message, qos=()) -> None:
        self.writer(topic, msgtype).write(idl.to_idl(message))
        self.messages += 1


@dataclass(frozen=True)
class Episode:
    """One episode's outcome: its seed and start, success, steps and stop errors (m, m, rad)."""

    episode: int
    seed: int
    start_offset: tuple[float, float]
    success: bool
    collided: bool
    steps: int
    stop_errors: tuple[float, float, float]


class Simulator:
    """Episodes of ``scenario`` published on ``node`` (see the module docstring); ``env_options``
    go to ``gym.make`` (lidar, robot, task, ...), without a localizer: detection is outside."""

    def __init__(self, node: Node, scenario: str = "DC", lidar: LidarSpec | None = None, lockstep: bool = False,
                 rate: float = 1.0, timeout: float = 10.0, seed: int = 0, **env_options):
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a real-time factor > 0, got {rate!r}")
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        if scenario not in dock_env.SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; valid: {', '.join(dock_env.SCENARIOS)}")
        self.node, self.scenario, self.lidar = node, scenario, lidar or LidarSpec()
        self.lockstep, self.rate, self.timeout, self.seed = lockstep, rate, timeout, seed
        self.env_options = env_options
        self.sink = DdsSink(node)
        self.commands = node.reader(CMD_TOPIC, idl.Twist, DEFAULT)
        self.twist = (0.0, 0.0)
        self.scan_sets = 0  # scan sets published in the episodes before this one
        self.offset = float(math.ceil(2 * self.lidar.scan_period))  # no stamp before 0, as in a recording
        self.scan_topics = [scan_topic(laser_frame(j)) for j in range(len(self.lidar.mounts))]
        for topic, msgtype in [*((t, m.LASER_SCAN) for t in self.scan_topics), (ODOM_TOPIC, m.ODOMETRY),
                               ("/tf", m.TF_MESSAGE), ("/tf_static", m.TF_MESSAGE), (CLOCK_TOPIC, m.CLOCK),
                               (TRUTH_TOPIC, m.POSE_STAMPED), (STATUS_TOPIC, m.DIAGNOSTICS)]:
            self.sink.writer(topic, msgtype)

    def wait_for_peers(self) -> None:
        """Lock-step start: wait (up to the timeout) for a reader of every scan topic, /odom and the
        status, and for a /cmd_vel publisher, so no step is published before its readers listen."""
        writers = self.sink.writers
        self.node.wait_for_readers([writers[t] for t in (*self.scan_topics, ODOM_TOPIC, STATUS_TOPIC)], self.timeout)
        self.node.wait_for_writers(self.timeout)

    def run(self, episodes: int = 1, on_episode=lambda episode: None) -> list[Episode]:
        """Run ``episodes`` episodes; ``on_episode(Episode)`` after each."""
        if not (isinstance(episodes, int) and episodes >= 1):
            raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
        if self.lockstep:
            self.wait_for_peers()
        write_static(self.sink, self.lidar, to_ns(self.offset))
        results = []
        for episode in range(episodes):
            results.append(self._episode(episode))
            on_episode(results[-1])
        return results

    def _episode(self, episode: int) -> Episode:
        start, rep, start_offset = episode_start(episode)
        seed = trial_seed(self.seed, "paper", self.scenario, start, rep)
        env = gym.make(dock_env.ENV_ID, scenario=self.scenario, localizer=None, lidar=self.lidar, **self.env_options)
        base = cast(CartDockEnv, env.unwrapped)
        recorder = EpisodeRecorder(env, self.sink, None, self.offset)
        _, info = recorder.reset(seed=seed, options={"start_offset": start_offset})
        self.twist = (0.0, 0.0)  # no command of an earlier episode carries over
        self._status(recorder, info, 0, "running")
        steps, done, wall = 0, False, time.monotonic()
        while not done:
            v, omega = self._command(wall + steps * base.dt / self.rate)
            action = np.array([v / base.robot.v_max, omega / base.robot.omega_max])
            _, _, terminated, truncated, info = recorder.step(np.clip(action, -1.0, 1.0))
            steps, done = steps + 1, terminated or truncated
            self._status(recorder, info, steps, "running" if not done else
                         "docked" if info["is_success"] else "failed")
        if self.lockstep:
            self._command(0.0)  # the command answering the last step: dropped
        env.close()
        self.offset, self.scan_sets = recorder.end_time + EPISODE_GAP, self.scan_sets + recorder.scan_sets
        errors = info["stop_errors"]
        return Episode(episode, seed, start_offset, bool(info["is_success"]), bool(info["collision"]), steps,
                       (float(errors.x), float(errors.y), float(errors.yaw)))

    def _status(self, recorder: EpisodeRecorder, info: dict, step: int, outcome: str) -> None:
        """The step's truth, clock and status, after its sensor messages."""
        t = to_ns(self.offset + float(info["time"]))
        self.sink.write(TRUTH_TOPIC, m.POSE_STAMPED, t, m.pose_stamped(t, "stop", info["truth"]))
        self.sink.write(CLOCK_TOPIC, m.CLOCK, t, m.clock(t))
        values = {"step": step, "stamp_ns": t, "scan_sets": self.scan_sets + recorder.scan_sets, "phase": info["phase"],
                  "outcome": outcome}
        self.sink.write(STATUS_TOPIC, m.DIAGNOSTICS, t, m.diagnostics(t, STATUS_NAME, 0, outcome, values))

    def _command(self, due: float) -> tuple[float, float]:
        """Lock-step: the next Twist (ValueError after the timeout); else the newest by wall time ``due``."""
        if self.lockstep:
            deadline = time.monotonic() + self.timeout
            while True:
                samples = take_samples(self.commands, 1)
                if samples:
                    return self._twist(samples[0])
                if time.monotonic() > deadline:
                    raise ValueError(f"no {CMD_TOPIC} command within {self.timeout:g} s (lock-step, DDS domain "
                                     f"{self.node.domain})")
                self.node.wait(0.01)
        time.sleep(max(0.0, due - time.monotonic()))
        for sample in take_samples(self.commands, 64):
            self.twist = self._twist(sample)
        return self.twist

    @staticmethod
    def _twist(sample) -> tuple[float, float]:
        v, omega = float(sample.linear.x), float(sample.angular.z)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"{CMD_TOPIC}: a Twist with linear.x {v} and angular.z {omega}; need finite values")
        return v, omega


def write_results(path: str | Path, episodes: list[Episode]) -> None:
    Path(path).write_text(json.dumps([e.__dict__ for e in episodes], indent=1))
