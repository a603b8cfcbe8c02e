"""The graceful controller: the smooth control law against hand-worked values, its symmetry, the stop
and lost rules, its parameters, and closed-loop docking (oracle in SC, GR in the paper's scenarios).

Hand-worked values use Nav2's docking defaults: k_phi = 3, k_delta = 2, beta = 0.4, lambda = 2,
v_min = 0.1 m/s, v_max = 0.25 m/s, omega_max = 0.75 rad/s, slowdown radius 0.25 m, deceleration
2.5 m/s^2, and

    kappa = -1/r [k_delta (delta - atan(-k_phi phi)) + (1 + k_phi / (1 + (k_phi phi)^2)) sin(delta)]
    v = v_max / (1 + beta |kappa|^lambda), then min with v_max d / 0.25 and sqrt(2 d 2.5), clamp [0.1, 0.25]
    omega = clamp(kappa v, +-0.75), v = omega / kappa
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controllers
import controllers.registry
import dock_env
from controllers.graceful import GracefulParams, curvature, ego_polar, smooth_control_law
from dock_env import PAPER_START_OFFSETS

DEFAULTS = GracefulParams()
DEFAULT_ENV = gym.make("CartDock-v0")  # stop_distance 0.70 m, dt 0.1 s, v_max 0.4 m/s, omega_max 1.0 rad/s


def bound(controller):
    return controller.bind(DEFAULT_ENV)


def estimate(cart_x: float, cart_y: float, cart_yaw: float, valid: bool = True) -> np.ndarray:
    return np.array([float(valid), cart_x, cart_y, math.cos(cart_yaw), math.sin(cart_yaw), 0.0, 0.0], np.float32)


# ------------------------------------------------------------------------------------------- the law by hand

def test_straight_ahead_and_aligned_drives_straight_at_full_speed():
    # r = 1, phi = delta = 0: both terms vanish, kappa = 0; v = 0.25 / (1 + 0) = 0.25; 0.25 * 1 / 0.25 = 1 and
    # sqrt(2 * 1 * 2.5) = 2.24 do not bind
    assert curvature(1.0, 0.0, 0.0, 3.0, 2.0) == 0.0
    v, omega = smooth_control_law(1.0, 0.0, 0.0, DEFAULTS)
    assert v == pytest.approx(0.25) and omega == 0.0


def test_a_heading_error_alone():
    # r = 2, phi = 0, delta = 0.1: atan(0) = 0, proportional 2 * 0.1 = 0.2;
    # feedback (1 + 3 / 1) sin(0.1) = 4 * 0.0998334 = 0.3993337; kappa = -(0.5993337) / 2 = -0.2996668
    kappa = curvature(2.0, 0.0, 0.1, 3.0, 2.0)
    assert kappa == pytest.approx(-0.2996668, abs=1e-6)
    # v = 0.25 / (1 + 0.4 * 0.2996668^2) = 0.25 / (1 + 0.4 * 0.0898002) = 0.25 / 1.0359201 = 0.2413314
    # omega = -0.2996668 * 0.2413314 = -0.0723190
    v, omega = smooth_control_law(2.0, 0.0, 0.1, DEFAULTS)
    assert v == pytest.approx(0.2413314, abs=1e-6)
    assert omega == pytest.approx(-0.0723190, abs=1e-6)


def test_heading_and_target_orientation_errors():
    # r = 0.5, phi = 0.2, delta = -0.3: k_phi phi = 0.6, atan(-0.6) = -0.5404195;
    # proportional 2 * (-0.3 + 0.5404195) = 0.4808390;
    # feedback (1 + 3 / 1.36) sin(-0.3) = 3.2058824 * (-0.2955202) = -0.9474029;
    # kappa = -(0.4808390 - 0.9474029) / 0.5 = 0.9331278
    kappa = curvature(0.5, 0.2, -0.3, 3.0, 2.0)
    assert kappa == pytest.approx(0.9331278, abs=1e-6)
    # v = 0.25 / (1 + 0.4 * 0.8707275) = 0.25 / 1.3482910 = 0.1854199 (0.25 * 0.5 / 0.25 = 0.5 does not bind)
    # omega = 0.9331278 * 0.1854199 = 0.1730205
    v, omega = smooth_control_law(0.5, 0.2, -0.3, DEFAULTS)
    assert v == pytest.approx(0.1854199, abs=1e-6)
    assert omega == pytest.approx(0.1730205, abs=1e-6)


def test_a_saturated_turn_rate_keeps_the_curvature():
    # r = 0.2, phi = 0, delta = -0.6: proportional 2 * (-0.6) = -1.2; feedback 4 sin(-0.6) = 4 * (-0.5646425)
    # = -2.2585700; kappa = 3.4585700 / 0.2 = 17.292850
    kappa = curvature(0.2, 0.0, -0.6, 3.0, 2.0)
    assert kappa == pytest.approx(17.292850, abs=1e-5)
    # v = 0.25 / (1 + 0.4 * 299.04) = 0.0021 -> raised to v_min 0.1; kappa v = 1.729 > 0.75:
    # omega = 0.75 and v = 0.75 / 17.292850 = 0.0433705
    v, omega = smooth_control_law(0.2, 0.0, -0.6, DEFAULTS)
    assert omega == pytest.approx(0.75)
    assert v == pytest.approx(0.0433705, abs=1e-6)
    assert omega / v == pytest.approx(kappa)
    # a tighter drive limit saturates earlier, still on the same curve
    v2, omega2 = smooth_control_law(0.2, 0.0, -0.6, DEFAULTS, omega_max=0.5)
    assert omega2 == pytest.approx(0.5) and omega2 / v2 == pytest.approx(kappa)


def test_slowdown_within_the_radius_and_the_deceleration_limit():
    # kappa = 0 (straight ahead); d = 0.15 < 0.25: v = 0.25 * 0.15 / 0.25 = 0.15
    v, omega = smooth_control_law(0.45, 0.0, 0.0, DEFAULTS, distance=0.15)
    assert v == pytest.approx(0.15) and omega == 0.0
    # d = 0.05: 0.25 * 0.05 / 0.25 = 0.05, raised to v_min = 0.1
    assert smooth_control_law(0.45, 0.0, 0.0, DEFAULTS, distance=0.05)[0] == pytest.approx(0.1)
    # outside the radius (d = 0.3): no slowdown
    assert smooth_control_law(0.45, 0.0, 0.0, DEFAULTS, distance=0.3)[0] == pytest.approx(0.25)
    # deceleration 0.05 m/s^2, d = 0.2: sqrt(2 * 0.2 * 0.05) = sqrt(0.02) = 0.1414214 < 0.25 * 0.2 / 0.25 = 0.2
    slow = GracefulParams(deceleration_max=0.05)
    assert smooth_control_law(0.45, 0.0, 0.0, slow, distance=0.2)[0] == pytest.approx(0.1414214, abs=1e-6)


def test_ego_polar_coordinates_and_the_turn_direction():
    # T = (1, 1, 0): line of sight atan2(-1, 1) = -pi/4, r = sqrt(2), phi = 0 - pi/4, delta = -pi/4
    r, phi, delta = ego_polar((1.0, 1.0, 0.0))
    assert (r, phi, delta) == pytest.approx((math.sqrt(2.0), -math.pi / 4, -math.pi / 4))
    assert curvature(r, phi, delta, 3.0, 2.0) > 0  # a target on the left: turn left
    assert ego_polar((2.0, 0.0, 0.3)) == pytest.approx((2.0, 0.3, 0.0))


@settings(max_examples=200, deadline=None)
@given(r=st.floats(0.05, 3.0), phi=st.floats(-3.1, 3.1), delta=st.floats(-3.1, 3.1), d=st.floats(0.0, 2.0))
def test_mirrored_coordinates_give_the_mirrored_command(r, phi, delta, d):
    v, omega = smooth_control_law(r, phi, delta, DEFAULTS, distance=d)
    v_m, omega_m = smooth_control_law(r, -phi, -delta, DEFAULTS, distance=d)
    assert v_m == pytest.approx(v, abs=1e-12) and omega_m == pytest.approx(-omega, abs=1e-12)
    assert abs(omega) <= 0.75 + 1e-12 and v <= 0.25 + 1e-12


# ----------------------------------------------------------------------------------- the controller in the env

def test_the_target_lies_projection_past_the_stop_point():
    # C at (1.7, 0.1, 0) in R: S at (1.0, 0.1), T = S + 0.25 m along x = (1.25, 0.1, 0); d = 1.0 m to S.
    # line of sight atan2(-0.1, 1.25) = -0.0798300 = phi = delta; r = 1.2539936;
    # k_phi phi = -0.2394900, atan(0.2394900) = 0.2350439; proportional 2 * (-0.0798300 - 0.2350439) = -0.6297478;
    # feedback (1 + 3 / 1.0573555) sin(-0.0798300) = 3.8372622 * (-0.0797452) = -0.3060031;
    # kappa = 0.9357509 / 1.2539936 = 0.7462197 (to 1e-4)
    # v = 0.25 / (1 + 0.4 * 0.5568439) = 0.25 / 1.2227376 = 0.204459; omega = 0.7462 * 0.204459 = 0.152575
    # action = (0.204459 / 0.4, 0.152575 / 1.0) = (0.511148, 0.152575)
    controller = bound(controllers.make("graceful"))
    action, _ = controller.predict(estimate(1.7, 0.1, 0.0))
    assert action == pytest.approx([0.511148, 0.152575], abs=2e-4)
    assert controller.phase == "approach"


def test_a_mirrored_pose_gives_the_mirrored_action():
    controller = bound(controllers.make("graceful"))
    for x, y, yaw in [(1.9, 0.05, 0.17), (1.5, -0.12, -0.05), (1.0, 0.02, 0.3)]:
        a, _ = controller.predict(estimate(x, y, yaw), episode_start=[True])
        m, _ = controller.predict(estimate(x, -y, -yaw), episode_start=[True])
        assert m == pytest.approx([a[0], -a[1]], abs=1e-6)


def test_it_stops_at_the_stop_point_and_stays_stopped():
    controller = bound(controllers.make("graceful"))
    # 20 mm before S: 0.25 * 0.02 / 0.25 = 0.02 m/s, raised to v_min = 0.1 m/s (below d / dt = 0.2 m/s)
    near, _ = controller.predict(estimate(0.72, 0.0, 0.0))
    assert near == pytest.approx([0.1 / 0.4, 0.0], abs=1e-3) and controller.phase == "approach"
    # 5 mm before S: v_min 0.1 m/s would pass S within the 0.1 s step; capped to d / dt = 0.05 m/s
    close, _ = controller.predict(estimate(0.705, 0.0, 0.0))
    assert close == pytest.approx([0.05 / 0.4, 0.0], abs=1e-3)
    at, _ = controller.predict(estimate(0.701, 0.0, 0.0))  # 1 mm before S, within stop_tolerance
    assert np.all(at == 0) and controller.phase == "stop"
    later, _ = controller.predict(estimate(1.5, 0.0, 0.0))  # latched until the next episode
    assert np.all(later == 0) and controller.phase == "stop"
    again, _ = controller.predict(estimate(1.5, 0.0, 0.0), episode_start=[True])
    assert again[0] > 0


def test_no_estimate_yet_then_lost():
    controller = bound(controllers.make("graceful", estimate_timeout=0.25))
    none, _ = controller.predict(estimate(0, 0, 0, valid=False), episode_start=[True])
    assert np.all(none == 0) and controller.belief is None
    moving, _ = controller.predict(estimate(1.9, 0.0, 0.0))
    assert moving[0] > 0
    for _ in range(2):  # carried by odometry through a short dropout
        held, _ = controller.predict(estimate(0, 0, 0, valid=False))
    assert held[0] > 0 and controller.phase == "approach"
    for _ in range(2):
        lost, _ = controller.predict(estimate(0, 0, 0, valid=False))
    assert np.all(lost == 0) and controller.phase == "lost"


def test_params_labels_and_bad_arguments():
    assert controllers.parse_params("graceful", ["k_phi=2", "lambda_=1.5"]) == {"k_phi": 2.0, "lambda_": 1.5}
    assert controllers.make("graceful", k_phi=2).params.k_phi == 2.0
    assert "graceful" in controllers.names() and "graceful+ekf" in controllers.registry.labels()
    ekf = controllers.make_from_label("graceful+ekf")
    assert ekf.filter_name == "ekf"
    with pytest.raises(ValueError, match="GracefulParams.k_delta"):
        controllers.make("graceful", k_delta=0.0)
    with pytest.raises(ValueError, match="GracefulParams.v_linear_min"):
        controllers.make("graceful", v_linear_min=0.3)
    with pytest.raises(ValueError, match="k_ph"):
        controllers.make("graceful", k_ph=2.0)
    with pytest.raises(ValueError, match="k_phi"):
        controllers.parse_params("graceful", ["k_phi=fast"])
    with pytest.raises(ValueError, match="not bound to an env"):
        controllers.make("graceful").predict(np.zeros(7))
    with pytest.raises(ValueError, match="non-finite"):
        bound(controllers.make("graceful")).predict([1, 1.9, np.nan, 1, 0, 0, 0])


# ------------------------------------------------------------------------------------------------ closed loop

def _assert_docked(result, label):
    x, y, yaw = result.stop_errors
    assert result.success and not result.collided, (label, result.final_phase, result.stop_errors)
    assert abs(x) <= 0.035 and abs(y) <= 0.035 and abs(yaw) <= math.radians(4), (label, result.stop_errors)


@pytest.mark.parametrize("offset", PAPER_START_OFFSETS)
def test_oracle_graceful_docks_in_sc_from_the_paper_start_poses(offset):
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="oracle")
    result = controllers.run_trial(env, controllers.make("graceful"), seed=0, start_offset=offset)
    _assert_docked(result, offset)


@pytest.mark.parametrize("scenario", dock_env.PAPER_SCENARIOS)
def test_gr_graceful_docks_in_the_paper_scenarios(scenario):
    env = gym.make(dock_env.ENV_ID, scenario=scenario, localizer="gr")
    result = controllers.run_trial(env, controllers.make("graceful"), seed=0, start_offset=(0.05, math.radians(10)))
    _assert_docked(result, scenario)
