"""The sweep's covariance term against the exact motion it linearises, and in the loop."""

import math

import gymnasium as gym
import numpy as np
import pytest

import controllers
import dock_env
from dock_env.deskew import twist_displacement
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.realism import realism_kwargs
from dock_env.specs import CartSpec, RobotSpec
from dock_env.sweep_covariance import sweep_covariance, twist_covariance


def test_points_of_one_time_match_the_sample_covariance_of_the_exact_displacement():
    # every point of the cart measured dt = 0.08 s after the reference with a twist off by du ~ N(0, Sigma_u):
    # C seen from the displaced frame is inverse(exp(dt du)) C, exactly
    rng = np.random.default_rng(5)
    cart_pose, dt = Pose2D(1.3, 0.12, 0.05), 0.08
    sigma_u = np.diag([0.04**2, 0.08**2])
    errors = []
    for du in rng.multivariate_normal([0, 0], sigma_u, 30000):
        step = Pose2D(*twist_displacement(du[0], du[1], np.array([dt]))[0])
        seen = compose(inverse(step), cart_pose)
        errors.append([seen.x - cart_pose.x, seen.y - cart_pose.y, seen.yaw - cart_pose.yaw])
    cart = CartSpec()
    points = np.array([[cart_pose.x, cart_pose.y]])  # one point at C's origin: on the cart
    model = sweep_covariance(points, np.array([dt]), 0.0, cart_pose, cart, sigma_u)
    np.testing.assert_allclose(model, np.cov(np.array(errors).T), rtol=0.05, atol=1e-9)


def test_the_twist_error_is_the_whole_twist_without_deskew_and_odometrys_noise_with_it():
    robot = RobotSpec(odom_v_sigma=0.005, odom_omega_sigma=0.004, odom_scale_sigma=0.01)
    np.testing.assert_allclose(twist_covariance(0.3, 0.1, False, robot), [[0.09, 0.03], [0.03, 0.01]])
    np.testing.assert_allclose(twist_covariance(0.3, 0.1, True, robot),
                               np.diag([0.005**2 + 0.003**2, 0.004**2 + 0.001**2]))


def test_points_off_the_cart_add_nothing_and_mismatched_times_are_an_error():
    cart, pose = CartSpec(), Pose2D(1.0, 0.0, 0.0)
    far = np.array([[3.0, 2.0], [-1.0, 0.0]])
    assert not sweep_covariance(far, np.array([0.05, 0.05]), 0.0, pose, cart, np.eye(2)).any()
    with pytest.raises(ValueError, match="2 points but 1 point times"):
        sweep_covariance(far, np.array([0.05]), 0.0, pose, cart, np.eye(2))


def test_in_the_loop_a_skewed_scans_estimates_are_no_longer_taken_as_millimetre_exact():
    # rotating scans, no de-skew: GR's own covariance alone put the legs' NEES in the thousands (the sweep
    # moves them by up to 30 mm); with the sweep's term their mean NEES over an approach is tens at most
    kwargs = realism_kwargs("skew")
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", prior=True, **kwargs)
    result = controllers.run_trial(env, controllers.make("pid"), seed=2)
    env.close()
    legs = (result.estimate_evidence == "legs") & np.isfinite(result.scan_nees)
    assert legs.sum() >= 10
    assert np.mean(result.scan_nees[legs]) < 60
    sd_along = np.sqrt(result.estimate_covariances[legs][:, 0, 0])
    assert np.median(sd_along) > 0.005  # the sweep's millimetres, not the fit's
    assert math.isfinite(result.stop_errors[0])
