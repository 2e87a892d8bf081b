"""Firing times: equal spacing, the logarithmic map (eq. 8) and its n bounds (eq. 10/11)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import glideslope_jax as g


def test_equal_times():
    t = np.asarray(g.equal_times(4581.91, 6))
    np.testing.assert_allclose(t, [0.0, 916.382, 1832.764, 2749.146, 3665.528, 4581.91], rtol=1e-15, atol=1e-12)
    assert t[0] == 0.0 and t[-1] == 4581.91
    # Table 1, equal column, to the printed digits.
    assert np.round(t, 2).tolist()[1:-1] == [916.38, 1832.76, 2749.15, 3665.53]


def test_logmap_reproduces_table1_column():
    t = np.asarray(g.logmap_times(4581.91, 6, 8.6, 1.3))
    printed = g.TABLE1["logmap"]["times"]  # 0, 1408.8, 2548.34, 3389.33, 4045.95, 4581.91
    decimals = [2, 1, 2, 2, 2, 2]
    for ti, pi, d in zip(t, printed, decimals, strict=True):
        assert abs(ti - pi) <= 0.5 * 10.0**-d, (ti, pi)


def test_logmap_formula():
    T, N, a, n = 6000.0, 7, 4.0, 2.4
    s = np.linspace(0.0, 1.0, N)
    ref = T * np.log(1.0 + (a - 1.0) * s**n) / np.log(a)
    np.testing.assert_allclose(np.asarray(g.logmap_times(T, N, a, n)), ref, rtol=1e-14, atol=1e-10)


def test_logmap_broadcasts_over_a_grid():
    a = jnp.array([[2.0], [8.6]])
    n = jnp.array([[0.8, 1.0, 1.3]])
    t = np.asarray(g.logmap_times(4581.91, 6, a, n))
    assert t.shape == (2, 3, 6)
    s = np.linspace(0.0, 1.0, 6)
    for i in range(2):
        for j in range(3):
            ai, nj = float(a[i, 0]), float(n[0, j])
            ref = 4581.91 * np.log(1.0 + (ai - 1.0) * s**nj) / np.log(ai)
            np.testing.assert_allclose(t[i, j], ref, rtol=1e-14, atol=1e-10)


def _bound_by_hand(a, N):
    s = np.arange(1, N - 1) / (N - 1)
    vals = np.log((a**s - 1.0) / (a - 1.0)) / np.log(s)
    return vals.min(), vals.max()


@pytest.mark.parametrize("N", [3, 6, 11])
@pytest.mark.parametrize("a", [0.3, 1.1, 2.0, 4.0, 8.6, 10.0])
def test_n_bound_formula(a, N):
    lo, hi = g.logmap_n_bound(a, N)
    ref_lo, ref_hi = _bound_by_hand(a, N)
    assert float(lo) == pytest.approx(ref_lo, rel=1e-13)
    assert float(hi) == pytest.approx(ref_hi, rel=1e-13)


@pytest.mark.parametrize("N", [4, 6, 9])
def test_n_bound_matches_direct_ordering_check(N):
    # Eq. 10: the mapped times lie after the equal ones (approach) exactly when n < bound;
    # eq. 11: before them (departure) exactly when n > bound. Check on a grid of (a, n).
    T = 4581.91
    eq = np.asarray(g.equal_times(T, N))[1:-1]
    a_grid = np.array([0.3, 0.7, 1.1, 1.5, 2.0, 4.0, 8.6, 10.0])
    n_grid = np.linspace(0.3, 3.0, 55)
    A, Nn = np.meshgrid(a_grid, n_grid, indexing="ij")
    s = np.linspace(0.0, 1.0, N)[1:-1]
    # Mapped times by eq. 8 in numpy (test_logmap_formula ties the library to it).
    t = T * np.log1p((A[..., None] - 1.0) * s ** Nn[..., None]) / np.log(A[..., None])
    lo, hi = (np.asarray(x) for x in g.logmap_n_bound(jnp.asarray(a_grid), N))
    margin = np.minimum(np.abs(Nn - lo[:, None]), np.abs(Nn - hi[:, None]))
    keep = margin > 1e-6  # grid points on a bound decide nothing
    after = np.all(t > eq, axis=-1)
    before = np.all(t < eq, axis=-1)
    valid_app = np.asarray(g.logmap_valid(jnp.asarray(A), jnp.asarray(Nn), N, True))
    valid_dep = np.asarray(g.logmap_valid(jnp.asarray(A), jnp.asarray(Nn), N, False))
    np.testing.assert_array_equal(valid_app[keep], after[keep])
    np.testing.assert_array_equal(valid_dep[keep], before[keep])
    # Both outcomes occur on the grid, so the check discriminates.
    assert after[keep].any() and (~after[keep]).any() and before[keep].any() and (~before[keep]).any()


def test_paper_choices_are_valid():
    # Case 2 (a = 8.6, n = 1.3) and cases 4-6 (a = 2, n = 1) are approaches; the departure uses a = 4, n = 2.4.
    assert bool(g.logmap_valid(8.6, 1.3, 6, True))
    assert bool(g.logmap_valid(2.0, 1.0, 6, True))
    assert bool(g.logmap_valid(4.0, 2.4, 6, False))
    assert not bool(g.logmap_valid(4.0, 2.4, 6, True))


@pytest.mark.parametrize("n", [0.7, 1.0, 1.3, 2.4])
def test_logmap_a_to_one_limit(n):
    T, N = 4581.91, 6
    s = np.linspace(0.0, 1.0, N)
    limit = T * s**n
    # First-order term of the expansion: T (a - 1) s^n (1 - s^n) / 2, at most T |a - 1| / 8.
    for e in (1e-2, 1e-3, -1e-3, 2e-5, 9e-6, -9e-6, 1e-7, 0.0):
        t = np.asarray(g.logmap_times(T, N, 1.0 + e, n))
        assert np.all(np.isfinite(t))
        assert np.abs(t - limit).max() <= T * abs(e) / 8 * (1 + 10 * abs(e)) + 1e-10 * T
        if e != 0.0:
            # The deviation is the first-order correction to within O(e^2).
            corr = 0.5 * T * e * s**n * (1.0 - s**n)
            assert np.abs(t - limit - corr).max() <= T * e * e + 1e-10 * T
    np.testing.assert_allclose(np.asarray(g.logmap_times(T, N, 1.0, n)), limit, rtol=1e-15, atol=1e-12)


def test_logmap_continuous_across_the_expansion_switch():
    # The library switches to a series near a = 1; either side must agree with the exact
    # formula log1p((a - 1) s^n) / log(a), evaluated here in numpy.
    T, N, n = 1000.0, 6, 1.3
    s = np.linspace(0.0, 1.0, N)
    for e in (1.2e-5, 1.0e-5 * (1 + 1e-9), 0.99e-5, -0.99e-5, -1.2e-5):
        a = 1.0 + e
        ref = T * np.log1p((a - 1.0) * s**n) / math.log(a)
        np.testing.assert_allclose(np.asarray(g.logmap_times(T, N, a, n)), ref, rtol=0, atol=1e-8)
