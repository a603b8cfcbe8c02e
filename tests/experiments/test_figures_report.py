"""the figures and The report: PNGs written, report self-contained, writes atomic."""

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from experiments.analysis import stats
from experiments.reporting import figures, report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SCENARIOS = ("SC", "SW", "DC", "TW")
STARTS = ((50.0, 10.0), (-50.0, -10.0), (0.0, 0.0))


def make_trials(seed: int = 0, reps: int = 2) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for k, sc in enumerate(SCENARIOS):
        for loc in ("gr", "cl"):
            for si, (y0, yaw0) in enumerate(STARTS):
                for rep in range(reps):
                    sd = 3.0 if loc == "gr" else 12.0 * (k + 1)
                    shift = 0.0 if loc == "gr" else 10.0 * (k + 1)
                    x, y, yaw = rng.normal(0, sd), rng.normal(shift, sd), rng.normal(shift / 10, sd / 10)
                    rows.append({"trial_id": f"paper-{sc}-{loc}-pid-s{si}-r{rep}", "condition": "paper",
                                 "scenario": sc, "localizer": loc, "controller": "pid", "start_y_mm": y0,
                                 "start_yaw_deg": yaw0, "rep": rep, "seed": 100 * si + rep,
                                 "success": bool(abs(x) <= 35 and abs(y) <= 35 and abs(yaw) <= 4), "collided": False,
                                 "x_err_mm": x, "y_err_mm": y, "yaw_err_deg": yaw, "steps": 120,
                                 "loc_ms_median": 2.0 if loc == "gr" else 0.5})
    return pd.DataFrame(rows)


def make_trajectories(trials: pd.DataFrame) -> pd.DataFrame:
    t = np.linspace(0.0, 12.0, 25)
    frames = []
    for r in trials.itertuples():
        off = 0.5 if r.localizer == "gr" else 10.0  # estimate - truth, mm and 0.1 deg
        x, y = -1360.0 * (1 - t / 12.0), r.start_y_mm * np.exp(-t / 3) + r.y_err_mm * (t / 12.0)
        yaw = r.start_yaw_deg * np.exp(-t / 3) + r.yaw_err_deg * (t / 12.0)
        frames.append(pd.DataFrame({"trial_id": r.trial_id, "scenario": r.scenario, "localizer": r.localizer,
                                    "controller": r.controller, "t_s": t, "x_mm": x, "y_mm": y, "yaw_deg": yaw,
                                    "est_x_mm": x + off, "est_y_mm": y - off, "est_yaw_deg": yaw + off / 10}))
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="module")
def trials() -> pd.DataFrame:
    return make_trials()


@pytest.fixture(scope="module")
def summary(trials) -> dict:
    return stats.summarize(trials)


def assert_png(path, min_bytes: int = 10_000):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > min_bytes
    img = imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 300
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas


def _results_dir(d, trials, summary):
    d.mkdir(parents=True)
    trials.to_csv(d / "trials.csv", index=False)
    stats.write_summary_json(summary, d / "summary.json")
    (d / "manifest.json").write_text(json.dumps({"base_seed": 0, "git_commit": "0123abcd", "versions":
                                                 {"numpy": "2.0"}}))
    paths = figures.write_figures(trials, d / "figures", summary=summary, trajectories=make_trajectories(trials))
    return d, paths


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, trials, summary):
    """A results directory with every figure drawn once, shared by the tests below (read-only)."""
    return _results_dir(tmp_path_factory.mktemp("rendered") / "results", trials, summary)


def test_write_figures_writes_valid_pngs(rendered):
    _, paths = rendered
    assert [p.name for p in paths] == list(figures.FIGURE_FILES.values())
    for p in paths:
        assert_png(p)


def test_figure_function_returns_its_path_and_makes_dirs(tmp_path, trials):
    p = figures.plot_success_rates(trials, tmp_path / "a" / "b" / "success.png")
    assert p == tmp_path / "a" / "b" / "success.png"
    assert_png(p)
    assert [f.name for f in (tmp_path / "a" / "b").iterdir()] == ["success.png"]


def test_trajectory_selection(trials):
    traj = make_trajectories(trials)
    chosen = figures.select_trajectories(traj.to_dict("records"), trials)
    assert chosen["trial_id"].nunique() == len(SCENARIOS) * 2
    assert chosen["trial_id"].str.endswith("-s0-r0").all()  # start (+50 mm, +10 deg), first repetition


def test_figures_survive_degenerate_tables(tmp_path):
    df = make_trials(reps=1)
    only_gr = df[df["localizer"] == "gr"].copy()
    only_gr.loc[only_gr.index[0], "y_err_mm"] = np.nan
    assert_png(figures.plot_error_boxplots(only_gr, tmp_path / "gr_box.png"), min_bytes=5_000)
    assert_png(figures.plot_error_reduction(only_gr, tmp_path / "gr_red.png"), min_bytes=5_000)
    tiny = df[(df["scenario"] == "SC")].copy()
    tiny["y_err_mm"] = 1.0  # zero variance: no statistics, the figure is still drawn
    assert_png(figures.plot_error_boxplots(tiny, tmp_path / "tiny_box.png"), min_bytes=5_000)


def test_trajectory_schema_is_checked(tmp_path):
    with pytest.raises(ValueError, match="t_s.*yaw_deg"):
        figures.plot_trajectories([{"trial_id": "a", "scenario": "SC", "localizer": "gr", "x_mm": 0, "y_mm": 0}],
                                  tmp_path / "t.png")
    with pytest.raises(ValueError, match="trial_id"):
        figures.select_trajectories(make_trajectories(make_trials(reps=1)),
                                    make_trials(reps=1).drop(columns=["trial_id"]))
    assert not (tmp_path / "t.png").exists()


def _leftovers(directory):
    return [p.name for p in directory.iterdir() if p.name.endswith(".tmp")]


def test_interrupted_figure_write_leaves_no_partial_file(tmp_path, trials, monkeypatch):
    target = tmp_path / "success.png"

    def broken_savefig(self, fname, *args, **kwargs):
        fname.write(PNG_MAGIC + b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        figures.plot_success_rates(trials, target)
    assert not target.exists() and _leftovers(tmp_path) == []


def test_interrupted_write_keeps_the_old_version(tmp_path, trials, monkeypatch):
    target = tmp_path / "success.png"
    figures.plot_success_rates(trials, target)
    old = target.read_bytes()

    def broken_fsync(fd):
        raise OSError("power cut")  # after the bytes went to the temporary file, before the rename

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="power cut"):
        figures.plot_success_rates(trials.assign(success=False), target)
    assert target.read_bytes() == old and _leftovers(tmp_path) == []


def test_report_is_self_contained_with_tables_and_images(rendered):
    d, _ = rendered
    path = report.write_report(d)
    assert path == d / "report.html"
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert text.count('src="data:image/png;base64,') == len(figures.FIGURE_FILES)
    assert "src=\"figures/" not in text and "<link" not in text  # nothing outside the file
    for needle in ("Ours beside the paper", "74.6 %", "Success rate", "method:scenario", "Levene (center=median)",
                   "p Holm", "Shaffer", "0123abcd", "base_seed", "GR SC"):
        assert needle in text, needle
    md = (d / "report.md").read_text()
    assert "| section | quantity | ours | paper |" in md and "](figures/error_boxplots.png)" in md
    assert _leftovers(d) == []


def test_report_from_summary_json_only_and_missing_inputs(tmp_path, summary):
    d = tmp_path / "only_summary"
    d.mkdir()
    stats.write_summary_json(summary, d / "summary.json")
    text = report.write_report(d, markdown=False).read_text()
    assert "Ours beside the paper" in text and "No manifest.json" in text and "No figures" in text
    assert not (d / "report.md").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="trials.csv"):
        report.write_report(tmp_path / "empty")


def test_report_splits_conditions(tmp_path, trials):
    d = tmp_path / "mixed"
    d.mkdir()
    hard = trials.assign(condition="hard", trial_id=trials["trial_id"].str.replace("paper", "hard"))
    pd.concat([trials, hard]).to_csv(d / "trials.csv", index=False)
    with pytest.raises(ValueError, match="several conditions"):
        stats.summarize(pd.concat([trials, hard]))
    text = report.write_report(d).read_text()
    assert "Results: condition hard" in text and "Results: condition paper" in text


def test_report_uses_summary_files_and_all_figure_dirs(tmp_path, rendered, summary):
    d = tmp_path / "study"
    shutil.copytree(rendered[0], d)
    hard = dict(summary, n_trials=12345)
    stats.write_summary_json(hard, d / "summary_hard.json")
    shutil.copytree(d / "figures", d / "figures_hard")
    text = report.write_report(d).read_text()
    assert "Results: condition paper" in text and "Results: condition hard" in text and "12345 trials" in text
    assert text.count('src="data:image/png;base64,') == 2 * len(figures.FIGURE_FILES)
    assert "figures_hard/error_boxplots.png" in (d / "report.md").read_text()


def test_interrupted_report_write_keeps_the_old_version(tmp_path, rendered, monkeypatch):
    d = tmp_path / "copy"
    shutil.copytree(rendered[0], d)
    old = report.write_report(d, markdown=False).read_bytes()
    (d / "figures" / "extra.png").write_bytes((d / "figures" / "success_rates.png").read_bytes())

    def broken_fsync(fd):
        raise OSError("killed")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="killed"):
        report.write_report(d, markdown=False)
    assert (d / "report.html").read_bytes() == old and _leftovers(d) == []
