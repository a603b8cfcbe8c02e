"""The pymunk world: static solids, the robot body driven through a kinematic control body.

As in pymunk's ``examples/tank.py``, the robot is a dynamic box tied to a kinematic control body
by a PivotJoint (translation) and a GearJoint (rotation), both with ``max_bias = 0`` and a finite
``max_force``: each sub-step the control body gets the wanted velocity and the joints drag the
robot along, so contacts with rails and walls stop it physically instead of teleporting through.
A ``space.on_collision`` begin-handler records every contact between the robot and a solid.
A fresh Space is built on every reset.

People's legs (`dock_env.people`) are kinematic circles: before each sub-step from t to t + dt a
leg is put at c_j(t) with the velocity (c_j(t + dt) - c_j(t)) / dt, so pymunk moves it along its
gait and pushes the robot it meets like any solid; a contact with one is a collision (kind
"person").

The world keeps the robot's recent poses as a `PoseTrack`: the pose at reset and after every
sub-step, at times k dt since reset, over the last ``history`` seconds (at least the latest
pose). A rotating lidar reads from it the pose at each beam's time.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pymunk

from dock_env.geometry import Pose2D
from dock_env.people import Crowd
from dock_env.robot import Drive
from dock_env.scene import Scene
from dock_env.specs import RobotSpec
from dock_env.trajectory import PoseTrack

ROBOT_TYPE = 1
SOLID_TYPE = 2
_JOINT_FORCE_PER_KG = 200.0  # N/kg: strong enough to track 0.5 m/s^2, weak next to a wall


def _record_contact(arbiter: pymunk.Arbiter, space: pymunk.Space, world: DockWorld) -> None:
    world.contacts += 1
    kinds = [getattr(s, "kind", "") for s in arbiter.shapes]
    world.contact_kinds.update(k for k in kinds if k)


class DockWorld:
    """A pymunk Space holding one scene and one robot."""

    def __init__(self, scene: Scene, robot: RobotSpec, dt: float, history: float = 0.0):
        self.robot_spec = robot
        self.dt = dt
        self.drive = Drive(robot, dt)
        self.space = pymunk.Space()
        self.space.iterations = 10
        for solid in scene.solids:
            for part in solid.parts:
                shape = pymunk.Poly(self.space.static_body, [tuple(p) for p in part])
                shape.collision_type = SOLID_TYPE
                shape.friction = 0.6
                shape.kind = solid.kind
                self.space.add(shape)
        self.crowd = Crowd(scene.people)
        self._legs = []
        for centre, radius in zip(self.crowd.leg_centres(0.0)[0], self.crowd.radii, strict=True):
            leg = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            leg.position = tuple(centre)
            circle = pymunk.Circle(leg, float(radius))
            circle.collision_type = SOLID_TYPE
            circle.friction = 0.6
            circle.kind = "person"
            self.space.add(leg, circle)
            self._legs.append(leg)
        moment = pymunk.moment_for_box(robot.mass, (robot.length, robot.width))
        self.body = pymunk.Body(robot.mass, moment)
        self.body.position = (scene.start.x, scene.start.y)
        self.body.angle = scene.start.yaw
        box = pymunk.Poly.create_box(self.body, (robot.length, robot.width))
        box.collision_type = ROBOT_TYPE
        box.friction = 0.6
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.control.position = self.body.position
        self.control.angle = self.body.angle
        pivot = pymunk.PivotJoint(self.control, self.body, (0, 0), (0, 0))
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        for joint in (pivot, gear):
            joint.max_bias = 0.0
        pivot.max_force = _JOINT_FORCE_PER_KG * robot.mass
        gear.max_force = _JOINT_FORCE_PER_KG * moment
        self.space.add(self.body, box, self.control, pivot, gear)
        self.space.on_collision(ROBOT_TYPE, SOLID_TYPE, begin=_record_contact, data=self)
        self.velocity = (0.0, 0.0)  # actuated body velocity (v, omega) after the drive model
        self.contacts = 0
        self.contact_kinds: set[str] = set()
        self.substeps_done = 0
        self._recent = deque([(0.0, *self._body_pose())], maxlen=math.ceil(history / dt) + 1)
        self._keeps_substeps = history > 0  # else only the latest pose is kept, recorded once per step

    def _body_pose(self) -> tuple[float, float, float]:
        x, y = self.body.position
        return x, y, math.atan2(math.sin(self.body.angle), math.cos(self.body.angle))

    @property
    def pose(self) -> Pose2D:
        return Pose2D(*self._recent[-1][1:])  # the body moves only in step(), which records its pose

    @property
    def time(self) -> float:
        """Seconds since reset."""
        return self.substeps_done * self.dt

    @property
    def track(self) -> PoseTrack:
        """The recorded poses of the last ``history`` seconds."""
        recent = np.array(self._recent)
        return PoseTrack(recent[:, 0], recent[:, 1:])

    def step(self, command: tuple[float, float], substeps: int) -> None:
        """Advance ``substeps`` physics steps of ``dt`` while tracking ``command`` = (v, omega)."""
        v_cmd, omega_cmd = self.drive.limit(*command)
        v, omega = self.velocity
        body, control, space, respond = self.body, self.control, self.space, self.drive.respond
        keeps_substeps = self._keeps_substeps
        legs = self.crowd.leg_centres((self.substeps_done + np.arange(substeps + 1)) * self.dt) if self._legs else None
        for k in range(1, substeps + 1):
            v, omega = respond(v, omega, v_cmd, omega_cmd)
            angle = body.angle
            control.velocity = (v * math.cos(angle), v * math.sin(angle))
            control.angular_velocity = omega
            if legs is not None:
                for leg, here, there in zip(self._legs, legs[k - 1], legs[k], strict=True):
                    leg.position = tuple(here)
                    leg.velocity = tuple((there - here) / self.dt)
            space.step(self.dt)
            if keeps_substeps or k == substeps:
                self._recent.append(((self.substeps_done + k) * self.dt, *self._body_pose()))
        self.substeps_done += substeps
        self.velocity = (v, omega)
