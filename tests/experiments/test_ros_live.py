"""The live nodes over DDS, each test on a DDS domain of its own, every wait bounded (needs the 'dds'
extra: cyclonedds, rosbags)."""

import itertools
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from experiments.ros import idl  # noqa: E402
from experiments.ros import messages as m  # noqa: E402
from experiments.ros.dds import MAX_DOMAIN_ID, SENSOR_DATA, Node, domain_id  # noqa: E402
from experiments.ros.detect import DetectTopics, detector  # noqa: E402
from experiments.ros.latency import detect_bag  # noqa: E402
from experiments.ros.pipeline import MissingTransformError  # noqa: E402
from experiments.ros.record import record  # noqa: E402
from experiments.ros.replay import replay  # noqa: E402
from experiments.ros.scans import ScanMessage, quaternion_yaw, stamp_ns  # noqa: E402

_domains = itertools.count()


@pytest.fixture
def domain() -> int:
    """A domain no other test (nor another xdist worker) uses at the same time."""
    return 1 + (os.getpid() * 7 + next(_domains)) % MAX_DOMAIN_ID


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """Two DC episodes recorded with GR and PID + EKF (the second after the episode gap)."""
    out = tmp_path_factory.mktemp("live") / "dc"
    record(out, scenario="DC", localizer="gr", controller="pid+ekf", episodes=2, seed=1)
    return out


def _cartdock(domain: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "experiments.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "ROS_DOMAIN_ID": str(domain)})


def test_live_detect_gives_the_replays_estimates(bag, domain, tmp_path):
    """The bag's messages over DDS into a `cartdock ros detect` process: the same estimates, at the
    same stamps, as `cartdock replay` of the bag (the pipeline is the same; the pose travels as
    float64 with its yaw in a quaternion)."""
    replay(bag, tmp_path / "replay", localizer="gr", filter="ekf")
    offline = pd.read_csv(tmp_path / "replay" / "estimates.csv")
    run = detect_bag(bag, domain, ["--filter", "ekf"], timeout=60)
    assert run.returncode == 0, run.stdout
    assert f"{len(offline)} merged scans, {int(offline['valid'].sum())} estimates" in run.stdout
    live = np.array([[stamp_ns(p.header) / 1e9, p.pose.position.x, p.pose.position.y,
                      quaternion_yaw(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                     p.pose.orientation.w)] for p in run.poses])
    expected = offline[offline["valid"]][["stamp_s", "x_m", "y_m", "yaw_rad"]].to_numpy()
    assert live.shape == expected.shape and len(live) > 100
    np.testing.assert_allclose(live, expected, rtol=0, atol=1e-9)
    assert [int(d["n_points"]) for d in run.diagnostics] == offline["n_points"].tolist()
    assert all(float(d["latency_ms"]) > 0 for d in run.diagnostics)
    assert {p.header.frame_id for p in run.poses} == {"base_link"}


def test_detect_errors_on_a_missing_topic_after_its_timeout(domain):
    process = _cartdock(domain, "ros", "detect", "--timeout", "1", "--scan-topics", "/front/scan")
    _, err = process.communicate(timeout=60)
    assert process.returncode == 2
    assert err.strip().startswith("cartdock: error: no message on /front/scan, /odom within 1 s on DDS domain "
                                  f"{domain}") and "\n" not in err.strip()


def test_detect_errors_on_a_laser_frame_without_transform_after_its_timeout(domain):
    node = detector(scan_topics=["/front/scan"], topics=DetectTopics(odom=""), timeout=1.0, domain=domain)
    publisher = Node(domain)
    writer = publisher.writer("/front/scan", idl.LaserScan, SENSOR_DATA)
    publisher.wait_for_readers([writer], 10)
    scan = idl.to_idl(m.laser_scan(ScanMessage("laser_9", 0, np.float32(-3), np.float32(3), np.float32(0.01),
                                               np.float32(0), np.float32(0), np.float32(0.1), np.float32(10),
                                               np.ones(601, dtype=np.float32))))
    start = time.monotonic()

    def stop() -> bool:
        writer.write(scan)
        return time.monotonic() - start > 10
    with pytest.raises(MissingTransformError, match="'laser_9'.*pass --extrinsic laser_9=x,y,yaw"):
        node.spin(stop)
    assert time.monotonic() - start < 5


def test_detect_ends_cleanly_on_ctrl_c(domain):
    process = _cartdock(domain, "ros", "detect", "--timeout", "60")
    assert "Ctrl-C ends" in process.stdout.readline()
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0 and "0 merged scans" in out and err == ""


def test_ros_domain_id():
    assert domain_id({}) == 0 and domain_id({"ROS_DOMAIN_ID": " 42 "}) == 42
    for bad in ("-1", "233", "x"):
        with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer in \\[0, 232\\]"):
            domain_id({"ROS_DOMAIN_ID": bad})
