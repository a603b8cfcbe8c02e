"""The plot helper, the benchmark's output shape, and CL's grid-cell DBSCAN against point-level DBSCAN."""

import math

import matplotlib
import numpy as np
import pytest
from sklearn.cluster import DBSCAN
from sklearn.metrics import adjusted_rand_score

import localizers
from dock_env.scenarios import PAPER_START_OFFSETS
from localizers.bench import bench_localizers, bench_scans, format_table
from localizers.cl import CLParams, cluster_points
from localizers.plot import plot_estimate
from localizers.scans import ScanSimulator, resample

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@pytest.fixture(scope="module")
def dc_scan():
    sim = ScanSimulator("DC")
    return sim.scan(sim.pose_before_mouth(1.36, PAPER_START_OFFSETS[0]), np.random.default_rng(0))


@pytest.mark.parametrize("name", ["gr", "cl"])
def test_plot_draws_points_lines_and_frames(dc_scan, name):
    est = localizers.make(name).estimate(dc_scan.points)
    fig, ax = plt.subplots()
    plot_estimate(ax, dc_scan.points, est, dc_scan.truth, title=name)
    n_lines = len(est.debug["lines"])
    # points + 3 frames x 2 axes + the localizer's lines (GR: every Hough line and its end circles)
    assert len(ax.lines) >= 1 + 6 + n_lines
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert ("left rail" in legend) if name == "gr" else ("mean regression" in legend)
    plt.close(fig)
    fig, ax = plt.subplots()
    plot_estimate(ax, dc_scan.points, None)  # no estimate: points and the robot frame only
    assert len(ax.lines) == 3
    plt.close(fig)


def test_grid_cell_dbscan_partitions_like_point_dbscan():
    for scenario in ("SC", "SW", "DC", "TW"):
        sim = ScanSimulator(scenario)
        for d in (1.36, 0.45):
            pts = sim.scan(sim.pose_before_mouth(d, PAPER_START_OFFSETS[1]), np.random.default_rng(1)).points
            exact = DBSCAN(eps=0.3, min_samples=3).fit_predict(pts)
            assert adjusted_rand_score(exact, cluster_points(pts, 0.3, 3, CLParams().cell)) > 0.99
            np.testing.assert_array_equal(cluster_points(pts, 0.3, 3, 0.0), exact)


def test_resample_and_bench_scans_have_the_requested_size():
    pts = np.arange(20.0).reshape(10, 2)
    np.testing.assert_array_equal(resample(pts, 5), pts[::2])
    assert all(len(s) == 300 for s in bench_scans(300))


def test_bench_reports_every_variant_and_reference_at_every_size():
    result = bench_localizers(sizes=(200, 400), repeats=1)
    for group in ("localizers", "reference"):
        for per_size in result[group].values():
            assert set(per_size) == {"200", "400"}
            assert all(0 < v["median_ms"] <= v["p95_ms"] for v in per_size.values())
    assert set(result["localizers"]) == {"gr", "gr_faithful", "cl", "gr_prior"}
    assert result["found"]["gr"]["400"] == 1.0 and result["found"]["gr_prior"]["400"] == 1.0
    assert "cv2.HoughLinesP" in format_table(result) and math.isfinite(result["poses"])
