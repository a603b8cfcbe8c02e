"""The scan pipeline that replay and the live detector share: its errors (needs rosbags for messages)."""

import numpy as np
import pytest

pytest.importorskip("rosbags")

from dock_env.geometry import Pose2D  # noqa: E402
from experiments.ros import messages as m  # noqa: E402
from experiments.ros.pipeline import MissingTransformError, ScanPipeline, scan_localizer  # noqa: E402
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
