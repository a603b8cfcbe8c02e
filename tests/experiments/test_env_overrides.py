"""Trials whose env differs from the defaults: env_overrides text, variants in ids, the prior flag."""

import math

import pandas as pd
import pytest

from dock_env.lidar_presets import lidar_preset, mount_preset
from dock_env.specs import RobotSpec
from experiments.runner import env_overrides
from experiments.runner.conditions import make_env
from experiments.runner.spec import TrialSpec
from experiments.runner.trial import run_one


def _spec(**kw) -> TrialSpec:
    base = dict(condition="paper", scenario="SC", localizer="oracle", controller="pid", start_index=0,
                start_y=0.03, start_yaw=math.radians(5.0), rep=0, seed=11)
    return TrialSpec(**{**base, **kw})


def test_encode_is_canonical_and_checked():
    assert env_overrides.encode(robot={"motor_lag": 0.15}, cart={"rail_length": 0.8}) == \
        env_overrides.encode(cart={"rail_length": 0.8}, robot={"motor_lag": 0.15})
    with pytest.raises(ValueError, match="unknown env override key"):
        env_overrides.encode(robots={"motor_lag": 0.15})
    with pytest.raises(ValueError, match="motor_lags"):
        env_overrides.encode(robot={"motor_lags": 0.15})
    with pytest.raises(ValueError, match="motor_lag"):
        env_overrides.encode(robot={"motor_lag": -1.0})
    with pytest.raises(ValueError, match="rplidar_a2, rplidar_a3"):
        env_overrides.encode(lidar_preset="a2")
    with pytest.raises(ValueError, match="not JSON"):
        env_overrides.decode("{robot")


def test_overrides_reach_the_env():
    text = env_overrides.encode(robot={"odom_scale_sigma": 0.03, "motor_lag": 0.15}, lidar_preset="rplidar_a3",
                                lidar={"n_beams": 720, "scan_period": 0.0}, mount_preset="diagonal",
                                task={"stop_distance": 0.5}, cart={"rail_length": 1.0})
    env = make_env(_spec(variant="worn", env_overrides=text)).unwrapped
    assert env.robot == RobotSpec(odom_scale_sigma=0.03, motor_lag=0.15)
    a3 = lidar_preset("rplidar_a3")
    assert (env.lidar_spec.n_beams, env.lidar_spec.range_max, env.lidar_spec.scan_period) == (720, a3.range_max, 0.0)
    assert env.lidar_spec.mounts == mount_preset("diagonal", env.robot)
    assert env.task.stop_distance == 0.5 and env.cart.rail_length == 1.0


def test_variant_is_required_and_named_in_the_id():
    text = env_overrides.encode(robot={"motor_lag": 0.15})
    with pytest.raises(ValueError, match="needs a variant"):
        _spec(env_overrides=text)
    with pytest.raises(ValueError, match="variant must be"):
        _spec(variant="a b", env_overrides=text)
    ids = {_spec().trial_id, _spec(variant="lag", env_overrides=text).trial_id, _spec(prior=True).trial_id}
    assert len(ids) == 3 and _spec().trial_id == "paper-SC-oracle-pid-s0-r0"


def test_scene_parameters_are_checked_against_the_scenario():
    with pytest.raises(ValueError, match="side"):
        _spec(scenario="SW", variant="x", env_overrides=env_overrides.encode(scenario_params={"side": "up"}))


def test_empty_overrides_change_nothing_and_a_stop_distance_moves_the_stop():
    plain = run_one(_spec())["row"]
    same = run_one(_spec(variant="same", env_overrides=env_overrides.encode()))["row"]
    keys = [k for k in plain if k not in ("trial_id", "variant", "loc_ms_median")]
    pd.testing.assert_series_equal(pd.Series({k: plain[k] for k in keys}, dtype=object),
                                   pd.Series({k: same[k] for k in keys}, dtype=object))  # NaN equals NaN here
    near = run_one(_spec(variant="near", env_overrides=env_overrides.encode(task={"stop_distance": 0.5})))["row"]
    assert near["success"] and plain["success"]
    # 0.2 m farther at <= v_max = 0.4 m/s takes at least 0.5 s = 5 more steps
    assert near["steps"] >= plain["steps"] + 5


def test_prior_reaches_the_stage():
    assert make_env(_spec(localizer="gr", prior=True)).get_wrapper_attr("use_prior")
    assert not make_env(_spec(localizer="gr")).get_wrapper_attr("use_prior")
