"""The exponential range-rate profile: eq. 7 transfer time, the Newton root for beta, RK4 rho(t)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import RD0, RDT, RHO_T
from scipy import integrate

import glideslope_jax as g

T_LIN = 4581.91175  # rho_T ln(rdT/rd0)/(rdT - rd0) for the paper's line, to the printed digits


def quad_time(beta, rd0, rdT, rho_T):
    """Eq. 7 by scipy's adaptive quadrature, independent of the library."""

    def inv_rate(s):
        return 1.0 / (rd0 + (rdT - rd0) * s * math.exp(beta * (s - 1.0)))

    # For beta < -1 the profile's extremum (the integrand's peak) sits at sigma = -1/beta.
    pts = [-1.0 / beta] if beta < -1.0 else None
    val, err = integrate.quad(inv_rate, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=500, points=pts)
    assert err <= 1e-12 * val
    return rho_T * val


def rho_closed_form_linear(t, rd0, rdT, rho_T):
    """b = 1: d rho/dt = rd0 + k rho with k = (rdT - rd0)/rho_T, so rho = rd0 (exp(k t) - 1)/k."""
    k = (rdT - rd0) / rho_T
    return rd0 * np.expm1(k * np.asarray(t)) / k


def test_linear_transfer_time():
    assert float(g.linear_transfer_time(RD0, RDT, RHO_T)) == pytest.approx(T_LIN, abs=1e-5)
    ref = RHO_T * math.log(RDT / RD0) / (RDT - RD0)
    assert float(g.linear_transfer_time(RD0, RDT, RHO_T)) == pytest.approx(ref, rel=1e-14)
    # Departure and near-equal rates (the log1p(x)/x -> 1 limit: constant speed).
    assert float(g.linear_transfer_time(0.1, 10.0, RHO_T)) == pytest.approx(RHO_T * math.log(100.0) / 9.9, rel=1e-14)
    assert float(g.linear_transfer_time(2.0, 2.0 * (1 + 1e-10), 1000.0)) == pytest.approx(500.0, rel=1e-9)


def test_beta_zero_at_linear_time():
    T = float(g.linear_transfer_time(RD0, RDT, RHO_T))
    assert abs(float(g.solve_beta(T, RD0, RDT, RHO_T))) <= 1e-9


def test_transfer_time_at_beta_zero_is_linear_time():
    t = g.transfer_time(jnp.asarray(0.0), jnp.asarray(RD0), jnp.asarray(RDT), jnp.asarray(RHO_T))
    assert float(t) == pytest.approx(T_LIN, abs=1e-5)


@pytest.mark.parametrize("beta", [-1.019, -0.7, 0.0, 0.8, 3.4])
def test_transfer_time_matches_quad(beta):
    t = g.transfer_time(jnp.asarray(beta), jnp.asarray(RD0), jnp.asarray(RDT), jnp.asarray(RHO_T))
    assert float(t) == pytest.approx(quad_time(beta, RD0, RDT, RHO_T), rel=1e-10)


def test_transfer_time_inf_when_profile_not_positive():
    # Approach with beta = -3: rhodot dips to 10 - 9.9 exp(2)/3 < 0 at sigma = 1/3.
    t = g.transfer_time(jnp.asarray(-3.0), jnp.asarray(RD0), jnp.asarray(RDT), jnp.asarray(RHO_T))
    assert math.isinf(float(t))


def test_rhodot_boundary_values():
    for beta in (-0.9, 0.0, 2.0):
        assert float(g.rhodot(0.0, beta, RD0, RDT)) == pytest.approx(RD0, rel=1e-15)
        assert float(g.rhodot(1.0, beta, RD0, RDT)) == pytest.approx(RDT, rel=1e-13)


@pytest.mark.parametrize(
    ("rd0", "rdT", "T"),
    [(RD0, RDT, 2000.0), (RD0, RDT, 3000.0), (RD0, RDT, 6000.0), (RD0, RDT, 20000.0)]
    + [(RDT, RD0, 3000.0), (RDT, RD0, 6000.0), (RDT, RD0, 50000.0)],
)
def test_newton_root_against_quad(rd0, rdT, T):
    assert bool(g.reachable(T, rd0, rdT, RHO_T))
    beta = float(g.solve_beta(T, rd0, rdT, RHO_T))
    assert abs(quad_time(beta, rd0, rdT, RHO_T) - T) <= 1e-9 * T


def test_solve_beta_batched_equals_loop():
    Ts = jnp.array([2000.0, 3000.0, 6000.0, 20000.0])
    batch = np.asarray(g.solve_beta(Ts, RD0, RDT, RHO_T))
    loop = np.array([float(g.solve_beta(float(t), RD0, RDT, RHO_T)) for t in Ts])
    np.testing.assert_allclose(batch, loop, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(("rd0", "rdT", "T"), [(RD0, RDT, 6000.0), (RD0, RDT, 3000.0), (RDT, RD0, 6000.0)])
def test_implicit_derivatives_vs_finite_differences(rd0, rdT, T):
    args = np.array([T, rd0, rdT, RHO_T])
    grad = np.asarray(jax.grad(lambda a: g.solve_beta(a[0], a[1], a[2], a[3]))(jnp.asarray(args)))
    fd = np.empty(4)
    for i in range(4):
        h = 1e-5 * args[i]
        up, dn = args.copy(), args.copy()
        up[i] += h
        dn[i] -= h
        fd[i] = (float(g.solve_beta(*up)) - float(g.solve_beta(*dn))) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
    # Scaling: beta depends on (T, rd0, rdT, rho_T) only through T rd0 / rho_T and rdT / rd0,
    # so -T dbeta/dT + rd0 dbeta/drd0 + rdT dbeta/drdT = 0 and T dbeta/dT + rho_T dbeta/drho_T = 0.
    scale = np.abs(grad * args).max()
    assert abs(grad @ (args * [-1, 1, 1, 0])) <= 1e-10 * scale
    assert abs(grad @ (args * [1, 0, 0, 1])) <= 1e-10 * scale


@pytest.fixture(scope="module")
def linear_times():
    T = float(g.linear_transfer_time(RD0, RDT, RHO_T))
    return {
        "equal": np.asarray(g.equal_times(T, 6)),
        "logmap": np.asarray(g.logmap_times(T, 6, 8.6, 1.3)),
        "many": np.asarray(g.equal_times(T, 11)),
    }


@pytest.mark.parametrize("grid", ["equal", "logmap", "many"])
def test_rho_linear_profile_closed_form(linear_times, grid):
    times = linear_times[grid]
    rho = np.asarray(g.rho_at_times(times, 0.0, RD0, RDT, RHO_T))
    ref = rho_closed_form_linear(times, RD0, RDT, RHO_T)
    np.testing.assert_allclose(rho[1:-1], ref[1:-1], rtol=1e-11)
    assert rho[0] == 0.0 and rho[-1] == RHO_T


def test_rk4_is_fourth_order(linear_times):
    # The profile table's nodes come from fixed-step RK4: halving the step divides the error
    # by 16 (read at the table's own nodes, where no interpolation enters).
    T = float(g.linear_transfer_time(RD0, RDT, RHO_T))

    def node_error(nodes):
        tab = g.profile_table(0.0, RD0, RDT, RHO_T, T, nodes=nodes)
        t = np.asarray(tab.t)[1:-1]
        return np.abs(np.asarray(tab.sigma)[1:-1] * RHO_T - rho_closed_form_linear(t, RD0, RDT, RHO_T)).max()

    errs = [node_error(k) for k in (16, 32, 64)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] > 1e-11 * RHO_T  # still above round-off, so the ratio measures truncation
    assert np.all((orders > 3.7) & (orders < 4.3)), orders


@pytest.mark.parametrize(("rd0", "rdT", "T"), [(RD0, RDT, 6000.0), (RD0, RDT, 2500.0), (RDT, RD0, 6000.0)])
def test_rho_curved_profile_vs_solve_ivp(rd0, rdT, T):
    beta = float(g.solve_beta(T, rd0, rdT, RHO_T))
    times = np.asarray(g.equal_times(T, 6))
    rho = np.asarray(g.rho_at_times(times, beta, rd0, rdT, RHO_T))

    def f(_, y):
        s = y[0] / RHO_T
        return [rd0 + (rdT - rd0) * s * math.exp(beta * (s - 1.0))]

    sol = integrate.solve_ivp(f, (0.0, T), [0.0], method="DOP853", t_eval=times, rtol=1e-13, atol=1e-10)
    np.testing.assert_allclose(rho[1:-1], sol.y[0][1:-1], rtol=1e-10)
    # The root makes the free integration land on rho_T at t = T.
    assert sol.y[0][-1] == pytest.approx(RHO_T, rel=1e-8)


def test_reachable_ranges():
    lim = RHO_T / RD0  # 985 s for the approach; for the departure rho_T / 0.1 = 98500 s
    assert bool(g.reachable(lim * 1.001, RD0, RDT, RHO_T)) and not bool(g.reachable(lim * 0.999, RD0, RDT, RHO_T))
    dlim = RHO_T / RDT
    assert bool(g.reachable(dlim * 0.999, RDT, RD0, RHO_T)) and not bool(g.reachable(dlim * 1.001, RDT, RD0, RHO_T))
    assert not bool(g.reachable(-1.0, RDT, RD0, RHO_T))
