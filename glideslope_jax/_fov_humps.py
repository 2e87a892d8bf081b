"""The sampled search of the field-of-view maximum (:mod:`glideslope_jax._fov`): each arc's two
best local maxima of the sampled angle, as brackets for the Newton polish."""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax


def _two_humps(q):
    """Sample indices (float, (M,) each) of the two best local maxima of the sampled angle.

    q (M, S) is cos|cos| of the samples, smallest at the largest angle. An end sample that
    beats its inner neighbour makes the bracket next to it (samples 0-1-2, or the last three)
    a maximum, ranked by that end, so the bracket holds it. Without a second maximum the
    second is the first again. One elementwise pass over the columns, in a fixed order: no
    reductions over the samples (XLA's CPU code runs them far slower than the arithmetic).
    """
    samples = q.shape[1]
    inf = jnp.full_like(q[:, 0], jnp.inf)
    r1 = r2 = inf
    k1 = k2 = jnp.zeros_like(inf)
    for k in range(1, samples - 1):
        qa, qb, qc = q[:, k - 1], q[:, k], q[:, k + 1]
        is_max = (qb <= qa) & (qb <= qc)
        rank = qb
        if k == 1:
            is_max |= qa < qb
            rank = jnp.minimum(rank, qa)
        if k == samples - 2:
            is_max |= qc < qb
            rank = jnp.minimum(rank, qc)
        first = is_max & (rank < r1)
        other = is_max & ~first & (rank < r2)
        r2, k2 = jnp.where(first, r1, jnp.where(other, rank, r2)), jnp.where(first, k1, jnp.where(other, k, k2))
        r1, k1 = jnp.where(first, rank, r1), jnp.where(first, k, k1)
    return k1, jnp.where(jnp.isfinite(r2), k2, k1)


def _two_humps_loop(q):
    """:func:`_two_humps` as a lax.fori_loop over the columns: the same comparisons in the
    same order (so the same indices, bit for bit), a program a thirtieth the size. For
    callers that compile more than they run (the Newton stage), not the grid's hot path."""
    samples = q.shape[1]
    inf = jnp.full_like(q[:, 0], jnp.inf)
    zero = jnp.zeros_like(inf)

    def body(k, carry):
        r1, k1, r2, k2 = carry
        qa, qb, qc = (lax.dynamic_index_in_dim(q, k + d, axis=1, keepdims=False) for d in (-1, 0, 1))
        is_max = (qb <= qa) & (qb <= qc)
        rank = qb
        at_first, at_last = k == 1, k == samples - 2
        is_max |= at_first & (qa < qb)
        rank = jnp.where(at_first, jnp.minimum(rank, qa), rank)
        is_max |= at_last & (qc < qb)
        rank = jnp.where(at_last, jnp.minimum(rank, qc), rank)
        kf = k.astype(q.dtype)
        first = is_max & (rank < r1)
        other = is_max & ~first & (rank < r2)
        r2, k2 = jnp.where(first, r1, jnp.where(other, rank, r2)), jnp.where(first, k1, jnp.where(other, kf, k2))
        r1, k1 = jnp.where(first, rank, r1), jnp.where(first, kf, k1)
        return r1, k1, r2, k2

    r1, k1, r2, k2 = lax.fori_loop(1, samples - 1, body, (inf, zero, inf, zero))
    return k1, jnp.where(jnp.isfinite(r2), k2, k1)
