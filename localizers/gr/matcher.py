"""GR step 3, the Geometric Matcher (paper IV-C-2, Fig. 6c).

``cdist`` builds D[a, r] = || des_act[a] - des_ref[r] ||_2 between every actual and every
reference descriptor (d_start, d_end, theta_diff), in the descriptors' own units (pixels and
radians, as the paper feeds them to cdist: the angle adds little, the geometric filter has
already bounded it). "Min Distance" picks, for each reference pair r, the actual pair
a*(r) = argmin_a D[a, r]; "Matched Points" returns the key points of those pairs, row by row.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def match_descriptors(des_act: np.ndarray, des_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each reference descriptor, the index of its nearest actual descriptor and the distance."""
    if len(des_act) == 0 or len(des_ref) == 0:
        return np.zeros(0, dtype=int), np.zeros(0)
    d = cdist(des_act, des_ref)
    best = np.argmin(d, axis=0)
    return best, d[best, np.arange(len(des_ref))]


def matched_keypoints(keys_act: np.ndarray, keys_ref: np.ndarray, best: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding (M, 2) actual and reference key points: reference pair r with actual pair best[r]."""
    return keys_act[best].reshape(-1, 2), keys_ref.reshape(-1, 2)
