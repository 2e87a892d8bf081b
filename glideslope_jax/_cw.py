"""Clohessy-Wiltshire dynamics in Hablani's LVLH frame (MODEL.md section 1).

x along-track (V-bar), y = z cross x (H-bar, minus orbit normal), z radial toward the Earth
(R-bar). Everything here is closed form: the state transition matrix, its blocks, propagation
and the per-arc targeting of MODEL.md section 5, with the 3x3 targeting solve done by hand
because the in-plane block is 2x2 and the out-of-plane one is scalar.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

MU_EARTH = 3.986004418e14
"""Earth's gravitational parameter [m^3/s^2]."""
R_EARTH = 6378137.0
"""Earth's equatorial radius [m]."""


def mean_motion(altitude=400e3):
    """Mean motion of a circular orbit, n = sqrt(mu / (Re + h)^3) [rad/s].

    Args:
        altitude: () or (...) orbit altitude above the equatorial radius [m].

    >>> round(float(mean_motion(400e3)), 10)
    0.0011313667
    """
    return jnp.sqrt(MU_EARTH / (R_EARTH + jnp.asarray(altitude)) ** 3)


def cw_stm(n, t):
    """CW state transition matrix Phi(t) for the state [x y z vx vy vz].

    Args:
        n: () mean motion [rad/s] (broadcasts against t).
        t: () or (...) elapsed time [s].

    Returns:
        (..., 6, 6) matrix with state(t) = Phi(t) state(0).

    >>> import jax.numpy as jnp
    >>> cw_stm(0.001, jnp.array([0.0, 10.0])).shape
    (2, 6, 6)
    """
    n, t = jnp.broadcast_arrays(jnp.asarray(n, dtype=jnp.result_type(float)), jnp.asarray(t))
    x = n * t
    s, c = jnp.sin(x), jnp.cos(x)
    z, o = jnp.zeros_like(x), jnp.ones_like(x)
    rows = [
        [o, z, 6 * (x - s), (4 * s - 3 * x) / n, z, 2 * (1 - c) / n],
        [z, c, z, z, s / n, z],
        [z, z, 4 - 3 * c, 2 * (c - 1) / n, z, s / n],
        [z, z, 6 * n * (1 - c), 4 * c - 3, z, 2 * s],
        [z, -n * s, z, z, c, z],
        [z, z, 3 * n * s, -2 * s, z, c],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def cw_blocks(n, t):
    """The four 3x3 blocks (Prr, Prv, Pvr, Pvv) of :func:`cw_stm`, each (..., 3, 3)."""
    phi = cw_stm(n, t)
    return phi[..., :3, :3], phi[..., :3, 3:], phi[..., 3:, :3], phi[..., 3:, 3:]


def cw_position(n, t, r0, v0):
    """Position after time t from (r0, v0), closed form (the first three rows of Phi).

    Args:
        n: () mean motion [rad/s].
        t: (...) elapsed time [s].
        r0: (..., 3) position [m]; v0: (..., 3) velocity [m/s], broadcast against t.

    Returns:
        (..., 3) position [m].
    """
    # The velocity half of cw_state is dead code here and XLA drops it.
    return cw_state(n, t, r0, v0)[0]


def cw_state(n, t, r0, v0):
    """Position and velocity after time t from (r0, v0), closed form and elementwise.

    The same numbers as :func:`cw_propagate` without forming Phi, for many sample times.

    Args:
        n: () mean motion [rad/s]. t: (...) elapsed time [s].
        r0: (..., 3) position [m]; v0: (..., 3) velocity [m/s], broadcast against t.

    Returns:
        r (..., 3) [m], v (..., 3) [m/s].
    """
    x = n * t
    s, c = jnp.sin(x), jnp.cos(x)
    # 1 - cos without cancellation for short arcs, and without a third transcendental call:
    # s^2 / (1 + c) equals 1 - c and is accurate wherever c > 0.
    omc = jnp.where(c > 0, s * s / (1 + jnp.abs(c)), 1 - c)
    x0, y0, z0 = r0[..., 0], r0[..., 1], r0[..., 2]
    u0, w0, q0 = v0[..., 0], v0[..., 1], v0[..., 2]
    px = x0 + 6 * (x - s) * z0 + (4 * s - 3 * x) / n * u0 + 2 * omc / n * q0
    py = c * y0 + s / n * w0
    pz = (4 - 3 * c) * z0 - 2 * omc / n * u0 + s / n * q0
    vx = 6 * n * omc * z0 + (4 * c - 3) * u0 + 2 * s * q0
    vy = -n * s * y0 + c * w0
    vz = 3 * n * s * z0 - 2 * s * u0 + c * q0
    return jnp.stack([px, py, pz], axis=-1), jnp.stack([vx, vy, vz], axis=-1)


def cw_acceleration(n, r, v):
    """Acceleration of the CW equations at state (r, v) [m/s^2] (MODEL.md section 1)."""
    return jnp.stack([2 * n * v[..., 2], -n * n * r[..., 1], -2 * n * v[..., 0] + 3 * n * n * r[..., 2]], axis=-1)


def cw_propagate(n, t, r0, v0):
    """Propagate a CW state: returns (r(t), v(t)), each (..., 3) [m], [m/s]."""
    phi = cw_stm(n, t)
    state = jnp.concatenate(jnp.broadcast_arrays(r0, v0), axis=-1)
    out = jnp.einsum("...ij,...j->...i", phi, state)
    return out[..., :3], out[..., 3:]


def _singular_threshold(dtype):
    # Targeting loses about all digits once cond(Prv) ~ 1/eps; eps^(-2/3) leaves a margin of
    # several digits: 3e10 in float64, 4e4 in float32.
    return float(np.finfo(dtype).eps) ** (-2.0 / 3.0)


def cw_target(n, dt, r_start, r_end):
    """CW targeting of one arc (MODEL.md section 5), closed form.

    Solves r_end = Prr(dt) r_start + Prv(dt) v_plus for the departure velocity and returns the
    arrival velocity v_minus = Pvr r_start + Pvv v_plus.

    Args:
        n: () mean motion [rad/s].
        dt: (...) arc duration [s], > 0.
        r_start, r_end: (..., 3) positions at the arc's ends [m].

    Returns:
        v_plus (..., 3) [m/s], v_minus (..., 3) [m/s], singular (...) bool: the arc's targeting
        matrix is singular to working precision (in-plane near n dt = 2 pi k or 8.8387, or
        out-of-plane near n dt = pi k when the arc has out-of-plane motion).
    """
    x = n * dt
    s, c = jnp.sin(x), jnp.cos(x)
    omc = 2 * jnp.sin(0.5 * x) ** 2
    # d = r_end - Prr r_start
    dx = r_end[..., 0] - (r_start[..., 0] + 6 * (x - s) * r_start[..., 2])
    dy = r_end[..., 1] - c * r_start[..., 1]
    dz = r_end[..., 2] - (4 - 3 * c) * r_start[..., 2]
    # In-plane block of Prv times n: [[p, q], [-q, r]]; its determinant is 8(1 - c) - 3 x s.
    p, q, r = 4 * s - 3 * x, 2 * omc, s
    det = 8 * omc - 3 * x * s
    thresh = _singular_threshold(det.dtype)
    singular_in = (p * p + 2 * q * q + r * r) > thresh * jnp.abs(det)
    safe_det = jnp.where(singular_in, 1.0, det)
    vx = n * (r * dx - q * dz) / safe_det
    vz = n * (q * dx + p * dz) / safe_det
    # Out-of-plane: vy = n dy / s. A planar arc has dy = 0 exactly and needs no vy even at
    # n dt = pi k, so only an arc with out-of-plane motion is singular there.
    singular_out = (jnp.abs(x) > thresh * jnp.abs(s)) & (dy != 0)
    safe_s = jnp.where(jnp.abs(s) > 0, s, 1.0)
    vy = n * dy / safe_s
    v_plus = jnp.stack([vx, vy, vz], axis=-1)
    # Arrival velocity: rows 4-6 of Phi.
    ax = 6 * n * omc * r_start[..., 2] + (4 * c - 3) * vx + 2 * s * vz
    ay = -n * s * r_start[..., 1] + c * vy
    az = 3 * n * s * r_start[..., 2] - 2 * s * vx + c * vz
    v_minus = jnp.stack([ax, ay, az], axis=-1)
    return v_plus, v_minus, singular_in | singular_out
