"""What each figure shows: panels, marks, intervals, labels and legends (behaviour, not pixels)."""

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.text import Text
from scipy.stats import norm

from dock_env import CartSpec, Pose2D, RobotSpec, TaskSpec
from dock_env.render import COLOURS, SceneView, format_signed, heading_label, robot_outline
from dock_env.scenarios import build_scene
from experiments.reporting import figures
from experiments.reporting.snapshots import estimate_verdict, recognition_figure
from experiments.studies.filters import plot_filter_study

SCENARIOS = ("SC", "SW", "DC", "TW")


def cell_trials(successes: dict[tuple[str, str], tuple[int, int]], rng_seed: int = 0) -> pd.DataFrame:
    """Trials with ``k`` successes out of ``n`` per (localizer, scenario); CL's errors spread over
    metres (a robot that never moves in TW), GR's over millimetres."""
    rng = np.random.default_rng(rng_seed)
    rows = []
    for (loc, sc), (k, n) in successes.items():
        for i in range(n):
            spread = 0.5 if loc == "gr" else 40.0
            x = -1260.0 if (loc == "cl" and sc == "TW") else rng.normal(0.0, spread)
            rows.append({"trial_id": f"{sc}-{loc}-{i}", "scenario": sc, "localizer": loc, "success": i < k,
                         "x_err_mm": x, "y_err_mm": rng.normal(0.0, spread),
                         "yaw_err_deg": rng.normal(0.0, spread / 10),
                         "start_y_mm": 50.0, "start_yaw_deg": 10.0, "rep": i,
                         "time_to_stop_s": np.nan if (loc == "cl" and sc == "TW") else 8.0})
    return pd.DataFrame(rows)


PAPER_LIKE = {**{("gr", s): (9, 9) for s in SCENARIOS}, ("cl", "SC"): (5, 9), ("cl", "SW"): (0, 9),
              ("cl", "DC"): (0, 9), ("cl", "TW"): (0, 9)}


@pytest.fixture(scope="module")
def trials() -> pd.DataFrame:
    return cell_trials(PAPER_LIKE)


def straight_runs(trials: pd.DataFrame, steps: int = 21, timeout_s: float = 40.0) -> pd.DataFrame:
    """One trajectory per trial: 8 s from x = -1260 mm to the stop point, or (no time_to_stop_s) a
    robot that stays at the start until ``timeout_s``; estimates off by 2 mm (GR) or 20 mm (CL)."""
    frames = []
    for r in trials.itertuples():
        stopped = not math.isnan(r.time_to_stop_s)
        t = np.linspace(0.0, 8.0 if stopped else timeout_s, steps)
        x = np.linspace(-1260.0, 0.0, steps) if stopped else np.full(steps, -1260.0)
        off = 2.0 if r.localizer == "gr" else 20.0
        frames.append(pd.DataFrame({"trial_id": r.trial_id, "scenario": r.scenario, "localizer": r.localizer,
                                    "t_s": t, "x_mm": x, "y_mm": 0.0, "yaw_deg": 0.0, "est_x_mm": x + off,
                                    "est_y_mm": -off, "est_yaw_deg": off / 10}))
    return pd.concat(frames, ignore_index=True)


def drawn(fig: Figure) -> Figure:
    fig.canvas.draw()
    return fig


def assert_legends_clear_of_axes(fig: Figure) -> None:
    drawn(fig)
    assert fig.legends, "the figure has no legend"
    for legend in fig.legends:
        box = legend.get_window_extent()
        for ax in fig.axes:
            if ax.get_visible():
                assert not box.overlaps(ax.get_window_extent()), "a legend covers an axes"


# ---------------------------------------------------------------------------------------------- success


def wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    z = norm.ppf(0.975)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_success_bars_carry_wilson_intervals(trials):
    ax = figures.success_rates_figure(trials).axes[0]
    segments = [seg for c in ax.collections if isinstance(c, LineCollection) for seg in c.get_segments()]
    intervals = sorted((round(seg[0][0], 6), seg[0][1], seg[1][1]) for seg in segments)
    assert len(intervals) == len(PAPER_LIKE)
    expected = sorted({wilson_by_hand(k, n) for k, n in PAPER_LIKE.values()})
    got = sorted({(round(lo, 9), round(hi, 9)) for _, lo, hi in intervals})
    assert got == [(round(100 * lo, 9), round(100 * hi, 9)) for lo, hi in expected]


def test_zero_success_is_visible_and_labelled(trials):
    fig = drawn(figures.success_rates_figure(trials))
    ax = fig.axes[0]
    stripes = [ln for ln in ax.lines if ln.get_gid() == "zero-rate"]
    assert len(stripes) == 3  # CL in SW, DC and TW
    for stripe in stripes:
        assert stripe.get_visible() and stripe.get_linewidth() >= 3
        assert stripe.get_color() == figures.METHOD_EDGE["cl"]
        assert set(stripe.get_ydata()) == {0.0}
        assert ax.get_ylim()[0] < 0.0  # the stripe sits above the axis line, not under it
    assert [t.get_text() for t in ax.texts].count("0/9") == 3
    assert_legends_clear_of_axes(fig)


# ---------------------------------------------------------------------------------------------- boxes


def test_box_plots_put_each_method_on_its_own_scale(trials):
    fig = figures.error_boxplots_figure(trials)
    assert len(fig.axes) == 2 * 3  # rows CL, GR x columns y, x, yaw
    cl_x, gr_x = fig.axes[1], fig.axes[4]
    assert "x_err: CL" in cl_x.get_title() and "x_err: GR" in gr_x.get_title()
    cl_span, gr_span = np.ptp(cl_x.get_ylim()), np.ptp(gr_x.get_ylim())
    assert cl_span > 1000 and gr_span < 0.05 * cl_span  # CL's -1,260 mm does not flatten GR's boxes
    assert any("tolerance off scale" in t.get_text() for t in gr_x.texts)


def test_box_plots_keep_the_significance_stars(trials):
    fig = drawn(figures.error_boxplots_figure(trials))
    cl_x = fig.axes[1]
    assert any(set(t.get_text()) == {"*"} for t in cl_x.texts)  # scenario-pair brackets within CL
    bottom_ticks = [t.get_text() for t in fig.axes[4].get_xticklabels()]
    assert bottom_ticks[0] == "SC\nns" and bottom_ticks[3].startswith("TW\n*")  # GR vs CL within each scenario
    assert_legends_clear_of_axes(fig)


# ---------------------------------------------------------------------------------------------- reduction


def test_error_reduction_labels_every_bar_and_keeps_the_legend_off_the_bars(trials):
    fig = drawn(figures.error_reduction_figure(trials))
    ax = fig.axes[0]
    red = figures.stats.error_reduction(trials)
    labels = {t.get_text() for t in ax.texts}
    assert f"{100 * red['x_err_mm']['per_scenario']['SW']['reduction']:.1f}" in labels
    assert f"{100 * red['overall']['mean_over_scenarios']:.1f}" in labels
    n_bars = sum(len(c) for c in ax.containers)
    assert n_bars == 4 * (len(SCENARIOS) + 1) and len(ax.texts) == n_bars
    assert ax.get_legend() is None
    assert_legends_clear_of_axes(fig)


# ---------------------------------------------------------------------------------------------- trajectories


def test_time_axis_ends_past_the_longest_stopped_run(trials):
    traj = straight_runs(trials)
    timed_out = figures.timed_out_trials(trials)
    assert timed_out == {f"TW-cl-{i}" for i in range(9)}
    fig = drawn(figures.trajectories_figure(traj, timed_out=timed_out))
    yaw_axes = fig.axes[len(SCENARIOS):]
    assert all(ax.get_xlim()[1] == pytest.approx(8.0 * 1.05) for ax in yaw_axes)
    tw_yaw = yaw_axes[SCENARIOS.index("TW")]
    assert sum(ln.get_marker() == ">" for ln in tw_yaw.lines) == 9
    assert any(t.get_text() == "runs to 40 s" for t in tw_yaw.texts)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"end pose", "stop point S"} <= set(legend) and any("timed out" in x for x in legend)
    assert_legends_clear_of_axes(fig)


def test_without_timeouts_the_time_axis_spans_every_run(trials):
    traj = straight_runs(trials)
    assert figures.time_window(traj, ()) == pytest.approx(1.05 * 40.0)


def test_trajectory_input_errors_name_the_problem(trials):
    with pytest.raises(ValueError, match="empty"):
        figures.trajectories_figure(straight_runs(trials).iloc[:0])
    with pytest.raises(ValueError, match="none of the trial_ids"):
        figures.trajectories_figure(straight_runs(trials), trial_ids=["nope"])
    with pytest.raises(ValueError, match="trials table is empty"):
        figures.success_rates_figure(trials.iloc[:0])


# ---------------------------------------------------------------------------------------------- paths


def test_paths_are_drawn_in_the_cart_frame_over_the_scene(trials):
    traj = straight_runs(trials)
    task = TaskSpec()
    fig = drawn(figures.paths_figure(traj, task=task))
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == list(SCENARIOS)
    for ax, sc in zip(axes, SCENARIOS, strict=True):
        parts = sum(len(s.parts) for s in build_scene(sc, CartSpec(), np.random.default_rng(0),
                                                      task.start_distance).solids)
        n_trials = traj.loc[traj["scenario"] == sc, "trial_id"].nunique()
        assert len(ax.patches) == parts + n_trials  # the scene, and one footprint per trial
        paths = [ln for ln in ax.lines if len(ln.get_xdata()) > 1]
        assert len(paths) == n_trials
    gr_sc = next(ln for ln in axes[0].lines if len(ln.get_xdata()) > 1 and ln.get_linestyle() == "-")
    np.testing.assert_allclose(gr_sc.get_xdata(), np.linspace(-1.26, 0.0, 21) - task.stop_distance)
    assert_legends_clear_of_axes(fig)


def test_end_footprint_is_the_robot_outline_at_the_end_pose(trials):
    traj = straight_runs(trials)
    robot = RobotSpec(width=0.5, length=0.8)
    ax = figures.paths_figure(traj[traj["scenario"] == "SC"], robot=robot).axes[0]
    footprint = ax.patches[-1].get_xy()[:4]
    expected = Pose2D(0.0 - TaskSpec().stop_distance, 0.0, 0.0).transform_points(np.array(robot.outline))
    np.testing.assert_allclose(footprint, expected)


def test_a_random_scene_shows_only_the_target_cart():
    assert len(figures.scene_solids("random", CartSpec(), TaskSpec())) == 2


# ---------------------------------------------------------------------------------------------- localisation


def test_localization_errors_by_hand():
    rows = [{"trial_id": "a", "scenario": "SC", "localizer": "gr", "t_s": 0.0, "x_mm": -300.0, "y_mm": 400.0,
             "yaw_deg": -179.0, "est_x_mm": -297.0, "est_y_mm": 390.0, "est_yaw_deg": 179.0},
            {"trial_id": "a", "scenario": "SC", "localizer": "gr", "t_s": 0.1, "x_mm": 0.0, "y_mm": 0.0,
             "yaw_deg": 0.0, "est_x_mm": np.nan, "est_y_mm": np.nan, "est_yaw_deg": np.nan}]
    err = figures.localization_errors(rows)
    assert err["distance_m"].tolist() == pytest.approx([0.5, 0.0])
    assert err.loc[0, ["abs_x_mm", "abs_y_mm", "abs_yaw_deg"]].tolist() == pytest.approx([3.0, 10.0, 2.0])
    assert err.loc[1, ["abs_x_mm", "abs_y_mm", "abs_yaw_deg"]].isna().all()  # no estimate that step


def test_binned_quartiles_by_hand():
    q = figures.binned_quartiles(np.array([0.01, 0.02, 0.03, 0.04, 0.07, 0.12]),
                                 np.array([1.0, 2.0, 3.0, np.nan, 9.0, 5.0]), bin_m=0.05, min_count=3)
    assert q["centre"].tolist() == pytest.approx([0.025]) and q["n"].tolist() == [3]
    assert q[["q25", "q50", "q75"]].iloc[0].tolist() == pytest.approx([1.5, 2.0, 2.5])


def test_localization_figure_has_a_line_per_method_and_error(trials):
    fig = drawn(figures.localization_error_figure(straight_runs(trials)))
    assert len(fig.axes) == 3
    for ax in fig.axes:
        assert ax.get_yscale() == "log" and len(ax.lines) == 2
        assert ax.get_xlim()[0] > ax.get_xlim()[1]  # distance shrinks to the right, as the robot approaches
    gr_x = next(ln for ln in fig.axes[0].lines if ln.get_linestyle() == "-")
    assert set(gr_x.get_ydata()) == {2.0}
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "CL (0 %)" in legend  # the share of steps without an estimate
    assert_legends_clear_of_axes(fig)


def test_localization_figure_names_a_missing_estimate_column(trials):
    with pytest.raises(ValueError, match="est_yaw_deg"):
        figures.localization_error_figure(straight_runs(trials).drop(columns=["est_yaw_deg"]))


def test_write_figures_writes_the_new_figures(tmp_path, trials):
    paths = figures.write_figures(trials, tmp_path, trajectories=straight_runs(trials))
    assert [p.name for p in paths] == list(figures.FIGURE_FILES.values())
    for p in paths:
        img = imread(p)
        assert img.shape[1] <= figures.PAGE_WIDTH_IN * figures.DPI + 1  # shown at natural size in the report


# ---------------------------------------------------------------------------------------------- filter study


def test_filter_study_uses_log_scales_and_shows_zero(tmp_path):
    rows = []
    for loc, base in (("gr", 0.1), ("cl", 60.0)):
        for k, ctrl in enumerate(("pid", "pid+ekf")):
            rows.append({"condition": "paper", "localizer": loc, "controller": ctrl, "n": 8,
                         "success_pct": 0.0 if loc == "cl" else 100.0, "y_err_std_mm": 0.0 if k else base,
                         "x_err_abs_mean_mm": base, "belief_y_jitter_mm": base})
    path = plot_filter_study(pd.DataFrame(rows), tmp_path / "filters.png")
    assert imread(path).shape[1] <= figures.PAGE_WIDTH_IN * figures.DPI + 1
    with pytest.raises(ValueError, match="belief_y_jitter_mm"):
        plot_filter_study(pd.DataFrame(rows).drop(columns=["belief_y_jitter_mm"]), tmp_path / "x.png")
    with pytest.raises(ValueError, match="empty"):
        plot_filter_study(pd.DataFrame(rows).iloc[:0], tmp_path / "x.png")


# ---------------------------------------------------------------------------------------------- snapshots


@pytest.fixture(scope="module")
def recognition() -> Figure:
    return drawn(recognition_figure(scenarios=("SC", "TW")))


def test_recognition_says_which_scan_and_explains_its_marks(recognition):
    title = recognition._suptitle.get_text()
    for needle in ("step 0", "t = 0.0 s", "+50 mm", "+10°", "1.36 m before the cart mouth", "from the stop point"):
        assert needle in title, needle
    assert len(recognition.axes) == 4
    titles = [ax.get_title() for ax in recognition.axes]
    assert titles[0].startswith("SC, GR: error") and titles[3] == "TW, CL: no cart found"
    legend = [t.get_text() for t in recognition.legends[0].get_texts()]
    assert len(legend) == len(set(legend))
    for needle in ("scan points", "C true (black, dashed)", "C estimated (x red, y green)", "left rail",
                   "matched key points", "mean regression", "selected cluster (large dots)"):
        assert needle in legend, needle
    assert_legends_clear_of_axes(recognition)


def test_recognition_panels_carry_no_overprinting_labels(recognition):
    for ax in recognition.axes:
        assert not [t for t in ax.texts if isinstance(t, Text) and t.get_text()]
        assert ax.get_xlim() == recognition.axes[0].get_xlim()  # one scale for every panel


def test_estimate_verdict_never_prints_negative_zero():
    class Estimate:
        pose = Pose2D(1.0003, -0.0004, math.radians(-0.01))

    assert estimate_verdict(Estimate(), Pose2D(1.0, 0.0, 0.0)) == "error x +0 mm, y +0 mm, yaw +0.0°"
    assert estimate_verdict(None, Pose2D(1.0, 0.0, 0.0)) == "no cart found"


# ---------------------------------------------------------------------------------------------- demo frame


def test_signed_numbers_never_print_negative_zero():
    assert format_signed(-0.4) == "+0" and format_signed(-0.6) == "-1" and format_signed(0.04, 1) == "+0.0"
    assert format_signed(-0.04, 1) == "+0.0" and format_signed(-0.0) == "+0"
    label = heading_label(Pose2D(-0.0004, -0.0002, math.radians(-0.02)))
    assert label == "x=+0 mm  y=+0 mm  yaw=+0.0 deg" and "-0" not in label


@pytest.fixture(scope="module")
def frame():
    view = SceneView()
    robot = Pose2D(-1.5, 0.0, 0.0)
    image = view.draw((), robot_outline(robot, RobotSpec().outline), np.zeros((0, 2)), Pose2D(0.3, 0.5, 0.0),
                      Pose2D(-0.7, 0.0, 0.0), np.zeros((0, 2)))
    return view, robot, image


def _colour_at(view, image, xy):
    u, v = view.to_pixels([xy])[0]
    return tuple(int(c) for c in image[v, u])


def _near(view, image, xy, colour, tol=30):
    """Whether a pixel within one of ``xy`` has ``colour`` (give or take the anti-aliasing)."""
    u, v = view.to_pixels([xy])[0]
    patch = image[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(int)
    return bool((np.abs(patch - np.array(colour)).max(axis=1) <= tol).any())


def test_scene_frame_marks_heading_and_true_frame(frame):
    view, robot, image = frame
    half = RobotSpec().length / 2
    assert _colour_at(view, image, (robot.x + half - 0.03, 0.0)) == COLOURS["robot"]  # the heading triangle
    assert _colour_at(view, image, (robot.x - half + 0.03, 0.0)) == COLOURS["background"]  # nothing at the back
    assert _near(view, image, (0.15, 0.0), COLOURS["truth"])  # true C at the world origin
    assert _near(view, image, (0.45, 0.5), COLOURS["estimate"])  # estimated C where it was put


def test_scene_frame_has_a_legend_and_a_scale_bar(frame):
    view, _, image = frame
    h, w = image.shape[:2]
    legend = image[h // 2:, : w // 4].reshape(-1, 3)
    for key in ("rail", "wall", "pallet", "robot", "trail", "points", "stop", "estimate"):
        assert (legend == COLOURS[key]).all(axis=1).any(), key
    bar_row = image[h - 16, :, :]
    dark = np.flatnonzero((bar_row == COLOURS["text"]).all(axis=1))
    assert dark.max() - dark.min() == pytest.approx(0.5 * view.scale, abs=2)  # the 0.5 m bar, end ticks 2 px wide


@pytest.mark.parametrize(("label", "tick"), [("pid", "raw"), ("pid+ekf", "+ekf"), ("pid_fast", "fast raw"),
                                             ("pid_fast+ekf_far_end", "fast +ekf_far_end"), ("graceful", "graceful"),
                                             ("ppo+ukf", "ppo+ukf"), ("pkg.mod:Ctrl+ekf", "pkg.mod:Ctrl+ekf")])
def test_controller_ticks_name_pids_belief_stage_and_preset(label, tick):
    from experiments.reporting.figures import controller_tick

    assert controller_tick(label) == tick
