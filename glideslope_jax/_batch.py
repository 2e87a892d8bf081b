"""Batch planning of many scenarios: vmapped chunks, split over every JAX device.

Every input row gets exactly one output row, in order. A row's failure (NaN input, an
unreachable duration, a singular arc, no feasible plan) is its status, never an exception,
and it cannot change another row: rows only meet inside elementwise vmapped arithmetic.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

# The executor's pieces, importable from here as before.
from ._executor import BatchResult as BatchResult
from ._executor import _batch_rows as _batch_rows
from ._executor import _Borrowed as _Borrowed
from ._executor import _chunks as _chunks
from ._executor import _close as _close
from ._executor import _pad as _pad
from ._executor import _progress as _progress
from ._executor import _run_chunks as _run_chunks
from ._executor import chunk_planner as chunk_planner
from ._executor import plan_group as plan_group
from ._executor import summarize as summarize
from ._lane_pool import POOL_ROWS as POOL_ROWS
from ._orbit import TargetOrbit
from ._pipeline import STAGES, SolverConfig, bucket_supported
from ._plan import FOV_SAMPLES, Plan, _evaluate, scenario_beta
from ._scenario import Scenario
from ._sharding import local_mesh, rows_program
from ._timing import MAX_IMPULSES, check_impulses


def stack_scenarios(scenarios) -> Scenario:
    """Stack a list of Scenario objects into one with a leading batch axis.

    If some targets are circular and some eccentric, the circular rows are given their orbit
    as a :class:`glideslope_jax.TargetOrbit` with e = 0 (:meth:`TargetOrbit.circular`), so the
    whole batch plans on Yamanaka-Ankersen dynamics, whose e = 0 numbers are the CW ones to
    about 1e-12 relative. (``glideslope batch`` plans the two kinds apart.)
    """
    scenarios = list(scenarios)
    if any(s.target is not None for s in scenarios) and any(s.target is None for s in scenarios):
        scenarios = [
            s if s.target is not None else s._replace(target=TargetOrbit.circular(s.mean_motion)) for s in scenarios
        ]
    return jax.tree_util.tree_map(_stack_rows, *scenarios)


def _stack_rows(*xs):
    # Concrete rows of one dtype stack on the host and go to the device once: jnp.stack of
    # thousands of arrays compiles a concatenation with that many operands (about 26 s for
    # 2,000 scenarios on 2 cores), once per row count. Anything else (tracers, weak types,
    # mixed dtypes) keeps jnp.stack's semantics.
    dtype = getattr(xs[0], "dtype", None)
    host = all(
        (isinstance(x, np.ndarray) or (isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer)
                                       and x.is_fully_addressable and not x.weak_type))
        and x.dtype == dtype
        for x in xs
    )  # fmt: skip
    if not host:
        return jnp.stack(xs)
    return jax.device_put(np.stack([np.asarray(x) for x in xs]))


BUCKETS = (2, 10, 16, 24, 32, 48, 64, MAX_IMPULSES)
"""Slot counts of the mixed-N planner: a row with N impulses is planned by the program of
the smallest bucket >= N, its slots after N ghosts (:func:`glideslope_jax.evaluate_on_table`),
so sampled rows with N from 4 to 10 compile one planner, not seven. One bucket for N = 3..10
rather than two (3..6, 7..10): with an empty compile cache, ``glideslope batch`` on 1,000
sampled rows took 46.1 s with one and 63.4 s with two; with the cache filled, 32.7 and
32.6 s (``benchmarks/bench_mixed_n.py``, the README's "Mixed N" table). :func:`plan_batch` takes other ``buckets``."""


def bucket_of(N, buckets=None) -> int:
    """The slot count (of ``buckets``, default :data:`BUCKETS`) that plans rows with N impulses."""
    return next(b for b in sorted({*(BUCKETS if buckets is None else buckets), MAX_IMPULSES}) if b >= int(N))


# Plan fields with one entry per impulse and per arc (the rest are per row).
_PER_IMPULSE = ("times", "positions", "v_minus", "v_plus", "dv", "dv_norm")
_PER_ARC = ("fov_arc_deg",)


def widen_plan(plan: Plan, impulses, width) -> Plan:
    """A batch of plans (B rows, NumPy) with ``width`` impulse slots: each row's slots after
    its own ``impulses`` (B,) are NaN (ghosts and padding alike)."""
    impulses = np.asarray(impulses)
    out = {}
    for name, x in zip(Plan._fields, plan):
        x = np.asarray(x)
        if name in _PER_IMPULSE or name in _PER_ARC:
            size, own = (width, impulses) if name in _PER_IMPULSE else (width - 1, impulses - 1)
            y = np.full((x.shape[0], size, *x.shape[2:]), np.nan, dtype=np.result_type(x, np.float32))
            k = min(size, x.shape[1])
            y[:, :k] = x[:, :k]
            y[np.arange(size)[None, :] >= own[:, None]] = np.nan
            x = y
        out[name] = x
    return Plan(**out)


def trim_plan(plan: Plan, N: int) -> Plan:
    """One row of a batch (NumPy, no batch axis) at its own size: N impulses, N - 1 arcs."""
    return Plan(**{
        k: (np.asarray(x)[:N] if k in _PER_IMPULSE else np.asarray(x)[: N - 1] if k in _PER_ARC else x)
        for k, x in zip(Plan._fields, plan)
    })  # fmt: skip


def _check_impulses(N, B):
    """N as an int or a (B,) int array of impulse counts; a ValueError naming ``impulses``."""

    if np.ndim(N) == 0:
        return check_impulses(N)
    arr = np.asarray(N)
    if arr.shape != (B,) or arr.dtype.kind not in "iu":
        raise ValueError(f"impulses: need one integer N per row, shape ({B},), got {arr.dtype} of shape {arr.shape}")
    for i, n in enumerate(arr.tolist()):
        check_impulses(n, row=i)
    return arr.astype(np.int64)


def plan_batch(
    scenarios: Scenario,
    N=6,
    *,
    method: str = "optimize",
    config: SolverConfig | None = None,
    seed: int = 0,
    chunk: int | None = None,
    devices=None,
    progress=None,
    buckets=None,
    client=None,
) -> BatchResult:
    """Plan a batch of scenarios end to end (beta, grid, (a, n) refinement, time optimisation).

    The rows may differ in geometry, duration, constraints and mean motion (all traced), and
    in N: with one N for every row one compiled planner serves the batch; with an N per row,
    rows are planned by the program of their bucket (:data:`BUCKETS`: N = 4..10 compile one
    program, not seven), whose slots after a row's own N impulses are ghosts with no impulse
    and no arc; the returned plans are exact for the row's own N. A bucket whose rows all
    have the same N runs that N's own program. Rows run in jitted,
    vmapped chunks of ``chunk`` (memory stays bounded whatever the batch size), each chunk's
    rows split over ``devices`` (default: all JAX devices), so a multi-GPU machine is used
    whole; every device runs the one-device planner's compiled programs (loaded once for all
    of them, not compiled again), so a row's numbers do not depend on the number of devices. In a multi-controller job (``jax.distributed``; every
    process calls with the same batch) each process plans its share of the chunks on its own
    devices and every process gets every row, bit for bit as one process would plan it. Every row uses the same random key, so with one N a
    row's answer equals :func:`glideslope_jax.plan` of that scenario with the same seed and
    config (to the Newton stage's tolerance: plan() runs the same core on one row); in a
    bucket its random starts are drawn for the bucket's slots, so it can end in another of
    the Newton stage's local optima.

    Args:
        scenarios: Scenario with a leading batch axis B (see :func:`stack_scenarios`).
        N: static number of impulses, or (B,) ints, one per row (2 to MAX_IMPULSES).
        method: "search" or "optimize".
        config: static SolverConfig (default ``SolverConfig()``, as :func:`glideslope_jax.plan`);
            with a per-row N, a configuration with the optax (a, n) refinement or Adam times
            (:data:`PAPER_CONFIG`, :data:`ADAM_CONFIG`) compiles one planner per distinct N.
        seed: optimiser seed.
        chunk: rows per compiled chunk (rounded down to a multiple of 4 x the device count, at
            least that; with the Newton stage at most :data:`POOL_ROWS` per device). Default
            ``POOL_ROWS`` (128) x the device count: the Newton stage's pool program's rows.
        progress: show a tqdm bar (default: when stderr is a terminal), or a tqdm bar of
            yours to move (left open).
        buckets: slot counts of the mixed-N programs (default :data:`BUCKETS`; the largest
            impulse count is always one).
        client: a ``distributed.Client``: each chunk of ``chunk`` rows is planned as a task on
            its cluster's workers (each compiles the planner once), the rows coming back bit
            for bit as here, in order; a lost worker's chunks are run again
            (:mod:`glideslope_jax._dask`; ``pip install "glideslope_jax[dask]"``).
            ``devices`` is then the workers' own.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> b = plan_batch(stack_scenarios([paper_approach(), paper_approach(6000.0)]), 6, chunk=2)
    >>> b.status.tolist()
    [0, 0]
    """
    if method not in ("search", "optimize"):
        raise ValueError(f"method: must be 'search' or 'optimize', got {method!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed: must be an integer, got {seed!r}")
    if chunk is not None and (not isinstance(chunk, (int, np.integer)) or isinstance(chunk, bool) or chunk < 1):
        raise ValueError(f"chunk: must be a positive integer (rows per compiled chunk), got {chunk!r}")
    if np.ndim(scenarios.r0) != 2:
        raise ValueError("scenarios: need a batch axis (build it with stack_scenarios)")
    B = int(np.shape(scenarios.r0)[0])
    if B == 0:
        raise ValueError("scenarios: the batch is empty")
    N = _check_impulses(N, B)
    config = SolverConfig() if config is None else config
    mesh = local_mesh(devices)
    chunk = POOL_ROWS * mesh.devices.size if chunk is None else chunk
    key = jax.random.PRNGKey(seed)
    optimize = method == "optimize"
    if np.ndim(N) == 0:
        bar = _progress(B, f"planning N={N}", progress)
        out = _plan_group(
            scenarios, None, N, config, optimize, mesh, chunk=chunk, key=key, bar=bar, client=client, seed=seed
        )
        _close(bar)
        return out
    # One group per bucket (or per N, where the configuration cannot share a program).
    share = bucket_supported(config)
    slots = np.array([bucket_of(n, buckets) for n in N]) if share else N
    groups = sorted(set(slots.tolist()))
    bar = _progress(B, "planning", progress)
    parts, width = [], int(N.max())
    for g in groups:
        idx = np.flatnonzero(slots == g)
        # A bucket whose rows all have one N runs that N's own program: no ghost slots to
        # carry, and the program plan_batch(scenarios, N) compiles (shared with it).
        own = share and np.all(N[idx] == N[idx[0]])
        size = int(N[idx[0]]) if own else int(g)
        if bar is not None:
            bar.set_description(f"planning N<={g}" if share and not own else f"planning N={size}")
        sub = jax.tree_util.tree_map(lambda x, idx=idx: np.asarray(x)[idx], scenarios)
        counts = N[idx].astype(np.int32) if share and not own else None
        res = _plan_group(
            sub, counts, size, config, optimize, mesh, chunk=chunk, key=key, bar=bar, client=client, seed=seed
        )
        res = res._replace(best=widen_plan(res.best, N[idx], width), impulses=N[idx])
        parts.append((idx, res))
    _close(bar)
    order = np.argsort(np.concatenate([idx for idx, _ in parts]), kind="stable")
    cat = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[order], *[r for _, r in parts])
    return cat


def _plan_group(scenarios, counts, N, config, optimize, mesh, *, chunk, key, bar, client=None, seed=0):
    """One compiled planner over every row of ``scenarios`` in chunks; ``counts`` (rows,)
    int32 impulse counts for a bucket's planner (ghost slots up to N), or None. With a Dask
    ``client`` the chunks are its tasks (``key`` is then made from ``seed`` on the workers)."""
    if client is not None:
        from ._dask import plan_group_on

        return plan_group_on(client, scenarios, counts, N, config, optimize, chunk=chunk, seed=seed, bar=bar)
    return plan_group(scenarios, counts, N, config, optimize, mesh, chunk=chunk, key=key, bar=bar)


@functools.cache
def _eval_fn(mesh, fov_samples):
    def one(scn, times):
        beta = scenario_beta(scn, times[-1])
        return _evaluate(scn, times, jnp.where(jnp.isfinite(beta), beta, 0.0), True, fov_samples)

    return rows_program(jax.vmap(one), mesh, (True, True), cache_key=("evaluate_batch", fov_samples))


def evaluate_batch(
    scenarios: Scenario, times, *, chunk=256, devices=None, fov_samples=FOV_SAMPLES, progress=None
) -> Plan:
    """Evaluate given firing times for a batch of scenarios; (B, N) times [s] -> Plan with (B,) axis.

    Never raises: each row's ``result`` says what, if anything, was wrong with it.
    """
    if np.ndim(scenarios.r0) != 2:
        raise ValueError("scenarios: need a batch axis (build it with stack_scenarios)")
    try:
        times = np.asarray(times, dtype=np.asarray(scenarios.r0).dtype)
    except (TypeError, ValueError):
        raise ValueError("times: must be a (B, N) array of numbers") from None
    if times.ndim != 2 or not 2 <= times.shape[1] <= MAX_IMPULSES:
        raise ValueError(f"times: need shape (B, N) with 2 <= N <= {MAX_IMPULSES}, got {times.shape}")
    if times.shape[0] != np.shape(scenarios.r0)[0]:
        raise ValueError(f"times: {times.shape[0]} rows for {np.shape(scenarios.r0)[0]} scenarios")
    mesh = local_mesh(devices)
    ndev = mesh.devices.size
    B = times.shape[0]
    chunk, spans = _chunks(B, chunk, ndev)
    fn, shard = _eval_fn(mesh, fov_samples)
    bar = _progress(B, f"evaluating N={times.shape[1]}", progress)
    outs = _run_chunks(lambda lo, hi: fn(*jax.device_put(_pad((scenarios, times), lo, hi, chunk), shard)), spans, bar)
    _close(bar)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


__all__ = [
    "BUCKETS",
    "BatchResult",
    "plan_batch",
    "evaluate_batch",
    "stack_scenarios",
    "summarize",
    "STAGES",
    "trim_plan",
]
