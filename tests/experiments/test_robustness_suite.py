"""The robustness suite: family parameters reach the env, seeds, outcomes, the command end to end."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from dock_env.specs import CartSpec, TaskSpec
from experiments.cli import main
from experiments.runner.conditions import make_env
from experiments.runner.run import run_trials
from experiments.runner.spec import TrialSpec
from experiments.studies.robustness import QUICK_N
from experiments.studies.robustness import families as robustness
from experiments.studies.robustness import summary as robustness_summary

FAST = ("oracle/pid",)  # a method that needs no localizer time, for checks of the machinery


def _trials(family: str, n: int, methods=FAST) -> list[TrialSpec]:
    return robustness.suite_trials([family], methods, n)


def _reset(spec: TrialSpec):
    env = make_env(spec)
    obs, info = env.reset(seed=spec.seed, options={"start_offset": (spec.start_y, spec.start_yaw),
                                                   "start_distance": spec.start_distance})
    return env, info


def test_every_family_is_in_the_module_table_and_draws_within_its_range():
    doc = robustness.__doc__
    assert all(f"``{name}``" in doc for name in robustness.FAMILIES)
    assert len(robustness.FAMILIES) >= 12
    for name in robustness.FAMILIES:
        for d in robustness.family_draws(name, 30):
            assert 0.8 <= d.start_distance <= 2.5 and abs(d.start_y) <= 0.15 and abs(d.start_yaw) <= math.radians(20)
    dist = [d.start_distance for d in robustness.family_draws("start_distance", 200)]
    assert min(dist) < 0.9 and max(dist) > 2.4  # the stated range is covered, not a corner of it
    offsets = np.array([(d.start_y, d.start_yaw) for d in robustness.family_draws("start_offset", 200)])
    assert np.abs(offsets[:, 0]).max() > 0.14 and np.abs(offsets[:, 1]).max() > math.radians(19)


def test_decoy_stands_at_the_drawn_gap():
    """The neighbour's rails start ``gap`` beyond the target's envelope (outer tips of its legs)."""
    for spec in _trials("decoy_range", 3):
        params = json.loads(spec.env_overrides)["scenario_params"]
        env, _ = _reset(spec)
        scene = env.unwrapped.scene
        neighbour = np.vstack([s.outline for s in scene.solids if s.owner == "cart2"])
        half_width = CartSpec().rail_gap / 2 + CartSpec().leg_length
        sign = 1.0 if params["side"] == "left" else -1.0
        assert np.min(sign * neighbour[:, 1]) == pytest.approx(half_width + params["gap"], abs=1e-9)
        assert 1.8 <= spec.start_distance <= 2.5 and 0.05 <= params["gap"] <= 0.40
        env.close()


def test_both_decoys_and_the_occluder_stand_where_drawn():
    spec = _trials("decoys_both", 1)[0]
    gaps = {n["side"]: n["gap"] for n in json.loads(spec.env_overrides)["scenario_params"]["neighbours"]}
    env, _ = _reset(spec)
    half_width = CartSpec().rail_gap / 2 + CartSpec().leg_length
    carts = {}
    for solid in env.unwrapped.scene.solids:
        if solid.owner != "target" and solid.kind == "rail":
            carts.setdefault(solid.owner, []).append(solid.outline)
    inner = sorted(np.min(np.abs(np.vstack(o)[:, 1])) - half_width for o in carts.values())
    assert inner == pytest.approx(sorted(gaps.values()), abs=1e-9)
    for spec in _trials("occlusion", 4):
        env, _ = _reset(spec)
        objects = [s.outline for s in env.unwrapped.scene.solids if s.owner.startswith("object")]
        assert objects
        nearest = min(np.min(np.abs(o[:, 1])) for o in objects)
        assert robustness.CORRIDOR_CLEARANCE[0] - 1e-9 <= nearest <= robustness.CORRIDOR_CLEARANCE[1] + 1e-9
        assert all(np.max(o[:, 0]) < CartSpec().mouth_x for o in objects)  # in front of the mouth


def test_start_distance_and_cart_dimensions_reach_the_env():
    spec = _trials("start_distance", 1)[0]
    _, info = _reset(spec)
    # R in S along x: robot at mouth_x - d = -(l/2) - d, S at -stop_distance
    assert info["truth"].x == pytest.approx(-CartSpec().rail_length / 2 - spec.start_distance
                                            + TaskSpec().stop_distance, abs=1e-9)
    spec = _trials("cart_dims", 1)[0]
    cart = json.loads(spec.env_overrides)["cart"]
    env, _ = _reset(spec)
    rails = [s.outline for s in env.unwrapped.scene.solids if s.owner == "target"]
    inner = sorted(np.min(np.abs(r[:, 1])) for r in rails)
    assert inner == pytest.approx([cart["rail_gap"] / 2] * 2, abs=1e-9)
    assert np.ptp(np.vstack(rails)[:, 0]) == pytest.approx(cart["rail_length"], abs=1e-9)


def test_worn_drive_scales_odometry_by_about_three_percent():
    """Measured v over true v is the per-episode scale 1 + s, s ~ N(0, 0.03^2): its spread over 40
    episodes lies in the chi-square 99.9 % band of sigma 0.03 (and far above the default 0.5 %)."""
    scales = []
    for spec in _trials("worn_drive", 40):
        env, _ = _reset(spec)
        base = env.unwrapped
        assert base.robot.odom_scale_sigma == robustness.WORN_ODOM_SCALE_SIGMA
        assert base.robot.motor_lag == json.loads(spec.env_overrides)["robot"]["motor_lag"]
        measured, true = 0.0, 0.0
        for _ in range(8):
            before = base.world.pose
            _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            after = base.world.pose
            measured += info["odometry"][0] * base.dt
            true += math.hypot(after.x - before.x, after.y - before.y)
        scales.append(measured / true - 1.0)
        env.close()
    spread = float(np.std(scales, ddof=1))
    from scipy.stats import chi2
    low, high = (0.03 * math.sqrt(chi2.ppf(q, 39) / 39) for q in (0.0005, 0.9995))
    assert low < spread < high


def test_draws_are_deterministic_and_seeded_per_family_and_index():
    a = robustness.suite_trials(["clutter", "noisy_lidar"], robustness.METHODS, 3)
    b = robustness.suite_trials(["noisy_lidar", "clutter"], robustness.METHODS[:1], 5)
    by_id = {s.trial_id.replace("gr-pid-", ""): s for s in b}
    for spec in a:
        if spec.controller == "pid" and spec.localizer == "gr":
            assert by_id[spec.trial_id.replace("gr-pid-", "")] == spec  # the order and n change nothing
    seeds = {s.seed for s in a}
    assert len(seeds) == 6  # one per family and index, shared by the methods
    assert robustness.suite_trials(["clutter"], FAST, 3, base_seed=1) != robustness.suite_trials(["clutter"], FAST, 3)


def test_same_rows_on_one_and_two_jobs(tmp_path):
    specs = robustness.suite_trials(["worn_drive", "coarse_lidar"], FAST, 2)
    one = run_trials(specs, tmp_path / "one", jobs=1, progress=False).drop(columns="loc_ms_median")
    two = run_trials(specs, tmp_path / "two", jobs=2, progress=False).drop(columns="loc_ms_median")
    pd.testing.assert_frame_equal(one, two)


def _row(**kw) -> dict:
    row = {"trial_id": "t", "success": False, "collided": False, "time_to_stop_s": 10.0, "x_err_mm": 0.0,
           "y_err_mm": 0.0}
    return {**row, **kw}


@pytest.mark.parametrize(("row", "rail_gap", "expected"), [
    (_row(success=True), 0.42, "success"),
    (_row(collided=True, y_err_mm=820.0), 0.42, "collision"),
    (_row(y_err_mm=820.0), 0.42, "wrong_target"),  # stopped before the neighbour 0.82 m aside
    (_row(x_err_mm=150.0, y_err_mm=180.0), 0.42, "wrong_target"),  # |(x, y)| = 234 mm > 210
    (_row(x_err_mm=150.0, y_err_mm=180.0), 0.50, "off_tolerance"),  # within 250 mm of S
    (_row(y_err_mm=40.0), 0.42, "off_tolerance"),
    (_row(x_err_mm=-3100.0), 0.42, "lost"),
    (_row(time_to_stop_s=float("nan"), x_err_mm=-1260.0), 0.42, "timeout"),
])
def test_outcomes_follow_their_definitions(row, rail_gap, expected):
    spec = TrialSpec("robustness", "DC", "gr", "pid", 0, 0.0, 0.0, 0, 1, variant="cart_dims",
                     env_overrides=robustness.env_overrides.encode(cart={"rail_gap": rail_gap}))
    trials = pd.DataFrame([{**row, "trial_id": spec.trial_id}])
    assert robustness_summary.outcomes(trials, [spec]).iloc[0] == expected


def test_bad_names_and_options_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match="start_distance, start_offset"):
        robustness.suite_trials(["decoys"])
    with pytest.raises(ValueError, match="unknown localizer"):
        robustness.suite_trials(methods=["gx/pid"])
    with pytest.raises(ValueError, match="no method"):
        robustness.suite_trials(methods=[])
    with pytest.raises(ValueError, match="n"):
        robustness.suite_trials(n=0)
    assert main(["robustness", "--out", "unused", "--families", "start_distance,nope"]) == 2
    assert main(["robustness", "--out", "unused", "--quick", "--n", "3"]) == 2


def test_a_small_suite_runs_end_to_end_resumes_and_refuses_other_settings(tmp_path, capsys):
    out = tmp_path / "suite"
    args = ["robustness", "--out", str(out), "--families", "start_distance,worn_drive", "--methods",
            "oracle/pid,gr/pid", "--quick", "--jobs", "1", "--no-progress"]
    assert main(args) == 0
    for name in ("trials.csv", "manifest.json", "robustness.json", "robustness.md", "robustness_failures.csv",
                 "report.html", "figures/robustness_success.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "robustness.json").read_text())
    assert summary["cells"]["gr/pid"]["all"]["n"] == 2 * QUICK_N
    assert summary["prior"] is True
    report = (out / "report.html").read_text()
    assert "Robustness suite" in report
    assert "Assumption checks of the ANOVA" not in report  # the families mix settings: no pooled method x
    assert "Results" not in report  # scenario statistics
    capsys.readouterr()
    assert main(args) == 0
    assert "ran 0 of 8 trials" in capsys.readouterr().out
    assert main([*args[:-3], "--jobs", "1", "--no-progress", "--no-prior"]) == 2  # another study: refused


@pytest.mark.slow
def test_the_quick_suite_runs_end_to_end(tmp_path):
    assert main(["robustness", "--out", str(tmp_path), "--quick", "--jobs", "2", "--no-progress"]) == 0
    summary = json.loads((tmp_path / "robustness.json").read_text())
    assert summary["families"] == list(robustness.FAMILIES)
    assert all(summary["cells"][m]["all"]["n"] == QUICK_N * len(robustness.FAMILIES)
               for m in robustness.METHODS)


REGRESSION_FAMILIES = ("decoy_range", "occlusion", "worn_drive")


@pytest.mark.parametrize("family", REGRESSION_FAMILIES)
def test_gr_pid_docks_in_the_hard_families(family, tmp_path):
    """A few trials per family in CI; the full family runs under `slow`."""
    trials = run_trials(_trials(family, 3, ("gr/pid",)), tmp_path, progress=False)
    assert trials["success"].all(), trials[["trial_id", "final_phase", "x_err_mm", "y_err_mm"]]


@pytest.mark.slow
@pytest.mark.parametrize("family", REGRESSION_FAMILIES)
def test_gr_pid_docks_in_every_trial_of_the_hard_families(family, tmp_path):
    specs = _trials(family, robustness.DEFAULT_N, ("gr/pid", "gr/pid+ekf"))
    trials = run_trials(specs, tmp_path, jobs=2, progress=False)
    outcome = robustness_summary.outcomes(trials, specs)
    assert not outcome.isin(("collision", "wrong_target")).any()
    assert trials["success"].mean() >= 0.99 - 1e-9, trials.loc[~trials["success"], "trial_id"].tolist()
