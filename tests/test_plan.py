"""Plan evaluation: Table 1 of the paper, gradients against finite differences, jit/vmap, and the
continuous-time field-of-view maximum against dense sampling."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import column_times, compile_events, cw_matrix, fast_jit
from scipy.linalg import expm
from scipy.optimize import minimize_scalar

import glideslope_jax as g

COLUMNS = ("equal", "logmap", "optimized")
T_PAPER = 4581.91


# --------------------------------------------------------------------------------------------
# Table 1
# --------------------------------------------------------------------------------------------

# Decimals printed in Table 1 for each impulse of each column.
DV_DECIMALS = {"equal": [5, 5, 5, 5, 6, 6], "logmap": [4] * 6, "optimized": [4] * 6}


@pytest.mark.parametrize("column", COLUMNS)
def test_table1_impulses(table_plans, column):
    plan = table_plans[column]
    dv = np.asarray(plan.dv_norm)
    printed = np.asarray(g.TABLE1[column]["dv"])
    assert dv.shape == (6,)
    np.testing.assert_allclose(dv, printed, rtol=0, atol=6e-5)
    # Each impulse rounds to the printed digits.
    for d, p, k in zip(dv, printed, DV_DECIMALS[column], strict=True):
        assert round(float(d), k) == pytest.approx(p, abs=1e-12), (d, p)


# The log-map total is not in this list: its six impulses each round to the printed digits,
# but their exact sum is 18.40205, while the paper prints 18.4020, the sum of its rounded
# impulses; test_table1_totals_as_sum_of_printed_impulses checks that column as printed.
@pytest.mark.parametrize(("column", "tol"), [("equal", 5e-5), ("optimized", 5e-4)])
def test_table1_totals(table_plans, column, tol):
    plan = table_plans[column]
    total = float(plan.total_dv)
    assert total == pytest.approx(float(np.sum(np.asarray(plan.dv_norm))), rel=1e-14)
    assert abs(total - g.TABLE1[column]["total"]) <= tol, total


@pytest.mark.parametrize("column", COLUMNS)
def test_table1_totals_as_sum_of_printed_impulses(table_plans, column):
    # The paper's totals are the sums of its rounded impulses (18.4020 = 9.0803 + ... + 0.0756):
    # rounding our impulses to the printed digits and summing gives the printed total.
    plan = table_plans[column]
    rounded = sum(round(float(d), k) for d, k in zip(np.asarray(plan.dv_norm), DV_DECIMALS[column], strict=True))
    decimals = {"equal": 4, "logmap": 4, "optimized": 3}[column]
    assert round(rounded, decimals) == pytest.approx(g.TABLE1[column]["total"], abs=1e-12)


@pytest.mark.parametrize("column", COLUMNS)
def test_table1_max_fov(table_plans, column):
    assert abs(float(table_plans[column].max_fov_deg) - g.TABLE1[column]["max_fov_deg"]) <= 1e-3


def test_table1_constraints_and_status(table_plans):
    for column in COLUMNS:
        plan = table_plans[column]
        assert g.RESULTS(int(plan.result)) is g.RESULTS.ok
        assert bool(plan.feasible) and bool(plan.fov_ok) and bool(plan.gap_ok) and bool(plan.dv_ok)
        assert float(plan.largest_dv) == pytest.approx(float(np.max(np.asarray(plan.dv_norm))), rel=1e-15)
    # Smallest gap of the optimised column: the last arc, 4581.91 - 4478.59 s.
    assert float(table_plans["optimized"].min_gap) == pytest.approx(103.32, rel=1e-12)


@pytest.mark.parametrize("column", COLUMNS)
def test_plan_is_consistent(scn, table_plans, column, n_orbit):
    plan = table_plans[column]
    times, pos = np.asarray(plan.times), np.asarray(plan.positions)
    vm, vp, dv = np.asarray(plan.v_minus), np.asarray(plan.v_plus), np.asarray(plan.dv)
    np.testing.assert_array_equal(times, column_times(scn, column))
    # Impulse points on the ideal line, from r0 to rT, moving monotonically along it.
    np.testing.assert_allclose(pos[0], [10000.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(pos[-1], [150.0, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(pos[:, 1:], 0.0)
    assert np.all(np.diff(pos[:, 0]) < 0)
    np.testing.assert_array_equal(vm[0], [-10.0, 0, 0])
    np.testing.assert_array_equal(vp[-1], [-0.1, 0, 0])
    np.testing.assert_allclose(dv, vp - vm, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(np.asarray(plan.dv_norm), np.linalg.norm(dv, axis=1), rtol=1e-14)
    # Each coasting arc, propagated by the matrix exponential, reaches the next impulse point
    # with the next impulse's v_minus.
    for m in range(5):
        state = expm(cw_matrix(n_orbit) * (times[m + 1] - times[m])) @ np.concatenate([pos[m], vp[m]])
        np.testing.assert_allclose(state[:3], pos[m + 1], rtol=0, atol=1e-7)
        np.testing.assert_allclose(state[3:], vm[m + 1], rtol=0, atol=1e-10)
    # The impulse points follow rho(t) of the profile.
    u, rho_T, rd0, rdT = g.line(scn)
    rho = np.asarray(g.rho_at_times(times, plan.beta, rd0, rdT, rho_T))
    np.testing.assert_allclose(pos[1:-1, 0], 10000.0 - rho[1:-1], rtol=1e-13)
    assert float(plan.b) == pytest.approx(math.exp(float(plan.beta) / 9850.0), rel=1e-15)


def test_equal_column_is_linear_profile(table_plans):
    # T = 4581.91 is the b = 1 time rounded to 10 ms; beta is then tiny but not zero.
    beta = float(table_plans["equal"].beta)
    assert 0 < abs(beta) < 1e-5


# --------------------------------------------------------------------------------------------
# Gradients against central finite differences
# --------------------------------------------------------------------------------------------

# Parameter vector: r0 (3), T, a, n, w (4 interior offsets as fractions of T), db (beta offset).
# times = T * [0, logmap fraction(a, n)_1..4 + w, 1]; beta = (root for r0, T) + db. At w = 0,
# db = 0 this is case 2 of the paper; d/dw_i / T is the derivative in the interior firing time
# t_i, d/dT scales every time with T, d/ddb is the partial derivative in beta.
X0 = np.array([10000.0, 0.0, 0.0, T_PAPER, 8.6, 1.3, 0.0, 0.0, 0.0, 0.0, 0.0])
FD_STEPS = np.array([1e-2, 1e-2, 1e-2, 1e-2, 1e-5, 1e-6, 1e-7, 1e-7, 1e-7, 1e-7, 1e-5])
GROUPS = {
    "r0": slice(0, 3),
    "T": slice(3, 4),
    "a_n": slice(4, 6),
    "interior_times": slice(6, 10),
    "beta": slice(10, 11),
}


def _fuel(x, scn):
    r0, T, a, n, w, db = x[0:3], x[3], x[4], x[5], x[6:10], x[10]
    s = scn._replace(r0=r0)
    frac = g.logmap_times(1.0, 6, a, n)
    times = T * jnp.concatenate([frac[:1], frac[1:-1] + w, frac[-1:]])
    beta = g.scenario_beta(s, times[-1]) + db
    return g.evaluate(s, times, beta, throw=False).total_dv


@pytest.fixture(scope="module")
def fuel_grads(scn):
    f = fast_jit(lambda x: _fuel(x, scn))
    grad = np.asarray(fast_jit(jax.grad(lambda x: _fuel(x, scn)))(jnp.asarray(X0)))
    fd = np.empty_like(X0)
    for i, h in enumerate(FD_STEPS):
        e = np.zeros_like(X0)
        e[i] = h
        fd[i] = (float(f(jnp.asarray(X0 + e))) - float(f(jnp.asarray(X0 - e)))) / (2 * h)
    return grad, fd, float(f(jnp.asarray(X0)))


def test_fuel_function_is_case2(fuel_grads):
    assert fuel_grads[2] == pytest.approx(g.TABLE1["logmap"]["total"], abs=1e-4)


@pytest.mark.parametrize("group", list(GROUPS))
def test_fuel_gradient_vs_finite_differences(fuel_grads, group):
    grad, fd, _ = fuel_grads
    sl = GROUPS[group]
    gs, fs = grad[sl], fd[sl]
    assert np.all(np.isfinite(gs))
    if group == "r0":
        # Mirror symmetry in y: the fuel is even in r0_y, so that derivative is zero.
        assert abs(gs[1]) <= 1e-12 and abs(fs[1]) <= 1e-9
        gs, fs = gs[[0, 2]], fs[[0, 2]]
    assert np.all(np.abs(fs) > 1e-6)  # a real slope, not a zero compared with a zero
    np.testing.assert_allclose(gs, fs, rtol=1e-5)


def test_impulse_jacobian_wrt_r0_vs_finite_differences(scn):
    # d dv / d r0 for every impulse component, including the out-of-plane response to r0_y
    # (a planar plan must still have the right sensitivity to leaving the plane).
    times = jnp.asarray(g.TABLE1["logmap"]["times"])

    def dv_of(r0):
        return g.evaluate(scn._replace(r0=r0), times, throw=False).dv

    jac = np.asarray(fast_jit(jax.jacfwd(dv_of))(scn.r0))  # (6, 3, 3)
    f = fast_jit(dv_of)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-2
        fd = (np.asarray(f(scn.r0 + e)) - np.asarray(f(scn.r0 - e))) / 2e-2
        assert np.linalg.norm(fd) > 1e-6
        err = np.linalg.norm(jac[..., k] - fd) / np.linalg.norm(fd)
        assert err <= 1e-5, (k, err, jac[..., k], fd)


# --------------------------------------------------------------------------------------------
# jit and vmap
# --------------------------------------------------------------------------------------------


def _plans_close(p, q, rtol=1e-12):
    for name, x, y in zip(p._fields, p, q, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype == bool or np.issubdtype(x.dtype, np.integer):
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * max(np.abs(y).max(), 1.0), err_msg=name)


def test_jit_equals_eager(scn):
    times = jnp.asarray(g.TABLE1["optimized"]["times"])
    eager = g.evaluate(scn, times)
    jitted = jax.jit(lambda s, t: g.evaluate(s, t, throw=False))(scn, times)
    _plans_close(jitted, eager)


def test_a_python_float_does_not_compile_again(scn):
    """A scenario field or beta given as a Python float (weakly typed to JAX) runs the program
    an array compiled, with the same numbers: no trace and no compile on the second call."""
    times = jnp.asarray(g.TABLE1["logmap"]["times"])
    beta = g.scenario_beta(scn)
    first = g.evaluate(scn, times, beta)
    with compile_events() as events:
        again = g.evaluate(scn._replace(duration=float(scn.duration), min_gap=float(scn.min_gap)), times, float(beta))
    assert events == []
    _plans_close(again, first, rtol=0.0)


AN = np.array([[8.6, 1.3], [2.0, 1.0], [1.1, 0.9], [4.0, 1.2], [10.0, 1.6]])


def test_vmap_over_a_n_equals_loop(scn):
    def plan_an(a, n):
        return g.evaluate(scn, g.logmap_times(T_PAPER, 6, a, n), throw=False)

    batch = jax.jit(jax.vmap(plan_an))(jnp.asarray(AN[:, 0]), jnp.asarray(AN[:, 1]))
    assert batch.total_dv.shape == (len(AN),)
    for i, (a, n) in enumerate(AN):
        loop = g.evaluate(scn, g.logmap_times(T_PAPER, 6, float(a), float(n)), throw=False)
        _plans_close(jax.tree_util.tree_map(lambda x, i=i: x[i], batch), loop)
    assert float(batch.total_dv[0]) == pytest.approx(float(g.TABLE1["logmap"]["total"]), abs=1e-4)


# --------------------------------------------------------------------------------------------
# Field of view
# --------------------------------------------------------------------------------------------

SAMPLES = 20000


def _dense_arc(n, dt, r, v, samples=SAMPLES):
    """States at `samples` equal steps over [0, dt] by repeated matrix-exponential doubling."""
    step = expm(cw_matrix(n) * (dt / (samples - 1)))
    states = np.empty((samples, 6))
    states[0] = np.concatenate([r, v])
    filled, power = 1, step
    while filled < samples:
        m = min(filled, samples - filled)
        states[filled : filled + m] = states[:m] @ power.T
        filled += m
        power = power @ power
    return states


def _angle3d(r, e):
    return np.arctan2(np.linalg.norm(np.cross(r, e), axis=-1), r @ e)


def _true_arc_max(n, dt, r, v, e):
    states = _dense_arc(n, dt, r, v)
    ang = _angle3d(states[:, :3], e)
    j = int(np.argmax(ang))
    h = dt / (SAMPLES - 1)
    phi = lambda t: -_angle3d((expm(cw_matrix(n) * t) @ np.concatenate([r, v]))[:3], e)
    lo, hi = max(j - 1, 0) * h, min(j + 1, SAMPLES - 1) * h
    res = minimize_scalar(phi, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * h})
    return max(ang.max(), -res.fun), states


def _scenario_3d():
    r0, rT = np.array([9000.0, 800.0, -1200.0]), np.array([150.0, 20.0, -10.0])
    u = (rT - r0) / np.linalg.norm(rT - r0)
    v0 = 9.0 * u + np.array([0.0, 0.3, 0.2])
    vT = 0.1 * u + np.array([0.0, 0.05, 0.0])
    return g.Scenario.create(r0, v0, rT, vT, fov_deg=60.0)


def _fov_cases():
    appr = g.paper_approach()
    tilted = g.Scenario.create([10000.0, 0, 0], [-10.0, 0, 0], [150.0, 0, 0], [-0.1, 0, 0], T_PAPER, axis_angle_deg=8.0)
    s3 = _scenario_3d()
    return {
        "equal_A0": (appr, np.asarray(g.equal_times(appr.duration, 6))),
        "optimized_A0": (appr, np.asarray(g.TABLE1["optimized"]["times"])),
        "logmap_A8deg": (tilted, np.asarray(g.logmap_times(T_PAPER, 6, 2.0, 1.0))),
        "equal_3d": (s3, np.asarray(g.equal_times(s3.duration, 6))),
    }


@pytest.fixture(scope="module")
def fov_cases():
    out = {}
    for name, (s, times) in _fov_cases().items():
        out[name] = (s, g.evaluate(s, times))
    return out


@pytest.mark.parametrize("case", ["equal_A0", "optimized_A0", "logmap_A8deg", "equal_3d"])
def test_fov_max_is_continuous_time_max(fov_cases, case, n_orbit):
    s, plan = fov_cases[case]
    e = np.asarray(s.axis)
    times, pos, vp = np.asarray(plan.times), np.asarray(plan.positions), np.asarray(plan.v_plus)
    arc_max = np.empty(5)
    for m in range(5):
        true, states = _true_arc_max(n_orbit, times[m + 1] - times[m], pos[m], vp[m], e)
        arc_max[m] = np.degrees(true)
        if case == "logmap_A8deg":
            # In the x-z plane, in front of the target, the angle is eq. 13 of the paper.
            x, z = states[:, 0], states[:, 2]
            A = math.radians(8.0)
            assert np.all(x * math.cos(A) + z * math.sin(A) > 0)
            assert np.abs(states[:, 1]).max() == 0.0
            eq13 = np.arctan(np.abs((x * math.sin(A) - z * math.cos(A)) / (x * math.cos(A) + z * math.sin(A))))
            np.testing.assert_allclose(eq13, _angle3d(states[:, :3], e), rtol=1e-10, atol=1e-13)
        if case == "equal_3d":
            assert np.abs(states[:, 1]).max() > 10.0  # genuinely out of plane
    np.testing.assert_allclose(np.asarray(plan.fov_arc_deg), arc_max, rtol=0, atol=1e-3)
    assert abs(float(plan.max_fov_deg) - arc_max.max()) <= 1e-3
    # The maximum lies between impulses, not at them, for at least one arc: sampling at the
    # impulse points alone would miss it.
    at_impulses = np.degrees(_angle3d(pos, e)).max()
    assert arc_max.max() > at_impulses + 1e-2


def test_fov_axis_is_unit_and_as_requested(fov_cases):
    A = math.radians(8.0)
    np.testing.assert_allclose(np.asarray(fov_cases["logmap_A8deg"][0].axis), [math.cos(A), 0, math.sin(A)], atol=1e-15)
    np.testing.assert_allclose(np.asarray(fov_cases["equal_A0"][0].axis), [1.0, 0, 0], atol=1e-15)


@pytest.mark.parametrize("A_deg", [-150.0, -40.0, 0.0, 8.0, 30.0, 120.0])
def test_los_angle_in_plane_is_eq13(A_deg):
    rng = np.random.default_rng(int(A_deg) + 200)
    A = math.radians(A_deg)
    e = np.array([math.cos(A), 0.0, math.sin(A)])
    pts = rng.normal(scale=5000.0, size=(400, 3))
    pts[:, 1] = 0.0
    front = pts[pts @ e > 0]
    x, z = front[:, 0], front[:, 2]
    eq13 = np.arctan(np.abs((x * math.sin(A) - z * math.cos(A)) / (x * math.cos(A) + z * math.sin(A))))
    got = np.asarray(g.los_angle(jnp.asarray(front), jnp.asarray(e)))
    np.testing.assert_allclose(got, eq13, rtol=1e-12, atol=1e-14)


def test_los_angle_3d_and_behind():
    e = jnp.array([1.0, 0.0, 0.0])
    r = jnp.array([[1.0, 1.0, 0.0], [1.0, 0.0, -1.0], [1.0, 1.0, 1.0], [-1.0, 0.0, 1.0], [-5.0, 0.0, 0.0]])
    ref = [math.pi / 4, math.pi / 4, math.atan(math.sqrt(2.0)), 3 * math.pi / 4, math.pi]
    np.testing.assert_allclose(np.asarray(g.los_angle(r, e)), ref, rtol=1e-14)
