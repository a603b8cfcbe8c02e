"""The live nodes' IDL types are ROS 2's field for field: their CDR bytes equal rosbags' (needs the
'dds' extra: cyclonedds, and rosbags)."""

import math
import os

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from dock_env.geometry import Pose2D  # noqa: E402
from experiments.ros import idl  # noqa: E402
from experiments.ros import messages as m  # noqa: E402
from experiments.ros.dds import DEFAULT, MAX_DOMAIN_ID, Node  # noqa: E402
from experiments.ros.scans import ScanMessage  # noqa: E402

COVARIANCE = np.array([[4e-6, 1e-7, 2e-7], [1e-7, 9e-6, -3e-7], [2e-7, -3e-7, 1e-5]])


def _scan() -> ScanMessage:
    ranges = np.linspace(0.2, 11.5, 801).astype(np.float32)
    ranges[[3, 40, 41]] = np.inf, np.nan, -np.inf
    return ScanMessage("laser_1", 12 * 10**9 + 345_678_901, np.float32(-1.5), np.float32(1.6),
                       np.float32(-0.0078539), np.float32(1.25e-4), np.float32(0.1), np.float32(0.15),
                       np.float32(12.0), ranges)


MESSAGES = {
    "laser scan": (m.LASER_SCAN, lambda: m.laser_scan(_scan())),
    "odometry": (m.ODOMETRY, lambda: m.odometry(7 * 10**9 + 1, Pose2D(1.5, -0.25, 2.9), 0.31, -0.07)),
    "tf": (m.TF_MESSAGE, lambda: m.tf_message([m.transform(5, "map", "odom", Pose2D(0.1, 0.2, -3.0)),
                                               m.transform(5, "odom", "base_link", Pose2D(-4.0, 0.5, 0.7))])),
    "empty tf": (m.TF_MESSAGE, lambda: m.tf_message([])),
    "pose stamped": (m.POSE_STAMPED, lambda: m.pose_stamped(3 * 10**9, "base_link", Pose2D(1.36, 0.05, 0.17))),
    "pose with covariance": (m.POSE_COV, lambda: m.pose_with_covariance(9, "base_link", Pose2D(1, 2, 3), COVARIANCE)),
    "pose, unknown covariance": (m.POSE_COV, lambda: m.pose_with_covariance(9, "b", Pose2D(1, 2, 3), None)),
    "twist": (m.TWIST, lambda: m.twist(0.4, -math.pi / 7)),
    "clock": (m.CLOCK, lambda: m.clock(2**31 * 10**9 - 1)),
    "diagnostics": (m.DIAGNOSTICS, lambda: m.diagnostics(10**9, "cartdock: detect", 1, "no estimate",
                                                          {"rate_hz": "9.98", "latency_ms": "1.2"}, "gr")),
}


@pytest.mark.parametrize("case", MESSAGES)
def test_cdr_bytes_equal_rosbags(case):
    msgtype, build = MESSAGES[case]
    message = build()
    expected = bytes(m.TYPESTORE.serialize_cdr(message, msgtype))
    sample = idl.to_idl(message)
    assert idl.ros_type(type(sample)) == msgtype
    assert sample.serialize() == expected
    back = m.TYPESTORE.deserialize_cdr(bytes(sample.serialize()), msgtype)
    assert bytes(m.TYPESTORE.serialize_cdr(back, msgtype)) == expected
    assert type(sample).deserialize(expected).serialize() == expected  # and rosbags' bytes decode as IDL


def test_a_laser_scan_decodes_to_its_fields():
    raw = bytes(m.TYPESTORE.serialize_cdr(m.laser_scan(_scan()), m.LASER_SCAN))
    sample = idl.LaserScan.deserialize(raw)
    np.testing.assert_array_equal(np.asarray(sample.ranges, dtype=np.float32), _scan().ranges)
    assert (sample.header.stamp.sec, sample.header.stamp.nanosec, sample.header.frame_id) == (12, 345_678_901,
                                                                                              "laser_1")
    assert np.float32(sample.angle_increment) == np.float32(-0.0078539)


def test_dds_names():
    assert idl.dds_topic("/laser_0/scan") == "rt/laser_0/scan"
    assert idl.dds_topic("detected_dock_pose") == "rt/detected_dock_pose"
    assert idl.dds_type("sensor_msgs/msg/LaserScan") == "sensor_msgs::msg::dds_::LaserScan_"
    assert idl.LaserScan.__idl_typename__ == "sensor_msgs::msg::dds_::LaserScan_"
    assert idl.TFMessage.__idl_typename__ == "tf2_msgs::msg::dds_::TFMessage_"
    with pytest.raises(ValueError, match="topic"):
        idl.dds_topic("/")
    with pytest.raises(ValueError, match="no IDL type for 'std_msgs/msg/String'.*sensor_msgs/msg/LaserScan"):
        idl.to_idl(m.T["std_msgs/msg/String"](data="x"))


def test_messages_sent_over_dds_decode_with_rosbags_to_the_same_fields():
    """Each message through a DDS writer and reader (two participants): the sample read back
    encodes to the bytes rosbags gives the original, so it decodes with rosbags to the same fields."""
    domain = 1 + (os.getpid() * 11 + 5) % MAX_DOMAIN_ID
    sender, receiver = Node(domain), Node(domain)
    pairs = []
    for case, (msgtype, build) in MESSAGES.items():
        topic = "/test/" + case.replace(" ", "_").replace(",", "")
        pairs.append((msgtype, build(), sender.writer(topic, idl.TYPES[msgtype], DEFAULT),
                      receiver.reader(topic, idl.TYPES[msgtype], DEFAULT)))
    sender.wait_for_readers([writer for _, _, writer, _ in pairs], 10)
    receiver.wait_for_writers(10)
    for _, message, writer, _ in pairs:
        writer.write(idl.to_idl(message))
    received: dict[str, list] = {}
    for _ in range(100):
        for topic, sample in receiver.take(0.1):
            received.setdefault(topic, []).append(sample)
        if len(received) == len(pairs):
            break
    assert len(received) == len(pairs)
    for msgtype, message, _, reader in pairs:
        [sample] = received[next(t for t, r in receiver.readers.items() if r is reader)]
        expected = bytes(m.TYPESTORE.serialize_cdr(message, msgtype))
        assert sample.serialize() == expected
        decoded = m.TYPESTORE.deserialize_cdr(bytes(sample.serialize()), msgtype)
        assert bytes(m.TYPESTORE.serialize_cdr(decoded, msgtype)) == expected
