"""The sensitivity study (``cartdock sensitivity``): settings reach the env, bad input, claims, files, resume."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from experiments import cli
from experiments.analysis.claims import claims
from experiments.analysis.outcomes import outcome_table
from experiments.runner.conditions import make_env
from experiments.studies.sensitivity.axes import AXES, setting, setting_trials, study_settings
from experiments.studies.sensitivity.study import (
    SENSITIVITY_CSV,
    SENSITIVITY_JSON,
    SENSITIVITY_MD,
    label_settings,
    sensitivity_table,
)


def _env(**values):
    """The unwrapped env of the first SC trial (start 0 mm, 0 deg) of a setting, reset."""
    spec = next(t for t in setting_trials([setting(**values)]) if t.scenario == "SC" and t.start_index == 2)
    env = make_env(spec)
    env.reset(seed=spec.seed, options={"start_offset": (spec.start_y, spec.start_yaw)})
    return env.unwrapped, spec


def _left_inner_face(env) -> np.ndarray:
    """x in the cart frame C of the returns on the left rail's inner face (y = g/2), robot started on
    the cart axis at 0 deg: R is C shifted by -(l/2 + start distance) along x."""
    points = env.scan.points
    shift = env.cart.rail_length / 2 + env.task.start_distance
    x_cart = points[:, 0] - shift
    on_face = (np.abs(points[:, 1] - env.cart.rail_gap / 2) < 0.008) & (x_cart > -env.cart.rail_length / 2 + 0.05)
    return x_cart[on_face]


def test_max_incidence_cuts_the_inner_face_where_closed_form_geometry_says():
    # a unit at lateral distance a from a face sees it up to a tan(max_incidence) ahead; the right
    # unit (y = -w/2) is a = g/2 + w/2 from the left inner face and x_u = -l/2 - d + L/2 in C
    env75, _ = _env(max_incidence_deg=75.0)
    env89, _ = _env(max_incidence_deg=89.0)
    robot, cart, task = env75.robot, env75.cart, env75.task
    unit_x = -cart.rail_length / 2 - task.start_distance + robot.length / 2
    reach = (cart.rail_gap / 2 + robot.width / 2) * math.tan(math.radians(75.0))
    assert env75.lidar_spec.max_incidence == pytest.approx(math.radians(75.0))
    assert _left_inner_face(env75).max() <= unit_x + reach + 0.02
    assert _left_inner_face(env89).max() > unit_x + reach + 0.3


def test_beam_count_and_noise_and_units_reach_the_lidar():
    coarse, _ = _env(n_beams=360)
    fine, _ = _env(n_beams=1600)
    # returns scale with the beams per turn (the same scene and start)
    ratio = len(fine.scan.points) / len(coarse.scan.points)
    assert ratio == pytest.approx(1600 / 360, rel=0.15)
    noisy, _ = _env(range_noise=4.0)
    assert (noisy.lidar_spec.range_sigma, noisy.lidar_spec.range_sigma_per_m) == pytest.approx((0.008, 0.008))
    s2, _ = _env(lidar="rplidar_s2")
    assert (s2.lidar_spec.n_beams, s2.lidar_spec.range_sigma, s2.lidar_spec.scan_period) == (3200, 0.01, 0.0)
    hokuyo, _ = _env(lidar="hokuyo_ust10lx")
    assert hokuyo.lidar_spec.field_of_view == pytest.approx(math.radians(270.0))


def test_mounts_cart_and_task_reach_the_env():
    diagonal, _ = _env(mounts="diagonal")
    hl, hw = diagonal.robot.length / 2, diagonal.robot.width / 2
    mounts = [(m.x, m.y, math.degrees(m.yaw)) for m in diagonal.lidar_spec.mounts]
    assert mounts == [pytest.approx((hl, hw, 45.0)), pytest.approx((-hl, -hw, -135.0))]
    long_rails, _ = _env(rail_length_m=1.6)
    rails = np.vstack([s.outline for s in long_rails.scene.solids if s.kind == "rail"])
    assert np.ptp(rails[:, 0]) == pytest.approx(1.6)
    legs, _ = _env(leg_length_m=0.25)
    rails = np.vstack([s.outline for s in legs.scene.solids if s.kind == "rail"])
    assert np.ptp(rails[:, 1]) == pytest.approx(legs.cart.rail_gap + 2 * 0.25)
    real, spec = _env(realism="paper")
    assert (spec.profile, real.task.control_dt) == ("paper", 0.2)


def test_stop_distance_moves_frame_s():
    # the robot starts 1.36 m before the mouth, l/2 before the pin: x in S = -(l/2 + 1.36) + stop distance
    spec = next(t for t in setting_trials([setting(stop_distance_m=0.9)]) if t.scenario == "SC" and t.start_index == 2)
    env = make_env(spec)
    _, info = env.reset(seed=spec.seed, options={"start_offset": (0.0, 0.0)})
    assert info["truth"].x == pytest.approx(-(1.2 / 2 + 1.36) + 0.9, abs=1e-6)


def test_bad_axis_names_and_values_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid: max_incidence_deg, n_beams"):
        setting(incidence=80)
    with pytest.raises(ValueError, match="rplidar_a3"):
        setting(lidar="a3")
    with pytest.raises(ValueError, match="front_corners, diagonal"):
        setting(mounts="roof")
    with pytest.raises(ValueError, match="n_beams"):
        setting(n_beams=4)
    with pytest.raises(ValueError, match="max_incidence"):
        setting(max_incidence_deg=95.0)
    with pytest.raises(ValueError, match="finite number"):
        setting(rail_length_m="long")
    with pytest.raises(ValueError, match="rail_length"):
        setting(rail_length_m=-0.5)
    assert cli.main(["sensitivity", "--out", "unused", "--axis", "incidence"]) == 2


def test_settings_are_paired_and_named_apart():
    settings = study_settings()
    assert settings[0].name == "default" and len({s.name for s in settings}) == len(settings)
    trials = setting_trials(settings)
    assert len(trials) == len(settings) * 216 and len({t.trial_id for t in trials}) == len(trials)
    by_setting = {}
    for t in trials:
        by_setting.setdefault((t.variant, t.profile), []).append((t.scenario, t.start_index, t.rep, t.seed))
    seeds = {tuple(sorted(v)) for v in by_setting.values()}
    assert len(seeds) == 1  # every setting replays the same scenes, starts and noise draws
    for name, axis in AXES.items():
        assert axis.default in axis.values and all(setting(**{name: v}) for v in axis.values)


def _wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval by its formula: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    z, p = 1.959963984540054, k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_wilson_interval_and_error_maxima_match_closed_forms():
    rows = [{"g": "a", "success": s, "x_err_mm": x, "y_err_mm": y, "yaw_err_deg": yaw}
            for s, x, y, yaw in ((True, 3.0, -1.0, 0.5), (True, -5.0, 0.5, -0.1), (False, 900.0, 50.0, 9.0))]
    row = outcome_table(pd.DataFrame(rows), ["g"]).iloc[0]
    low, high = _wilson(2, 3)
    assert (row["success_low_pct"], row["success_high_pct"]) == pytest.approx((100 * low, 100 * high))
    assert (row["max_abs_x_mm"], row["mean_abs_x_mm"], row["max_abs_yaw_deg"]) == pytest.approx((5.0, 4.0, 0.5))


def _paper_like(gr_x_mm: float = 4.0, cl_sc_docked: int = 5, cl_sw_docked: int = 0) -> pd.DataFrame:
    rows = []
    for scenario in ("SC", "SW", "DC", "TW"):
        for k in range(9):
            rows.append({"scenario": scenario, "localizer": "gr", "controller": "pid", "success": True,
                         "x_err_mm": gr_x_mm * (-1) ** k, "y_err_mm": 1.0, "yaw_err_deg": 1.0})
            docked = k < {"SC": cl_sc_docked, "SW": cl_sw_docked}.get(scenario, 0)
            rows.append({"scenario": scenario, "localizer": "cl", "controller": "pid", "success": docked,
                         "x_err_mm": 10.0, "y_err_mm": 10.0, "yaw_err_deg": 2.0})
    return pd.DataFrame(rows)


def test_the_papers_own_numbers_satisfy_every_claim_and_each_departure_breaks_one():
    assert claims(_paper_like())["all"] is True
    assert claims(_paper_like(gr_x_mm=5.2))["gr_bound"] is False
    assert claims(_paper_like(cl_sw_docked=1))["cl_others"] is False
    # 56 % inside the Wilson interval of k/9 for k = 3..7 only
    for k in range(10):
        low, high = _wilson(k, 9)
        assert claims(_paper_like(cl_sc_docked=k))["cl_sc"] is (low <= 0.56 <= high)
    assert [k for k in range(10) if claims(_paper_like(cl_sc_docked=k))["cl_sc"]] == [3, 4, 5, 6, 7]
    assert claims(_paper_like().query("scenario != 'TW'"))["all"] is None


def test_table_rows_belong_to_their_settings():
    settings = [setting(), setting(n_beams=360), setting(realism="paper")]
    rows = []
    for spec in setting_trials(settings)[::36]:
        rows.append({"variant": spec.variant, "profile": spec.profile, "deskew": spec.deskew, "success": True,
                     "localizer": spec.localizer, "controller": spec.controller, "scenario": spec.scenario,
                     "x_err_mm": 1.0, "y_err_mm": 1.0, "yaw_err_deg": 1.0})
    trials = pd.DataFrame(rows)
    labelled = label_settings(trials, settings)
    expected = {"": "default", "n_beams.360": "n_beams=360"}
    for r in labelled.itertuples():
        assert r.setting == ("realism=paper" if r.profile == "paper" else expected[r.variant])
    table = sensitivity_table(trials, settings)
    assert table.groupby("setting")["n"].sum().to_dict() == labelled["setting"].value_counts().to_dict()


@pytest.fixture(scope="module")
def mounts_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity")
    argv = ["sensitivity", "--out", str(out), "--quick", "--axis", "mounts", "--jobs", "2", "--no-progress"]
    assert cli.main(argv) == 0
    return out, argv


def test_quick_run_writes_its_files_and_resumes(mounts_run, capsys):
    out, argv = mounts_run
    figures = [f"figures/sensitivity_{name}.png" for name in ("success", "x_error", "claims")]
    for name in (SENSITIVITY_CSV, SENSITIVITY_MD, SENSITIVITY_JSON, "trials.csv", "manifest.json", "report.html",
                 *figures):
        assert (out / name).is_file(), name
    table = pd.read_csv(out / SENSITIVITY_CSV)
    # default and diagonal mounts, 6 methods, 4 scenarios x 1 start x 1 repetition each
    assert sorted(set(table["setting"])) == ["default", "mounts=diagonal"] and (table["n"] == 4).all()
    summary = json.loads((out / SENSITIVITY_JSON).read_text())
    assert summary["study_trials"] == 48 and summary["settings"]["mounts=diagonal"]["moved"] == {"mounts": "diagonal"}
    before = (out / SENSITIVITY_CSV).read_bytes()
    capsys.readouterr()
    assert cli.main(argv) == 0
    assert "ran 0 of 48 trials" in capsys.readouterr().out
    assert (out / SENSITIVITY_CSV).read_bytes() == before
    assert cli.main([*argv, "--axis", "stop_distance_m"]) == 2  # another study in the same folder: refused


@pytest.mark.slow
def test_full_quick_mode(tmp_path):
    assert cli.main(["sensitivity", "--out", str(tmp_path), "--quick", "--jobs", "2", "--no-progress"]) == 0
    table = pd.read_csv(tmp_path / SENSITIVITY_CSV)
    assert len(set(table["setting"])) == len(study_settings(quick=True))
    assert (tmp_path / "figures" / "sensitivity_grid.png").is_file()
