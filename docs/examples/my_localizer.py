"""A localizer of your own, registered by name and run in the env for one episode.

CartExtent is a toy (errors of centimetres: it does not dock within the paper's 35 mm and 4 deg);
it shows the contract of `help(localizers.register)`, not a method. Run this file for the
episode; import it, or name it as the label ``my_localizer:CartExtent`` with this folder on the
Python path, and it is a localizer like "gr".
"""
import gymnasium as gym
import numpy as np

import controllers
import localizers
from dock_env import CartEstimate, Pose2D  # importing dock_env registers CartDock-v2


class CartExtent:
    """C in R from the extent of the points ahead (a toy for a scene with one cart facing the robot):
    yaw their principal axis, y the middle of their span across it, x half a rail length past the nearest."""

    def __init__(self, cart, max_range: float = 3.0):
        self.depth, self.max_range = cart.rail_length / 2, max_range

    def estimate(self, points):  # (N, 2) float array, metres, frame R, any N >= 0
        ahead = points[(points[:, 0] > 0) & (np.hypot(points[:, 0], points[:, 1]) < self.max_range)]
        if len(ahead) < 10:
            return None  # no cart seen
        axis = np.linalg.svd(ahead - ahead.mean(axis=0), full_matrices=False)[2][0]  # along the rails
        yaw = np.arctan(axis[1] / axis[0])
        c, s = np.cos(yaw), np.sin(yaw)
        u, v = ahead @ [c, s], ahead @ [-s, c]  # the points in axes along / across the rails
        mid = np.array([u.min() + self.depth, (v.min() + v.max()) / 2])
        pose = Pose2D(float(c * mid[0] - s * mid[1]), float(s * mid[0] + c * mid[1]), float(yaw))
        return CartEstimate(pose, covariance=np.diag([0.02, 0.02, 0.05]) ** 2)  # (x m, y m, yaw rad)^2

    def reset(self):  # no tracking state to forget
        pass


localizers.register("cart_extent", CartExtent)
if __name__ == "__main__":
    env = gym.make("CartDock-v2", scenario="SC", localizer="cart_extent")
    result = controllers.run_trial(env, controllers.make("pid", filter="ekf"), seed=0, start_offset=(0.05, 0.0))
    error = np.abs(result.raw_estimates - result.truth_cart)  # per scan: x m, y m, yaw rad (NaN: no estimate)
    print(f"estimates on {np.isfinite(error[:, 0]).sum()} of {result.steps + 1} scans; median error "
          f"x {np.nanmedian(error[:, 0]) * 1000:.0f} mm, y {np.nanmedian(error[:, 1]) * 1000:.0f} mm, "
          f"yaw {np.degrees(np.nanmedian(error[:, 2])):.1f} deg; docked: {result.success}")
