"""The sensor field of view (paper eq. 12-13, MODEL.md section 6): the line-of-sight angle to
the approach axis and its continuous maximum along each coasting arc."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from ._fov_humps import _two_humps, _two_humps_loop
from ._fov_polish import _cos, _dot, _polish_times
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


def _refined_humps(
    dyn, t_start, dts, r_start, v_plus, axis, *, samples, newton_steps, compact=False, finish=True, floor=None,
    differentiable=True, with_cos=True,
):  # fmt: skip
    """The sampled cosines (M, S) of each arc (None without ``with_cos``: then the search is
    a program of its own, :func:`_sampled_humps`) and its two best local maxima of the angle,
    polished by Newton steps: [(x, y, z) components of hump 1, of hump 2] (see
    :func:`arc_fov_max`), their sample indices (k1, k2), and the refined times (M, 2) [s
    from the arc's start]. ``compact`` runs the search and the Newton steps as loops (same
    numbers, a much smaller program). ``finish``: humps that may be the arc's maximum are
    finished where the Newton steps left them short (:func:`_finish_humps`), against
    ``floor`` (M,), cos(angle) at the arcs' ends (default: their samples; a caller that has
    the end points passes it: XLA's CPU code recomputed all the samples for those slices,
    doubling the search's cost). ``differentiable`` off: the humps are the polish's own
    undifferentiated points (see :func:`_polish_humps`)."""
    if with_cos:
        re, safe, at_target = _sampled(dyn, t_start, dts, r_start, v_plus, axis=axis, samples=samples)
        cos = (re + at_target) / jnp.sqrt(safe)
        # The search only picks times; it is not differentiated.
        ks = _search_humps(lax.stop_gradient(_cos_abs_cos(re, safe, at_target)), compact)
        # The ends' samples are the arc's exact end points: the floor a hump must beat.
        ends = jnp.minimum(cos[:, 0], cos[:, -1])
    else:
        cos = None
        arcs = lax.stop_gradient((dyn, t_start, dts, tuple(r_start), tuple(v_plus), axis))
        ks, ends = _sampled_humps(arcs, samples=samples, compact=compact)
    h = lax.stop_gradient(dts) / (samples - 1)
    # Both humps at once, as a trailing axis of 2: one copy of the polish in the program.
    x1 = jnp.stack(ks, axis=-1) * h[:, None]
    if finish and floor is None:
        floor = ends
    humps, t = _polish_humps(
        dyn, t_start, r_start, v_plus, axis, x1, h=h, samples=samples, newton_steps=newton_steps, compact=compact,
        floor=lax.stop_gradient(floor) if finish else None, differentiable=differentiable,
    )  # fmt: skip
    return cos, ks, humps, t


def _search_humps(q, compact):
    # The two best local maxima's sample indices of cos|cos| samples q (M, S).
    return _two_humps_loop(q) if compact else _two_humps(q)


@functools.partial(jax.jit, static_argnames=("samples", "compact"))
def _sampled_humps(arcs, *, samples, compact):
    # _refined_humps' search where its sampled cosines are not wanted: a program of its own
    # inside the caller's (as _polish_times), traced once rather than by each derivative
    # pass. The hump indices (k1, k2) and the smaller cos(angle) of each arc's end samples.
    dyn, t_start, dts, r_start, v_plus, axis = arcs
    re, safe, at_target = _sampled(dyn, t_start, dts, r_start, v_plus, axis=axis, samples=samples)
    cos = (re + at_target) / jnp.sqrt(safe)
    return _search_humps(_cos_abs_cos(re, safe, at_target), compact), jnp.minimum(cos[:, 0], cos[:, -1])


def _polish_humps(
    dyn, t_start, r_start, v_plus, axis, x1, *, h, samples, newton_steps, compact, floor=None, differentiable=True
):
    """Newton steps on d cos(angle)/dt = 0 from the times x1 (M, 2) [s from each arc's start],
    each clipped to x1 +- h (and to the arc); the points reached, as two (x, y, z) component
    tuples (differentiable in the arc's start state, the times held fixed), and the times.

    ``floor``: optional (M,) cos(angle) at each arc's ends (the smaller); then each hump that
    may be the arc's maximum (its cos not above the floor by more than
    :data:`glideslope_jax._fov_finish.FINISH_MARGIN`) is checked, and finished by
    :func:`_finish_humps` where the Newton steps left it short.
    None for a line search's trial points, which the accepted point's full evaluation judges
    again, and for the Newton stage's own iterates (the Plans a planner reports are finished
    afterwards, :func:`glideslope_jax._fov_reported.finished_plan`).

    ``differentiable`` off: the points are the polish's own, with no derivative in the arc's
    start state (a fifth of the polish's program: for maxima that are only reported)."""
    linear = differentiable and getattr(dyn, "time_invariant", False)
    mode = "points" if not differentiable else "cols" if linear else "times"
    arcs = lax.stop_gradient((dyn, t_start, tuple(r_start), tuple(v_plus), (axis[0], axis[1], axis[2])))
    x1, h, floor = lax.stop_gradient((x1, h, floor))
    t, out = _polish_times(arcs, x1, h, floor, samples=samples, newton_steps=newton_steps, compact=compact, mode=mode)
    if not differentiable:
        return [tuple(c[:, j] for c in out) for j in range(2)], t
    # The refined point, differentiable in the arc's start state (t held fixed).
    # fbroadcast: reverse mode sums the two humps' cotangents in a fixed order (a plain
    # broadcast's transpose is a reduction whose rounding follows the batch shape).
    spread = lambda v: fbroadcast(v, 2, 1)  # noqa: E731
    r_s, v_s = tuple(map(spread, tuple(r_start))), tuple(map(spread, tuple(v_plus)))
    if linear:
        pts = _linear_point(out, (*r_s, *v_s))
    else:
        ref1 = dyn.phase(spread(t_start), x1, r_s, v_s)
        pts = dyn.state_near(spread(t_start), t, x1, ref1, r_s, v_s)[0]
    humps = [tuple(c[:, j] for c in pts) for j in range(2)]
    return humps, t


def _linear_point(cols, state):
    """The position of arcs with start ``state`` (six components) from the transition's
    columns (:func:`glideslope_jax._fov_polish._linear_cols`, computed once without
    derivatives): their product with the state, summed in a fixed order. Computed inside the
    derivative passes instead, XLA's CPU code recomputed that block for each seed direction
    of the Newton stage's Hessian and for each component, a fifth of an iteration's time."""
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


def arc_fov_humps_hinted(
    dyn,
    t_start,
    dts,
    r_start,
    v_plus,
    axis,
    *,
    samples,
    newton_steps=3,
    compact=True,
    hint=None,
    finish=True,
    differentiable=True,
):
    """:func:`arc_fov_humps`, and where its humps are: (angles (M, 2) [rad], fractions (M, 2)
    of each arc's duration at the refined humps, in the angles' order; not differentiated).

    ``hint``: fractions from a nearby point (an optimiser's current iterate) instead of the
    sampled search: each hump is polished from there, within a sample spacing, with no
    samples (a line search's trial points; a hump that appears far from both is missed, so
    the caller must judge the point it accepts with the full search).

    ``differentiable`` (static) off: angles without derivatives in the arcs' start states,
    from a smaller program (:func:`_polish_humps`), for points that are only compared (a
    line search's trials).

    ``finish`` (static; the search, not ``hint``): humps that may be the arc's maximum are
    finished where the Newton steps left them short (:func:`_finish_humps`); the Newton
    stage's iterates skip it (the Plans it reports are finished afterwards)."""
    e = (axis[0], axis[1], axis[2])
    h = lax.stop_gradient(dts) / (samples - 1)
    if hint is None:
        _, (k1, k2), humps, t = _refined_humps(
            dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=newton_steps, compact=compact,
            finish=finish, differentiable=differentiable, with_cos=False,
        )  # fmt: skip
        early = k1 <= k2
        order = lambda a: jnp.stack([jnp.where(early, a[0], a[1]), jnp.where(early, a[1], a[0])], axis=-1)  # noqa: E731
    else:
        x1 = jnp.clip(hint, 0.0, 1.0) * lax.stop_gradient(dts)[:, None]
        humps, t = _polish_humps(
            dyn, t_start, r_start, v_plus, axis, x1, h=h, samples=samples, newton_steps=newton_steps, compact=compact,
            differentiable=differentiable,
        )  # fmt: skip
        order = lambda a: jnp.stack(a, axis=-1)  # noqa: E731
    ang = [jnp.arctan2(*_angle_parts(p, e)) for p in humps]
    dt_safe = jnp.where(dts > 0, lax.stop_gradient(dts), 1.0)[:, None]
    frac = lax.stop_gradient(t) / dt_safe
    return order(ang), order([frac[:, 0], frac[:, 1]])


def arc_fov_max(
    dyn, t_start, dts, r_start, v_plus, r_end, axis, samples, newton_steps=3, compact=False, *, finish=True
):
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
        finish: (static) finish the humps that the Newton steps left short of their maximum
            (:func:`_finish_humps`): within 1e-6 deg of the continuous maximum on every arc.
            Off, a sharp hump can be reported low (benchmarks/fov_polish_accuracy.py: up to
            10 deg below 90 deg); only for a search's many candidates whose reported Plan is
            finished afterwards (:func:`glideslope_jax._fov_reported.finished_plan`).

    Returns:
        (M,) max angle [rad], and (M, samples) the sampled angles [rad] to first order about
        each arc's maximum (exact there, below it elsewhere), for smooth maxima.
    """
    e = (axis[0], axis[1], axis[2])
    floor = None
    if finish:
        floor = jnp.minimum(_cos(lax.stop_gradient(tuple(r_start)), e), _cos(lax.stop_gradient(tuple(r_end)), e))
    cos, _, cands, _ = _refined_humps(
        dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=newton_steps, compact=compact,
        finish=finish, floor=floor,
    )  # fmt: skip
    cross, along = _angle_parts(_largest(cands + [tuple(r_start), tuple(r_end)], e), e)
    ang = jnp.arctan2(cross, along)
    # Sampled angles for smooth maxima, to first order in cos about the maximum:
    # theta ~ theta* - (cos - cos*) / sin theta*. arccos is concave there, so this never
    # puts a sample above the maximum, and it costs no atan2 per sample.
    spread = lambda x: fbroadcast(x, samples, 1)  # noqa: E731
    nr = jnp.sqrt(jnp.maximum(cross * cross + along * along, 1e-300))
    sin_star = jnp.maximum(cross / nr, 1e-12)
    approx = spread(ang) - (cos - spread(along / nr)) / spread(sin_star)
    return ang, approx


def _largest(cands, e):
    """The point of the largest angle among candidate points (components, each (M,)): the
    smallest cosine, chosen on undifferentiated values. Components throughout: arrays with a
    trailing axis of 3 vectorise poorly."""
    r_max, c_max = cands[0], _cos(lax.stop_gradient(cands[0]), e)
    for c in cands[1:]:
        cc = _cos(lax.stop_gradient(c), e)
        take = cc < c_max
        r_max = tuple(jnp.where(take, a, b) for a, b in zip(c, r_max))
        c_max = jnp.where(take, cc, c_max)
    return r_max


def reported_arc_maxima(dyn, arcs, axis, samples):
    """(M,) each arc's largest line-of-sight angle [rad], finished, as
    :func:`arc_fov_max` (compact) finds it, with no derivatives: for the Plans that are only
    reported (:func:`glideslope_jax._fov_reported.finished_plan`, and :func:`glideslope_jax.evaluate`
    on concrete values), a third smaller program than the differentiable search. ``arcs``:
    ``t_start``, ``dts`` (M,) [s] and ``start``, ``v_plus``, ``end`` ((x, y, z) components,
    each (M,)), as for :func:`arc_fov_max`."""
    args = (dyn, arcs.t_start, arcs.dts, tuple(arcs.start), tuple(arcs.v_plus), tuple(arcs.end), axis)
    dyn, t_start, dts, r_start, v_plus, r_end, axis = lax.stop_gradient(args)
    e = (axis[0], axis[1], axis[2])
    floor = jnp.minimum(_cos(r_start, e), _cos(r_end, e))
    _, _, cands, _ = _refined_humps(
        dyn, t_start, dts, r_start, v_plus, axis, samples=samples, newton_steps=3, compact=True, floor=floor,
        differentiable=False, with_cos=False,
    )  # fmt: skip
    return jnp.arctan2(*_angle_parts(_largest(cands + [r_start, r_end], e), e))
