"""Firing times: equal spacing and the logarithmic mapping (paper eq. 8-11, MODEL.md section 4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import brief
from ._jit import jit
from ._numerics import last_axis

MAX_IMPULSES = 100
"""Largest number of impulses N (and of explicit firing times) any entry point accepts; checked
before anything is allocated or compiled (README, "Input limits and errors")."""


def check_impulses(N, field="impulses", row=None) -> int:
    """The number of impulses N as an int; a ValueError naming ``field`` (and the row of a
    batch) unless it is an integer from 2 to :data:`MAX_IMPULSES`. The one check of N for
    every entry point (library, batch, CLI)."""
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or not 2 <= N <= MAX_IMPULSES:
        where = "" if row is None else f"row {row}: "
        raise ValueError(f"{field}: {where}N = {brief(N)} must be an integer >= 2 and at most {MAX_IMPULSES}")
    return int(N)


def check_times(t, field="times", min_count=2):
    """Concrete firing times (a 1-D float array, at least ``min_count`` of them and at most
    :data:`MAX_IMPULSES`, finite, the first 0, strictly increasing); a ValueError naming
    ``field`` otherwise. The one check of explicit firing times for every entry point."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < min_count:
        raise ValueError(f"{field}: need N >= {min_count} firing times in a 1-D list, got shape {t.shape}")
    if t.size > MAX_IMPULSES:
        raise ValueError(f"{field}: at most {MAX_IMPULSES} firing times, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{field}: must be finite")
    if t[0] != 0:
        raise ValueError(f"{field}: the first firing time must be 0, got {t[0]}")
    if not np.all(np.diff(t) > 0):
        i = int(np.argmin(np.diff(t) > 0))
        raise ValueError(f"{field}: must be strictly increasing; t[{i + 1}] = {t[i + 1]} <= t[{i}] = {t[i]}")
    return t


def _check_positive(name, x):
    # Only concrete values can be checked; traced ones (inside grad, vmap) pass through.
    if isinstance(x, jax.core.Tracer):
        return
    v = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(v)) or not np.all(v > 0):
        raise ValueError(f"{name}: must be finite and > 0, got {v.tolist() if v.ndim else float(v)}")


def ghost_mask(N, count):
    """(N,) bool: which of N slots are absent impulses of a plan with ``count`` impulses.

    A bucket of plans with up to N impulses (one compiled program for several N) keeps each
    plan in N slots: slot m < count is impulse m, the rest are "ghosts" that sit at the last
    firing time T with no impulse and no arc (MODEL.md's plan with ``count`` impulses,
    padded). ``count``: () traced int, 2 <= count <= N.
    """
    return slot_index(N, count) >= count


def slot_index(N, count, start=0):
    """Slot indices start..N-1 as an array in ``count``'s integer dtype, to compare with a
    traced impulse count (no int32/int64 mixing: the tests run JAX's strict promotion)."""
    return jnp.arange(start, N, dtype=jnp.asarray(count).dtype)


def _unit_grid(N, count, dtype):
    # s_m = m / (count - 1), and 1 at the ghosts (so they sit at T).
    if count is None:
        return jnp.linspace(0.0, 1.0, N, dtype=dtype)
    m = jnp.arange(N, dtype=dtype)
    return jnp.minimum(m / (jnp.asarray(count, dtype) - 1.0), 1.0)


def equal_times(T, N, count=None):
    """Equally spaced firing times t_m = m T / (N - 1).

    Args:
        T: () transfer time [s]. N: static number of impulses, >= 2.
        count: optional () traced number of impulses <= N: the times of ``count`` impulses
            in N slots, the ghosts (:func:`ghost_mask`) at T.

    Returns:
        (N,) times [s], exactly 0 and T at the ends.

    >>> equal_times(10.0, 3).tolist()
    [0.0, 5.0, 10.0]
    """
    check_impulses(N, "N")
    return (_equal_times if _traced(T, count) else _equal_host)(T, N, count)


def _equal_times(T, N, count):
    s = _unit_grid(N, count, jnp.result_type(T, float))
    t = (s * T).at[-1].set(T)
    return t if count is None else jnp.where(slot_index(N, count) >= count - 1, T, t)


def _traced(*xs):
    """Whether any leaf of ``xs`` is a tracer (inside jit, grad or vmap): the entry points'
    one test for running their host-side checks and compiled host paths."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


# Called on concrete values (a user's script, the CLI), one compiled program instead of a
# dozen eager operations, each its own compile on first use (logmap_times took 1.1 s).
# COMPILER_OPTIONS compile each operation as an eager call does: the same numbers.
_equal_host = jit(_equal_times, static_argnums=(1,))


def logmap_fraction(s, a, n):
    """Logarithmic mapping of the unit grid, paper eq. 8: log_a[1 + (a - 1) s^n].

    a > 0, a != 1, n > 0. Near a = 1 the second-order expansion
    s^n [1 + (a - 1)(1 - s^n)/2] is used, which is the a -> 1 limit s^n plus its first
    correction, so the map is smooth (and differentiable) through a = 1.
    """
    # exp(n ln s) rather than s**n: XLA's pow carries the special cases of a general base
    # (about half of the log-map's time on a grid); s = 0 (the first time) stays 0 with a
    # zero derivative in n.
    pos = s > 0
    p = jnp.where(pos, jnp.exp(n * jnp.log(jnp.where(pos, s, 1.0))), 0.0)
    e = a - 1.0
    near = jnp.abs(e) < 1e-5
    safe_a = jnp.where(near, 2.0, a)
    exact = jnp.log1p((safe_a - 1.0) * p) / jnp.log(safe_a)
    return jnp.where(near, p * (1.0 + 0.5 * e * (1.0 - p)), exact)


def logmap_times(T, N, a, n, count=None):
    """Firing times of the logarithmic mapping, paper eq. 8: t'_m = T log_a[1 + (a-1) s_m^n].

    Args:
        T: () transfer time [s]. N: static number of impulses. a: () base, > 0.
        n: () exponent, > 0. a and n broadcast (a grid of (a, n) gives (..., N)).
        count: optional () traced number of impulses <= N (ghosts at T, :func:`ghost_mask`).

    Returns:
        (..., N) times [s] with exactly 0 and T at the ends.

    >>> [round(t, 2) for t in logmap_times(4581.91, 6, 8.6, 1.3).tolist()]
    [0.0, 1408.8, 2548.34, 3389.33, 4045.95, 4581.91]
    """
    check_impulses(N, "N")
    _check_positive("a", a)
    _check_positive("n", n)
    return (_logmap_times if _traced(T, a, n, count) else _logmap_host)(T, N, a, n, count)


def _logmap_times(T, N, a, n, count):
    a, n = jnp.asarray(a, jnp.result_type(a, float)), jnp.asarray(n, jnp.result_type(n, float))
    # Both at one rank, not broadcast to each other: a grid's a (A, 1) and n (1, B) then
    # take s^n once per n and log a once per a, not once per pair.
    rank = max(a.ndim, n.ndim) + 1
    a, n = (x.reshape((1,) * (rank - 1 - x.ndim) + x.shape + (1,)) for x in (a, n))
    s = last_axis(_unit_grid(N, count, jnp.result_type(T, a, n)), rank)
    t = T * logmap_fraction(s, a, n)
    t = t.at[..., 0].set(0.0).at[..., -1].set(T)
    return t if count is None else jnp.where(last_axis(slot_index(N, count) >= count - 1, t.ndim), T, t)


_logmap_host = jit(_logmap_times, static_argnums=(1,))


def logmap_n_bound(a, N, count=None):
    """Bound on n from eq. 10/11: min and max over i = 1..N-2 of log_{s_i}((a^{s_i} - 1)/(a - 1)).

    The mapped times lie after the equal ones (long gaps first, an approach) when
    n < the minimum (eq. 10), and before them (a departure) when n > the maximum (eq. 11).

    Args:
        a: (...) base, > 0, != 1. N: static number of impulses, >= 3.
        count: optional () traced number of impulses <= N (i = 1..count-2; no bound, +-inf,
            for count < 3).

    Returns:
        (n_max_approach, n_min_departure), each (...).
    """
    _check_positive("a", a)
    a = jnp.asarray(a, jnp.result_type(a, float))[..., None]
    s = last_axis(_unit_grid(N, count, a.dtype)[1:-1], a.ndim)
    if count is None:
        vals = jnp.log((a**s - 1.0) / (a - 1.0)) / jnp.log(s)
        return jnp.min(vals, axis=-1), jnp.max(vals, axis=-1)
    inner = last_axis(slot_index(N - 1, count, 1) <= count - 2, a.ndim)
    s = jnp.where(inner, s, 0.5)
    vals = jnp.log((a**s - 1.0) / (a - 1.0)) / jnp.log(s)
    return jnp.min(jnp.where(inner, vals, jnp.inf), axis=-1), jnp.max(jnp.where(inner, vals, -jnp.inf), axis=-1)


def logmap_valid(a, n, N, approach, count=None):
    """Whether (a, n) satisfies eq. 10 (approach) or eq. 11 (departure); (...) bool.
    ``count``: optional () traced number of impulses <= N."""
    if N < 3:
        return jnp.ones(jnp.broadcast_shapes(jnp.shape(a), jnp.shape(n)), bool)
    lo, hi = logmap_n_bound(a, N, count)
    return jnp.where(approach, n < lo, n > hi)
