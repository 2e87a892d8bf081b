"""The solver's small-matrix eigen-decomposition (pure jnp), against LAPACK through NumPy,
and the planner program free of LAPACK custom calls (the cause of a two-device deadlock)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import glideslope_jax as gs
from glideslope_jax._numerics import sym_eig
from glideslope_jax._pipeline import _plan_core

jax.config.update("jax_enable_x64", True)

SIZES = [1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 17]
_eig = jax.jit(jax.vmap(sym_eig))


def _matrices(n, rng, count=120):
    """Random symmetric matrices, half of them with clustered, indefinite spectra
    (eigenvalues from {1, 1, -1e-8, 1e6}: repeated, tiny and large at once)."""
    A = rng.normal(size=(count, n, n))
    A = A + A.transpose(0, 2, 1)
    Q = np.linalg.qr(rng.normal(size=(count // 2, n, n)))[0]
    w = rng.choice([1.0, 1.0, -1e-8, 1e6], size=(count // 2, n))
    A[: count // 2] = np.einsum("bij,bj,bkj->bik", Q, w, Q)
    return 0.5 * (A + A.transpose(0, 2, 1))


@pytest.mark.parametrize("n", SIZES)
def test_sym_eig_matches_lapack(n):
    A = _matrices(n, np.random.default_rng(n))
    w, V = map(np.asarray, _eig(jnp.asarray(A)))
    scale = np.max(np.abs(A), axis=(1, 2))
    rebuilt = np.einsum("bij,bj,bkj->bik", V, w, V)
    assert np.max(np.max(np.abs(rebuilt - A), axis=(1, 2)) / scale) < 1e-13
    assert np.max(np.abs(np.einsum("bji,bjk->bik", V, V) - np.eye(n))) < 1e-13
    # Each decomposition's eigenvalues are those of A up to its own backward error (Weyl, and
    # Ostrowski for V's departure from orthogonality), so the two agree within the sum of both
    # bounds. (A fixed multiple of n eps, once used here, is no theorem: the rounding of both
    # differs with the CPU's vector units, and on an AVX2 machine sym_eig was 5n eps off at
    # n = 17 where LAPACK was n eps off, both within their bounds.)
    w_ref, V_ref = np.linalg.eigh(A)
    order = np.argsort(w, axis=-1)
    bound = np.take_along_axis(_weyl_bound(A, w, V), order, -1) + _weyl_bound(A, w_ref, V_ref)
    assert np.all(np.abs(np.take_along_axis(w, order, -1) - w_ref) <= bound)
    assert np.max(bound / scale[:, None]) < 1e-13


def _weyl_bound(A, w, V):
    """(B, n): first-order bound on |w_i - lambda_i(A)| of a computed decomposition, from its
    residual E = V diag(w) V^T - A and its orthogonality error F = V^T V - I (both in long
    double, so their own rounding does not enter): ||E||_2 + |w_i| ||F||_2."""
    n = A.shape[-1]
    Vl, wl = V.astype(np.longdouble), w.astype(np.longdouble)
    E = np.einsum("bij,bj,bkj->bik", Vl, wl, Vl) - A.astype(np.longdouble)
    F = np.einsum("bji,bjk->bik", Vl, Vl) - np.eye(n, dtype=np.longdouble)
    norm = lambda M: np.linalg.norm(M.astype(float), 2, axis=(1, 2))[:, None]  # noqa: E731
    return norm(E) + np.abs(w) * norm(F)


def test_sym_eig_rows_independent_of_batch():
    """A matrix's decomposition is the same bits alone and inside a batch (the solver's rows
    must not depend on their chunk)."""
    A = jnp.asarray(_matrices(6, np.random.default_rng(0), count=40))
    w, V = _eig(A)
    for i in (0, 7, 39):
        wi, Vi = jax.jit(sym_eig)(A[i])
        np.testing.assert_array_equal(np.asarray(wi), np.asarray(w[i]))
        np.testing.assert_array_equal(np.asarray(Vi), np.asarray(V[i]))


def test_sym_eig_non_finite_rows_stay_apart():
    """A matrix with a NaN gives NaNs and stops; its neighbours in the batch are untouched."""
    A = _matrices(5, np.random.default_rng(1), count=8)
    A[3, 1, 2] = A[3, 2, 1] = np.nan
    w, V = map(np.asarray, _eig(jnp.asarray(A)))
    assert np.isnan(w[3]).any()
    for i in (0, 7):
        wi, Vi = jax.jit(sym_eig)(jnp.asarray(A[i]))
        np.testing.assert_array_equal(np.asarray(wi), w[i])
        np.testing.assert_array_equal(np.asarray(Vi), V[i])


def test_planner_has_no_custom_calls():
    """The batch planner lowers to plain XLA operations. jaxlib's batched LAPACK kernels
    (eigh, solve) block XLA's thread pool, which deadlocked `glideslope batch` on two host
    devices; none may come back."""
    scns = gs.stack_scenarios([gs.paper_approach()] * 4)
    fn = jax.vmap(lambda s, k: _plan_core(s, k, 4, gs.SolverConfig(), True), in_axes=(0, None))
    text = jax.jit(fn).lower(scns, jax.random.PRNGKey(0)).as_text()
    assert "func.func" in text
    assert re.findall(r"custom_call\s*@?\"?[\w.]+", text) == []
