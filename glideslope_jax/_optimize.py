"""Direct optimisation of the interior firing times with optax (the paper's case 3, which it
solved with a genetic algorithm): the gaps' slack fractions on a simplex, projected Adam,
the penalty continuation and exact checks of :mod:`._refine`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ._fov_reported import reported_plan
from ._jit import jit
from ._numerics import fcumsum, fsum, project_simplex
from ._plan import FOV_SAMPLES, evaluate_on_table, plan_table, raise_for, scenario_beta
from ._refine import FOV_SHARPNESS, RefineResult, _result, _run, constraint_penalty
from ._results import RESULTS
from ._scenario import Scenario
from ._timing import check_times


def times_from_slack(w, T, tau):
    """Firing times from slack fractions w on the unit simplex (w >= 0, sum 1).

    Gap m is tau + (T - (N-1) tau) w_m: ordered, at least tau apart and summing to T by
    construction, and w_m = 0 puts a gap exactly on the minimum (which the optimum often does).

    Args:
        w: (N-1,) slack fractions. T: () transfer time [s]. tau: () minimum gap [s].

    Returns:
        (N,) times [s], exactly 0 and T at the ends.
    """
    m = w.shape[-1]
    gaps = tau + (T - m * tau) * w
    t = jnp.concatenate([jnp.zeros(1, gaps.dtype), fcumsum(gaps)])
    return t.at[-1].set(T)


def slack_from_times(times, tau):
    """Inverse of :func:`times_from_slack`, projected onto the simplex for gaps below tau."""
    gaps = jnp.diff(times)
    T = times[-1]
    m = gaps.shape[-1]
    return project_simplex((gaps - tau) / (T - m * tau))


def _optimize_core(scn, table0, times0, key, N, starts, *, steps, lr, spread, t_bounds, time_weight, fov_samples):
    T0 = scn.duration
    tau = scn.min_gap
    free_T = t_bounds is not None

    def unpack(p):
        if free_T:
            lo, hi = t_bounds
            T = lo + (hi - lo) * jax.nn.sigmoid(p[-1])
            return times_from_slack(p[:-1], T, tau), plan_table(scn, scenario_beta(scn, T), T), T
        return times_from_slack(p, T0, tau), table0, T0

    def project(p):
        if free_T:
            return jnp.concatenate([project_simplex(p[:-1]), p[-1:]])
        return project_simplex(p)

    def evaluate_p(p, sharp=FOV_SHARPNESS[1], finish=True):
        times, table, T = unpack(p)
        plan, theta = evaluate_on_table(scn, times, table, free_T, fov_samples, compact=True, finish=finish)
        pen = constraint_penalty(scn, plan, theta, sharp)
        feasible = plan.feasible & (plan.result == RESULTS.ok)
        return plan, pen, feasible, T

    def loss(p, ms):
        mu, sharp = ms[0], ms[1]
        # The steps' maxima unfinished (the returned plan is evaluated exactly below).
        plan, pen, feasible, T = evaluate_p(p, sharp, finish=False)
        obj = plan.total_dv + time_weight * T
        return obj + mu * pen, (obj, pen, feasible)

    z0 = slack_from_times(times0, tau)
    # Starts: the given plan, equal spacing, then random perturbations of the given plan
    # (multiplicative, so that they stay on the simplex after normalising).
    noise = jnp.exp(spread * jax.random.normal(key, (max(starts - 2, 0), N - 1), z0.dtype))
    rand = (z0 + 1e-3)[None, :] * noise
    rand = rand / fsum(rand)[:, None]
    zs = jnp.concatenate([z0[None], jnp.full((1, N - 1), 1.0 / (N - 1), z0.dtype), rand])[:starts]
    if free_T:
        lo, hi = t_bounds
        frac = jnp.clip((T0 - lo) / (hi - lo), 1e-3, 1 - 1e-3)
        w0 = jnp.log(frac / (1 - frac))
        zs = jnp.concatenate([zs, jnp.full((starts, 1), w0, zs.dtype)], axis=1)
    start_plan, _, start_feasible, start_T = evaluate_p(zs[0])
    start_obj = jnp.where(start_feasible, start_plan.total_dv + time_weight * start_T, jnp.inf)

    run = jax.vmap(lambda p: _run(loss, p, start_obj, steps, lr, project))
    outs = run(zs)
    k = jnp.argmin(outs.best_fuel)
    # The winning start's run; grads_finite holds over every start.
    out = jax.tree_util.tree_map(lambda x: x[k], outs)._replace(grads_finite=jnp.all(outs.grads_finite))
    times, table, T = unpack(out.best_params)
    plan = reported_plan(scn, times, table, True, fov_samples)
    improved = jnp.isfinite(out.best_fuel) & (out.best_fuel < start_obj)
    params = times[1:-1] if not free_T else jnp.concatenate([times[1:-1], T[None]])
    return _result(plan, start_plan, params, improved, out)


@functools.partial(
    jit, fast_compile=True, static_argnums=(4, 5), static_argnames=("steps", "fov_samples"), cache_key=()
)
def _optimize_jit(scn, beta0, times0, key, N, starts, *, steps, lr, spread, t_bounds, time_weight, fov_samples):
    table = plan_table(scn, beta0, scn.duration)
    return _optimize_core(scn, table, times0, key, N, starts, steps=steps, lr=lr, spread=spread, t_bounds=t_bounds,
                          time_weight=time_weight, fov_samples=fov_samples)  # fmt: skip


def optimize_times(
    scn: Scenario,
    times0,
    *,
    starts: int = 8,
    steps: int = 600,
    learning_rate: float = 0.01,
    spread: float = 0.5,
    seed: int = 0,
    duration_bounds=None,
    time_weight: float = 0.0,
    fov_samples: int = FOV_SAMPLES,
    throw: bool = True,
) -> RefineResult:
    """Optimise the interior firing times directly (the paper's case 3) with optax.

    The variables are the gaps' slack fractions on a simplex (:func:`times_from_slack`),
    kept there by projection after each Adam step, so order and the minimum gap hold by
    construction; fuel + mu * penalty (field of view, impulse size) is
    minimised from ``starts`` starts at once (vmap): ``times0`` (the best log-mapping plan,
    say), equal spacing, and random perturbations of ``times0`` drawn from ``seed``. The best
    exactly-feasible iterate of all starts is returned, never worse than ``times0``.

    Args:
        scn: scenario. times0: (N,) starting times [s] ending at scn.duration.
        starts, steps: static counts. learning_rate: Adam step in slack fractions (1 = all of T's slack).
        spread: log-normal spread of the random starts' perturbations.
        duration_bounds: optional (T_min, T_max) [s]: let T move within them, minimising
            fuel + time_weight * T [m/s, with time_weight in m/s per s]. Traced: new bounds
            run the program that other bounds compiled.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach, logmap_times
    >>> scn = paper_approach()
    >>> r = optimize_times(scn, logmap_times(scn.duration, 6, 8.6, 1.3), steps=200)
    >>> float(r.plan.total_dv) < 18.4 and bool(r.plan.feasible)
    True
    """
    times0 = jnp.asarray(times0, jnp.result_type(float))
    N = int(times0.shape[0])
    if throw:
        check_times(times0, "times0", min_count=3)
        if float(scn.min_gap) * (N - 1) >= float(scn.duration):
            raise ValueError(
                f"min_gap: {float(scn.min_gap)} s times {N - 1} gaps does not fit in T = {float(scn.duration)} s"
            )
    if duration_bounds is not None:
        lo, hi = (float(duration_bounds[0]), float(duration_bounds[1]))
        if throw and not lo < hi:
            raise ValueError("duration_bounds: need T_min < T_max")
        duration_bounds = (jnp.asarray(lo, times0.dtype), jnp.asarray(hi, times0.dtype))
    beta = scenario_beta(scn)
    res = _optimize_jit(
        scn, beta, times0, jax.random.PRNGKey(seed), N, starts, steps=steps, lr=jnp.asarray(learning_rate, times0.dtype),
        spread=jnp.asarray(spread, times0.dtype), t_bounds=duration_bounds, time_weight=jnp.asarray(time_weight, times0.dtype),
        fov_samples=fov_samples,
    )  # fmt: skip
    if throw:
        raise_for(res.result)
    return res
