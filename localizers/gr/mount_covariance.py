"""What a lidar's mount calibration error does to GR's estimate: a covariance term, in closed form.

A unit nominally at m = (m_x, m_y) with heading psi in frame R truly sits at m + d with heading
psi + dpsi, d ~ N(0, s_xy^2 I2) and dpsi ~ N(0, s_yaw^2) per episode (`LidarSpec.mount_sigma_xy`,
``mount_sigma_yaw``; `dock_env.sensor_effects.perturbed_mounts`). The driver reports each of its
points through the nominal mount, so a point truly at p is reported at

    p' = m + Rot(-dpsi) (p - m - d)  ~  p - d - dpsi J (p - m),      J = [[0, -1], [1, 0]],

the same rigid motion for every point of that unit. A cart seen by that unit alone is then found
moved by that motion: C at c (its origin in R) with heading theta is estimated at

    e_j = (-d - dpsi J (c - m), -dpsi)   (x, y, yaw),

    A_j = Cov(e_j) = [[s_xy^2 I2 + s_yaw^2 r r^T, s_yaw^2 r], [s_yaw^2 r^T, s_yaw^2]],   r = J (c - m).

With several units the merged scan holds each unit's points; GR fits one cart to all of them, so
its error is about the average of the units' motions, e = sum_j e_j / n with the units' errors
independent: Cov(e) = sum_j A_j / n^2. Taking every unit's share as equal is the assumption here
(a unit that sees none of the cart overstates the average's spread by at most a factor n; one
that sees it alone, understates it by n).

The error is fixed for an episode: consecutive estimates share it (their errors are correlated
through it, lag-1 autocorrelation near 1), which a filter that takes each estimate's error as
independent cannot average away. The term is zero for a lidar without calibration error, so
GR's estimates and covariances are then exactly what they were without this module.
"""

from __future__ import annotations

import numpy as np

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def mount_covariance(cart_xy: np.ndarray, mounts: np.ndarray, sigma_xy: float, sigma_yaw: float) -> np.ndarray:
    """Cov(e) over (x, y, yaw) of C in R (module docstring) for C's origin at ``cart_xy`` (2,) and
    the nominal units at ``mounts`` (n, 2 or 3: x, y[, heading] in R)."""
    cart_xy = np.asarray(cart_xy, dtype=float).reshape(2)
    mounts = np.asarray(mounts, dtype=float)
    if mounts.ndim != 2 or not len(mounts):
        raise ValueError(f"mount_covariance needs at least one mount (rows x, y[, heading]), got shape {mounts.shape}")
    total = np.zeros((3, 3))
    if sigma_xy == 0 and sigma_yaw == 0:
        return total
    for m in mounts:
        r = _J @ (cart_xy - m[:2])
        total[:2, :2] += sigma_xy**2 * np.eye(2) + sigma_yaw**2 * np.outer(r, r)
        total[:2, 2] += sigma_yaw**2 * r
        total[2, :2] += sigma_yaw**2 * r
        total[2, 2] += sigma_yaw**2
    return total / len(mounts) ** 2
