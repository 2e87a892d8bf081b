"""Closed-loop glideslope guidance, the nonlinear truth model and the Monte Carlo (issue 6)."""

import json
import math

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import glideslope_jax as gs  # noqa: E402
from glideslope_jax._closedloop import (  # noqa: E402
    DEFAULT_ERRORS,
    GuidanceErrors,
    execute_burn,
    monte_carlo,
    simulate_closed_loop,
    simulate_open_loop,
)
from glideslope_jax._cw import MU_EARTH  # noqa: E402
from glideslope_jax._montecarlo_cli import main as cli_main  # noqa: E402
from glideslope_jax._truth import orbit_radius, propagate_truth, relative_acceleration  # noqa: E402

N_MEAN = float(gs.mean_motion(400e3))
RADIUS = float(orbit_radius(N_MEAN))
RUNS = 10000

_propagate = jax.jit(propagate_truth, static_argnames=("truth", "steps"))


@pytest.fixture(scope="module")
def scn():
    return gs.paper_approach()


@pytest.fixture(scope="module")
def plan(scn):
    # Table 1's log-map column (a = 8.6, n = 1.3).
    return gs.evaluate(scn, gs.logmap_times(scn.duration, 6, 8.6, 1.3))


# --------------------------------------------------------------------------- truth model


def test_radius_is_the_400km_orbit():
    assert RADIUS == pytest.approx(6378137.0 + 400e3, rel=1e-12)


def test_linearisation_is_exactly_cw():
    """Jacobian of the exact relative acceleration at the target = the CW system matrix."""

    def f(s):
        return jnp.concatenate([s[3:], relative_acceleration(s[:3], s[3:], N_MEAN, RADIUS)])

    zero = jnp.zeros(6)
    assert np.all(np.asarray(f(zero)) == 0.0)  # the target is an equilibrium, to the bit
    J = np.asarray(jax.jacfwd(f)(zero))
    n = N_MEAN
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 5] = 2 * n  # x'' = 2 n z'
    A[4, 1] = -(n**2)  # y'' = -n^2 y
    A[5, 3] = -2 * n  # z'' = -2 n x' + 3 n^2 z
    A[5, 2] = 3 * n**2
    np.testing.assert_allclose(J, A, rtol=0, atol=1e-12 * n**2)
    # The CW STM is exp(A t): the same matrix generates it.
    from scipy.linalg import expm

    np.testing.assert_allclose(np.asarray(gs.cw_stm(n, 700.0)), expm(A * 700.0), rtol=1e-10, atol=1e-12)


def test_small_offsets_agree_with_cw_to_second_order():
    """Nonlinear minus CW shrinks as the square of the offset (the quadratic terms)."""
    r = np.array([400.0, 30.0, -120.0])
    v = np.array([-0.3, 0.02, 0.15])
    t = 1500.0
    gaps = []
    for eps in (1.0, 0.5, 0.25):
        rn, vn = _propagate(N_MEAN, t, eps * r, eps * v, truth="nonlinear", steps=512)
        rc, vc = gs.cw_propagate(N_MEAN, t, eps * r, eps * v)
        gaps.append(float(np.linalg.norm(rn - rc)))
    # second order: halving the offset quarters the gap
    assert gaps[0] / gaps[1] == pytest.approx(4.0, rel=0.02)
    assert gaps[1] / gaps[2] == pytest.approx(4.0, rel=0.02)
    # and its size is the expected (offset / R) fraction of the motion: ~|r|^2 / R
    assert 1e-3 * np.dot(r, r) / RADIUS < gaps[0] < 1e2 * np.dot(r, r) / RADIUS


def _lvlh_basis(theta):
    """LVLH axes in an inertial frame for a target at angle theta on an equatorial circle."""
    rhat = np.array([math.cos(theta), math.sin(theta), 0.0])
    vhat = np.array([-math.sin(theta), math.cos(theta), 0.0])
    z = -rhat
    x = vhat
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)  # columns


def test_nonlinear_truth_matches_inertial_two_body():
    """Independent check of the frame derivation: integrate both bodies inertially."""
    n, R = N_MEAN, RADIUS
    rho0 = np.array([3000.0, -200.0, 500.0])
    drho0 = np.array([-3.0, 0.4, 1.0])
    t = 1200.0
    omega = np.array([0.0, -n, 0.0])  # LVLH rate in LVLH components
    C0 = _lvlh_basis(0.0)
    rt0, vt0 = np.array([R, 0, 0.0]), np.array([0, n * R, 0.0])
    rc0 = rt0 + C0 @ rho0
    vc0 = vt0 + C0 @ (drho0 + np.cross(omega, rho0))

    def two_body(_, s):
        r = s[:3]
        return np.concatenate([s[3:], -MU_EARTH * r / np.linalg.norm(r) ** 3])

    sol = solve_ivp(two_body, (0, t), np.concatenate([rc0, vc0]), method="DOP853", rtol=1e-13, atol=1e-8)
    rc, vc = sol.y[:3, -1], sol.y[3:, -1]
    th = n * t
    Ct = _lvlh_basis(th)
    rt = R * np.array([math.cos(th), math.sin(th), 0.0])
    vt = n * R * np.array([-math.sin(th), math.cos(th), 0.0])
    rho_ref = Ct.T @ (rc - rt)
    drho_ref = Ct.T @ (vc - vt) - np.cross(omega, rho_ref)
    rho, drho = _propagate(n, t, jnp.asarray(rho0), jnp.asarray(drho0), truth="nonlinear", steps=512)
    np.testing.assert_allclose(np.asarray(rho), rho_ref, atol=1e-6)
    np.testing.assert_allclose(np.asarray(drho), drho_ref, atol=1e-9)
    # and CW is visibly different at this range (the test would catch a CW-only model)
    rho_cw, _ = gs.cw_propagate(n, t, rho0, drho0)
    assert np.linalg.norm(np.asarray(rho_cw) - rho_ref) > 1.0


def test_rk4_step_halving_over_the_paper_approach(scn, plan):
    """Halving the RK4 step moves the end state by < 1e-6 m over the 4582 s approach.

    Open loop: nothing re-targets the drift away, so the integration error of all five arcs
    reaches the end point (closed loop it is re-absorbed at every burn).
    """
    a = simulate_open_loop(scn, plan, truth="nonlinear", steps_per_arc=256)
    b = simulate_open_loop(scn, plan, truth="nonlinear", steps_per_arc=512)
    assert float(np.max(np.abs(a.r_final - b.r_final))) < 1e-6
    assert float(np.max(np.abs(a.v_final - b.v_final))) < 1e-9


# --------------------------------------------------------------------------- guidance loop


@pytest.mark.parametrize("sim", [simulate_closed_loop, simulate_open_loop])
def test_zero_errors_cw_truth_reproduces_plan(scn, plan, sim):
    run = sim(scn, plan, GuidanceErrors(), 0, truth="cw")
    dv_scale = float(np.max(np.abs(plan.dv)))
    r_scale = float(np.max(np.abs(plan.positions)))
    np.testing.assert_allclose(np.asarray(run.dv), np.asarray(plan.dv), rtol=0, atol=1e-9 * dv_scale)
    np.testing.assert_allclose(np.asarray(run.dv_commanded), np.asarray(plan.dv), rtol=0, atol=1e-9 * dv_scale)
    np.testing.assert_allclose(np.asarray(run.r_burn), np.asarray(plan.positions), rtol=0, atol=1e-9 * r_scale)
    assert float(run.fuel) == pytest.approx(float(plan.total_dv), rel=1e-9)
    assert float(np.max(np.abs(run.pos_error))) < 1e-9 * r_scale
    assert not bool(run.singular)
    # 33 samples per arc sit a hair under the refined maximum of the plan
    assert float(plan.max_fov_deg) - 0.05 < float(run.max_fov_deg) <= float(plan.max_fov_deg) + 1e-9


def test_zero_errors_nonlinear_truth_closed_loop_beats_open_loop(scn, plan):
    c = simulate_closed_loop(scn, plan, truth="nonlinear")
    o = simulate_open_loop(scn, plan, truth="nonlinear")
    ec, eo = float(np.linalg.norm(c.pos_error)), float(np.linalg.norm(o.pos_error))
    print(f"\nnonlinear truth, zero errors: terminal |dr| open loop {eo:.4f} m, closed loop {ec:.3e} m")
    print(f"  fuel open {float(o.fuel):.5f} m/s, closed {float(c.fuel):.5f} m/s, nominal {float(plan.total_dv):.5f}")
    assert ec < eo
    assert ec < 0.1 and eo > 1.0  # mm-level after re-targeting, the CW model error left open
    # the last burn nulls the velocity on the measured (here exact) state
    assert float(np.max(np.abs(c.vel_error))) < 1e-12


def test_execute_burn_errors():
    dv = jnp.array([3.0, -1.0, 2.0])
    out = execute_burn(dv, 0.05, 0.1, jnp.array([0.3, 0.7, -0.2]))
    assert float(jnp.linalg.norm(out)) == pytest.approx(1.05 * float(jnp.linalg.norm(dv)), rel=1e-12)
    cos = float(jnp.dot(out, dv) / (jnp.linalg.norm(out) * jnp.linalg.norm(dv)))
    assert math.acos(min(cos, 1.0)) == pytest.approx(0.1, rel=1e-9)
    assert np.all(np.asarray(execute_burn(jnp.zeros(3), 0.05, 0.1, jnp.ones(3))) == 0.0)
    # pointing direction parallel to the burn: still a finite result of the right size
    out = execute_burn(dv, 0.0, 0.1, dv)
    assert np.all(np.isfinite(np.asarray(out)))


def test_guidance_errors_create():
    e = GuidanceErrors.create(1.0, 0.01, 0.02, 3.0)
    assert e.burn_point_sigma == pytest.approx(math.radians(3.0))
    assert e.burn_point_sigma_deg == pytest.approx(3.0)


# --------------------------------------------------------------------------- Monte Carlo


@pytest.fixture(scope="module")
def mc_default(scn, plan):
    return monte_carlo(scn, plan, DEFAULT_ERRORS, 7, RUNS, truth="cw")


def test_monte_carlo_10k_runs(scn, plan, mc_default):
    res = mc_default
    assert res.runs == RUNS
    for st in (res.closed_loop, res.open_loop):
        assert st.pos_error.shape == (RUNS, 3) and st.vel_error.shape == (RUNS, 3)
        assert st.fuel.shape == (RUNS,) and st.max_fov_deg.shape == (RUNS,)
        assert st.pos_cov.shape == (3, 3) and st.pos_3sigma.shape == (3,)
        assert np.all(np.isfinite(st.pos_error)) and np.all(np.isfinite(st.fuel))
        assert 0.0 <= st.p_fov_exit <= 1.0
    cl, ol = res.closed_loop, res.open_loop
    assert np.all(cl.pos_3sigma < ol.pos_3sigma)
    assert cl.pos_norm_p997 < ol.pos_norm_p997
    assert int(cl.n_singular) == 0
    # Open loop flies the nominal impulses: its fuel is the nominal one times (1 + scale error).
    assert abs(ol.fuel_excess_mean) < 5 * ol.fuel_std / math.sqrt(RUNS)
    # Closed-loop final velocity error is the navigation velocity error plus the last burn's
    # execution error: 3-sigma close to 3 * 0.01 m/s on each axis.
    np.testing.assert_allclose(cl.vel_3sigma, 3 * DEFAULT_ERRORS.nav_vel_sigma, rtol=0.05)
    assert res.trajectories_closed.shape == (50, 5, 33, 3)
    json.dumps(res.summary())


def test_3sigma_shrinks_with_navigation_sigma(scn, plan, mc_default):
    """Smaller navigation errors, smaller terminal dispersion (burn errors fixed)."""
    p3 = [mc_default.closed_loop.pos_3sigma]
    v3 = [mc_default.closed_loop.vel_3sigma]
    for f in (0.3, 0.1):
        e = DEFAULT_ERRORS._replace(
            nav_pos_sigma=f * DEFAULT_ERRORS.nav_pos_sigma, nav_vel_sigma=f * DEFAULT_ERRORS.nav_vel_sigma
        )
        st = monte_carlo(scn, plan, e, 7, RUNS, truth="cw").closed_loop
        p3.append(st.pos_3sigma)
        v3.append(st.vel_3sigma)
    p3, v3 = np.array(p3), np.array(v3)
    assert np.all(np.diff(p3, axis=0) < 0), p3
    assert np.all(np.diff(v3, axis=0) < 0), v3
    # With the burns perfect and CW truth the dispersion is linear in the navigation sigmas.
    nav_only = [
        monte_carlo(scn, plan, GuidanceErrors(s, 0.01 * s), 7, RUNS, truth="cw").closed_loop.pos_3sigma
        for s in (1.0, 0.1)
    ]
    np.testing.assert_allclose(nav_only[1], 0.1 * nav_only[0], rtol=1e-9)


def test_same_seed_same_statistics(scn, plan, mc_default):
    again = monte_carlo(scn, plan, DEFAULT_ERRORS, 7, RUNS, truth="cw")
    assert again.summary()["closed_loop"] == mc_default.summary()["closed_loop"]
    assert again.summary()["open_loop"] == mc_default.summary()["open_loop"]
    other = monte_carlo(scn, plan, DEFAULT_ERRORS, 8, RUNS, truth="cw")
    assert other.closed_loop.pos_3sigma[0] != mc_default.closed_loop.pos_3sigma[0]


def test_nonlinear_monte_carlo_small(scn, plan):
    """A small nonlinear campaign: finite, closed loop far tighter than open loop."""
    res = monte_carlo(scn, plan, DEFAULT_ERRORS, 3, 64, truth="nonlinear", steps_per_arc=32, keep_trajectories=4)
    assert res.trajectories_open.shape == (4, 5, 33, 3)
    assert res.closed_loop.pos_norm_p997 < 0.1 * res.open_loop.pos_norm_p997


def test_plot_monte_carlo(tmp_path, mc_default):
    from glideslope_jax._closedloop import plot_monte_carlo

    paths = plot_monte_carlo(mc_default, tmp_path, max_trajectories=10)
    assert set(paths) == {"trajectories", "terminal_error", "fuel"}
    for p in paths.values():
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- CLI


def _write(tmp_path, obj, name="scn.json"):
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return str(p)


PAPER_JSON = {
    "r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
    "duration": 4581.91, "impulses": 6,
    "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15},
    "firing": {"logmap": {"a": 8.6, "n": 1.3}},
    "errors": {"nav_pos_sigma": 0.5, "nav_vel_sigma": 0.005, "burn_scale_sigma": 0.01, "burn_point_sigma_deg": 1.0},
}  # fmt: skip


def test_cli_montecarlo(tmp_path, capsys):
    out = tmp_path / "out"
    # Same sizes as mc_default (runs, chunk, kept trajectories), so the compiled chunk is reused.
    rc = cli_main(
        ["montecarlo", _write(tmp_path, PAPER_JSON), "--runs", str(RUNS), "--seed", "1", "--out", str(out),
         "--truth", "cw", "--nav-pos-sigma", "2.0", "--plot-runs", "50"]
    )  # fmt: skip
    assert rc == 0
    cap = capsys.readouterr()
    assert "P(leave FOV)" in cap.out and "[m]" in cap.out and "chunk 2/2" in cap.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == RUNS and summary["truth"] == "cw"
    assert summary["errors"]["nav_pos_sigma_m"] == 2.0  # the option overrides the file
    assert summary["errors"]["nav_vel_sigma_mps"] == 0.005  # the file overrides the default
    for name in summary["plots"].values():
        assert (out / name).stat().st_size > 1000


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"r0": [1, 2]}, "r0"),
        ({"firing": {"logmap": {"a": 8.6}}}, "firing.logmap"),
        ({"firing": "random"}, "firing"),
        ({"errors": {"nav_pos_sigma": -1}}, "errors.nav_pos_sigma"),
        ({"errors": {"nav_sigma": 1}}, "errors.nav_sigma"),
        ({"constraints": {"fov": 40}}, "constraints.fov"),
        ({"duration": 100.0}, "duration"),
        ({"impulses": 1}, "impulses"),
        ({"firing": {"times": [0, 2000, 1000, 3000, 4000, 4581.91]}}, "times"),
        ({"firing": {"times": [0, 1000, 4581.91]}}, "firing.times"),
    ],
)
def test_cli_bad_input_names_field(tmp_path, capsys, patch, field):
    obj = {**PAPER_JSON, **patch}
    rc = cli_main(["montecarlo", _write(tmp_path, obj), "--runs", "10", "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert field in err, err


def test_cli_missing_file(tmp_path, capsys):
    assert cli_main(["montecarlo", str(tmp_path / "nope.json"), "--runs", "10"]) == 2
    assert "scenario" in capsys.readouterr().err
