"""Tests of the pure-NumPy reference model (benchmarks/numpy_model.py) against the paper.

Independent of JAX: the module is the second implementation the JAX solver is checked against,
so it is pinned here directly to the printed numbers of the paper's Table 1.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import numpy_model as nm

T_PAPER = 4581.91

# Table 1 of the paper: (printed times, printed impulse norms, printed total, printed max FOV).
# Strings keep the printed digits, which set the tolerances of the "to the digits" checks.
TABLE1 = {
    "equal": (
        None,  # t_m = m T / 5
        ["7.53541", "7.94913", "3.16461", "1.25985", "0.501556", "0.134712"],
        "20.5453",
        "10.7366",
    ),
    "logmap": (
        ["0", "1408.8", "2548.34", "3389.33", "4045.95", "4581.91"],
        ["9.0803", "6.6335", "1.7734", "0.5921", "0.2471", "0.0756"],
        "18.4020",
        "19.9256",
    ),
    "optimised": (
        ["0", "1408.25", "2856.44", "4375.13", "4478.59", "4581.91"],
        ["9.0791", "6.6418", "1.5780", "0.2945", "0.0283", "0.0132"],
        "17.635",
        "19.9681",
    ),
}


def _decimals(s: str) -> int:
    return len(s.split(".")[1]) if "." in s else 0


def _column_times(name: str) -> np.ndarray:
    printed = TABLE1[name][0]
    if printed is None:
        return np.arange(6) * T_PAPER / 5
    return np.array([float(t) for t in printed])


@pytest.fixture(scope="module")
def scenario():
    sc = nm.paper_approach()
    sc["beta"] = nm.scenario_beta(sc)
    return sc


def _cw_system_matrix(n: float) -> np.ndarray:
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    a[3, 5] = 2.0 * n  # x'' = 2 n z'
    a[4, 1] = -(n**2)  # y'' = -n^2 y
    a[5, 3] = -2.0 * n  # z'' = -2 n x' + 3 n^2 z
    a[5, 2] = 3.0 * n**2
    return a


def test_mean_motion_400km():
    assert nm.mean_motion() == pytest.approx(math.sqrt(3.986004418e14 / 6778137.0**3), rel=1e-15)


@pytest.mark.parametrize("t", [0.0, 1.0, 916.382, 2500.0, -700.0, 6000.0])
def test_stm_is_matrix_exponential(t):
    n = nm.mean_motion()
    phi = nm.cw_stm(n, t)
    ref = expm(_cw_system_matrix(n) * t)
    # Entries span 1 .. 1/n ~ 1e3: compare with a scale per column.
    scale = np.maximum(1.0, np.abs(ref).max(axis=0))
    np.testing.assert_allclose(phi / scale, ref / scale, rtol=0, atol=1e-12)


def test_stm_batched_shape_and_composition():
    n = nm.mean_motion()
    t = np.array([[100.0, 200.0, 300.0], [400.0, 50.0, 1.5]])
    phi = nm.cw_stm(n, t)
    assert phi.shape == (2, 3, 6, 6)
    np.testing.assert_allclose(nm.cw_stm(n, t[0, 0] + t[0, 1]), phi[0, 1] @ phi[0, 0], rtol=1e-12, atol=1e-12)


def test_linear_profile_closed_form(scenario):
    sc = scenario
    _, rho_T, rd0, rdT = nm.line_geometry(sc["r0"], sc["v0"], sc["rT"], sc["vT"])
    assert (rd0, rdT, rho_T) == (10.0, 0.1, 9850.0)
    t_lin = nm.linear_profile_time(rd0, rdT, rho_T)
    assert abs(t_lin - 4581.91175) < 5e-6
    assert nm.transfer_time(0.0, rd0, rdT, rho_T) == pytest.approx(t_lin, rel=1e-12)


def test_rho_at_times_matches_linear_profile(scenario):
    sc = scenario
    _, rho_T, rd0, rdT = nm.line_geometry(sc["r0"], sc["v0"], sc["rT"], sc["vT"])
    t_lin = nm.linear_profile_time(rd0, rdT, rho_T)
    times = np.vstack([np.linspace(0.0, t_lin, 6), nm.logmap_times([8.6, 2.0], [1.3, 1.0], t_lin, 6)])
    rho = nm.rho_at_times(times, 0.0, rd0, rdT, rho_T)
    k = (rdT - rd0) / rho_T
    exact = rd0 * np.expm1(k * times) / k
    assert np.all(rho[:, 0] == 0.0)
    np.testing.assert_allclose(rho[:, 1:], exact[:, 1:], rtol=1e-8, atol=0)


@pytest.mark.parametrize(
    "case, T",
    [
        ("approach", 4581.91),
        ("approach", 3000.0),
        ("approach", 6000.0),
        ("departure", 6000.0),
    ],
)
def test_solve_beta_round_trip(case, T):
    r0, v0, rT, vT = (
        ([10000.0, 0, 0], [-10.0, 0, 0], [150.0, 0, 0], [-0.1, 0, 0])
        if case == "approach"
        else ([150.0, 0, 0], [0.1, 0, 0], [10000.0, 0, 0], [10.0, 0, 0])
    )
    _, rho_T, rd0, rdT = nm.line_geometry(r0, v0, rT, vT)
    beta = nm.solve_beta(T, rd0, rdT, rho_T)
    assert nm.transfer_time(beta, rd0, rdT, rho_T) == pytest.approx(T, rel=1e-11)
    sig = np.linspace(0.0, 1.0, 2001)
    assert np.all(nm.rhodot(sig, beta, rd0, rdT) > 0.0)


def test_solve_beta_rejects_unreachable_times():
    with pytest.raises(ValueError):
        nm.solve_beta(985.0, 10.0, 0.1, 9850.0)  # approach needs T > rho_T / rd0 = 985 s
    with pytest.raises(ValueError):
        nm.solve_beta(1e5, 0.1, 10.0, 9850.0)  # departure needs T < rho_T / rd0 = 98500 s
    with pytest.raises(ValueError):
        nm.solve_beta(-1.0, 0.1, 10.0, 9850.0)


def test_beta_for_paper_T_is_small_and_positive(scenario):
    # 4581.91 s is the b = 1 time rounded down by 1.75 ms, so b is a hair above 1.
    assert 0.0 < scenario["beta"] < 1e-5


def test_logmap_reproduces_printed_times():
    t = nm.logmap_times(np.array([8.6]), np.array([1.3]), T_PAPER, 6)[0]
    for got, printed in zip(t, TABLE1["logmap"][0], strict=True):
        assert abs(got - float(printed)) <= 0.5 * 10.0 ** -_decimals(printed)
    assert t[0] == 0.0 and t[-1] == T_PAPER


def test_logmap_limits_and_batch():
    t = nm.logmap_times([1.0, 1.0 + 1e-12, 4.0], [2.0, 2.0, 2.4], 6000.0, 5)
    s = np.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(t[0], 6000.0 * s**2, rtol=1e-15)
    np.testing.assert_allclose(t[1], 6000.0 * s**2, rtol=1e-9)
    np.testing.assert_allclose(t[2], 6000.0 * np.log(1 + 3.0 * s**2.4) / np.log(4.0), rtol=1e-14)


def test_equal_column_times_match_printed():
    t = _column_times("equal")
    for got, printed in zip(t[1:-1], ["916.382", "1832.76", "2749.15", "3665.53"], strict=True):
        assert abs(got - float(printed)) <= 0.5 * 10.0 ** -_decimals(printed)


@pytest.mark.parametrize("name", list(TABLE1))
def test_table1(scenario, name):
    _, dv_printed, total_printed, fov_printed = TABLE1[name]
    res = nm.evaluate_scenario(scenario, _column_times(name)[None], fov_samples=4000)
    dv = res["dv_norm"][0]
    want = np.array([float(s) for s in dv_printed])
    assert np.max(np.abs(dv - want)) < 6e-5
    # Stronger: every impulse rounds to the printed digits.
    for got, printed in zip(dv, dv_printed, strict=True):
        assert abs(got - float(printed)) <= 0.5 * 10.0 ** -_decimals(printed)
    # The printed total is the sum of the printed (rounded) impulses: for the log-map column
    # the unrounded sum is 18.40205, one rounding step above the printed 18.4020. So compare
    # to within one unit of the last printed digit, and check the paper's rounding exactly.
    unit = 10.0 ** -_decimals(total_printed)
    assert abs(res["total_dv"][0] - float(total_printed)) < unit
    rounded_sum = sum(round(g, _decimals(p)) for g, p in zip(dv, dv_printed, strict=True))
    assert round(rounded_sum, _decimals(total_printed)) == float(total_printed)
    assert abs(res["max_fov_deg"][0] - float(fov_printed)) < 1e-3


def test_evaluate_lands_on_line_and_batches(scenario):
    sc = scenario
    times = np.vstack([_column_times(k) for k in TABLE1])
    res = nm.evaluate_scenario(sc, times, fov_samples=16)
    u, rho_T, rd0, rdT = nm.line_geometry(sc["r0"], sc["v0"], sc["rT"], sc["vT"])
    rho = nm.rho_at_times(times, sc["beta"], rd0, rdT, rho_T)
    r = sc["r0"] + rho[..., None] * u
    # Re-propagate each arc with the full STM from (r_m, v-_m + dv_m): must hit r_{m+1}.
    v_minus = np.empty_like(res["dv"])
    v_minus[:, 0] = sc["v0"]
    for m in range(times.shape[1] - 1):
        phi = nm.cw_stm(sc["n"], times[:, m + 1] - times[:, m])
        state = np.concatenate([r[:, m], v_minus[:, m] + res["dv"][:, m]], axis=-1)
        nxt = np.einsum("cij,cj->ci", phi, state)
        np.testing.assert_allclose(nxt[:, :3], r[:, m + 1], rtol=0, atol=1e-8)
        v_minus[:, m + 1] = nxt[:, 3:]
    v_end = v_minus[:, -1] + res["dv"][:, -1]
    np.testing.assert_allclose(v_end, np.broadcast_to(sc["vT"], v_end.shape), atol=1e-12)
    for i, k in enumerate(TABLE1):
        one = nm.evaluate_scenario(sc, _column_times(k)[None], fov_samples=16)
        for key in ("dv", "total_dv", "max_fov_deg", "min_gap", "largest_dv"):
            np.testing.assert_allclose(res[key][i], one[key][0], rtol=1e-13, atol=1e-13)


def test_fov_sampling_matches_full_stm_propagation():
    rng = np.random.default_rng(1)
    n = nm.mean_motion()
    dt = rng.uniform(100.0, 2000.0, (20, 3))
    r = rng.normal(size=(20, 3, 3)) * 1000.0
    v = rng.normal(size=(20, 3, 3))
    e = rng.normal(size=3)
    e /= np.linalg.norm(e)
    got = nm._max_fov_angle(n, dt, r, v, e, 33)
    ts = dt[..., None] * np.linspace(0.0, 1.0, 33)
    phi = nm.cw_stm(n, ts)
    pos = np.einsum("cmkij,cmj->cmki", phi[..., :3, :3], r)
    pos += np.einsum("cmkij,cmj->cmki", phi[..., :3, 3:], v)
    ref = np.arctan2(np.linalg.norm(np.cross(pos, e), axis=-1), pos @ e).max(axis=(1, 2))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)


def test_optimiser_helpers_at_printed_optimum(scenario):
    x = _column_times("optimised")[1:-1]
    fuel, g = nm.fuel_and_constraints(x, scenario, fov_samples=4000)
    assert fuel == pytest.approx(17.635, abs=1e-4)
    assert np.all(g >= 0.0)  # the paper's case-3 times meet all three constraints
    assert nm.objective_interior(x, scenario, penalty=1e3, fov_samples=4000) == fuel
    cons = nm.slsqp_constraints(scenario, fov_samples=4000)
    assert all(c["type"] == "ineq" for c in cons)
    vals = np.concatenate([np.atleast_1d(c["fun"](x)) for c in cons])
    assert vals.shape == (7,)  # 5 gaps, FOV, largest impulse
    np.testing.assert_allclose(vals[:5], np.diff(_column_times("optimised")) - 100.0)
    np.testing.assert_allclose(vals[5:], g[1:])
    # A violated gap is penalised.
    bad = x.copy()
    bad[3] = bad[2] + 10.0
    assert nm.objective_interior(bad, scenario, penalty=1e3) > nm.objective_interior(bad, scenario)
