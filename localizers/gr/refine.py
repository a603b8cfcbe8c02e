"""GR refinement (beyond the paper): least-squares rails, and the legs' front faces for the mouth.

The faithful GR takes every coordinate from Hough endpoints: yaw and lateral position carry the
raster's quantisation, and the along-rail position comes from the rails' far ends, which grazing
rays sample sparsely, occlusion truncates, and a wall just behind the cart prolongs (paper VI-B).
Starting from the faithful pose, this stage works in the rail-centre frame (u along the rails,
v to the left; w = rail_gap, t = leg_length, l = rail_length; side s = +1 left, -1 right):

1. Rail points: |v - s w/2| <= band and u in [-l/2 - mouth_search, 3 l/2] (the faithful far end
   may be short by up to l - h_min), minus the points that have a point between the rails
   (|v| < w/2 - band) within ``band`` of their u: those belong to a structure crossing the
   corridor (a back wall), not to a rail face. A side with fewer than 2 points is left out.
2. Rails: both inner faces share one direction. With each side's points centred on their own
   mean c_k, the pooled scatter S = sum c_k c_k^T has that direction a as its principal
   eigenvector (total least squares for two parallel lines): alpha = atan2(2 S_xy, S_xx - S_yy) / 2.
   Side s has offset o_s = mean(n . q) with n the left normal of a, and the midline is
   v_mid = mean_s(o_s - s w/2), read at u_mid = mean_s(mean u of side s). With t_k = c_k . a and
   r_k = c_k . n, the slope is sum t_k r_k / sum t_k^2 to first order; the lateral noise of a
   point grows with the incidence of its ray (grazing rays far along a rail put little of their
   range noise across it, rays near the mouth put more), so the variances are the
   heteroscedasticity-consistent (HC3) ones, each point's noise read from its own residual:
       var(yaw) = sum t_k^2 r~_k^2 / (sum t_k^2)^2,   var(o_s) = sum_s r~_k^2 / n_s^2,
       var_v = sum_s var(o_s) / n_sides^2,   r~_k = r_k / (1 - h_k),   h_k = 1 / n_s + t_k^2 / sum t^2
   (h_k the point's leverage, capped at 0.9). The error of o_s at its side's centroid does not
   depend on the yaw error delta (sum over a side of t_k is 0), so the midline's error at u is
   e_v + (u - u_mid) delta with e_v and delta independent.
3. Mouth, when the legs are visible: the front faces face the robot and are densely sampled.
   Leg points have s v in [w/2 + band, w/2 + t] and u in [-l/2 - mouth_search,
   l/2 - mouth_search] (clear of a back wall even when the faithful pose is a decimetre long);
   the band kept off w/2 keeps out the rail's inner face, and the search stops at the tips
   (w/2 + t), so that a wall or a cart a hand's width beyond them, which runs along u right
   beside the lidars, densely sampled, is not taken for the densest window.
   A leg point counts only where its rail continues from it. A leg's front face meets its rail
   at the corner (u_m, s w/2): the face's inner end and, behind it, the rail's inner face lie
   within ``band`` of the line v = s w/2, and nothing beside the corridor can hide that line
   from lidars between the rails (a ray from |v| < w/2 to |v| = w/2 stays inside the strip).
   A tote or a foot standing 0.25 m or more beside the axis near the mouth shows faces in the
   leg band too (the one facing the robot, and the one facing the cart once the lidars are
   past it) but has no point on that line, so walking along the line from such a face the
   first point is the true corner, d farther on. So a leg point at u is kept when the first
   line point at u' >= u - mouth_window lies within mouth_window + g of u, g the median of the
   next ``_CORNER_GAPS`` gaps along the line. The rail's first sample behind its corner lies
   uniformly in [0, s) behind it, s the spacing there, and the spacing along a rail seen from
   before its mouth only grows with range (grazing rays), so g >= s; mouth_window holds the
   range noise and what a rotating scan's sweep moves one face against another (0.3 m/s over
   0.1 s: 3 cm), the same tolerance that puts both legs' faces in one window. A face more than
   mouth_window + g before its rail's start is dropped; one nearer moves the mouth by less.
   Neither the face's direction nor its extent across v tells an occluder from a leg: a tote
   turned by 0 deg has a leg's direction, and one 0.25 m from the axis fills the leg band from
   there to the tip as the leg's outer part does. Something standing inside the corridor that
   hides a rail's near end also drops that rail's leg: the mouth then comes from the other leg
   (with k below) or from the far ends (step 4), less precisely but from the cart.
   Both faces lie at the same u, so the mouth is the densest window of width 2 mouth_window
   among the kept points (ties: nearest the robot); each leg with at least ``min_leg_points``
   points in it gives its median u, and u_mouth is the mean over the legs. A sample median of
   n points with scale sigma (1.4826 MAD) has variance (pi / 2) sigma^2 / n (its asymptotic
   efficiency against the mean is 2 / pi), so var = mean_legs((pi / 2) sigma^2 / n) / n_legs,
   each leg's term inflated as below (a leg seen from near its own plane, or half hidden,
   gives 3-10 points).
   The rails are then refitted without the points at the mouth corner (u < u_mouth + band), and
   the mouth is read again in the refitted frame.
4. Far ends, when no leg is visible (the robot is already entering): each rail's points are split
   at gaps wider than ``max_gap`` (the paper's gap_max) and the run with most points is the rail;
   its first and last points are f_s and b_s. Both rails end at the same u = E (the cart is
   rectangular), and no rail is longer than l, so E lies in [B, U] with B = max_s b_s and
   U = min_s f_s + l. Spacing grows fast along a rail under grazing rays (r dtheta / sin g), and
   the last visible point may be set by the incidence cut-off, the range limit or a dropout
   rather than by the end, so the end is not read from the gaps but from the beams that would
   have seen beyond the last points (`localizers.gr.beams`, from the env's `LidarSpec`): for each
   rail s and each unit j, the next beams after b_s meet the rail's fitted line at h_(s,j,1) <
   h_(s,j,2) < ... (the next beam's predicted hit), each returning unless lost with the lidar's
   dropout probability p_i = p(alpha_i) at its incidence. A beam that could not have returned
   (beyond ``max_incidence``, out of range, behind the unit or outside its field of view) and all
   after it are *censored*: they say nothing. If the end were at E, every uncensored beam with
   h_i < E would have hit the rail, and none did, so the likelihood is

       L(E) = prod_(s, j, i: h_(s,j,i) < E) p_(s,j,i)     on [B, U], 0 outside,

   piecewise constant, and with a flat prior the posterior of E is L normalised. On the pieces
   [a_m, a_(m+1)) of weight w_m (a_0 = B, then the sorted h, the last piece ending at U), with
   masses M_m = w_m (a_(m+1) - a_m) and M = sum M_m,

       E_hat = sum M_m (a_m + a_(m+1)) / 2 / M,
       var_u = sum M_m (a_m^2 + a_m a_(m+1) + a_(m+1)^2) / 3 / M - E_hat^2 + sigma_b^2,

   sigma_b the along-rail part of the range noise of the point that sets B (sigma(r, alpha)
   |cos beta|, the largest over the units that see it). Without dropouts this is the middle of
   [B, nearest next hit) with variance width^2 / 12 (the old "last + s/2" with s the median of
   the last gaps is short wherever the spacing grows, since the next gap is the largest).
   A rail whose next beam would have hit short of B (by more than 3 sigma of its last point's
   along-rail noise), while the other rail was seen to B, lost that beam to an occluder or a
   dropout: its beams beyond are then no evidence and it only bounds E from below (the paper's
   primary frame is the farther rail). A censored end -- no uncensored beam beyond B on any
   rail -- leaves E only bounded: the seed's end (u = l/2, clamped into [B, U]) is kept and
   var_u = (U - B)^2 / 12 + (E_seed - (B + U)/2)^2 + sigma_b^2, its mean squared error against
   a uniform E: the censoring widens sigma, it does not move x (``info["far_end_unseen"]``).
   Assumptions: the robot is at rest during a scan, nothing but the rail's end stops the next
   beams (an unmodelled blocker reads as a dropout), and units that did not see b_s are credited
   with the beam after their nearest one (`localizers.gr.beams`), which can only widen the
   interval.

The rail fit's variances and a leg's noise term are read off a few residuals, so they are
multiplied by nu / (nu - 2): an error standardised by an estimated scale is Student-t with nu
degrees of freedom, whose variance that is, and with a few points the estimated scale is often
far too small. nu is n - 1 - n_sides for the rail fit and n - 1 for a leg's n points.

Covariance of the pin (x, y, yaw) in frame R. In rail axes, with independent errors eps of the
along measurement (step 3 or 4, variance var_u), e_v of the midline at u_mid (var_v) and delta of
the yaw (var_yaw, step 2):

* yaw error: delta;
* lateral error: e_v + lambda delta, lambda the pin's distance along the rails from u_mid;
* along error: eps + k delta. The along evidence is read in the fitted frame, where a point at
  lateral v has u' = u + v delta to first order, so a measurement made at lateral v_bar (the mean
  v of the legs or rail ends used) moves by v_bar delta; the pin's own offset y_off beside the
  midline moves it by -y_off delta; k = v_bar - y_off. With both legs (or both ends) seen alike
  v_bar is about 0; with one of them hidden |v_bar| is w/2 or more, and a yaw error of 0.5 deg
  moves the mouth by 2-3 mm, which the along variance must carry.

So, over (along, lateral, yaw),

    Sigma_rail = [[var_u + k^2 vy, k lambda vy, k vy],
                  [k lambda vy, var_v + lambda^2 vy, lambda vy],
                  [k vy, lambda vy, vy]],   vy = var_yaw,

and Sigma_R = Rot(yaw) Sigma_rail Rot(yaw)^T with Rot acting on the position block. Every term
grows when there is less to go on: var_v and var_yaw with fewer rail points (1 / n) and a
shorter visible extent (with a common noise sigma, var_yaw = sigma^2 / sum t_k^2, which is
12 sigma^2 / (n L^2) for n points spread evenly over a length L), var_u with fewer leg points or
sparser rail ends, and k when the evidence is one-sided.

Mixed pixels behind the far ends (the lidar's ``mixed_pixel_probability`` p > 0,
`dock_env.sensor_effects`). A beam that meets a rail at its end, or just misses it and meets a
surface a distance D behind it, can return a point between the two, w D past the end with w
uniform in (0, 1); such points lie on the rail's line, within the band, and prolong the rail
(B above moves out by up to D). When GR sees a structure crossing the corridor behind the cart
(points between the rails, |v| < w/2 - band, beyond the far ends, within ``MIXED_REACH``) D is
the nearest one's distance behind the estimated end, and a far-end estimate's along variance
grows by the second moment of one mixed point's offset, p D^2 / 3 (a wall 0.10 m behind the cart
at p = 0.5: 41 mm). Several rails and units give several chances, whose largest offset sets B,
so the true offset's distribution has more weight near D: the term is the single-chance one,
and the estimate itself is left where B puts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from dock_env.geometry import Pose2D
from dock_env.specs import CartSpec
from localizers.gr.beams import BeamModel
from localizers.gr.mount_covariance import mount_covariance

_MAD_TO_SIGMA = 1.4826
_SIGMA_FLOOR = 1e-4  # m: no evidence is ever taken as exact
_CORNER_GAPS = 4  # gaps along a rail's inner-face line behind a leg face whose median is the spacing there
NEXT_BEAMS = 64  # at most this many beams per unit are followed beyond a rail's last point ...
TAIL = 1e-9  # ... and none once all of them being lost is less likely than this (the end lies before them)
_SIDES = (1, -1)

# Every step is a compiled kernel over the few hundred points near the cart (as numpy calls, their
# overhead cost more than the arithmetic); `refine` only packs the result.
_jit = numba.njit(cache=True, nogil=True)


@dataclass(frozen=True)
class RefineConfig:
    band: float
    mouth_window: float
    mouth_search: float
    min_leg_points: int
    max_gap: float
    beams: BeamModel
    mount_sigma_xy: float = 0.0  # m, the lidar's calibration error (`localizers.gr.mount_covariance`)
    mount_sigma_yaw: float = 0.0  # rad
    mixed_pixel_probability: float = 0.0  # the lidar's (module docstring, "Mixed pixels behind the far ends")


MIXED_REACH = 0.5  # m: a structure this far behind the far ends or nearer can mix with them


# The kernels' results are named tuples, which compiled code builds and reads by field.
class RailFit(NamedTuple):
    """The parallel TLS fit of the rails (step 2) in the frame it was made in."""

    ok: bool  # False with under 3 points over both sides (every other field 0 then)
    alpha: float  # the rails' direction, rad
    v_mid: float  # the midline's lateral offset
    u_mid: float  # where along the rails v_mid is read: the mean of the sides' mean u
    var_v: float  # variance of v_mid
    var_yaw: float  # variance of alpha


class Mouth(NamedTuple):
    """The mouth read off the legs' front faces (step 3)."""

    found: bool  # False when no leg has min_leg_points points in the densest window (every other field 0 or False)
    u: float  # u_mouth, the mean over the legs used of their median u
    var: float  # its variance
    v: float  # the mean v of the legs' points used (v_bar)
    left: bool  # the left leg was used
    right: bool  # the right leg was used


class FarEnd(NamedTuple):
    """The rails' back end E read off their last points and the beams beyond them (step 4)."""

    found: bool  # False when neither side has points (every other field 0 or False)
    u: float  # E_hat, or the seed's end when censored
    var: float  # var_u
    v: float  # the mean v of the rail ends used (v_bar)
    censored: bool  # no uncensored beam beyond B on any rail: E only bounded


class Refined(NamedTuple):
    """Steps 1-4 from the pin pose: the refined pin pose in R, its covariance and what it was read from."""

    ok: bool  # False when the rails have no points (every other field 0 or False)
    x: float
    y: float
    yaw: float
    covariance: np.ndarray  # Sigma_R, 3x3 over (x, y, yaw)
    legs: bool  # the along position came from the legs (step 3), not the far ends (step 4)
    leg_left: bool
    leg_right: bool
    rail_left: bool  # the left rail had points in the final fit
    rail_right: bool
    sigma_along: float  # sqrt(var_u)
    far_end_unseen: bool  # the far end was censored (step 4)


@_jit
def _t_factor(dof):
    """nu / (nu - 2), the variance of a Student-t with nu degrees of freedom (3 below nu = 3)."""
    return dof / (dof - 2.0) if dof >= 3.0 else 3.0


@_jit
def _compose(x, y, yaw, bx, by, byaw):
    """T_A_C = T_A_B T_B_C for poses (x, y, yaw), the yaw wrapped into [-pi, pi) (as `dock_env.geometry`)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * bx - s * by, y + s * bx + c * by, (yaw + byaw + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def _to_frame(points, x, y, yaw):
    """(N, 2) points of frame R in the frame at (x, y, yaw): u = c dx + s dy, v = -s dx + c dy."""
    c, s = math.cos(yaw), math.sin(yaw)
    q = np.empty_like(points)
    for k in range(len(points)):
        dx, dy = points[k, 0] - x, points[k, 1] - y
        q[k, 0] = c * dx + s * dy
        q[k, 1] = -s * dx + c * dy
    return q


@_jit
def _rail_points(q, half, band, u_min, u_max, side):
    """Indices (ascending) of side ``side``'s inner-face points (step 1): |v - side half| <= band, u in
    [u_min, u_max], no interior point (|v| < half - band, same u span) within band of their u; empty
    when fewer than 2."""
    u, v = q[:, 0], q[:, 1]
    span = (u >= u_min) & (u <= u_max)
    interior = np.sort(u[span & (np.abs(v) < half - band)])
    face = np.flatnonzero(span & (np.abs(v - side * half) <= band))
    keep = np.empty(len(face), dtype=np.bool_)
    for k in range(len(face)):
        uf = u[face[k]]
        keep[k] = np.searchsorted(interior, uf + band, side="right") == np.searchsorted(interior, uf - band)
    found = face[keep]
    return found if len(found) >= 2 else found[:0]


@_jit
def _fit(q, left, right, half):
    """The `RailFit` of the two sides' points (step 2; either side may be empty)."""
    sides, signs = (left, right), (1.0, -1.0)
    if len(left) + len(right) < 3:
        return RailFit(False, 0.0, 0.0, 0.0, 0.0, 0.0)
    means = np.zeros((2, 2))
    for k in range(2):
        for i in sides[k]:
            means[k, 0] += q[i, 0]
            means[k, 1] += q[i, 1]
        if len(sides[k]):
            means[k, 0] /= len(sides[k])
            means[k, 1] /= len(sides[k])
    sxx = syy = sxy = 0.0
    for k in range(2):
        for i in sides[k]:
            du, dv = q[i, 0] - means[k, 0], q[i, 1] - means[k, 1]
            sxx += du * du
            syy += dv * dv
            sxy += du * dv
    alpha = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    a0, a1 = math.cos(alpha), math.sin(alpha)
    spread = 0.0
    for k in range(2):
        for i in sides[k]:
            t = (q[i, 0] - means[k, 0]) * a0 + (q[i, 1] - means[k, 1]) * a1
            spread += t * t
    spread = max(spread, _SIGMA_FLOOR**2)
    slope_sum = v_mid = u_mid = var_v = 0.0
    used = 0
    for k in range(2):
        m = len(sides[k])
        if m == 0:
            continue
        used += 1
        offset_sum = 0.0
        for i in sides[k]:
            du, dv = q[i, 0] - means[k, 0], q[i, 1] - means[k, 1]
            r, t = -du * a1 + dv * a0, du * a0 + dv * a1
            leverage = min(1.0 / m + t * t / spread, 0.9)
            r2 = max(r * r, _SIGMA_FLOOR**2) / (1.0 - leverage) ** 2
            slope_sum += t * t * r2
            offset_sum += r2
        var_v += offset_sum / (m * m)
        v_mid += -means[k, 0] * a1 + means[k, 1] * a0 - signs[k] * half
        u_mid += means[k, 0] * a0 + means[k, 1] * a1
    inflate = _t_factor(len(left) + len(right) - 1.0 - used)
    return RailFit(True, alpha, v_mid / used, u_mid / used, inflate * var_v / used**2,
                   inflate * slope_sum / (spread * spread))


@_jit
def _shifted(x, y, yaw, alpha, v_mid, du):
    """The frame (x, y, yaw) turned onto the direction alpha, its origin moved to the midline point
    nearest the old origin (v_mid along the new normal) and then by ``du`` along alpha."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    return _compose(x, y, yaw, -v_mid * sa + du * ca, v_mid * ca + du * sa, alpha)


@_jit
def _densest(ordered, window):
    """The value c of ``ordered`` (sorted) with the most values in [c - window, c + window], the first
    such (the one nearest the robot), by one sweep of the window's two ends."""
    lo = hi = best = 0
    best_count = -1
    for k in range(len(ordered)):
        while ordered[lo] < ordered[k] - window:
            lo += 1
        while hi < len(ordered) and ordered[hi] <= ordered[k] + window:
            hi += 1
        if hi - lo > best_count:
            best, best_count = k, hi - lo
    return ordered[best]


@_jit
def _joined_to_rail(q, u_leg, v_leg, half, band, window):
    """Per leg point, whether its side's rail continues from its u (step 3): along the line
    v = s w/2 (points within ``band`` of it), the first point at u' >= u - window lies within
    window + g of u, g the median of the next ``_CORNER_GAPS`` gaps along the line; False with
    fewer than 2 points on the line from there."""
    joined = np.zeros(len(u_leg), dtype=np.bool_)
    for side in _SIDES:
        line = np.sort(q[np.abs(q[:, 1] - side * half) <= band, 0])
        for k in range(len(u_leg)):
            if v_leg[k] * side <= 0:
                continue
            start = np.searchsorted(line, u_leg[k] - window)
            run = line[start:start + _CORNER_GAPS + 1]
            if len(run) >= 2:
                joined[k] = run[0] - u_leg[k] <= window + np.median(run[1:] - run[:-1])
    return joined


_NO_MOUTH = Mouth(False, 0.0, 0.0, 0.0, False, False)


@_jit
def _mouth(q, half, half_l, leg_length, band, search, window, min_points):
    """The `Mouth` read off the legs' front faces (step 3)."""
    u, v = q[:, 0], q[:, 1]
    outward = np.abs(v)
    leg = ((u >= -half_l - search) & (u <= half_l - search)
           & (outward >= half + band) & (outward <= half + leg_length))
    u_leg, v_leg = u[leg], v[leg]
    joined = _joined_to_rail(q, u_leg, v_leg, half, band, window)
    u_leg, v_leg = u_leg[joined], v_leg[joined]
    if len(u_leg) < min_points:
        return _NO_MOUTH
    in_window = np.abs(u_leg - _densest(np.sort(u_leg), window)) <= window
    total = var = lever = 0.0
    used = 0
    flags = [False, False]
    for k, side in enumerate((1.0, -1.0)):
        on_leg = in_window & (v_leg * side > 0)
        sel = u_leg[on_leg]
        if len(sel) >= min_points:
            median = np.median(sel)
            sigma = max(_MAD_TO_SIGMA * np.median(np.abs(sel - median)), _SIGMA_FLOOR)
            total += median
            var += math.pi / 2 * sigma**2 / len(sel) * _t_factor(len(sel) - 1.0)
            lever += np.mean(v_leg[on_leg])
            used += 1
            flags[k] = True
    if used == 0:
        return _NO_MOUTH
    return Mouth(True, total / used, var / used / used, lever / used, flags[0], flags[1])


@_jit
def _run(u_sorted, max_gap):
    """(first, last) indices into ``u_sorted`` of its run with most points between gaps wider than
    max_gap (step 4)."""
    best_start, best_len, start = 0, 0, 0
    for k in range(1, len(u_sorted) + 1):
        if k == len(u_sorted) or u_sorted[k] - u_sorted[k - 1] > max_gap:
            if k - start > best_len:
                best_start, best_len = start, k - start
            start = k
    return best_start, best_start + best_len - 1


@_jit
def _next_beam_hits(mu, mv, psi, pu, pv, face, side, step, start, sweep, n_beams, full_circle, cos_max, range_min,
                   range_max, dropout, dropout_gain):
    """(u, p) of the next beams of a unit at (mu, mv) facing psi beyond the point (pu, pv) along the
    line v = face of side ``side`` (+1: the corridor is below it, -1: above; `localizers.gr.beams`): u
    the hits, p each beam's loss probability. The arrays stop before the first censored beam
    (empty when the unit is on the face's far side), after NEXT_BEAMS beams, or once the product
    of the p falls below TAIL: with incidence-dependent dropouts a single loss can be likely
    (p ~ 0.2 at 70 deg), so several beams are followed before the end can be taken as seen."""
    hits, losses = np.empty(NEXT_BEAMS), np.empty(NEXT_BEAMS)
    lateral = face - mv
    if lateral * side <= 0.0:
        return hits[:0], losses[:0]
    k0 = int(np.rint(((sweep * (math.atan2(pv - mv, pu - mu) - psi - start)) % (2.0 * math.pi)) / step))
    direction = -int(sweep) if lateral > 0.0 else int(sweep)
    found = 0
    all_lost = 1.0
    for i in range(1, NEXT_BEAMS + 1):
        k = k0 + direction * i
        if full_circle:
            k = k % n_beams
        elif k < 0 or k >= n_beams:
            break
        beta = psi + start + sweep * k * step
        sin_b = math.sin(beta)
        if lateral * sin_b <= 0.0:  # parallel to the line or away from it
            break
        t = lateral / sin_b
        if abs(sin_b) < cos_max or t < range_min or t > range_max:
            break
        hits[found] = mu + t * math.cos(beta)
        losses[found] = dropout + (1.0 - dropout) * (1.0 - math.exp(-dropout_gain * (1.0 / abs(sin_b) - 1.0)))
        all_lost *= losses[found]
        found += 1
        if all_lost < TAIL:
            break
    return hits[:found], losses[:found]


@_jit
def _along_noise(mounts, pu, pv, half, beams):
    """The largest along-rail standard deviation of the range noise of a point (pu, pv) on a face at
    |v| = half, sigma(r, alpha) |cos beta|, over the units that could have measured it: on the
    face's inner side, within ``max_incidence`` and the range limits (step 4)."""
    worst = 0.0
    for j in range(len(mounts)):
        du, dv = pu - mounts[j, 0], pv - mounts[j, 1]
        r = math.hypot(du, dv)
        if r < beams.range_min or r > beams.range_max or (abs(mounts[j, 1]) >= half and mounts[j, 1] * pv > 0.0):
            continue
        cos_alpha = abs(dv) / r
        if cos_alpha < beams.cos_max_incidence:
            continue
        sigma = (beams.range_sigma + beams.range_sigma_per_m * r) * (1.0 + beams.noise_gain * (1.0 / cos_alpha - 1.0))
        worst = max(worst, sigma * abs(du) / r)
    return worst


@_jit
def _far_end(q, left, right, half, length, max_gap, mounts, beams):
    """The `FarEnd` read off the rails' last points and the beams (`BeamModel` ``beams``) that would
    have seen beyond them (step 4; ``mounts`` (J, 3) the units in the rail frame)."""
    sides = (left, right)
    signs = (1.0, -1.0)
    lasts = np.full(2, -1)
    lower, upper = -np.inf, np.inf
    for k in range(2):
        idx = sides[k]
        if len(idx) == 0:
            continue
        order = np.argsort(q[idx, 0])
        first, last = _run(q[idx[order], 0], max_gap)
        lasts[k] = idx[order[last]]
        lower = max(lower, q[lasts[k], 0])
        upper = min(upper, q[idx[order[first]], 0] + length)
    if lower == -np.inf:
        return FarEnd(False, 0.0, 0.0, 0.0, False)
    upper = max(upper, lower + _SIGMA_FLOOR)
    hits = np.empty(2 * len(mounts) * NEXT_BEAMS)
    log_keep = np.empty(len(hits))
    count = 0
    noise = face_sum = used_sum = 0.0
    faces = used = 0
    for k in range(2):
        if lasts[k] < 0:
            continue
        pu, pv = q[lasts[k], 0], q[lasts[k], 1]
        sigma = _along_noise(mounts, pu, pv, half, beams)
        if pu == lower:
            noise = sigma
        rail_hits = np.empty(len(mounts) * NEXT_BEAMS)
        rail_loss = np.empty(len(rail_hits))
        n_rail = 0
        cut = False
        for j in range(len(mounts)):
            h, p = _next_beam_hits(mounts[j, 0], mounts[j, 1], mounts[j, 2], pu, pv, signs[k] * half, signs[k],
                                  beams.step, beams.start, beams.sweep, beams.n_beams, beams.full_circle,
                                  beams.cos_max_incidence, beams.range_min, beams.range_max, beams.dropout,
                                  beams.dropout_gain)
            if len(h) and h[0] < lower - 3.0 * sigma:
                cut = True  # a beam that would have hit short of the other rail's last point is missing
            rail_hits[n_rail:n_rail + len(h)] = h
            rail_loss[n_rail:n_rail + len(h)] = p
            n_rail += len(h)
        face_sum += signs[k] * half
        faces += 1
        if cut:
            continue
        used_sum += signs[k] * half
        used += 1
        for i in range(n_rail):
            if rail_hits[i] > lower:
                hits[count] = min(rail_hits[i], upper)
                log_keep[count] = math.log(max(rail_loss[i], 1e-300))
                count += 1
    if count == 0:  # nothing could have seen past the last points: E is only bounded
        seed = min(max(length / 2, lower), upper)
        middle = (lower + upper) / 2
        var = (upper - lower) ** 2 / 12 + (seed - middle) ** 2 + noise * noise
        return FarEnd(True, seed, max(var, _SIGMA_FLOOR**2), face_sum / faces, True)
    order = np.argsort(hits[:count])
    mass = m1 = m2 = 0.0
    a, log_w = lower, 0.0
    for i in range(count + 1):
        b = hits[order[i]] if i < count else upper
        w = math.exp(log_w) * (b - a)
        mass += w
        m1 += w * (a + b) / 2
        m2 += w * (a * a + a * b + b * b) / 3
        if i < count:
            a, log_w = b, log_w + log_keep[order[i]]
    mean = m1 / mass
    var = m2 / mass - mean * mean + noise * noise
    return FarEnd(True, mean, max(var, _SIGMA_FLOOR**2), used_sum / used, False)


@_jit
def _mounts_in(mounts, x, y, yaw):
    """(J, 3) mounts (x, y, yaw in frame R) in the frame at (x, y, yaw)."""
    out = np.empty_like(mounts)
    out[:, :2] = _to_frame(np.ascontiguousarray(mounts[:, :2]), x, y, yaw)
    out[:, 2] = mounts[:, 2] - yaw
    return out


@_jit
def _covariance(yaw, var_v, var_yaw, var_u, k, lever):
    """Sigma_R = Rot(yaw) Sigma_rail Rot(yaw)^T over (x, y, yaw) (module docstring)."""
    vy = var_yaw
    local = np.array([[var_u + k * k * vy, k * lever * vy, k * vy],
                      [k * lever * vy, var_v + lever * lever * vy, lever * vy],
                      [k * vy, lever * vy, vy]])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot @ local @ rot.T


_FAILED = Refined(False, 0.0, 0.0, 0.0, np.zeros((3, 3)), False, False, False, False, False, 0.0, False)


@_jit
def _refine(points, x, y, yaw, half, half_l, leg_length, half_width, x_off, y_off,
            band, window, search, min_leg_points, max_gap, beams):
    """The `Refined` pin pose: steps 1-4 from the pin pose (x, y, yaw)."""
    u_min, u_max = -half_l - search, 3 * half_l
    fx, fy, fyaw = _compose(x, y, yaw, -x_off, -y_off, 0.0)
    q = _to_frame(points, fx, fy, fyaw)
    near = (q[:, 0] >= u_min) & (q[:, 0] <= u_max) & (np.abs(q[:, 1]) <= half_width + 2 * band)
    points = points[near]  # every later step looks only at the cart's neighbourhood
    q = q[near]
    left = _rail_points(q, half, band, u_min, u_max, 1.0)
    right = _rail_points(q, half, band, u_min, u_max, -1.0)
    fit = _fit(q, left, right, half)
    if not fit.ok:
        return _FAILED
    fx, fy, fyaw = _shifted(fx, fy, fyaw, fit.alpha, fit.v_mid, 0.0)
    q = _to_frame(points, fx, fy, fyaw)
    mouth = _mouth(q, half, half_l, leg_length, band, search, window, min_leg_points)
    unseen = False
    if mouth.found:
        inner_left = _rail_points(q, half, band, mouth.u + band, u_max, 1.0)
        inner_right = _rail_points(q, half, band, mouth.u + band, u_max, -1.0)
        inner = _fit(q, inner_left, inner_right, half)
        if inner.ok:
            # the corner points tilt the first fit (by 1e-2 rad when one rail is mostly hidden), and a
            # leg at v reads u + v delta in a frame turned by delta: read the mouth again
            fit = inner
            left, right = inner_left, inner_right
            fx, fy, fyaw = _shifted(fx, fy, fyaw, fit.alpha, fit.v_mid, 0.0)
            again = _mouth(_to_frame(points, fx, fy, fyaw), half, half_l, leg_length, band, search, window,
                           min_leg_points)
            if again.found:
                mouth = again
        u_along, var_u, v_along = mouth.u, mouth.var, mouth.v
        du = u_along + half_l
    else:
        end = _far_end(
            q, _rail_points(q, half, band, u_min, u_max, 1.0), _rail_points(q, half, band, u_min, u_max, -1.0),
            half, 2 * half_l, max_gap, _mounts_in(beams.mounts, fx, fy, fyaw), beams)
        if not end.found:
            return _FAILED
        u_along, var_u, v_along = end.u, end.var, end.v
        du = u_along - half_l
        unseen = end.censored
    fx, fy, fyaw = _shifted(fx, fy, fyaw, 0.0, 0.0, du)
    lever = x_off - (fit.u_mid - du)
    px, py, pyaw = _compose(fx, fy, fyaw, x_off, y_off, 0.0)
    cov = _covariance(fyaw, fit.var_v, fit.var_yaw, var_u, v_along - y_off, lever)
    return Refined(True, px, py, pyaw, cov, mouth.found, mouth.left, mouth.right, len(left) > 0, len(right) > 0,
                   math.sqrt(var_u), unseen)

def refine(points: np.ndarray, pose: Pose2D, cart: CartSpec, cfg: RefineConfig):
    """(pin pose, covariance, info) refined from the faithful ``pose``, or None if the rails have no points
    (before or after the rail fit turns the frame). The covariance is the fit's (steps 2-4) plus what
    the lidar's mount calibration error adds (`localizers.gr.mount_covariance`; zero without one) and,
    for a far-end estimate, what mixed pixels with a structure behind the cart can add (module docstring)."""
    r = _refine(np.ascontiguousarray(points, dtype=float), pose.x, pose.y, pose.yaw, cart.rail_gap / 2,
                cart.rail_length / 2, cart.leg_length, cart.half_width, *cart.goal_offset, cfg.band,
                cfg.mouth_window, cfg.mouth_search, cfg.min_leg_points, cfg.max_gap, cfg.beams)
    if not r.ok:
        return None
    info = {"evidence": "legs" if r.legs else "far_ends",
            "legs": tuple(s for s, used in zip(_SIDES, (r.leg_left, r.leg_right), strict=True) if used),
            "rail_sides": tuple(s for s, used in zip(_SIDES, (r.rail_left, r.rail_right), strict=True) if used),
            "sigma_along": r.sigma_along, "far_end_unseen": r.far_end_unseen}
    pin = Pose2D(r.x, r.y, r.yaw)
    covariance = r.covariance + mount_covariance(np.array([r.x, r.y]), cfg.beams.mounts, cfg.mount_sigma_xy,
                                                 cfg.mount_sigma_yaw)
    if not r.legs and cfg.mixed_pixel_probability > 0:
        var = cfg.mixed_pixel_probability * _behind_far_ends(points, pin, cart, cfg.band) ** 2 / 3
        axis = np.array([math.cos(r.yaw), math.sin(r.yaw)])
        covariance[:2, :2] += var * np.outer(axis, axis)
    return pin, covariance, info


def _behind_far_ends(points: np.ndarray, pin: Pose2D, cart: CartSpec, band: float) -> float:
    """D: how far behind the far ends of the cart at ``pin`` the nearest point between its rails lies
    (within `MIXED_REACH`; 0 when none does)."""
    centre = _compose(pin.x, pin.y, pin.yaw, -cart.goal_offset[0], -cart.goal_offset[1], 0.0)
    q = _to_frame(np.ascontiguousarray(points, dtype=float), *centre)
    end = cart.rail_length / 2
    behind = (np.abs(q[:, 1]) < cart.rail_gap / 2 - band) & (q[:, 0] > end) & (q[:, 0] <= end + MIXED_REACH)
    return float(q[behind, 0].min() - end) if behind.any() else 0.0
