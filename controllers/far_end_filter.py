"""The far-end bias filter ("ekf_far_end"): the odometry-gain EKF plus the bias of GR's along-rail
position once the lidars are past the cart's mouth.

## What goes wrong without it
GR reads the cart's position along the rails from the legs' front faces while the lidars are
before the mouth plane, and from the rails' far ends once they are past it (the faces then face
away: `localizers.gr.refine`, step 4). Under the paper's sensing (`dock_env.realism` profile
``paper``, de-skewed, with the navigation prior), measured over the 36 trials of the paper
protocol (base seed 0): the along-rail error of leg-phase estimates has an rms of 1.7 mm; that of
far-end estimates 20 mm, made of a per-approach bias (sd 13 mm over trials, mean 6 mm: a wall
behind the cart, dropouts at grazing incidence, which beams happen to reach the end) and a white
part (sd 15 mm about each trial's mean, lag-1 autocorrelation -0.05). A filter that takes these
errors as independent averages the white part and keeps the bias: the robot then stops where the
biased far ends put the stop (27-33 mm off raw, and as far with the EKF, which only smooths).

## The state and the switch
State x = (x, y, yaw, s, b): C in R and the odometry gain as in the scale filters
(`controllers.filters`, "Worn drives"), plus b, the along-rail error of a far-end estimate, in
frame C. The cart is static, so b does not move with the robot: b' = b + w_b, w_b ~ N(0,
walk_bias^2 dt), and the prior is b ~ N(0, bias_sigma^2), set at the first measurement.

Whether an estimate comes from the far ends is read from the predicted state, not from the
estimate: unit j at m_j in R lies in C at x_C = cos(yaw) (m_jx - x) + sin(yaw) (m_jy - y); the
front faces (at x = mouth_x in C, facing the robot) are visible only from x_C < mouth_x. So the
estimate is a far-end one when every unit has x_C >= mouth_x - mouth_margin (the margin switches
a little early: over the same trials the last leg-phase estimate had its front unit at
x_C <= mouth_x + 3 mm and the first far-end one at x_C >= mouth_x + 1 mm).

## Measurement model
Leg phase: z = (x, y, yaw) + n, H = [I3 0 0], as the other filters.
Far-end phase: the along-rail reading is off by b along the cart's axis a = (cos yaw, sin yaw):

    h(x) = (x + b cos yaw, y + b sin yaw, yaw),
    H = [[1, 0, -b sin yaw, 0, cos yaw], [0, 1, b cos yaw, 0, sin yaw], [0, 0, 1, 0, 0]],

and the white part adds far_end_sigma^2 along a to R: R_far = R + far_end_sigma^2 [a a^T, 0; 0, 0].
Once the lidars pass the mouth, the first far-end estimate disagrees with the odometry-carried
leg-phase pose by the bias plus noise; with P_along (a few mm^2 after the leg phase) far smaller
than bias_sigma^2, the update puts the disagreement into b and leaves x where odometry carried
it, and later far-end estimates refine b, not x. Odometry drift is what moves x after that, and
what the far ends then correct, in proportion P_along / (P_along + bias_sigma^2 + ...).

Defaults: far_end_sigma 15 mm, the white part measured above; bias_sigma 30 mm, twice the
measured sd, because the bias depends on the scene (behind a cart with a wall at its back, TW,
the far ends read 30 mm long on average) and a prior narrower than a scene's bias pushes that
bias into x. What this filter leaves is odometry error over the last half metre, where no scan sees the
legs. The filter needs de-skewed scans (``deskew=True``): it keeps the pose the legs gave, and a
scan swept while the robot moves puts the sweep's skew into that pose. The realism study
(`experiments.studies.estimators`) measures what it buys, profile by profile. These
are assumptions about the sensing, to be measured again for another robot (`cartdock realism`
writes the trials to do it from).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.filters import ScaleEKF, ScaleFilterParams, condition_covariance, residual, scaled_motion_model
from controllers.lidar_view import DEFAULT_VIEW, LidarView
from dock_env.geometry import wrap_angle
from dock_env.validation import bounded


@dataclass(frozen=True)
class FarEndParams(ScaleFilterParams):
    """`ScaleFilterParams` plus the far-end bias and the switch (module docstring)."""

    bias_sigma: float = bounded(0.03, gt=0)  # m, prior sd of b (the per-approach far-end bias)
    far_end_sigma: float = bounded(0.015, ge=0)  # m, white along-rail noise of a far-end estimate
    walk_bias: float = bounded(0.001, ge=0)  # m/sqrt(s), random walk of b
    mouth_margin: float = bounded(0.02, ge=0)  # m, switch to far ends this far before the mouth plane


class FarEndEKF(ScaleEKF):
    """EKF of C in R, the odometry gain and the far-end bias b (module docstring)."""

    params_class = FarEndParams
    params: FarEndParams
    dim_x = 5
    uses_view = True  # make_filter hands it the env's LidarView

    def __init__(self, params: FarEndParams | None = None, view: LidarView | None = None, **overrides):
        self.view = view or DEFAULT_VIEW
        super().__init__(params, **overrides)

    @property
    def bias(self) -> float:
        """The estimated far-end bias b (m, along the rails), 0 before the first measurement."""
        return 0.0 if self._kf is None else float(np.ravel(self._kf.x)[4])

    def far_end_phase(self, x: Sequence[float]) -> bool:
        """Whether every lidar is within ``mouth_margin`` of the mouth plane or past it, for C at x in R."""
        c, s = math.cos(x[2]), math.sin(x[2])
        edge = self.view.mouth_x - self.params.mouth_margin
        return all(c * (mx - x[0]) + s * (my - x[1]) >= edge for mx, my in self.view.lidars)

    @staticmethod
    def state_transition(x, v, omega, dt):
        """The scale filters' step for (x, y, yaw, s); b is in C and stays."""
        return np.append(scaled_motion_model(np.asarray(x, dtype=float)[:4], v, omega, dt), x[4])

    def process_model(self, x, v, omega, dt):
        """blockdiag(F4, 1) and blockdiag(Q4, walk_bias^2 dt)."""
        F4, Q4 = super().process_model(np.asarray(x, dtype=float)[:4], v, omega, dt)
        F, Q = np.eye(5), np.zeros((5, 5))
        F[:4, :4], Q[:4, :4] = F4, Q4
        Q[4, 4] = self.params.walk_bias**2 * dt
        return F, Q

    def _initial_state(self, z, R):
        """x = (z, 1, 0), P = blockdiag(R, scale_sigma^2, bias_sigma^2)."""
        x4, P4 = super()._initial_state(z, R)
        P = np.zeros((5, 5))
        P[:4, :4] = P4
        P[4, 4] = self.params.bias_sigma**2
        return np.append(x4, 0.0), P

    def _update(self, z, R):
        kf = self._kf
        x = np.asarray(kf.x, dtype=float).ravel()
        if not self.far_end_phase(x):
            return super()._update(z, R)
        a = np.array([math.cos(x[2]), math.sin(x[2])])
        R = R.copy()
        R[:2, :2] += self.params.far_end_sigma**2 * np.outer(a, a)

        def h(state):
            state = np.asarray(state, dtype=float).ravel()
            yaw, b = state[2], state[4]
            return np.array([state[0] + b * math.cos(yaw), state[1] + b * math.sin(yaw), yaw]).reshape(3, 1)

        def jacobian(state):
            state = np.asarray(state, dtype=float).ravel()
            yaw, b = state[2], state[4]
            c, s = math.cos(yaw), math.sin(yaw)
            return np.array([[1, 0, -b * s, 0, c], [0, 1, b * c, 0, s], [0, 0, 1, 0, 0]], dtype=float)

        kf.update(z.reshape(3, 1), jacobian, h, R=R, residual=residual)
        kf.x[2, 0] = wrap_angle(float(kf.x[2, 0]))
        kf.P = condition_covariance(kf.P)
        return np.asarray(kf.y, dtype=float).reshape(3), np.asarray(kf.S, dtype=float)
