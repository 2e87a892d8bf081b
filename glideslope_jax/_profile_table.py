"""rho(t) along the ideal line, integrated once per (scenario, beta) (MODEL.md section 3): the
fixed-step RK4 table of sigma = rho / rho_T on a graded time grid, and its cubic Hermite reads
at any firing time, shared by every candidate of a grid or an optimiser run.

The profile itself (paper eq. 5-7) and the beta root are in :mod:`._profile`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._jit import jit
from ._profile import transfer_time
from ._timing import _traced

PROFILE_NODES = 2048
"""RK4 steps (table intervals) of :func:`profile_table`. With the graded grid this holds
sigma(t) to about 1e-11 on profiles from a departure near its time limit to an approach 20x
slower than the linear profile (tests/test_kernel.py checks against DOP853)."""

_GRADE = 0.5
# Share of the grading variable that runs uniformly in time; the rest follows the variation
# of ln rhodot, which packs steps where the profile bends (a short approach's final braking,
# a departure's final burst), where a uniform time grid would need tens of thousands.


class ProfileTable(NamedTuple):
    """sigma(t) = rho(t) / rho_T tabulated once per (scenario, beta) for every candidate.

    Nodes come from fixed-step RK4 on a graded grid; :func:`sigma_at` reads it by cubic
    Hermite interpolation with the ODE's own slopes at the nodes. A pytree: tables stack
    under vmap, and derivatives in beta, T, the rates and rho_T flow through the nodes.

    Attributes:
        t: (K+1,) node times [s], 0 first, T_beta last (T where that is inf). sigma: (K+1,)
            sigma at the nodes, 0 and 1 at the ends.
        sigma_dot: (K+1,) d sigma / dt = rhodot(sigma) / rho_T at the nodes [1/s].
        beta: () profile parameter. rhodot_0, rhodot_T: () boundary range rates [m/s].
        rho_T: () line length [m]. T: () transfer time [s] the table was built for.
        T_beta: () the profile's own transfer time (eq. 7, by quadrature) [s], inf where it
            does not stay positive: T for the beta root (:func:`glideslope_jax.root_converged`).
    """

    t: jnp.ndarray
    sigma: jnp.ndarray
    sigma_dot: jnp.ndarray
    beta: jnp.ndarray
    rhodot_0: jnp.ndarray
    rhodot_T: jnp.ndarray
    rho_T: jnp.ndarray
    T: jnp.ndarray
    T_beta: jnp.ndarray


def _rate_and_bend(sigma, beta, rhodot_0, rhodot_T, rho_T):
    # d sigma/dt and its derivative in sigma (= d ln rhodot / dt), one exponential for both.
    # By 1/rho_T's multiplies, not divides: in the RK4 steps 1/rho_T is computed once, and a
    # step's time is the latency of its chain of operations (a divide is tens of cycles).
    d = rhodot_T - rhodot_0
    e = jnp.exp(beta * (sigma - 1.0))
    inv_rho = 1.0 / rho_T
    return (rhodot_0 + d * sigma * e) * inv_rho, d * e * (1.0 + beta * sigma) * inv_rho


def _log_rate_variation(beta, rhodot_0, rhodot_T):
    """Total variation of ln rhodot along the line, closed form: the profile is monotone
    unless beta < -1, when it has one extremum at sigma = -1/beta."""
    s_ext = jnp.where(beta < -1.0, -1.0 / jnp.minimum(beta, -1.0), 1.0)
    r_ext = rhodot_0 + (rhodot_T - rhodot_0) * s_ext * jnp.exp(beta * (s_ext - 1.0))
    r_ext = jnp.where(r_ext > 0, r_ext, rhodot_0)
    return jnp.abs(jnp.log(r_ext / rhodot_0)) + jnp.abs(jnp.log(rhodot_T / r_ext))


def profile_table(beta, rhodot_0, rhodot_T, rho_T, T, nodes=PROFILE_NODES):
    """Integrate sigma(t) over [0, T] once, by fixed-step RK4 on a graded grid (MODEL.md 3).

    The independent variable is s with ds/dt = g/T + (1 - g) |d ln rhodot/dt| / V (V the
    total variation of ln rhodot, g = 1/2): steps are short in time where the profile bends
    and never longer than 2T/K. RK4 advances (sigma, t) in s with equal steps, from the start
    (0, 0) forward and from the end (1, T(beta)) backward (T(beta) the profile's transfer
    time, eq. 7: T for the beta root), the two halves meeting at the middle node: the same
    solution, its nodes to the same order, and the last node sigma = 1 at T(beta) itself.

    Args:
        beta: () profile parameter. rhodot_0, rhodot_T: () boundary range rates [m/s], > 0.
        rho_T: () line length [m]. T: () transfer time [s]. nodes: static step count K.

    Returns:
        :class:`ProfileTable`.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import linear_transfer_time
    >>> tab = profile_table(0.0, 10.0, 0.1, 9850.0, float(linear_transfer_time(10.0, 0.1, 9850.0)))
    >>> round(float(sigma_at(tab, tab.T)), 9)
    1.0
    """
    if _traced(beta, rhodot_0, rhodot_T, rho_T, T):
        return _profile_table(beta, rhodot_0, rhodot_T, rho_T, T, nodes)
    return _profile_table_host(beta, rhodot_0, rhodot_T, rho_T, T, nodes)


def _profile_table(beta, rhodot_0, rhodot_T, rho_T, T, nodes):
    beta, rhodot_0, rhodot_T, rho_T, T = (
        jnp.asarray(x, jnp.result_type(float)) for x in (beta, rhodot_0, rhodot_T, rho_T, T)
    )
    V = _log_rate_variation(beta, rhodot_0, rhodot_T)
    Vn = V + 1e-3
    g = _GRADE
    # The grading's constants once, as multipliers (see _rate_and_bend).
    bend_w, g_T = (1.0 - g) / Vn, g / T

    def rhs(y):
        # (chains, 2) states (sigma, t) -> their d/ds.
        f, fp = _rate_and_bend(y[:, 0], beta, rhodot_0, rhodot_T, rho_T)
        inv_w = 1.0 / (g_T + jnp.abs(fp) * bend_w)
        return jnp.stack([f * inv_w, inv_w], axis=-1)

    # The profile reaches sigma = 1 at its transfer time T(beta) (eq. 7, by quadrature: T
    # itself for the beta root), where s = g T(beta) / T + (1 - g) V / Vn exactly.
    T_beta = transfer_time(beta, rhodot_0, rhodot_T, rho_T)
    T_end = jnp.where(jnp.isfinite(T_beta), T_beta, T)  # a profile that stops: no end to start from
    h = (g * T_end / T + (1.0 - g) * V / Vn) / nodes
    # Two chains in one loop, both on the solution from (sigma, t) = (0, 0): forward from
    # there, and backward from its end (1, T(beta)), meeting at the middle node. A step is
    # latency-bound, so the second chain's operations fill the first one's stalls: half the
    # loop's trips at about the same time a trip (the table in half the time).
    hs = jnp.stack([h, -h])[:, None]

    def step(y, _):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * hs * k1)
        k3 = rhs(y + 0.5 * hs * k2)
        k4 = rhs(y + hs * k3)
        y = y + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y, y

    zero, one = jnp.zeros((), beta.dtype), jnp.ones((), beta.dtype)
    y0 = jnp.stack([jnp.stack([zero, zero]), jnp.stack([one, T_end])])
    half = (nodes + 1) // 2
    # Not unrolled: with one chain, unroll=8 was no faster and twice the program (0.35
    # against 0.19 s of XLA compile), with the same nodes bit for bit.
    _, ys = lax.scan(step, y0, None, length=half)
    # Nodes 1..half forward, then nodes half+1..K-1 from the backward chain, then its start.
    ys = jnp.concatenate([y0[:1], ys[: min(half, nodes - 1), 0], ys[: nodes - 1 - half, 1][::-1], y0[1:]])
    sig, t = ys[:, 0], ys[:, 1]
    rate, _ = _rate_and_bend(sig, beta, rhodot_0, rhodot_T, rho_T)
    return ProfileTable(t, sig, rate, beta, rhodot_0, rhodot_T, rho_T, T, T_beta)


def _interval(t, q):
    """Index k of the node interval [t_k, t_k+1] holding q (K+1 sorted nodes t; the first or
    last interval for a q outside them, the first for NaN): the last k <= K - 1 with
    t_k <= q, by bisection unrolled.

    Written out rather than ``jnp.searchsorted``, which maps every float key through a
    total-order bit transform at each level and bounds-checks each probe: the same index.
    """
    K = t.shape[-1] - 1
    levels = int(np.ceil(np.log2(K))) if K > 1 else 0
    k = jnp.zeros(jnp.shape(q), jnp.int32)
    # Steps 2^(levels-1), ..., 1 from k = 0 reach every index up to 2^levels - 1 >= K - 1; a
    # probe past the last node reads the last node instead.
    for i in range(levels):
        probe = jnp.minimum(k + 2 ** (levels - 1 - i), K)
        k = jnp.where(t.at[probe].get(mode="promise_in_bounds") <= q, probe, k)
    return jnp.minimum(k, K - 1)


def _hermite(q, t, sig, sd, compact):
    # Cubic Hermite on the node interval holding q (the last interval past either end).
    if compact:
        # The bisection as a loop ("scan": the planner's program a sixth smaller, every read
        # site being a copy), six gathers.
        k = jnp.clip(jnp.searchsorted(t, q, side="right", method="scan") - 1, 0, t.shape[-1] - 2)
        t0, t1, y0, y1, s0, s1 = t[k], t[k + 1], sig[k], sig[k + 1], sd[k], sd[k + 1]
    else:
        # A grid's one read site of thousands of candidates: the bisection unrolled (one
        # fusion instead of a loop of eleven), and an interval's six numbers read as one row
        # of a packed table instead of six gathers (the same interval and values, bit for
        # bit, in less time).
        k = _interval(t, q)
        rows = jnp.stack([t[:-1], t[1:], sig[:-1], sig[1:], sd[:-1], sd[1:]], axis=-1)
        t0, t1, y0, y1, s0, s1 = jnp.moveaxis(rows.at[k].get(mode="promise_in_bounds"), -1, 0)
    H = t1 - t0
    x = (q - t0) / H
    x2 = x * x
    d0, d1 = H * s0, H * s1
    return y0 + x * d0 + x2 * (3.0 * (y1 - y0) - 2.0 * d0 - d1) + x2 * x * (2.0 * (y0 - y1) + d0 + d1)


@functools.partial(jax.custom_jvp, nondiff_argnums=(5,))
def _sigma_interp(q, t, sig, sd, profile, compact):
    # profile: (beta, rhodot_0, rhodot_T, rho_T), for the exact slope of the JVP.
    return _hermite(q, t, sig, sd, compact)


@_sigma_interp.defjvp
def _sigma_interp_jvp(compact, primals, tangents):
    # d sigma / dq is the ODE itself at the interpolated sigma (exact, where the cubic's own
    # slope is only third-order); the table's tangents flow through the interpolation.
    q, t, sig, sd, (beta, rd0, rdT, rho_T) = primals
    dq, dt, dsig, dsd = tangents[:4]
    out, d_table = jax.jvp(lambda a, b, c: _hermite(q, a, b, c, compact), (t, sig, sd), (dt, dsig, dsd))
    rate, _ = _rate_and_bend(out, beta, rd0, rdT, rho_T)
    return out, d_table + rate * dq


def sigma_at(table: ProfileTable, t, *, compact=True):
    """sigma = rho / rho_T at times ``t`` (any shape) [-], from the table.

    d sigma / dt is rhodot(sigma) / rho_T exactly (custom JVP). ``compact`` (static): the
    node search as a loop, a smaller program (the same numbers; False unrolls it, faster
    where one read serves many times).
    """
    t = jnp.asarray(t, table.t.dtype)
    f = functools.partial(_sigma_interp, compact=compact)
    for _ in range(t.ndim):
        f = jax.vmap(f, in_axes=(0,) + (None,) * 4)
    return f(t, table.t, table.sigma, table.sigma_dot, (table.beta, table.rhodot_0, table.rhodot_T, table.rho_T))


def sigma_at_times(table: ProfileTable, times, *, compact=True):
    """sigma at the N firing times (N,), ends pinned: sigma(t_0) = 0 and sigma(t_{N-1}) = 1.

    The root makes the table's end agree with 1 to solver and RK4 precision; pinning puts the
    first and last impulse points exactly on r0 and rT.
    """
    inner = sigma_at(table, times[1:-1], compact=compact)
    return jnp.concatenate([jnp.zeros(1, inner.dtype), inner, jnp.ones(1, inner.dtype)])


def rho_at_times(times, beta, rhodot_0, rhodot_T, rho_T):
    """Distance travelled along the line at each firing time [m].

    Builds the profile table over [0, times[-1]] (:func:`profile_table`) and reads it.

    Args:
        times: (N,) firing times [s], t_0 = 0, increasing. beta: () profile parameter.
        rhodot_0, rhodot_T: () boundary range rates [m/s]. rho_T: () line length [m].

    Returns:
        (N,) rho(t_m) [m], exactly 0 and rho_T at the ends.
    """
    times = jnp.asarray(times, jnp.result_type(float))
    if _traced(times, beta, rhodot_0, rhodot_T, rho_T):
        return _rho_at_times(times, beta, rhodot_0, rhodot_T, rho_T)
    return _rho_at_times_host(times, beta, rhodot_0, rhodot_T, rho_T)


def _rho_at_times(times, beta, rhodot_0, rhodot_T, rho_T):
    table = _profile_table(beta, rhodot_0, rhodot_T, rho_T, times[-1], PROFILE_NODES)
    return sigma_at_times(table, times) * rho_T


# On concrete values (a user's script, a notebook) one program each; run eagerly, the RK4
# loop and the reads compiled operation by operation with XLA's defaults (profile_table's
# first call 4.2 s, rho_at_times' 1.0 s). Inside a trace the functions run inline.
_profile_table_host = jit(_profile_table, fast_compile=True, static_argnums=(5,))
_rho_at_times_host = jit(_rho_at_times, fast_compile=True)
