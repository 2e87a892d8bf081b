"""The text report of a Monte Carlo (:class:`glideslope_jax.MonteCarloResult`): what
``glideslope montecarlo`` prints, for scripts and benchmarks too."""

from __future__ import annotations

import math


def nominal_fov_margin(res) -> float:
    """The nominal plan's FOV margin [deg]: the real half-angle less its largest FOV angle
    (inf without a field-of-view constraint)."""
    return res.half_fov_deg - float(res.nominal.max_fov_deg)


def format_summary(res, planning_s=None, total_s=None, fov_margin_planned_deg=0.0) -> str:
    """Human-readable statistics of a MonteCarloResult, with units.

    ``planning_s``, ``total_s``: wall times [s] of the nominal's planning and of everything
    (planning and Monte Carlo) when the caller measured them; ``fov_margin_planned_deg``:
    the margin the nominal was planned with [deg].
    """
    e, cl, ol, p = res.errors, res.closed_loop, res.open_loop, res.nominal
    v3 = lambda a, f: "[" + ", ".join(f.format(x) for x in a) + "]"  # noqa: E731
    if planning_s is None:
        wall = f"{res.wall_time_s:.2f} s wall (with compilation on a first call)"
    else:
        total = planning_s + res.wall_time_s if total_s is None else total_s
        wall = (f"planning {planning_s:.2f} s, Monte Carlo {res.wall_time_s:.2f} s, total {total:.2f} s wall "
                "(with compilation on a first call)")  # fmt: skip
    margin = nominal_fov_margin(res)
    planned = f", planned with a margin of {fov_margin_planned_deg:g} deg" if fov_margin_planned_deg else ""
    lines = [
        f"Monte Carlo: {res.runs} runs, {res.truth} truth, {wall}",
        f"errors (1-sigma): navigation {float(e.nav_pos_sigma):g} m, {float(e.nav_vel_sigma):g} m/s per axis; "
        f"burn scale {100 * float(e.burn_scale_sigma):g} %, pointing {float(e.burn_point_sigma_deg):g} deg",
        *_target_line(res.scenario),
        f"nominal plan: fuel {float(p.total_dv):.4f} m/s, largest FOV angle {float(p.max_fov_deg):.3f} deg "
        f"(limit {res.half_fov_deg:.3f} deg)",
        f"nominal FOV margin [deg]: {margin:.3f} (the limit less the largest FOV angle{planned})",
        f"{'':36s}{'closed loop':>30s}{'open loop':>30s}",
    ]
    rows = [
        ("terminal position error mean [m]", v3(cl.pos_mean, "{:.3g}"), v3(ol.pos_mean, "{:.3g}")),
        ("terminal position 3-sigma x,y,z [m]", v3(cl.pos_3sigma, "{:.3g}"), v3(ol.pos_3sigma, "{:.3g}")),
        ("|position error| 99.73 % [m]", f"{cl.pos_norm_p997:.4g}", f"{ol.pos_norm_p997:.4g}"),
        ("terminal velocity 3-sigma [m/s]", v3(cl.vel_3sigma, "{:.3g}"), v3(ol.vel_3sigma, "{:.3g}")),
        ("|velocity error| 99.73 % [m/s]", f"{cl.vel_norm_p997:.4g}", f"{ol.vel_norm_p997:.4g}"),
        (
            "fuel mean +- std [m/s]",
            f"{cl.fuel_mean:.4f} +- {cl.fuel_std:.4f}",
            f"{ol.fuel_mean:.4f} +- {ol.fuel_std:.4f}",
        ),
        ("fuel over nominal, mean [m/s]", f"{cl.fuel_excess_mean:+.4f}", f"{ol.fuel_excess_mean:+.4f}"),
        ("fuel 99.73 % [m/s]", f"{cl.fuel_p997:.4f}", f"{ol.fuel_p997:.4f}"),
        ("largest FOV angle mean [deg]", f"{cl.max_fov_deg_mean:.3f}", f"{ol.max_fov_deg_mean:.3f}"),
        ("largest FOV angle 99.73 % [deg]", f"{cl.max_fov_deg_p997:.3f}", f"{ol.max_fov_deg_p997:.3f}"),
        (
            "P(leave FOV)",
            f"{cl.p_fov_exit:.4f} +- {cl.p_fov_exit_stderr:.4f}",
            f"{ol.p_fov_exit:.4f} +- {ol.p_fov_exit_stderr:.4f}",
        ),
    ]
    if cl.n_singular:
        rows.append(("runs with a singular re-targeting arc", f"{int(cl.n_singular)}", "-"))
    lines += [f"  {a:34s}{b:>30s}{c:>30s}" for a, b, c in rows]
    return "\n".join(lines)


def _target_line(scn):
    if scn.target is None:
        return []
    e, a, th = (float(x) for x in scn.target)
    return [f"target orbit: eccentric, e = {e:g}, a = {a / 1e3:.6g} km, true anomaly {math.degrees(th):g} deg at t = 0 "
            "(planned and re-targeted on Yamanaka-Ankersen)"]  # fmt: skip
