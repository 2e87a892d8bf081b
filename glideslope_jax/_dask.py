"""Planning a batch's chunks as tasks on a Dask cluster (the optional ``dask`` extra).

``plan_batch(..., client=dask_client)`` sends each chunk of rows to the cluster as one task:
the task runs, in the worker's process, exactly what :func:`glideslope_jax.plan_batch` runs
for a chunk on one machine (the same compiled planner, compiled once per worker process and
cached there; with ``JAX_COMPILATION_CACHE_DIR`` set for the workers, also on disk), and
sends back the chunk's rows as NumPy arrays, in input order. A worker with as many devices as
the calling process lays a chunk out the same way, and its rows are then bit for bit the
ones a fresh process plans; another layout agrees to an ulp or so (as between any two
device layouts: README, "Batches, GPUs and several hosts"). A worker lost mid-task (killed, out of memory, its
machine gone) loses no row: the scheduler runs its tasks again elsewhere (``retries`` more
times on an error), and each chunk's result is taken once, by its index.

Install with ``pip install "glideslope_jax[dask]"``.
"""

from __future__ import annotations

import numpy as np

DASK_RETRIES = 2
"""Times a chunk's task is run again after it raised on a worker (a lost worker's tasks are
rescheduled by the scheduler itself, up to its ``allowed-failures``)."""


def plan_chunk_task(rows, counts, N, config, optimize, chunk, *, seed):
    """One chunk planned in a worker process: the :class:`glideslope_jax.BatchResult` of ``rows``.

    The rows' dtype decides the worker's precision: float64 rows switch on ``jax_enable_x64``
    in the worker (its process belongs to the cluster, not to the caller, whose own setting
    the rows carry).
    """
    import jax

    if np.asarray(rows.r0).dtype == np.float64 and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    from ._executor import plan_group
    from ._sharding import local_mesh

    key = jax.random.PRNGKey(seed)
    return plan_group(rows, counts, N, config, optimize, local_mesh(None), chunk=chunk, key=key, bar=None)


def plan_group_on(client, scenarios, counts, N, config, optimize, *, chunk, seed, bar):
    """Every row of one planner group as Dask tasks of ``chunk`` rows; the BatchResult in
    input order (the progress bar moves as chunks finish, in any order)."""
    import jax
    from distributed import as_completed

    from ._executor import _chunks

    B = int(np.shape(scenarios.r0)[0])
    # Whole row groups per chunk, as on one device here; each worker lays its chunk out itself.
    chunk, spans = _chunks(B, chunk, 1)
    rows = lambda tree, lo, hi: jax.tree_util.tree_map(lambda x: np.asarray(x)[lo:hi], tree)  # noqa: E731
    futures = {}
    for k, (lo, hi) in enumerate(spans):
        part = rows(scenarios, lo, hi)
        c = None if counts is None else np.asarray(counts[lo:hi])
        fut = client.submit(plan_chunk_task, part, c, int(N), config, optimize, chunk, seed=int(seed),
                            pure=False, retries=DASK_RETRIES)  # fmt: skip
        futures[fut.key] = (k, fut)
    done = {}
    for fut in as_completed([f for _, f in futures.values()]):
        k = futures[fut.key][0]
        done[k] = jax.tree_util.tree_map(np.asarray, fut.result())
        if bar is not None:
            lo, hi = spans[k]
            bar.update(hi - lo)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *[done[k] for k in range(len(spans))])
