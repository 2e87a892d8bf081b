"""Clohessy-Wiltshire dynamics: the closed-form STM against scipy's matrix exponential."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import cw_matrix
from scipy.linalg import expm

import glideslope_jax as g

# Jitted once per module: one compile per shape instead of one per eager primitive.
stm = jax.jit(g.cw_stm)
position = jax.jit(g.cw_position)
propagate = jax.jit(g.cw_propagate)
target = jax.jit(g.cw_target)

TIMES = [0.0, 1.0, 137.5, 916.382, 2774.0, 4581.91, 7000.0, -350.0]


def test_mean_motion_closed_form():
    mu, re = 3.986004418e14, 6378137.0
    for h in (300e3, 400e3, 35786e3):
        assert float(g.mean_motion(h)) == pytest.approx(np.sqrt(mu / (re + h) ** 3), rel=1e-14)


@pytest.mark.parametrize("t", TIMES)
def test_stm_equals_expm(n_orbit, t):
    phi = np.asarray(stm(n_orbit, t))
    ref = expm(cw_matrix(n_orbit) * t)
    # Entries span m/(m/s) ~ 1e4 down to 1/s ~ 1e-3; compare each block on its own scale.
    for rows in (slice(0, 3), slice(3, 6)):
        for cols in (slice(0, 3), slice(3, 6)):
            blk, rblk = phi[rows, cols], ref[rows, cols]
            scale = max(np.abs(rblk).max(), 1e-300)
            np.testing.assert_allclose(blk, rblk, rtol=0, atol=1e-11 * scale)


def test_stm_at_zero_is_identity(n_orbit):
    np.testing.assert_array_equal(np.asarray(stm(n_orbit, 0.0)), np.eye(6))


@pytest.mark.parametrize(("t", "s"), [(100.0, 250.0), (916.382, 1832.76), (3000.0, -1200.0), (5547.0, 5547.0)])
def test_stm_composes(n_orbit, t, s):
    left = np.asarray(stm(n_orbit, t + s))
    right = np.asarray(stm(n_orbit, t)) @ np.asarray(stm(n_orbit, s))
    np.testing.assert_allclose(left, right, rtol=1e-10, atol=1e-10 * np.abs(left).max())


def test_stm_batched_over_t(n_orbit):
    t = np.array(TIMES[:6]).reshape(2, 3)
    phi = np.asarray(stm(n_orbit, t))
    assert phi.shape == (2, 3, 6, 6)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(phi[i, j], np.asarray(stm(n_orbit, t[i, j])))
            ref = expm(cw_matrix(n_orbit) * t[i, j])
            np.testing.assert_allclose(phi[i, j], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_blocks_are_stm_quarters(n_orbit):
    phi = np.asarray(stm(n_orbit, 1234.5))
    prr, prv, pvr, pvv = (np.asarray(b) for b in jax.jit(g.cw_blocks)(n_orbit, 1234.5))
    np.testing.assert_array_equal(prr, phi[:3, :3])
    np.testing.assert_array_equal(prv, phi[:3, 3:])
    np.testing.assert_array_equal(pvr, phi[3:, :3])
    np.testing.assert_array_equal(pvv, phi[3:, 3:])


R0 = np.array([8000.0, -700.0, 450.0])
V0 = np.array([-6.0, 0.4, -1.3])


def test_position_and_propagate_match_expm(n_orbit):
    t = np.array([0.0, 1e-3, 10.0, 900.0, 2774.0, 6000.0])
    ref = np.stack([expm(cw_matrix(n_orbit) * ti) @ np.concatenate([R0, V0]) for ti in t])
    pos = np.asarray(position(n_orbit, jnp.asarray(t), jnp.asarray(R0), jnp.asarray(V0)))
    r, v = (np.asarray(x) for x in propagate(n_orbit, jnp.asarray(t), jnp.asarray(R0), jnp.asarray(V0)))
    assert pos.shape == r.shape == v.shape == (6, 3)
    np.testing.assert_allclose(pos, ref[:, :3], rtol=0, atol=1e-9 * np.abs(ref[:, :3]).max())
    np.testing.assert_allclose(r, ref[:, :3], rtol=0, atol=1e-9 * np.abs(ref[:, :3]).max())
    np.testing.assert_allclose(v, ref[:, 3:], rtol=0, atol=1e-9 * np.abs(ref[:, 3:]).max())


def test_position_short_arc_no_cancellation(n_orbit):
    # For tiny t the trajectory is r0 + v0 t + O(t^2); the closed form must keep those digits.
    t = 1e-4
    pos = np.asarray(position(n_orbit, t, jnp.asarray(R0), jnp.asarray(V0)))
    ref = expm(cw_matrix(n_orbit) * t) @ np.concatenate([R0, V0])
    np.testing.assert_allclose(pos - R0, ref[:3] - R0, rtol=1e-8)


def _random_arcs(n_orbit, k=8, seed=0):
    rng = np.random.default_rng(seed)
    dts = rng.uniform(50.0, 5000.0, k)
    rs = rng.normal(scale=3000.0, size=(k, 3))
    re = rng.normal(scale=3000.0, size=(k, 3))
    return dts, rs, re


def test_target_hits_end_point(n_orbit):
    dts, rs, re = _random_arcs(n_orbit)
    vp, vm, sing = (np.asarray(x) for x in target(n_orbit, jnp.asarray(dts), jnp.asarray(rs), jnp.asarray(re)))
    assert not sing.any()
    for k in range(len(dts)):
        state = expm(cw_matrix(n_orbit) * dts[k]) @ np.concatenate([rs[k], vp[k]])
        np.testing.assert_allclose(state[:3], re[k], rtol=0, atol=1e-8 * np.abs(re[k]).max())
        np.testing.assert_allclose(vm[k], state[3:], rtol=0, atol=1e-10 * np.abs(state[3:]).max())
        # v_plus is the unique solution of Prv v = r_end - Prr r_start.
        phi = expm(cw_matrix(n_orbit) * dts[k])
        vref = np.linalg.solve(phi[:3, 3:], re[k] - phi[:3, :3] @ rs[k])
        np.testing.assert_allclose(vp[k], vref, rtol=1e-9, atol=1e-12)


def test_target_planar_short_arc(n_orbit):
    # A 1 s arc between two V-bar points is nearly the straight-line velocity.
    vp, vm, sing = target(n_orbit, 1.0, jnp.array([1000.0, 0, 0]), jnp.array([990.0, 0, 0]))
    phi = expm(cw_matrix(n_orbit) * 1.0)
    vref = np.linalg.solve(phi[:3, 3:], np.array([990.0, 0, 0]) - phi[:3, :3] @ np.array([1000.0, 0, 0]))
    np.testing.assert_allclose(np.asarray(vp), vref, rtol=1e-9, atol=1e-12)
    assert float(vp[1]) == 0.0 and not bool(sing)


def test_target_jacobian_is_inverse_prv(n_orbit):
    # d v_plus / d r_end = Prv^-1, for planar end points too (the out-of-plane row is n / sin(n dt)).
    dt = 900.0
    rs = jnp.array([5000.0, 0.0, 0.0])
    prv = expm(cw_matrix(n_orbit) * dt)[:3, 3:]
    for re in (jnp.array([3000.0, 0.0, 10.0]), jnp.array([3000.0, 25.0, 10.0])):
        jac = np.asarray(jax.jit(jax.jacfwd(lambda r: g.cw_target(n_orbit, dt, rs, r)[0]))(re))
        np.testing.assert_allclose(jac, np.linalg.inv(prv), rtol=1e-9, atol=1e-12)


def test_target_flags_singular_arcs(n_orbit):
    period = 2 * np.pi / n_orbit
    rs = jnp.array([[5000.0, 0.0, 0.0], [5000.0, 0.0, 0.0], [5000.0, 30.0, 0.0], [5000.0, 0.0, 0.0]])
    re = jnp.array([[3000.0, 0.0, 0.0], [3000.0, 0.0, 0.0], [3000.0, 10.0, 0.0], [3000.0, 0.0, 0.0]])
    dts = jnp.array([period, 0.5 * period, 0.5 * period, 0.37 * period])
    _, _, sing = target(n_orbit, dts, rs, re)
    # Whole period: in-plane singular. Half period: singular only with out-of-plane motion.
    assert np.asarray(sing).tolist() == [True, False, True, False]


def test_trajectory_is_the_expm_coast_of_each_arc(n_orbit, table_plans):
    """trajectory() (the figures' coasting path, one program): each arc's samples are the
    matrix exponential's propagation of the arc's start state, and the arc ends at the next
    impulse point (the targeting's end condition)."""
    scn, p = g.paper_approach(), table_plans["logmap"]
    K = 17
    t, r = g.trajectory(scn, p, K)
    times, pos, vp = (np.asarray(x) for x in (p.times, p.positions, p.v_plus))
    M = len(times) - 1
    assert t.shape == (M * K,) and r.shape == (M * K, 3)
    t, r = t.reshape(M, K), r.reshape(M, K, 3)
    for m in range(M):
        np.testing.assert_allclose(t[m], np.linspace(times[m], times[m + 1], K), rtol=1e-14)
        ref = [(expm(cw_matrix(n_orbit) * (tk - times[m])) @ np.concatenate([pos[m], vp[m]]))[:3] for tk in t[m]]
        np.testing.assert_allclose(r[m], ref, rtol=0, atol=1e-8 * 1e4)
        np.testing.assert_allclose(r[m, -1], pos[m + 1], rtol=0, atol=1e-6)
