"""Grid search over the log-mapping parameters (a, n) (paper section 2.2.1), vmapped and jitted."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._plan import Plan, _evaluate, raise_for, scenario_beta
from ._results import RESULTS
from ._scenario import Scenario, input_flags, line
from ._timing import logmap_times, logmap_valid

PAPER_A = np.round(np.arange(11, 101) / 10.0, 10)
"""The paper's grid of a: 1.1 to 10 in steps of 0.1."""
PAPER_N = np.round(np.arange(1, 31) / 10.0, 10)
"""The paper's grid of n: 0.1 to 3.0 in steps of 0.1."""


class GridResult(NamedTuple):
    """Every candidate of a grid search and the best feasible one.

    Attributes:
        a: (A,) grid of a. n: (B,) grid of n.
        fuel: (A, B) total dv of each candidate [m/s] (inf where it could not be evaluated).
        feasible: (A, B) bool, candidate meets every constraint (and eq. 10/11 when enforced).
        within_bound: (A, B) bool, candidate satisfies eq. 10 (approach) / 11 (departure).
        best_a, best_n: () the best feasible candidate (the grid's first point if none is).
        best_fuel: () its fuel [m/s] (inf if none is feasible).
        found: () bool, some candidate is feasible.
        plan: the evaluated Plan of the best candidate.
    """

    a: jnp.ndarray
    n: jnp.ndarray
    fuel: jnp.ndarray
    feasible: jnp.ndarray
    within_bound: jnp.ndarray
    best_a: jnp.ndarray
    best_n: jnp.ndarray
    best_fuel: jnp.ndarray
    found: jnp.ndarray
    plan: Plan


def _grid_core(scn, beta, a_grid, n_grid, N, enforce_bounds, chunk, steps_per_arc, fov_samples):
    """Traceable grid search for one scenario (vmappable over scenarios)."""
    T = scn.duration
    _, _, rd0, rdT = line(scn)
    approach = rdT < rd0
    aa, nn = jnp.meshgrid(a_grid, n_grid, indexing="ij")
    flat_a, flat_n = aa.ravel(), nn.ravel()

    def one(an):
        a, n = an
        p = _evaluate(scn, logmap_times(T, N, a, n), beta, False, steps_per_arc, fov_samples)
        ok_code = (p.result == RESULTS.ok) | (p.result == RESULTS.infeasible_constraints)
        fuel = jnp.where(ok_code & jnp.isfinite(p.total_dv), p.total_dv, jnp.inf)
        return fuel, p.feasible & ok_code

    # lax.map with batch_size evaluates vmapped chunks in sequence, so memory is bounded by
    # the chunk whatever the grid's size.
    fuel, feas = lax.map(one, (flat_a, flat_n), batch_size=min(chunk, flat_a.size))
    bound_ok = logmap_valid(flat_a, flat_n, N, approach)
    if enforce_bounds:
        feas = feas & bound_ok
    score = jnp.where(feas, fuel, jnp.inf)
    k = jnp.argmin(score)
    best_a, best_n = flat_a[k], flat_n[k]
    plan = _evaluate(scn, logmap_times(T, N, best_a, best_n), beta, True, steps_per_arc, fov_samples)
    shape = aa.shape
    return GridResult(
        a_grid, n_grid, fuel.reshape(shape), feas.reshape(shape), bound_ok.reshape(shape),
        best_a, best_n, score[k], jnp.isfinite(score[k]), plan,
    )  # fmt: skip


@functools.partial(jax.jit, static_argnums=(4, 5, 6, 7, 8))
def _grid_jit(scn, beta, a_grid, n_grid, N, enforce_bounds, chunk, steps_per_arc, fov_samples):
    return _grid_core(scn, beta, a_grid, n_grid, N, enforce_bounds, chunk, steps_per_arc, fov_samples)


def grid_search(
    scn: Scenario,
    N: int = 6,
    a_values=None,
    n_values=None,
    *,
    enforce_bounds: bool = True,
    chunk: int = 4096,
    steps_per_arc: int = 64,
    fov_samples: int = 32,
    throw: bool = True,
) -> GridResult:
    """Search a grid of (a, n) for the least fuel that meets every constraint.

    Every candidate is evaluated exactly (impulses by CW targeting, the continuous field-of-view
    maximum, gaps, impulse sizes); candidates that break a constraint, or eq. 10/11 when
    ``enforce_bounds`` (the default), are rejected. Grids of any size run in vmapped chunks of
    ``chunk`` candidates.

    Args:
        scn: scenario (its ``duration`` is T). N: static number of impulses.
        a_values: (A,) values of a, default the paper's 1.1..10 step 0.1.
        n_values: (B,) values of n, default the paper's 0.1..3.0 step 0.1.
        throw: raise if the scenario is invalid or no candidate is feasible.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> g = grid_search(paper_approach(), 6)
    >>> float(g.best_a), float(g.best_n), round(float(g.best_fuel), 4)
    (8.6, 1.3, 18.4021)
    """
    dtype = jnp.result_type(float)
    a_grid = jnp.asarray(PAPER_A if a_values is None else a_values, dtype)
    n_grid = jnp.asarray(PAPER_N if n_values is None else n_values, dtype)
    if throw:
        _check_search_inputs(scn, N, a_grid, n_grid)
    beta = scenario_beta(scn)
    res = _grid_jit(scn, beta, a_grid, n_grid, N, enforce_bounds, chunk, steps_per_arc, fov_samples)
    if throw:
        raise_for(res.plan.result, allow_infeasible=True)
        if not bool(res.found):
            raise_for(RESULTS.infeasible_constraints)
    return res


def _check_search_inputs(scn, N, a_grid, n_grid):
    if not isinstance(N, (int, np.integer)) or N < 2:
        raise ValueError(f"impulses: N = {N!r} must be an integer >= 2")
    a, n = np.asarray(a_grid), np.asarray(n_grid)
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)) or not np.all(a > 0):
        raise ValueError("a: the values of a must be a non-empty 1-D list of finite numbers > 0")
    if n.ndim != 1 or n.size == 0 or not np.all(np.isfinite(n)) or not np.all(n > 0):
        raise ValueError("n: the values of n must be a non-empty 1-D list of finite numbers > 0")
    invalid, unreachable = input_flags(scn)
    if bool(invalid) or bool(unreachable):
        raise ValueError("scenario: invalid or unreachable; build it with Scenario.create to see which field")
