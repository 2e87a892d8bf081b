"""Evaluation of a plan (MODEL.md sections 5 and 6): impulses, fuel, field of view, gaps."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._eval_checks import _check_times, _is_real, _times_array
from ._failures import describe_singular
from ._fov import arc_fov_max, norm3, reported_arc_maxima
from ._jit import chained, jit
from ._numerics import fsum
from ._profile import profile_base, reachable, solve_beta
from ._profile_table import ProfileTable, profile_table, sigma_at_times
from ._results import RESULTS, GlideslopeError, code_from_flags
from ._scenario import Scenario, brief, check_reachable, dynamics, line, scenario_geometry
from ._timing import _traced, slot_index

FOV_SAMPLES = 32
"""Samples per arc of the field-of-view search before its Newton refinement (the default)."""


class Plan(NamedTuple):
    """An evaluated plan; a pytree, so plans stack under vmap. Angles in degrees.

    Attributes:
        times: (N,) firing times t_m [s].
        positions: (N, 3) impulse points r(t_m) on the ideal line [m].
        v_minus: (N, 3) velocity just before each impulse [m/s] (v_minus[0] = v0).
        v_plus: (N, 3) velocity just after each impulse [m/s] (v_plus[-1] = vT).
        dv: (N, 3) impulse vectors [m/s]. dv_norm: (N,) their sizes [m/s].
        total_dv: () fuel, the sum of the impulse sizes [m/s].
        fov_arc_deg: (N-1,) largest line-of-sight angle to the axis on each arc [deg].
        max_fov_deg: () largest angle over the whole trajectory [deg].
        min_gap: () smallest gap between impulses [s]. largest_dv: () largest impulse [m/s].
        fov_ok, gap_ok, dv_ok: () bool, each constraint met exactly.
        feasible: () bool, all three met and nothing else wrong (result is ``ok``).
        beta: () profile parameter rho_T ln b. b: () the paper's b [1/m].
        result: () int32 code, see :class:`RESULTS` (``ok`` = a feasible plan).
    """

    times: jnp.ndarray
    positions: jnp.ndarray
    v_minus: jnp.ndarray
    v_plus: jnp.ndarray
    dv: jnp.ndarray
    dv_norm: jnp.ndarray
    total_dv: jnp.ndarray
    fov_arc_deg: jnp.ndarray
    max_fov_deg: jnp.ndarray
    min_gap: jnp.ndarray
    largest_dv: jnp.ndarray
    fov_ok: jnp.ndarray
    gap_ok: jnp.ndarray
    dv_ok: jnp.ndarray
    feasible: jnp.ndarray
    beta: jnp.ndarray
    b: jnp.ndarray
    result: jnp.ndarray

    def __repr__(self):
        if isinstance(self.total_dv, jax.core.Tracer) or np.ndim(self.total_dv) != 0:
            return f"Plan(<{np.shape(self.times)} times>)"
        code = RESULTS(int(self.result))
        if code is not RESULTS.ok and code is not RESULTS.infeasible_constraints:
            return f"Plan: status {code.name}, not feasible ({code.message}); its numbers mean nothing"
        feas = "feasible" if bool(self.feasible) else "not feasible"
        lines = [f"Plan: status {code.name} ({feas}), total dv {float(self.total_dv):.6f} m/s"]
        lines.append(f"  beta {float(self.beta):.9g} (b = {float(self.b):.12g})")
        lines.append("     m     t [s]     |dv| [m/s]   dv [m/s]")
        for m, (t, dn, d) in enumerate(zip(np.asarray(self.times), np.asarray(self.dv_norm), np.asarray(self.dv))):
            lines.append(f"  {m:4d} {t:10.3f} {dn:12.6f}   [{d[0]: .5f} {d[1]: .5f} {d[2]: .5f}]")
        mark = lambda ok: "ok" if bool(ok) else "VIOLATED"  # noqa: E731
        lines.append(f"  largest FOV angle {float(self.max_fov_deg):.4f} deg ({mark(self.fov_ok)})")
        lines.append(f"  smallest gap {float(self.min_gap):.3f} s ({mark(self.gap_ok)})")
        lines.append(f"  largest impulse {float(self.largest_dv):.6f} m/s ({mark(self.dv_ok)})")
        return "\n".join(lines)

    __str__ = __repr__


def arc_slots(N, count):
    """A function that maps per-arc arrays (N-1, ...) to what each arc slot computes: the
    arc itself, or for a ghost arc (after the last impulse of a plan with ``count``
    impulses) the last real arc, so a ghost computes finite numbers of a real arc (masked
    out afterwards) and its derivatives stay finite too. The identity when count is None."""
    if count is None:
        return lambda x: x
    src = jnp.minimum(slot_index(N - 1, count), count - 2)
    return lambda x: x[src]


def impulses_on_table(scn: Scenario, times, table: ProfileTable, count=None, *, compact=True, ln=None):
    """The impulse points on the ideal line and the CW-targeted impulses (MODEL.md section 5).

    Returns (x, y, z) component tuples, each (N,): positions [m], v_minus, v_plus, dv [m/s],
    and (N-1,) bool singular arcs. Components, not (N, 3) arrays: arrays with a trailing
    axis of 3 vectorise poorly on a CPU.

    ``count``: optional () traced number of impulses <= N, the rest ghosts
    (:func:`glideslope_jax._timing.ghost_mask`; their times must be the last firing time):
    a ghost sits at rT with v_minus = v_plus = vT, no impulse and no singular arc.
    ``compact``: the profile table's node search as a loop (:func:`sigma_at`). ``ln``: the
    scenario's :func:`glideslope_jax.line`, if already computed.
    """
    N = times.shape[0]
    u, rho_T, _, _ = line(scn) if ln is None else ln
    rho = sigma_at_times(table, times, compact=compact) * rho_T
    if count is None:
        pos = tuple((scn.r0[i] + rho * u[i]).at[-1].set(scn.rT[i]) for i in range(3))
    else:
        at_end = slot_index(N, count) >= count - 1
        pos = tuple(jnp.where(at_end, scn.rT[i], scn.r0[i] + rho * u[i]) for i in range(3))
    arc = arc_slots(N, count)
    start, end = tuple(arc(p[:-1]) for p in pos), tuple(arc(p[1:]) for p in pos)
    t0s, dts = arc(times[:-1]), arc(jnp.diff(times))
    vp_arc, vm_arc, singular = dynamics(scn).target(t0s, dts, start, end)
    v_minus = tuple(jnp.concatenate([scn.v0[i][None], vm_arc[i]]) for i in range(3))
    v_plus = tuple(jnp.concatenate([vp_arc[i], scn.vT[i][None]]) for i in range(3))
    if count is not None:
        v_minus = tuple(jnp.where(slot_index(N, count) >= count, scn.vT[i], v) for i, v in enumerate(v_minus))
        v_plus = tuple(jnp.where(at_end, scn.vT[i], v) for i, v in enumerate(v_plus))
        singular = singular & (slot_index(N - 1, count) < count - 1)
    dv = tuple(a - b for a, b in zip(v_plus, v_minus))
    return pos, v_minus, v_plus, dv, singular


class _Parts(NamedTuple):
    # What an evaluation knows before its field-of-view search (one plan, or stacked).
    times: jnp.ndarray
    pos: tuple
    v_minus: tuple
    v_plus: tuple
    dv: tuple
    dv_norm: jnp.ndarray
    total: jnp.ndarray
    dts: jnp.ndarray
    invalid: jnp.ndarray
    unreachable: jnp.ndarray
    singular: jnp.ndarray


class _Arcs(NamedTuple):
    # The field-of-view search's inputs: each arc's start time, duration and end states.
    t_start: jnp.ndarray
    dts: jnp.ndarray
    start: tuple
    v_plus: tuple
    end: tuple


def _evaluate_parts(scn: Scenario, times, table: ProfileTable, count=None, *, compact=True, geo=None):
    """Impulses, fuel and input flags of one plan, and its arcs for the field-of-view search
    (``geo``: :func:`glideslope_jax._scenario.scenario_geometry`, if already computed)."""
    dtype = jnp.result_type(times, scn.r0)
    times = jnp.asarray(times, dtype)
    N = times.shape[0]
    ln, invalid, unreachable = scenario_geometry(scn) if geo is None else geo
    u, rho_T, rd0, rdT = ln
    dts = jnp.diff(times)
    if count is None:
        invalid |= ~jnp.all(jnp.isfinite(times)) | ~jnp.all(dts > 0) | (times[0] != 0)
    else:
        real_arc = slot_index(N - 1, count) < count - 1
        invalid |= ~jnp.all(jnp.isfinite(times)) | ~jnp.all((dts > 0) | ~real_arc) | (times[0] != 0)
        invalid |= ~jnp.all((dts == 0) | real_arc) | (count < 2) | (count > N)
    # Rows that are already invalid still run through the same arithmetic (batches), with
    # harmless stand-in numbers so nothing downstream divides by zero.
    rho_safe = jnp.where(rho_T > 0, rho_T, 1.0)
    # The plan's own T is its last firing time, which need not be scn.duration.
    unreachable = (unreachable | ~reachable(times[-1], rd0, rdT, rho_safe)) & ~invalid
    pos, v_minus, v_plus, dv, singular = impulses_on_table(scn, times, table, count, compact=compact, ln=ln)
    arc = arc_slots(N, count)
    start, end = tuple(arc(p[:-1]) for p in pos), tuple(arc(p[1:]) for p in pos)
    vp_arc = tuple(arc(v[:-1]) for v in v_plus)
    dv_norm = norm3(dv)
    parts = _Parts(times, pos, v_minus, v_plus, dv, dv_norm, fsum(dv_norm), dts, invalid, unreachable, singular)
    return parts, _Arcs(arc(times[:-1]), arc(dts), start, vp_arc, end)


def _assemble(scn: Scenario, table: ProfileTable, parts: _Parts, fov_arc, theta, count=None, *, ln=None):
    """The Plan of one evaluation from its parts and its arcs' field-of-view maxima [rad]
    (``ln``: the scenario's :func:`glideslope_jax.line`, if already computed)."""
    N = parts.times.shape[0]
    _, rho_T, _, _ = line(scn) if ln is None else ln
    rho_safe = jnp.where(rho_T > 0, rho_T, 1.0)
    dts, dv_norm, total = parts.dts, parts.dv_norm, parts.total
    if count is not None:
        # A ghost arc computed the last real arc's numbers: angles are >= 0, so 0 drops it.
        real_arc = slot_index(N - 1, count) < count - 1
        fov_arc = jnp.where(real_arc, fov_arc, 0.0)
        theta = jnp.where(real_arc[:, None], theta, 0.0)
    max_fov = jnp.max(fov_arc)
    min_gap = jnp.min(dts) if count is None else jnp.min(jnp.where(real_arc, dts, jnp.inf))
    largest = jnp.max(dv_norm)
    fov_ok = max_fov <= 0.5 * scn.fov
    gap_ok = min_gap >= scn.min_gap
    dv_ok = largest <= scn.max_dv
    # An overflowing input shows as a non-finite impulse: an input error, never zero fuel.
    invalid = parts.invalid | ~jnp.isfinite(total) | ~jnp.isfinite(max_fov)
    code = code_from_flags(
        invalid=invalid,
        unreachable=parts.unreachable,
        singular=jnp.any(parts.singular),
        not_converged=False,
        infeasible=~(fov_ok & gap_ok & dv_ok),
    )
    # feasible means a plan that can be flown: every constraint met and nothing else wrong.
    feasible = code == RESULTS.ok
    b = profile_base(table.beta, rho_safe)
    vec = lambda c: jnp.stack(c, axis=-1)  # noqa: E731
    plan = Plan(
        parts.times, vec(parts.pos), vec(parts.v_minus), vec(parts.v_plus), vec(parts.dv), dv_norm, total,
        jnp.degrees(fov_arc), jnp.degrees(max_fov), min_gap, largest, fov_ok, gap_ok, dv_ok, feasible, table.beta, b,
        code,
    )  # fmt: skip
    return plan, theta


def evaluate_on_table(
    scn: Scenario, times, table: ProfileTable, check_root, fov_samples, *, compact=False, count=None, finish=True
):
    """Traceable core of :func:`evaluate`: the Plan and the sampled angles (N-1, fov_samples)
    [rad] that the smoothed constraints of the optimisers need. Never raises.

    ``table`` is the profile of the plan's duration (built once and shared by every candidate
    of a grid or an optimiser run); ``check_root`` (static) checks the table's beta against
    the plan's last firing time (:func:`root_checked`: candidates that share a duration
    share the check). ``compact`` (static) runs the field-of-view search and the profile
    table's node search as loops: the same numbers from a much smaller program, for
    evaluations that compile more than they run.
    ``count``: optional () traced number of impulses <= N; the slots after it are ghosts
    (no impulse, no arc; their times must equal the last firing time, as
    :func:`glideslope_jax.equal_times` and :func:`glideslope_jax.logmap_times` give them):
    one compiled program then evaluates plans of any N up to the slots' number exactly.
    ``finish`` (static; default on): the arcs' maxima finished where the field-of-view
    search's Newton steps leave a sharp hump short (:func:`glideslope_jax.arc_fov_max`). Off
    only for a search's many candidates, whose reported Plan
    :func:`glideslope_jax._fov_reported.finished_plan` finishes.
    """
    parts, arcs = _evaluate_parts(scn, times, table, count, compact=compact)
    return _plan_of_parts(scn, table, parts, arcs, check_root, fov_samples, compact=compact, count=count, finish=finish)


def _plan_of_parts(scn, table, parts, arcs, check_root, fov_samples, *, compact, count=None, finish=True):
    # evaluate_on_table after the impulses: the arcs' field-of-view maxima and the Plan.
    fov_arc, theta = arc_fov_max(
        dynamics(scn), arcs.t_start, arcs.dts, arcs.start, arcs.v_plus, arcs.end, scn.axis, fov_samples,
        compact=compact, finish=finish,
    )  # fmt: skip
    plan, theta = _assemble(scn, table, parts, fov_arc, theta, count)
    if check_root:
        plan = root_checked(plan, scn, table)
    return plan, theta


def root_converged(scn: Scenario, table: ProfileTable, T):
    """() bool: the table's beta gives transfer time T (relative residual 1e-8 in float64,
    1e-4 in float32). One check serves every plan of that duration."""
    _, _, rd0, rdT = line(scn)
    tol = 1e-8 if table.beta.dtype == jnp.float64 else 1e-4
    # The table's own T(beta) (:func:`glideslope_jax.beta_residual`'s quadrature, made once
    # for the table); rates that are not positive have no root (the table stands in others).
    return (jnp.abs(table.T_beta - T) / T <= tol) & (rd0 > 0) & (rdT > 0)


def root_checked(plan: Plan, scn: Scenario, table: ProfileTable, converged=None) -> Plan:
    """The plan with its status ``not_converged`` where the table's beta is not the root for
    its last firing time (``converged``: that check, if already made). A cause nearer the
    input (invalid, unreachable, singular) keeps its code."""
    if converged is None:
        converged = root_converged(scn, table, plan.times[-1])
    soft = (plan.result == RESULTS.ok) | (plan.result == RESULTS.infeasible_constraints)
    code = jnp.where(soft & ~converged, RESULTS.not_converged, plan.result).astype(jnp.int32)
    return plan._replace(result=code, feasible=code == RESULTS.ok)


def plan_table(scn: Scenario, beta, T):
    """The profile table of a scenario's line for beta and duration T [s]; traceable."""
    _, rho_T, rd0, rdT = line(scn)
    rho_safe = jnp.where(rho_T > 0, rho_T, 1.0)
    # Invalid rows get a harmless stand-in profile (their status already says why).
    ok = (rd0 > 0) & (rdT > 0) & jnp.isfinite(beta) & (T > 0)
    return profile_table(
        jnp.where(ok, beta, 0.0), jnp.where(ok, rd0, 1.0), jnp.where(ok, rdT, 1.0), rho_safe, jnp.where(ok, T, 1.0)
    )


def _evaluate(scn: Scenario, times, beta, check_root, fov_samples):
    # Compact: the planner's own exact evaluation (a returned plan re-evaluates to its own
    # numbers), a smaller program, and no slower for evaluate_batch's rows.
    table, parts, arcs = _evaluate_head(scn, times, beta)
    return _plan_of_parts(scn, table, parts, arcs, check_root, fov_samples, compact=True)[0]


def _evaluate_head(scn: Scenario, times, beta):
    # The profile table and the impulses (beta None: solved here for the last firing time).
    times = jnp.asarray(times, jnp.result_type(times, scn.r0))
    if beta is None:
        beta = _beta_on_line(line(scn), times[-1])
    table = plan_table(scn, beta, times[-1])
    return (table, *_evaluate_parts(scn, times, table, compact=True))


def _evaluate_tail(scn: Scenario, table, parts, arcs, check_root, fov_samples, *, count=None):
    # The field-of-view maxima and the Plan where nothing differentiates the maxima: those of
    # the planners' reported Plans, a third fewer operations (also _fov_reported.reported_plan).
    ang = reported_arc_maxima(dynamics(scn), arcs, scn.axis, fov_samples)
    plan = _assemble(scn, table, parts, ang, jnp.zeros((ang.shape[0], 1), ang.dtype), count)[0]
    return root_checked(plan, scn, table) if check_root else plan


_evaluate_jit = jit(_evaluate, fast_compile=True, static_argnums=(3, 4), cache_key=())
_line_host = jit(line)
_evaluate_head_jit = jit(_evaluate_head, fast_compile=True, cache_key=())


@functools.cache
def _evaluate_chain(check_root, fov_samples):
    # evaluate() on concrete values: the table and impulses, then the field-of-view maxima,
    # as two programs compiled together on the first call (_jit.chained: the second traced
    # while XLA compiles the first): 2.01 -> 1.49 s beside the one-program form, fresh
    # processes alternating (benchmarks/first_call_ab.py). Later calls dispatch two programs
    # instead of one (1.4 -> 1.8 ms). The same numbers as _evaluate_jit (which traced calls
    # inline) to rounding: its maxima are the differentiable search's.
    tail = jit(
        lambda s, t, p, a: _evaluate_tail(s, t, p, a, check_root, fov_samples),
        fast_compile=True,
        cache_key=("evaluate_tail", check_root, fov_samples),
    )
    return chained([(_evaluate_head_jit, lambda x, o: x), (tail, lambda x, o: (x[0], *o[0]))])


def scenario_beta(scn: Scenario, T=None):
    """beta for a scenario's duration (or for T [s]), by the jitted Newton; traceable."""
    T = scn.duration if T is None else T
    return (_scenario_beta_on if _traced(scn, T) else _scenario_beta_host)(scn, T)


def _scenario_beta_on(scn, T):
    return _beta_on_line(line(scn), T)


# On concrete values, the line and the root as one program: eagerly the line is a dozen
# operations, each compiled on its first use.
_scenario_beta_host = jit(_scenario_beta_on, fast_compile=True)


def _beta_on_line(ln, T):
    _, rho_T, rd0, rdT = ln
    return solve_beta(T, rd0, rdT, jnp.where(rho_T > 0, rho_T, 1.0))


def evaluate(scn: Scenario, times, beta=None, *, fov_samples=FOV_SAMPLES, throw=True) -> Plan:
    """Evaluate a plan: impulses, fuel and constraints for given firing times.

    Differentiable (and jit/vmap-able) in ``scn``, ``times`` and ``beta``; when called on
    concrete values with ``throw=True`` it raises :class:`GlideslopeError` for a result other
    than ``ok`` or ``infeasible_constraints``.

    Args:
        scn: the scenario. times: (N,) firing times [s], t_0 = 0, strictly increasing; the
            last is the transfer time. beta: () profile parameter; default solved for
            times[-1] (the root's residual is then checked).
        fov_samples: static samples per arc for the field-of-view maximum (refined by Newton
            steps to within 1e-6 deg of the continuous maximum).

    rho(t) comes from the profile table over [0, times[-1]] (:func:`profile_table`), exact
    to about 1e-11 in sigma; there is no step-count knob.

    >>> from glideslope_jax import paper_approach, equal_times
    >>> scn = paper_approach()
    >>> p = evaluate(scn, equal_times(scn.duration, 6))
    >>> round(float(p.total_dv), 4)
    20.5453
    """
    bad_beta = False
    if not _traced(times):
        # Shape and type are checked whatever ``throw`` says: a string or a ragged list has no
        # plan to report a status for.
        times = _times_array(times)
    if beta is not None and not _traced(beta):
        if not _is_real(beta) or np.ndim(beta) != 0:
            raise ValueError(f"beta: must be a number, got {brief(beta)}")
        bad_beta = not np.isfinite(float(beta))
        if throw and bad_beta:
            raise ValueError(f"beta: must be finite, got {float(beta)}")
    if throw and not _traced(times, beta, scn):
        _check_times(times)
    # beta=None: the root is solved inside the evaluation's program (one compile, not two).
    if _traced(scn, times, beta):
        plan = _evaluate_jit(scn, jnp.asarray(times), beta, beta is None, fov_samples)
    else:
        plan = _evaluate_chain(beta is None, fov_samples)(scn, jnp.asarray(times), beta)
    if bad_beta:
        # A NaN beta must not come back as fuel: the plan is invalid input.
        plan = plan._replace(result=jnp.asarray(RESULTS.invalid_input, jnp.int32), feasible=jnp.asarray(False))
    if throw and not _traced(plan.result):
        if RESULTS(int(plan.result)) is RESULTS.unreachable_duration and not _traced(scn):
            # The reachable range in the message, from the line (one small program, only here:
            # eagerly the line is a dozen operations, each compiled on its first use).
            rho_T, rd0, rdT = (float(x) for x in _line_host(scn)[1:])
            check_reachable(float(np.asarray(times)[-1]), rd0, rdT, rho_T)
        if RESULTS(int(plan.result)) is RESULTS.singular_arc:
            raise GlideslopeError(describe_singular(scn, plan))
        raise_for(plan.result, allow_infeasible=True)
    return plan


def raise_for(code, allow_infeasible=False):
    """Raise GlideslopeError for a result code that is a failure (concrete codes only)."""
    r = RESULTS(int(code))
    if r is RESULTS.ok or (allow_infeasible and r is RESULTS.infeasible_constraints):
        return
    raise GlideslopeError(f"{r.name}: {r.message}")
