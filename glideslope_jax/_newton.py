"""Primal-dual interior-point Newton refinement of the firing times (the paper's case 3).

The time optimisation has N - 2 unknowns and about 5N constraints, so it is solved with
Newton steps on the perturbed KKT conditions, with the Hessian of the Lagrangian from JAX
(forward over reverse; N - 2 passes, three from N = 8 on by the band structure), instead
of thousands of first-order steps. The field-of-view humps' second derivatives hold each
hump's time fixed (:mod:`._time_constraints`); every other term is exact.
Every iterate is strictly inside every constraint (the line search rejects any step that
leaves them), so the best iterate is an exactly feasible plan, and the multipliers at the
optimum say what each constraint costs in fuel.

The constraints are in :mod:`._time_constraints`, the generic method in :mod:`._interior`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._fov_reported import finished_plan, reported_plan
from ._jit import jit
from ._newton_problem import _problem, newton_problem
from ._numerics import tree_where
from ._plan import (
    FOV_SAMPLES,
    Plan,
    plan_table,
    raise_for,
    root_checked,
    root_converged,
    scenario_beta,
)
from ._results import RESULTS
from ._scenario import Scenario, check_reachable, line
from ._time_constraints import ghost_constraints
from ._timing import check_times


class NewtonConfig(NamedTuple):
    """Settings of the interior-point solver.

    Attributes:
        max_iter: static cap on Newton iterations (per start).
        line_search: static number of trial steps, evaluated at once: 1, 1/2, 1/4, 1/8, 1/16,
            then coarser, of the step to the linearised constraints' boundary (at most 1).
        starts: static number of starts (see :func:`glideslope_jax.plan`).
        mu0: first barrier weight (relative to the start's fuel). tol: KKT residual at which
            a start stops (scaled: fuel relative to the start's, times relative to T).
        spread: log-normal spread of the random starts.
    """

    max_iter: int = 40
    line_search: int = 4
    starts: int = 8
    mu0: float = 1e-3
    tol: float = 1e-8
    spread: float = 0.3

    def static(self):
        return self.max_iter, self.line_search, self.starts

    def traced(self, dtype):
        return tuple(jnp.asarray(v, dtype) for v in (self.mu0, self.tol, self.spread))


class Multipliers(NamedTuple):
    """Lagrange multipliers at an optimum: the fuel each constraint costs.

    Attributes:
        fov: (N-1,) m/s per degree of field of view, per arc (its humps and its end point).
        gap: (N-1,) m/s per second of minimum gap, per gap.
        dv: (N,) m/s per m/s of impulse limit, per impulse.

    Each is d(optimal fuel) / d(bound) for that constraint alone (a tighter bound costs this
    much more fuel to first order); zero for an inactive constraint. ``fov`` has the sign of
    tightening the half-angle limit: relaxing the cone by 1 deg saves ``fov.sum()`` m/s.
    """

    fov: jnp.ndarray
    gap: jnp.ndarray
    dv: jnp.ndarray


class NewtonResult(NamedTuple):
    """Result of :func:`newton_times`.

    Attributes:
        plan: the returned plan (exactly evaluated); never worse than ``start_plan`` when the
            start was feasible.
        start_plan: the plan of the first start.
        params: (N-2,) interior times [s].
        improved: () bool, the solver found a feasible plan better than its start.
        converged: () bool, the winning start met the KKT tolerance.
        iterations: () Newton iterations of the winning start.
        kkt_residual: () scaled KKT residual there (stationarity and complementarity).
        multipliers: :class:`Multipliers` at the returned plan (NaN if the start won).
        active_fov, active_gap, active_dv: bool masks of the active constraints.
        result: () int32 code (``ok``; ``infeasible_constraints`` without a feasible start).
        duration_multipliers: (2,) m/s per s of the duration bounds (T_min, T_max) of a
            free-duration solve (:func:`newton_times` with ``duration_bounds``): raising
            T_min by 1 s costs ``[0]``, lowering T_max by 1 s costs ``[1]`` (objective units:
            fuel + time_weight * T); None for a fixed duration.
        start_iterations: (K,) int32 Newton iterations each start ran before it stopped
            (converged, stalled or at the cap; ``benchmarks/newton_lanes.py`` reads them).
    """

    plan: Plan
    start_plan: Plan
    params: jnp.ndarray
    improved: jnp.ndarray
    converged: jnp.ndarray
    iterations: jnp.ndarray
    kkt_residual: jnp.ndarray
    multipliers: Multipliers
    active_fov: jnp.ndarray
    active_gap: jnp.ndarray
    active_dv: jnp.ndarray
    result: jnp.ndarray
    duration_multipliers: jnp.ndarray | None = None
    start_iterations: jnp.ndarray | None = None

    def __repr__(self):
        if isinstance(self.iterations, jax.core.Tracer) or np.ndim(self.iterations) != 0:
            return f"NewtonResult(<{np.shape(self.params)} interior times>)"
        m = self.multipliers
        lines = [repr(self.plan), f"  Newton: {self.stop_reason}"]
        if np.all(np.isfinite(np.asarray(m.fov))):
            lines.append("  what the constraints cost (Lagrange multipliers; d fuel / d bound):")
            lines.append(f"    field of view {float(np.sum(m.fov)):.6g} m/s per deg of half-angle (by arc: "
                         + " ".join(f"{v:.3g}" for v in np.asarray(m.fov)) + ")")  # fmt: skip
            lines.append(f"    minimum gap {float(np.sum(m.gap)):.6g} m/s per s (by gap: "
                         + " ".join(f"{v:.3g}" for v in np.asarray(m.gap)) + ")")  # fmt: skip
            lines.append(f"    impulse limit {float(np.sum(m.dv)):.6g} m/s per m/s")
            if self.duration_multipliers is not None:
                d = np.asarray(self.duration_multipliers)
                lines.append(f"    duration bounds {d[0]:.6g} (T_min), {d[1]:.6g} (T_max) m/s per s")
            act = [f"FOV arc {i}" for i in np.flatnonzero(self.active_fov)]
            act += [f"gap {i}" for i in np.flatnonzero(self.active_gap)]
            act += [f"impulse {i}" for i in np.flatnonzero(self.active_dv)]
            lines.append("    active: " + (", ".join(act) if act else "none"))
        return "\n".join(lines)

    __str__ = __repr__

    @property
    def stop_reason(self) -> str:
        """Why the solver stopped, in words (concrete results only)."""
        if bool(self.converged):
            return f"converged: KKT residual {float(self.kkt_residual):.1e} after {int(self.iterations)} Newton steps"
        if not bool(self.improved):
            return "no start improved on the given plan; the start was returned"
        return f"iteration cap or line search stall, KKT residual {float(self.kkt_residual):.1e}"


def _newton_core(
    scn, table, starts_times, N, cfg_static, cfg_traced, *, fov_samples, c_shift=None, start_plan=None, count=None,
    free=None, finish=True, runs=None,
):  # fmt: skip
    """Traceable: the interior-point solver from each row of ``starts_times`` (K, N) [s]
    (vmapped), the best exactly feasible result. Row 0 is the start the result is judged
    against; ``start_plan`` is its exact Plan if the caller has it (else it is evaluated
    here). ``c_shift`` (m,) tightens each constraint by that much (sensitivity tests).
    ``count``: optional () traced number of impulses <= N (ghost slots at T, see
    :func:`glideslope_jax.evaluate_on_table`); the ghosts' times are held fixed.

    ``free``: optional (T_min, T_max, time_weight), traced: T is a variable too (each start's
    own last time is its start), the objective fuel + time_weight * T, T_min <= T <= T_max
    two more constraints; each trial builds its own profile table (beta by the root's
    implicit derivative), so this is for single scenarios, not batches.

    ``finish`` (static): the kept winner's field-of-view maxima finished
    (:func:`glideslope_jax._fov_reported.finished_plan`); off for a caller that finishes the Plans it
    reports itself (the pipeline, once for all its stages' Plans), and then the returned
    ``plan`` and ``start_plan`` may be unfinished where ``start_plan`` is given.

    ``runs``: the solver's final states of these starts if already run (a batch's starts run
    by :func:`glideslope_jax._lane_pool.pooled_starts`, a program of their own, from
    :func:`newton_problem`'s data); else they are run here."""
    m_fov = 3 * N - 4
    row, x0s, solver = newton_problem(
        scn, table, starts_times, N, cfg_static, cfg_traced, fov_samples=fov_samples, c_shift=c_shift,
        start_plan=start_plan, count=count, free=free,
    )  # fmt: skip
    keep_plans = solver.keep_plans
    T_ref = scn.duration
    _, times_of, table_of, _ = _problem(row, N, fov_samples, keep_plans)
    if runs is None:
        runs = solver.run(row, x0s)
    k = jnp.argmin(runs.best_f)
    found = jnp.isfinite(runs.best_f[k])
    # Otherwise the winner (and the start, unless given) is evaluated exactly here: default
    # sampling, the beta root checked; compact, since it runs once.
    win = jnp.where(found, times_of(runs.best_x[k]), starts_times[0])

    def exact_one(t):
        tab = table_of(t[-1])
        return reported_plan(scn, t, tab, True, FOV_SAMPLES, count)

    exact = jax.vmap(exact_one)
    if keep_plans:
        # The winner's Plan from its own full evaluation; its root check for T_ref, where
        # every plan of a fixed duration ends.
        best = jax.tree_util.tree_map(lambda x: x[k], runs.best_keep)
        if finish:
            best = finished_plan(scn, best, FOV_SAMPLES, count)
        plan = tree_where(found, root_checked(best, scn, table, root_converged(scn, table, T_ref)), start_plan)
    elif start_plan is None:
        both = exact(jnp.stack([starts_times[0], win]))
        start_plan = jax.tree_util.tree_map(lambda x: x[0], both)
        plan = jax.tree_util.tree_map(lambda x: x[1], both)
    else:
        plan = jax.tree_util.tree_map(lambda x: x[0], exact(win[None]))
    w = 0.0 if free is None else free[2]
    start_fuel = jnp.where(start_plan.feasible, start_plan.total_dv + w * start_plan.times[-1], jnp.inf)
    improved = found & plan.feasible & (plan.total_dv + w * plan.times[-1] < start_fuel)
    keep_start = ~improved & start_plan.feasible
    plan = tree_where(keep_start, start_plan, plan)
    lam, c = runs.best_lam[k], runs.best_c[k]
    T_win = T_ref if free is None else plan.times[-1]
    if free is not None:
        lam_T, lam, c = lam[-2:], lam[:-2], c[:-2]
    if count is not None:
        # A ghost's constant constraint keeps a multiplier of about mu: it costs nothing.
        ghost_c = jnp.concatenate(ghost_constraints(N, count))
        lam, c = jnp.where(ghost_c, 0.0, lam), jnp.where(ghost_c, 1.0, c)
    lf, lg, ld = lam[:m_fov], lam[m_fov : m_fov + N - 1], lam[m_fov + N - 1 :]
    zero1 = jnp.zeros(1, lam.dtype)
    # Per arc: its two humps and its end point (the last arc ends at rT, a constant).
    fov = lf[0 : 2 * (N - 1) : 2] + lf[1 : 2 * (N - 1) : 2] + jnp.concatenate([lf[2 * (N - 1) :], zero1])
    nan = jnp.where(keep_start | ~found, jnp.nan, 1.0)
    mult = Multipliers(fov * nan, lg / T_win * nan, ld * nan)
    # Active: the multiplier outweighs the slack (at a KKT point lam c = mu, so the two
    # split at sqrt(mu); a constant constraint has no multiplier to speak of).
    act = (lam > c) & ~keep_start & found
    af, ag, ad = act[:m_fov], act[m_fov : m_fov + N - 1], act[m_fov + N - 1 :]
    af = af[0 : 2 * (N - 1) : 2] | af[1 : 2 * (N - 1) : 2] | jnp.concatenate([af[2 * (N - 1) :], zero1 > 0])
    ok = plan.result == RESULTS.ok
    code = jnp.where(
        ok, RESULTS.ok, jnp.where(start_plan.result == RESULTS.ok, RESULTS.infeasible_constraints, start_plan.result)
    )
    return NewtonResult(
        plan, start_plan, plan.times[1:-1], improved, runs.converged[k] & improved, runs.it[k],
        runs.best_kkt[k], mult, af, ag, ad, code.astype(jnp.int32), None if free is None else lam_T / T_ref * nan,
        runs.it,
    )  # fmt: skip


@functools.partial(jit, fast_compile=True, static_argnums=(3, 4), static_argnames=("fov_samples",), cache_key=())
def _newton_jit(scn, beta, starts_times, N, cfg_static, cfg_traced, *, fov_samples, c_shift, free=None):
    table = plan_table(scn, beta, scn.duration)
    return _newton_core(
        scn, table, starts_times, N, cfg_static, cfg_traced, fov_samples=fov_samples, c_shift=c_shift, free=free
    )


def newton_times(
    scn: Scenario,
    times0,
    *,
    more_starts=None,
    config: NewtonConfig | None = None,
    fov_samples: int = FOV_SAMPLES,
    duration_bounds=None,
    time_weight: float = 0.0,
    throw: bool = True,
) -> NewtonResult:
    """Optimise the interior firing times by interior-point Newton steps (JAX's Hessian).

    Minimises the fuel over the N - 2 interior times at fixed T under the field-of-view,
    minimum-gap and impulse constraints (module docstring), from ``times0`` and any
    ``more_starts`` at once (vmap); returns the best exactly feasible plan, never worse than
    ``times0``, with the Lagrange multipliers of every constraint.

    Args:
        scn: scenario. times0: (N,) start times [s], 0 first, scn.duration last; it should
            meet every constraint strictly (starts that do not are skipped).
        more_starts: optional (K, N) further start times [s].
        config: :class:`NewtonConfig`. fov_samples: static samples per arc in the search.
        duration_bounds: optional (T_min, T_max) [s]: the duration is a variable too (each
            start's last time is where it starts; traced, so new bounds do not recompile),
            and the objective is fuel + ``time_weight`` * T [m/s; time_weight in m/s per s].
            The returned plan's last time is its duration; ``duration_multipliers`` says
            what each bound costs. beta follows T through the root's implicit derivative.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach, logmap_times
    >>> scn = paper_approach()
    >>> r = newton_times(scn, logmap_times(scn.duration, 6, 8.6, 1.3))
    >>> round(float(r.plan.total_dv), 4), bool(r.converged)
    (17.616, True)
    """
    cfg = NewtonConfig() if config is None else config
    times0 = jnp.asarray(times0, jnp.result_type(float))
    N = int(times0.shape[0])
    if throw:
        check_times(times0, "times0", min_count=3)
    starts = times0[None]
    if more_starts is not None:
        starts = jnp.concatenate([starts, jnp.asarray(more_starts, times0.dtype).reshape(-1, N)])
    if throw and not np.all(np.diff(np.asarray(starts), axis=1) > 0):
        raise ValueError("times0: must be strictly increasing")
    free, extra = None, 0
    if duration_bounds is not None:
        free = _duration_bounds(scn, starts, duration_bounds, time_weight, times0.dtype, throw)
        extra = 2
    beta = scenario_beta(scn)
    res = _newton_jit(
        scn, beta, starts, N, cfg.static(), cfg.traced(times0.dtype), fov_samples=fov_samples,
        c_shift=jnp.zeros(5 * N - 5 + extra, times0.dtype), free=free,
    )  # fmt: skip
    if throw:
        raise_for(res.result)
    return res


def _duration_bounds(scn, starts, bounds, time_weight, dtype, throw):
    """(T_min, T_max, time_weight) as traced arrays, checked: 0 < T_min < T_max, both
    reachable by the profile (:func:`check_reachable`), every start's duration inside."""
    try:
        lo, hi = (float(v) for v in bounds)
        w = float(time_weight)
    except (TypeError, ValueError):
        raise ValueError(f"duration_bounds: need two numbers (T_min, T_max) [s], got {bounds!r}") from None
    if throw:
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            raise ValueError(f"duration_bounds: need 0 < T_min < T_max, finite, got ({lo}, {hi})")
        if not np.isfinite(w):
            raise ValueError(f"time_weight: must be finite, got {w}")
        rho_T, rd0, rdT = (float(v) for v in line(scn)[1:])
        for name, T in (("T_min", lo), ("T_max", hi)):
            try:
                check_reachable(T, rd0, rdT, rho_T)
            except ValueError as err:
                raise ValueError(f"duration_bounds: {name} = {T:.6g} s: {err}") from None
        T0 = np.asarray(starts)[:, -1]
        if not np.all((T0 > lo) & (T0 < hi)):
            raise ValueError(
                f"duration_bounds: every start's duration (its last time) must lie strictly inside ({lo}, {hi})"
            )
    return tuple(jnp.asarray(v, dtype) for v in (lo, hi, w))
