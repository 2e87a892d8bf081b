"""Reductions in one fixed order.

XLA may change a reduction's summation order with the shape it vectorises a computation
under, so the same scenario could come out a few ulps apart alone and inside a batch; the
optimisers downstream amplify such bits into visible differences. Every reduction on the
planning path goes through these helpers, which only use elementwise operations in a fixed
order (the axes they reduce are small and static).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def fsum(x, axis=-1):
    """Sum over a small static axis, left to right."""
    x = jnp.moveaxis(x, axis, -1)
    acc = x[..., 0]
    for k in range(1, x.shape[-1]):
        acc = acc + x[..., k]
    return acc


def psum(x):
    """Sum over the last (static) axis by pairs, in one fixed order: a program about a
    third the size of :func:`fsum`'s for long axes (the solver's constraint sums)."""
    while x.shape[-1] > 1:
        n = x.shape[-1]
        half = n // 2
        head = x[..., :half] + x[..., half : 2 * half]
        x = jnp.concatenate([head, x[..., 2 * half :]], axis=-1) if n % 2 else head
    return x[..., 0]


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def fbroadcast(x, size, axis):
    """Insert a new axis of ``size`` at ``axis``, with a fixed-order transpose.

    Reverse mode turns an implicit broadcast into a reduce_sum, and XLA's reduce_sum over a
    longer axis rounds differently with the batch shape. Here the value is a plain broadcast
    (cheap), while the tangent is a stack of copies, whose transpose is a chain of adds in
    one fixed order. Use it wherever a differentiated array is spread over samples.
    """
    x = jnp.expand_dims(x, axis)
    shape = list(x.shape)
    shape[axis] = size
    return jnp.broadcast_to(x, tuple(shape))


@fbroadcast.defjvp
def _fbroadcast_jvp(size, axis, primals, tangents):
    (x,), (t,) = primals, tangents
    return fbroadcast(x, size, axis), jnp.stack([t] * size, axis=axis)


def fcumsum(x):
    """Cumulative sum over the last (small, static) axis, left to right."""
    acc = x[..., 0]
    out = [acc]
    for k in range(1, x.shape[-1]):
        acc = acc + x[..., k]
        out.append(acc)
    return jnp.stack(out, axis=-1)


def dot3(a, b):
    """a . b over the last axis of length 3."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def project_simplex(x):
    """Euclidean projection of x (last axis) onto the unit simplex {w >= 0, sum w = 1}.

    The sort-based algorithm of Duchi et al. (2008), with the fixed-order cumulative sum.
    """
    m = x.shape[-1]
    u = -jnp.sort(-x, axis=-1)
    css = fcumsum(u)
    k = jnp.arange(1, m + 1, dtype=x.dtype)
    cond = u - (css - 1.0) / k > 0
    rho = jnp.max(jnp.where(cond, jnp.arange(m), 0), axis=-1)
    theta = (jnp.take_along_axis(css, rho[..., None], axis=-1)[..., 0] - 1.0) / (rho + 1).astype(x.dtype)
    return jnp.maximum(x - theta[..., None], 0.0)
