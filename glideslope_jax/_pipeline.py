"""End-to-end planning of one scenario: beta root, grid over (a, n), (a, n) refinement, time
optimisation. One traceable core serves :func:`plan` and the batch planner, so a scenario
planned alone and inside a batch take exactly the same steps."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._plan import FOV_SAMPLES, Plan, evaluate_on_table, plan_table, raise_for, scenario_beta
from ._refine import RefineResult, _optimize_core, _refine_logmap_core
from ._results import RESULTS
from ._scenario import Scenario, input_flags
from ._search import PAPER_A, PAPER_N, GridResult, _grid_core
from ._sharding import ROW_GROUP, device_mesh
from ._timing import equal_times


class SolverConfig(NamedTuple):
    """Static settings of the planner (hashable: every field is a size, flag or tuple).

    Attributes:
        a_values, n_values: grids of a and n (tuples). enforce_bounds: apply eq. 10/11.
        refine_steps: Adam steps of the (a, n) refinement (0 skips it).
        optimize_steps: Adam steps of the time optimisation (0 skips it).
        starts: starts of the time optimisation. refine_lr, optimize_lr, spread: step sizes
            and the random starts' spread. fov_samples: field-of-view samples per arc inside
            the search (the returned plan is always evaluated with the default, FOV_SAMPLES).
        chunk: candidates per vmapped chunk of the grid.
    """

    a_values: tuple = tuple(PAPER_A.tolist())
    n_values: tuple = tuple(PAPER_N.tolist())
    enforce_bounds: bool = True
    refine_steps: int = 300
    optimize_steps: int = 600
    starts: int = 8
    refine_lr: float = 0.02
    optimize_lr: float = 0.01
    spread: float = 0.5
    fov_samples: int = FOV_SAMPLES
    chunk: int = 4096


FAST = SolverConfig(
    a_values=tuple(np.round(np.linspace(1.5, 10.0, 12), 6).tolist()),
    n_values=tuple(np.round(np.linspace(0.4, 2.8, 9), 6).tolist()),
    refine_steps=40,
    optimize_steps=80,
    starts=3,
    refine_lr=0.05,
    optimize_lr=0.02,
    fov_samples=16,
)
"""A lighter configuration for large batches: a 12 x 9 grid, 40 refinement and 3 x 80
optimisation steps, 16 field-of-view samples per arc inside the search (the returned plan is
evaluated with the default sampling). On sampled
scenarios its fuel is within about 1 % (mean; 0.2 % median) of the default configuration's
(``benchmarks/bench_batch.py --compare-default``)."""


class PlanResult(NamedTuple):
    """Every stage of an end-to-end plan, so a user sees what each stage gained.

    Attributes:
        equal: Plan with equally spaced times (the paper's case 1).
        grid: GridResult over (a, n) (case 2).
        refined: RefineResult of the (a, n) refinement, from the grid's best.
        optimized: RefineResult of the time optimisation, from the better of the two above
            (case 3); equal to ``refined`` when the configuration skips it.
        best: the best feasible Plan over all stages (the equal plan if none is feasible).
        stage: () int32, which stage gave ``best``: 0 equal, 1 grid, 2 refined, 3 optimized.
        result: () int32 code of ``best`` (see RESULTS).
    """

    equal: Plan
    grid: GridResult
    refined: RefineResult
    optimized: RefineResult
    best: Plan
    stage: jnp.ndarray
    result: jnp.ndarray


STAGES = ("equal", "grid", "refined", "optimized")


def _choose(cond, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(cond, x, y), a, b)


def _plan_core(scn: Scenario, key, N: int, cfg: SolverConfig, optimize: bool) -> PlanResult:
    """Traceable pipeline for one scenario; never raises (batches vmap it)."""
    invalid, unreachable = input_flags(scn)
    # A broken row still flows through the same arithmetic with a stand-in duration, so it
    # cannot poison its neighbours in a vmapped chunk; its status says what was wrong.
    beta = scenario_beta(scn)
    beta = jnp.where(jnp.isfinite(beta), beta, 0.0)
    # One profile table serves every stage and candidate: all share beta and T.
    table = plan_table(scn, beta, scn.duration)
    fs = cfg.fov_samples
    equal = evaluate_on_table(scn, equal_times(scn.duration, N), table, True, fs)[0]
    a_grid = jnp.asarray(cfg.a_values, scn.r0.dtype)
    n_grid = jnp.asarray(cfg.n_values, scn.r0.dtype)
    grid = _grid_core(scn, table, a_grid, n_grid, N, cfg.enforce_bounds, cfg.chunk, fs)
    refined = _refine_logmap_core(
        scn, table, grid.best_a, grid.best_n, N, cfg.enforce_bounds, max(cfg.refine_steps, 1), cfg.refine_lr, fs
    )
    if not cfg.refine_steps:
        refined = refined._replace(plan=grid.plan, start_plan=grid.plan, improved=jnp.array(False))
    if optimize and cfg.optimize_steps and N >= 3:
        start = _choose(refined.plan.feasible, refined.plan, _choose(grid.plan.feasible, grid.plan, equal))
        optimized = _optimize_core(
            scn, table, start.times, key, N, cfg.starts, cfg.optimize_steps, cfg.optimize_lr, cfg.spread, None, 0.0,
            fs,
        )  # fmt: skip
    else:
        optimized = refined
    cands = [equal, grid.plan, refined.plan, optimized.plan]
    if fs != FOV_SAMPLES:
        # A lighter search still reports exact numbers: every stage's plan is evaluated again
        # with the default field-of-view sampling, and the best is chosen from those.
        cands = [evaluate_on_table(scn, p.times, table, True, FOV_SAMPLES)[0] for p in cands]
    fuels = jnp.stack([jnp.where(p.result == RESULTS.ok, p.total_dv, jnp.inf) for p in cands])
    k = jnp.argmin(fuels)
    best = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs)[k], *cands)
    code = jnp.where(jnp.isfinite(fuels[k]), RESULTS.ok, equal.result)
    code = jnp.where((code == RESULTS.ok) | (code == RESULTS.infeasible_constraints), code, equal.result)
    code = jnp.where(invalid, RESULTS.invalid_input, jnp.where(unreachable, RESULTS.unreachable_duration, code))
    return PlanResult(equal, grid, refined, optimized, best, k.astype(jnp.int32), code.astype(jnp.int32))


def _plan_copies(scn, key, N, cfg, optimize):
    # One scenario is planned as one chunk of the batch planner's compiled program, over the
    # same devices, so plan() and plan_batch give a row the same answer. XLA's CPU code treats
    # rows that fill whole vector registers one way and leftover rows another (a few ulps
    # apart in the gradients, which the optimisers amplify), so every device holds a multiple
    # of ROW_GROUP rows; here, copies of the one scenario.
    from ._batch import chunk_planner

    mesh = device_mesh(None)
    fn, shard = chunk_planner(N, cfg, optimize, mesh)
    rows = ROW_GROUP * mesh.devices.size
    copies = jax.device_put(jax.tree_util.tree_map(lambda x: jnp.stack([x] * rows), scn), shard)
    return jax.tree_util.tree_map(lambda x: x[0], fn(copies, key))


def plan(
    scn: Scenario,
    N: int = 6,
    *,
    method: str = "optimize",
    config: SolverConfig | None = None,
    seed: int = 0,
    throw: bool = True,
) -> PlanResult:
    """Plan a scenario end to end: beta, the (a, n) grid, (a, n) refinement, time optimisation.

    Args:
        scn: scenario (its duration is T). N: static number of impulses.
        method: ``"search"`` (grid + (a, n) refinement) or ``"optimize"`` (all stages).
        config: static :class:`SolverConfig`. seed: seed of the optimiser's random starts.
        throw: raise GlideslopeError when no stage gives a feasible plan or the input is bad.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> r = plan(paper_approach(), 6, method="search")
    >>> STAGES[int(r.stage)], float(r.best.total_dv) < 18.4
    ('refined', True)
    """
    if method not in ("search", "optimize"):
        raise ValueError(f"method: must be 'search' or 'optimize', got {method!r}")
    if not isinstance(N, (int, np.integer)) or N < 2:
        raise ValueError(f"impulses: N = {N!r} must be an integer >= 2")
    config = SolverConfig() if config is None else config
    res = _plan_copies(scn, jax.random.PRNGKey(seed), int(N), config, method == "optimize")
    if throw:
        raise_for(res.result)
    return res
