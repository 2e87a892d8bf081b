"""End-to-end planning of one scenario: beta root, grid over (a, n), (a, n) refinement, time
optimisation. One traceable core serves :func:`plan` and the batch planner, so a scenario
planned alone and inside a batch take exactly the same steps."""

from __future__ import annotations

import functools
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._fov_reported import finished_plan, reported_plan
from ._jit import chained, jit
from ._newton import NewtonConfig, NewtonResult, _newton_core
from ._newton_starts import newton_starts
from ._numerics import tree_where
from ._optimize import _optimize_core
from ._plan import FOV_SAMPLES, Plan, plan_table, raise_for, scenario_beta
from ._refine import RefineResult, _refine_logmap_core
from ._results import RESULTS
from ._scenario import Scenario, input_flags
from ._search import PAPER_A, PAPER_N, GridResult, _grid_core
from ._timing import check_impulses, equal_times


class SolverConfig(NamedTuple):
    """Static settings of the planner (hashable: every field is a size, flag or tuple).

    Attributes:
        a_values, n_values: grids of a and n (tuples; default 12 x 9 over the paper's range,
            the Newton stage's starts; :data:`PAPER_CONFIG` has the paper's 90 x 30).
            enforce_bounds: apply eq. 10/11.
        times_method: ``"newton"`` (default: interior-point Newton steps with the exact
            Hessian, :func:`glideslope_jax.newton_times`) or ``"adam"`` (optax projected Adam
            under penalty-smoothed constraints, :func:`glideslope_jax.optimize_times`).
        newton: :class:`NewtonConfig` of the Newton stage (iterations, starts, tolerance).
            Its cap is 25 iterations: a batch chunk runs until its slowest start stops, and
            on 128 sampled rows a cap of 40 gives the same fuel (to 3e-10) 1.6x slower, 20
            loses 1e-4 on one row (``benchmarks/bench_newton_cap.py``). The standalone
            :func:`newton_times` keeps 40, for a lone start from outside the constraints.
        refine_steps: optax Adam steps of the (a, n) refinement (0, the default, skips it:
            the Newton stage starts from the grid's best candidates).
        optimize_steps, starts, optimize_lr, spread: the ``"adam"`` time optimisation's steps,
            starts, step size and random starts' spread. refine_lr: the (a, n) refinement's.
        fov_samples: field-of-view samples per arc inside the search (the returned plan is
            always evaluated with the default, FOV_SAMPLES).
        chunk: candidates per vmapped chunk of the grid.
    """

    a_values: tuple = tuple(np.round(np.linspace(1.5, 10.0, 12), 6).tolist())
    n_values: tuple = tuple(np.round(np.linspace(0.4, 2.8, 9), 6).tolist())
    enforce_bounds: bool = True
    times_method: str = "newton"
    newton: NewtonConfig = NewtonConfig(max_iter=25)
    refine_steps: int = 0
    optimize_steps: int = 600
    starts: int = 8
    refine_lr: float = 0.02
    optimize_lr: float = 0.01
    spread: float = 0.5
    fov_samples: int = FOV_SAMPLES
    chunk: int = 4096


PAPER_CONFIG = SolverConfig(a_values=tuple(PAPER_A.tolist()), n_values=tuple(PAPER_N.tolist()), refine_steps=300)
"""The paper's three methods and ours, for reproducing Table 1: the paper's 90 x 30 grid of
(a, n) (case 2), optax Adam on (log a, log n) from its best (300 steps), then the Newton
stage on the times (case 3)."""

ADAM_CONFIG = PAPER_CONFIG._replace(times_method="adam")
"""The first-order pipeline: optax Adam on (log a, log n) (300 steps), then projected Adam on
the gap slacks (8 starts x 600 steps) under penalty-smoothed constraints. Slower and less
optimal than the default Newton stage; kept for comparison and for the design card's
penalty-smoothed refinement."""


class PlanResult(NamedTuple):
    """Every stage of an end-to-end plan, so a user sees what each stage gained.

    Attributes:
        equal: Plan with equally spaced times (the paper's case 1).
        grid: GridResult over (a, n) (case 2).
        refined: RefineResult of the (a, n) refinement, from the grid's best.
        optimized: NewtonResult (default) or RefineResult (``times_method="adam"``) of the
            time optimisation from the best of the stages above (case 3); equal to
            ``refined`` for N = 2 or ``method="search"``.
        best: the best feasible Plan over all stages (the equal plan if none is feasible).
        stage: () int32, which stage gave ``best``: 0 equal, 1 grid, 2 refined, 3 optimized.
        result: () int32 code of ``best`` (see RESULTS).
    """

    equal: Plan
    grid: GridResult
    refined: RefineResult
    optimized: NewtonResult | RefineResult
    best: Plan
    stage: jnp.ndarray
    result: jnp.ndarray


STAGES = ("equal", "grid", "refined", "optimized")


def _plan_core(scn: Scenario, key, N: int, cfg: SolverConfig, optimize: bool, count=None) -> PlanResult:
    """Traceable pipeline for one scenario; never raises (batches vmap it): its stages
    (:func:`_plan_stages`) and the finish of the Plans it reports (:func:`finish_result`).
    The planners compile them as separate programs (:func:`plan`'s three, the stages before
    and from the Newton stage and the finish; :func:`glideslope_jax._executor.chunk_planner`'s
    four, the Newton starts in a pool of lanes between), compiled together on the first call
    (:func:`glideslope_jax._jit.chained`): the same numbers to the solver's tolerance.

    ``count``: optional () traced number of impulses <= N: the plan has ``count`` impulses
    in N slots, the rest ghosts at T (:func:`glideslope_jax.evaluate_on_table`), so one
    compiled program plans every N up to the slots' number (:func:`bucket_supported`
    configurations only)."""
    return finish_result(scn, _plan_stages(scn, key, N, cfg, optimize, count), cfg, count)


def _plan_stages(scn: Scenario, key, N: int, cfg: SolverConfig, optimize: bool, count=None) -> PlanResult:
    """:func:`_plan_core`'s stages: the PlanResult with the field-of-view maxima of the grid's
    and the Newton stage's Plans unfinished (a search's many candidates and iterates).
    :func:`_plan_prefix` then :func:`_plan_suffix` (a batch planner runs the Newton stage's
    starts between the two, in a program of its own: :func:`glideslope_jax._executor.newton_pool`)."""
    return _plan_suffix(scn, key, _plan_prefix(scn, key, N, cfg, optimize, count), N, cfg, optimize, count=count)


class _Prefix(NamedTuple):
    # The stages before the time optimisation, and its inputs.
    equal: Plan
    grid: GridResult
    refined: RefineResult
    start: Plan
    table: object
    starts: object


def pooled_newton(N: int, cfg: SolverConfig, optimize: bool) -> bool:
    """Whether a batch planner runs this configuration's Newton starts in a pool of lanes."""
    return optimize and N >= 3 and cfg.times_method == "newton"


def _plan_prefix(scn: Scenario, key, N: int, cfg: SolverConfig, optimize: bool, count=None) -> _Prefix:
    """The beta root, the profile table, the grid and the (a, n) refinement, and the Newton
    stage's starts (None where it does not run)."""
    # A broken row still flows through the same arithmetic with a stand-in duration, so it
    # cannot poison its neighbours in a vmapped chunk; its status says what was wrong.
    beta = scenario_beta(scn)
    beta = jnp.where(jnp.isfinite(beta), beta, 0.0)
    # One profile table serves every stage and candidate: all share beta and T.
    table = plan_table(scn, beta, scn.duration)
    fs = cfg.fov_samples
    a_grid = jnp.asarray(cfg.a_values, scn.r0.dtype)
    n_grid = jnp.asarray(cfg.n_values, scn.r0.dtype)
    # Equal spacing is one more candidate of the grid's vmapped evaluation (one compiled copy).
    eq_times = equal_times(scn.duration, N, count)[None]
    # A planner's grid is small (its job is the Newton stage's starts): compact evaluation.
    grid, extra = _grid_core(
        scn,
        table,
        a_grid,
        n_grid,
        N,
        cfg.enforce_bounds,
        chunk=cfg.chunk,
        fov_samples=fs,
        extra_times=eq_times,
        compact=True,
        count=count,
    )
    equal = jax.tree_util.tree_map(lambda x: x[0], extra)
    if cfg.refine_steps:
        refined = _refine_logmap_core(
            scn,
            table,
            grid.best_a,
            grid.best_n,
            N,
            cfg.enforce_bounds,
            steps=cfg.refine_steps,
            lr=cfg.refine_lr,
            fov_samples=fs,
        )
    else:
        refined = _skipped_refinement(grid)
    start = tree_where(refined.plan.feasible, refined.plan, tree_where(grid.plan.feasible, grid.plan, equal))
    if count is not None and not bucket_supported(cfg):
        raise ValueError("config: plans with ghost slots need refine_steps = 0 and times_method 'newton'")
    starts = newton_starts(scn, grid, start, key, N, cfg, count=count) if pooled_newton(N, cfg, optimize) else None
    return _Prefix(equal, grid, refined, start, table, starts)


def _plan_suffix(scn: Scenario, key, pre: _Prefix, N: int, cfg: SolverConfig, optimize: bool, *, count=None, runs=None):
    """The time optimisation (its starts' final states ``runs`` if already run) and the
    choice of the best stage: the PlanResult of :func:`_plan_stages`."""
    invalid, unreachable = input_flags(scn)
    equal, grid, refined, start, table = pre.equal, pre.grid, pre.refined, pre.start, pre.table
    fs = cfg.fov_samples
    if pooled_newton(N, cfg, optimize):
        optimized = _newton_core(
            scn, table, pre.starts, N, cfg.newton.static(), cfg.newton.traced(scn.r0.dtype), fov_samples=fs,
            start_plan=start if fs == FOV_SAMPLES else None, count=count, finish=False, runs=runs,
        )  # fmt: skip
    elif optimize and N >= 3 and cfg.optimize_steps:
        optimized = _optimize_core(
            scn, table, start.times, key, N, cfg.starts, steps=cfg.optimize_steps, lr=cfg.optimize_lr, spread=cfg.spread, t_bounds=None, time_weight=0.0,
            fov_samples=fs,
        )  # fmt: skip
    else:
        optimized = refined
    cands = [equal, grid.plan, refined.plan, optimized.plan]
    if fs != FOV_SAMPLES:
        # A lighter search still reports exact numbers: every stage's plan is evaluated again
        # with the default field-of-view sampling, and the best is chosen from those.
        times = jnp.stack([p.times for p in cands])
        again = jax.vmap(lambda t: reported_plan(scn, t, table, True, FOV_SAMPLES, count))(times)
        cands = [jax.tree_util.tree_map(lambda x, i=i: x[i], again) for i in range(len(cands))]
    return _chosen((equal, grid, refined, optimized), cands, invalid=invalid, unreachable=unreachable)


def _chosen(stages, cands, *, invalid, unreachable) -> PlanResult:
    """The PlanResult of the stages' results (equal, grid, refined, optimized): the best
    exactly feasible of ``cands`` (the stages' Plans, in STAGES order)."""
    equal, grid, refined, optimized = stages
    fuels = jnp.stack([jnp.where(p.result == RESULTS.ok, p.total_dv, jnp.inf) for p in cands])
    k = jnp.argmin(fuels)
    best = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs)[k], *cands)
    code = jnp.where(jnp.isfinite(fuels[k]), RESULTS.ok, equal.result)
    code = jnp.where((code == RESULTS.ok) | (code == RESULTS.infeasible_constraints), code, equal.result)
    code = jnp.where(invalid, RESULTS.invalid_input, jnp.where(unreachable, RESULTS.unreachable_duration, code))
    return PlanResult(equal, grid, refined, optimized, best, k.astype(jnp.int32), code.astype(jnp.int32))


def finish_result(scn: Scenario, res: PlanResult, cfg: SolverConfig, count=None) -> PlanResult:
    """:func:`_plan_stages`'s result with every Plan it reports finished
    (:func:`glideslope_jax._fov_reported.finished_plan`: the stages' Plans and their starts, one
    vmapped call) and the best chosen again from them: the field-of-view maxima
    :func:`glideslope_jax.evaluate` gives the same times. A lighter configuration
    (``fov_samples`` below the default) has already evaluated its stages' Plans exactly.

    A program of its own in the planners: inside the stages' program it changed XLA's
    fusion of the Newton stage, whose rows then came out an ulp apart with the chunk's
    shape (tests/test_batch.py's chunk-size test)."""
    if cfg.fov_samples != FOV_SAMPLES:
        return res
    plans = [res.equal, res.grid.plan, res.refined.plan, res.refined.start_plan, res.optimized.plan,
             res.optimized.start_plan]  # fmt: skip
    done = finished_plan(scn, jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *plans), FOV_SAMPLES, count)
    e, gp, rp, rs, op, os_ = (jax.tree_util.tree_map(lambda x, i=i: x[i], done) for i in range(len(plans)))
    grid = res.grid._replace(plan=gp)
    refined = res.refined._replace(plan=rp, start_plan=rs)
    optimized = res.optimized._replace(plan=op, start_plan=os_)
    invalid, unreachable = input_flags(scn)
    return _chosen((e, grid, refined, optimized), [e, gp, rp, op], invalid=invalid, unreachable=unreachable)


def _skipped_refinement(grid: GridResult) -> RefineResult:
    """The (a, n) refinement's result when the configuration skips it: the grid's plan, no
    iterations."""
    p = grid.plan
    empty = jnp.zeros(0, p.total_dv.dtype)
    no = jnp.array(False)
    return RefineResult(
        p, p, jnp.stack([grid.best_a, grid.best_n]), no, no, jnp.zeros((), jnp.int32), jnp.full((), jnp.nan, empty.dtype),
        empty, empty, jnp.array(True), p.result,
    )  # fmt: skip


def bucket_supported(cfg: SolverConfig) -> bool:
    """Whether one compiled planner can serve several N with this configuration (ghost slots):
    the default Newton pipeline without the optax (a, n) refinement."""
    return cfg.refine_steps == 0 and cfg.times_method == "newton"


# (N, config, method, dtype) of the planners this process has compiled (for plan()'s message).
_COMPILED: set = set()


@functools.cache
def _single_planner(N, cfg, optimize):
    # The stages of one row as one program (benchmarks/bench_compile.py; plan() runs them as
    # two, _single_chain).
    return jit(lambda s, k: _plan_stages(s, k, N, cfg, optimize), fast_compile=True, cache_key=(N, cfg, optimize))


@functools.cache
def _single_chain(N, cfg, optimize):
    # plan()'s programs: the stages before the Newton stage, the rest of them (a
    # program each, so the first compiles while the second is traced), and the finish;
    # compiled together on the first call (_jit.chained). One scenario is one row of the
    # same traceable core the batch planner vmaps; Newton's method converges to the same
    # KKT point whatever the vector layout, so plan() and a batch row agree to the solver's
    # tolerance without planning padding copies.
    prefix = jit(
        lambda s, k: _plan_prefix(s, k, N, cfg, optimize), fast_compile=True, cache_key=("prefix", N, cfg, optimize)
    )
    suffix = jit(
        lambda s, k, p: _plan_suffix(s, k, p, N, cfg, optimize),
        fast_compile=True,
        cache_key=("suffix", N, cfg, optimize),
    )
    steps = [
        (prefix, lambda x, o: x),
        (suffix, lambda x, o: (*x, o[0])),
        (_single_finisher(N, cfg), lambda x, o: (x[0], o[1])),
    ]
    return chained(steps)


@functools.cache
def _single_finisher(N, cfg):
    # finish_result after the stages, as a program of its own (see there).
    del N  # part of the cache key only: the shapes follow N
    return jit(lambda s, r: finish_result(s, r, cfg), fast_compile=True, cache_key=("finish", cfg))


def plan(
    scn: Scenario,
    N: int = 6,
    *,
    method: str = "optimize",
    config: SolverConfig | None = None,
    seed: int = 0,
    throw: bool = True,
    progress: bool | None = None,
) -> PlanResult:
    """Plan a scenario end to end: beta, the (a, n) grid, (a, n) refinement, time optimisation.

    Args:
        scn: scenario (its duration is T). N: static number of impulses.
        method: ``"search"`` (the grid, then the (a, n) refinement when
            ``config.refine_steps`` > 0, as in :data:`PAPER_CONFIG`) or ``"optimize"`` (all
            stages).
        config: static :class:`SolverConfig`. seed: seed of the optimiser's random starts.
        throw: raise GlideslopeError when no stage gives a feasible plan or the input is bad.
        progress: say on stderr when a call compiles the planner (the first one per N,
            method and config in a process: about 10-30 s on 2 cores) and how long it took
            (default: when stderr is a terminal).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> r = plan(paper_approach(), 6, method="search")  # the default config: its grid alone
    >>> STAGES[int(r.stage)], round(float(r.best.total_dv), 4)
    ('grid', 18.4356)
    """
    if method not in ("search", "optimize"):
        raise ValueError(f"method: must be 'search' or 'optimize', got {method!r}")
    check_impulses(N)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed: must be an integer, got {seed!r}")
    config = SolverConfig() if config is None else config
    if not isinstance(config, SolverConfig):
        raise ValueError(f"config: must be a SolverConfig, got {type(config).__name__}")
    fn = _single_chain(int(N), config, method == "optimize")
    key = (int(N), config, method, jnp.result_type(scn.r0))
    say = key not in _COMPILED and (sys.stderr.isatty() if progress is None else progress)
    if say:
        print(f"glideslope_jax: compiling the planner for N={N} ({method}; once per process, about 10-30 s "
              "on 2 cores; JAX's persistent compilation cache makes later processes faster)",
              file=sys.stderr, flush=True)  # fmt: skip
        t0 = time.perf_counter()
    res = jax.block_until_ready(fn(scn, jax.random.PRNGKey(seed)))
    _COMPILED.add(key)
    if say:
        print(f"glideslope_jax: planner for N={N} ready ({time.perf_counter() - t0:.1f} s, planning included)",
              file=sys.stderr, flush=True)  # fmt: skip
    if throw:
        raise_for(res.result)
    return res
