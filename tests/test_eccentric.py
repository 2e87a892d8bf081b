"""Eccentric target orbits end to end: the Yamanaka-Ankersen dynamics behind the kernel's
seam (YA), e = 0 against the CW path (Table 1 to 1e-12), the transition matrix's
properties, the eccentric nonlinear truth against scipy's two-body integration, open-loop
misses on the nonlinear truth (quadratic for YA plans, linear for CW plans), gradients in e
and the true anomaly against central finite differences, scenario keys and their errors,
batches and the Monte Carlo.

The YA planner compiles for about a minute on 2 cores, so it is compiled once here: one
plan_batch of two rows (grid, refinement, Newton), checked against a brute-force search.
"""

import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import glideslope_jax as gs
from glideslope_jax import CW, TargetOrbit
from glideslope_jax._cw import R_EARTH
from glideslope_jax._io import scenario_from_dict as _parse
from glideslope_jax._kepler import eccentric_anomaly
from glideslope_jax._truth import propagate_truth
from glideslope_jax._ya import YA, ya_stm

sys.path.insert(0, str(Path(__file__).parent))
from conftest import fast_jit  # noqa: E402
from test_ya import _truth  # noqa: E402  (scipy DOP853 two-body reference, rtol 1e-12)

jax.config.update("jax_enable_x64", True)

# The library's XLA options, as its own programs compile (a third less XLA time than the defaults).
_eval = jax.jit(gs.evaluate, compiler_options=gs.COMPILER_OPTIONS)
_stm = jax.jit(ya_stm)
APPROACH = dict(r0=[10000.0, 0, 0], v0=[-10.0, 0, 0], rT=[150.0, 0, 0], vT=[-0.1, 0, 0])
CONS = dict(fov_deg=40.0, min_gap=100.0, max_dv=15.0)


def _ecc(e, scale=1.0, theta_deg=0.0, **kw):
    geo = {k: [scale * x for x in v] for k, v in APPROACH.items()}
    target = {"eccentricity": e, "perigee_altitude": 400e3, "true_anomaly_deg": theta_deg}
    return gs.Scenario.create(**geo, duration=gs.PAPER_T, target=target, **{**CONS, **kw})


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))


# ---- e = 0 is the CW path ------------------------------------------------------------------


def test_circular_ya_gives_table1_to_1e12():
    scn = gs.paper_approach()
    circ = scn._replace(target=TargetOrbit.circular(scn.mean_motion))
    for name, col in gs.TABLE1.items():
        times = gs.equal_times(scn.duration, 6) if col["times"] is None else jnp.asarray(col["times"])
        p, q = _eval(scn, times), _eval(circ, times)
        assert _rel(q.total_dv, p.total_dv) < 1e-12, name
        assert _rel(q.dv_norm, p.dv_norm) < 1e-12, name
        assert _rel(q.max_fov_deg, p.max_fov_deg) < 1e-12, name
        assert _rel(q.fov_arc_deg, p.fov_arc_deg) < 1e-12, name
        assert int(q.result) == int(p.result)
        # and the printed table itself, as the CW path reproduces it
        np.testing.assert_allclose(np.asarray(q.dv_norm), col["dv"], atol=6e-4 if name != "equal" else 6e-6)


def test_circular_ya_methods_equal_cw_methods():
    n = gs.mean_motion(400e3)
    ya, cw = YA(TargetOrbit.circular(n)), CW(n)
    rng = np.random.default_rng(3)
    comp = lambda scale: tuple(jnp.asarray(rng.normal(size=40) * scale) for _ in range(3))  # noqa: E731
    r0, v0, r1 = comp(1000.0), comp(1.0), comp(300.0)
    t0, tau = jnp.asarray(rng.uniform(0, 5000, 40)), jnp.asarray(rng.uniform(20, 3000, 40))
    scale_r, scale_v = 1000.0, 1.0

    # Every method of both models in one compiled program, as the kernel calls them (eagerly
    # the Kepler loop compiled operation by operation: about 4 s).
    @fast_jit
    def methods(dyn):
        return (dyn.state_components(t0, tau, r0, v0), dyn.target(t0, tau, r0, r1),
                dyn.sample_positions(t0, tau, r0, v0, 9), dyn.acceleration(t0, r0, v0))  # fmt: skip

    (st_ya, tg_ya, smp_ya, acc_ya), (st_cw, tg_cw, smp_cw, acc_cw) = methods(ya), methods(cw)
    for a, b in zip(st_ya, st_cw):
        for x, y in zip(a, b):
            assert np.max(np.abs(np.asarray(x) - np.asarray(y))) < 1e-12 * max(scale_r, float(jnp.max(jnp.abs(y))))
    (vp, vm, s1), (vp2, vm2, s2) = tg_ya, tg_cw
    for x, y in zip(vp + vm, vp2 + vm2):
        assert np.max(np.abs(np.asarray(x) - np.asarray(y))) < 1e-12 * max(scale_v, float(jnp.max(jnp.abs(y))))
    assert np.array_equal(np.asarray(s1), np.asarray(s2))
    for x, y in zip(smp_ya, smp_cw):
        assert np.max(np.abs(np.asarray(x) - np.asarray(y))) < 1e-12 * 1e4
    for x, y in zip(acc_ya, acc_cw):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-18)


# ---- the transition matrix and the Kepler solve --------------------------------------------


@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
def test_backward_inverts_forward_and_determinant_is_one(e):
    a, th0 = (R_EARTH + 500e3) / (1 - e), 0.4
    F = np.asarray(_stm(300.0, 4300.0, e, a, th0))
    B = np.asarray(_stm(4300.0, 300.0, e, a, th0))
    np.testing.assert_allclose(B @ F, np.eye(6), rtol=0, atol=1e-9)
    assert np.linalg.det(F) == pytest.approx(1.0, abs=1e-9)


def test_kepler_round_trip_to_1e12_rad():
    E = np.linspace(-np.pi + 1e-9, np.pi, 20001)
    for e in (0.0, 0.3, 0.7, 0.9):
        M = E - e * np.sin(E)
        assert np.max(np.abs(np.asarray(eccentric_anomaly(M, e)) - E)) < 1e-12, e


@pytest.mark.parametrize("e, th0", [(0.05, 0.0), (0.35, 2.5), (0.7, -1.0)])
def test_ya_dynamics_propagation_and_acceleration(e, th0):
    """YA.state equals the 6x6 matrix's product; YA.acceleration is d/dt of YA.state; the
    targeting hits the end point (against the matrix, independently)."""
    orbit = TargetOrbit(*map(jnp.asarray, (e, (R_EARTH + 400e3) / (1 - e), th0)))
    dyn = YA(orbit)
    x0 = np.array([600.0, 50.0, -150.0, -0.2, 0.02, 0.05])
    t0, tau = 700.0, 1900.0
    r, v = dyn.state(t0, tau, jnp.asarray(x0[:3]), jnp.asarray(x0[3:]))
    P = np.asarray(_stm(t0, t0 + tau, *orbit))
    np.testing.assert_allclose(np.concatenate([r, v]), P @ x0, rtol=1e-11, atol=1e-10)
    h = 0.5
    vp = dyn.state(t0, tau + h, jnp.asarray(x0[:3]), jnp.asarray(x0[3:]))[1]
    vm = dyn.state(t0, tau - h, jnp.asarray(x0[:3]), jnp.asarray(x0[3:]))[1]
    acc = np.asarray(dyn.acceleration(t0 + tau, tuple(r), tuple(v)))
    np.testing.assert_allclose((vp - vm) / (2 * h), acc, rtol=1e-6, atol=1e-12)
    # motion_near (the polish's state and acceleration from one Kepler solve) is state_near
    # and acceleration called apart, bit for bit.
    t0a, taua, zero = jnp.asarray(t0), jnp.asarray(tau), jnp.asarray(0.0)
    comp = tuple(map(jnp.asarray, x0[:3])), tuple(map(jnp.asarray, x0[3:]))
    ref = dyn.phase(t0a, zero, *comp)
    rn, vn, an = dyn.motion_near(t0a, taua, zero, ref, *comp)
    rs, vs = dyn.state_near(t0a, taua, zero, ref, *comp)
    np.testing.assert_array_equal(np.asarray(rn + vn), np.asarray(rs + vs))
    np.testing.assert_array_equal(np.asarray(an), np.asarray(dyn.acceleration(t0a + taua, rs, vs)))
    np.testing.assert_allclose(np.asarray(an), acc, rtol=1e-10, atol=1e-15)
    r1 = (jnp.asarray(100.0), jnp.asarray(-20.0), jnp.asarray(40.0))
    v_plus, v_minus, singular = dyn.target(jnp.asarray(t0), jnp.asarray(tau), tuple(map(jnp.asarray, x0[:3])), r1)
    out = P @ np.concatenate([x0[:3], np.asarray(v_plus)])
    np.testing.assert_allclose(out[:3], np.asarray(r1), atol=1e-9)
    np.testing.assert_allclose(out[3:], np.asarray(v_minus), atol=1e-12)
    assert not bool(singular)


@pytest.mark.parametrize("e, th0", [(0.15, 0.0), (0.35, 2.5), (0.7, 1.0)])
def test_eccentric_nonlinear_truth_against_two_body(e, th0):
    """The Monte Carlo's eccentric truth (RK4 in the rotating frame) against two inertial
    two-body orbits integrated by scipy, from t0 = 0 and from t0 = 1000 s."""
    a = (R_EARTH + 400e3) / (1 - e)
    orbit = TargetOrbit(*map(jnp.asarray, (e, a, th0)))
    x0 = np.array([2000.0, 100.0, -300.0, -1.0, 0.05, 0.3])
    for t0 in (0.0, 1000.0):
        ref = _truth(a, e, float(orbit.anomaly(t0)), x0, 2000.0)
        r, v = propagate_truth(0.0, 2000.0, jnp.asarray(x0[:3]), jnp.asarray(x0[3:]), steps=1024, orbit=orbit, t0=t0)
        # the reference's own error: rtol 1e-12 on inertial positions of 7e6 m
        np.testing.assert_allclose(np.asarray(r), ref[:3], atol=1e-4)
        np.testing.assert_allclose(np.asarray(v), ref[3:], atol=1e-7)


# ---- plans on an eccentric target ----------------------------------------------------------


@pytest.fixture(scope="module")
def misses():
    """Open-loop terminal misses on the nonlinear truth of a YA plan and of the same times
    planned with CW targeting, e = 0.3, for the whole geometry at full and half size."""
    out = {}
    for scale in (1.0, 0.5):
        scn = _ecc(0.3, scale)
        times = gs.equal_times(scn.duration, 6)
        ya_plan = _eval(scn, times)
        cw_plan = _eval(scn._replace(target=None), times)
        for name, p in (("ya", ya_plan), ("cw", cw_plan)):
            run = gs.simulate_open_loop(scn, p, gs.NO_ERRORS)
            out[name, scale] = float(np.linalg.norm(np.asarray(run.pos_error)))
        lin = gs.simulate_open_loop(scn, ya_plan, gs.NO_ERRORS, truth="cw")
        out["linear", scale] = float(np.linalg.norm(np.asarray(lin.pos_error)))
    return out


def test_ya_plan_misses_by_linearisation_error_only(misses):
    ratio = misses["ya", 1.0] / misses["ya", 0.5]
    assert 3.7 < ratio < 4.3, misses
    # on its own (linear) model the plan is exact
    assert misses["linear", 1.0] < 1e-6


def test_cw_plan_misses_by_model_error(misses):
    ratio = misses["cw", 1.0] / misses["cw", 0.5]
    assert 1.8 < ratio < 2.2, misses
    assert misses["cw", 1.0] > 50 * misses["ya", 1.0]


def test_fuel_gradients_in_eccentricity_and_anomaly_vs_finite_differences():
    scn = _ecc(0.3, theta_deg=30.0)
    times = gs.equal_times(scn.duration, 6)
    e0, a0, th0 = scn.target

    def fuel(e, th):
        return gs.evaluate(scn._replace(target=TargetOrbit(e, a0, th)), times).total_dv

    f = fast_jit(fuel)
    g = fast_jit(jax.grad(fuel, argnums=(0, 1)))(e0, th0)
    h = 1e-5
    fd_e = (f(e0 + h, th0) - f(e0 - h, th0)) / (2 * h)
    fd_t = (f(e0, th0 + h) - f(e0, th0 - h)) / (2 * h)
    assert float(g[0]) == pytest.approx(float(fd_e), rel=1e-5)
    assert float(g[1]) == pytest.approx(float(fd_t), rel=1e-5)


def test_eccentricity_changes_the_plan():
    fuel = {e: float(_eval(_ecc(e), gs.equal_times(gs.PAPER_T, 6)).total_dv) for e in (0.0, 0.1, 0.5)}
    circ = float(_eval(gs.paper_approach(), gs.equal_times(gs.PAPER_T, 6)).total_dv)
    # e = 0 given as a target orbit at 400 km is the paper's scenario
    assert fuel[0.0] == pytest.approx(circ, rel=1e-12)
    assert fuel[0.1] != pytest.approx(fuel[0.0], rel=1e-3)
    assert fuel[0.5] != pytest.approx(fuel[0.1], rel=1e-3)


# ---- scenario keys, errors and batches -----------------------------------------------------


def scenario_from_dict(d, validate=True):
    return _parse(d, validate=validate)[0]


def _row(target, **extra):
    return {**APPROACH, "target": target, **extra}


def test_target_keys_build_the_orbit():
    s = scenario_from_dict(_row({"eccentricity": 0.2, "semi_major_axis": 9e6, "true_anomaly_deg": 90}))
    e, a, th = (float(x) for x in s.target)
    assert (e, a, th) == (0.2, 9e6, pytest.approx(math.pi / 2))
    assert float(s.mean_motion) == pytest.approx(math.sqrt(3.986004418e14 / 9e6**3), rel=1e-15)
    p = scenario_from_dict(_row({"eccentricity": 0.2, "perigee_altitude": 500e3}))
    assert float(p.target.semi_major_axis) * 0.8 == pytest.approx(R_EARTH + 500e3, rel=1e-15)
    assert scenario_from_dict(APPROACH).target is None


@pytest.mark.parametrize(
    "target, field",
    [
        ({"eccentricity": -0.1, "perigee_altitude": 4e5}, "target.eccentricity"),
        ({"eccentricity": 1.0, "perigee_altitude": 4e5}, "target.eccentricity"),
        ({"eccentricity": float("nan"), "perigee_altitude": 4e5}, "target.eccentricity"),
        ({"eccentricity": 0.1, "semi_major_axis": 6.0e6}, "target.semi_major_axis"),
        ({"eccentricity": 0.1, "semi_major_axis": 8e6, "perigee_altitude": 4e5}, "target.semi_major_axis"),
        ({"eccentricity": 0.1}, "target.semi_major_axis"),
        ({"eccentricity": 0.1, "perigee_altitude": -1e6}, "target.perigee_altitude"),
        ({"eccentricity": 0.1, "perigee_altitude": 4e5, "true_anomaly_deg": "x"}, "target.true_anomaly_deg"),
        ({"eccentricity": 0.1, "perigee_altitude": 4e5, "mean_anomaly": 1}, "target: unknown key 'mean_anomaly'"),
        ("circular", "target: must be an object"),
        ({"eccentricity": 0.1, "perigee_altitude": 10**400}, "target.perigee_altitude: must be finite"),
    ],
)
def test_bad_target_is_an_input_error_naming_the_field(target, field):
    with pytest.raises(ValueError) as err:
        scenario_from_dict(_row(target))
    assert str(err.value).startswith(field), str(err.value)
    # a batch row: NaN stand-ins, the row's status says invalid_input
    loose = scenario_from_dict(_row(target), validate=False)
    assert bool(gs._scenario.input_flags(loose)[0])


def test_target_with_altitude_is_an_error():
    with pytest.raises(ValueError, match="^target: give"):
        scenario_from_dict(_row({"eccentricity": 0.1, "perigee_altitude": 4e5}, altitude=4e5))


def test_cli_bad_target_exits_2(tmp_path, capsys):
    from glideslope_jax._cli import main

    f = tmp_path / "s.json"
    f.write_text(json.dumps(_row({"eccentricity": 1.5, "perigee_altitude": 4e5})))
    assert main(["plan", str(f)]) == 2
    assert "target.eccentricity" in capsys.readouterr().err


def test_batch_of_mixed_targets_equals_single_evaluations():
    """evaluate_batch over circular and eccentric rows (stacked: the circular rows become
    e = 0 orbits) equals evaluate row by row: the eccentric rows bit for bit, the circular
    ones to 1e-12 of their CW plans; an invalid orbit is a row status."""
    scns = [_ecc(0.3), gs.paper_approach(), _ecc(0.6, theta_deg=120.0)]
    times = np.stack([np.asarray(gs.equal_times(gs.PAPER_T, 6))] * 4)
    bad = _ecc(0.3)._replace(target=TargetOrbit(*map(jnp.asarray, (1.2, 9e6, 0.0))))
    b = gs.evaluate_batch(gs.stack_scenarios(scns + [bad]), times)
    for j, s in enumerate(scns):
        p = _eval(s, jnp.asarray(times[j]))
        tol = 0.0 if s.target is not None else 1e-12
        assert _rel(b.total_dv[j], p.total_dv) <= tol
        assert _rel(b.max_fov_deg[j], p.max_fov_deg) <= tol
    assert gs.RESULTS(int(b.result[3])) is gs.RESULTS.invalid_input


def test_monte_carlo_on_eccentric_target():
    """No errors: the closed loop on the linear (YA) truth lands on rT exactly; on the
    nonlinear truth it re-targets away the linearisation error the open loop keeps."""
    scn = _ecc(0.3)
    plan = _eval(scn, gs.equal_times(scn.duration, 6))
    lin = gs.monte_carlo(scn, plan, gs.NO_ERRORS, runs=2, truth="cw")
    assert float(np.max(np.abs(lin.closed_loop.pos_mean))) < 1e-6
    nl = gs.monte_carlo(scn, plan, gs.NO_ERRORS, runs=2)
    closed = float(np.linalg.norm(nl.closed_loop.pos_mean))
    open_ = float(np.linalg.norm(nl.open_loop.pos_mean))
    assert open_ > 10.0 and closed < 0.05 * open_
    assert nl.summary()["target"]["eccentricity"] == pytest.approx(0.3)


# ---- the planner on YA ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def planned():
    """plan_batch (grid, refinement, Newton) over an eccentric and a circular row, N = 4,
    field of view 60 deg: the one compile of the YA planner in the suite (about a minute).
    In chunks of 8, as trade_study plans, whose test then runs these programs again."""
    kw = dict(fov_deg=60.0, min_gap=100.0, max_dv=15.0)
    rows = [_ecc(0.3, **kw), gs.Scenario.create(**APPROACH, duration=gs.PAPER_T, **kw)]
    return rows, gs.plan_batch(gs.stack_scenarios(rows), 4, chunk=8)


def test_ya_plan_is_exact_and_optimal_against_brute_force(planned):
    """The returned plan is its times' exact evaluation, and no feasible point of a dense
    grid of the two interior firing times has less fuel (an independent search)."""
    rows, b = planned
    assert list(b.status) == [0, 0]
    scn = rows[0]
    best = gs.trim_plan(gs.Plan(*(np.asarray(x)[0] for x in b.best)), 4)
    again = _eval(scn, jnp.asarray(best.times))
    assert float(again.total_dv) == float(best.total_dv)
    T = float(scn.duration)
    g = np.linspace(0.0, T, 121)[1:-1]
    t1, t2 = np.meshgrid(g, g, indexing="ij")
    keep = t2 > t1
    times = np.stack([np.zeros(keep.sum()), t1[keep], t2[keep], np.full(keep.sum(), T)], axis=1)
    # FAST_COMPILE_OPTIONS: this program runs once (LLVM's optimiser costs more than it saves).
    brute = fast_jit(jax.vmap(lambda t: gs.evaluate(scn, t)))(jnp.asarray(times))
    ok = np.asarray(brute.result) == 0
    assert ok.sum() > 100
    grid_best = float(np.min(np.asarray(brute.total_dv)[ok]))
    assert float(best.total_dv) <= grid_best + 1e-9
    assert float(best.total_dv) > 0.98 * grid_best  # the grid is fine enough to come near


def test_mixed_batch_circular_row_reports_its_cw_fuel(planned):
    """The circular row of the mixed batch is planned on YA with e = 0: the fuel it reports
    is its times' fuel on CW to 1e-9 relative (the planner's numbers are CW's)."""
    rows, b = planned
    circ = gs.trim_plan(gs.Plan(*(np.asarray(x)[1] for x in b.best)), 4)
    cw = _eval(rows[1], jnp.asarray(circ.times))
    assert _rel(cw.total_dv, circ.total_dv) < 1e-9


def test_batch_cli_groups_targets_apart_and_reads_csv_target_columns(tmp_path):
    """``glideslope batch``'s row planner keeps circular and eccentric rows in separate
    groups (the circular row keeps its CW numbers), reads the CSV target columns, and
    gives a bad orbit an invalid_input row naming the field."""
    from glideslope_jax._batch_cli import plan_rows, read_rows

    header = "id,r0_x,r0_y,r0_z,v0_x,v0_y,v0_z,rT_x,rT_y,rT_z,vT_x,vT_y,vT_z,target_eccentricity,"
    header += "target_perigee_altitude,firing"
    geo = "10000,0,0,-10,0,0,150,0,0,-0.1,0,0"
    f = tmp_path / "rows.csv"
    f.write_text(f"{header}\ncirc,{geo},,,equal\necc,{geo},0.3,400000,equal\nbad,{geo},1.3,400000,equal\n")
    log = []
    out = plan_rows(read_rows(f), log=log.append)
    assert [r["status"] for r in out] == ["ok", "ok", "invalid_input"]
    assert out[2]["error"].startswith("target.eccentricity")
    c = gs.Scenario.create(**APPROACH)  # no duration: the b = 1 time, as the CSV rows
    e = gs.Scenario.create(**APPROACH, target={"eccentricity": 0.3, "perigee_altitude": 4e5})
    circ, ecc = _eval(c, gs.equal_times(c.duration, 6)), _eval(e, gs.equal_times(e.duration, 6))
    assert _rel(out[0]["total_dv"], circ.total_dv) < 1e-12
    assert _rel(out[1]["total_dv"], ecc.total_dv) < 1e-12
    # the two kinds were planned apart: one group each
    assert any("explicit firing, evaluated; group 1 of 2" in m for m in log), log
    assert any("eccentric target; group 2 of 2" in m for m in log), log


def test_stacked_circular_rows_stay_valid_whatever_their_mean_motion():
    """A circular row stacked with an eccentric one gets an e = 0 orbit; the orbit limits of
    eccentric targets (perigee above the Earth, a <= 1e9 m) do not apply to it."""
    rows = [_ecc(0.3)] + [gs.Scenario.create(**APPROACH, **kw) for kw in
                          ({"mean_motion": 0.05}, {"altitude": 1e9}, {"mean_motion": 1e-7})]  # fmt: skip
    alone = [bool(gs._scenario.input_flags(s)[0]) for s in rows]
    stacked = gs._scenario.input_flags(gs.stack_scenarios(rows))[0]
    assert alone == [False] * 4
    assert np.asarray(stacked).tolist() == [False] * 4


def test_create_with_a_bad_target_orbit_object():
    with pytest.raises(ValueError, match="^target.semi_major_axis: the perigee radius"):
        gs.Scenario.create(**APPROACH, target=TargetOrbit(*map(jnp.asarray, (0.5, 9e6, 0.0))))
    with pytest.raises(ValueError, match="^target: the orbit's numbers must be finite"):
        gs.Scenario.create(**APPROACH, target=TargetOrbit(*map(jnp.asarray, (0.1, np.nan, 0.0))))


def test_cli_plan_on_an_eccentric_target(tmp_path, capsys):
    """``glideslope plan`` says which dynamics it planned on, and its fuel is evaluate's."""
    from glideslope_jax._cli import main

    target = {"eccentricity": 0.3, "perigee_altitude": 4e5, "true_anomaly_deg": 30}
    f = tmp_path / "s.json"
    f.write_text(json.dumps({**_row(target), "duration": gs.PAPER_T, "firing": "equal"}))
    assert main(["plan", str(f)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dynamics"]["model"] == "yamanaka-ankersen"
    assert out["dynamics"]["eccentricity"] == 0.3
    assert out["dynamics"]["true_anomaly_deg"] == pytest.approx(30.0)
    scn = gs.Scenario.create(**APPROACH, duration=gs.PAPER_T, target=target)
    # evaluate itself, not the module's jax.jit(evaluate): the traced path, compiled as one
    # program, may round the fuel an ulp apart from evaluate's two (20.184658187105182 beside
    # 20.184658187105185 with XLA's default options, since the field-of-view finish joined it).
    assert out["total_dv"] == float(gs.evaluate(scn, gs.equal_times(gs.PAPER_T, 6)).total_dv)


def test_trade_study_on_an_eccentric_target(planned):
    """trade_study on YA runs the batch planner's programs (``planned``'s, compiled once):
    its point at the scenario's own duration and N is that row of ``planned`` bit for bit
    (a row does not depend on its neighbours), and plan(method="search") of that scenario
    reaches the batch row's refined stage to 1e-9."""
    rows, b = planned
    scn = rows[0]
    tr = gs.trade_study(scn, 4, n_durations=2, impulses=(4,), progress=False)
    assert int(tr.status_N[0]) == 0
    assert float(tr.fuel_vs_N[0]) == float(b.best.total_dv[0])
    ok = tr.status_T == 0
    assert ok.any() and np.all(np.isfinite(tr.fuel_vs_T[ok]))
    one = gs.plan(scn, 4, method="search", throw=False)
    assert int(one.result) == 0
    assert _rel(one.refined.plan.total_dv, b.stage_dv[0, gs.STAGES.index("refined")]) < 1e-9
