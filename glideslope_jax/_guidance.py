"""The glideslope guidance law as flown, one burn at a time: the navigation measurement, the
closed-loop re-targeting impulse (CW targeting from the measured state, MODEL.md section 5)
and the executed impulse with its scale and pointing errors."""

from __future__ import annotations

import jax.numpy as jnp

from ._cw import cw_target
from ._fov import safe_norm
from ._guidance_errors import GuidanceErrors


def measure(r, v, errors: GuidanceErrors, nav_pos, nav_vel):
    """Navigation measurement: true state plus Gaussian error, r + sigma_r xi, v + sigma_v eta.

    Args:
        r, v: (3,) true position [m] and velocity [m/s]. nav_pos, nav_vel: (3,) standard
        normal draws.

    Returns:
        (r_measured, v_measured), each (3,).
    """
    return r + errors.nav_pos_sigma * nav_pos, v + errors.nav_vel_sigma * nav_vel


def retarget_impulse(n, dt, r_meas, v_meas, r_next, *, dynamics=None, t0=0.0):
    """Closed-loop glideslope burn: CW targeting from the measured position (MODEL.md section 5).

    v+ = Prv(dt)^-1 (r_next - Prr(dt) r_meas), dv = v+ - v_meas.

    Args:
        n: () mean motion [rad/s]. dt: () time to the next planned burn [s].
        r_meas, v_meas: (3,) measured state [m, m/s]. r_next: (3,) next waypoint [m].
        dynamics: the planner's dynamics (:class:`glideslope_jax.CW` or
            :class:`glideslope_jax.YA`, whose targeting then replaces CW's; n unused).
        t0: () the burn's time [s] (a time-varying model needs it).

    Returns:
        dv (3,) [m/s] and singular () bool.
    """
    if dynamics is None:
        v_plus, _, singular = cw_target(n, dt, r_meas, r_next)
        return v_plus - v_meas, singular
    comp = lambda a: (a[0], a[1], a[2])  # noqa: E731
    v_plus, _, singular = dynamics.target(t0, dt, comp(r_meas), comp(r_next))
    return jnp.stack(v_plus) - v_meas, singular


def execute_burn(dv_cmd, scale_error, point_angle, point_dir):
    """Executed impulse: dv = (1 + s) [cos(a) dv_cmd + sin(a) |dv_cmd| p].

    This is the commanded impulse scaled by 1 + s and rotated by the angle a about the axis
    dv_cmd x p, where p is the unit part of ``point_dir`` perpendicular to dv_cmd; with
    ``point_dir`` isotropic the rotation axis is uniform over the directions perpendicular
    to the burn. The executed size is exactly (1 + s) |dv_cmd|.

    Args:
        dv_cmd: (3,) commanded impulse [m/s]. scale_error: () s [fraction].
        point_angle: () a [rad]. point_dir: (3,) any vector (an isotropic draw).

    Returns:
        (3,) executed impulse [m/s].
    """
    size = safe_norm(dv_cmd)
    d_hat = dv_cmd / jnp.where(size > 0, size, 1.0)
    w = point_dir - jnp.dot(point_dir, d_hat) * d_hat
    wn = safe_norm(w)
    p = w / jnp.where(wn > 0, wn, 1.0)
    return (1.0 + scale_error) * (jnp.cos(point_angle) * dv_cmd + jnp.sin(point_angle) * size * p)
