"""The evaluation kernel against independent references.

* Fuel: the profile table (RK4 once per scenario, Hermite reads) against a test-only
  reference built from scipy alone: beta by adaptive quadrature and brentq
  (benchmarks/numpy_model.py), sigma(t) by DOP853 at rtol 1e-12, impulses from the matrix
  exponential of the CW system matrix.
* Field of view: the refined maximum of each arc against dense sampling (1e5 points an arc).
* Gradients through the table against central finite differences.
"""

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import RD0, RDT, RHO_T, cw_matrix, fast_jit
from scipy import integrate
from scipy.linalg import expm

import glideslope_jax as g
from glideslope_jax._batch_cli import sample_scenarios
from glideslope_jax._fov_reported import arc_fov_verdicts
from glideslope_jax._io import scenario_from_dict
from glideslope_jax._plan import _Arcs

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import numpy_model as nm  # noqa: E402

FUEL_RTOL = 1e-10
T_LIN = float(g.linear_transfer_time(RD0, RDT, RHO_T))


def reference_fuel(scn, times):
    """Total dv [m/s] of firing times on a scenario, from scipy alone (see module doc)."""
    r0, v0, rT, vT = (np.asarray(x, float) for x in (scn.r0, scn.v0, scn.rT, scn.vT))
    n = float(scn.mean_motion)
    times = np.asarray(times, float)
    d = rT - r0
    rho_T = float(np.linalg.norm(d))
    u = d / rho_T
    rd0, rdT = float(v0 @ u), float(vT @ u)
    beta = nm.solve_beta(float(times[-1]), rd0, rdT, rho_T)

    def f(_, y):
        s = y[0]
        return [(rd0 + (rdT - rd0) * s * math.exp(beta * (s - 1.0))) / rho_T]

    sol = integrate.solve_ivp(f, (0.0, times[-1]), [0.0], method="DOP853", t_eval=times, rtol=1e-12, atol=1e-15)
    sig = sol.y[0]
    sig[0], sig[-1] = 0.0, 1.0  # the plan's ends are r0 and rT by definition
    pos = r0 + sig[:, None] * rho_T * u
    A = cw_matrix(n)
    v_minus, v_plus = [v0], []
    for m in range(len(times) - 1):
        phi = expm(A * (times[m + 1] - times[m]))
        vp = np.linalg.solve(phi[:3, 3:], pos[m + 1] - phi[:3, :3] @ pos[m])
        v_plus.append(vp)
        v_minus.append(phi[3:, :3] @ pos[m] + phi[3:, 3:] @ vp)
    v_plus.append(vT)
    return float(np.sum(np.linalg.norm(np.array(v_plus) - np.array(v_minus), axis=1)))


def _approach(T):
    return g.Scenario.create([10000, 0, 0], [-RD0, 0, 0], [150, 0, 0], [-RDT, 0, 0], T)


def _departure(T):
    return g.Scenario.create([150, 0, 0], [RDT, 0, 0], [10000, 0, 0], [RD0, 0, 0], T)


def _named_cases():
    """(name, scenario, times): the paper's cases, departures to T = 50000 s, and approaches
    from just above the shortest reachable T to 20x the linear profile's time."""
    app = g.paper_approach()
    cases = [("table1_" + c, app, np.asarray(g.TABLE1[c]["times"])) for c in ("logmap", "optimized")]
    cases.append(("table1_equal", app, np.asarray(g.equal_times(app.duration, 6))))
    for T in (g.PAPER_T, 3000.0, 6000.0):  # cases 4-6: a = 2, n = 1
        s = _approach(T)
        cases.append((f"case_T{T:.0f}", s, np.asarray(g.logmap_times(s.duration, 6, 2.0, 1.0))))
    dep = g.paper_departure()
    cases.append(("departure_paper", dep, np.asarray(g.logmap_times(dep.duration, 6, 4.0, 2.4))))
    for T in (3000.0, 6000.0, 50000.0):
        s = _departure(T)
        cases.append((f"departure_T{T:.0f}", s, np.asarray(g.equal_times(T, 6))))
        cases.append((f"departure_T{T:.0f}_logmap", s, np.asarray(g.logmap_times(T, 8, 3.0, 2.0))))
    for k in (1.05, 1.2, 2.0):
        T = k * RHO_T / RD0
        cases.append((f"approach_{k}x_min", _approach(T), np.asarray(g.equal_times(T, 6))))
    for k in (1.0, 2.0, 5.0, 20.0):
        T = k * T_LIN
        cases.append((f"approach_{k}x_linear", _approach(T), np.asarray(g.equal_times(T, 6))))
        cases.append((f"approach_{k}x_linear_logmap", _approach(T), np.asarray(g.logmap_times(T, 10, 8.0, 1.2))))
    return cases


NAMED = _named_cases()


@pytest.mark.parametrize(("name", "scn", "times"), NAMED, ids=[c[0] for c in NAMED])
def test_fuel_matches_adaptive_reference(name, scn, times):
    p = g.evaluate(scn, times)
    ref = reference_fuel(scn, times)
    assert float(p.total_dv) == pytest.approx(ref, rel=FUEL_RTOL), name


def _random_plans(count, seed):
    """Sampled scenarios (every direction, out-of-plane offsets, N 4-10) with random firing
    times: a log-mapping with random (a, n), or random gaps."""
    rng = np.random.default_rng(seed)
    out = []
    for row in sample_scenarios(count, seed=seed):
        scn = scenario_from_dict(row)[0]
        N, T = row["impulses"], float(scn.duration)
        if rng.random() < 0.5:
            times = np.asarray(g.logmap_times(T, N, rng.uniform(1.5, 10.0), rng.uniform(0.3, 2.5)))
        else:
            w = rng.dirichlet(np.full(N - 1, 2.0))
            times = np.concatenate([[0.0], np.cumsum(w)[:-1] * T, [T]])
        out.append((scn, times))
    return out


def test_fuel_matches_adaptive_reference_on_random_scenarios():
    plans = _random_plans(200, seed=11)
    worst, checked = 0.0, 0
    for scn, times in plans:
        p = g.evaluate(scn, times, throw=False)
        if int(p.result) not in (g.RESULTS.ok, g.RESULTS.infeasible_constraints):
            continue  # a singular arc from the random gaps: no fuel to compare
        ref = reference_fuel(scn, times)
        worst = max(worst, abs(float(p.total_dv) - ref) / ref)
        checked += 1
    assert checked >= 190
    assert worst <= FUEL_RTOL, worst


@pytest.fixture(scope="module")
def sampled_batch():
    rows = [r for r in sample_scenarios(40, seed=4) if r["impulses"] == 6][:8]
    return [scenario_from_dict(r)[0] for r in rows]


def test_every_solver_configuration_reports_exact_fuel(sampled_batch):
    """Whatever a configuration searches with (here the field of view sampled at 16 points an
    arc, and a coarse grid), the plan it returns carries the exact fuel and field of view of
    its own times. (The default configuration is checked against Table 1 and SLSQP in
    test_solver.py and test_optimality.py.)"""
    d = g.SolverConfig()
    cfg = d._replace(a_values=d.a_values[::3], n_values=d.n_values[::3], fov_samples=16)
    b = g.plan_batch(g.stack_scenarios(sampled_batch), 6, config=cfg, chunk=8, progress=False)
    for i, scn in enumerate(sampled_batch):
        if b.status[i] != g.RESULTS.ok:
            continue
        times = b.best.times[i]
        assert float(b.best.total_dv[i]) == pytest.approx(reference_fuel(scn, times), rel=FUEL_RTOL)
        exact = g.evaluate(scn, times)
        assert float(b.best.max_fov_deg[i]) == pytest.approx(float(exact.max_fov_deg), abs=1e-9)
    assert np.sum(b.status == g.RESULTS.ok) >= 4


# --------------------------------------------------------------------------------------------
# The field-of-view maximum
# --------------------------------------------------------------------------------------------


def _cw_angles_deg(n, t, r0, v0, axis):
    """Angles [deg] to ``axis`` at times t of the CW arc from (r0, v0), NumPy closed form."""
    x = n * t
    s, c = np.sin(x), np.cos(x)
    (x0, y0, z0), (u0, w0, q0) = r0, v0 / n
    px = x0 + 6 * (x - s) * z0 + (4 * s - 3 * x) * u0 + 2 * (1 - c) * q0
    py = c * y0 + s * w0
    pz = (4 - 3 * c) * z0 - 2 * (1 - c) * u0 + s * q0
    # r x axis and r . axis by components: 2.5x faster than np.cross and np.linalg.norm on
    # (points, 3) arrays, for the same angles to 1e-14 deg (1e5 points for each of 1,000 arcs).
    ax, ay, az = axis
    cx, cy, cz = py * az - pz * ay, pz * ax - px * az, px * ay - py * ax
    return np.degrees(np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), px * ax + py * ay + pz * az))


def _dense_max_deg(n, dt, r0, v0, axis, points=100_000):
    """Largest angle [deg] over ``points`` equally spaced times, NumPy closed form."""
    ang = _cw_angles_deg(n, np.linspace(0.0, dt, points), r0, v0, axis)
    inner = ang[1:-1]
    humps = int(np.sum((inner > ang[:-2]) & (inner >= ang[2:])))
    return ang.max(), humps, int(np.argmax(ang)) in (0, points - 1)


def _dense_max_refined_deg(n, dt, r0, v0, axis, points=100_000, local=4001):
    """:func:`_dense_max_deg`'s maximum, each sampled local maximum within 1e-4 deg of it
    sampled again at ``local`` points between its neighbours (a sharp hump's maximum can sit
    1e-5 deg above its nearest of 1e5 samples)."""
    t = np.linspace(0.0, dt, points)
    ang = _cw_angles_deg(n, t, r0, v0, axis)
    pad = np.concatenate([[-np.inf], ang, [-np.inf]])
    peaks = np.flatnonzero((pad[1:-1] >= pad[:-2]) & (pad[1:-1] >= pad[2:]) & (ang >= ang.max() - 1e-4))
    best = ang.max()
    for k in peaks:
        fine = np.linspace(t[max(k - 1, 0)], t[min(k + 1, points - 1)], local)
        best = max(best, _cw_angles_deg(n, fine, r0, v0, axis).max())
    return best


@pytest.fixture(scope="module")
def random_arcs():
    """1,000 coasting arcs of evaluated plans of sampled scenarios (random firing times), with
    their dense-sampling maxima. Arcs whose largest angle exceeds 90 deg (the chaser swinging
    behind the target, no sensor cone is that wide) are left out."""
    arcs = []
    for scn, times in _random_plans(400, seed=3):
        p = g.evaluate(scn, times, throw=False)
        if int(p.result) not in (g.RESULTS.ok, g.RESULTS.infeasible_constraints):
            continue
        for m in range(len(times) - 1):
            arcs.append((float(scn.mean_motion), times[m + 1] - times[m], np.asarray(p.positions[m]),
                         np.asarray(p.v_plus[m]), np.asarray(p.positions[m + 1]), np.asarray(scn.axis)))  # fmt: skip
    out = []
    for arc in arcs:
        ref, humps, at_end = _dense_max_deg(arc[0], arc[1], arc[2], arc[3], arc[5])
        if ref < 90.0:
            out.append((arc, ref, humps, at_end))
        if len(out) == 1000:
            break
    return out


def test_fov_max_matches_dense_sampling(random_arcs):
    assert len(random_arcs) == 1000
    n = jnp.asarray(random_arcs[0][0][0])
    cols = list(zip(*[a[0] for a in random_arcs]))
    dts, r0, v0, r1, axes = (jnp.asarray(np.array(c)) for c in cols[1:])

    @fast_jit
    @jax.vmap
    def fov(dt, a, b, c, e):
        comp = lambda v: tuple(v[i][None] for i in range(3))  # noqa: E731
        return g.arc_fov_max(g.CW(n), jnp.zeros(1), dt[None], comp(a), comp(b), comp(c), e, g.FOV_SAMPLES)[0][0]

    got = np.degrees(np.asarray(fov(dts, r0, v0, r1, axes)))
    ref = np.array([a[1] for a in random_arcs])
    two_humps = sum(a[2] >= 2 for a in random_arcs)
    at_end = sum(a[3] for a in random_arcs)
    assert two_humps >= 20 and at_end >= 50, (two_humps, at_end)
    err = got - ref
    # Dense sampling is itself a lower bound (1e5 points an arc): the refined maximum may sit
    # above it by the sampling error only.
    assert np.all(err >= -1e-6), (err.min(), int(np.argmin(err)))
    assert np.all(err <= 1e-6), (err.max(), int(np.argmax(err)))


def test_fov_max_matches_dense_sampling_on_grid_arcs():
    """The paper grid's log-map candidates have arcs that random plans rarely give: up to an
    orbit long, diving to the target at their end or swinging behind it, with sharp humps
    where three fixed Newton steps leave the maximum short (benchmarks/fov_polish_accuracy.py:
    up to 10.6 deg low below 90 deg on row 0, 24.6 deg behind the target on row 17, before
    the humps were finished). Every arc of both rows' 2,700 candidates is searched; the arcs
    where finishing gained most, the largest maxima below 90 deg and random ones are checked
    against dense sampling (NumPy closed form; 1e5 points, then 4,001 about each sampled
    maximum: these humps are sharp enough that 1e5 points alone are 1e-5 deg low) at any
    angle."""
    rows = sample_scenarios(40, seed=1)
    aa, nn = np.meshgrid(g.PAPER_A, g.PAPER_N, indexing="ij")

    @fast_jit
    def maxima(scn, times):
        table = g.plan_table(scn, g.scenario_beta(scn), scn.duration)
        plans = g.evaluate_candidates(scn, times, table, g.FOV_SAMPLES, compact=True)[0]
        comp = lambda a: tuple(a[:, :, i].reshape(-1) for i in range(3))  # noqa: E731
        t0, dts = plans.times[:, :-1].reshape(-1), jnp.diff(plans.times, axis=1).reshape(-1)
        r0, v0, r1 = comp(plans.positions[:, :-1]), comp(plans.v_plus[:, :-1]), comp(plans.positions[:, 1:])
        f = lambda fin: g.arc_fov_max(g.CW(scn.mean_motion), t0, dts, r0, v0, r1, scn.axis, g.FOV_SAMPLES,  # noqa: E731
                                      compact=True, finish=fin)[0]  # fmt: skip
        return jnp.degrees(f(True)), jnp.degrees(f(False)), plans.positions[:, :-1], plans.v_plus[:, :-1], dts

    hard = hard_below_90 = 0
    rng = np.random.default_rng(0)
    for i in (0, 17):
        scn = scenario_from_dict(rows[i])[0]
        N = rows[i]["impulses"]
        times = jax.vmap(lambda a, n, T=scn.duration, N=N: g.logmap_times(T, N, a, n))(aa.ravel(), nn.ravel())
        fin, raw, r0, v0, dts = (np.asarray(x) for x in maxima(scn, times))
        r0, v0 = r0.reshape(-1, 3), v0.reshape(-1, 3)
        below = np.flatnonzero(fin < 90.0)
        pick = np.unique(np.concatenate([
            np.argsort(raw - fin)[:30], below[np.argsort(fin[below])[-30:]], rng.choice(fin.size, 30, replace=False),
        ]))  # fmt: skip
        n, axis = float(scn.mean_motion), np.asarray(scn.axis)
        ref = np.array([_dense_max_refined_deg(n, dts[k], r0[k], v0[k], axis) for k in pick])
        err = fin[pick] - ref
        assert np.all(np.abs(err) <= 1e-6), (i, float(np.abs(err).max()), int(pick[np.argmax(np.abs(err))]))
        # The material holds the hard arcs: unfinished, their maxima are far too low.
        short = ref - raw[pick] > 1e-3
        hard += int(np.sum(short))
        hard_below_90 += int(np.sum(short & (ref < 90.0)))
    assert hard >= 20 and hard_below_90 >= 5, (hard, hard_below_90)


@pytest.mark.parametrize("batch", [4, 64])
def test_fov_verdicts_equal_the_refined_maxima(random_arcs, batch):
    """arc_fov_verdicts (a grid's verdicts, refined only near the limit) against the refined
    maximum of every arc, for limits at quantiles of the arcs' own maxima (many arcs near
    the edge, so several rounds of refinement) and at arcs' exact maxima (ties)."""
    n = jnp.asarray(random_arcs[0][0][0])
    cols = list(zip(*[a[0] for a in random_arcs]))
    dts, r0, v0, r1, axes = (jnp.asarray(np.array(c)) for c in cols[1:])
    comp = lambda v: tuple(v[:, i] for i in range(3))  # noqa: E731
    arcs = _Arcs(t_start=jnp.zeros_like(dts), dts=dts, start=comp(r0), v_plus=comp(v0), end=comp(r1))
    # One axis for all (the sampled scenarios' axes differ): the first arc's.
    axis = axes[0]
    exact = jax.jit(lambda a: g.arc_fov_max(g.CW(n), a.t_start, a.dts, a.start, a.v_plus, a.end, axis, g.FOV_SAMPLES,
                                            compact=True)[0])(arcs)  # fmt: skip
    exact = np.asarray(exact)

    @jax.jit
    def verdicts(a, limit):
        return arc_fov_verdicts(g.CW(n), a, axis, limit=limit, samples=g.FOV_SAMPLES, batch=batch)

    sampled = jax.jit(lambda a: g.arc_fov_max(g.CW(n), a.t_start, a.dts, a.start, a.v_plus, a.end, axis,
                                              g.FOV_SAMPLES, newton_steps=0)[0])(arcs)  # fmt: skip
    fin = exact[np.isfinite(exact)]
    # Limits between an arc's sampled and its refined maximum: its samples alone would pass it.
    gain = np.flatnonzero(exact - np.asarray(sampled) > 1e-6)
    assert gain.size >= 5
    between = [0.5 * (exact[i] + float(sampled[i])) for i in gain[:5]]
    limits = list(np.quantile(fin, [0.1, 0.5, 0.9])) + [float(fin[7]), float(fin[400]), np.inf] + between
    for lim in limits:
        got = np.asarray(verdicts(arcs, lim))
        want = (exact <= lim) | (lim == np.inf)
        assert np.array_equal(got, want), (lim, np.flatnonzero(got != want)[:5])


def test_grid_in_chunks_equals_one_chunk():
    """A grid larger than its chunk is evaluated chunk by chunk (lax.map, the last chunk
    padded), and the verdicts its samples leave open are settled after all chunks: the
    same fuel, verdicts and best Plan bit for bit as in one chunk, on a sampled scenario
    whose cone cuts through its grid."""
    scn = scenario_from_dict(sample_scenarios(12, seed=5)[0])[0]
    a, n = jnp.asarray(np.linspace(1.1, 10, 30)), jnp.asarray(np.linspace(0.1, 3.0, 12))
    one = g.grid_search(scn, 6, a, n, enforce_bounds=False, throw=False)
    split = g.grid_search(scn, 6, a, n, enforce_bounds=False, chunk=128, throw=False)
    assert 0 < int(np.sum(np.asarray(one.feasible))) < one.feasible.size
    for f in ("fuel", "feasible", "best_fuel", "best_a", "best_n"):
        np.testing.assert_array_equal(np.asarray(getattr(split, f)), np.asarray(getattr(one, f)), err_msg=f)
    for f in ("times", "dv_norm", "total_dv", "fov_arc_deg", "result"):
        np.testing.assert_array_equal(np.asarray(getattr(split.plan, f)), np.asarray(getattr(one.plan, f)), err_msg=f)


def test_grid_verdicts_equal_exact_evaluation():
    """grid_search's feasibility mask, fuel and best plan against evaluate_candidates (every
    arc refined) on the paper case and sampled scenarios, whose cones cut through their grids."""
    checked_band = 0
    # Jitted once for every scenario (the same shapes): eagerly, each call ran the search's
    # loops op by op.
    candidates = jax.jit(lambda s, t, tab: g.evaluate_candidates(s, t, tab, g.FOV_SAMPLES)[0])
    scenarios = [g.paper_approach()] + [scenario_from_dict(r)[0] for r in sample_scenarios(12, seed=5)]
    a, n = jnp.asarray(np.linspace(1.1, 10, 30)), jnp.asarray(np.linspace(0.1, 3.0, 12))
    for scn in scenarios:
        res = g.grid_search(scn, 6, a, n, enforce_bounds=False, throw=False)
        beta = g.scenario_beta(scn)
        if not np.isfinite(float(beta)):
            continue
        table = g.plan_table(scn, beta, scn.duration)
        aa, nn = np.meshgrid(np.asarray(a), np.asarray(n), indexing="ij")
        T = scn.duration
        times = jax.vmap(lambda x, y, T=T: g.logmap_times(T, 6, x, y))(aa.ravel(), nn.ravel())
        plans = candidates(scn, times, table)
        feas = np.asarray(plans.feasible).reshape(aa.shape)
        assert np.array_equal(np.asarray(res.feasible), feas)
        fuel = np.asarray(plans.total_dv).reshape(aa.shape)
        ok = np.isfinite(np.asarray(res.fuel))
        # The same functions in another program: equal to rounding.
        np.testing.assert_allclose(np.asarray(res.fuel)[ok], fuel[ok], rtol=1e-14)
        fov = np.asarray(plans.max_fov_deg)
        checked_band += int(np.sum(np.abs(fov - np.degrees(0.5 * float(scn.fov))) < 0.5))
        if bool(res.found):
            k = int(np.argmin(np.where(feas.ravel(), fuel.ravel(), np.inf)))
            assert float(res.plan.total_dv) == pytest.approx(float(fuel.ravel()[k]), rel=1e-14)
            assert float(res.plan.max_fov_deg) == pytest.approx(float(fov[k]), abs=1e-9)
            assert bool(res.plan.feasible)
    assert checked_band >= 10  # candidates within 0.5 deg of their cone: the refined band
    # Without a feasible candidate the grid returns its first one's Plan, exact too.
    tight = g.paper_approach()._replace(fov=jnp.radians(2.0))
    res = g.grid_search(tight, 6, throw=False)
    assert not bool(res.found)
    first = g.evaluate(tight, g.logmap_times(tight.duration, 6, float(res.a[0]), float(res.n[0])), throw=False)
    assert float(res.plan.max_fov_deg) == pytest.approx(float(first.max_fov_deg), abs=1e-9)


def test_sincos_is_exact_to_an_ulp():
    x = np.concatenate([np.linspace(-60.0, 60.0, 200_001), [0.0, np.pi / 4, np.pi / 2, 1e-9]])
    s, c = g.sincos(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(s), np.sin(x), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(np.asarray(c), np.cos(x), rtol=0, atol=2.3e-16)


# --------------------------------------------------------------------------------------------
# The table's derivatives
# --------------------------------------------------------------------------------------------


def test_node_search_equals_searchsorted_and_both_reads_agree_bit_for_bit():
    """The grid's unrolled node search finds the interval jnp.searchsorted finds (random
    node sets of several sizes, queries inside, on the nodes, at and past both ends), and
    the grid's read (packed rows) and the planner's (a loop, six gathers) give the same
    sigma bit for bit on a real table."""
    from glideslope_jax._profile_table import _interval

    rng = np.random.default_rng(3)
    for K in (1, 2, 7, 1000, 2048):
        t = jnp.asarray(np.sort(rng.uniform(0.0, 10.0, K + 1)))
        q = jnp.asarray(np.concatenate([rng.uniform(-1.0, 11.0, 3000), np.asarray(t), [np.inf, -np.inf]]))
        want = np.clip(np.searchsorted(np.asarray(t), np.asarray(q), side="right") - 1, 0, K - 1)
        np.testing.assert_array_equal(np.asarray(_interval(t, q)), want)
    T = 6000.0
    tab = g.profile_table(g.solve_beta(T, RD0, RDT, RHO_T), RD0, RDT, RHO_T, T)
    q = jnp.asarray(np.concatenate([rng.uniform(0.0, T, 2000), np.asarray(tab.t)[::97], [0.0, T, T + 1.0]]))
    a, b = g.sigma_at(tab, q, compact=False), g.sigma_at(tab, q, compact=True)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.all(np.isfinite(np.asarray(a)))


def test_sigma_time_derivative_is_the_ode():
    T = 6000.0
    beta = g.solve_beta(T, RD0, RDT, RHO_T)
    tab = g.profile_table(beta, RD0, RDT, RHO_T, T)
    t = jnp.linspace(10.0, T - 10.0, 7)
    d = jax.vmap(jax.grad(lambda q: g.sigma_at(tab, q)))(t)
    sig = g.sigma_at(tab, t)
    np.testing.assert_allclose(np.asarray(d), np.asarray(g.rhodot(sig, beta, RD0, RDT)) / RHO_T, rtol=1e-14)


@pytest.mark.parametrize("wrt", ["beta", "T", "rhodot_0", "rhodot_T", "rho_T"])
def test_sigma_derivatives_through_the_table_vs_finite_differences(wrt):
    base = {"beta": -0.4, "T": 6000.0, "rhodot_0": RD0, "rhodot_T": RDT, "rho_T": RHO_T}
    q = jnp.asarray([700.0, 2500.0, 5100.0])

    def sig(v):
        p = dict(base, **{wrt: v})
        return g.sigma_at(g.profile_table(p["beta"], p["rhodot_0"], p["rhodot_T"], p["rho_T"], p["T"]), q)

    x0 = base[wrt]
    # Compiled, as the library's programs run the table (eagerly its scans compiled
    # operation by operation: about 7 s).
    jac = np.asarray(fast_jit(jax.jacfwd(sig))(jnp.asarray(x0)))
    h = 1e-5 * max(abs(x0), 1.0)
    sig = fast_jit(sig)
    fd = (np.asarray(sig(jnp.asarray(x0 + h))) - np.asarray(sig(jnp.asarray(x0 - h)))) / (2 * h)
    if wrt == "T":
        # sigma(t) does not depend on T at fixed beta: only the grid moves. Both are ~0.
        assert np.abs(jac).max() < 1e-9 and np.abs(fd).max() < 1e-9
        return
    np.testing.assert_allclose(jac, fd, rtol=1e-6)
    # And against the reference ODE's own sensitivity (finite differences of DOP853 solves).
    if wrt == "beta":

        def ref(b):
            f = lambda _, y: [(RD0 + (RDT - RD0) * y[0] * math.exp(b * (y[0] - 1.0))) / RHO_T]  # noqa: E731
            return integrate.solve_ivp(f, (0, 6000.0), [0.0], method="DOP853", t_eval=np.asarray(q), rtol=1e-13,
                                       atol=1e-16).y[0]  # fmt: skip

        fd_ref = (ref(x0 + 1e-4) - ref(x0 - 1e-4)) / 2e-4
        np.testing.assert_allclose(jac, fd_ref, rtol=1e-6)


def test_fuel_gradient_in_duration_vs_finite_differences():
    """d fuel / d T when the times scale with T and beta is solved for T (the free-duration
    path): through the root's implicit derivative and a table rebuilt for each T."""
    scn = g.paper_approach()
    frac = np.asarray(g.logmap_times(1.0, 6, 8.6, 1.3))

    def fuel(T):
        s = scn._replace(duration=T)
        return g.evaluate(s, frac * T, throw=False).total_dv

    T0 = float(scn.duration)
    d = float(fast_jit(jax.grad(fuel))(jnp.asarray(T0)))
    h = 0.05
    fd = (float(fuel(jnp.asarray(T0 + h))) - float(fuel(jnp.asarray(T0 - h)))) / (2 * h)
    assert abs(fd) > 1e-5
    assert d == pytest.approx(fd, rel=1e-6)
