"""The live nodes over DDS, each test on a DDS domain of its own, every wait bounded (needs the 'dds'
extra: cyclonedds, rosbags)."""

import itertools
import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import controllers
import dock_env
from dock_env.geometry import Pose2D

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")

from experiments.ros import idl  # noqa: E402
from experiments.ros import messages as m  # noqa: E402
from experiments.ros.dds import LATCHED, MAX_DOMAIN_ID, SENSOR_DATA, Node, domain_id  # noqa: E402
from experiments.ros.detect import DetectTopics, detector  # noqa: E402
from experiments.ros.latency import detect_bag  # noqa: E402
from experiments.ros.pipeline import MissingTransformError  # noqa: E402
from experiments.ros.record import record  # noqa: E402
from experiments.ros.replay import replay  # noqa: E402
from experiments.ros.scans import ScanMessage, quaternion_yaw, stamp_ns  # noqa: E402
from experiments.runner.spec import trial_seed  # noqa: E402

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
    publisher = Node(domain)
    writer = publisher.writer("/rear/scan", idl.LaserScan, SENSOR_DATA)  # published, but not what is asked for
    node = detector(scan_topics=["/front/scan"], timeout=1.0, domain=domain)
    start = time.monotonic()
    with pytest.raises(ValueError, match=f"^no message on /front/scan, /odom within 1 s on DDS domain {domain} "
                                         "\\(topics published there: /rear/scan; ROS_DOMAIN_ID sets the domain\\)$"):
        node.spin(lambda: time.monotonic() - start > 10)
    assert time.monotonic() - start < 5 and writer.get_matched_subscriptions() == []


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


def test_detect_merges_scans_that_came_before_their_transform(domain):
    node = detector(scan_topics=["/front/scan"], topics=DetectTopics(odom=""), timeout=30.0, domain=domain)
    publisher = Node(domain)
    scans = publisher.writer("/front/scan", idl.LaserScan, SENSOR_DATA)
    static = publisher.writer("/tf_static", idl.TFMessage, LATCHED)
    publisher.wait_for_readers([scans, static], 10)
    deadline = time.monotonic() + 10
    while not node.node.readers["/front/scan"].get_matched_publications():  # both sides know each other
        assert time.monotonic() < deadline
        time.sleep(0.01)
    scans.write(idl.to_idl(m.laser_scan(ScanMessage("laser_9", 0, np.float32(-3), np.float32(3), np.float32(0.01),
                                                    np.float32(0), np.float32(0), np.float32(0.1), np.float32(10),
                                                    np.ones(601, dtype=np.float32)))))
    start = time.monotonic()

    def stop() -> bool:
        if node.scans == 0 and time.monotonic() - start > 0.5:
            static.write(idl.to_idl(m.tf_message([m.transform(0, "base_link", "laser_9", Pose2D(0.3, 0.0, 0.0))])))
        return node.scans > 0 or time.monotonic() - start > 10
    node.spin(stop)
    assert node.scans == 1 and node.pipeline.extrinsics["laser_9"].translation.tolist() == [0.3, 0.0]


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


def _closed_loop(domain: int, scenario: str, episodes: int, tmp_path) -> list[dict]:
    """sim -> detect -> pid -> sim, lock-stepped, as three processes; the sim's episodes."""
    nodes = [_cartdock(domain, "ros", "detect", "--timeout", "60"),
             _cartdock(domain, "ros", "pid", "--lockstep", "--timeout", "60")]
    sim = _cartdock(domain, "ros", "sim", "--lockstep", "--scenario", scenario, "--episodes", str(episodes),
                    "--timeout", "60", "--out", str(tmp_path / "sim.json"))
    try:
        out, err = sim.communicate(timeout=60 + 10 * episodes)
        assert sim.returncode == 0, err
    finally:
        for node in nodes:
            node.send_signal(signal.SIGINT)
        outputs = [node.communicate(timeout=60) for node in nodes]
    assert [node.returncode for node in nodes] == [0, 0], outputs
    results = json.loads((tmp_path / "sim.json").read_text())
    assert len(results) == episodes and "merged scans" in outputs[0][0]
    assert f"{sum(e['steps'] + 1 for e in results)} commands sent" in outputs[1][0]  # one per published step
    return results


def _in_process(scenario: str, episode: int):
    """The same trial in one process: the env's own GR localization stage and PID, as `cartdock paper`."""
    start, rep = episode % len(dock_env.PAPER_START_OFFSETS), episode // len(dock_env.PAPER_START_OFFSETS)
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer="gr")
    return controllers.run_trial(env, controllers.make("pid"), seed=trial_seed(0, "paper", scenario, start, rep),
                                 start_offset=dock_env.PAPER_START_OFFSETS[start])


def _assert_docks_as_in_process(scenario: str, episodes: list[dict]) -> None:
    for episode in episodes:
        expected = _in_process(scenario, episode["episode"])
        assert episode["success"] == expected.success
        np.testing.assert_allclose(episode["stop_errors"][:2], expected.stop_errors[:2], rtol=0, atol=1e-3)
        assert abs(episode["stop_errors"][2] - expected.stop_errors[2]) < 1e-3  # rad


def test_the_lockstepped_closed_loop_docks_as_the_in_process_pipeline(domain, tmp_path):
    episodes = _closed_loop(domain, "DC", 2, tmp_path)
    assert [e["episode"] for e in episodes] == [0, 1] and all(e["success"] for e in episodes)
    _assert_docks_as_in_process("DC", episodes)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["SC", "SW", "DC", "TW"])
def test_the_closed_loop_on_the_paper_protocol(scenario, domain, tmp_path):
    _assert_docks_as_in_process(scenario, _closed_loop(domain, scenario, 9, tmp_path))
