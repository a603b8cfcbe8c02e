"""`cartdock ros pid`: a minimal docking controller node, CartDock's PID (`controllers.make("pid")`) on
``detected_dock_pose`` -> ``/cmd_vel``, so the loop sim -> detect -> controller -> sim closes without ROS.

Each odometry message is a control step. The controller sees what it sees inside the env (the
'estimate' observation of `dock_env.env`, float32, clipped to the env's bounds): est_valid = 1
and the pose (x, y, cos yaw, sin yaw) when a pose arrived since the last step, the odometry
twist (v, omega), and est_age = odometry stamp - pose stamp. Its action (v / v_max, omega /
omega_max) goes out as a Twist. The specs (robot limits, stop distance, control period) are those
of ``gym.make(ENV_ID, **env_options)``, which the controller is bound to; a gap of more than 1 s in
the odometry stamps starts a new episode (the controller's belief restarts).

With ``lockstep`` (beside `cartdock ros sim --lockstep` and `cartdock ros detect`) a step waits
for the simulator's status of that step (`experiments.ros.sim`: how many scan sets it has
published) and for the detector to have reported as many merged scans and sent their poses
(`experiments.ros.detect.DetectionListener`), so each step acts on its own scan's estimate, as
in the env. Without it a step acts on whatever has arrived.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import cast

import gymnasium as gym
import numpy as np

import controllers
import dock_env
from dock_env.env import CartDockEnv
from experiments.ros import idl
from experiments.ros import messages as m
from experiments.ros.dds import DEFAULT, SENSOR_DATA, Node, take_samples
from experiments.ros.detect import DetectionListener, DetectTopics
from experiments.ros.pipeline import RESTART_GAP
from experiments.ros.scans import NS, quaternion_yaw, stamp_ns
from experiments.ros.sim import CMD_TOPIC, STATUS_NAME, STATUS_TOPIC
from experiments.runner.interrupts import SigintGuard


class PidNode:
    """The controller node (see the module docstring); ``spin()`` until ``stop()`` or Ctrl-C."""

    def __init__(self, node: Node, controller: str = "pid", topics: DetectTopics | None = None,
                 cmd_topic: str = CMD_TOPIC, lockstep: bool = False, timeout: float = 10.0, **env_options):
        self.node, self.topics, self.lockstep, self.timeout = node, topics or DetectTopics(), lockstep, timeout
        env = gym.make(dock_env.ENV_ID, localizer=None, **env_options)
        self.base = cast(CartDockEnv, env.unwrapped)
        self.controller = controllers.make_from_label(controller)
        self.controller.bind(env)
        self.space = self.base.estimate_space
        self.odometry = node.reader(self.topics.odom, idl.Odometry, SENSOR_DATA)
        self.listener = DetectionListener(node, self.topics)
        self.status = node.reader(STATUS_TOPIC, idl.DiagnosticArray, DEFAULT) if lockstep else None
        if lockstep:  # the simulator starts when it sees the command writer: every reader listens by then
            node.wait_for_writers(timeout)
            self.listener.wait_listening(timeout)
        self.cmd = node.writer(cmd_topic, idl.Twist, DEFAULT)
        self.used_poses = 0  # poses acted on
        self.last_stamp: int | None = None
        self.steps = 0

    def spin(self, stop: Callable[[], bool] = lambda: False, ready: Callable[[], None] = lambda: None) -> int:
        """Run until ``stop()`` or Ctrl-C; returns the number of commands sent."""
        with SigintGuard() as interrupted:  # Ctrl-C ends the loop between two batches
            ready()
            while not (stop() or interrupted.requested):
                odom = self._next_odometry()
                if odom is not None:
                    self._step(odom)
        return self.steps

    def _next_odometry(self):
        """The next step's odometry (lock-step: once the detector has answered that step), or None."""
        if not self.lockstep:
            self.listener.poll(0.0)
            samples = take_samples(self.odometry, 1)
            if not samples:
                self.node.wait(0.05)
            return samples[0] if samples else None
        status = self._take_one(self.status, 0.1)
        if status is None:
            return None
        values = {v.key: v.value for s in status.status if s.name == STATUS_NAME for v in s.values}
        deadline = time.monotonic() + self.timeout
        odom = None
        while odom is None or stamp_ns(odom.header) != int(values["stamp_ns"]):
            odom = self._take_one(self.odometry, deadline - time.monotonic())
            if odom is None:
                raise ValueError(f"no {self.topics.odom} message stamped {values['stamp_ns']} ns within "
                                 f"{self.timeout:g} s (lock-step, DDS domain {self.node.domain})")
        self.listener.expected = int(values["scan_sets"])
        self.listener.wait_for_scans(self.timeout)
        return odom

    def _take_one(self, reader, timeout: float):
        deadline = time.monotonic() + max(timeout, 0.0)
        while True:
            samples = take_samples(reader, 1)
            if samples:
                return samples[0]
            if time.monotonic() >= deadline:
                return None
            self.listener.poll(0.005)  # waits on every reader, takes the detector's messages

    def _step(self, odom) -> None:
        stamp = stamp_ns(odom.header)
        start = self.last_stamp is None or (stamp - self.last_stamp) / NS > RESTART_GAP
        self.last_stamp = stamp
        action, _ = self.controller.predict(self.observation(odom, stamp), state=None,
                                            episode_start=np.array([start]), deterministic=True)
        self.used_poses = len(self.listener.poses)
        v, omega = np.asarray(action, dtype=float).reshape(2) * (self.base.robot.v_max, self.base.robot.omega_max)
        self.cmd.write(idl.to_idl(m.twist(v, omega)))
        self.steps += 1

    def observation(self, odom, stamp: int) -> np.ndarray:
        """The env's 'estimate' vector from the newest pose since the last step and ``odom``."""
        twist = odom.twist.twist
        vector = np.zeros(len(self.space.low), dtype=np.float32)
        vector[5:7] = (twist.linear.x, twist.angular.z)
        vector = np.clip(vector, self.space.low, self.space.high)
        if len(self.listener.poses) > self.used_poses:
            pose = self.listener.poses[-1]
            p, q = pose.pose.position, pose.pose.orientation
            yaw = quaternion_yaw(q.x, q.y, q.z, q.w)
            fields = np.array([1.0, p.x, p.y, math.cos(yaw), math.sin(yaw)], dtype=np.float32)
            vector[:5] = np.clip(fields, self.space.low[:5], self.space.high[:5])
            if len(vector) > 7:
                age = (stamp - stamp_ns(pose.header)) / NS
                vector[7] = min(max(age, 0.0), float(self.space.high[7]))
        return vector
