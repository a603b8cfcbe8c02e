"""Recording sim episodes as ROS 2 bags and replaying bags offline (needs the 'ros' extra: rosbags)."""

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

import dock_env  # noqa: E402
from dock_env import LidarSpec  # noqa: E402
from experiments.cli import main  # noqa: E402
from experiments.ros import messages  # noqa: E402
from experiments.ros.record import record  # noqa: E402
from experiments.ros.replay import replay  # noqa: E402
from experiments.ros.scans import quaternion_yaw  # noqa: E402


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "episode"
    return out, record(out, scenario="DC", localizer="gr", controller="pid+ekf", episodes=2, seed=1)


def _messages(bag: Path, topic: str) -> list:
    with AnyReader([bag]) as reader:
        return [(t, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages([c for c in reader.connections if c.topic == topic])]


def _pose(msg) -> tuple[float, float, float]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return p.x, p.y, quaternion_yaw(q.x, q.y, q.z, q.w)


def test_round_trip_gives_the_online_estimates_exactly(recorded, tmp_path):
    bag, summary = recorded
    result = replay(bag, tmp_path / "out", localizer="gr", filter="ekf")
    online = np.concatenate([run["estimates"] for run in summary["episodes"]])
    offline = pd.read_csv(tmp_path / "out" / "estimates.csv")[["x_m", "y_m", "yaw_rad"]].to_numpy()
    assert result["scans"] == len(online) == summary["steps"]
    np.testing.assert_array_equal(offline, online)  # bit for bit (NaN where GR found no cart)
    replayed = [_pose(msg) for _, msg in _messages(tmp_path / "out" / "bag", "/replay/estimate")]
    assert replayed == [_pose(msg) for _, msg in _messages(tmp_path / "out" / "bag", "/cart/estimate")]
    beliefs = pd.read_csv(tmp_path / "out" / "beliefs.csv")
    online_beliefs = {t: _pose(msg) for t, msg in _messages(bag, "/cart/belief")}
    rows = beliefs[["x_m", "y_m", "yaw_rad"]].to_numpy()
    matched = [(online_beliefs[round(t * 1e9)], row) for t, row in zip(beliefs["t_s"], rows, strict=True)
               if round(t * 1e9) in online_beliefs]
    assert len(matched) == len(online_beliefs)
    assert max(np.max(np.abs(np.subtract(a, b))) for a, b in matched) < 1e-6  # the controller saw float32 estimates
    assert (tmp_path / "out" / "replay.png").stat().st_size > 10_000


def test_recorded_topics_frames_and_laserscan_fields(recorded):
    bag, summary = recorded
    spec = LidarSpec()
    with AnyReader([bag]) as reader:
        types = {topic: info.msgtype for topic, info in reader.topics.items()}
        assert reader.topics["/tf_static"].connections[0].ext.offered_qos_profiles[0].durability.value == 1
    metadata = (bag / "metadata.yaml").read_text()  # custom_data: the settings, commit and versions
    assert "pid+ekf" in metadata and "git_commit" in metadata
    assert types == {"/laser_0/scan": messages.LASER_SCAN, "/laser_1/scan": messages.LASER_SCAN,
                     "/odom": messages.ODOMETRY, "/tf": messages.TF_MESSAGE, "/tf_static": messages.TF_MESSAGE,
                     "/cart/estimate": messages.POSE_COV, "/cart/belief": messages.POSE_COV,
                     "/cmd_vel": messages.TWIST}
    t, scan = _messages(bag, "/laser_1/scan")[5]
    assert scan.header.frame_id == "laser_1" and scan.header.stamp.nanosec == t % 10**9
    assert scan.angle_min == np.float32(spec.start_angle)
    assert scan.angle_increment == np.float32(spec.angle_increment)
    assert scan.range_min == np.float32(spec.range_min) and scan.range_max == np.float32(spec.range_max)
    assert scan.time_increment == 0 and scan.scan_time == 0 and len(scan.ranges) == spec.n_beams
    assert np.isposinf(scan.ranges).any() and not np.isnan(scan.ranges).any()
    (_, static), = _messages(bag, "/tf_static")
    mounts = {tf.child_frame_id: (tf.header.frame_id, tf.transform) for tf in static.transforms}
    for j, mount in enumerate(spec.mounts):
        parent, transform = mounts[f"laser_{j}"]
        r = transform.rotation
        assert parent == "base_link" and (transform.translation.x, transform.translation.y) == (mount.x, mount.y)
        assert quaternion_yaw(r.x, r.y, r.z, r.w) == pytest.approx(mount.yaw)
    assert mounts["cart"][0] == "map"
    _, tf = _messages(bag, "/tf")[-1]
    assert [(x.header.frame_id, x.child_frame_id) for x in tf.transforms] == [("map", "odom"), ("odom", "base_link")]
    first, second = summary["episodes"]
    assert second["offset_s"] > first["offset_s"] + first["steps"] * 0.1  # episodes follow one another


def _env_scan():
    env = gym.make(dock_env.ENV_ID, scenario="SW", localizer=None)
    _, info = env.reset(seed=5)
    return env.unwrapped.scan, info["truth_cart"]


def _write_foreign_bag(path: Path, storage: str) -> None:
    """A bag as another robot writes it: its own topic and frame names, a chained /tf_static and
    a clockwise second unit with the ranges reversed into its firing order."""
    scan, _ = _env_scan()
    spec = LidarSpec()
    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # noetic's store lacks tf2_msgs
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = store.types

    def header(frame):
        kwargs = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](**kwargs, stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                        frame_id=frame)

    def tf(parent, child, x, y, yaw):
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(parent), child_frame_id=child, transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.2),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))

    front, rear = spec.mounts
    statics = T["tf2_msgs/msg/TFMessage"](transforms=[
        tf("base_link", "sensor_plate", 0.1, 0.0, 0.0), tf("sensor_plate", "front_laser", front.x - 0.1, front.y,
                                                           front.yaw),
        tf("base_link", "rear_laser", rear.x, rear.y, rear.yaw + spec.angle_increment * (spec.n_beams - 1))])
    n = spec.n_beams

    def laser(frame, ranges, increment):
        return T["sensor_msgs/msg/LaserScan"](
            header=header(frame), angle_min=0.0, angle_max=float((n - 1) * increment), angle_increment=increment,
            time_increment=0.0, scan_time=0.0, range_min=0.15, range_max=12.0,
            ranges=ranges.astype(np.float32), intensities=np.zeros(0, dtype=np.float32))

    scans = {"/front/scan": laser("front_laser", scan.ranges[0], spec.angle_increment),
             "/rear/scan": laser("/rear_laser", scan.ranges[1][::-1], -spec.angle_increment)}
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    writer = Writer1(path) if ros1 else Writer(path, version=8, storage_plugin=StoragePlugin[storage.upper()])
    with writer:
        conn = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=store)
        writer.write(conn, 10**9, serialize(statics, "tf2_msgs/msg/TFMessage"))
        for topic, msg in scans.items():
            conn = writer.add_connection(topic, "sensor_msgs/msg/LaserScan", typestore=store)
            writer.write(conn, 10**9, serialize(msg, "sensor_msgs/msg/LaserScan"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3", "ros1"])
def test_a_bag_from_another_writer_replays(storage, tmp_path):
    bag = tmp_path / ("robot.bag" if storage == "ros1" else "robot")
    _write_foreign_bag(bag, storage)
    summary = replay(bag, tmp_path / "out", localizer="gr")
    assert summary["ros1"] == (storage == "ros1") and summary["beliefs"] == 0  # no odometry: no belief
    row = pd.read_csv(tmp_path / "out" / "estimates.csv").iloc[0]
    _, truth = _env_scan()
    assert row["valid"] and row["stamp_s"] == 1.0
    assert abs(row["x_m"] - truth.x) < 0.03 and abs(row["y_m"] - truth.y) < 0.01
    assert abs(row["yaw_rad"] - truth.yaw) < math.radians(1)
    with AnyReader([tmp_path / "out" / "bag"]) as reader:  # the input's topics plus the estimate
        assert sorted(reader.topics) == ["/front/scan", "/rear/scan", "/replay/estimate", "/tf_static"]


def test_extrinsic_flags_replace_tf_static(tmp_path):
    bag = tmp_path / "robot"
    _write_foreign_bag(bag, "mcap")
    with pytest.raises(ValueError, match="no /tf_static path from 'chassis' to 'front_laser'"):
        replay(bag, tmp_path / "out", frame="chassis")
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="FRAME=x,y,yaw"):
        replay(bag, tmp_path / "out", extrinsics=["front_laser=1,2"])


def test_bad_bags_give_clear_errors_and_no_output(recorded, tmp_path):
    bag, _ = recorded
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="no topic '/scan'"):
        replay(bag, out, scan_topics=["/scan"])
    with pytest.raises(ValueError, match="is nav_msgs/msg/Odometry, not sensor_msgs/msg/LaserScan"):
        replay(bag, out, scan_topics=["/odom"])
    with pytest.raises(ValueError, match="odometry topic '/tf' is tf2_msgs/msg/TFMessage"):
        replay(bag, out, odom_topic="/tf")
    with pytest.raises(ValueError, match="reads the truth"):
        replay(bag, out, localizer="oracle")
    with pytest.raises(FileNotFoundError):
        replay(tmp_path / "missing", out)
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    for f in bag.iterdir():
        data = f.read_bytes()
        (truncated / f.name).write_bytes(data[: len(data) // 2] if f.suffix == ".mcap" else data)
    with pytest.raises(ValueError, match="cannot read bag"):
        replay(truncated, out)
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"not a bag at all" * 100)
    with pytest.raises(ValueError, match="cannot read bag"):
        replay(garbage, out)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["garbage.bag", "truncated"]


def test_cli_record_and_replay(recorded, tmp_path, capsys):
    bag, _ = recorded
    assert main(["replay", str(bag), "--out", str(tmp_path / "r"), "--scan-topics", "/laser_0/scan"]) == 0
    assert "replayed" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["bag", "beliefs.csv", "estimates.csv",
                                                                "replay.json", "replay.png"]
    assert main(["replay", str(bag), "--out", str(tmp_path / "r"), "--scan-topics", "/nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cartdock: error:") and "/nope" in err and "\n" not in err
    assert main(["record", "--out", str(bag), "--episodes", "1"]) == 2
    assert "exists already" in capsys.readouterr().err


def test_round_trip_with_rotating_deskewed_lidars(tmp_path):
    lidar = LidarSpec(scan_period=0.1, phase_offsets=(0.0, 0.04))
    summary = record(tmp_path / "timed", scenario="SC", localizer="gr", episodes=2, lidar=lidar, deskew=True)
    result = replay(tmp_path / "timed", tmp_path / "out", localizer="gr")
    offline = pd.read_csv(tmp_path / "out" / "estimates.csv")
    assert result["deskewed_scans"] == len(offline) == summary["steps"]
    assert offline["stamp_s"].min() > 0  # the first episode starts late enough for its first scan's stamp
    online = np.concatenate([run["estimates"] for run in summary["episodes"]])
    np.testing.assert_array_equal(offline[["x_m", "y_m", "yaw_rad"]].to_numpy(), online)
    _, scan = _messages(tmp_path / "timed", "/laser_1/scan")[3]
    assert scan.time_increment == np.float32(lidar.time_increment) and scan.scan_time == np.float32(0.1)


def test_replay_tells_gr_the_bags_lidar(tmp_path):
    """A coarse, noisy lidar: GR online derives its Hough votes and band from the env's LidarSpec
    (3 votes at 300 beams, a 0.048 m band at sigma 12 mm); offline it must get the same from the
    bag (the beams) and ``lidar`` (the noise, which a LaserScan does not carry), and so give the
    online estimates bit for bit."""
    lidar = LidarSpec(n_beams=300, range_sigma=0.012, range_sigma_per_m=0.0)
    summary = record(tmp_path / "coarse", scenario="SC", localizer="gr", episodes=1, lidar=lidar)
    online = np.concatenate([run["estimates"] for run in summary["episodes"]])
    result = replay(tmp_path / "coarse", tmp_path / "out", localizer="gr", lidar=LidarSpec(range_sigma=0.012,
                                                                                           range_sigma_per_m=0.0))
    offline = pd.read_csv(tmp_path / "out" / "estimates.csv")[["x_m", "y_m", "yaw_rad"]].to_numpy()
    np.testing.assert_array_equal(offline, online)
    assert result["lidar"]["derived"] and result["lidar"]["n_beams"] == 300
    np.testing.assert_allclose(result["lidar"]["mounts"], [[m.x, m.y, m.yaw] for m in lidar.mounts], atol=1e-9)
    untold = replay(tmp_path / "coarse", tmp_path / "untold", localizer="gr")  # default noise: a 0.02 m band
    differs = pd.read_csv(tmp_path / "untold" / "estimates.csv")[["x_m", "y_m", "yaw_rad"]].to_numpy()
    assert untold["lidar"]["range_sigma_m"] == LidarSpec().range_sigma
    assert not np.array_equal(np.nan_to_num(differs), np.nan_to_num(online))


def test_record_leaves_nothing_behind_on_error(tmp_path):
    with pytest.raises(ValueError, match="scenario"):
        record(tmp_path / "bag", scenario="XX")
    with pytest.raises(ValueError, match="controller"):
        record(tmp_path / "bag", controller="nope")
    assert list(tmp_path.iterdir()) == []
