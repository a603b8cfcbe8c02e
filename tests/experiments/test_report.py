"""The report: the layout a reader meets (title, headline, figures, caveat, manifest) and bad inputs."""

import json
import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imsave

from experiments.analysis import stats
from experiments.reporting import figures, report

SCENARIOS = ("SC", "SW", "DC", "TW")


def paper_like_trials(seed: int = 0) -> pd.DataFrame:
    """GR docks within millimetres; CL fails in SW, DC, TW with large, spread errors (as in the paper study)."""
    rng = np.random.default_rng(seed)
    rows = []
    for k, sc in enumerate(SCENARIOS):
        for loc in ("gr", "cl"):
            for rep in range(9):
                if loc == "gr" or k == 0:
                    x, y, yaw, ok = rng.normal(-5, 5), rng.normal(0, 0.1), rng.normal(0, 0.2), True
                else:
                    x, y, yaw, ok = rng.normal(-400 * k, 50 * k), rng.normal(40 * k, 5 * k), rng.normal(5, 3), False
                rows.append({"trial_id": f"paper-{sc}-{loc}-r{rep}", "condition": "paper", "scenario": sc,
                             "localizer": loc, "controller": "pid", "success": ok, "collided": False,
                             "x_err_mm": x, "y_err_mm": y, "yaw_err_deg": yaw, "loc_ms_median": 2.0})
    return pd.DataFrame(rows)


MANIFEST = {"study": "paper", "git_commit": "0123abcd", "jobs": 2, "n_trials": 72,
            "config": {"base_seed": 7, "reps": 3}, "versions": {"python": "3.11.7", "numpy": "2.0", "scipy": "1.17"},
            "machine": {"platform": "Linux", "cpus": 2},
            "trials": [{"scenario": s, "seed": 1000 + i} for i, s in enumerate(SCENARIOS * 18)]}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("report") / "study"
    d.mkdir()
    trials = paper_like_trials()
    trials.to_csv(d / "trials.csv", index=False)
    stats.write_summary_json(stats.summarize(trials), d / "summary.json")
    (d / "manifest.json").write_text(json.dumps(MANIFEST, indent=2))
    (d / "figures").mkdir()
    pixels = np.linspace(0, 1, 64 * 96 * 3).reshape(64, 96, 3)
    for name in [*figures.FIGURE_FILES.values(), "recognition.png", "mystery_plot.png"]:
        imsave(d / "figures" / name, pixels)
    html, md = report.build_report(d)
    return d, html, md


def test_one_title_and_the_headline_table_once(results):
    _, html, md = results
    assert html.count("<h1>") == 1 and "<h1>CartDock results: study</h1>" in html
    assert md.startswith("# CartDock results: study\n") and md.count("\n# ") == 0
    assert html.count("<h3>Ours beside the paper</h3>") == 1
    assert html.count("<td>Success rate</td><td>GR SC</td>") == 1  # not repeated, and no plain-text copy
    assert "<pre>Success rate" not in html and "```\nSuccess rate" not in md


def test_figures_follow_the_headline_and_the_manifest_comes_last_collapsed(results):
    _, html, _ = results
    headline, first_fig = html.index("<h3>Ours beside the paper</h3>"), html.index("<figure>")
    details = html.index("<h3>Docking errors in the stop frame")
    manifest = html.index("<h2>Run manifest</h2>")
    assert headline < first_fig < details < manifest
    assert html.rindex("<figure>") < manifest
    tail = html[manifest:]
    for line in ("git commit: 0123abcd", "base seed: 7", "trials: 72, jobs: 2", "numpy 2.0", "scipy 1.17"):
        assert line in tail, line
    full = html.index("<details><summary>Full manifest.json")
    assert manifest < full and html.index('&quot;seed&quot;: 1000') > full  # every trial's seed only inside it
    assert html.count('&quot;seed&quot;: 1000') == 1


def test_every_figure_has_a_one_sentence_caption(results):
    _, html, md = results
    captions = re.findall(r"<figcaption>(.*?) <span", html)
    assert len(captions) == len(figures.FIGURE_FILES) + 2
    for number, caption in enumerate(captions, start=1):
        assert caption.startswith(f"Figure {number}. ") and caption.endswith(".") and ".png" not in caption
    assert set(figures.FIGURE_FILES.values()) | {"recognition.png", "filters.png"} <= set(report.FIGURE_CAPTIONS)
    assert report.figure_caption("mystery_plot.png") == "Mystery plot (no caption recorded for this file)."
    assert "Error reduction of GR relative to CL" in html
    assert html.index("Docking success rate per scenario") < html.index("Signed stop errors")  # the figures' order
    assert "*Figure 1. Docking success rate per scenario" in md and "](figures/success_rates.png)" in md


def test_numbers_use_one_format_and_methods_one_name(results):
    _, html, _ = results
    cells = re.findall(r"<td[^>]*>(.*?)</td>", html)
    assert not [c for c in cells if re.search(r"\d[eE]\+\d", c)]  # no -1.11e+03
    assert any(re.fullmatch(r"-1,\d{3}\.\d{2}", c) for c in cells)  # thousands separators, fixed decimals
    assert not {"gr", "cl"} & set(cells) and "GR" in cells and "CL" in cells
    assert "mean [mm]" in html and "mean [deg]" in html and "success rate [%]" in html


def test_success_rates_carry_wilson_intervals(results):
    _, html, _ = results
    assert "<td>GR</td><td>SC</td><td>9 / 9</td>" in html
    # Wilson at z = 1.96: 9/9 -> [n / (n + z^2), 1] = [0.701, 1]; 0/9 -> [0, z^2 / (n + z^2)] = [0, 0.299]
    assert "<td>70.1 - 100.0</td>" in html and "<td>0.0 - 29.9</td>" in html
    assert "95 % CI 70-100 %" in html  # in the headline table too


def test_anova_carries_the_caveat_and_the_robust_tests(results):
    d, html, _ = results
    summary = json.loads((d / "summary.json").read_text())
    assert summary["verdict"]["y_err_mm"]["assumptions"] == "violated"  # the premise of this test
    caveats = re.findall(r'<p class="caveat">(.*?)</p>', html)
    assert len(caveats) >= 3 and all("violated" in c for c in caveats)
    assert any("ART" in c and "Mann-Whitney U" in c for c in caveats)
    assert html.index("Which statistics to read") < html.index("<figure>")
    for needle in ("Robust tests: aligned rank transform ANOVA", "Welch t-test", "Kruskal-Wallis H",
                   "The paper&#x27;s findings, as published", "not ours"):
        assert needle in html, needle


def test_bad_results_directories_give_one_line_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist") as missing:
        report.write_report(tmp_path / "nonexistent")
    a_file = tmp_path / "trials.csv"
    a_file.write_text("scenario\n")
    with pytest.raises(FileNotFoundError, match="not a directory") as not_dir:
        report.write_report(a_file)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="neither trials.csv nor summary") as empty:
        report.write_report(tmp_path / "empty")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "summary.json").write_text("{not json")
    with pytest.raises(ValueError, match="summary.json is not valid JSON") as broken:
        report.write_report(tmp_path / "broken")
    for err in (missing, not_dir, empty, broken):
        assert "\n" not in str(err.value) and str(tmp_path) in str(err.value)
    assert not (tmp_path / "empty" / "report.html").exists()
