"""GR parameters that are in truth properties of the lidar, derived from its `LidarSpec`.

The constants in `GRParams` were set for the default lidar (0.45 deg, range noise sigma(r) =
2 mm + 0.2 % of r). Three of them scale with the sensor:

* ``votes``, the Hough accumulator threshold, counts scan points on one line. The points a face
  segment of a given length collects are proportional to 1 / dtheta (spacing r dtheta / sin g,
  `experiments.tools.x_budget`), so the threshold keeps its share of them when it scales alike:
  votes = max(2, floor(10 dtheta_0 / dtheta)) with dtheta_0 = 2 pi / 800 (0.45 deg): 10 for the
  default lidar, 4 at 1.0 deg, 20 at 0.225 deg. ``leg_votes``, the same threshold of the short
  segment pass GR runs with a navigation prior (the legs' front faces), scales alike from its
  own 6: max(2, floor(6 dtheta_0 / dtheta)), 6 for the default lidar, 2 at 1.0 deg, 12 at 0.225 deg.
* ``band``, how far a rail point may lie from its inner-face line in the refinement, must hold the
  range noise: band = 4 sigma(r_0) with r_0 = 1.5 m, the middle of the ranges at which the lidars
  see the rails between the paper's start and stop, rounded to 0.1 mm: 0.02 m for the default
  lidar, 0.04 m for an RPLiDAR S2 (sigma 10 mm), 0.053 m for a Hokuyo UST-10LX.

The refinement's far-end model needs the beams themselves (mounts, angular grid, incidence
cut-off, range limits, dropout and noise models: `localizers.gr.beams`), so ``lidar`` is handed
on as the `GRParams` field of that name.

The paper's own values (h_min = 0.4 l, gap_max = 0.3 l) are the paper's and stay fractions of l;
the image resolution stays 1 cm (finer loses sparse rails, coarser blurs the 42 cm gap less than
it helps: the noise is handled by ``band``).
"""

from __future__ import annotations

import math

from dock_env.specs import LidarSpec

REFERENCE_STEP = 2.0 * math.pi / 800  # rad, the default lidar's angular step
REFERENCE_VOTES = 10  # Hough votes at REFERENCE_STEP
REFERENCE_LEG_VOTES = 6  # the leg-face pass's Hough votes at REFERENCE_STEP (GRParams.leg_votes)
NOISE_RANGE = 1.5  # m, r_0
BAND_SIGMAS = 4.0


def sensor_params(lidar: LidarSpec) -> dict:
    """The `GRParams` fields derived from ``lidar`` (module docstring): ``votes``, ``leg_votes`` and
    ``band``, and ``lidar`` itself, whose beams the refinement's far-end model follows
    (`localizers.gr.beams`)."""
    if not isinstance(lidar, LidarSpec):
        raise ValueError(f"lidar must be a LidarSpec, got {type(lidar).__name__}")
    ratio = REFERENCE_STEP / lidar.angle_increment
    sigma = lidar.range_sigma + lidar.range_sigma_per_m * NOISE_RANGE
    return {"votes": max(2, math.floor(REFERENCE_VOTES * ratio)),
            "leg_votes": max(2, math.floor(REFERENCE_LEG_VOTES * ratio)),
            "band": round(BAND_SIGMAS * sigma, 4), "lidar": lidar}
