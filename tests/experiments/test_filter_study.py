
import pandas as pd
import pytest

from experiments.studies.filters import filter_table, format_filter_table, plot_filter_study


def _trials():
    rows = []
    for ctrl, ys in (("pid", [1.0, 3.0, 5.0]), ("pid+ekf", [2.0, 2.0, 2.0])):
        for k, y in enumerate(ys):
            rows.append({"condition": "paper", "localizer": "gr", "controller": ctrl, "success": k < 2,
                         "x_err_mm": -y, "y_err_mm": y, "yaw_err_deg": 0.1 * y, "est_y_jitter_mm": y,
                         "belief_y_jitter_mm": y / 2, "est_yaw_jitter_deg": 0.0, "belief_yaw_jitter_deg": 0.0})
    return pd.DataFrame(rows)


def test_filter_table_hand_computed():
    table = filter_table(_trials()).set_index("controller")
    raw, ekf = table.loc["pid"], table.loc["pid+ekf"]
    assert raw["n"] == 3 and raw["success_pct"] == pytest.approx(200 / 3)
    assert raw["y_err_std_mm"] == pytest.approx(2.0)  # sample sd of 1, 3, 5
    assert ekf["y_err_std_mm"] == 0.0
    assert raw["yaw_err_std_deg"] == pytest.approx(0.2)
    assert raw["x_err_abs_mean_mm"] == pytest.approx(3.0)
    assert raw["est_y_jitter_mm"] == 3.0 and raw["belief_y_jitter_mm"] == 1.5  # medians
    assert "sd y mm" in format_filter_table(filter_table(_trials()))


def test_filter_table_names_missing_columns():
    with pytest.raises(ValueError, match="belief_y_jitter_mm"):
        filter_table(_trials().drop(columns=["belief_y_jitter_mm"]))


def test_filter_figure_is_written(tmp_path):
    path = plot_filter_study(filter_table(_trials()), tmp_path / "filters.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5_000
