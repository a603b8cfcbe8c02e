# mypy: disable-error-code="type-arg,valid-type,assignment,arg-type"
# (the annotations are Cyclone DDS IDL types, array[float64, 36] and sequence[T], which mypy cannot read)
"""The ROS 2 messages CartDock sends and receives live, as Cyclone DDS IDL types, field for field.

A ROS 2 node's topic ``/odom`` is the DDS topic ``rt/odom`` (`dds_topic`) and its type
``nav_msgs/msg/Odometry`` the IDL struct ``nav_msgs::msg::dds_::Odometry_`` (`dds_type`), encoded
as plain little-endian CDR (XCDR1: the 4-byte encapsulation 00 01 00 00, then the fields in order,
each aligned to its own size): what rosbags writes into bags, so a sample's ``serialize()`` equals
``rosbags``' ``serialize_cdr`` of the same message (tested per type). The IDL mapping of ROS types:
``int32`` / ``uint32`` / ``float32`` / ``float64`` as themselves, ``byte`` as octet, ``string`` as
string, ``T[]`` as ``sequence<T>``, ``T[36]`` as ``T[36]``.

`to_idl` turns a message built by `experiments.ros.messages` (a ``rosbags`` dataclass) into its IDL
sample; samples read from DDS are used as they are, since `experiments.ros.pipeline` reads messages
by their field names only. (No ``from __future__ import annotations`` here: Cyclone DDS reads the
annotations as types at run time.)
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, byte, float32, float64, int32, sequence, uint32


def dds_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/odom`` -> ``rt/odom`` (a relative name is taken from the root)."""
    name = topic.strip("/")
    if not name:
        raise ValueError(f"topic: a ROS 2 topic name is needed, got {topic!r}")
    return f"rt/{name}"


def dds_type(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``, the DDS type name ROS 2 gives a message."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


@dataclass
class Time(IdlStruct, typename=dds_type("builtin_interfaces/msg/Time")):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename=dds_type("std_msgs/msg/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Vector3(IdlStruct, typename=dds_type("geometry_msgs/msg/Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename=dds_type("geometry_msgs/msg/Point")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=dds_type("geometry_msgs/msg/Quaternion")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename=dds_type("geometry_msgs/msg/Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename=dds_type("geometry_msgs/msg/PoseStamped")):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PoseWithCovariance(IdlStruct, typename=dds_type("geometry_msgs/msg/PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class PoseWithCovarianceStamped(IdlStruct, typename=dds_type("geometry_msgs/msg/PoseWithCovarianceStamped")):
    header: Header = field(default_factory=Header)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


@dataclass
class Twist(IdlStruct, typename=dds_type("geometry_msgs/msg/Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename=dds_type("geometry_msgs/msg/TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Transform(IdlStruct, typename=dds_type("geometry_msgs/msg/Transform")):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=dds_type("geometry_msgs/msg/TransformStamped")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename=dds_type("tf2_msgs/msg/TFMessage")):
    transforms: sequence[TransformStamped] = field(default_factory=list)


@dataclass
class Odometry(IdlStruct, typename=dds_type("nav_msgs/msg/Odometry")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class LaserScan(IdlStruct, typename=dds_type("sensor_msgs/msg/LaserScan")):
    header: Header = field(default_factory=Header)
    angle_min: float32 = 0.0
    angle_max: float32 = 0.0
    angle_increment: float32 = 0.0
    time_increment: float32 = 0.0
    scan_time: float32 = 0.0
    range_min: float32 = 0.0
    range_max: float32 = 0.0
    ranges: sequence[float32] = field(default_factory=list)
    intensities: sequence[float32] = field(default_factory=list)


@dataclass
class Clock(IdlStruct, typename=dds_type("rosgraph_msgs/msg/Clock")):
    clock: Time = field(default_factory=Time)


@dataclass
class KeyValue(IdlStruct, typename=dds_type("diagnostic_msgs/msg/KeyValue")):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename=dds_type("diagnostic_msgs/msg/DiagnosticStatus")):
    level: byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename=dds_type("diagnostic_msgs/msg/DiagnosticArray")):
    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(default_factory=list)


def ros_type(cls: type[IdlStruct]) -> str:
    """The ROS type name (``pkg/msg/Name``, as rosbags names it) of an IDL class of this module."""
    package, kind, _, name = cls.__idl_typename__.split("::")
    return f"{package}/{kind}/{name[:-1]}"


#: ROS message type name -> its IDL class.
TYPES: dict[str, type[IdlStruct]] = {ros_type(cls): cls for cls in (
    Time, Header, Vector3, Point, Quaternion, Pose, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped,
    Twist, TwistWithCovariance, Transform, TransformStamped, TFMessage, Odometry, LaserScan, Clock, KeyValue,
    DiagnosticStatus, DiagnosticArray)}


def to_idl(message: Any) -> IdlStruct:
    """The IDL sample of a ``rosbags`` message (its ``__msgtype__`` picks the class; nested messages
    and sequences of them converted in turn, numeric arrays as lists of Python numbers).
    ValueError for a type this module does not define, listing those it does."""
    msgtype = getattr(message, "__msgtype__", None)
    if msgtype not in TYPES:
        raise ValueError(f"no IDL type for {msgtype or type(message).__name__!r}; known: {', '.join(sorted(TYPES))}")
    values = {}
    for f in dataclasses.fields(TYPES[msgtype]):
        value = getattr(message, f.name)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, list):
            value = [to_idl(item) for item in value]
        elif hasattr(value, "__msgtype__"):
            value = to_idl(value)
        values[f.name] = value
    return TYPES[msgtype](**values)
