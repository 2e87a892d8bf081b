"""Primal-dual interior-point Newton on min f(x) s.t. c(x) >= 0, with the exact Hessian of the
Lagrangian from JAX (forward over reverse, compressed to three passes for a banded problem).

Every iterate is strictly inside every constraint (the line search rejects any step that
leaves them), so the best iterate is exactly feasible, and the multipliers at the optimum say
what each constraint costs. The method knows nothing of orbits: :mod:`._newton` applies it to
the firing times.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._numerics import gram, matvec, psum, sym_eig, tree_where, vdot, vecmat


class _State(NamedTuple):
    x: jnp.ndarray
    lam: jnp.ndarray
    mu: jnp.ndarray
    scale: jnp.ndarray
    inside: jnp.ndarray
    it: jnp.ndarray
    done: jnp.ndarray
    converged: jnp.ndarray
    best_x: jnp.ndarray
    best_f: jnp.ndarray
    best_c: jnp.ndarray
    best_lam: jnp.ndarray
    best_kkt: jnp.ndarray
    step: jnp.ndarray
    best_keep: object = None


_COLORS = 3
"""Seed directions of the compressed derivatives: variable j gets seed j mod 3. A row of the
constraints' Jacobian spans at most three consecutive times, so its columns have three
different seeds; the Lagrangian's Hessian (bandwidth 2) is read back by substitution."""


@functools.cache
def _band_layout(n):
    """Static (n, n) index of each entry of a symmetric bandwidth-2 matrix into the vector
    (its diagonal (n,), first (n-1,) and second (n-2,) super-diagonals, then a zero)."""
    d1, d2 = n, 2 * n - 1
    idx = np.full((n, n), 3 * n - 3)
    for i in range(n):
        idx[i, i] = i
        if i + 1 < n:
            idx[i, i + 1] = idx[i + 1, i] = d1 + i
        if i + 2 < n:
            idx[i, i + 2] = idx[i + 2, i] = d2 + i
    return idx


def _band_hessian(Hs):
    """The symmetric bandwidth-2 H from its products Hs (3, n) with the seeds of
    :data:`_COLORS` (substitution, as Coleman & More's for banded Hessians): row i of seed k
    sums H[i, j] over the band's j = k mod 3, that is H[i, i] alone, or H[i, i+1] + H[i, i-2],
    or H[i, i+2] + H[i, i-1], whose second terms the rows above have already given. Written
    out on static indices (a product with a (n*n, 3n) recovery matrix, summed in the fixed
    order of :func:`psum`, ran 10x slower on the CPU)."""
    n = Hs.shape[1]
    zero = jnp.zeros((), Hs.dtype)
    u, v = [], []  # H[i, i+1], H[i, i+2]
    for i in range(n):
        if i + 1 < n:
            u.append(Hs[(i + 1) % 3, i] - (v[i - 2] if i >= 2 else zero))
        if i + 2 < n:
            v.append(Hs[(i + 2) % 3, i] - (u[i - 1] if i >= 1 else zero))
    diag = Hs[np.arange(n) % 3, np.arange(n)]
    vals = jnp.concatenate([diag, jnp.stack(u), jnp.stack(v) if v else jnp.zeros(0, Hs.dtype), zero[None]])
    return vals[_band_layout(n)]


def lagrangian_derivs(fc, x, lam, pattern=None):
    """f, c, grad f, the Jacobian J (m, n) of c and the symmetric Hessian of the Lagrangian
    f - lam . c at x (forward over reverse), and fc's hint.

    ``pattern``: optional static (m, n) bool sparsity of J (:func:`band_pattern`), each row
    within three consecutive columns, for a Lagrangian whose Hessian has bandwidth 2: then 3
    seed directions serve any n > 3 instead of n (Curtis, Powell & Reid compression for J,
    each column read back from its own seed; substitution for H, :func:`_band_hessian`).
    """
    n = x.shape[0]

    def lagrangian(y):
        f, c, hint = fc(y, None)
        return f - psum(lam * c), (f, c, hint)

    def outs(y):
        g, (f, c, hint) = jax.grad(lagrangian, has_aux=True)(y)
        return g, f, c, lax.stop_gradient(hint)

    # The compressed form from four variables on (N = 6: three seeds instead of four; 201 ->
    # 219 rows/s on sampled N = 6 rows). It used to start at six, because its rows came out
    # some 1e-12 apart in chunks of 4 and of 32. In the batch planners' pool of lanes, whose
    # shapes do not depend on the chunk, N = 6 and 9 rows are the same bit for bit in any
    # chunk (tests/test_batch.py), and 3 of 32 N = 7 rows up to 1.3e-14 apart
    # (benchmarks/chunk_independence.py; an optimisation barrier on the seed products left
    # one row 8e-16 apart, so XLA's CPU code still rounds some step by its lane).
    if pattern is None or n <= _COLORS:
        prim, tang = jax.vmap(lambda v: jax.jvp(outs, (x,), (v,)))(jnp.eye(n, dtype=x.dtype))
        (_, f, c, hint), (H, df, Jt, _) = jax.tree_util.tree_map(lambda p: p[0], prim), tang
        return f, c, df, Jt.T, 0.5 * (H + H.T), hint
    color = np.arange(n) % _COLORS
    seeds = jnp.asarray(np.arange(_COLORS)[:, None] == color[None, :], x.dtype)
    prim, tang = jax.vmap(lambda v: jax.jvp(outs, (x,), (v,)))(seeds)
    (g, f, c, hint), (Hs, _, Js, _) = jax.tree_util.tree_map(lambda p: p[0], prim), tang
    H = _band_hessian(Hs)
    # Column j of J (within the pattern) from seed j mod 3.
    J = jnp.where(pattern, Js[color].T, 0.0)
    # grad f from the reverse pass: grad L + J^T lam.
    return f, c, g + vecmat(lam, J), J, H, hint


def _interior_point(fc, x0s, m, *, max_iter, line_search, mu0, tol, fixed=None, pattern=None, keep=None):
    """Primal-dual interior-point Newton on min f(x) s.t. c(x) >= 0, from each row of x0s (K, n).

    ``fc(x, hint) -> (f, c, hint)`` with c of static size m; ``hint`` (None: a full
    evaluation) is what the full evaluation at the current iterate returns, for the cheaper
    evaluation of the trial steps (the field of view's humps polished from the current ones). Newton steps on grad f - J^T lam = 0,
    lam c = mu with the exact Hessian of the Lagrangian (made positive definite by its
    eigenvalues' magnitudes); the barrier merit f - mu sum log c picks the step by a
    vectorised backtracking search that also keeps c > 0, its trial steps fractions of the
    longest step the linearised constraints allow (0.99 of it, at most 1: the fraction to the
    boundary of interior-point methods), shorter ones at the next iteration if none passes
    (down to 1e-6 of the Newton step, then the start stops); mu falls superlinearly once the
    barrier problem is solved to 10 mu (Fiacco-McCormick). mu and the tolerance are relative
    to f at the first strictly feasible iterate. A start outside the constraints is first
    brought inside by Gauss-Newton steps on the violations (phase 1: least squares of
    min(0, c - margin) over the same derivatives and trial steps); one that cannot be stops
    with best_f = inf. Phase 1 runs to the iteration cap however slowly its violation falls:
    on 4 of 10,000 sampled rows a start whose violation fell by less than 1 % over 4 (or 8)
    iterations got inside later and found the row's only feasible plans. Traceable and
    vmappable (over scenarios; the starts are its own batch). Only two copies of fc are
    traced (the Newton derivatives and the trial steps), which keeps the compile small.

    ``fixed``: optional (n,) bool, variables fc does not depend on (a ghost impulse's time):
    their block of the Newton systems is the identity and their step zero. ``pattern``: the
    static sparsity of c's Jacobian for the compressed Hessian (:func:`lagrangian_derivs`).
    ``keep``: optional pytree; then the full evaluation ``fc(x, None)`` returns
    ``(f, c, (hint, extra))`` with ``extra`` shaped like ``keep``, and each start keeps the
    ``extra`` of its best iterate in ``best_keep`` (``keep`` until it has one).

    Returns the final _State of each start, (K, ...) (best_* is the best iterate; best_kkt its
    scaled KKT residual).
    """
    start, body = _solver(
        fc, m, x0s.dtype, max_iter=max_iter, line_search=line_search, mu0=mu0, tol=tol, fixed=fixed, pattern=pattern,
        keep=keep,
    )  # fmt: skip

    def starts_body(s: _State):
        # The starts' steps at once; a start that has stopped keeps its state. The loop runs
        # over the batched state, not vmapped itself: vmap would trace the large body once
        # and then batch its jaxpr again, which costs a second pass of tracing.
        new = jax.vmap(body)(s)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(_rows(s.done, a), b, a), new, s)

    return lax.while_loop(lambda s: ~jnp.all(s.done), starts_body, jax.vmap(start)(x0s))


def _solver(fc, m, dtype, *, max_iter, line_search, mu0, tol, fixed=None, pattern=None, keep=None):
    """(start, body) of :func:`_interior_point` for one problem: ``start(x0)`` the state of a
    start at x0 (n,), ``body(state)`` one iteration of it (unbatched; the callers vmap them
    over starts, :func:`glideslope_jax._lane_pool.pooled_starts` over a pool of lanes)."""
    # Trial steps 1, 1/2, ..., 1/16, then ever coarser (1/64, 1/256, 1/2048, ...), of the
    # step to the linearised boundary (below). Unscaled, the search needed ten trials, the
    # coarse tail reaching the small steps of an iterate near the boundary; scaled, four do
    # as well, and an iteration where none passes is followed by one with shorter steps
    # (benchmarks/bench_newton_cap.py compares other counts).
    k = np.arange(line_search)
    alphas = jnp.asarray(0.5 ** np.where(k < 5, k, 5 + (k - 5) * (k - 4) // 2 + (k - 5)), dtype)
    eps = jnp.finfo(dtype).eps
    inf = jnp.asarray(jnp.inf, dtype)
    margin = 1e-4

    def derivs(x, lam):
        return lagrangian_derivs(fc, x, lam, pattern)

    def errors(df, J, lam, c, scale):
        """The KKT residual and the barrier problem's error as a function of mu."""
        stat = jnp.max(jnp.abs(df - vecmat(lam, J))) / scale
        s_d = jnp.maximum(1.0, psum(jnp.abs(lam)) / (100.0 * m * scale))
        kkt = jnp.maximum(stat, jnp.max(lam * c) / scale)
        return kkt, lambda mu: jnp.maximum(stat / s_d, jnp.max(jnp.abs(lam * c - mu)) / scale)

    def merit(f, c, mu):
        ok = jnp.all(c > 0) & jnp.isfinite(f) & jnp.all(jnp.isfinite(c))
        return jnp.where(ok, f - mu * psum(jnp.log(jnp.where(c > 0, c, 1.0))), jnp.inf)

    def violation(c):
        # Phase 1's merit: squared shortfall below a small margin inside each constraint.
        return jnp.where(jnp.all(jnp.isfinite(c)), 0.5 * psum(jnp.minimum(c - margin, 0.0) ** 2), jnp.inf)

    def body(s: _State):
        f, c, df, J, H, hint = derivs(s.x, s.lam)
        hint, extra = hint if keep is not None else (hint, None)
        feasible = jnp.all(c > 0) & jnp.isfinite(f) & jnp.all(jnp.isfinite(c))
        first = feasible & ~s.inside
        # The first point inside fixes the scale of mu and of the tolerance, and the first
        # multipliers.
        scale = jnp.where(first, jnp.where(feasible & (jnp.abs(f) > 0), jnp.abs(f), 1.0), s.scale)
        mu = jnp.where(first, mu0 * scale, s.mu)
        lam = jnp.where(first, mu / jnp.where(c > 0, c, 1.0), s.lam)
        mu_min = 0.1 * tol * scale
        kkt, e_of = errors(df, J, lam, c, scale)
        e_mu = e_of(mu)
        for _ in range(3):
            shrink = (e_mu <= 10 * mu / scale) & (mu > mu_min)
            mu = jnp.where(shrink, jnp.maximum(mu_min, jnp.minimum(0.2 * mu, mu**1.5 / jnp.sqrt(scale))), mu)
            e_mu = jnp.where(shrink, e_of(mu), e_mu)
        conv = (kkt <= tol) & (mu <= mu_min) & feasible
        # The current point, judged with its own derivatives (a converged one wins ties).
        better = feasible & ((f < s.best_f) | (conv & (f <= s.best_f + tol * scale)))
        best = [
            jnp.where(better, a, b)
            for a, b in ((s.x, s.best_x), (f, s.best_f), (c, s.best_c), (lam, s.best_lam), (kkt, s.best_kkt))
        ]
        best_keep = None if keep is None else tree_where(better, extra, s.best_keep)
        sig = lam / c
        M = H + gram(J, sig[:, None] * J)
        # Phase 1 (outside): a Gauss-Newton step on the violated constraints.
        r1 = jnp.where(jnp.isfinite(c), jnp.minimum(c - margin, 0.0), 0.0)
        J1 = jnp.where(jnp.isfinite(J) & (r1 < 0)[:, None], J, 0.0)
        G = gram(J1, J1)
        if fixed is not None:
            M, G = M + jnp.diag(fixed.astype(dtype)), G + jnp.diag(fixed.astype(dtype))
        # One eigen-decomposition (pure jnp: see sym_eig) of the one system this point
        # solves: M inside the constraints, G in phase 1 (a matrix's rotations do not depend
        # on its neighbours', so either step is the one its own decomposition gives).
        w_, V = sym_eig(jnp.where(feasible, M, G))
        w = jnp.maximum(jnp.abs(w_), 1e-10 * jnp.maximum(jnp.max(jnp.abs(w_)), 1.0))
        grad_phi = df - mu * vecmat(1.0 / c, J)
        dx = -matvec(V, vecmat(grad_phi, V) / w)
        # G is positive semidefinite: a ridge of 1e-10 of its largest diagonal entry (of the
        # free variables: the fixed ones' identity block is not part of the problem's scale).
        g_diag = jnp.diag(G) if fixed is None else jnp.where(fixed, 0.0, jnp.diag(G))
        w1 = w_ + 1e-10 * jnp.maximum(jnp.max(g_diag), 1e-300)
        dx1 = -matvec(V, vecmat(vecmat(r1, J1), V) / w1)
        dx = jnp.where(feasible, dx, jnp.where(jnp.all(jnp.isfinite(dx1)), dx1, 0.0))
        if fixed is not None:
            dx = jnp.where(fixed, 0.0, dx)
        dlam = mu / c - lam - sig * matvec(J, dx)
        # The trial steps at once (one vmapped evaluation); the longest that passes Armijo.
        # Trial points polish the current humps instead of searching (a third of the cost);
        # the accepted point is judged with the full search at the next iteration.
        # The longest step the linearised constraints allow, c + alpha J dx >= 0: a step that
        # leaves them has an infinite merit. Not in phase 1, whose steps may break a
        # constraint that holds on the way to the violated ones (scaled there, fewer
        # starts got inside). s.step < 1 after an iteration where no trial passed.
        jdx = matvec(J, dx)
        falls = (jdx < 0) & (c > 0)
        a_lin = jnp.min(jnp.where(falls, c / jnp.where(falls, -jdx, 1.0), inf))
        trial = s.step * jnp.where(feasible, jnp.minimum(1.0, 0.99 * a_lin), 1.0) * alphas
        fs, cs, _ = jax.vmap(lambda a: fc(s.x + a * dx, hint))(trial)
        phis = jax.vmap(lambda f_, c_: merit(f_, c_, mu))(fs, cs)
        phi0 = merit(f, c, mu)
        ok = phis <= phi0 + 1e-4 * trial * vdot(grad_phi, dx) + 10 * eps * jnp.abs(phi0)
        k = jnp.argmax(ok)
        # Phase 1 takes the longest step that reduces the violation (or gets inside).
        vs = jax.vmap(violation)(cs)
        in_trial = jax.vmap(lambda f_, c_: jnp.all(c_ > 0) & jnp.isfinite(f_) & jnp.all(jnp.isfinite(c_)))(fs, cs)
        ok = jnp.where(feasible, ok, (vs < violation(c)) | in_trial)
        k = jnp.argmax(ok)
        found = ok[k] & ~conv
        x_new = jnp.where(found, s.x + trial[k] * dx, s.x)
        c_new = jnp.where(found, cs[k], c)
        # Fraction to the boundary for the multipliers, then IPOPT's safeguard around mu/c.
        neg = dlam < 0
        a_lam = jnp.minimum(1.0, jnp.min(jnp.where(neg, -0.995 * lam / jnp.where(neg, dlam, -1.0), 1.0)))
        c_pos = jnp.where(c_new > 0, c_new, 1.0)
        lam_new = jnp.clip(lam + a_lam * dlam, mu / (1e10 * c_pos), 1e10 * mu / c_pos)
        lam_new = jnp.where(found & feasible, lam_new, lam)
        # The accepted point becomes the best only once the next iteration has judged it
        # with the full field-of-view search (a trial's humps were only polished).
        # No trial passed: the next iteration (the same point) tries shorter steps, down to
        # about 1e-6 of the Newton step before the start gives up.
        step = jnp.where(found | conv, 1.0, s.step * alphas[-1] * 0.5)
        done = conv | (step < 1e-6) | (s.it + 1 >= max_iter)
        return _State(x_new, lam_new, mu, scale, s.inside | feasible, s.it + 1, done, conv, *best, step, best_keep)

    def start(x0):
        zero = 0.0 * x0[0]
        lam0 = jnp.zeros(m, dtype) + zero
        no = zero != 0
        inf0 = inf + zero
        return _State(
            x0, lam0, zero, zero + 1, no, zero.astype(jnp.int32), no, no, x0, inf0, lam0, lam0, inf0, zero + 1, keep
        )

    return start, body


def _rows(mask, like):
    # (K,) mask against a (K, ...) array.
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))
