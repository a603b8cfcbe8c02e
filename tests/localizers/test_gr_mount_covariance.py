"""The mount calibration term of GR's covariance against the rigid motion it linearises."""

import math

import numpy as np
import pytest

from localizers.gr.mount_covariance import mount_covariance


def _reported_cart(cart, mount, d, dpsi):
    """C's pose as a unit with mount error (d, dpsi) reports it: every point p goes to
    m + Rot(-dpsi)(p - m - d) (the driver's nominal mount), exactly, so C's origin and axis do too."""
    m = np.asarray(mount[:2])
    c, s = math.cos(-dpsi), math.sin(-dpsi)
    rot = np.array([[c, -s], [s, c]])
    origin = m + rot @ (np.asarray(cart[:2]) - m - d)
    return np.array([*origin, cart[2] - dpsi])


def test_one_unit_matches_the_sample_covariance_of_the_exact_rigid_motion():
    rng = np.random.default_rng(3)
    cart, mount = (1.2, -0.15, 0.1), (0.25, 0.1, 0.0)
    s_xy, s_yaw = 0.002, math.radians(0.2)
    errors = np.array([_reported_cart(cart, mount, rng.normal(0, s_xy, 2), rng.normal(0, s_yaw)) - cart
                       for _ in range(40000)])
    sample = np.cov(errors.T)
    model = mount_covariance(np.array(cart[:2]), np.array([mount]), s_xy, s_yaw)
    # the lateral lever: r = |c - m| = 1.02 m, so r s_yaw = 3.6 mm on top of 2 mm
    assert math.sqrt(model[1, 1]) == pytest.approx(math.hypot(s_xy, (cart[0] - mount[0]) * s_yaw), rel=1e-9)
    np.testing.assert_allclose(model, sample, rtol=0.05, atol=2e-8)


def test_two_units_average_their_independent_errors():
    rng = np.random.default_rng(4)
    cart, mounts = (0.9, 0.05, -0.2), np.array([[0.3, 0.2, 0.0], [-0.3, -0.2, math.pi]])
    s_xy, s_yaw = 0.002, math.radians(0.2)
    errors = []
    for _ in range(40000):
        each = [_reported_cart(cart, m, rng.normal(0, s_xy, 2), rng.normal(0, s_yaw)) - cart for m in mounts]
        errors.append(np.mean(each, axis=0))
    np.testing.assert_allclose(mount_covariance(np.array(cart[:2]), mounts, s_xy, s_yaw), np.cov(np.array(errors).T),
                               rtol=0.05, atol=2e-8)


def test_without_a_calibration_error_the_term_is_zero_and_no_mount_is_an_error():
    assert not mount_covariance(np.array([1.0, 0.0]), np.array([[0.2, 0.0, 0.0]]), 0.0, 0.0).any()
    with pytest.raises(ValueError, match="at least one mount"):
        mount_covariance(np.array([1.0, 0.0]), np.zeros((0, 3)), 0.002, 0.001)
