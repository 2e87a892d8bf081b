"""The sensor field of view (paper eq. 12-13, MODEL.md section 6): the line-of-sight angle to
the approach axis and its continuous maximum along each coasting arc."""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from ._numerics import dot3, fbroadcast


def safe_norm(v, axis=-1):
    """Euclidean norm of 3-vectors along ``axis``; see :func:`norm3`."""
    v = jnp.moveaxis(v, axis, 0)
    return norm3((v[0], v[1], v[2]))


def norm3(v):
    """Norm of a vector given as (x, y, z) components; zero (not NaN) gradient at the origin,
    and NaN stays NaN (a non-finite impulse must not read as zero fuel)."""
    sq = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    pos = sq > 0
    return jnp.where(pos | jnp.isnan(sq), jnp.sqrt(jnp.where(pos, sq, 1.0)) * jnp.where(pos, 1.0, sq), 0.0)


def los_angle(r, axis):
    """Angle between the line of sight r (target to chaser) and the approach axis [rad].

    atan2(|r x e|, r . e): the 3-D angle, equal to the paper's eq. 13 in the x-z plane
    whenever the chaser is in front of the target (r . e > 0). Eq. 13 takes the absolute
    value of the tangent and so folds a chaser behind the target back into the cone; this
    does not.

    Args:
        r: (..., 3) position [m]. axis: (3,) unit vector.
    """
    return jnp.arctan2(safe_norm(jnp.cross(r, axis)), dot3(r, axis))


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


def _two_humps(q):
    """Sample indices (float, (M,) each) of the two best local maxima of the sampled angle.

    q (M, S) is cos|cos| of the samples, smallest at the largest angle. An end sample that
    beats its inner neighbour makes the bracket next to it (samples 0-1-2, or the last three)
    a maximum, ranked by that end, so the bracket holds it. Without a second maximum the
    second is the first again. One elementwise pass over the columns, in a fixed order: no
    reductions over the samples (XLA's CPU code runs them far slower than the arithmetic).
    """
    samples = q.shape[1]
    inf = jnp.full_like(q[:, 0], jnp.inf)
    r1 = r2 = inf
    k1 = k2 = jnp.zeros_like(inf)
    for k in range(1, samples - 1):
        qa, qb, qc = q[:, k - 1], q[:, k], q[:, k + 1]
        is_max = (qb <= qa) & (qb <= qc)
        rank = qb
        if k == 1:
            is_max |= qa < qb
            rank = jnp.minimum(rank, qa)
        if k == samples - 2:
            is_max |= qc < qb
            rank = jnp.minimum(rank, qc)
        first = is_max & (rank < r1)
        other = is_max & ~first & (rank < r2)
        r2, k2 = jnp.where(first, r1, jnp.where(other, rank, r2)), jnp.where(first, k1, jnp.where(other, k, k2))
        r1, k1 = jnp.where(first, rank, r1), jnp.where(first, k, k1)
    return k1, jnp.where(jnp.isfinite(r2), k2, k1)


def _two_humps_loop(q):
    """:func:`_two_humps` as a lax.fori_loop over the columns: the same comparisons in the
    same order (so the same indices, bit for bit), a program a thirtieth the size. For
    callers that compile more than they run (the Newton stage), not the grid's hot path."""
    samples = q.shape[1]
    inf = jnp.full_like(q[:, 0], jnp.inf)
    zero = jnp.zeros_like(inf)

    def body(k, carry):
        r1, k1, r2, k2 = carry
        qa, qb, qc = (lax.dynamic_index_in_dim(q, k + d, axis=1, keepdims=False) for d in (-1, 0, 1))
        is_max = (qb <= qa) & (qb <= qc)
        rank = qb
        at_first, at_last = k == 1, k == samples - 2
        is_max |= at_first & (qa < qb)
        rank = jnp.where(at_first, jnp.minimum(rank, qa), rank)
        is_max |= at_last & (qc < qb)
        rank = jnp.where(at_last, jnp.minimum(rank, qc), rank)
        kf = k.astype(q.dtype)
        first = is_max & (rank < r1)
        other = is_max & ~first & (rank < r2)
        r2, k2 = jnp.where(first, r1, jnp.where(other, rank, r2)), jnp.where(first, k1, jnp.where(other, kf, k2))
        r1, k1 = jnp.where(first, rank, r1), jnp.where(first, kf, k1)
        return r1, k1, r2, k2

    r1, k1, r2, k2 = lax.fori_loop(1, samples - 1, body, (inf, zero, inf, zero))
    return k1, jnp.where(jnp.isfinite(r2), k2, k1)


def _sampled(dyn, t_start, dts, r_start, v_plus, *, axis, samples):
    """Each arc's samples (M, S) as (r . e, |r|^2 or 1 at the target, 1 at the target else 0).

    The target itself counts as on the axis (cos 1), written into the numerators (r . e is 0
    there): a select around the quotients made XLA's CPU code recompute the samples for
    each slice of them (the search's columns, the second differences), about four times the
    search's cost."""
    px, py, pz = dyn.sample_positions(t_start, dts, r_start, v_plus, samples)
    re = px * axis[0] + py * axis[1] + pz * axis[2]
    r2 = px * px + py * py + pz * pz
    pos = r2 > 0
    return re, jnp.where(pos, r2, 1.0), jnp.where(pos, 0.0, 1.0)


def _cos_abs_cos(re, safe, at_target):
    # cos|cos| of the samples: it orders them as cos does, without a square root.
    return (re * jnp.abs(re) + at_target) / safe


def _refined_humps(dyn, t_start, dts, r_start, v_plus, axis, *, samples, newton_steps, compact=False):
    """The sampled cosines (M, S) of each arc and its two best local maxima of the angle,
    polished by Newton steps: [(x, y, z) components of hump 1, of hump 2] (see
    :func:`arc_fov_max`), their sample indices (k1, k2), and the refined times (M, 2) [s
    from the arc's start]. ``compact`` runs the search and the Newton steps as loops (same
    numbers, a much smaller program)."""
    re, safe, at_target = _sampled(dyn, t_start, dts, r_start, v_plus, axis=axis, samples=samples)
    cos = (re + at_target) / jnp.sqrt(safe)
    # The search only picks times; it is not differentiated.
    q = lax.stop_gradient(_cos_abs_cos(re, safe, at_target))
    ks = _two_humps_loop(q) if compact else _two_humps(q)
    h = lax.stop_gradient(dts) / (samples - 1)
    # Both humps at once, as a trailing axis of 2: one copy of the polish in the program.
    x1 = jnp.stack(ks, axis=-1) * h[:, None]
    humps, t = _polish_humps(
        dyn, t_start, r_start, v_plus, axis, x1, h=h, samples=samples, newton_steps=newton_steps, compact=compact
    )
    return cos, ks, humps, t


def _polish_humps(dyn, t_start, r_start, v_plus, axis, x1, *, h, samples, newton_steps, compact):
    """Newton steps on d cos(angle)/dt = 0 from the times x1 (M, 2) [s from each arc's start],
    each clipped to x1 +- h (and to the arc); the points reached, as two (x, y, z) component
    tuples (differentiable in the arc's start state, the times held fixed), and the times."""
    e = (axis[0], axis[1], axis[2])
    dyn_c = lax.stop_gradient(dyn)
    t0c = lax.stop_gradient(t_start)
    r_comp, v_comp = tuple(r_start), tuple(v_plus)
    rs, vs = lax.stop_gradient(r_comp), lax.stop_gradient(v_comp)
    col = lambda v: v[:, None]  # noqa: E731
    h2, t0c2 = col(h), col(t0c)
    rs2, vs2 = tuple(map(col, rs)), tuple(map(col, vs))
    # Newton from the bracket's sample, clipped to the bracket: quadratic convergence from a
    # sample spacing away.
    x1 = lax.stop_gradient(x1)
    lo, hi = jnp.maximum(x1 - h2, 0.0), jnp.minimum(x1 + h2, h2 * (samples - 1))
    ref = dyn_c.phase(t0c2, x1, rs2, vs2)

    def newton(_, t):
        rt, vt = dyn_c.state_near(t0c2, t, x1, ref, rs2, vs2)
        _, f1, f2 = _cos_and_slopes(rt, vt, dyn_c.acceleration(t0c2 + t, rt, vt), e)
        # Newton on f' = 0 where f is convex (near a maximum of the angle); else stay put.
        step = jnp.where(f2 > 0, f1 / jnp.where(f2 > 0, f2, 1.0), 0.0)
        return jnp.clip(t - step, lo, hi)

    if compact:
        t = lax.fori_loop(0, newton_steps, newton, x1)
    else:
        t = x1
        for i in range(newton_steps):
            t = newton(i, t)
    # The refined point, differentiable in the arc's start state (t held fixed). The
    # bracket's sample stands in where the polish went astray (a worse cosine). The choice
    # is made on the search's (undifferentiated) states, so the point itself is computed once.
    r_t = dyn_c.state_near(t0c2, t, x1, ref, rs2, vs2)[0]
    r_1 = dyn_c.state_near(t0c2, x1, x1, ref, rs2, vs2)[0]
    t = jnp.where(_cos(r_t, e) > _cos(r_1, e), x1, t)
    # fbroadcast: reverse mode sums the two humps' cotangents in a fixed order (a plain
    # broadcast's transpose is a reduction whose rounding follows the batch shape).
    spread = lambda v: fbroadcast(v, 2, 1)  # noqa: E731
    r_s, v_s = tuple(map(spread, r_comp)), tuple(map(spread, v_comp))
    if getattr(dyn, "time_invariant", False):
        pts = _linear_point(dyn_c, t0c2, t, x1, ref, (*r_s, *v_s))
    else:
        ref1 = dyn.phase(spread(t_start), x1, r_s, v_s)
        pts = dyn.state_near(spread(t_start), t, x1, ref1, r_s, v_s)[0]
    humps = [tuple(c[:, j] for c in pts) for j in range(2)]
    return humps, t


def _linear_point(dyn, t0, tau, tau_ref, ref, state):
    """The position at ``tau`` [s] of arcs with start ``state`` (six components), for
    dynamics whose transition does not depend on the arc's start time (``time_invariant``):
    the transition's 3 x 6 block is computed once, without derivatives, and the position is
    its product with the state, summed in a fixed order. Computed inside the derivative
    passes instead, XLA's CPU code recomputed that block for each seed direction of the
    Newton stage's Hessian and for each component, a fifth of an iteration's time."""
    one, zero = jnp.ones_like(tau), jnp.zeros_like(tau)
    cols = []
    for i in range(6):
        e = tuple(one if k == i else zero for k in range(6))
        cols.append(dyn.state_near(t0, tau, tau_ref, ref, e[:3], e[3:])[0])
    cols = lax.optimization_barrier(lax.stop_gradient(cols))
    out = []
    for k in range(3):
        acc = cols[0][k] * state[0]
        for i in range(1, 6):
            acc = acc + cols[i][k] * state[i]
        out.append(acc)
    return tuple(out)


def _angle_parts(r, e):
    """(|r x e|, r . e) of a point given as components; zero gradient where r is on the axis."""
    along = _dot(r, e)
    cx = r[1] * e[2] - r[2] * e[1]
    cy = r[2] * e[0] - r[0] * e[2]
    cz = r[0] * e[1] - r[1] * e[0]
    sq = cx * cx + cy * cy + cz * cz
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0), along


def point_angle(r, axis):
    """Line-of-sight angle of points given as (x, y, z) components [rad]; zero (not NaN)
    gradient on the axis, so a knot that sits on the axis is a constant constraint."""
    cross, along = _angle_parts(tuple(r), (axis[0], axis[1], axis[2]))
    return jnp.arctan2(cross, along)


def arc_fov_humps(dyn, t_start, dts, r_start, v_plus, axis, samples, newton_steps=3, compact=True):
    """The two refined local maxima of the angle on each arc, as separate constraints [rad].

    Same search as :func:`arc_fov_max` without the final choice: (M, 2) angles, the earlier
    hump first (the second repeats the first where an arc has one hump), each
    differentiable by the envelope theorem. With the arc's end points, their largest is the
    arc's maximum; a constrained optimiser keeps each one inside the cone on its own, so the
    maximum moving between them is no kink. ``compact`` (default) runs the search as loops:
    the same numbers as :func:`arc_fov_max`'s, a much smaller program to compile.
    """
    return arc_fov_humps_hinted(
        dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=newton_steps, compact=compact
    )[0]


def arc_fov_humps_hinted(dyn, t_start, dts, r_start, v_plus, axis, *, samples, newton_steps=3, compact=True, hint=None):
    """:func:`arc_fov_humps`, and where its humps are: (angles (M, 2) [rad], fractions (M, 2)
    of each arc's duration at the refined humps, in the angles' order; not differentiated).

    ``hint``: fractions from a nearby point (an optimiser's current iterate) instead of the
    sampled search: each hump is polished from there, within a sample spacing, with no
    samples (a line search's trial points; a hump that appears far from both is missed, so
    the caller must judge the point it accepts with the full search)."""
    e = (axis[0], axis[1], axis[2])
    h = lax.stop_gradient(dts) / (samples - 1)
    if hint is None:
        _, (k1, k2), humps, t = _refined_humps(
            dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=newton_steps, compact=compact
        )
        early = k1 <= k2
        order = lambda a: jnp.stack([jnp.where(early, a[0], a[1]), jnp.where(early, a[1], a[0])], axis=-1)  # noqa: E731
    else:
        x1 = jnp.clip(hint, 0.0, 1.0) * lax.stop_gradient(dts)[:, None]
        humps, t = _polish_humps(
            dyn, t_start, r_start, v_plus, axis, x1, h=h, samples=samples, newton_steps=newton_steps, compact=compact
        )
        order = lambda a: jnp.stack(a, axis=-1)  # noqa: E731
    ang = [jnp.arctan2(*_angle_parts(p, e)) for p in humps]
    dt_safe = jnp.where(dts > 0, lax.stop_gradient(dts), 1.0)[:, None]
    frac = lax.stop_gradient(t) / dt_safe
    return order(ang), order([frac[:, 0], frac[:, 1]])


def arc_fov_max(dyn, t_start, dts, r_start, v_plus, r_end, axis, samples, newton_steps=3, compact=False):
    """Largest line-of-sight angle on each coasting arc, continuous in time [rad].

    Samples each arc at ``samples`` equal steps (both ends included) in one elementwise pass
    that keeps the two best local maxima of the sampled angle (an arc can have two humps),
    and polishes both with Newton steps on d cos(angle)/dt = 0 inside their brackets (closed-form velocity and
    acceleration, the state by angle addition from the bracket's sample: no transcendental
    call). The arc's two ends are candidates too (the largest angle is often where an arc
    starts); of the four, the one with the smallest cosine is the maximum, and only its angle
    is computed (one atan2 an arc). The refined times are held fixed for differentiation
    (envelope theorem: d max / d theta is d angle / d theta there).

    Args:
        dyn: dynamics (:class:`glideslope_jax.CW`). t_start: (M,) arc start times [s].
        dts: (M,) arc durations [s]. r_start, v_plus: each arc's start state as (x, y, z)
        components, each (M,). r_end: the arcs' end points, components [m]. axis: (3,) unit
        vector.
        samples: static samples per arc (>= 3). newton_steps: static Newton steps.
        compact: run the search and the polish as loops: the same numbers, a much smaller
            program, somewhat slower (for evaluations that compile more than they run).

    Returns:
        (M,) max angle [rad], and (M, samples) the sampled angles [rad] to first order about
        each arc's maximum (exact there, below it elsewhere), for smooth maxima.
    """
    cos, _, cands, _ = _refined_humps(
        dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=newton_steps, compact=compact
    )
    e = (axis[0], axis[1], axis[2])
    # Of the refined humps and the two ends, the smallest cosine is the largest angle.
    # Components throughout: arrays with a trailing axis of 3 vectorise poorly.
    cands += [tuple(r_start), tuple(r_end)]
    r_max, c_max = cands[0], _cos(lax.stop_gradient(cands[0]), e)
    for c in cands[1:]:
        cc = _cos(lax.stop_gradient(c), e)
        take = cc < c_max
        r_max = tuple(jnp.where(take, a, b) for a, b in zip(c, r_max))
        c_max = jnp.where(take, cc, c_max)
    cross, along = _angle_parts(r_max, e)
    ang = jnp.arctan2(cross, along)
    # Sampled angles for smooth maxima, to first order in cos about the maximum:
    # theta ~ theta* - (cos - cos*) / sin theta*. arccos is concave there, so this never
    # puts a sample above the maximum, and it costs no atan2 per sample.
    spread = lambda x: fbroadcast(x, samples, 1)  # noqa: E731
    nr = jnp.sqrt(jnp.maximum(cross * cross + along * along, 1e-300))
    sin_star = jnp.maximum(cross / nr, 1e-12)
    approx = spread(ang) - (cos - spread(along / nr)) / spread(sin_star)
    return ang, approx


def arc_fov_verdicts(dyn, arcs, axis, *, limit, samples, batch):
    """Whether each arc's largest line-of-sight angle is within ``limit``, decided exactly
    with the fewest refinements: a grid's many arcs, most of them far from the cone's edge.

    The arcs are sampled as in :func:`arc_fov_max`. An arc whose sampled maximum is above the
    limit breaks it whatever lies between the samples; one whose sampled maximum is below the
    limit by more than the samples' curvature allows between them (the largest second
    difference of cos|cos| over the arc: eight times the most a smooth maximum can rise
    above its nearest sample) meets it. Only the arcs in between get the refinement of
    :func:`arc_fov_max` (compact), gathered ``batch`` at a time (static, a multiple of
    ROW_GROUP), as many rounds as there are such arcs. With ``limit`` infinite every arc
    meets it. Not differentiated.

    Args:
        dyn: dynamics. arcs: the arcs' ``t_start``, ``dts`` (M,) [s] and ``start``,
            ``v_plus``, ``end`` ((x, y, z) components, each (M,)), as for :func:`arc_fov_max`.
        axis: (3,) unit vector. limit: () half-angle [rad] (inf: none). samples, batch:
            static.

    Returns:
        (M,) bool, the arc meets the limit (False where its maximum is not finite).
    """
    t_start, dts, r_start, v_plus, r_end = arcs.t_start, arcs.dts, arcs.start, arcs.v_plus, arcs.end
    args = lax.stop_gradient((dyn, t_start, dts, tuple(r_start), tuple(v_plus), tuple(r_end), axis))
    dyn, t_start, dts, r_start, v_plus, r_end, axis = args
    q = _cos_abs_cos(*_sampled(dyn, t_start, dts, r_start, v_plus, axis=axis, samples=samples))
    q_min = jnp.min(q, axis=1)
    curve = jnp.max(jnp.abs(q[:, :-2] - 2.0 * q[:, 1:-1] + q[:, 2:]), axis=1)
    has = jnp.isfinite(limit)
    c_lim = jnp.cos(jnp.where(has, limit, 0.0))
    q_lim = c_lim * jnp.abs(c_lim)
    # An absolute margin too (about 1e-7 deg at 20 deg), so an arc at the limit to rounding
    # (a straight one has no curvature) is refined rather than judged by its samples.
    sure = q_min - curve - 1e-9 >= q_lim
    need = has & (q_min >= q_lim) & ~sure
    M = q_min.shape[0]
    order = jnp.nonzero(need, size=M, fill_value=M)[0]
    rounds = (jnp.sum(need) + batch - 1) // batch
    pad = -(-M // batch) * batch - M
    order = jnp.concatenate([order, jnp.full(pad, M, order.dtype)])
    fields = (t_start, dts, *r_start, *v_plus, *r_end)
    finite = jnp.isfinite(q_min) & jnp.isfinite(curve)

    def one_round(j, ok):
        idx = lax.dynamic_slice_in_dim(order, j * batch, batch)
        g = [jnp.take(f, idx, mode="clip") for f in fields]  # fillers repeat the last arc; dropped
        ang = arc_fov_max(dyn, g[0], g[1], g[2:5], g[5:8], g[8:11], axis, samples, compact=True)[0]
        return ok.at[idx].set(ang <= limit, mode="drop")

    return lax.fori_loop(0, rounds, one_round, ~has | (finite & sure))
