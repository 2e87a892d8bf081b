"""Many rows' starts of the interior-point Newton stage through one pool of lanes.

Vmapped over a chunk's rows, :func:`glideslope_jax._interior._interior_point` runs every
lane (a row's start) until the chunk's slowest lane stops: each iteration costs every lane,
finished or not (``benchmarks/newton_lanes.py``: a quarter of the lanes reach the iteration
cap, so a chunk always runs to it, while a lane stops after 18 iterations on average). Here
a fixed pool of lanes works through a queue of every row's starts instead: a lane whose
start stops takes the next start from the queue, so the pool's iterations follow the
starts' total work, not the slowest lane's.

A start's iterations do not depend on the lane it runs in, its neighbours in the pool or
the pool's queue: the batch planners run the pool as a program of its own
(:func:`glideslope_jax._executor.newton_pool`) whose inputs are padded to POOL_ROWS rows
per device, so one compiled pool serves every chunk size, and the last lanes, which XLA's
CPU code runs in scalar code instead of vectorised, are idle (:data:`LANE_PAD`;
``benchmarks/pool_lanes.py``). ``tests/test_batch.py``'s 32 sampled rows come out bit for
bit the same in chunks of 32 and of 4.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax

POOL_LANES = 60
"""Lanes of the pool: starts run at once, whatever the chunk's number of starts (a lane with
no start left idles)."""

POOL_ROWS = 128
"""Rows of a chunk's pool program (per device): a chunk with fewer rows is padded to it, so
every chunk size runs one program."""

LANE_PAD = 4
"""Lanes after the pool's that never take a start. XLA's CPU code runs some of a vmapped
derivative pass's loops vectorised over the lanes but the last four (four float64 lanes of
the 256-bit vectors XLA prefers on x86) in scalar code, which rounds them otherwise
(``benchmarks/pool_lanes.py``: without them 10 of 32 sampled rows' starts end elsewhere in
a block of 4 rows than in the block of 32); idle there, they leave every start's iterates
independent of its lane. 60 + 4 lanes keep the 64 the pool was measured with; the queue's
starts go to the 60."""

REFILL = 16
"""Lanes refilled per iteration at most (a stopped lane waits an iteration beyond that):
each refill gathers its row's data (the profile table), so the refills are a few rows'
gather, not the pool's."""


def pooled_starts(solver_of, data, x0s, nrows=None, *, lanes=POOL_LANES, refill=REFILL, pad=LANE_PAD):
    """Flat pool of ``lanes`` lanes (and ``pad`` idle ones after them, :data:`LANE_PAD`) over
    the starts of the first ``nrows`` rows (default all; a traced int: the rows after it are a
    chunk's padding, whose results are left zero). The batch planners hand it POOL_ROWS rows
    per device (:func:`glideslope_jax._executor.pool_inputs` pads them), so its program has
    one shape."""
    S, K, n = x0s.shape
    nrows = jnp.asarray(S if nrows is None else nrows, jnp.int32)
    data, x0s, nrows = lax.optimization_barrier((data, x0s, nrows))
    Q = S * K
    nq = nrows * K
    B, F = lanes + pad, min(refill, lanes)
    real_lane = jnp.arange(B) < lanes
    X = x0s.reshape(Q, n)
    # The rows' data and the lanes' states move between the queue, the lanes and the results
    # as a few arrays (_Packed): XLA's CPU code writes each scatter as a loop of its own, and a
    # leaf at a time the pool had some ninety of them. In a few arrays its compile takes about
    # a tenth less CPU, and a 256-row batch's first call went 20.0 -> 18.2 s
    # (benchmarks/bench_batch_ab.py, mean of four runs), its rows/s the same.
    packed = _Packed(data)
    rows = packed.pack(data)

    def row_data(jobs):
        return [a[jobs // K] for a in rows]

    def starts(jobs, d):
        return jax.vmap(lambda x, dd: solver_of(dd)[0](x))(X[jobs], packed.unpack(d))

    jobs0 = jnp.arange(B, dtype=jnp.int32)
    first = jnp.minimum(jobs0, nq - 1)
    d0 = row_data(first)
    s0 = starts(first, d0)
    lanes_of = _Packed(s0)
    results = [jnp.zeros((Q,) + a.shape[1:], a.dtype) for a in lanes_of.pack(s0)]

    def step(carry):
        state, job, d, results, nxt = carry
        active = (job < Q) & ~state.done
        new = jax.vmap(lambda s, dd: solver_of(dd)[1](s))(state, packed.unpack(d))
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(_rows(active, a), a, b), new, state)
        stopped = (job < Q) & state.done
        where = jnp.where(stopped, job, Q)
        packed_state = lanes_of.pack(state)
        results = [r.at[where].set(a, mode="drop") for r, a in zip(results, packed_state)]
        job = jnp.where(stopped, Q, job)
        free = jnp.nonzero((job >= Q) & real_lane, size=F, fill_value=B)[0]
        take = nxt + jnp.arange(F, dtype=jnp.int32)
        ok = (free < B) & (take < nq)
        take = jnp.minimum(take, nq - 1)
        to = jnp.where(ok, free, B)
        d_new = row_data(take)
        put = lambda a, b: a.at[to].set(b, mode="drop")  # noqa: E731
        d = [put(a, b) for a, b in zip(d, d_new)]
        fresh = lanes_of.pack(starts(take, d_new))
        state = lanes_of.unpack([put(a, b) for a, b in zip(packed_state, fresh)])
        job = put(job, take)
        return state, job, d, results, nxt + jnp.sum(ok, dtype=jnp.int32)

    def running(carry):
        _, job, _, _, nxt = carry
        return jnp.any(job < Q) | (nxt < nq)

    job0 = jnp.where((jobs0 < nq) & real_lane, jobs0, Q)
    carry = (s0, job0, d0, results, jnp.minimum(lanes, nq).astype(jnp.int32))
    out = lanes_of.unpack(lax.while_loop(running, step, carry)[3])
    return jax.tree_util.tree_map(lambda a: a.reshape((S, K) + a.shape[1:]), out)


class _Packed:
    """A pytree of arrays with one leading axis as a few (L, size) arrays, and back (data
    movement only: the same values): its small leaves one array per dtype, each leaf of more
    than BIG values per row an array of its own (a profile table's column, read where it is
    instead of sliced out of a larger one). Built from an example tree; packs and unpacks
    trees of its structure and trailing shapes, whatever the leading axis."""

    BIG = 256

    def __init__(self, tree):
        leaves, self.treedef = jax.tree_util.tree_flatten(tree)
        groups, self.slots = {}, []
        for i, a in enumerate(leaves):
            size = math.prod(a.shape[1:])
            key = ("big", i) if size > self.BIG else ("small", jnp.dtype(a.dtype).str)
            g = groups.setdefault(key, [len(groups), 0])
            self.slots.append((g[0], g[1], size, a.shape[1:]))
            g[1] += size
        self.whole = [sum(slot[0] == g for slot in self.slots) == 1 for g in range(len(groups))]

    def pack(self, tree):
        parts = [[] for _ in self.whole]
        for a, slot in zip(jax.tree_util.tree_leaves(tree), self.slots):
            parts[slot[0]].append(a.reshape(a.shape[0], -1))
        return [p[0] if whole else jnp.concatenate(p, axis=1) for p, whole in zip(parts, self.whole)]

    def unpack(self, arrays):
        leaves = []
        for g, offset, size, shape in self.slots:
            a = arrays[g] if self.whole[g] else arrays[g][:, offset : offset + size]
            leaves.append(a.reshape((a.shape[0], *shape)))
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def _rows(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))
