"""The far-end bias filter: the switch by geometry, its measurement Jacobian, the leg phase as the
scale EKF, and a constant far-end bias kept out of the pose."""

import math

import numpy as np
import pytest

import controllers
from controllers.far_end_filter import FarEndEKF
from controllers.filter_registry import make_filter
from controllers.lidar_view import DEFAULT_VIEW, LidarView
from dock_env.specs import CartSpec, LidarSpec


def test_the_view_of_the_default_specs_is_the_mouth_plane_and_the_front_corner_units():
    assert DEFAULT_VIEW.mouth_x == pytest.approx(-CartSpec().rail_length / 2)  # goal_offset (0, 0)
    assert DEFAULT_VIEW.lidars == tuple((m.x, m.y) for m in LidarSpec().mounts)


@pytest.mark.parametrize(("cart", "far"), [
    ((1.0, 0.0, 0.0), False),   # units at x_C = 0.3 - 1.0 = -0.70 < -0.62: the faces are in view
    ((0.93, 0.0, 0.0), False),  # -0.63
    ((0.91, 0.0, 0.0), True),   # -0.61 >= mouth_x - margin = -0.62
    ((0.5, 0.0, 0.0), True),
    # turned by 90 deg: x_C = sin(90) (m_y - 0) = m_y = +-0.175 for the two units, both past -0.62
    ((0.0, 0.0, math.pi / 2), True),
    # C straight ahead, one unit turned away: C at (1.0, 0.7, 0): x_C = 0.3 - 1.0 = -0.7 for both
    ((1.0, 0.7, 0.0), False),
])
def test_the_far_end_phase_starts_when_every_unit_reaches_the_mouth_plane(cart, far):
    f = FarEndEKF(view=LidarView(-0.6, ((0.3, 0.175), (0.3, -0.175))), mouth_margin=0.02)
    assert f.far_end_phase(cart) is far


def test_one_unit_still_before_the_mouth_keeps_the_leg_phase():
    # C yawed so that the units' x_C differ: yaw 0.3, C at (0.9, 0): x_C = cos(.3)(0.3-0.9) + sin(.3)(+-0.175)
    view = LidarView(-0.6, ((0.3, 0.175), (0.3, -0.175)))
    xs = [math.cos(0.3) * (0.3 - 0.9) + math.sin(0.3) * my for my in (0.175, -0.175)]
    assert min(xs) < -0.62 <= max(xs)  # one before, one past
    assert FarEndEKF(view=view).far_end_phase((0.9, 0.0, 0.3)) is False


def test_the_measurement_jacobian_is_the_derivative_of_h():
    f = FarEndEKF()
    f.update((0.5, 0.02, 0.1), covariance=np.diag([1e-6, 1e-6, 1e-6]))
    x = np.array([0.5, 0.02, 0.1, 1.0, 0.03])

    def h(state):
        yaw, b = state[2], state[4]
        return np.array([state[0] + b * math.cos(yaw), state[1] + b * math.sin(yaw), yaw])

    numeric = np.column_stack([(h(x + d) - h(x - d)) / 2e-7 for d in np.eye(5) * 1e-7])
    c, s, b = math.cos(0.1), math.sin(0.1), 0.03
    analytic = np.array([[1, 0, -b * s, 0, c], [0, 1, b * c, 0, s], [0, 0, 1, 0, 0]])
    np.testing.assert_allclose(numeric, analytic, atol=1e-8)


def _drive(f, steps, v=0.2, dt=0.2, bias=0.0, start=1.2):
    """Drive straight at the cart (C at (start - v t, 0, 0) in R), measuring C with an error ``bias``
    along the rails once the default units (x = 0.3 in R) are past the default mouth (x_C = -0.6)
    less the margin, i.e. 0.3 - x >= -0.62; returns the true x at the end."""
    truth = start
    for _ in range(steps):
        f.predict(v, 0.0, dt)
        truth -= v * dt
        f.update((truth + (bias if 0.3 - truth >= -0.62 else 0.0), 0.0, 0.0))
    return truth


def test_in_the_leg_phase_it_is_the_scale_ekf():
    a, b = make_filter("ekf_far_end"), make_filter("ekf_scale")
    for f in (a, b):
        f.update((2.0, 0.05, 0.02))
        for k in range(8):  # 8 x 0.04 m: C stays beyond 1.6 m, the units far before the mouth
            f.predict(0.2, 0.01, 0.2)
            f.update((2.0 - 0.04 * (k + 1), 0.05, 0.02 - 0.002 * (k + 1)))
    np.testing.assert_allclose(a.state[:4], b.state, atol=1e-12)
    np.testing.assert_allclose(a.state_covariance[:4, :4], b.state_covariance, atol=1e-15)
    assert a.bias == 0.0


def test_a_constant_far_end_bias_goes_into_b_and_not_into_the_pose():
    """Far-end estimates 30 mm long (the prior's sd) over the last 23 of 30 steps: the scale EKF follows them, this
    filter keeps the pose on odometry (exact here) and learns the bias."""
    far, plain = make_filter("ekf_far_end", sigma_xy=0.002), make_filter("ekf_scale", sigma_xy=0.002)
    for f in (far, plain):
        f.update((1.2, 0.0, 0.0))
    truth = _drive(far, 30, bias=0.03)
    _drive(plain, 30, bias=0.03)
    assert abs(far.pose.x - truth) < 0.004, far.pose.x - truth
    assert abs(plain.pose.x - truth) > 0.015, plain.pose.x - truth  # what the bias does unmodelled
    assert far.bias == pytest.approx(0.03, abs=0.004)


def test_the_env_view_reaches_the_filter_through_bind():
    import gymnasium as gym

    import dock_env

    cart = CartSpec(rail_length=1.0)
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", cart=cart)
    pid = controllers.make("pid", filter="ekf_far_end")
    pid.bind(env)
    pid.predict(env.reset(seed=0)[0])
    assert pid._slots[0].belief.filter.view.mouth_x == pytest.approx(-0.5)
    env.close()


def test_the_trials_belief_nees_is_the_quadratic_form_of_its_error():
    from controllers.evaluation import TrialResult

    truth = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    beliefs = np.array([[1.01, 0.0, 0.0], [1.0, 0.02, 0.01], [np.nan] * 3])
    cov = np.array([np.diag([1e-4, 1e-4, 1e-4]), np.diag([1e-4, 4e-4, 1e-4]), np.full((3, 3), np.nan)])
    empty = np.zeros((3, 3))
    result = TrialResult(True, False, True, 2, "stop", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.arange(3) * 0.1,
                         empty, truth, empty, beliefs, np.zeros((2, 2)), np.zeros(3), cov,
                         np.full(3, np.nan), np.full((3, 3, 3), np.nan), np.full(3, ""), np.full(3, np.nan))
    # 0.01^2 / 1e-4 = 1; 0.02^2 / 4e-4 + 0.01^2 / 1e-4 = 1 + 1 = 2; no belief: NaN
    np.testing.assert_allclose(result.belief_nees, [1.0, 2.0, np.nan])


def test_a_trials_consistency_columns_count_the_steps_under_the_bound():
    from experiments.runner.trial import NEES_95, _consistency

    assert math.isclose(NEES_95, 7.8147, abs_tol=1e-4)  # chi2.ppf(0.95, 3), from tables
    row = _consistency(np.array([1.0, 10.0, np.nan, 3.0, 8.0]))
    assert row == {"belief_nees_mean": pytest.approx(5.5), "belief_nees_within_95": 0.5}
    assert all(math.isnan(v) for v in _consistency(np.array([np.nan])).values())
