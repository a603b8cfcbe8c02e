"""A trial's record of the localizer's estimates: errors against the truth at each scan's stamp,
their NEES, and the per-evidence columns of trials.csv."""

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import chi2

import controllers
import dock_env
from controllers.evaluation import TrialResult
from dock_env.localization import OracleLocalizer


def test_with_latency_the_scan_errors_are_the_oracles_noise_and_its_nees_is_chi_square_3():
    # the oracle's estimate is the truth at its scan plus N(0, diag(3 mm, 3 mm, 0.3 deg)^2), delivered 0.3 s
    # later: against the truth at delivery it is off by the robot's motion, against the truth at its stamp
    # by the noise alone, and e^T Sigma^-1 e of that noise is chi-square with 3 degrees of freedom
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer=OracleLocalizer(), latency=0.3)
    result = controllers.run_trial(env, controllers.make("pid"), seed=1)
    env.close()
    scan, delivered = result.scan_errors, result.estimate_errors
    has = np.isfinite(scan[:, 0])
    assert has.sum() > 40
    assert np.sqrt(np.mean(scan[has, 0] ** 2)) < 0.0045  # 3 mm noise, not the motion
    assert np.sqrt(np.mean(delivered[has, 0] ** 2)) > 0.03  # ~0.3 m/s x 0.3 s behind
    nees = result.scan_nees[has]
    n = len(nees)
    lo, hi = chi2.ppf(0.001, 3 * n) / n, chi2.ppf(0.999, 3 * n) / n
    assert lo <= nees.mean() <= hi


def test_truth_at_interpolates_the_robot_between_two_observations():
    # R drives straight along C's axis from 1.0 m to 0.9 m before C in 0.1 s: halfway, C is 0.95 m ahead
    truth = np.array([[1.0, 0.0, 0.0], [0.9, 0.0, 0.0]])
    none = np.full((2, 3, 3), np.nan)
    result = TrialResult(True, False, True, 1, "stop", (0.0,) * 3, (0.0,) * 3, np.array([0.0, 0.1]),
                         np.zeros((2, 3)), truth, truth, truth, np.zeros((1, 2)), np.zeros(2), none,
                         np.array([0.05, np.nan]), none, np.array(["", ""]), np.full(2, np.nan))
    at = result.truth_at(np.array([0.05, np.nan, 0.1]))
    np.testing.assert_allclose(at[0], [0.95, 0.0, 0.0], atol=1e-12)
    assert np.isnan(at[1]).all()
    np.testing.assert_allclose(at[2], [0.9, 0.0, 0.0], atol=1e-12)


def test_the_trial_columns_count_each_evidence_and_its_lag1_autocorrelation():
    from experiments.runner.trial import _scan_consistency

    k = 8
    truth = np.tile([1.0, 0.0, 0.0], (k, 1))  # C straight ahead: its axis is R's x
    along = np.array([0.004, 0.002, -0.002, 0.001, 0.002, 0.001, 0.003, 0.0])  # along-rail errors, m
    estimates = truth + np.column_stack([along, np.zeros(k), np.zeros(k)])
    estimates[-1] = np.nan  # no estimate at the last step
    cov = np.tile(np.diag([1e-6, 1e-6, 1e-6]), (k, 1, 1))  # 1 mm, 1 mm, 1 mrad
    evidence = np.array(["legs"] * 4 + ["far_ends"] * 3 + [""])
    stamps = np.arange(k) * 0.1
    result = TrialResult(True, False, True, k - 1, "stop", (0.0,) * 3, (0.0,) * 3, stamps, np.zeros((k, 3)), truth,
                         estimates, truth, np.zeros((k - 1, 2)), np.zeros(k), np.full((k, 3, 3), np.nan), stamps,
                         cov, evidence, np.array([0.5, 1.5, np.nan, 2.0, np.nan, np.nan, np.nan, np.nan]))
    row = _scan_consistency(result)
    assert row["scan_count_legs"] == 4 and row["scan_count_far_ends"] == 3
    assert row["scan_nees_mean_legs"] == pytest.approx((16 + 4 + 4 + 1) / 4)  # (4 mm / 1 mm)^2, ...
    assert row["scan_nees_mean_far_ends"] == pytest.approx((4 + 1 + 9) / 3)
    # legs, mm: pairs (4, 2), (2, -2), (-2, 1): 8 - 4 - 2 = 2 over sqrt((16 + 4 + 4) (4 + 4 + 1))
    assert row["scan_along_lag1_legs"] == pytest.approx(2 / math.sqrt(24 * 9))
    assert math.isnan(row["scan_along_lag1_far_ends"])  # 2 pairs: too few
    assert row["belief_nis_mean"] == pytest.approx((0.5 + 1.5 + 2.0) / 3)
