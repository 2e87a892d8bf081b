"""Yamanaka-Ankersen (2002) relative motion about an eccentric target orbit.

The state is MODEL.md's LVLH one, [x y z vx vy vz]: x along-track (V-bar), y opposite the
orbit normal (H-bar), z toward the Earth (R-bar), velocities relative to the rotating frame.
With the target's true anomaly theta as the independent variable and the transformed
coordinates x~ = rho x (rho = 1 + e cos theta; ' = d/d theta), the linearised motion obeys
the Tschauner-Hempel equations

    x~'' = 2 z~',    y~'' = -y~,    z~'' = 3 z~ / rho - 2 x~',

whose fundamental matrix Yamanaka & Ankersen give in closed form (their eqs. 82-84, with the
integral J = k^2 (t - t0), k^2 = sqrt(mu / p^3)). Here: the true anomaly from time (a jitted
Kepler solve with an implicit derivative), the in-plane fundamental matrix and its inverse,
the transformation to and from physical coordinates, and the 6x6 state transition matrix.
For e = 0 it is the CW matrix of :func:`glideslope_jax.cw_stm` (tests/test_ya.py). Not yet
wired into planning (issue: eccentric target orbits).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._cw import MU_EARTH

KEPLER_ITERATIONS = 20
"""Newton steps of the Kepler solve (tests/test_ya.py: rounding level for e up to 0.95 on
every mean anomaly)."""


@jax.custom_jvp
def eccentric_anomaly(M, e):
    """E with E - e sin E = M (Kepler's equation) [rad], by Newton (from M + e sin M, or from
    +-pi for e >= 0.8).

    Args:
        M: (...) mean anomaly in (-pi, pi] [rad]. e: (...) eccentricity, 0 <= e < 1.

    Differentiated implicitly: dE/dM = 1 / (1 - e cos E), dE/de = sin E / (1 - e cos E).
    """
    M, e = jnp.broadcast_arrays(jnp.asarray(M, float), jnp.asarray(e, float))
    # For M in (-pi, pi]: from M + e sin M Newton converges fast for moderate e; for e near 1
    # and small M it can overshoot, while from +-pi f(E) = E - e sin E - M is convex and
    # increasing on the way to the root, so Newton descends to it monotonically.
    E = jnp.where(e < 0.8, M + e * jnp.sin(M), jnp.pi * jnp.sign(M))

    def step(_, E):
        return E - (E - e * jnp.sin(E) - M) / (1.0 - e * jnp.cos(E))

    return jax.lax.fori_loop(0, KEPLER_ITERATIONS, step, E)


@eccentric_anomaly.defjvp
def _eccentric_anomaly_jvp(primals, tangents):
    M, e = primals
    dM, de = tangents
    E = eccentric_anomaly(M, e)
    d = 1.0 - e * jnp.cos(E)
    return E, (dM + jnp.sin(E) * de) / d


def true_anomaly(t, e, a, theta0, mu=MU_EARTH):
    """True anomaly of the target at time t [rad] (continuous: it keeps counting past 2 pi).

    Args:
        t: (...) time since t = 0 [s]. e: () eccentricity. a: () semi-major axis [m].
        theta0: () true anomaly at t = 0 [rad]. mu: gravitational parameter [m^3/s^2].
    """
    n = jnp.sqrt(mu / a**3)
    # theta0's whole revolutions are kept apart (the half-angle formulas below need it in
    # (-pi, pi]); so are those the mean anomaly gains, so that theta is continuous in t.
    base = jnp.round(theta0 / (2 * jnp.pi))
    th0 = theta0 - 2 * jnp.pi * base
    E0 = 2.0 * jnp.arctan2(jnp.sqrt(1.0 - e) * jnp.sin(0.5 * th0), jnp.sqrt(1.0 + e) * jnp.cos(0.5 * th0))
    M = E0 - e * jnp.sin(E0) + n * t
    turns = jnp.floor((M + jnp.pi) / (2 * jnp.pi))
    E = eccentric_anomaly(M - 2 * jnp.pi * turns, e)
    theta = 2.0 * jnp.arctan2(jnp.sqrt(1.0 + e) * jnp.sin(0.5 * E), jnp.sqrt(1.0 - e) * jnp.cos(0.5 * E))
    return theta + 2 * jnp.pi * (turns + base)


def _k2(e, a, mu):
    return jnp.sqrt(mu / (a * (1.0 - e * e)) ** 3)


def ya_fundamental(theta, J, e):
    """In-plane fundamental matrix of the Tschauner-Hempel equations (YA eq. 83).

    Args:
        theta: (...) true anomaly [rad]. J: (...) k^2 (t - t0) [rad]. e: () eccentricity.

    Returns:
        (..., 4, 4) for the transformed state [x~, z~, x~', z~'].
    """
    rho = 1.0 + e * jnp.cos(theta)
    s, c = rho * jnp.sin(theta), rho * jnp.cos(theta)
    sp = jnp.cos(theta) + e * jnp.cos(2 * theta)
    cp = -(jnp.sin(theta) + e * jnp.sin(2 * theta))
    one, zero = jnp.ones_like(rho), jnp.zeros_like(rho)
    rows = [
        [one, -c * (1 + 1 / rho), s * (1 + 1 / rho), 3 * rho**2 * J],
        [zero, s, c, 2 - 3 * e * s * J],
        [zero, 2 * s, 2 * c - e, 3 * (1 - 2 * e * s * J)],
        [zero, sp, cp, -3 * e * (sp * J + s / rho**2)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def ya_fundamental_inverse(theta, e):
    """Inverse of :func:`ya_fundamental` at J = 0, in closed form (YA eq. 84).

    Args:
        theta: (...) true anomaly [rad]. e: () eccentricity.
    """
    rho = 1.0 + e * jnp.cos(theta)
    s, c = rho * jnp.sin(theta), rho * jnp.cos(theta)
    zero = jnp.zeros_like(rho)
    q = 1.0 / (1.0 - e * e)
    rows = [
        [1.0 - e * e + zero, 3 * e * s * (1 / rho + 1 / rho**2), -e * s * (1 + 1 / rho), -e * c + 2],
        [zero, -3 * s * (1 / rho + e * e / rho**2), s * (1 + 1 / rho), c - 2 * e],
        [zero, -3 * (c / rho + e), c * (1 + 1 / rho) + e, -s],
        [zero, 3 * rho + e * e - 1, -(rho**2), e * s],
    ]
    return q * jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _to_tilde(theta, e, k2):
    """(6, 6) T with [x~ z~ x~' z~' y~ y~'] = T [x y z vx vy vz] at true anomaly theta."""
    rho = 1.0 + e * jnp.cos(theta)
    es = -e * jnp.sin(theta)
    w = 1.0 / (k2 * rho)
    z = jnp.zeros_like(rho)
    rows = [
        [rho, z, z, z, z, z],
        [z, z, rho, z, z, z],
        [es, z, z, w, z, z],
        [z, z, es, z, z, w],
        [z, rho, z, z, z, z],
        [z, es, z, z, w, z],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _from_tilde(theta, e, k2):
    """(6, 6) inverse of :func:`_to_tilde`: x = x~ / rho, vx = k^2 (rho x~' + e sin(theta) x~)."""
    rho = 1.0 + e * jnp.cos(theta)
    es = k2 * e * jnp.sin(theta)
    kr = k2 * rho
    z = jnp.zeros_like(rho)
    rows = [
        [1 / rho, z, z, z, z, z],
        [z, z, z, z, 1 / rho, z],
        [z, 1 / rho, z, z, z, z],
        [es, z, kr, z, z, z],
        [z, z, z, z, es, kr],
        [z, es, z, kr, z, z],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def ya_stm(t0, t1, e, a, theta0, mu=MU_EARTH):
    """Yamanaka-Ankersen state transition matrix from t0 to t1 in MODEL.md's LVLH frame.

    Args:
        t0, t1: () times since t = 0 [s]. e: () eccentricity (0 <= e < 1). a: () semi-major
            axis [m]. theta0: () true anomaly of the target at t = 0 [rad].
        mu: gravitational parameter [m^3/s^2].

    Returns:
        (6, 6) Phi with [x y z vx vy vz](t1) = Phi [x y z vx vy vz](t0).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import cw_stm, mean_motion
    >>> from glideslope_jax._cw import R_EARTH
    >>> import numpy as np
    >>> P = ya_stm(0.0, 1000.0, 0.0, R_EARTH + 400e3, 0.3)
    >>> bool(np.allclose(P, cw_stm(mean_motion(400e3), 1000.0), rtol=1e-12, atol=1e-12))
    True
    """
    k2 = _k2(e, a, mu)
    th0 = true_anomaly(t0, e, a, theta0, mu)
    th1 = true_anomaly(t1, e, a, theta0, mu)
    inplane = ya_fundamental(th1, k2 * (t1 - t0), e) @ ya_fundamental_inverse(th0, e)
    d = th1 - th0
    cd, sd = jnp.cos(d), jnp.sin(d)
    out = jnp.array([[cd, sd], [-sd, cd]])
    prop = jnp.zeros((6, 6), inplane.dtype).at[:4, :4].set(inplane).at[4:, 4:].set(out)
    return _from_tilde(th1, e, k2) @ prop @ _to_tilde(th0, e, k2)
