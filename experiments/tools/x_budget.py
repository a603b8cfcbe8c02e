"""The error budget of x, the position along the rails: where it comes from, per lidar and rail.

Geometry. In the rail-centre frame (u along the rails, mouth at u = -l/2, back end at +l/2; the
inner faces at v = +-w/2), a lidar at p = (p_u, p_v) on the inner side of a face sees the face
point (u, v_f) at range r = |(u - p_u, v_f - p_v)| and grazing angle g = asin(|v_f - p_v| / r)
(the angle between the ray and the face; the incidence angle is 90 deg - g). Consecutive beams,
dtheta apart, land on the face

    s(u) = r dtheta / sin g = r^2 dtheta / |v_f - p_v|          (to first order in dtheta)

apart: the spacing grows with the square of the range, and the far end is where it is largest.
A beam returns only if its incidence is at most ``max_incidence`` (`LidarSpec`), i.e. g >= g_min =
90 deg - max_incidence, which holds while |u - p_u| <= |v_f - p_v| / tan g_min: beyond that the
face is invisible to that lidar, however fine its resolution.

Budget of an estimate that places the cart by the rails' far ends (the paper's GR, whose
Complete Rails keeps the farther end and grows the rails back to l, and CL, which averages the
farthest points): per face, the best lidar's last point lies, on average, half a spacing short of
the farthest visible face point u_vis, so the far end is read short by

    b_face = (l/2 - u_vis) + s(u_vis) / 2          (>= 0; the estimate places the cart nearer)

and, in that reading, the paper's GR errs along the rails by -min over the two faces of b_face,
CL by -mean of b_face over the faces (`far_end_budget`). The refined GR reads the mouth from the
legs' front faces while they are in view and, otherwise, places the far end between the last
point and the next beam's predicted hit (`localizers.gr.refine`, step 4), so only the invisible
part (l/2 - u_vis) is a bias for it (when no beam could see past u_vis, its sigma says so).
Occlusion by the robot's own body and by the other rail is not modelled: the budget is a lower
bound on what a lidar misses.

`spacing_on_face` (closed form) is checked against the simulator's points in a test;
`budget_figure` draws the budget against the approach distance, angular resolution, incidence
cut-off and mounts, with the localizers' measured errors on static scans beside it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

import localizers
from dock_env.geometry import Pose2D, compose, inverse
from dock_env.lidar_presets import mount_preset
from dock_env.specs import CartSpec, LidarSpec, RobotSpec, TaskSpec
from experiments.reporting.figures import PAGE_WIDTH_IN, new_figure, save_figure
from localizers.scans import ScanSimulator

#: Robot-centre distances before the cart mouth drawn in the figure: the paper's start (1.36 m) to its stop.
APPROACH = np.linspace(1.36, 0.10, 22)
FACES = (1.0, -1.0)  # left and right inner faces, v = +-w/2


def spacing(range_m, angular_step, grazing):
    """s = r dtheta / sin g: the distance between neighbouring beams' hits on a flat face."""
    return np.asarray(range_m) * angular_step / np.sin(grazing)


def lidars_in_rail_frame(robot: Pose2D, lidar: LidarSpec, cart: CartSpec) -> np.ndarray:
    """(J, 2) lidar origins in the rail-centre frame, for the robot frame R at ``robot`` in frame C."""
    rail_from_robot = compose(inverse(cart.rail_centre), robot)
    return np.array([[p.x, p.y] for p in (compose(rail_from_robot, m) for m in lidar.mounts)])


def face_geometry(origin, face: float, u, cart: CartSpec):
    """(range, grazing angle) from a lidar at ``origin`` (rail-centre frame) to the ``face`` (+1 left,
    -1 right) inner-face points at ``u``; grazing is NaN where the lidar is on the face's outer side."""
    v_f = face * cart.rail_gap / 2
    dv = v_f - origin[1]
    inner = dv * face > 0
    r = np.hypot(np.asarray(u, dtype=float) - origin[0], dv)
    return r, np.where(inner, np.arcsin(np.abs(dv) / r), np.nan)


def visible_far_end(origin, face: float, cart: CartSpec, max_incidence: float) -> float:
    """u_vis: the farthest point of the face's long section that a lidar at ``origin`` sees within its
    incidence cut-off (NaN if none): |u - p_u| <= |v_f - p_v| / tan(90 deg - max_incidence)."""
    dv = face * cart.rail_gap / 2 - origin[1]
    if dv * face <= 0:
        return math.nan
    reach = abs(dv) * math.tan(max_incidence) if max_incidence < math.pi / 2 else math.inf
    far = min(cart.rail_length / 2, origin[0] + reach)
    return far if far >= max(-cart.rail_length / 2, origin[0] - reach) else math.nan


def face_shortfall(origins: np.ndarray, face: float, lidar: LidarSpec, cart: CartSpec) -> float:
    """b_face (module docstring) of the best lidar: how far short of the back end its last point falls."""
    best = math.inf
    for origin in origins:
        u_vis = visible_far_end(origin, face, cart, lidar.max_incidence)
        if math.isnan(u_vis):
            continue
        r, g = face_geometry(origin, face, u_vis, cart)
        best = min(best, cart.rail_length / 2 - u_vis + float(spacing(r, lidar.angle_increment, g)) / 2)
    return best


def far_end_budget(robot: Pose2D, lidar: LidarSpec, cart: CartSpec) -> dict[str, float]:
    """Per reading of the far ends, the predicted along-rail error (m, negative = the cart read nearer):
    ``faithful`` (the farther face), ``cl`` (the mean over faces), ``left``/``right`` b of each face,
    and ``hidden`` the invisible part of the farther face (the refined GR's bias without legs; l when
    no lidar sees either face)."""
    origins = lidars_in_rail_frame(robot, lidar, cart)
    left, right = (face_shortfall(origins, f, lidar, cart) for f in FACES)
    seen = [[u for o in origins if not math.isnan(u := visible_far_end(o, f, cart, lidar.max_incidence))]
            for f in FACES]
    hidden = min(cart.rail_length / 2 - max(u) if u else cart.rail_length for u in seen)  # a face unseen: all of l
    return {"faithful": -min(left, right), "cl": -(left + right) / 2, "left": left, "right": right,
            "hidden": -float(hidden)}


def robot_before_mouth(distance: float, cart: CartSpec, offset=(0.0, 0.0)) -> Pose2D:
    """Frame R in frame C with the robot's centre ``distance`` before the mouth, offset (y, yaw)."""
    return Pose2D(cart.mouth_x - distance, offset[0], offset[1])


def stop_distance_before_mouth(cart: CartSpec, task: TaskSpec | None = None) -> float:
    """How far the robot's centre is before the mouth at the stop point."""
    return cart.mouth_x + (task or TaskSpec()).stop_distance


def measured_along_errors(names, lidar: LidarSpec, distances, offset=(0.0, 0.0), seeds: int = 3,
                          cart: CartSpec | None = None) -> dict[str, np.ndarray]:
    """Per localizer name, (D,) mean along-rail error (m) of its estimates on ``seeds`` noisy static
    SC scans at each distance before the mouth (NaN where it finds no cart)."""
    cart = cart or CartSpec()
    sim = ScanSimulator("SC", cart=cart, lidar=lidar)
    locs = {n: localizers.make(n, cart=cart) for n in names}
    out = {n: np.full(len(distances), np.nan) for n in names}
    for k, d in enumerate(distances):
        robot = sim.pose_before_mouth(float(d), offset)
        scans = [sim.scan(robot, np.random.default_rng(s)) for s in range(seeds)]
        for n, loc in locs.items():
            errors = [np.linalg.solve(sc.truth.matrix, e.pose.matrix)[0, 2]
                      for sc in scans if (e := loc.estimate(sc.points)) is not None]
            out[n][k] = np.mean(errors) if errors else np.nan
    return out


def simulated_face_spacing(lidar: LidarSpec, robot_in_cart: Pose2D, face: float, unit: int,
                           cart: CartSpec | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(u midpoints, spacings) of consecutive noise-free hits of lidar ``unit`` on one inner face in the
    simulator (SC scene), in the rail-centre frame; the simulator's answer to `spacing`."""
    cart = cart or CartSpec()
    quiet = replace(lidar, range_sigma=0.0, range_sigma_per_m=0.0, dropout=0.0, mounts=(lidar.mounts[unit],))
    sim = ScanSimulator("SC", cart=cart, lidar=quiet)
    scan = sim.scan(robot_in_cart, np.random.default_rng(0))
    rail = compose(inverse(cart.rail_centre), robot_in_cart).transform_points(scan.points[scan.kinds == "rail"])
    on_face = rail[np.isclose(rail[:, 1], face * cart.rail_gap / 2, atol=1e-6)
                   & (np.abs(rail[:, 0]) < cart.rail_length / 2)]
    u = np.sort(on_face[:, 0])
    return (u[1:] + u[:-1]) / 2, np.diff(u)


def budget_figure(cart: CartSpec | None = None, robot: RobotSpec | None = None, seeds: int = 3):
    """Four panels: (a) the budget and the measured errors along the approach with the default lidar;
    (b) the far-end spacing against angular resolution and (c) the visible far end against the
    incidence cut-off, at the start and the stop; (d) the budget along the approach per mount layout."""
    cart, robot = cart or CartSpec(), robot or RobotSpec()
    lidar = LidarSpec()
    stop = stop_distance_before_mouth(cart)
    fig = new_figure(PAGE_WIDTH_IN, 7.2)
    (ax_a, ax_b), (ax_c, ax_d) = fig.subplots(2, 2)
    budget = [far_end_budget(robot_before_mouth(d, cart), lidar, cart) for d in APPROACH]
    measured = measured_along_errors(("gr_faithful", "gr", "cl"), lidar, APPROACH, seeds=seeds, cart=cart)
    ax_a.plot(APPROACH, [1000 * b["faithful"] for b in budget], "k-", label="budget, farther far end (paper's GR)")
    ax_a.plot(APPROACH, [1000 * b["cl"] for b in budget], "k--", label="budget, mean far end (CL)")
    ax_a.plot(APPROACH, [1000 * b["hidden"] for b in budget], "k:", label="unseen part of the rail")
    for name, style in (("gr_faithful", "o"), ("gr", "s"), ("cl", "^")):
        ax_a.plot(APPROACH, 1000 * measured[name], style, ms=4, alpha=0.8, label=f"measured, {name}")
    ax_a.axvline(stop, color="grey", lw=0.8)
    ax_a.set(xlabel="robot centre before the mouth [m] (grey: the stop)", ylabel="along-rail error [mm]",
             title="(a) default lidar, straight approach", ylim=(-130, 25))
    ax_a.invert_xaxis()
    ax_a.legend(fontsize=6.5, loc="lower center", ncols=2)
    steps_deg = np.array([0.1125, 0.225, 0.45, 0.7, 1.0, 1.35])
    for d, label, colour in ((1.36, "start", "tab:blue"), (stop, "stop", "tab:red")):
        pose = robot_before_mouth(d, cart)
        values = [far_end_budget(pose, replace(lidar, n_beams=round(360 / s)), cart)["faithful"] for s in steps_deg]
        ax_b.plot(steps_deg, -1000 * np.array(values), "o-", color=colour, label=f"{label} ({d:.2f} m)")
        cut = np.radians(np.arange(70, 89.5, 1.0))
        hidden = [far_end_budget(pose, replace(lidar, max_incidence=c), cart)["hidden"] for c in cut]
        ax_c.plot(np.degrees(cut), -1000 * np.array(hidden), "o-", ms=3, color=colour, label=f"{label} ({d:.2f} m)")
    ax_b.set(xlabel="angular step [deg]", ylabel="far end read short by [mm]",
             title="(b) resolution (85 deg cut-off)")
    ax_b.axvline(math.degrees(lidar.angle_increment), color="grey", lw=0.8)
    ax_c.set(xlabel="max_incidence [deg]", ylabel="unseen back of the rail [mm]",
             title="(c) incidence cut-off (0.45 deg)")
    ax_c.axvline(math.degrees(lidar.max_incidence), color="grey", lw=0.8)
    for name, colour in (("front_corners", "k"), ("diagonal", "tab:purple")):
        mounted = replace(lidar, mounts=mount_preset(name, robot))
        along = [far_end_budget(robot_before_mouth(d, cart), mounted, cart) for d in APPROACH]
        ax_d.plot(APPROACH, [1000 * b["faithful"] for b in along], "-", color=colour, label=f"{name}, farther far end")
        ax_d.plot(APPROACH, [1000 * b["cl"] for b in along], "--", color=colour, label=f"{name}, mean far end")
    ax_d.axvline(stop, color="grey", lw=0.8)
    ax_d.set(xlabel="robot centre before the mouth [m]", ylabel="along-rail error [mm]", title="(d) mounts")
    ax_d.invert_xaxis()
    for ax in (ax_b, ax_c, ax_d):
        ax.legend(fontsize=7)
    for ax in (ax_a, ax_b, ax_c, ax_d):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def write_budget_figure(out_path, seeds: int = 3):
    """Draw `budget_figure` and save it (PNG) at ``out_path``."""
    return save_figure(budget_figure(seeds=seeds), out_path)


def main(argv=None) -> None:
    """``python -m experiments.tools.x_budget [--out PNG] [--seeds N]``: draw the budget figure."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m experiments.tools.x_budget", description=budget_figure.__doc__)
    parser.add_argument("--out", default="docs/figures/x_budget.png", help="PNG to write (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=3, help="noisy scans per distance (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    print(write_budget_figure(args.out, seeds=args.seeds))


if __name__ == "__main__":
    main()
