"""Gradient refinement with optax under penalty-smoothed constraints.

Two refiners share one machinery: :func:`refine_logmap` (here) moves (a, n) of the
log-mapping, and :func:`optimize_times` (:mod:`._optimize`) moves the interior firing times
themselves (the paper's case 3, which it solved with a genetic algorithm). Both minimise fuel + mu * penalty with mu growing over
the run (penalty continuation), track the best iterate that passes the *exact* constraint
check of :func:`glideslope_jax.evaluate`, and never return worse than their start.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import lax

from ._fov_reported import reported_plan
from ._jit import jit
from ._numerics import fsum
from ._plan import FOV_SAMPLES, Plan, evaluate_on_table, plan_table, raise_for, scenario_beta
from ._profile import is_approach
from ._results import RESULTS
from ._scenario import Scenario, line
from ._timing import logmap_n_bound, logmap_times

FOV_SHARPNESS = (10.0, 1000.0)
"""Sharpness of the log-sum-exp maximum of the field-of-view angle [1/deg], at the start and
the end of a run (it grows geometrically with the penalty weight)."""


def smooth_max(x, sharpness, axis=-1):
    """Log-sum-exp maximum: max(x) <= smooth_max(x) <= max(x) + log(count)/sharpness."""
    m = lax.stop_gradient(jnp.max(x, axis=axis, keepdims=True))
    return jnp.squeeze(m, axis) + jnp.log(fsum(jnp.exp(sharpness * (x - m)), axis=axis)) / sharpness


def constraint_penalty(scn: Scenario, plan: Plan, theta, sharpness=FOV_SHARPNESS[1]):
    """Smooth penalty of the three constraints (MODEL.md section 6), zero inside them.

    Squared hinge of: the log-sum-exp maximum of the field-of-view angle over every arc sample
    ``theta`` (N-1, S) [rad] and every arc's refined maximum [deg], each impulse above max_dv
    [m/s], and each gap below min_gap [per 100 s]. The samples keep the maximum smooth where
    it moves between arcs, between an arc's ends and its interior, or between two humps of
    one arc; the refined maxima make it bound the true maximum from above, so a zero penalty
    leaves a small margin on the field of view rather than a violation.
    """
    ang = jnp.concatenate([jnp.degrees(theta).ravel(), plan.fov_arc_deg])
    lim = jnp.degrees(0.5 * scn.fov)
    p_fov = jax.nn.relu(smooth_max(ang, sharpness) - lim) ** 2
    p_dv = fsum(jax.nn.relu(plan.dv_norm - scn.max_dv) ** 2)
    p_gap = fsum(jax.nn.relu((scn.min_gap - jnp.diff(plan.times)) / 100.0) ** 2)
    return p_fov + p_dv + p_gap


class RefineState(NamedTuple):
    """optax optimiser state of one run, plus the best exactly-feasible iterate so far."""

    params: jnp.ndarray
    opt_state: optax.OptState
    best_params: jnp.ndarray
    best_fuel: jnp.ndarray
    step: jnp.ndarray


class RefineResult(NamedTuple):
    """Result of :func:`refine_logmap` or :func:`optimize_times`.

    Attributes:
        plan: the returned plan (exactly checked); its fuel is never above ``start_plan``'s
            when the start was feasible.
        start_plan: the plan the run started from (the best start, for several starts).
        params: () a and n (refine_logmap: shape (2,)), or the interior times (N-2,) [s]
            (optimize_times; with a free duration the last entry is T).
        improved: () bool, the run found a feasible plan better than its start.
        converged: () bool, the best fuel changed by less than 1e-6 relative over the last
            quarter of the run and the final penalty is below 1e-6.
        iterations: () optimiser steps taken (per start).
        final_penalty: () smoothed-constraint penalty at the last iterate.
        history_fuel, history_penalty: (steps,) fuel [m/s] and penalty at every step
            (of the start that won).
        grads_finite: () bool, every gradient of every start and step was finite.
        result: () int32 code (``ok``, ``infeasible_constraints`` if nothing feasible was
            found, or the start's failure).
    """

    plan: Plan
    start_plan: Plan
    params: jnp.ndarray
    improved: jnp.ndarray
    converged: jnp.ndarray
    iterations: jnp.ndarray
    final_penalty: jnp.ndarray
    history_fuel: jnp.ndarray
    history_penalty: jnp.ndarray
    grads_finite: jnp.ndarray
    result: jnp.ndarray

    @property
    def stop_reason(self) -> str:
        """Why the run stopped, in words (concrete results only)."""
        if int(self.iterations) == 0:
            return "skipped by the configuration (no steps); the start was returned"
        if not bool(self.grads_finite):
            return "a gradient was not finite; the best finite iterate was kept"
        if bool(self.converged):
            return "converged: the best feasible fuel stopped improving and the penalty vanished"
        if not bool(self.improved):
            return "iteration cap reached without a feasible improvement; the start was returned"
        return "iteration cap reached while still improving"


class _RunOutcome(NamedTuple):
    # What one penalty-continuation run leaves for its result (RefineResult's fields).
    best_params: jnp.ndarray
    best_fuel: jnp.ndarray
    converged: jnp.ndarray
    final_penalty: jnp.ndarray
    history_fuel: jnp.ndarray
    history_penalty: jnp.ndarray
    grads_finite: jnp.ndarray
    iterations: jnp.ndarray


def _run(loss_and_aux, params0, start_fuel, steps, lr, project=lambda p: p):
    """One penalty-continuation run: a lax.scan of jitted optax steps. Traceable, vmappable.

    ``project`` maps the parameters back onto their feasible set after every step (projected
    Adam), so a bound such as the minimum gap can be met with equality.
    """
    sched = optax.cosine_decay_schedule(lr, steps, alpha=0.05)
    opt = optax.adam(sched)
    grad_fn = jax.value_and_grad(loss_and_aux, has_aux=True)
    # mu grows geometrically from 1 to 1e5 and the smooth maximum sharpens over the first 80%
    # of the run, then both hold: early steps see a smooth landscape, late ones the true one.
    ramp = jnp.minimum(jnp.arange(steps, dtype=jnp.result_type(float)) / (0.8 * steps), 1.0)
    mus = 10.0 ** (5.0 * ramp)
    s0, s1 = FOV_SHARPNESS
    sharp = s0 * (s1 / s0) ** ramp
    sched_in = jnp.stack([mus, sharp], axis=-1)

    def step(state: RefineState, ms):
        (_, (fuel, pen, feasible)), g = grad_fn(state.params, ms)
        finite = jnp.all(jnp.isfinite(g))
        better = feasible & (fuel < state.best_fuel)
        best_p = jnp.where(better, state.params, state.best_params)
        best_f = jnp.where(better, fuel, state.best_fuel)
        g = jnp.where(finite, g, 0.0)
        # Clip to unit norm (as optax.clip_by_global_norm, with a fixed-order sum).
        gn = jnp.sqrt(fsum(g * g))
        g = g * jnp.minimum(1.0, 1.0 / jnp.maximum(gn, 1e-300))
        # optax's Adam mixes its int32 step count with floats (bias correction): standard
        # promotion there, whatever the caller's jax_numpy_dtype_promotion (the tests': strict).
        with jax.numpy_dtype_promotion("standard"):
            updates, opt_state = opt.update(g, state.opt_state, state.params)
        params = project(optax.apply_updates(state.params, updates))
        return RefineState(params, opt_state, best_p, best_f, state.step + 1), (fuel, pen, finite, best_f)

    state0 = RefineState(params0, opt.init(params0), params0, start_fuel, jnp.zeros((), jnp.int32))
    state, (fuel_h, pen_h, finite_h, best_h) = lax.scan(step, state0, sched_in)
    # The last iterate has not been checked yet.
    (_, (fuel, pen, feasible)), _ = grad_fn(state.params, sched_in[-1])
    better = feasible & (fuel < state.best_fuel)
    best_p = jnp.where(better, state.params, state.best_params)
    best_f = jnp.where(better, fuel, state.best_fuel)
    q = max(steps // 4, 1)
    ref = best_h[-q]
    stalled = jnp.where(jnp.isfinite(ref), jnp.abs(ref - best_f) <= 1e-6 * jnp.abs(best_f), False)
    converged = stalled & (pen < 1e-6)
    return _RunOutcome(best_p, best_f, converged, pen, fuel_h, pen_h, jnp.all(finite_h), state.step)


# ---------------------------------------------------------------------------------------------
# (a, n) refinement


def _logmap_from_params(p):
    # a = exp(p0) > 0 and n = exp(p1) > 0 by construction; a = 1 is harmless (eq. 8's limit).
    return jnp.exp(p[0]), jnp.exp(p[1])


def _refine_logmap_core(scn, table, a0, n0, N, enforce_bounds, *, steps, lr, fov_samples):
    T = scn.duration
    _, _, rd0, rdT = line(scn)
    approach = is_approach(rd0, rdT)

    def evaluate_an(p, sharp=FOV_SHARPNESS[1], finish=True):
        a, n = _logmap_from_params(p)
        plan, theta = evaluate_on_table(
            scn, logmap_times(T, N, a, n), table, False, fov_samples, compact=True, finish=finish
        )
        pen = constraint_penalty(scn, plan, theta, sharp)
        feasible = plan.feasible & ((plan.result == RESULTS.ok) | (plan.result == RESULTS.infeasible_constraints))
        if enforce_bounds and N >= 3:
            lo, hi = logmap_n_bound(a, N)
            gap = jnp.where(approach, n - lo, hi - n)
            pen = pen + jax.nn.relu(gap + 1e-3) ** 2
            feasible &= gap < 0
        return plan, pen, feasible

    def loss(p, ms):
        mu, sharp = ms[0], ms[1]
        # The steps' maxima unfinished (the returned plan is evaluated exactly below).
        plan, pen, feasible = evaluate_an(p, sharp, finish=False)
        return plan.total_dv + mu * pen, (plan.total_dv, pen, feasible)

    p0 = jnp.log(jnp.stack([a0, n0]))
    start_plan, _, start_feasible = evaluate_an(p0)
    start_fuel = jnp.where(start_feasible, start_plan.total_dv, jnp.inf)
    out = _run(loss, p0, start_fuel, steps, lr)
    a, n = _logmap_from_params(out.best_params)
    plan = reported_plan(scn, logmap_times(T, N, a, n), table, True, fov_samples)
    improved = jnp.isfinite(out.best_fuel) & (out.best_fuel < start_fuel)
    return _result(plan, start_plan, jnp.stack([a, n]), improved, out)


def _result(plan, start_plan, params, improved, out: _RunOutcome):
    code = jnp.where(
        jnp.isfinite(out.best_fuel) | (plan.result != RESULTS.infeasible_constraints),
        plan.result,
        RESULTS.infeasible_constraints,
    )
    return RefineResult(plan, start_plan, params, improved, out.converged, out.iterations, out.final_penalty,
                        out.history_fuel, out.history_penalty, out.grads_finite, code.astype(jnp.int32))  # fmt: skip


@functools.partial(
    jit, fast_compile=True, static_argnums=(4, 5), static_argnames=("steps", "fov_samples"), cache_key=()
)
def _refine_logmap_jit(scn, beta, a0, n0, N, enforce_bounds, *, steps, lr, fov_samples):
    table = plan_table(scn, beta, scn.duration)
    return _refine_logmap_core(scn, table, a0, n0, N, enforce_bounds, steps=steps, lr=lr, fov_samples=fov_samples)


def refine_logmap(
    scn: Scenario,
    N: int,
    a0,
    n0,
    *,
    enforce_bounds: bool = True,
    steps: int = 300,
    learning_rate: float = 0.02,
    fov_samples: int = FOV_SAMPLES,
    throw: bool = True,
) -> RefineResult:
    """Refine the log-mapping parameters (a, n) with optax from a start (the grid's best).

    Minimises fuel + mu * penalty (see :func:`constraint_penalty`, plus eq. 10/11 when
    ``enforce_bounds``) over log a and log n with Adam, mu growing over the run. Every iterate
    is checked exactly; the best feasible one is returned, or the start if none beats it.

    Args:
        scn: scenario. N: static number of impulses. a0, n0: () starting point.
        steps: static optimiser steps. learning_rate: Adam step in log a, log n.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> r = refine_logmap(paper_approach(), 6, 8.6, 1.3)
    >>> bool(r.plan.total_dv <= r.start_plan.total_dv) and bool(r.plan.feasible)
    True
    """
    dtype = jnp.result_type(float)
    beta = scenario_beta(scn)
    res = _refine_logmap_jit(
        scn, beta, jnp.asarray(a0, dtype), jnp.asarray(n0, dtype), N, enforce_bounds, steps=steps,
        lr=jnp.asarray(learning_rate, dtype), fov_samples=fov_samples,
    )  # fmt: skip
    if throw:
        raise_for(res.result)
    return res
