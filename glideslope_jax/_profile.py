"""The exponential range-rate profile (paper eq. 5-7), its transfer time, the beta root and
the RK4 integration of rho(t) (MODEL.md section 3).

The profile is written in the dimensionless beta = rho_T ln b and sigma = rho / rho_T, because
b itself is within 1e-3 of 1 for kilometre ranges and b^rho_T is what matters.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

# Composite Gauss-Legendre on [0, 1]. The integrand 1/rhodot is smooth but, for a long
# approach, peaks sharply where rhodot nearly touches zero; many short panels of a moderate
# order resolve that peak without adaptivity, which would not vmap.
_PANELS = 128
_ORDER = 12


def _quadrature_nodes():
    x, w = np.polynomial.legendre.leggauss(_ORDER)
    edges = np.linspace(0.0, 1.0, _PANELS + 1)
    half = 0.5 * np.diff(edges)[:, None]
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    return (mid + half * x[None, :]).ravel(), (half * w[None, :]).ravel()


_SIGMA_NODES, _SIGMA_WEIGHTS = _quadrature_nodes()


def _fixed_order_sum(x):
    """Sum over the quadrature nodes (last axis) in one fixed order, by elementwise adds.

    A reduce's summation order may change with the batch shape XLA vectorises it under, and
    the last bit of beta then differs between a scenario planned alone and in a batch; the
    optimisers downstream amplify that bit. Elementwise adds in a fixed tree do not change.
    """
    x = x.reshape(x.shape[:-1] + (_PANELS, _ORDER))
    acc = x[..., 0]
    for k in range(1, _ORDER):
        acc = acc + x[..., k]
    while acc.shape[-1] > 1:
        half = acc.shape[-1] // 2
        acc = acc[..., :half] + acc[..., half:]
    return acc[..., 0]


def rhodot(sigma, beta, rhodot_0, rhodot_T):
    """Range rate on the ideal line, paper eq. 6 in dimensionless form [m/s].

    rhodot(sigma) = rhodot_0 + (rhodot_T - rhodot_0) sigma exp(beta (sigma - 1)),
    with sigma = rho / rho_T in [0, 1] and beta = rho_T ln b (b = 1 is beta = 0, the linear
    profile of Hablani et al. and Pearson).
    """
    return rhodot_0 + (rhodot_T - rhodot_0) * sigma * jnp.exp(beta * (sigma - 1.0))


def min_rhodot(beta, rhodot_0, rhodot_T):
    """Smallest range rate on the whole line, closed form [m/s].

    sigma exp(beta (sigma - 1)) rises on [0, 1] unless beta < -1, when it peaks at
    sigma = -1/beta. Only an approach (rhodot_T < rhodot_0) can then dip toward zero.
    """
    peak = jnp.where(beta < -1.0, jnp.exp(-1.0 - beta) / jnp.maximum(-beta, 1.0), 1.0)
    f_max = jnp.maximum(peak, 1.0)
    return jnp.where(rhodot_T < rhodot_0, rhodot_0 - (rhodot_0 - rhodot_T) * f_max, jnp.minimum(rhodot_0, rhodot_T))


def transfer_time(beta, rhodot_0, rhodot_T, rho_T):
    """Transfer time T = integral of d rho / rhodot over the line, paper eq. 7 [s].

    Fixed composite Gauss-Legendre quadrature, so it is differentiable in every argument and
    vmaps. Returns +inf where the profile is not positive on the whole line.
    """
    vals = rhodot(_SIGMA_NODES, beta[..., None], rhodot_0[..., None], rhodot_T[..., None])
    t = rho_T * _fixed_order_sum(_SIGMA_WEIGHTS / vals)
    return jnp.where(min_rhodot(beta, rhodot_0, rhodot_T) > 0, t, jnp.inf)


def linear_transfer_time(rhodot_0, rhodot_T, rho_T):
    """Transfer time of the b = 1 (linear) profile: rho_T ln(rhodot_T/rhodot_0)/(rhodot_T - rhodot_0) [s]."""
    d = rhodot_T - rhodot_0
    ratio = d / rhodot_0
    # log1p(x)/x -> 1 as the two rates meet (constant speed).
    safe = jnp.where(jnp.abs(ratio) > 1e-8, ratio, 1.0)
    g = jnp.where(jnp.abs(ratio) > 1e-8, jnp.log1p(safe) / safe, 1.0 - 0.5 * ratio)
    return rho_T / rhodot_0 * g


def reachable(T, rhodot_0, rhodot_T, rho_T):
    """Whether some beta gives transfer time T (MODEL.md section 3).

    Approach (rhodot_T < rhodot_0): T > rho_T / rhodot_0. Departure: 0 < T < rho_T / rhodot_0.
    Equal rates: only T = rho_T / rhodot_0 (to 1e-9 relative), with beta = 0.
    """
    t_lim = rho_T / rhodot_0
    equal = jnp.abs(rhodot_T - rhodot_0) <= 1e-12 * rhodot_0
    return jnp.where(
        equal,
        jnp.abs(T - t_lim) <= 1e-9 * t_lim,
        jnp.where(rhodot_T < rhodot_0, T > t_lim, (T > 0) & (T < t_lim)),
    )


def _log_time_and_slope(beta, rhodot_0, rhodot_T, rho_T):
    # log T(beta) and d log T / d beta in one pass over the nodes.
    e = jnp.exp(beta * (_SIGMA_NODES - 1.0))
    vals = rhodot_0 + (rhodot_T - rhodot_0) * _SIGMA_NODES * e
    t = _fixed_order_sum(_SIGMA_WEIGHTS / vals)
    dvals = (rhodot_T - rhodot_0) * _SIGMA_NODES * (_SIGMA_NODES - 1.0) * e
    dt = -_fixed_order_sum(_SIGMA_WEIGHTS * dvals / vals**2)
    return jnp.log(rho_T * t), dt / t


def _newton(T, rhodot_0, rhodot_T, rho_T, max_iter):
    """Damped Newton ("Newton downhill") on log T(beta) = log T, from beta = 0.

    A full step is halved until it keeps the profile positive and lowers |residual|; log T is
    used because T(beta) is monotone but spans decades, growing without bound as an approach's
    profile nears zero.
    """
    log_target = jnp.log(T)
    dtype = jnp.result_type(T)
    tol = 8 * jnp.finfo(dtype).eps
    beta0 = jnp.zeros((), dtype)
    g0, d0 = _log_time_and_slope(beta0, rhodot_0, rhodot_T, rho_T)

    def residual(beta):
        g, d = _log_time_and_slope(beta, rhodot_0, rhodot_T, rho_T)
        ok = min_rhodot(beta, rhodot_0, rhodot_T) > 0
        return jnp.where(ok, g - log_target, jnp.inf), d

    def cond(state):
        it, _, r, _, done = state
        return (it < max_iter) & ~done

    def body(state):
        it, beta, r, d, _ = state
        step = -r / d

        def halve_cond(hs):
            lam, r_new, _, k = hs
            return (~(jnp.abs(r_new) < jnp.abs(r))) & (k < 60)

        def halve_body(hs):
            lam, _, _, k = hs
            lam = 0.5 * lam
            r_new, d_new = residual(beta + lam * step)
            return lam, r_new, d_new, k + 1

        r1, d1 = residual(beta + step)
        lam, r_new, d_new, k = lax.while_loop(halve_cond, halve_body, (jnp.ones((), dtype), r1, d1, 0))
        moved = jnp.abs(r_new) < jnp.abs(r)
        beta_new = jnp.where(moved, beta + lam * step, beta)
        r_new = jnp.where(moved, r_new, r)
        d_new = jnp.where(moved, d_new, d)
        done = (jnp.abs(r_new) <= tol) | ~moved
        return it + 1, beta_new, r_new, d_new, done

    state = (0, beta0, g0 - log_target, d0, jnp.abs(g0 - log_target) <= tol)
    _, beta, r, _, _ = lax.while_loop(cond, body, state)
    return beta


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _beta_root(T, rhodot_0, rhodot_T, rho_T, max_iter):
    return _newton(T, rhodot_0, rhodot_T, rho_T, max_iter)


@_beta_root.defjvp
def _beta_root_jvp(max_iter, primals, tangents):
    # Implicit function theorem on F(beta, theta) = T(beta, theta) - T = 0:
    # d beta = (dT - dT/dtheta . dtheta) / (dT/dbeta), never through the Newton loop.
    T, rd0, rdT, rho_T = primals
    dT, drd0, drdT, drho = tangents
    beta = _beta_root(T, rd0, rdT, rho_T, max_iter)
    f_beta = jax.grad(transfer_time)(beta, rd0, rdT, rho_T)
    _, f_theta = jax.jvp(lambda a, b, c: transfer_time(beta, a, b, c), (rd0, rdT, rho_T), (drd0, drdT, drho))
    return beta, (dT - f_theta) / f_beta


def solve_beta(T, rhodot_0, rhodot_T, rho_T, *, max_iter=100):
    """beta = rho_T ln b for which the transfer time (eq. 7) equals T; jitted damped Newton.

    Differentiable in all four arguments by the implicit function theorem (custom JVP). The
    caller checks reachability (:func:`reachable`) and convergence (:func:`beta_residual`):
    an unreachable T returns the nearest beta Newton could reach.

    Args:
        T: () transfer time [s]. rhodot_0, rhodot_T: () boundary range rates [m/s], > 0.
        rho_T: () length of the ideal line [m].
        max_iter: static cap on Newton iterations.

    Returns:
        () beta (dimensionless); b = exp(beta / rho_T).

    >>> import jax.numpy as jnp
    >>> T = linear_transfer_time(10.0, 0.1, 9850.0)
    >>> abs(float(solve_beta(T, 10.0, 0.1, 9850.0))) < 1e-6
    True
    """
    T, rhodot_0, rhodot_T, rho_T = jnp.broadcast_arrays(
        *(jnp.asarray(v, jnp.result_type(float)) for v in (T, rhodot_0, rhodot_T, rho_T))
    )
    return _solve_beta_jit(T, rhodot_0, rhodot_T, rho_T, max_iter)


@functools.partial(jax.jit, static_argnums=(4,))
def _solve_beta_jit(T, rhodot_0, rhodot_T, rho_T, max_iter):
    root = _beta_root
    for _ in range(T.ndim):
        root = jax.vmap(root, in_axes=(0, 0, 0, 0, None))
    return root(T, rhodot_0, rhodot_T, rho_T, max_iter)


def beta_residual(beta, T, rhodot_0, rhodot_T, rho_T):
    """Relative residual |T(beta) - T| / T of the root (inf where the profile is not positive)."""
    return jnp.abs(transfer_time(beta, rhodot_0, rhodot_T, rho_T) - T) / T


def rho_at_times(times, beta, rhodot_0, rhodot_T, rho_T, steps_per_arc=64):
    """Distance travelled along the line at each firing time, by fixed-step RK4 [m].

    Integrates d sigma/dt = rhodot(sigma)/rho_T arc by arc, with steps_per_arc equal steps on
    each arc [t_m, t_{m+1}], so rho(t_m) is differentiable in every firing time. The ends are
    exact: rho(t_0) = 0 and rho(t_{N-1}) = rho_T (the root makes them agree to solver
    precision; pinning them puts the first and last impulse points exactly on r0 and rT).

    Args:
        times: (N,) firing times [s], t_0 = 0, increasing. beta: () profile parameter.
        rhodot_0, rhodot_T: () boundary range rates [m/s]. rho_T: () line length [m].
        steps_per_arc: static number of RK4 steps on each arc.

    Returns:
        (N,) rho(t_m) [m].
    """
    sig, _ = sigma_along(times, beta, rhodot_0, rhodot_T, rho_T, steps_per_arc)
    return sig * rho_T


def sigma_along(times, beta, rhodot_0, rhodot_T, rho_T, steps_per_arc=64):
    """As :func:`rho_at_times` but dimensionless: returns (sigma at the N times (N,), and the
    unpinned RK4 value at the last time, (), for convergence checks)."""

    def f(s):
        return rhodot(s, beta, rhodot_0, rhodot_T) / rho_T

    def arc(s, dt):
        h = dt / steps_per_arc

        def step(s, _):
            k1 = f(s)
            k2 = f(s + 0.5 * h * k1)
            k3 = f(s + 0.5 * h * k2)
            k4 = f(s + h * k3)
            return s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), None

        s, _ = lax.scan(step, s, None, length=steps_per_arc)
        return s, s

    zero = jnp.zeros((), jnp.result_type(times, beta))
    s_end, s_all = lax.scan(arc, zero, jnp.diff(times))
    sig = jnp.concatenate([zero[None], s_all[:-1], jnp.ones_like(zero)[None]])
    return sig, s_end
