"""The target's true anomaly from time on an elliptic orbit: Kepler's equation solved by
Danby's iteration, with implicit (not unrolled) derivatives. The independent variable of the
Yamanaka-Ankersen motion in :mod:`._ya`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ._cw import MU_EARTH, sincos
from ._jit import jit
from ._timing import _traced

KEPLER_ITERATIONS = 4
"""Danby steps of the Kepler solve (fourth order: from Danby's starter, residuals at
rounding level on every mean anomaly for e up to 0.95 in tests/test_ya.py, and measured to
0.99)."""


@jax.custom_jvp
def eccentric_anomaly(M, e):
    """E with E - e sin E = M (Kepler's equation) [rad], by Danby's quartic iteration from
    Danby's starter E = M + 0.85 e sign(sin M).

    Args:
        M: (...) mean anomaly in (-pi, pi] [rad]. e: (...) eccentricity, 0 <= e < 1.

    Differentiated implicitly: dE/dM = 1 / (1 - e cos E), dE/de = sin E / (1 - e cos E).
    """
    M, e = jnp.broadcast_arrays(jnp.asarray(M, float), jnp.asarray(e, float))
    E = M + 0.85 * e * jnp.sign(M)

    # A loop, not unrolled steps: unrolled, the planner's program took a quarter longer to
    # compile. sincos: polynomial sin and cos, a tenth of XLA's CPU cost; the kernel solves
    # Kepler's equation at every field-of-view sample of every arc.
    def step(_, E):
        s, c = sincos(E)
        f, f1, f2, f3 = E - e * s - M, 1.0 - e * c, e * s, e * c
        d1 = -f / f1
        d2 = -f / (f1 + 0.5 * d1 * f2)
        return E - f / (f1 + 0.5 * d2 * f2 + d2 * d2 * f3 / 6.0)

    E = jax.lax.fori_loop(0, KEPLER_ITERATIONS, step, E)
    return E


@eccentric_anomaly.defjvp
def _eccentric_anomaly_jvp(primals, tangents):
    M, e = primals
    dM, de = tangents
    E = eccentric_anomaly(M, e)
    s, c = sincos(E)
    return E, (dM + s * de) / (1.0 - e * c)


def true_anomaly(t, e, a, theta0, mu=MU_EARTH):
    """True anomaly of the target at time t [rad] (continuous: it keeps counting past 2 pi).

    Args:
        t: (...) time since t = 0 [s]. e: () eccentricity. a: () semi-major axis [m].
        theta0: () true anomaly at t = 0 [rad]. mu: gravitational parameter [m^3/s^2].

    Differentiated in closed form (with rho = 1 + e cos theta, q = 1 - e^2):
    d theta / dt = n rho^2 / q^(3/2), d theta / d theta0 = rho^2 / rho0^2,
    d theta / da = -1.5 n t rho^2 / (a q^(3/2)) and
    d theta / de = [sin theta (2 + e cos theta) - (rho / rho0)^2 sin theta0 (2 + e cos theta0)] / q,
    so second derivatives (the Newton stage's) do not run through the solve's arithmetic.
    On concrete values one compiled program (eagerly, Kepler's loop compiled on each first
    use: 0.8 s, then 80 ms a call); inside a trace inline.
    """
    if _traced(t, e, a, theta0, mu):
        return _true_anomaly(t, e, a, theta0, mu)
    return _true_anomaly_host(t, e, a, theta0, mu)


def _reduced_eccentric_anomaly(t, e, a, theta0, mu):
    # (E in (-pi, pi], the whole revolutions of the mean anomaly and of theta0) at time t.
    n = jnp.sqrt(mu / a**3)
    # theta0's whole revolutions are kept apart (the half-angle formulas below need it in
    # (-pi, pi]); so are those the mean anomaly gains, so that theta is continuous in t.
    base = jnp.round(theta0 / (2 * jnp.pi))
    th0 = theta0 - 2 * jnp.pi * base
    E0 = 2.0 * jnp.arctan2(jnp.sqrt(1.0 - e) * jnp.sin(0.5 * th0), jnp.sqrt(1.0 + e) * jnp.cos(0.5 * th0))
    M = E0 - e * jnp.sin(E0) + n * t
    turns = jnp.floor((M + jnp.pi) / (2 * jnp.pi))
    return eccentric_anomaly(M - 2 * jnp.pi * turns, e), turns, base


def _anomaly_tangent(trig, primals, tangents, mu):
    # d theta from the closed forms of true_anomaly's docstring; trig = (sin, cos) of theta.
    t, e, a, theta0 = primals
    dt, de, da, dth0 = tangents
    sn, cs = trig
    n = jnp.sqrt(mu / a**3)
    q = 1.0 - e * e
    sn0, cs0 = jnp.sin(theta0), jnp.cos(theta0)
    rho, rho0 = 1.0 + e * cs, 1.0 + e * cs0
    ratio = (rho / rho0) ** 2
    rate = n * rho**2 / (q * jnp.sqrt(q))
    d = rate * (dt - 1.5 * t * da / a) + ratio * dth0
    d = d + (sn * (2.0 + e * cs) - ratio * sn0 * (2.0 + e * cs0)) / q * de
    return jnp.broadcast_to(d, sn.shape)


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _true_anomaly(t, e, a, theta0, mu):
    E, turns, base = _reduced_eccentric_anomaly(t, e, a, theta0, mu)
    sh, ch = sincos(0.5 * E)
    theta = 2.0 * jnp.arctan2(jnp.sqrt(1.0 + e) * sh, jnp.sqrt(1.0 - e) * ch)
    return theta + 2 * jnp.pi * (turns + base)


@_true_anomaly.defjvp
def _true_anomaly_jvp(mu, primals, tangents):
    theta = _true_anomaly(*primals, mu)
    return theta, _anomaly_tangent(sincos(theta), primals, tangents, mu)


_true_anomaly_host = jit(_true_anomaly, fast_compile=True)


def true_anomaly_trig(t, e, a, theta0, mu=MU_EARTH):
    """(sin theta, cos theta) of the target's true anomaly at time t, each (...) [-]: what the
    Yamanaka-Ankersen motion reads of it (:mod:`._ya`), from the eccentric anomaly E of the
    Kepler solve, cos theta = (cos E - e) / (1 - e cos E) and
    sin theta = sqrt(1 - e^2) sin E / (1 - e cos E): one sincos a time, where theta by its
    half-angle formula and then its sine and cosine took two and an arctangent. Arguments as
    :func:`true_anomaly`; differentiated in closed form as it is, d sin theta = cos theta
    d theta."""
    if _traced(t, e, a, theta0, mu):
        return _true_anomaly_trig(t, e, a, theta0, mu)
    return _true_anomaly_trig_host(t, e, a, theta0, mu)


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _true_anomaly_trig(t, e, a, theta0, mu):
    E = _reduced_eccentric_anomaly(t, e, a, theta0, mu)[0]
    sE, cE = sincos(E)
    w = 1.0 / (1.0 - e * cE)
    return jnp.sqrt(1.0 - e * e) * sE * w, (cE - e) * w


@_true_anomaly_trig.defjvp
def _true_anomaly_trig_jvp(mu, primals, tangents):
    sn, cs = _true_anomaly_trig(*primals, mu)
    d = _anomaly_tangent((sn, cs), primals, tangents, mu)
    return (sn, cs), (cs * d, -sn * d)


_true_anomaly_trig_host = jit(_true_anomaly_trig, fast_compile=True)
