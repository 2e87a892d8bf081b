"""The undifferentiated half of the field-of-view humps' Newton polish: the refined times on
each arc and the transition's columns there (:func:`glideslope_jax._fov._polish_humps` makes
the differentiable points from them), and the angle's cosine and its time derivatives."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from ._fov_finish import FINISH_GATHER_ABOVE, _finish_humps, needs_finish, newton_step, newton_then_finish


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cos_and_slopes(r, v, a, axis):
    """cos of the line-of-sight angle and its first two time derivatives at (r, v, a),
    each given as a tuple of components.

    With f = (r . e) / |r|: f' = (v . e)/|r| - (r . e)(r . v)/|r|^3 and
    f'' = (a . e)/|r| - (2 (v . e)(r . v) + (r . e)(v . v + r . a))/|r|^3 + 3 (r . e)(r . v)^2/|r|^5.
    """
    nr2 = _dot(r, r)
    inv = 1.0 / jnp.sqrt(jnp.where(nr2 > 0, nr2, 1.0))
    inv2 = inv * inv
    re, ve, ae, rv = _dot(r, axis), _dot(v, axis), _dot(a, axis), _dot(r, v)
    f = jnp.where(nr2 > 0, re * inv, 1.0)
    f1 = (ve - re * rv * inv2) * inv
    f2 = (ae - (2 * ve * rv + re * (_dot(v, v) + _dot(r, a))) * inv2 + 3 * re * rv * rv * inv2 * inv2) * inv
    return f, f1, f2


def _cos(r, e):
    return _dot(r, e) / jnp.sqrt(jnp.maximum(_dot(r, r), 1e-300))


@functools.partial(jax.jit, static_argnames=("samples", "newton_steps", "compact", "mode"))
def _polish_times(arcs, x1, h, floor, *, samples, newton_steps, compact, mode):
    # _polish_humps' undifferentiated part, a program of its own inside the caller's: traced
    # once and bound whole by each AD level of the Newton stage's Hessian (not op by op),
    # and its jaxpr reused by every caller of the same shapes. The refined
    # times (M, 2), and (mode) the points reached ("points"), the transition's columns at
    # them (_linear_point, "cols") or nothing ("times"). arcs: (dyn, t_start, r_start,
    # v_plus, axis components).
    dyn, t0c, rs, vs, e = arcs
    col = lambda v: v[:, None]  # noqa: E731
    h2, t0c2 = col(h), col(t0c)
    rs2, vs2 = tuple(map(col, rs)), tuple(map(col, vs))
    # Newton from the bracket's sample, clipped to the bracket: quadratic convergence from a
    # sample spacing away.
    lo, hi = jnp.maximum(x1 - h2, 0.0), jnp.minimum(x1 + h2, h2 * (samples - 1))
    ref = dyn.phase(t0c2, x1, rs2, vs2)

    def slopes(t):
        return _cos_and_slopes(*dyn.motion_near(t0c2, t, x1, ref, rs2, vs2), e)

    def slopes_at(j, t):
        # The humps of flat indices j (K,) into the (M, 2) layout, at times t (K,).
        arc = j // 2
        # Per-hump values, and per-arc ones of any layout that broadcasts to (M, 2) (the
        # dynamics' phase: CW's is per hump, YA's per arc).
        pick = lambda a: jnp.broadcast_to(a, x1.shape).reshape(-1)[j]  # noqa: E731
        motion = dyn.motion_near(
            t0c[arc], t, pick(x1), jax.tree_util.tree_map(pick, ref), tuple(c[arc] for c in rs),
            tuple(c[arc] for c in vs),
        )  # fmt: skip
        return _cos_and_slopes(*motion, e)

    end = h2 * (samples - 1)
    if floor is not None and newton_steps >= 2 and compact and x1.size <= FINISH_GATHER_ABOVE:
        # The Newton steps and the finish in one loop: one copy of the slopes in the program.
        t = newton_then_finish(slopes, x1, lo, hi, h=h2, end=end, floor=floor[:, None], newton_steps=newton_steps)
    else:
        t = _newton_steps(
            slopes, slopes_at, x1, lo, hi, h2=h2, floor=floor, end=end, newton_steps=newton_steps, compact=compact
        )
    # The bracket's sample stands in where the polish went astray (a worse cosine). The
    # choice is made on the search's (undifferentiated) states, so the point itself is
    # computed once.
    r_t = dyn.state_near(t0c2, t, x1, ref, rs2, vs2)[0]
    r_1 = dyn.state_near(t0c2, x1, x1, ref, rs2, vs2)[0]
    back = _cos(r_t, e) > _cos(r_1, e)
    t = jnp.where(back, x1, t)
    if mode == "points":
        return t, tuple(jnp.where(back, a, b) for a, b in zip(r_1, r_t))
    if mode == "cols":
        return t, _linear_cols(dyn, t0c2, t, x1, ref)
    return t, None


def _newton_steps(slopes, slopes_at, x1, lo, hi, *, h2, floor, end, newton_steps, compact):
    # _polish_times' Newton steps from the times x1 (M, 2), then (``floor`` given) the finish
    # of the humps they leave short (_finish_humps: gathered for many humps), each a loop
    # of its own: the refined times.
    check = floor is not None and newton_steps >= 2

    def newton(_, c):
        _, f1, f2 = slopes(c[0])
        t_new, step, clipped = newton_step(c[0], f1, f2, lo, hi)
        # For the finish, the last two steps, f'' and whether the step was clipped: whether
        # it converged (carried only then: the other polishes keep their small loop).
        return (t_new, c[2], step, f2, clipped) if check else (t_new,)

    zero = jnp.zeros_like(x1)
    c = (x1, zero, zero, zero, zero != 0) if check else (x1,)
    if compact:
        c = lax.fori_loop(0, newton_steps, newton, c)
    else:
        for i in range(newton_steps):
            c = newton(i, c)
    if not check:
        return c[0]
    need = needs_finish(*c, h=h2, end=end)
    return _finish_humps(slopes, slopes_at, c[0], lo, hi, h2, end=end, need=need, floor=floor[:, None])


def _linear_cols(dyn, t0, tau, tau_ref, ref):
    """The transition's 3 x 6 position block at ``tau`` [s] from each arc's start, as six
    columns of (x, y, z) components (the positions of unit start states), for dynamics whose
    transition does not depend on the arc's start time (``time_invariant``); see
    :func:`_linear_point`. Six calls of ``state_near``: a closed-form block (fewer
    operations, the same numbers to rounding) made batches about 10 % slower, and one
    vmapped call 30 % (XLA's CPU fusion of the Newton stage's program;
    ``benchmarks/bench_batch_ab.py``)."""
    one, zero = jnp.ones_like(tau), jnp.zeros_like(tau)
    cols = []
    for i in range(6):
        e = tuple(one if k == i else zero for k in range(6))
        cols.append(dyn.state_near(t0, tau, tau_ref, ref, e[:3], e[3:])[0])
    return cols
