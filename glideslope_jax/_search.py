"""Grid search over the log-mapping parameters (a, n) (paper section 2.2.1), vmapped and jitted."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import NamedSharding, PartitionSpec

from ._candidates import candidate_verdicts, settled_best
from ._jit import chained, jit
from ._plan import (
    FOV_SAMPLES,
    Plan,
    evaluate_on_table,
    plan_table,
    raise_for,
    root_checked,
    root_converged,
    scenario_beta,
)  # fmt: skip
from ._profile import is_approach
from ._results import RESULTS
from ._scenario import Scenario, input_flags, line
from ._sharding import ROW_GROUP, local_mesh, padded_size
from ._timing import check_impulses, logmap_times, logmap_valid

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


class _Candidates(NamedTuple):
    # Every candidate's verdict (C,), and what its exact Plan is made from: a compact
    # evaluation's Plans (C,) (``plans``), or a flat one's parts (C,) and sampled arc
    # classes (ok, need), each (C, N-1) (``pending``: its verdicts are sampled, and
    # _grid_select settles them and makes the best candidate's Plan exact).
    result: jnp.ndarray
    total_dv: jnp.ndarray
    feasible: jnp.ndarray
    plans: Plan | None = None
    pending: tuple | None = None

    def first(self, size):
        """The first ``size`` candidates' verdicts (padding dropped); the Plans and pending
        rows stay as they are: they are read only at real candidates."""
        return self._replace(result=self.result[:size], total_dv=self.total_dv[:size], feasible=self.feasible[:size])


def _pad_candidates(times, size):
    """Firing times (C, N) padded to ``size`` rows with copies of the last candidate."""
    return jnp.concatenate([times, jnp.broadcast_to(times[-1:], (size - times.shape[0], times.shape[1]))])


def _candidates(scn, table, times, chunk, fov_samples, *, compact=False, count=None) -> _Candidates:
    """Exactly evaluated candidate firing times (C, N) [s] on one shared profile table. The
    beta root is not checked here: every candidate of a grid ends at the scenario's
    duration, so one check (:func:`root_converged`) serves them all."""

    def some(t):
        if compact:
            # A planner's small grid: one vmapped evaluation, as its other stages run it.
            # Unfinished maxima: the pipeline finishes the Plans it reports (finished_plan).
            def one(x):
                return evaluate_on_table(scn, x, table, False, fov_samples, compact=True, count=count, finish=False)[0]

            plans = jax.vmap(one)(t)
            return _Candidates(plans.result, plans.total_dv, plans.feasible, plans=plans)
        if count is not None:
            raise ValueError("a flat grid evaluation has no ghost slots")
        plans, parts, classes = candidate_verdicts(scn, t, table, fov_samples)
        return _Candidates(plans.result, plans.total_dv, plans.feasible, pending=(parts, classes))

    # Chunks evaluated in sequence (lax.map), so the evaluation's working memory is bounded by
    # the chunk whatever the grid's size; chunks of ROW_GROUP multiples keep rows bit-stable.
    size, N = times.shape
    batch = max(ROW_GROUP, chunk // ROW_GROUP * ROW_GROUP)
    if size <= batch:
        return some(times)
    # Every chunk the same shape (the last one padded with copies of the last candidate):
    # one compiled evaluation, and a candidate's arithmetic the same in whichever chunk it
    # falls (a grid split over devices comes out bit for bit).
    chunks = -(-size // batch)
    out = lax.map(some, _pad_candidates(times, chunks * batch).reshape(chunks, batch, N))
    return jax.tree_util.tree_map(lambda x: x.reshape((chunks * batch,) + x.shape[2:]), out).first(size)


def _grid_times(T, N, a_grid, n_grid, count=None):
    """(A * B, N) log-mapping firing times of every (a, n) of a grid, a major [s]."""
    return logmap_times(T, N, a_grid[:, None], n_grid[None, :], count).reshape(-1, N)


def _grid_scores(a_grid, n_grid, cands: _Candidates, N, *, rd0, rdT, enforce_bounds, converged, count=None):
    """Each candidate's (C,) fuel [m/s] (inf where it could not be evaluated), eq. 10/11
    bound, feasibility and score (its fuel where feasible, else inf)."""
    ok_code = (cands.result == RESULTS.ok) | (cands.result == RESULTS.infeasible_constraints)
    fuel = jnp.where(ok_code & jnp.isfinite(cands.total_dv), cands.total_dv, jnp.inf)
    # The bound on n depends on a alone: computed per a, not per candidate.
    bound_ok = logmap_valid(a_grid[:, None], n_grid[None, :], N, is_approach(rd0, rdT), count).reshape(-1)
    feas = cands.feasible & converged
    if enforce_bounds:
        feas = feas & bound_ok
    return fuel, bound_ok, feas, jnp.where(feas, fuel, jnp.inf)


def _grid_choice(a_grid, n_grid, cands: _Candidates, N, *, rd0, rdT, enforce_bounds, converged, count=None):
    """The best candidate of a grid, from its candidates (C,): the GridResult without its
    plan (None), and the best candidate's row of ``cands``. ``converged`` is the beta root's
    check for the scenario's duration."""
    fuel, bound_ok, feas, _ = _grid_scores(
        a_grid, n_grid, cands, N, rd0=rd0, rdT=rdT, enforce_bounds=enforce_bounds, converged=converged, count=count
    )
    grid, k = _grid_result(a_grid, n_grid, fuel, bound_ok, feas)
    return grid, jax.tree_util.tree_map(lambda x: x[k], cands)


def _grid_result(a_grid, n_grid, fuel, bound_ok, feas):
    """The GridResult (its plan None) of candidates' (C,) fuel, bounds and feasibility, and
    the index of the best."""
    score = jnp.where(feas, fuel, jnp.inf)
    k = jnp.argmin(score)
    aa, nn = jnp.meshgrid(a_grid, n_grid, indexing="ij")
    shape = aa.shape
    grid = GridResult(
        a_grid, n_grid, fuel.reshape(shape), feas.reshape(shape), bound_ok.reshape(shape),
        aa.ravel()[k], nn.ravel()[k], score[k], jnp.isfinite(score[k]), None,
    )  # fmt: skip
    return grid, k


def _grid_select(
    scn, table, a_grid, n_grid, cands: _Candidates, N, *, enforce_bounds, converged, fov_samples, count=None
):
    """The best candidate of a grid and its exact Plan (:func:`_grid_choice`): a compact
    evaluation's Plan as it is, a flat one's from :func:`glideslope_jax._candidates.settled_best`,
    which first settles the candidates' sampled verdicts (in this program, apart from the
    candidates': on a grid's first call the two compile side by side)."""
    _, _, rd0, rdT = line(scn)
    kw = dict(rd0=rd0, rdT=rdT, enforce_bounds=enforce_bounds, converged=converged, count=count)
    if cands.pending is None:
        grid, best = _grid_choice(a_grid, n_grid, cands, N, **kw)
        plan = best.plans
    else:
        # Settling turns some ok codes into infeasible ones: the fuel and the bounds stay.
        fuel, bound_ok, _, _ = _grid_scores(a_grid, n_grid, cands, N, **kw)
        eligible = converged & (bound_ok if enforce_bounds else True)

        def choose(codes):
            return jnp.argmin(jnp.where((codes == RESULTS.ok) & eligible, fuel, jnp.inf))

        parts, classes = cands.pending
        codes, _, plan = settled_best(scn, table, cands.result, parts, classes, fov_samples=fov_samples, choose=choose)
        grid, _ = _grid_result(a_grid, n_grid, fuel, bound_ok, (codes == RESULTS.ok) & eligible)
    return grid._replace(plan=root_checked(plan, scn, table, converged))


def _grid_core(
    scn, table, a_grid, n_grid, N, enforce_bounds, *, chunk, fov_samples, extra_times=None, compact=False, count=None
):
    """Traceable grid search for one scenario (vmappable over scenarios).

    ``extra_times`` (E, N) [s], optional: more firing times of the same duration, evaluated in
    the same vmapped call (one compiled copy of the evaluation); their Plans (E,) are
    returned beside the GridResult. ``compact``: the field-of-view search as loops (a much
    smaller program; for small grids that compile more than they run), its maxima unfinished
    (``finish`` off in :func:`glideslope_jax.evaluate_on_table`): the planner's grid, whose
    reported Plans :func:`glideslope_jax._fov_reported.finished_plan` finishes.
    ``count``: optional () traced number of impulses <= N (ghost slots, see
    :func:`glideslope_jax.evaluate_on_table`).
    """
    times = _grid_times(scn.duration, N, a_grid, n_grid, count)
    E = 0 if extra_times is None else extra_times.shape[0]
    if E:
        times = jnp.concatenate([extra_times.astype(times.dtype), times])
    if E and not compact:
        raise ValueError("extra_times: only with a compact evaluation")
    cands = _candidates(scn, table, times, chunk, fov_samples, compact=compact, count=count)
    converged = root_converged(scn, table, scn.duration)
    rows = lambda lo, hi: jax.tree_util.tree_map(lambda x: x[lo:hi], cands)  # noqa: E731
    grid = _grid_select(
        scn, table, a_grid, n_grid, rows(E, None), N, enforce_bounds=enforce_bounds, converged=converged,
        fov_samples=fov_samples, count=count,
    )  # fmt: skip
    if extra_times is None:
        return grid
    return grid, jax.vmap(lambda p: root_checked(p, scn, table, converged))(rows(0, E).plans)


def _grid_head(scn):
    """The beta root, the profile table every candidate shares, the root's check, and the
    scenario's input flags (2,) (grid_search reads them with the verdicts in one transfer,
    not a dispatch and a wait of their own). The scenario's alone: one compiled head serves
    every grid, whatever its N, size or settings."""
    beta = scenario_beta(scn)
    table = plan_table(scn, jnp.where(jnp.isfinite(beta), beta, 0.0), scn.duration)
    return table, root_converged(scn, table, scn.duration), jnp.stack(input_flags(scn))


@functools.cache
def _grid_head_jit():
    return jit(_grid_head, one_module=True, light=True, cache_key=("grid_head",))


def _grid_steps(N, enforce_bounds, chunk, fov_samples, mesh):
    """The three traceable steps of one scenario's grid search (:func:`grid_program`):
    head(scn), candidates(scn, a_grid, n_grid, table) and select(scn, a_grid, n_grid,
    head's outputs, candidates' outputs)."""
    ndev = mesh.devices.size
    spec = PartitionSpec("batch")
    head = _grid_head

    def candidates(scn, a_grid, n_grid, table):
        # Every candidate's sampled verdicts and rows (the verdicts are settled, and the best
        # chosen, in the next program).
        times = _grid_times(scn.duration, N, a_grid, n_grid)
        C = times.shape[0]
        times = _pad_candidates(times, padded_size(C, ndev))
        # check_vma off (as rows_program): the varying-axis checks traced a pvary for each
        # replicated value a candidate meets, about a third of this program's tracing on the
        # first call (0.40 -> 0.26 s, the same numbers bit for bit); every candidate is its own.
        cands = jax.shard_map(
            lambda s, tab, t: _candidates(s, tab, t, chunk, fov_samples),
            mesh=mesh,
            in_specs=(PartitionSpec(), PartitionSpec(), spec),
            out_specs=spec,
            check_vma=False,
        )(scn, table, times)
        return cands.first(C)

    def select(scn, a_grid, n_grid, head_out, cands):
        table, converged, scn_flags = head_out
        grid = _grid_select(
            scn, table, a_grid, n_grid, cands, N, enforce_bounds=enforce_bounds, converged=converged,
            fov_samples=fov_samples,
        )  # fmt: skip
        bad = lambda v: ~jnp.all(jnp.isfinite(v) & (v > 0))  # noqa: E731
        return grid, jnp.concatenate([jnp.stack([bad(a_grid), bad(n_grid)]), scn_flags])

    return head, candidates, select


@functools.cache
def grid_program(N, enforce_bounds, chunk, fov_samples, mesh):
    """The program of one scenario's grid with the candidate axis split over ``mesh``.

    Each device evaluates its share of the candidates (shard_map); the selection of the best
    runs on the gathered Plans. Candidates are padded with copies of the last one to a
    multiple of ROW_GROUP per device. The program maps ``(scn, a_grid, n_grid)`` to
    ``(GridResult, flags)``, ``flags`` (4,) bool: some value of a is not finite and > 0,
    the same of n, the scenario is invalid, unreachable in its duration
    (:func:`glideslope_jax.input_flags`).

    It runs as three programs compiled together on the first call (:func:`glideslope_jax._jit.chained`):
    the beta root and profile table; every candidate's sampled verdicts and rows; the
    refinement of the arcs the samples left undecided, the choice of the best and its exact
    Plan. Each compiles while the next is traced, which takes about a quarter off the first
    call on 2 cores (``benchmarks/first_call_ab.py --call grid_search``), for two more
    dispatches per call; the refinement sits with the choice so that the candidates'
    program, the longest compile, is smaller. That is on a one-device mesh (the default on a CPU
    host, :func:`grid_devices`); over several devices it is :func:`grid_jit`, the same as one
    program (the gathered candidates stay inside the program that selects from them).
    """
    if mesh.devices.size > 1:
        return grid_jit(N, enforce_bounds, chunk, fov_samples, mesh)
    # The head is the scenario's alone (_grid_head_jit); the other two follow the grid's settings.
    _, cand_fn, select_fn = _grid_steps(N, enforce_bounds, chunk, fov_samples, mesh)
    key = (N, enforce_bounds, chunk, fov_samples, mesh)
    candidates = jit(cand_fn, one_module=True, cache_key=("grid_candidates", *key))
    # The refinement and choice run for well under a millisecond: LLVM's O1 (LIGHT_OPTIMISER).
    select = jit(select_fn, one_module=True, light=True, cache_key=("grid_select", *key))
    # x: the program's arguments (scn, a_grid, n_grid); o: the outputs of the steps before.
    # The candidates' program goes to XLA only after select's, the longest compile: first
    # calls 3.11 -> 3.00 and 3.26 -> 3.15 s (first_call_ab.py, 8 fresh processes each).
    return chained([
        (_grid_head_jit(), lambda x, o: x[:1]),
        (candidates, lambda x, o: (*x, o[0][0])),
        (select, lambda x, o: (*x, o[0], o[1])),
    ], later=(1,))  # fmt: skip


@functools.cache
def grid_jit(N, enforce_bounds, chunk, fov_samples, mesh):
    """:func:`grid_program` as one jit program (for benchmarks that time its compile apart)."""
    head, candidates, select = _grid_steps(N, enforce_bounds, chunk, fov_samples, mesh)

    def run(scn, a_grid, n_grid):
        out = head(scn)
        cands = candidates(scn, a_grid, n_grid, out[0])
        if mesh.devices.size > 1:
            # Gathered once onto every device: the settling loop's gathers from candidates
            # split over the devices cost a collective each round (3x slower over 2 devices).
            cands = lax.with_sharding_constraint(cands, NamedSharding(mesh, PartitionSpec()))
        return select(scn, a_grid, n_grid, out, cands)

    return jit(run, one_module=True, cache_key=("grid_program", N, enforce_bounds, chunk, fov_samples, mesh))


def grid_search(
    scn: Scenario,
    N: int = 6,
    a_values=None,
    n_values=None,
    *,
    enforce_bounds: bool = True,
    chunk: int = 16384,
    fov_samples: int = FOV_SAMPLES,
    devices=None,
    throw: bool = True,
) -> GridResult:
    """Search a grid of (a, n) for the least fuel that meets every constraint.

    Every candidate is evaluated exactly (impulses by CW targeting, the continuous field-of-view
    maximum, gaps, impulse sizes) on one profile table shared by all of them; candidates that
    break a constraint, or eq. 10/11 when ``enforce_bounds`` (the default), are rejected.
    The candidates are split over ``devices`` (default: every JAX device of this process, or
    one where those are CPU host devices, since one already uses every core:
    :func:`grid_devices`) and run in vmapped chunks of ``chunk`` candidates per device.

    Args:
        scn: scenario (its ``duration`` is T). N: static number of impulses.
        a_values: (A,) values of a, default the paper's 1.1..10 step 0.1.
        n_values: (B,) values of n, default the paper's 0.1..3.0 step 0.1.
        fov_samples: static samples per arc of the field-of-view search.
        throw: raise if the scenario is invalid or no candidate is feasible.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> g = grid_search(paper_approach(), 6)
    >>> float(g.best_a), float(g.best_n), round(float(g.best_fuel), 4)
    (8.6, 1.3, 18.4021)
    """
    dtype = jnp.result_type(float)
    a_grid = _grid_values(PAPER_A if a_values is None else a_values, dtype)
    n_grid = _grid_values(PAPER_N if n_values is None else n_values, dtype)
    if throw:
        check_impulses(N)
        for name, v in (("a", a_grid), ("n", n_grid)):
            if v.ndim != 1 or v.size == 0:
                raise ValueError(_GRID_VALUES.format(name=name))
    run = grid_program(int(N), bool(enforce_bounds), int(chunk), int(fov_samples), local_mesh(grid_devices(devices)))
    res, flags = run(scn, a_grid, n_grid)
    if throw:
        # One wait for everything the checks read (each bool() of a device value is a sync).
        (bad_a, bad_n, *bad_scn), code, found = jax.device_get((flags, res.plan.result, res.found))
        for name, bad in (("a", bad_a), ("n", bad_n)):
            if bad:
                raise ValueError(_GRID_VALUES.format(name=name))
        if any(bad_scn):
            raise ValueError("scenario: invalid or unreachable; build it with Scenario.create to see which field")
        raise_for(code, allow_infeasible=True)
        if not found:
            raise_for(RESULTS.infeasible_constraints)
    return res


@functools.cache
def _default_grid(values: tuple, dtype):
    return jnp.asarray(values, dtype)


def _grid_values(values, dtype):
    # The paper's grids are converted once per process, not on every call.
    if values is PAPER_A or values is PAPER_N:
        return _default_grid(tuple(values.tolist()), dtype)
    return jnp.asarray(values, dtype)


def grid_devices(devices=None):
    """The devices a grid's candidates are split over: ``devices`` if given, else every device
    of this process, except that host (CPU) devices get one: they share the process's cores,
    and one device's program already spreads a grid's large vectorised loops over all of
    them (XLA's intra-op threads). Split over two host devices on a 2-core machine, the
    grids of ``benchmarks/bench_grid.py`` ran 13-31 % slower than on one. A batch's
    rows are another matter: its Newton loops are small per step, and rows split over host
    devices run faster (``glideslope batch`` does that)."""
    if devices is not None:
        return devices
    mine = jax.local_devices()
    return mine[:1] if all(d.platform == "cpu" for d in mine) else jax.devices()


_GRID_VALUES = "{name}: the values of {name} must be a non-empty 1-D list of finite numbers > 0"
