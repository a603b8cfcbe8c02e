"""The study's statistics and the report's "ours beside the paper" table against hand-computed values.

The trials table below is made up (none of its numbers is the paper's), small enough that every
expected value was worked out by hand; the working is in the comments. The paper's "+-5.06 mm and
+-1.11 deg" is the largest |error| over GR's trials (the "+-X" bound), so accuracy is a max of |e|.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from experiments.analysis import stats
from experiments.reporting import report

# (scenario, localizer, success, x_err_mm, y_err_mm, yaw_err_deg, loc_ms_median)
ROWS = [
    ("SC", "gr", True, 1.0, 0.5, 0.2, 10.0),
    ("SC", "gr", True, -2.0, -1.5, -0.1, 12.0),
    ("SC", "gr", True, 3.0, 1.0, 0.3, 14.0),
    ("SW", "gr", True, -1.0, 2.0, -0.4, 11.0),
    ("SW", "gr", True, 2.0, -1.0, 0.2, 13.0),
    ("SW", "gr", False, -4.0, 0.5, 0.1, 15.0),
    ("SC", "cl", True, 4.0, 3.0, 1.0, 20.0),
    ("SC", "cl", False, -6.0, -2.0, -2.0, 22.0),
    ("SC", "cl", True, 8.0, 4.0, 1.5, 24.0),
    ("SW", "cl", False, -5.0, 6.0, -2.5, 21.0),
    ("SW", "cl", False, 7.0, -3.0, 1.0, 23.0),
    ("SW", "cl", False, -9.0, 6.0, 2.0, 25.0),
]


def made_up_trials() -> pd.DataFrame:
    cols = ["scenario", "localizer", "success", "x_err_mm", "y_err_mm", "yaw_err_deg", "loc_ms_median"]
    df = pd.DataFrame(ROWS, columns=cols)
    df["controller"], df["collided"] = "pid", False
    return df


@pytest.fixture(scope="module")
def summary():
    return stats.summarize(made_up_trials())


# ------------------------------------------------------------------------------- accuracy (the +- bound)

def test_accuracy_is_the_largest_absolute_error():
    acc = stats.accuracy(made_up_trials())
    gr, cl = acc["gr"]["all"], acc["cl"]["all"]
    # GR |x| = 1, 2, 3, 1, 2, 4 -> 4 (the smallest is 1); |y| -> 2.0 (smallest 0.5); |yaw| -> 0.4 (smallest 0.1)
    assert (gr["n"], gr["max_abs_x_err_mm"], gr["max_abs_y_err_mm"], gr["max_abs_yaw_err_deg"]) == (6, 4.0, 2.0, 0.4)
    assert gr["max_abs_position_mm"] == 4.0  # max(max|x|, max|y|)
    assert gr["mean_abs_x_err_mm"] == pytest.approx(13 / 6)
    # CL |x| -> 9, |y| -> 6, |yaw| -> 2.5
    assert (cl["max_abs_x_err_mm"], cl["max_abs_y_err_mm"], cl["max_abs_yaw_err_deg"]) == (9.0, 6.0, 2.5)
    assert cl["max_abs_position_mm"] == 9.0


def test_accuracy_over_the_successful_trials_drops_the_failed_ones():
    acc = stats.accuracy(made_up_trials())
    gr, cl = acc["gr"]["successful"], acc["cl"]["successful"]
    # GR without the failed SW trial (x = -4): |x| max 3, |y| max 2.0, |yaw| max 0.4
    assert (gr["n"], gr["max_abs_x_err_mm"], gr["max_abs_y_err_mm"], gr["max_abs_yaw_err_deg"]) == (5, 3.0, 2.0, 0.4)
    assert gr["max_abs_position_mm"] == 3.0
    # CL's two successes: x 4, 8; y 3, 4; yaw 1, 1.5
    assert (cl["n"], cl["max_abs_position_mm"], cl["max_abs_yaw_err_deg"]) == (2, 8.0, 1.5)


def test_the_bound_is_on_the_magnitude_so_a_large_negative_error_counts():
    df = made_up_trials()
    df.loc[0, "y_err_mm"] = -7.5  # GR's largest |y| is now a negative error
    acc = stats.accuracy(df)["gr"]["all"]
    assert acc["max_abs_y_err_mm"] == 7.5 and acc["max_abs_position_mm"] == 7.5


def test_the_summary_carries_the_accuracy_and_the_headline_shows_it(summary):
    assert summary["accuracy"]["gr"]["all"]["max_abs_position_mm"] == 4.0
    assert summary["accuracy"]["gr"]["all"]["max_abs_yaw_err_deg"] == 0.4
    rows = {(r["section"], r["quantity"]): r for r in stats.comparison_rows(summary)}
    pos, yaw = rows[("Accuracy GR (max |error|)", "position")], rows[("Accuracy GR (max |error|)", "yaw")]
    assert (pos["ours"], pos["paper"]) == ("+-4.00 mm", "+-5.06 mm")
    assert (yaw["ours"], yaw["paper"]) == ("+-0.40 deg", "+-1.11 deg")


# ------------------------------------------------------------------------------- Wilson and Holm

@pytest.mark.parametrize("k, n, low, high", [
    (5, 10, 0.2366, 0.7634),  # textbook (e.g. Agresti & Coull 1998; Newcombe 1998 table: 5/10)
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (9, 9, 0.7008, 1.0),
    (1, 4, 0.0456, 0.6994),
])
def test_wilson_interval_matches_the_textbook_values(k, n, low, high):
    lo, hi = stats.wilson_interval(k, n)
    assert (lo, hi) == (pytest.approx(low, abs=1e-4), pytest.approx(high, abs=1e-4))


@pytest.mark.parametrize("k, n", [(0, 3), (2, 3), (7, 36), (20, 36), (35, 36)])
def test_wilson_interval_matches_the_closed_form(k, n):
    z = 1.959963984540054  # the 97.5 % normal quantile
    centre = (k + z * z / 2) / (n + z * z)
    half = z / (n + z * z) * math.sqrt(k * (n - k) / n + z * z / 4)
    lo, hi = stats.wilson_interval(k, n)
    assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)


def test_wilson_interval_over_arrays_of_counts_is_the_interval_of_each_cell():
    lo, hi = stats.wilson_interval(np.array([0, 5, 9, 1]), np.array([9, 9, 9, 4]))
    assert lo.shape == hi.shape == (4,)
    for k, n, a, b in zip((0, 5, 9, 1), (9, 9, 9, 4), lo, hi, strict=True):
        assert (a, b) == stats.wilson_interval(k, n)


def test_wilson_interval_at_another_level_uses_its_quantile():
    z = 2.5758293035489004  # the 99.5 % normal quantile
    centre = (5 + z * z / 2) / (10 + z * z)
    half = z / (10 + z * z) * math.sqrt(5 * 5 / 10 + z * z / 4)
    assert stats.wilson_interval(5, 10, level=0.99) == pytest.approx((centre - half, centre + half), abs=1e-12)


def test_wilson_interval_refuses_impossible_counts():
    for k, n in ((4, 3), (-1, 3), (0, 0), ([1, 4], [3, 3]), ([1, 1], [3, 0])):
        with pytest.raises(ValueError):
            stats.wilson_interval(k, n)


def test_holm_on_a_hand_made_list():
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> running max 0.06
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # capped at 1: 0.5 x 2 = 1.0, then max(1.0, 0.6)
    assert stats.holm([0.6, 0.5]) == pytest.approx([1.0, 1.0])
    assert stats.holm([0.2]) == [0.2]
    # ties keep their order-independent values: 0.02 x 3 = 0.06 for both, then 0.9
    assert stats.holm([0.02, 0.9, 0.02]) == pytest.approx([0.06, 0.9, 0.06])


def test_holm_agrees_with_statsmodels():
    from statsmodels.stats.multitest import multipletests

    p = [0.001, 0.2, 0.013, 0.04, 0.0101, 0.5, 0.049]
    assert stats.holm(p) == pytest.approx(list(multipletests(p, method="holm")[1]), abs=1e-15)


def test_holm_refuses_what_is_not_a_probability():
    for bad in ([0.1, 1.2], [-0.01], [[0.1, 0.2]]):
        with pytest.raises(ValueError):
            stats.holm(bad)


# ------------------------------------------------------------------------------- ours beside the paper

# Hand-computed from ROWS (ours) and experiments.analysis.paper_reference (the paper's):
#   success  GR SC 3/3 (Wilson 44-100 %), GR SW 2/3 (21-94 %), CL SC 2/3 (21-94 %), CL SW 0/3 (0-56 %)
#   error reduction 1 - mean|GR| / mean|CL| per scenario, then the mean of SC and SW (per line below)
#   timing median of the per-trial medians: GR 12.5 ms, CL 22.5 ms
EXPECTED = {
    ("Success rate", "GR SC"): ("100 % (3/3), 95 % CI 44-100 %", "100 %"),
    ("Success rate", "GR SW"): ("67 % (2/3), 95 % CI 21-94 %", "100 %"),
    ("Success rate", "CL SC"): ("67 % (2/3), 95 % CI 21-94 %", "56 %"),
    ("Success rate", "CL SW"): ("0 % (0/3), 95 % CI 0-56 %", "0 %"),
    ("Success rate", "GR DC"): ("-", "100 %"),  # no trials of ours there: only the paper's number
    # x: SC 1 - 2/6 = 0.6667, SW 1 - (7/3)/7 = 0.6667; pooled 1 - (13/6)/(39/6) = 0.6667
    ("Error reduction GR vs CL", "x_err"): ("66.7 % (pooled 66.7 %)", "73.5 %"),
    # y: SC 1 - 1/3 = 0.6667, SW 1 - (3.5/3)/(15/3) = 0.7667 -> 0.7167; pooled 1 - (6.5/6)/(24/6) = 0.7292
    ("Error reduction GR vs CL", "y_err"): ("71.7 % (pooled 72.9 %)", "74.6 %"),
    # yaw: SC 1 - 0.2/1.5 = 0.8667, SW 1 - (0.7/3)/(5.5/3) = 0.8727 -> 0.8697; pooled 1 - 1.3/10 = 0.87
    ("Error reduction GR vs CL", "yaw_err"): ("87.0 % (pooled 87.0 %)", "62.0 %"),
    # overall: (0.6667 + 0.7167 + 0.8697) / 3 = 0.7510
    ("Error reduction GR vs CL", "overall"): ("75.1 %", "70.0 %"),
    ("Accuracy GR (max |error|)", "position"): ("+-4.00 mm", "+-5.06 mm"),
    ("Accuracy GR (max |error|)", "yaw"): ("+-0.40 deg", "+-1.11 deg"),
    ("Time per step (ours: localizer only)", "GR"): ("12.5 ms", "155.0 ms"),
    ("Time per step (ours: localizer only)", "CL"): ("22.5 ms", "30.0 ms"),
}


def test_the_comparison_rows_put_our_numbers_in_ours_and_the_papers_in_paper(summary):
    rows = {(r["section"], r["quantity"]): (r["ours"], r["paper"]) for r in stats.comparison_rows(summary)}
    for key, expected in EXPECTED.items():
        assert rows.get(key) == expected, key


def _md_table_rows(md: str, header: str) -> list[list[str]]:
    """The cells of every row of the first Markdown table after the heading ``header``."""
    lines = md.splitlines()
    start = lines.index(header)
    first = next(i for i, ln in enumerate(lines[start + 1:], start + 1) if ln.startswith("|"))
    table = []
    for ln in lines[first:]:
        if not ln.startswith("|"):
            break
        table.append([c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln)[1:-1]])
    return table


def test_the_report_shows_our_numbers_in_the_ours_column(tmp_path):
    made_up_trials().to_csv(tmp_path / "trials.csv", index=False)
    html, md = report.build_report(tmp_path)
    table = _md_table_rows(md, "### Ours beside the paper")
    assert table[0] == ["section", "quantity", "ours", "paper"]
    cells = {(r[0], r[1]): (r[2], r[3]) for r in table[2:]}
    for key, expected in EXPECTED.items():
        assert cells.get(key) == expected, key
    ours_column = " ".join(ours for ours, _ in cells.values())
    for paper_only in ("+-5.06 mm", "+-1.11 deg", "155.0 ms", "74.6 %", "73.5 %", "62.0 %", "70.0 %"):
        assert paper_only not in ours_column
    for ours, theirs in (("+-4.00 mm", "+-5.06 mm"), ("12.5 ms", "155.0 ms")):
        assert f"<td>{ours}</td><td>{theirs}</td>" in html.replace("<td class=\"num\">", "<td>")


def test_the_wilson_interval_always_holds_the_observed_rate():
    """In exact arithmetic low <= k/n <= high; rounding must not put a bound a last bit past the
    rate (an all-success cell drew a negative error bar)."""
    for n in range(1, 200):
        k = np.arange(n + 1)
        low, high = stats.wilson_interval(k, np.full(n + 1, n))
        assert np.all(low <= k / n) and np.all(high >= k / n), n
        assert np.all(low >= 0.0) and np.all(high <= 1.0), n
