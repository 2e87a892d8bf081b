"""The batch executor: a batch's rows in fixed-shape chunks (padded, rows in groups of
ROW_GROUP per device), one compiled chunk planner per configuration, the chunks of a
multi-controller job shared among its processes, and the progress bar.

:mod:`._batch` (the public batch API) and :mod:`._dask` (chunks as cluster tasks) both run
on it, and :mod:`._montecarlo` runs its chunks of runs through :func:`run_local_chunks`; it
imports none of them.
"""

from __future__ import annotations

import functools
import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from ._jit import chained
from ._lane_pool import LANE_PAD, POOL_ROWS, pooled_starts
from ._newton import NewtonConfig, newton_problem
from ._pipeline import _plan_prefix, _plan_stages, _plan_suffix, _Prefix, finish_result, pooled_newton
from ._plan import FOV_SAMPLES, Plan
from ._results import RESULTS
from ._scenario import Scenario
from ._sharding import ROW_GROUP, device_mesh, rows_program


class BatchResult(NamedTuple):
    """One row per input scenario, in input order (NumPy arrays, leading axis B).

    Attributes:
        status: (B,) int32 result codes (RESULTS: ok, unreachable_duration,
            infeasible_constraints, invalid_input, singular_arc, not_converged).
        best: Plan with a leading (B,) axis: the best plan of each row.
        stage: (B,) int32, which stage gave it (STAGES: equal, grid, refined, optimized).
        stage_dv: (B, 4) total dv of each stage's plan [m/s] (NaN where not feasible).
        grid_an: (B, 2) the grid's best (a, n). refined_an: (B, 2) after refinement.
        iterations: (B,) optimiser steps of the last stage. final_penalty: (B,) its smoothed
            penalty (``times_method="adam"``; NaN for Newton). kkt_residual: (B,) the Newton
            stage's scaled KKT residual (NaN for Adam). converged: (B,) bool.
        impulses: (B,) int, each row's N. With mixed N the per-impulse fields of ``best``
            have the batch's largest N slots, NaN after a row's own N impulses (N - 1 arcs);
            :func:`glideslope_jax.trim_plan` gives a row's plan at its own size.
    """

    status: np.ndarray
    best: Plan
    stage: np.ndarray
    stage_dv: np.ndarray
    grid_an: np.ndarray
    refined_an: np.ndarray
    iterations: np.ndarray
    final_penalty: np.ndarray
    kkt_residual: np.ndarray
    converged: np.ndarray
    impulses: np.ndarray

    def summary(self) -> str:
        """Counts per status and fuel quantiles of the ok rows, in words."""
        return summarize(self.status, self.best.total_dv)


def summarize(status, total_dv) -> str:
    status = np.asarray(status)
    lines = [f"{status.size} scenarios"]
    for r in RESULTS:
        k = int(np.sum(status == r))
        if k:
            lines.append(f"  {r.name:<24s}{k:8d}")
    ok = np.asarray(total_dv)[status == RESULTS.ok]
    if ok.size:
        q = np.quantile(ok, [0.0, 0.05, 0.5, 0.95, 1.0])
        lines.append(
            "  total dv of ok rows [m/s]: min {:.4g}, 5% {:.4g}, median {:.4g}, 95% {:.4g}, max {:.4g}".format(*q)
        )
    return "\n".join(lines)


def newton_inputs(scn: Scenario, table, starts, start: Plan, N: int, *, newton: NewtonConfig, fov_samples, count=None):
    """The Newton stage's problem of one row (:func:`glideslope_jax._newton.newton_problem`)
    from its profile table, start times and start Plan (:func:`_plan_prefix`'s): (data,
    start points, static solver). It reads no other setting than ``newton`` and
    ``fov_samples``, so one pool program serves every configuration that shares them."""
    return newton_problem(
        scn, table, starts, N, newton.static(), newton.traced(scn.r0.dtype), fov_samples=fov_samples,
        start_plan=start if fov_samples == FOV_SAMPLES else None, count=count,
    )  # fmt: skip


class PoolInputs(NamedTuple):
    """A chunk's rows as the Newton stage's pool reads them (:func:`pool_inputs`), padded to
    POOL_ROWS rows per device: the pool's program then has one shape whatever the chunk."""

    scns: Scenario
    table: object
    starts: object
    start: Plan
    real: jnp.ndarray
    counts: object


def pool_inputs(scns: Scenario, pre: _Prefix, real, counts=None) -> PoolInputs:
    """A block of rows' :class:`PoolInputs` from :func:`_plan_prefix`'s (vmapped) results:
    ``real`` (rows,) bool, False on a chunk's padding rows; ``counts`` a bucket's impulse
    counts. The rows are padded to POOL_ROWS with copies of the first (not real: their
    starts are not run)."""
    R = real.shape[0]
    pad = lambda a: jnp.concatenate([a, jnp.repeat(a[:1], POOL_ROWS - R, axis=0)])  # noqa: E731
    rows = jax.tree_util.tree_map(pad, (scns, pre.table, pre.starts, pre.start, counts))
    return PoolInputs(*rows[:4], jnp.concatenate([real, jnp.zeros(POOL_ROWS - R, bool)]), rows[4])


def newton_pool(inp: PoolInputs, N: int, newton: NewtonConfig, fov_samples, *, lane_pad=LANE_PAD):
    """A block of rows' Newton starts (:func:`pool_inputs`) through one pool of lanes
    (:func:`glideslope_jax._lane_pool.pooled_starts`, ``lane_pad`` idle lanes after its
    own): the final states (POOL_ROWS, K, ...), :func:`_plan_suffix`'s ``runs`` (its first
    rows). The rows that are not real are not run."""
    one = lambda s, t, st, sp, c: newton_inputs(s, t, st, sp, N, newton=newton, fov_samples=fov_samples, count=c)[:2]  # noqa: E731
    rows = (inp.scns, inp.table, inp.starts, inp.start)
    if inp.counts is None:
        data, x0s = jax.vmap(lambda *r: one(*r, None))(*rows)
    else:
        data, x0s = jax.vmap(one)(*rows, inp.counts)
    first = jax.tree_util.tree_map(lambda x: x[0], (*rows, inp.counts))
    solver = newton_inputs(*first[:4], N, newton=newton, fov_samples=fov_samples, count=first[4])[2]
    return pooled_starts(solver, data, x0s, jnp.sum(inp.real, dtype=jnp.int32), pad=lane_pad)


@functools.cache
def chunk_planner(N, cfg, optimize, mesh, bucket=False):
    """The compiled planner of one chunk: vmap(_plan_core) on ``mesh``'s rows
    (:func:`glideslope_jax._sharding.rows_program`; :func:`plan_group` builds it for a
    one-device mesh and runs it on every device), as programs run one after the other: the
    stages (with the Newton stage's starts run by a pool of lanes in a program of their own
    between the stages before and after it, :func:`glideslope_jax._executor.newton_pool`),
    then the finish of the Plans they report (see
    :func:`glideslope_jax._pipeline.finish_result`).

    With a multiple of ROW_GROUP rows per device, a row's result does not depend on the
    chunk it is planned in. The planner takes (scenarios, key, real): ``real`` (rows,) bool,
    False on the chunk's padding rows, whose Newton starts the pool skips (their results are
    discarded). ``bucket``: it takes each row's impulse count (ghost slots up to N) as a
    fourth, (rows,) int32, argument.
    """
    key = (N, cfg, optimize, bucket)
    c_ax = (0,) if bucket else ()
    c_sp = (True,) if bucket else ()
    fin = rows_program(jax.vmap(lambda s, r, *c: finish_result(s, r, cfg, *c)), mesh, (True, True, *c_sp),
                       cache_key=("chunk_finisher", N, cfg, bucket))[0]  # fmt: skip
    if not pooled_newton(N, cfg, optimize):
        fn = jax.vmap(lambda s, k, *c: _plan_stages(s, k, N, cfg, optimize, *c), in_axes=(0, None, *c_ax))
        stages, shard = rows_program(fn, mesh, (True, False, *c_sp), cache_key=("chunk_planner", *key))
        # x: the planner's arguments (s, k, real, *c); o: the outputs of the programs before.
        return chained([(stages, lambda x, o: (x[0], x[1], *x[3:])), (fin, lambda x, o: (x[0], o[0], *x[3:]))]), shard
    pre_fn = jax.vmap(lambda s, k, *c: _plan_prefix(s, k, N, cfg, optimize, *c), in_axes=(0, None, *c_ax))

    def prefix_fn(s, k, r, *c):
        # The stages before the Newton stage, and the rows the pool reads, padded to its rows.
        pre = pre_fn(s, k, *c)
        return pre, pool_inputs(s, pre, r, *c)

    prefix, shard = rows_program(prefix_fn, mesh, (True, False, True, *c_sp), cache_key=("chunk_prefix", *key))
    # The pool reads only the Newton stage's settings and always has POOL_ROWS rows per
    # device: one program (and one compile) for every chunk size and for configurations
    # that differ only before the Newton stage.
    pool = rows_program(lambda inp: newton_pool(inp, N, cfg.newton, cfg.fov_samples), mesh, (True,),
                        cache_key=("chunk_pool", N, cfg.newton, cfg.fov_samples, bucket, mesh))[0]  # fmt: skip

    def suffix_fn(s, k, p, r, *c):
        r = jax.tree_util.tree_map(lambda a: a[: s.r0.shape[0]], r)  # the chunk's rows of the pool's
        return jax.vmap(
            lambda s, k, p, r, *c: _plan_suffix(s, k, p, N, cfg, optimize, count=c[0] if c else None, runs=r),
            in_axes=(0, None, 0, 0, *c_ax),
        )(s, k, p, r, *c)

    suffix = rows_program(suffix_fn, mesh, (True, False, True, True, *c_sp), cache_key=("chunk_suffix", *key))[0]

    steps = [
        (prefix, lambda x, o: x),
        (pool, lambda x, o: (o[0][1],)),
        (suffix, lambda x, o: (x[0], x[1], o[0][0], o[1], *x[3:])),
        (fin, lambda x, o: (x[0], o[2], *x[3:])),
    ]
    return chained(steps), shard


def chunk_rows(N, cfg, optimize, chunk, ndev):
    """The chunk size a planner uses for ``chunk`` requested rows: a pooled Newton stage plans
    at most :data:`glideslope_jax._lane_pool.POOL_ROWS` rows per device at once (its pool's
    program has that many rows' slots)."""
    return min(chunk, POOL_ROWS * ndev) if pooled_newton(N, cfg, optimize) else chunk


def _batch_rows(r, optimize):
    """BatchResult fields from a chunk's PlanResult (NumPy arrays)."""
    stage_dv = np.stack(
        [
            np.where(p.result == RESULTS.ok, p.total_dv, np.nan)
            for p in (r.equal, r.grid.plan, r.refined.plan, r.optimized.plan)
        ],
        axis=1,
    )
    last = r.optimized if optimize else r.refined
    nan = np.full(np.shape(last.iterations), np.nan)
    return (
        r.result, r.best, r.stage, stage_dv, np.stack([r.grid.best_a, r.grid.best_n], axis=1), r.refined.params[:, :2],
        last.iterations, getattr(last, "final_penalty", nan), getattr(last, "kkt_residual", nan), last.converged,
        np.full(np.shape(r.result), np.asarray(r.best.times).shape[-1]),
    )  # fmt: skip


def _chunks(B, chunk, ndev):
    group = ROW_GROUP * ndev
    chunk = max(group, (chunk // group) * group)
    return chunk, [(i, min(i + chunk, B)) for i in range(0, B, chunk)]


def _pad(tree, lo, hi, size):
    # Short last chunk: pad with copies of its first row (discarded afterwards), so every
    # chunk has the one compiled shape.
    idx = np.arange(lo, hi)
    idx = np.concatenate([idx, np.full(size - idx.size, lo)])
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], tree)


class _Borrowed(NamedTuple):
    """A caller's progress bar, used and left open (the caller's loop spans several calls)."""

    bar: object

    def update(self, n):
        self.bar.update(n)

    def set_description(self, desc):
        self.bar.set_description(desc)

    def close(self):
        pass


def _progress(total, desc, progress, unit="scenario"):
    """A tqdm bar on stderr: ``progress`` True/False, None (when stderr is a terminal), or a
    bar of the caller's to move (not closed here)."""
    if hasattr(progress, "update"):
        return _Borrowed(progress)
    if progress is None:
        progress = sys.stderr.isatty()
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is a dependency, but a bare loop is still correct
        return None
    return tqdm(total=total, desc=desc, unit=unit, disable=not progress, file=sys.stderr)


def plan_group(scenarios, counts, N, config, optimize, mesh, *, chunk, key, bar):
    """One compiled planner over every row of ``scenarios`` in chunks on this process's
    ``mesh``; ``counts`` (rows,) int32 impulse counts for a bucket's planner (ghost slots up
    to N), or None. (A Dask worker runs this for its chunk: :mod:`glideslope_jax._dask`.)

    On several devices each runs its share of a chunk's rows with the one-device planner's
    programs, compiled once and loaded once for all of them (``chained(...).over``): a row's
    numbers are then those of a one-device run bit for bit, whatever the devices (the planner
    split over the devices by XLA's partitioner, the fallback, was compiled otherwise and
    rounded some Newton steps differently)."""
    B = int(np.shape(scenarios.r0)[0])
    devices = list(mesh.devices.flat)
    ndev = len(devices)
    chunk, spans = _chunks(B, chunk_rows(int(N), config, optimize, chunk, ndev), ndev)
    bucket = counts is not None
    fn, shard = chunk_planner(int(N), config, optimize, mesh, bucket)
    if ndev > 1:
        fn = chunk_planner(int(N), config, optimize, device_mesh(devices[:1]), bucket)[0].over(devices, fn)
    whole = jax.device_put(key, NamedSharding(mesh, PartitionSpec()))

    def run(lo, hi):
        # The chunk's padding rows (after its hi - lo real ones) skip the Newton stage's pool.
        real = jax.device_put(np.arange(chunk) < hi - lo, shard)
        if counts is None:
            return fn(jax.device_put(_pad(scenarios, lo, hi, chunk), shard), whole, real)
        part, c = jax.device_put(_pad((scenarios, counts), lo, hi, chunk), shard)
        return fn(part, whole, real, c)

    outs = []
    for (lo, hi), res in zip(spans, _run_chunks(run, spans, bar)):
        row = _batch_rows(res, optimize)
        if counts is not None:
            row = (*row[:-1], np.asarray(counts[lo:hi]))
        outs.append(row)
    cat = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)
    return BatchResult(*cat)


def run_local_chunks(run, spans, bar):
    """``run(lo, hi)`` of every chunk (lo, hi), in order, on this process alone: each result
    as a NumPy tree cut to the chunk's hi - lo rows, ``bar.update(hi - lo)`` after each (the
    batch in a single process, and the Monte Carlo)."""
    outs = []
    for lo, hi in spans:
        outs.append(jax.tree_util.tree_map(lambda x, n=hi - lo: np.asarray(x)[:n], run(lo, hi)))
        if bar is not None:
            bar.update(hi - lo)
    return outs


def _run_chunks(run, spans, bar):
    """``run(lo, hi)`` of every chunk (lo, hi) as NumPy trees cut to the chunk's rows, in order.

    In a multi-controller job (``jax.distributed``, P processes, every one calling with the
    same batch) process p runs the chunks k with k % P == p on its own devices, and every
    process gets every chunk's result (``multihost_utils.process_allgather``; on CPUs that
    needs ``jax_cpu_collectives_implementation = "gloo"``). A chunk holds the same rows
    either way, so a row's numbers do not depend on the process layout.
    """
    P, me = jax.process_count(), jax.process_index()
    if P == 1:
        return run_local_chunks(run, spans, bar)
    from jax.experimental import multihost_utils

    mine = spans[me::P]
    local = []
    for lo, hi in mine:
        local.append(jax.tree_util.tree_map(np.asarray, run(lo, hi)))
        if bar is not None:
            bar.update(hi - lo)
    # Every process sends as many (full, padded) chunks: a process short of one sends a
    # copy of a chunk it was not given, which nobody reads.
    per = -(-len(spans) // P)
    while len(local) < per:
        local.append(jax.tree_util.tree_map(np.asarray, run(*spans[0])))
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *local)
    # As bytes: one dtype for the collective whatever the field's (bool, int32, float64).
    as_bytes = lambda x: np.ascontiguousarray(x).view(np.uint8).reshape(*x.shape[:2], -1)  # noqa: E731
    got = multihost_utils.process_allgather(jax.tree_util.tree_map(as_bytes, stacked), tiled=False)
    every = jax.tree_util.tree_map(  # (P, per, chunk, ...)
        lambda g, x: np.ascontiguousarray(g).view(x.dtype).reshape(P, *x.shape), got, stacked
    )
    if bar is not None:
        bar.update(sum(hi - lo for lo, hi in spans) - sum(hi - lo for lo, hi in mine))
    return [
        jax.tree_util.tree_map(lambda x, k=k, n=hi - lo: np.asarray(x)[k % P, k // P][:n], every)
        for k, (lo, hi) in enumerate(spans)
    ]


def _close(bar):
    if bar is not None:
        bar.close()
