"""The Newton stage's problem for one scenario: the firing-time problem of
:func:`glideslope_jax._newton._newton_core` as data (a pytree) and a static solver, so that
one scenario's starts run in the vmapped loop (:func:`glideslope_jax._interior._interior_point`)
and a batch's in a pool of lanes (:func:`glideslope_jax._lane_pool.pooled_starts`)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ._interior import _interior_point, _solver
from ._plan import FOV_SAMPLES, plan_table, scenario_beta
from ._scenario import Scenario, scenario_geometry
from ._time_constraints import _time_constraints, band_pattern
from ._timing import slot_index


class _Row(NamedTuple):
    # One scenario's data of the Newton stage's problem (a pytree: the lane pool gathers it).
    scn: Scenario
    table: object
    count: object
    c_shift: object
    free: object
    keep: object
    mu0: jnp.ndarray
    tol: jnp.ndarray
    # The scenario's line and input flags (_scenario.scenario_geometry): computed once, not
    # in each iteration's evaluations (nine copies of the line in plan()'s Newton program).
    geo: object


def _problem(d: _Row, N, fov_samples, keep_plans):
    """fc(x, hint) of the firing-time problem of :func:`_newton_core` (its module docstring),
    the times and the profile table of an x, and the fixed variables (ghost slots' times)."""
    scn, table, count, c_shift, free = d.scn, d.table, d.count, d.c_shift, d.free
    T_ref = scn.duration
    ghost_t = None if count is None else slot_index(N, count) >= count - 1

    def duration(x):
        return T_ref if free is None else x[-1] * T_ref

    def times_of(x):
        T = duration(x)
        inner = x if free is None else x[:-1]
        t = jnp.concatenate([jnp.zeros(1, x.dtype), inner * T, T[None]])
        return t if count is None else jnp.where(ghost_t, T, t)

    def table_of(T):
        return table if free is None else plan_table(scn, scenario_beta(scn, T), T)

    def fc(x, hint):
        T = duration(x)
        f, c, frac = _time_constraints(
            scn, times_of(x), table_of(T), fov_samples, count, hint, with_plan=keep_plans and hint is None, geo=d.geo
        )
        c = jnp.concatenate(c)
        if free is not None:
            lo, hi, w = free
            f = f + w * T
            c = jnp.concatenate([c, jnp.stack([T - lo, hi - T]) / T_ref])
        if c_shift is not None:
            c = c - c_shift
        return f, c, frac

    return fc, times_of, table_of, None if count is None else ghost_t[1:-1]


class _Solver(NamedTuple):
    # The static settings of the Newton stage's solver for one problem size: ``solver(d)``
    # is (start, body) of a row's problem (the lane pool's), ``solver.run(d, x0s)`` runs
    # the row's starts (the vmapped loop).
    N: int
    m: int
    fov_samples: int
    keep_plans: bool
    max_iter: int
    line_search: int
    banded: bool

    def _opts(self, d):
        fc, _, _, fixed = _problem(d, self.N, self.fov_samples, self.keep_plans)
        pattern = band_pattern(self.N) if self.banded else None
        opts = dict(max_iter=self.max_iter, line_search=self.line_search, pattern=pattern)
        return fc, dict(mu0=d.mu0, tol=d.tol, fixed=fixed, keep=d.keep, **opts)

    def __call__(self, d):
        fc, opts = self._opts(d)
        return _solver(fc, self.m, d.scn.duration.dtype, **opts)

    def run(self, d, x0s):
        fc, opts = self._opts(d)
        return _interior_point(fc, x0s, self.m, **opts)


def newton_problem(
    scn, table, starts_times, N, cfg_static, cfg_traced, *, fov_samples, c_shift=None, start_plan=None, count=None,
    free=None,
):  # fmt: skip
    """The Newton stage's problem for one scenario (:func:`_newton_core`'s arguments): its
    data (a pytree), the start points (K, n) and the static solver
    (``solver(data) -> (start, body)``, ``solver.run(data, x0s)``)."""
    max_iter, line_search, _ = cfg_static
    mu0, tol, _ = cfg_traced
    T_ref = scn.duration
    m = 3 * N - 4 + 2 * N - 1 + (2 if free is not None else 0)
    if free is not None and count is not None:
        raise ValueError("a free duration with ghost slots is not supported")
    # With the start's exact Plan given and T fixed, each start keeps its best iterate's Plan
    # from its own full evaluation (the same impulses and humps, at the default sampling):
    # the winner needs no evaluation of its own, a seventh of the planner's program.
    keep_plans = start_plan is not None and free is None and fov_samples == FOV_SAMPLES
    row = _Row(scn, table, count, c_shift, free, start_plan if keep_plans else None, mu0, tol, scenario_geometry(scn))
    if free is None:
        x0s = starts_times[:, 1:-1] / T_ref
    else:
        x0s = jnp.concatenate([starts_times[:, 1:-1] / starts_times[:, -1:], starts_times[:, -1:] / T_ref], axis=1)
    # The time constraints' Hessian is banded: three seed directions instead of N - 2 (the
    # duration couples every time, so a free duration keeps the dense form).
    return row, x0s, _Solver(N, m, fov_samples, keep_plans, max_iter, line_search, free is None)
