"""Many rows' starts of the interior-point Newton stage through one pool of lanes.

Vmapped over a chunk's rows, :func:`glideslope_jax._interior._interior_point` runs every
lane (a row's start) until the chunk's slowest lane stops: each iteration costs every lane,
finished or not (``benchmarks/newton_lanes.py``: a quarter of the lanes reach the iteration
cap, so a chunk always runs to it, while a lane stops after 18 iterations on average). Here
a fixed pool of lanes works through a queue of every row's starts instead: a lane whose
start stops takes the next start from the queue, so the pool's iterations follow the
starts' total work, not the slowest lane's.

A start's iterations do not depend on the lane it runs in, its neighbours in the pool or
the pool's queue, up to rounding: the batch planners run the pool as a program of its own
(:func:`glideslope_jax._executor.newton_pool`) whose inputs are padded to POOL_ROWS rows
per device, so one compiled pool serves every chunk size, and ``tests/test_batch.py``'s 32
sampled rows come out bit for bit the same in chunks of 32 and of 4. It is not bit for bit
by construction: XLA's CPU code can round a step by the lane it runs in (the README's
"Batches, GPUs and several hosts"; ``benchmarks/chunk_independence.py`` finds some N = 7
rows apart).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

POOL_LANES = 64
"""Lanes of the pool: starts run at once, whatever the chunk's number of starts (a lane with
no start left idles)."""

POOL_ROWS = 128
"""Rows of a chunk's pool program (per device): a chunk with fewer rows is padded to it, so
every chunk size runs one program."""

REFILL = 16
"""Lanes refilled per iteration at most (a stopped lane waits an iteration beyond that):
each refill gathers its row's data (the profile table), so the refills are a few rows'
gather, not the pool's."""


def pooled_starts(solver_of, data, x0s, nrows=None, *, lanes=POOL_LANES, refill=REFILL):
    """Flat pool of ``lanes`` lanes over the starts of the first ``nrows`` rows (default all;
    a traced int: the rows after it are a chunk's padding, whose results are left zero). The
    batch planners hand it POOL_ROWS rows per device
    (:func:`glideslope_jax._executor.pool_inputs` pads them), so its program has one shape."""
    S, K, n = x0s.shape
    nrows = jnp.asarray(S if nrows is None else nrows, jnp.int32)
    data, x0s, nrows = lax.optimization_barrier((data, x0s, nrows))
    Q = S * K
    nq = nrows * K
    B, F = lanes, min(refill, lanes)
    X = x0s.reshape(Q, n)

    def row_data(jobs):
        return jax.tree_util.tree_map(lambda a: a[jobs // K], data)

    def starts(jobs, d):
        return jax.vmap(lambda x, dd: solver_of(dd)[0](x))(X[jobs], d)

    jobs0 = jnp.arange(B, dtype=jnp.int32)
    first = jnp.minimum(jobs0, nq - 1)
    d0 = row_data(first)
    s0 = starts(first, d0)
    results = jax.tree_util.tree_map(lambda a: jnp.zeros((Q,) + a.shape[1:], a.dtype), s0)

    def step(carry):
        state, job, d, results, nxt = carry
        active = (job < Q) & ~state.done
        new = jax.vmap(lambda s, dd: solver_of(dd)[1](s))(state, d)
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(_rows(active, a), a, b), new, state)
        stopped = (job < Q) & state.done
        where = jnp.where(stopped, job, Q)
        results = jax.tree_util.tree_map(lambda r, a: r.at[where].set(a, mode="drop"), results, state)
        job = jnp.where(stopped, Q, job)
        free = jnp.nonzero(job >= Q, size=F, fill_value=B)[0]
        take = nxt + jnp.arange(F, dtype=jnp.int32)
        ok = (free < B) & (take < nq)
        take = jnp.minimum(take, nq - 1)
        to = jnp.where(ok, free, B)
        d_new = row_data(take)
        put = lambda a, b: a.at[to].set(b, mode="drop")  # noqa: E731
        d = jax.tree_util.tree_map(put, d, d_new)
        state = jax.tree_util.tree_map(put, state, starts(take, d_new))
        job = put(job, take)
        return state, job, d, results, nxt + jnp.sum(ok, dtype=jnp.int32)

    def running(carry):
        _, job, _, _, nxt = carry
        return jnp.any(job < Q) | (nxt < nq)

    job0 = jnp.where(jobs0 < nq, jobs0, Q)
    carry = (s0, job0, d0, results, jnp.minimum(B, nq).astype(jnp.int32))
    out = lax.while_loop(running, step, carry)[3]
    return jax.tree_util.tree_map(lambda a: a.reshape((S, K) + a.shape[1:]), out)


def _rows(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))
