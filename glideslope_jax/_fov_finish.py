"""The finish of the field-of-view search's humps (:mod:`glideslope_jax._fov`): safeguarded
Newton steps for the humps that its fixed Newton steps leave short of their maximum."""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

FINISH_TOL = 1e-13
"""A polished hump is finished when Newton's model of cos(angle) there promises less than
this decrease (f'^2 / 2 f'' [-]): about 1e-13 / sin(angle) rad of angle, below 1e-8 deg from
0.01 deg on."""

FINISH_MARGIN = 1e-3
"""A hump is finished only where its cos(angle) is not above the smaller of its arc's ends'
by more than this: an end that beats it by more is the arc's maximum (exact: it is a
point of the arc), and a hump left as it is stays a lower bound of its own local
maximum."""

FINISH_BATCH = 16
"""Humps finished per round of :func:`_finish_humps` where an evaluation has more than
:data:`FINISH_GATHER_ABOVE` (a grid's arcs all at once: gathered, so a round costs as many
evaluations as it has humps, not the whole batch's)."""

FINISH_GATHER_ABOVE = 256
"""Up to this many humps (a plan's arcs, a round of a grid's verdicts: 64 arcs), all of them
take the finish's steps in one masked loop: no gather, a smaller program."""

FINISH_STEPS = 16
"""Iteration cap of :func:`_finish_humps` (bisection alone brings a hump within 2e-5 of a
sample spacing of its maximum, where the angle is flat to the second order)."""


def _finish_humps(slopes, slopes_at, t, lo, hi, h, *, end, need, floor):
    """The humps that fixed Newton steps left short of their maximum, finished.

    Most humps are quadratic within a sample spacing and three Newton steps converge; a sharp
    one (an arc that swings past the target, or dives to it at its end) can be far from
    Newton's basin at its bracket's sample, where f = cos(angle) is not convex and the steps
    stay put or are clipped (benchmarks/fov_polish_accuracy.py: grid candidates' maxima up to
    10 deg low below 90 deg, 25 deg behind the target). The humps ``need`` marks (the Newton
    steps' own account: not convex, clipped, or not converging quadratically) take
    safeguarded Newton steps (:func:`_finish_loop`). With more than
    :data:`FINISH_GATHER_ABOVE` humps they are gathered :data:`FINISH_BATCH` at a time, so
    the cost follows the few humps that need it, not the batch; every other hump keeps its
    time bit for bit.

    Args:
        slopes: times (M, 2) -> (f, f', f'') of every hump. slopes_at: (flat indices (K,)
            into the (M, 2) humps, times (K,)) -> the same for those humps. t, lo, hi: (M, 2)
            times, bracket [s from each arc's start]. h: (M, 1) sample spacing [s]. end:
            (M, 1) arc duration [s]. need: (M, 2) bool. floor: (M, 1) cos(angle) at the arc's
            ends.
    """
    shape = t.shape
    n = t.size
    if n <= FINISH_GATHER_ABOVE:
        full = lambda a: jnp.broadcast_to(a, shape)  # noqa: E731
        return _finish_loop(slopes, t, lo, hi, h=full(h), end=full(end), floor=full(floor), active=need)
    flat = lambda a: jnp.broadcast_to(a, shape).reshape(-1)  # noqa: E731
    T, A, B, H, E, L = (flat(a) for a in (t, lo, hi, h, end, floor))
    need = need.reshape(-1)
    K = FINISH_BATCH
    order = jnp.nonzero(need, size=n, fill_value=n)[0]
    order = jnp.concatenate([order, jnp.full(-(-n // K) * K - n, n, order.dtype)])
    rounds = (jnp.sum(need) + K - 1) // K

    def one_round(r, T):
        j = lax.dynamic_slice_in_dim(order, r * K, K)
        jc = jnp.minimum(j, n - 1)  # fillers repeat the last hump; dropped below
        t0, a, b, h, e, f = (x[jc] for x in (T, A, B, H, E, L))
        got = _finish_loop(lambda x: slopes_at(jc, x), t0, a, b, h=h, end=e, floor=f, active=j < n)
        return T.at[j].set(got, mode="drop")

    return lax.fori_loop(0, rounds, one_round, T).reshape(shape)


def newton_step(t, f1, f2, lo, hi):
    """One Newton step on f' = 0 (f = cos(angle)) where f is convex (near a maximum of the
    angle), else none, clipped to the bracket [lo, hi]: (the new times, the step, whether it
    was clipped)."""
    step = jnp.where(f2 > 0, f1 / jnp.where(f2 > 0, f2, 1.0), 0.0)
    t_new = jnp.clip(t - step, lo, hi)
    return t_new, step, t_new != t - step


def needs_finish(t, s_prev, s_last, f2_last, clipped, *, h, end):
    """The humps that fixed Newton steps (:func:`newton_step`) left unconverged: not convex,
    clipped inside the arc, or with more left after the last step (quadratic convergence:
    about |s_last|^3 / s_prev^2) than :data:`FINISH_TOL` of cos. Clipped at the arc's end,
    a hump is that end's (its own candidate)."""
    e3 = jnp.where(s_last == 0, 0.0, jnp.abs(s_last) ** 3 / jnp.where(s_prev != 0, s_prev * s_prev, 0.0))
    conv = (f2_last > 0) & ~clipped & (0.5 * f2_last * e3 * e3 <= FINISH_TOL)
    at_end = clipped & ((t >= end - 1e-9 * h) | (t <= 1e-9 * h))
    return ~conv & ~at_end & jnp.isfinite(t)


def _finish_update(c, f, first, *, h, end, floor):
    """One safeguarded step of :func:`_finish_loop` from its state ``c`` = (t, a, b, stop,
    t_best, f_best) and (f, f', f'') at t: the next state."""
    t, a, b, stop, t_best, f_best = c
    f0, f1, f2 = f
    edge, tiny = 1e-9 * h, 1e-14 * h
    better = f0 < f_best
    t_best, f_best = jnp.where(better, t, t_best), jnp.where(better, f0, f_best)
    flat = (f2 > 0) & (f1 * f1 <= 2.0 * FINISH_TOL * f2)
    at_end = ((t >= end - edge) & (f1 <= 0)) | ((t <= edge) & (f1 >= 0))
    # Where f is not convex: nothing left to gain within the bracket, to second order.
    width = b - a
    level = jnp.abs(f1) * width + 0.5 * jnp.abs(f2) * width * width <= FINISH_TOL
    done = flat | at_end | level | (f1 == 0) | ~jnp.isfinite(t)
    stop = stop | done | (width <= tiny) | (first & (f0 > floor + FINISH_MARGIN))
    # The minimum of f lies to the right of t where f falls (f' < 0), else to the left.
    a = jnp.where(f1 < 0, jnp.maximum(a, t), a)
    b = jnp.where(f1 > 0, jnp.minimum(b, t), b)
    t_n = t - f1 / jnp.where(f2 > 0, f2, 1.0)
    inside = (f2 > 0) & (t_n > a) & (t_n < b)
    # Where f falls toward an end of the arc within the bracket, that end itself: if f
    # still falls there, the end (its own candidate) is the maximum; else it bounds the
    # bisection that follows.
    to_end = jnp.where((f1 > 0) & (a <= edge), 0.0, jnp.where((f1 < 0) & (b >= end - edge), end, jnp.nan))
    t_new = jnp.where(inside, t_n, jnp.where(jnp.isnan(to_end), 0.5 * (a + b), to_end))
    return jnp.where(stop, t, t_new), a, b, stop, t_best, f_best


def _finish_loop(slopes, t0, a, b, *, h, end, floor, active):
    """Safeguarded Newton steps on f' = 0 (f = cos(angle)) from the times t0 within their
    brackets [a, b], for the ``active`` humps (all arrays one shape): Newton inside the
    bracket, else the arc's end where f falls toward it, else bisection on the sign of f';
    the bracket shrinks to where f' changes sign. A hump stops where f'' > 0 and
    f'^2 / 2 f'' <= :data:`FINISH_TOL`, where nothing is left to gain within its bracket to
    second order, at the arc's end with f falling outward (that end is its own candidate of
    the maximum), after :data:`FINISH_STEPS` steps, or at once where its cos is above the
    arc's ends' by :data:`FINISH_MARGIN` (only an arc's maximum must be exact). The best
    point it visited is returned: never a worse one than t0. One evaluation of ``slopes`` an
    iteration, at the top (one copy in the program)."""

    def cond(c):
        return (c[-1] <= FINISH_STEPS) & ~jnp.all(c[3])

    def body(c):
        *state, k = c
        return *_finish_update(state, slopes(state[0]), k == 0, h=h, end=end, floor=floor), k + 1

    zero = jnp.zeros((), jnp.int32)
    out = lax.while_loop(cond, body, (t0, a, b, ~active, t0, jnp.full_like(t0, jnp.inf), zero))
    return out[4]


def newton_then_finish(slopes, x1, lo, hi, *, h, end, floor, newton_steps):
    """``newton_steps`` Newton steps (:func:`newton_step`) from the times x1 within their
    brackets [lo, hi], then :func:`_finish_loop` for the humps they leave unconverged
    (:func:`needs_finish`), all in one loop: the same steps and numbers as the two loops in
    turn, with one evaluation of ``slopes`` an iteration and so one copy of it in the
    program (for a few humps, all of them masked: a plan's arcs, a round of a grid's
    verdicts; with the two loops, the maxima of 64 arcs took about 1.4 times as long to
    compile). All arrays one shape; the finished times."""
    steps = newton_steps

    def cond(c):
        k, fin = c[0], c[1]
        return (k < steps) | ((k - steps <= FINISH_STEPS) & ~jnp.all(fin[3]))

    def body(c):
        # The slopes at fin's times are carried in from the iteration before (iteration -1
        # only computes them): a loop's carry is a buffer of its own, so the updates below
        # read them rather than each recomputing them in a fusion of its own (XLA's CPU
        # fusion duplicates a producer into every consumer).
        k, fin, s_last, f = c
        # Newton's steps, and after the last one the finish's start: the humps it needs
        # (from the last two steps; s_last is read only from step 1 on).
        t_nw, step, clip_nw = newton_step(fin[0], f[1], f[2], lo, hi)
        need = needs_finish(t_nw, s_last, step, f[2], clip_nw, h=h, end=end)
        start = (t_nw, lo, hi, jnp.where(k == steps - 1, ~need, fin[3]), t_nw, fin[5])
        later = _finish_update(fin, f, k == steps, h=h, end=end, floor=floor)
        pick = lambda kept, newton, finish: jnp.where(k < 0, kept, jnp.where(k < steps, newton, finish))  # noqa: E731
        fin = tuple(pick(*x) for x in zip(fin, start, later))
        return k + 1, fin, step, slopes(fin[0])

    zero = jnp.zeros_like(x1)
    fin = (x1, lo, hi, jnp.zeros(x1.shape, bool), x1, jnp.full_like(x1, jnp.inf))
    c = (jnp.full((), -1, jnp.int32), fin, zero, (zero, zero, zero))
    return lax.while_loop(cond, body, c)[1][4]
