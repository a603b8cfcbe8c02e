"""The scan pipeline that replay and the live detector share: its errors (needs rosbags for messages)."""

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402

from dock_env.geometry import Pose2D, compose  # noqa: E402
from experiments.ros import messages as m  # noqa: E402
from experiments.ros.pipeline import MissingTransformError, ScanPipeline, scan_localizer  # noqa: E402
from experiments.ros.record import record  # noqa: E402
from experiments.ros.scans import ScanMessage  # noqa: E402


def _scan(frame: str, n: int, stamp: int = 0):
    return m.laser_scan(ScanMessage(frame, stamp, np.float32(-np.pi), np.float32(np.pi), np.float32(2 * np.pi / n),
                                    np.float32(0), np.float32(0), np.float32(0.15), np.float32(12),
                                    np.full(n, 2.0, dtype=np.float32)))


def _pipeline(**kwargs) -> ScanPipeline:
    return ScanPipeline(scan_localizer("gr"), ["/a", "/b"], "base_link", **kwargs)


def test_a_frame_without_extrinsic_names_it_and_the_fix():
    pipeline = _pipeline()
    pipeline.add_static(m.tf_message([m.transform(0, "base_link", "laser_a", Pose2D(0.3, 0.2, 0.5))]))
    assert pipeline.scan("/a", _scan("laser_a", 360), 0) is None
    with pytest.raises(MissingTransformError, match="no /tf_static path from 'base_link' to 'laser_b' "
                                                    "\\(known frames: laser_a\\); pass --extrinsic laser_b=x,y,yaw"):
        pipeline.scan("/b", _scan("laser_b", 360), 0)
    pipeline.add_static(m.tf_message([m.transform(0, "base_link", "laser_b", Pose2D(0.3, -0.2, -0.5))]))
    localized = pipeline.merge(0)  # the scans waited for the transform
    assert localized is not None and localized.n_points == 720
    assert pipeline.merge(0) is None  # and were taken


def test_a_beam_count_change_mid_stream_is_an_error():
    pipeline = _pipeline(extrinsics={})
    pipeline.add_static(m.tf_message([m.transform(0, "base_link", f"laser_{u}", Pose2D(0.3, 0.2 - 0.4 * j, 0.0))
                                      for j, u in enumerate("ab")]))
    pipeline.scan("/a", _scan("laser_a", 360), 0)
    localized = pipeline.scan("/b", _scan("laser_b", 360), 0)
    assert localized is not None and localized.n_points == 720  # a ring of 2 m returns from each unit
    with pytest.raises(ValueError, match="/b: a LaserScan of 361 beams after scans of 360"):
        pipeline.scan("/b", _scan("laser_b", 361, 10**8), 10**8)


def test_truth_localizers_and_empty_topics_are_refused():
    with pytest.raises(ValueError, match="reads the truth"):
        scan_localizer("oracle")
    with pytest.raises(ValueError, match="unknown localizer 'nope'"):
        scan_localizer("nope")
    with pytest.raises(ValueError, match="scan_topics"):
        ScanPipeline(scan_localizer("gr"), [])


def _first_estimate(bag, prior: Pose2D | None):
    """The estimate of the bag's first merged scan, with ``prior`` (5 cm, 0.05 rad) handed before it."""
    pipeline = ScanPipeline(scan_localizer("gr"), ["/laser_0/scan", "/laser_1/scan"])
    if prior is not None:
        pipeline.prior(m.pose_with_covariance(0, "base_link", prior, np.diag([0.05**2, 0.05**2, 0.05**2])))
    with AnyReader([bag], default_typestore=m.TYPESTORE) as reader:
        for connection, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/tf_static":
                pipeline.add_static(msg)
            elif connection.topic in pipeline.scan_topics:
                localized = pipeline.scan(connection.topic, msg, t_ns)
                if localized is not None:
                    return localized.estimate
    raise AssertionError("no merged scan")


def test_a_prior_makes_gr_choose_the_cart_it_expects(tmp_path):
    """DC: an identical cart stands 0.82 m to the target's right (C's -y). GR alone finds the target
    ahead; told a prior at the neighbour, it returns the neighbour."""
    record(tmp_path / "dc", scenario="DC", localizer="gr", episodes=1)
    target = _first_estimate(tmp_path / "dc", None).pose
    neighbour = compose(target, Pose2D(0.0, -0.82, 0.0))
    chosen = _first_estimate(tmp_path / "dc", neighbour).pose
    assert np.hypot(chosen.x - neighbour.x, chosen.y - neighbour.y) < 0.03
    assert np.hypot(chosen.x - target.x, chosen.y - target.y) > 0.7


def test_a_prior_in_another_frame_or_without_covariance_is_refused():
    pipeline = _pipeline()
    with pytest.raises(ValueError, match="prior: a pose in 'odom'; the scans are merged into 'base_link'"):
        pipeline.prior(m.pose_with_covariance(0, "odom", Pose2D(1, 0, 0), np.eye(3)))
    with pytest.raises(ValueError, match="covariance is unknown"):
        pipeline.prior(m.pose_with_covariance(0, "base_link", Pose2D(1, 0, 0), None))
    with pytest.raises(ValueError, match="positive definite"):
        pipeline.prior(m.pose_with_covariance(0, "base_link", Pose2D(1, 0, 0), np.zeros((3, 3))))


def test_a_cycle_in_tf_static_is_an_error():
    pipeline = _pipeline()
    pipeline.add_static(m.tf_message([m.transform(0, "mount", "laser_a", Pose2D(0.1, 0, 0)),
                                      m.transform(0, "laser_a", "mount", Pose2D(-0.1, 0, 0))]))
    with pytest.raises(ValueError, match="/tf_static has a cycle through 'laser_a' above 'laser_a'"):
        pipeline.extrinsic("laser_a")
