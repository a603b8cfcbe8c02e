"""Two controller rules against hand-worked values: the filters' yaw innovation is taken on the circle,
and a learned policy refuses an env whose drive limits or control period differ from its training env's.

Filter: with H = I, P = diag(p) and R = diag(r), the Kalman gain is K = p / (p + r) per axis and the
update is x + K y with y = wrap(z - x); a belief at +179 deg and a measurement at -179 deg give
y = +2 deg (not -358 deg), so the yaw moves by +2 K deg across +-180 deg, and NIS = y^2 / (p + r).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controllers import filters, policy_io
from controllers.base import EnvBinding
from dock_env.env import CartDockEnv
from dock_env.specs import RobotSpec, TaskSpec

SIGMA_P = math.radians(5.0)  # the belief's yaw sigma after the first measurement (P = R of that one)
SIGMA_R = math.radians(0.5)  # the second measurement's yaw sigma
COV_P = np.diag([0.01**2, 0.01**2, SIGMA_P**2])
COV_R = np.diag([0.01**2, 0.01**2, SIGMA_R**2])
GAIN_YAW = SIGMA_P**2 / (SIGMA_P**2 + SIGMA_R**2)  # 25 / 25.25 = 0.990099


def wrap_deg(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def two_updates(kind: str, belief_deg: float, measured_deg: float, **params):
    f = {"ekf": filters.PoseEKF, "ukf": filters.PoseUKF}[kind](**params)
    assert f.update((1.0, 0.2, math.radians(belief_deg)), COV_P)  # initialises: x = z, P = R
    accepted = f.update((1.0, 0.2, math.radians(measured_deg)), COV_R)
    return f, accepted


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("belief, measured", [(179.0, -179.0), (-179.0, 179.0), (178.5, -177.5)])
def test_a_yaw_measurement_across_pi_moves_the_belief_the_short_way(kind, belief, measured):
    f, accepted = two_updates(kind, belief, measured)
    short = wrap_deg(measured - belief)  # +2, -2, +4 deg
    assert accepted  # a 2 deg innovation passes the gate (a 358 deg one would not)
    expected = wrap_deg(belief + GAIN_YAW * short)
    moved = wrap_deg(math.degrees(f.pose.yaw) - expected)
    assert abs(moved) < 1e-3, (math.degrees(f.pose.yaw), expected)
    assert -math.pi <= f.pose.yaw < math.pi
    y = math.radians(short)
    assert f.nis == pytest.approx(y * y / (SIGMA_P**2 + SIGMA_R**2), rel=1e-3)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_without_a_gate_the_update_still_takes_the_short_way(kind):
    f, accepted = two_updates(kind, 179.0, -179.0, gate_probability=1.0)
    assert accepted
    # +179 + 0.990099 x 2 = 180.98 deg, i.e. -179.02 deg; the long way would land near 179 - 354 = -175 deg
    assert math.degrees(f.pose.yaw) == pytest.approx(-179.0198, abs=1e-3)
    assert f.covariance[2, 2] == pytest.approx(SIGMA_P**2 * SIGMA_R**2 / (SIGMA_P**2 + SIGMA_R**2), rel=1e-3)


def test_the_residual_is_wrapped():
    d = filters.residual(np.array([0.0, 0.0, math.radians(-179.0)]), np.array([0.0, 0.0, math.radians(179.0)]))
    assert math.degrees(d[2]) == pytest.approx(2.0)
    d = filters.residual(np.array([0.3, -0.1, math.radians(179.0)]), np.array([0.1, 0.1, math.radians(-179.0)]))
    assert d[:2] == pytest.approx([0.2, -0.2]) and math.degrees(d[2]) == pytest.approx(-2.0)


# ------------------------------------------------------------------------------- the learned policy's specs

TRAINED = {"task": {"control_dt": 0.1}, "robot": {"v_max": 0.4, "omega_max": 1.0}}


@pytest.mark.parametrize("field, binding, message", [
    ("omega_max", EnvBinding(0.70, 0.1, 0.4, 0.8), "RobotSpec.omega_max = 1.0"),
    ("v_max", EnvBinding(0.70, 0.1, 0.3, 1.0), "RobotSpec.v_max = 0.4"),
    ("dt", EnvBinding(0.70, 0.2, 0.4, 1.0), "TaskSpec.control_dt = 0.1"),
])
def test_a_policy_refuses_an_env_with_another_drive_limit_or_period(tmp_path, field, binding, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        policy_io.check_trained_specs(TRAINED, tmp_path / "p.zip", binding)


def test_a_policy_accepts_the_env_it_was_trained_in_and_another_stop_distance(tmp_path):
    for binding in (EnvBinding(0.70, 0.1, 0.4, 1.0), EnvBinding(0.90, 0.1, 0.4, 1.0)):
        policy_io.check_trained_specs(TRAINED, tmp_path / "p.zip", binding)  # no error


@pytest.fixture(scope="module")
def shipped():
    """The shipped policy's controller, its JSON read as shipped; the network is not loaded (the check
    on bind reads the JSON only), which keeps this file fast."""
    from controllers.learned import LearnedController

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(policy_io, "load_model", lambda *args, **kwargs: None)
        return LearnedController("ppo")


def test_the_shipped_policy_refuses_on_bind_an_env_with_another_omega_max(shipped):
    recorded = json.loads(policy_io.config_path(shipped.path).read_text())["robot"]["omega_max"]
    other = RobotSpec(omega_max=recorded * 0.8)
    with pytest.raises(ValueError, match=r"RobotSpec\.omega_max"):
        shipped.bind(CartDockEnv(robot=other))
    with pytest.raises(ValueError, match=r"RobotSpec\.omega_max"):
        shipped.bind(CartDockEnv(robot=RobotSpec(omega_max=recorded * 1.25)))


def test_the_shipped_policy_binds_to_its_own_env(shipped):
    config = json.loads(policy_io.config_path(shipped.path).read_text())
    robot = RobotSpec(v_max=config["robot"]["v_max"], omega_max=config["robot"]["omega_max"])
    task = TaskSpec(control_dt=config["task"]["control_dt"])
    assert shipped.bind(CartDockEnv(robot=robot, task=task)) is shipped
    assert shipped.binding.omega_max == config["robot"]["omega_max"]
