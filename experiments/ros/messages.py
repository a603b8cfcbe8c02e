"""ROS 2 messages (the Humble type store of ``rosbags``) built from CartDock values, and read back.

Conventions. Poses of C in base_link are ``geometry_msgs/PoseWithCovarianceStamped`` with the 6x6
row-major covariance over (x, y, z, roll, pitch, yaw): the 3x3 over (x, y, yaw) goes to the rows
and columns 0, 1 and 5, the rest stays 0; an unknown covariance has element 0 set to -1 (the
``sensor_msgs/Imu`` convention). Planar poses have the quaternion (0, 0, sin(yaw/2), cos(yaw/2)).
"""

from __future__ import annotations

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore

from dock_env.geometry import Pose2D
from experiments.ros.scans import NS, ScanMessage, yaw_quaternion

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T = TYPESTORE.types
LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST = "geometry_msgs/msg/Twist"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"
_FOREVER = QosTime(2147483647, 4294967295)
# /tf_static is latched: a late subscriber (or a player seeking) still gets the extrinsics
LATCHED = [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, _FOREVER, _FOREVER,
               QosLiveliness.AUTOMATIC, _FOREVER, False)]


def serialize(message, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(message, msgtype))


def _header(stamp_ns: int, frame_id: str):
    sec, nanosec = divmod(int(stamp_ns), NS)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                    frame_id=frame_id)


def _vector(x: float, y: float, z: float = 0.0):
    return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _quaternion(yaw: float):
    x, y, z, w = yaw_quaternion(yaw)
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _pose(pose: Pose2D):
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0),
                                       orientation=_quaternion(pose.yaw))


def covariance_6x6(covariance: np.ndarray | None) -> np.ndarray:
    """The (x, y, yaw) 3x3 in the 6x6 (x, y, z, roll, pitch, yaw), flattened; unknown: element 0 = -1."""
    out = np.zeros((6, 6))
    if covariance is None:
        out[0, 0] = -1.0
    else:
        index = np.array([0, 1, 5])
        out[np.ix_(index, index)] = np.asarray(covariance, dtype=float)
    return out.reshape(-1)


def laser_scan(scan: ScanMessage):
    return T[LASER_SCAN](header=_header(scan.stamp_ns, scan.frame_id), angle_min=float(scan.angle_min),
                         angle_max=float(scan.angle_max), angle_increment=float(scan.angle_increment),
                         time_increment=float(scan.time_increment), scan_time=float(scan.scan_time),
                         range_min=float(scan.range_min), range_max=float(scan.range_max),
                         ranges=np.asarray(scan.ranges, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))


def transform(stamp: int, parent: str, child: str, pose: Pose2D):
    """A ``geometry_msgs/TransformStamped``: child's pose in parent."""
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=_vector(pose.x, pose.y), rotation=_quaternion(pose.yaw)))


def tf_message(transforms: list):
    return T[TF_MESSAGE](transforms=transforms)


def odometry(stamp: int, pose: Pose2D, v: float, omega: float, frame: str = "odom", child: str = "base_link"):
    """``nav_msgs/Odometry``: the pose of ``child`` in ``frame`` and its twist in ``child`` (REP 105)."""
    return T[ODOMETRY](
        header=_header(stamp, frame), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(pose), covariance=covariance_6x6(None)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=_vector(v, 0.0), angular=_vector(0.0, 0.0, omega)),
            covariance=covariance_6x6(None)))


def pose_with_covariance(stamp: int, frame: str, pose: Pose2D, covariance: np.ndarray | None):
    return T[POSE_COV](header=_header(stamp, frame), pose=T["geometry_msgs/msg/PoseWithCovariance"](
        pose=_pose(pose), covariance=covariance_6x6(covariance)))


def pose_stamped(stamp: int, frame: str, pose: Pose2D):
    """``geometry_msgs/PoseStamped``: ``pose`` in ``frame`` at ``stamp`` (ns)."""
    return T[POSE_STAMPED](header=_header(stamp, frame), pose=_pose(pose))


def clock(stamp: int):
    """``rosgraph_msgs/Clock``: sim time ``stamp`` (ns), as a simulator publishes it on /clock."""
    sec, nanosec = divmod(int(stamp), NS)
    return T[CLOCK](clock=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec))


def diagnostics(stamp: int, name: str, level: int, text: str, values: dict[str, object], hardware_id: str = ""):
    """``diagnostic_msgs/DiagnosticArray`` with one status (level 0 OK, 1 WARN, 2 ERROR, 3 STALE), values as strings."""
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=int(level), name=name, message=text, hardware_id=hardware_id,
        values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v)) for k, v in values.items()])
    return T[DIAGNOSTICS](header=_header(stamp, ""), status=[status])


def twist(v: float, omega: float):
    return T[TWIST](linear=_vector(v, 0.0), angular=_vector(0.0, 0.0, omega))
