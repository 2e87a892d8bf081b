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
import numpy as np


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


def tree_where(cond, a, b):
    """``jnp.where(cond, a, b)`` leaf by leaf over two pytrees of the same structure."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(cond, x, y), a, b)


def last_axis(v, ndim):
    """The (k,) array ``v`` as the trailing axis of a rank-``ndim`` array, (1, ..., 1, k): an
    explicit broadcast against (..., k) operands (the package runs under JAX's
    ``jax_numpy_rank_promotion="raise"``; the tests set it)."""
    v = jnp.asarray(v)
    return v.reshape((1,) * (ndim - 1) + v.shape)


def matvec(A, x):
    """A @ x for a small (m, n) matrix and (n,) vector, as elementwise products summed in one
    fixed order: XLA's CPU dots on small batched matrices round differently with the batch
    size (a row then came out some ulps apart in a chunk of 4 rows and of 32)."""
    return psum(A * x[None, :])


def vecmat(x, A):
    """x @ A (A^T x) for (m,) x and (m, n) A, in one fixed order (see :func:`matvec`)."""
    return psum((A * x[:, None]).T)


def gram(A, B):
    """A^T B for (m, n) A and (m, k) B, in one fixed order (see :func:`matvec`)."""
    return psum(jnp.transpose(A[:, :, None] * B[:, None, :], (1, 2, 0)))


def vdot(x, y):
    """x . y of two (n,) vectors, in one fixed order (see :func:`matvec`)."""
    return psum(x * y)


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


def _tournament(n):
    """For even n: the permutation that takes one round of the circle-method round robin
    to the next, in an order where each round's pairs are adjacent, (0, 1), (2, 3), ..."""
    L = list(range(n))

    def order(L):
        return [x for i in range(n // 2) for x in (L[i], L[n - 1 - i])]

    now = order(L)
    nxt = order([L[0], L[-1], *L[1:-1]])
    return np.array([now.index(x) for x in nxt], dtype=np.int32)


def sym_eig(A, max_sweeps=30):
    """Eigen-decomposition of a small symmetric matrix by parallel-order Jacobi rotations.

    A: (n, n) symmetric (n static: the solver's N - 2 unknowns). Returns (w, V): (n,)
    eigenvalues (unsorted) and (n, n) orthonormal eigenvectors in the columns,
    A = V diag(w) V^T. Each round rotates n/2 disjoint pairs at once (Golub & Van Loan
    sec. 8.5.5); n - 1 rounds, reordered by one fixed permutation in between, make a sweep
    over every pair. Sweeps go on until the off-diagonal part is below rounding level
    relative to A (Jacobi converges quadratically), at most ``max_sweeps``; the test's sums
    are in a fixed order, so a row stops after the same sweep alone and in a batch.

    Plain jnp operations in a fixed order, instead of ``jnp.linalg.eigh``: jaxlib's batched
    LAPACK kernels split their batch over XLA's intra-op thread pool and block a pool
    thread until the parts finish, so two host devices running such a kernel at the same
    moment can wait on each other for ever (seen: ``glideslope batch`` on two devices).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> import jax.numpy as jnp
    >>> w, V = sym_eig(jnp.array([[2.0, 1.0], [1.0, 2.0]]))
    >>> sorted(round(float(x), 12) for x in w)
    [1.0, 3.0]
    """
    n = A.shape[-1]
    if n == 1:
        return A[..., 0], jnp.ones_like(A)
    m = n + n % 2
    # An odd size gets a zero row and column: its pairs never rotate (A[p, q] is exactly 0),
    # and after each full sweep it is back in the last place.
    A = jnp.pad(A, ((0, m - n), (0, m - n)))
    V = jnp.eye(m, dtype=A.dtype)
    perm = jnp.asarray(_tournament(m))
    pair = np.kron(np.eye(m // 2), [[0, 1], [1, 0]]) > 0

    def rotations(A):
        # Golub & Van Loan, Algorithm 8.4.1, for each pair (2k, 2k + 1): J = [[c, s], [-s, c]]
        # zeroes A[2k, 2k + 1] in J^T A J.
        d = jnp.diagonal(A)
        app, aqq, apq = d[0::2], d[1::2], jnp.diagonal(A, 1)[0::2]
        nz = apq != 0
        tau = (aqq - app) / (2.0 * jnp.where(nz, apq, 1.0))
        t = jnp.where(tau >= 0, 1.0, -1.0) / (jnp.abs(tau) + jnp.sqrt(1.0 + tau * tau))
        t = jnp.where(nz, t, 0.0)
        c = 1.0 / jnp.sqrt(1.0 + t * t)
        return c, t * c

    def rotate_cols(X, c, s):
        xp, xq = X[:, 0::2], X[:, 1::2]
        c, s = c[None, :], s[None, :]
        return jnp.stack([c * xp - s * xq, s * xp + c * xq], axis=-1).reshape(X.shape)

    def round_(_, carry):
        A, V = carry
        c, s = rotations(A)
        A = rotate_cols(rotate_cols(A, c, s).T, c, s).T
        A = jnp.where(pair, 0.0, A)
        V = rotate_cols(V, c, s)
        return A[perm][:, perm], V[:, perm]

    off = ~np.eye(m, dtype=bool)
    eps = jnp.finfo(A.dtype).eps

    def sweep(carry):
        # n - 1 rounds rotate every pair once and bring the order back to the start.
        A, V, k, _ = carry
        A, V = jax.lax.fori_loop(0, m - 1, round_, (A, V))
        total = psum((A * A).reshape(-1))
        small = psum(jnp.where(off, A * A, 0.0).reshape(-1)) <= eps * eps * total
        # A matrix with NaN or inf stops at once (under vmap its lane would hold every other
        # lane's loop to the cap).
        return A, V, k + 1, small | ~jnp.isfinite(total)

    A, V, _, _ = jax.lax.while_loop(
        lambda s: ~s[3] & (s[2] < max_sweeps), sweep, (A, V, jnp.int32(0), jnp.bool_(False))
    )
    return jnp.diagonal(A)[:n], V[:n, :n]
