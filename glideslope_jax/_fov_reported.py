"""Field-of-view maxima that are only read, not differentiated: a grid's verdicts, refined
only where they are decided, and the finished maxima of the Plans a search reports."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ._fov import _cos_abs_cos, _sampled, reported_arc_maxima
from ._plan import Plan, _Arcs, _evaluate_parts, _evaluate_tail, arc_slots
from ._results import RESULTS
from ._scenario import Scenario, dynamics
from ._timing import slot_index


def arc_fov_verdicts(dyn, arcs, axis, *, limit, samples, batch):
    """Whether each arc's largest line-of-sight angle is within ``limit``, decided exactly
    with the fewest refinements: a grid's many arcs, most of them far from the cone's edge.

    The arcs are sampled as in :func:`glideslope_jax.arc_fov_max`. An arc whose sampled
    maximum is above the limit breaks it whatever lies between the samples; one whose sampled
    maximum is below the limit by more than the samples' curvature allows between them (the
    largest second difference of cos|cos| over the arc: eight times the most a smooth maximum
    can rise above its nearest sample) meets it (:func:`arc_fov_classes`). Only the arcs in
    between get the refinement of :func:`glideslope_jax._fov.reported_arc_maxima` (the search
    of :func:`glideslope_jax.arc_fov_max`, compact, without derivatives), gathered ``batch``
    at a time (static, a multiple of ROW_GROUP), as many rounds as there are such arcs
    (:func:`refinement_rounds`). With ``limit`` infinite every arc meets it. Not
    differentiated.

    Args:
        dyn: dynamics. arcs: the arcs' ``t_start``, ``dts`` (M,) [s] and ``start``,
            ``v_plus``, ``end`` ((x, y, z) components, each (M,)), as for
            :func:`glideslope_jax.arc_fov_max`.
        axis: (3,) unit vector. limit: () half-angle [rad] (inf: none). samples, batch:
            static.

    Returns:
        (M,) bool, the arc meets the limit (False where its maximum is not finite).
    """
    ok, need = arc_fov_classes(dyn, arcs, axis, limit=limit, samples=samples)
    fields = lax.stop_gradient((arcs.t_start, arcs.dts, *arcs.start, *arcs.v_plus, *arcs.end))

    def arcs_at(idx):
        g = [jnp.take(f, idx) for f in fields]
        return _Arcs(g[0], g[1], g[2:5], g[5:8], g[8:11])

    return refinement_rounds(dyn, arcs_at, axis, ok, need, limit=limit, samples=samples, batch=batch)[0]


def arc_fov_classes(dyn, arcs, axis, *, limit, samples):
    """The sampled half of :func:`arc_fov_verdicts`: (ok, need), each (M,) bool: the arc meets
    ``limit`` whatever lies between its samples, and the arc must be refined to tell."""
    t_start, dts, r_start, v_plus = arcs.t_start, arcs.dts, arcs.start, arcs.v_plus
    dyn, t_start, dts, r_start, v_plus, axis = lax.stop_gradient(
        (dyn, t_start, dts, tuple(r_start), tuple(v_plus), axis)
    )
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
    finite = jnp.isfinite(q_min) & jnp.isfinite(curve)
    return ~has | (finite & sure), need


def refinement_rounds(dyn, arcs_at, axis, ok, need, *, limit, samples, batch, last_round=None):
    """``ok`` (M,) with each arc that ``need`` marks decided by its refined maximum
    (:func:`glideslope_jax._fov.reported_arc_maxima`, ``batch`` arcs a round): (verdicts (M,),
    the last round's maxima (batch,) [rad], or None).

    ``arcs_at(idx)``: the arcs (:class:`_Arcs`) of flat indices idx (batch,) < M; a round's
    fillers read arc M - 1 and are not written. ``last_round(done) -> idx``: optional, one
    more round after them over arcs chosen from the settled verdicts (a grid's best
    candidate's), whose maxima are returned. Not differentiated."""
    dyn, axis = lax.stop_gradient((dyn, axis))
    M = need.shape[0]
    order = jnp.nonzero(need, size=M, fill_value=M - 1)[0]
    order = jnp.concatenate([order, jnp.full(-(-M // batch) * batch - M, M - 1, order.dtype)])
    count = jnp.sum(need)
    rounds = (count + batch - 1) // batch
    steps = jnp.arange(batch, dtype=order.dtype)

    def one_round(j, carry):
        done, _ = carry
        last = j == rounds  # reached only with last_round
        start = jnp.minimum(j, jnp.maximum(rounds - 1, 0)) * batch
        idx = lax.dynamic_slice_in_dim(order, start, batch)
        if last_round is not None:
            # A cond, not a select: the refinement rounds skip the choice.
            idx = lax.cond(last, lambda d: last_round(d).astype(idx.dtype), lambda d: idx, done)
        ang = reported_arc_maxima(dyn, arcs_at(idx), axis, samples)
        where = jnp.where((start + steps < count) & ~last, idx, M)
        return done.at[where].set(ang <= limit, mode="drop"), ang

    blank = jnp.zeros(batch, arcs_at(order[:batch]).dts.dtype)
    done, ang = lax.fori_loop(0, rounds + int(last_round is not None), one_round, (ok, blank))
    return done, ang if last_round is not None else None


def finished_plan(scn: Scenario, plan: Plan, fov_samples, count=None) -> Plan:
    """A Plan whose arcs' field-of-view maxima were computed unfinished (``finish`` off: a
    search's candidates, the Newton stage's iterates), with them finished and its verdicts
    redone: the numbers :func:`glideslope_jax.evaluate_on_table` gives the same times (to
    rounding), for the few Plans of a search that are reported. Its arcs are searched again as
    :func:`glideslope_jax.evaluate_on_table` searches them, now finished
    (:func:`reported_arc_maxima`); the rest of the Plan is kept. Finishing only raises an
    arc's maximum (a hump never ends lower than the Newton steps left it), so a verdict can
    only turn from inside the cone to outside it. Plans (C,) are done one by one (vmapped).
    """
    if plan.total_dv.ndim:
        return jax.vmap(lambda p: finished_plan(scn, p, fov_samples, count))(plan)
    N = plan.times.shape[0]
    arc = arc_slots(N, count)
    comp = lambda a: tuple(arc(a[:, i]) for i in range(3))  # noqa: E731
    start, v, end = comp(plan.positions[:-1]), comp(plan.v_plus[:-1]), comp(plan.positions[1:])
    t_start, dts = arc(plan.times[:-1]), arc(jnp.diff(plan.times))
    ang = reported_arc_maxima(dynamics(scn), _Arcs(t_start, dts, start, v, end), scn.axis, fov_samples)
    if count is not None:
        # Ghost arcs report 0, as in _assemble.
        ang = jnp.where(slot_index(N - 1, count) < count - 1, ang, 0.0)
    arc_deg = jnp.maximum(plan.fov_arc_deg, jnp.degrees(ang))
    # Judged in radians, as _assemble judges it.
    fov_ok = plan.fov_ok & (jnp.max(ang) <= 0.5 * scn.fov)
    code = jnp.where((plan.result == RESULTS.ok) & ~fov_ok, RESULTS.infeasible_constraints, plan.result)
    return plan._replace(
        fov_arc_deg=arc_deg, max_fov_deg=jnp.max(arc_deg), fov_ok=fov_ok, feasible=code == RESULTS.ok,
        result=code.astype(plan.result.dtype),
    )  # fmt: skip


def reported_plan(scn: Scenario, times, table, check_root, fov_samples, count=None) -> Plan:
    """The Plan of firing times (N,) [s] as a solver reports it: that of
    :func:`glideslope_jax.evaluate_on_table` (compact, finished), its arcs' maxima from
    :func:`glideslope_jax._fov.reported_arc_maxima`, as :func:`glideslope_jax.evaluate` on
    concrete values has them: the same numbers to rounding from a smaller program. The fuel
    and impulses stay differentiable; the maxima are not."""
    parts, arcs = _evaluate_parts(scn, times, table, count)
    return _evaluate_tail(scn, table, parts, arcs, check_root, fov_samples, count=count)
