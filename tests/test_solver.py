"""The solver: the (a, n) grid (Table 1 case 2), the optax time optimisation (case 3) against an
the Newton stage's convergence on departure and other cases, refinement guarantees,
reproducibility and a free transfer time. (Optimality against a 50-start SLSQP on the exact
model is tests/test_optimality.py, against cached references.)

Every plan is computed once per module (the pipeline compiles once per (N, config), and the
scenario is a traced argument, so every N = 6 case shares one compilation).
"""

import functools

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import compile_events  # noqa: E402

import glideslope_jax as g  # noqa: E402
from glideslope_jax._optimize import optimize_times  # noqa: E402
from glideslope_jax._pipeline import STAGES, plan  # noqa: E402
from glideslope_jax._results import RESULTS, GlideslopeError  # noqa: E402
from glideslope_jax._search import PAPER_A, PAPER_N, grid_search  # noqa: E402

T_PAPER = 4581.91
FOV_DENSE_SAMPLES = 20000
# Scenarios planned once each: (builder, N).
CASES = {
    "case3": (lambda: g.paper_approach(), 6),
    "approach_T6000": (lambda: g.paper_approach(6000.0), 6),
    "departure_T6000": (lambda: g.paper_departure(6000.0), 6),
    "approach_N8": (lambda: g.paper_approach(), 8),
}


# --------------------------------------------------------------------------------------------
# Module-level solves (each once)
# --------------------------------------------------------------------------------------------


@functools.cache
def solved(case):
    """(scenario, N, PlanResult) of plan(scn, N) with the default configuration and seed 0."""
    build, N = CASES[case]
    scn = build()
    return scn, N, plan(scn, N)


@pytest.fixture(scope="module")
def scn():
    return g.paper_approach()


@pytest.fixture(scope="module")
def grid(scn):
    return grid_search(scn, 6)


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def dense_fov_deg(scn, p, samples=FOV_DENSE_SAMPLES):
    """Largest line-of-sight angle to the axis on each arc, by dense sampling [deg].

    Propagates each arc from the plan's impulse point and post-impulse velocity with the
    closed-form CW position, and computes the angle here with numpy.
    """
    n = scn.mean_motion
    times = np.asarray(p.times)
    e = np.asarray(scn.axis)
    out = []
    for m in range(times.size - 1):
        tau = np.linspace(0.0, times[m + 1] - times[m], samples)
        r = np.asarray(g.cw_position(n, jnp.asarray(tau), p.positions[m], p.v_plus[m]))
        # The arc must land on the next impulse point.
        np.testing.assert_allclose(r[-1], np.asarray(p.positions[m + 1]), rtol=0, atol=1e-6)
        ang = np.arctan2(np.linalg.norm(np.cross(r, e), axis=-1), r @ e)
        out.append(np.degrees(ang.max()))
    return np.asarray(out)


def assert_constraints_exact(scn, p):
    lim = float(np.degrees(0.5 * float(scn.fov)))
    times = np.asarray(p.times)
    assert int(p.result) == RESULTS.ok
    assert bool(p.feasible) and bool(p.fov_ok) and bool(p.gap_ok) and bool(p.dv_ok)
    assert float(p.max_fov_deg) <= lim
    assert np.all(np.asarray(p.fov_arc_deg) <= lim)
    assert times[0] == 0.0 and times[-1] == float(scn.duration)
    assert np.all(np.diff(times) >= float(scn.min_gap))
    assert np.all(np.asarray(p.dv_norm) <= float(scn.max_dv))
    assert float(p.total_dv) == pytest.approx(float(np.sum(np.asarray(p.dv_norm))), rel=1e-13)
    dense = dense_fov_deg(scn, p)
    assert np.all(dense <= lim), dense
    # The library's continuous maximum is never below the dense samples.
    assert np.all(dense <= np.asarray(p.fov_arc_deg) + 1e-9), (dense, np.asarray(p.fov_arc_deg))


# --------------------------------------------------------------------------------------------
# 1. The paper's (a, n) grid: Table 1 case 2
# --------------------------------------------------------------------------------------------


def test_grid_paper_case2(grid):
    assert float(grid.best_a) == pytest.approx(8.6, abs=1e-12)
    assert float(grid.best_n) == pytest.approx(1.3, abs=1e-12)
    assert abs(float(grid.best_fuel) - 18.4020) <= 1e-4
    assert float(grid.best_fuel) == pytest.approx(18.40206, abs=1e-5)
    assert bool(grid.found)
    assert grid.fuel.shape == (PAPER_A.size, PAPER_N.size) == (90, 30)
    np.testing.assert_allclose(np.asarray(grid.a), np.arange(11, 101) / 10.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(grid.n), np.arange(1, 31) / 10.0, rtol=0, atol=1e-12)
    # The returned plan is the best candidate's, evaluated exactly.
    assert float(grid.plan.total_dv) == pytest.approx(float(grid.best_fuel), rel=1e-12)
    assert_constraints_exact(g.paper_approach(), grid.plan)


@pytest.mark.parametrize(("a", "n"), [(8.6, 1.3), (1.1, 0.1), (10.0, 3.0), (4.0, 2.4), (2.0, 1.0), (5.5, 0.7)])
def test_grid_fuel_matches_direct_evaluation(scn, grid, a, n):
    i = int(np.argmin(np.abs(np.asarray(grid.a) - a)))
    j = int(np.argmin(np.abs(np.asarray(grid.n) - n)))
    assert float(grid.a[i]) == pytest.approx(a) and float(grid.n[j]) == pytest.approx(n)
    beta = g.scenario_beta(scn)
    times = g.logmap_times(scn.duration, 6, grid.a[i], grid.n[j])
    p = g.evaluate(scn, times, beta, throw=False)
    if int(p.result) in (RESULTS.ok, RESULTS.infeasible_constraints):
        assert float(grid.fuel[i, j]) == pytest.approx(float(p.total_dv), rel=1e-10)
    else:
        assert float(grid.fuel[i, j]) == np.inf
    bound = bool(g.logmap_valid(grid.a[i], grid.n[j], 6, True))
    assert bool(grid.within_bound[i, j]) == bound
    assert bool(grid.feasible[i, j]) == (bool(p.feasible) and int(p.result) == RESULTS.ok and bound)


def test_grid_never_selects_infeasible(grid):
    fuel, feas = np.asarray(grid.fuel), np.asarray(grid.feasible)
    assert feas.any() and not feas.all()
    assert float(grid.best_fuel) == np.min(fuel[feas])
    i, j = np.unravel_index(np.argmin(np.where(feas, fuel, np.inf)), fuel.shape)
    assert feas[i, j]
    assert float(grid.best_a) == float(grid.a[i]) and float(grid.best_n) == float(grid.n[j])
    # The check is not vacuous: infeasible candidates with less fuel exist and were passed over.
    assert np.any(fuel[~feas] < float(grid.best_fuel))


# --------------------------------------------------------------------------------------------
# 2. Case 3: direct optimisation of the firing times
# --------------------------------------------------------------------------------------------


def test_case3_fuel_and_exact_constraints():
    scn, N, r = solved("case3")
    best = r.best
    assert STAGES[int(r.stage)] == "optimized"
    assert int(r.result) == RESULTS.ok
    # The target; SLSQP's best over 50 starts is 17.61601 (tests/reference).
    assert float(best.total_dv) <= 17.6165, float(best.total_dv)
    assert float(best.total_dv) < g.TABLE1["optimized"]["total"]  # better than the paper's GA
    assert_constraints_exact(scn, best)
    assert float(best.max_fov_deg) <= 20.0
    assert np.all(np.diff(np.asarray(best.times)) >= 100.0)
    assert np.all(np.asarray(best.dv_norm) <= 15.0)
    # The plan re-evaluates to itself through the public entry point (beta solved afresh).
    again = g.evaluate(scn, best.times)
    assert float(again.total_dv) == pytest.approx(float(best.total_dv), rel=1e-10)
    assert bool(again.feasible)


# --------------------------------------------------------------------------------------------
# 3. Never worse than the grid
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", list(CASES))
def test_optimized_never_worse_than_grid(case):
    scn, N, r = solved(case)
    assert int(r.result) == RESULTS.ok
    assert bool(r.grid.found)
    grid_fuel = float(r.grid.best_fuel)
    assert float(r.optimized.plan.total_dv) <= grid_fuel
    assert float(r.best.total_dv) <= grid_fuel
    fuels = [float(r.equal.total_dv) if bool(r.equal.feasible) else np.inf, grid_fuel]
    fuels += [float(r.refined.plan.total_dv), float(r.optimized.plan.total_dv)]
    assert float(r.best.total_dv) == min(fuels)
    assert_constraints_exact(scn, r.best)
    assert_constraints_exact(scn, r.optimized.plan)


# --------------------------------------------------------------------------------------------
# 4. Gradients and histories are finite
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", list(CASES))
def test_newton_stage_converged_with_finite_multipliers(case):
    """The default pipeline's time stage is the interior-point Newton solver: it stops on the
    KKT residual, well inside its iteration cap, with finite non-negative multipliers."""
    _, N, r = solved(case)
    opt = r.optimized
    assert isinstance(opt, g.NewtonResult)
    assert bool(opt.converged), opt.stop_reason
    assert float(opt.kkt_residual) <= 1e-8
    assert 0 < int(opt.iterations) < g.SolverConfig().newton.max_iter
    for m in opt.multipliers:
        assert np.all(np.isfinite(np.asarray(m))) and np.all(np.asarray(m) >= 0)
    assert opt.multipliers.fov.shape == (N - 1,) and opt.multipliers.dv.shape == (N,)
    # Something binds at a fuel optimum under these constraints, and only active constraints
    # carry weight: an inactive one's multiplier is below 1e-6 of the largest.
    lam = np.concatenate([np.asarray(x) for x in opt.multipliers])
    act = np.concatenate([np.asarray(opt.active_fov), np.asarray(opt.active_gap), np.asarray(opt.active_dv)])
    assert act.any()
    assert np.all(lam[~act] <= 1e-6 * lam.max())
    # The (a, n) refinement is skipped by default (the Newton stage starts from the grid).
    assert int(r.refined.iterations) == 0 and "skipped" in r.refined.stop_reason


# --------------------------------------------------------------------------------------------
# 5. Refinement never worse than its start; an infeasible start comes back
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", list(CASES))
def test_refinement_never_worse_than_start(case):
    _, _, r = solved(case)
    # The (a, n) refinement starts from the grid's best plan.
    # (to rounding: the refinement maps (a, n) through exp(log(.))).
    np.testing.assert_allclose(np.asarray(r.refined.start_plan.times), np.asarray(r.grid.plan.times), rtol=0, atol=1e-8)
    assert float(r.refined.start_plan.total_dv) == pytest.approx(float(r.grid.best_fuel), rel=1e-10)
    for stage in (r.refined, r.optimized):
        assert bool(stage.start_plan.feasible)
        assert bool(stage.plan.feasible)
        assert float(stage.plan.total_dv) <= float(stage.start_plan.total_dv)
        assert int(stage.result) == RESULTS.ok
        assert isinstance(stage.stop_reason, str) and stage.stop_reason
    assert bool(r.optimized.improved)
    # The time optimisation starts from the refined plan (the better of the log-map stages).
    np.testing.assert_allclose(
        np.asarray(r.optimized.start_plan.times), np.asarray(r.refined.plan.times), rtol=0, atol=1e-8
    )


@pytest.fixture(scope="module")
def impossible():
    """The paper's approach with a 1 deg field of view: no plan meets it."""
    scn = g.Scenario.create(
        [10000.0, 0, 0], [-10.0, 0, 0], [150.0, 0, 0], [-0.1, 0, 0], T_PAPER, fov_deg=1.0, min_gap=100.0, max_dv=15.0
    )
    return scn, plan(scn, 6, throw=False)


def test_infeasible_start_comes_back(impossible):
    scn, r = impossible
    assert not bool(r.grid.found)
    assert float(r.grid.best_fuel) == np.inf
    assert not bool(np.asarray(r.grid.feasible).any())
    for stage in (r.refined, r.optimized):
        assert int(stage.result) == RESULTS.infeasible_constraints
        assert not bool(stage.improved)
        assert not bool(stage.plan.feasible)
        np.testing.assert_allclose(np.asarray(stage.plan.times), np.asarray(stage.start_plan.times), rtol=0, atol=1e-8)
        assert float(stage.plan.total_dv) == pytest.approx(float(stage.start_plan.total_dv), rel=1e-10)
        assert "start was returned" in stage.stop_reason
    # The (a, n) refinement started from the grid's (infeasible) best; the time optimisation
    # from the equal plan, as neither log-map plan is feasible.
    np.testing.assert_allclose(np.asarray(r.refined.start_plan.times), np.asarray(r.grid.plan.times), rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(r.optimized.start_plan.times), np.asarray(r.equal.times), rtol=0, atol=1e-8)
    assert int(r.result) == RESULTS.infeasible_constraints
    assert not bool(r.best.feasible)


def test_infeasible_raises_with_throw(impossible):
    scn, _ = impossible
    with pytest.raises(GlideslopeError, match="infeasible_constraints"):
        plan(scn, 6)


# --------------------------------------------------------------------------------------------
# 6. Reproducibility
# --------------------------------------------------------------------------------------------


def test_same_seed_identical():
    scn, N, r = solved("case3")
    again = plan(scn, N, seed=0)
    leaves_a, tree_a = jax.tree_util.tree_flatten(r)
    leaves_b, tree_b = jax.tree_util.tree_flatten(again)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert r.optimized.stop_reason == again.optimized.stop_reason
    assert isinstance(r.optimized.stop_reason, str)
    assert isinstance(r.refined.stop_reason, str)


def test_other_seed_still_valid():
    scn, N, r = solved("case3")
    other = plan(scn, N, seed=1)
    assert int(other.result) == RESULTS.ok
    assert float(other.best.total_dv) <= float(other.grid.best_fuel)
    assert_constraints_exact(scn, other.best)


# --------------------------------------------------------------------------------------------
# 7. Free transfer time
# --------------------------------------------------------------------------------------------


def test_free_duration_not_worse_than_fixed():
    scn, N, r = solved("case3")
    fixed = r.optimized.plan
    free = optimize_times(scn, fixed.times, starts=4, steps=100, duration_bounds=(4000.0, 6000.0), time_weight=0.0)
    assert int(free.result) == RESULTS.ok
    assert bool(free.grads_finite)
    assert np.all(np.isfinite(np.asarray(free.history_fuel)))
    assert np.all(np.isfinite(np.asarray(free.history_penalty)))
    T = float(free.params[-1])
    assert 4000.0 <= T <= 6000.0
    assert float(free.plan.times[-1]) == pytest.approx(T, rel=1e-12)
    assert float(free.plan.total_dv) <= float(fixed.total_dv) * (1 + 1e-12)
    # The plan is exactly feasible for the scenario with its own duration.
    scn_T = scn._replace(duration=jnp.asarray(float(free.plan.times[-1])))
    assert_constraints_exact(scn_T, free.plan)
    again = g.evaluate(scn_T, free.plan.times)
    assert float(again.total_dv) == pytest.approx(float(free.plan.total_dv), rel=1e-9)
    assert isinstance(free.stop_reason, str)
    # The bounds are traced: other bounds run the program these compiled, T within them.
    with compile_events() as events:
        other = optimize_times(scn, fixed.times, starts=4, steps=100, duration_bounds=(4200.0, 5000.0))
    assert events == []
    assert int(other.result) == RESULTS.ok and 4200.0 <= float(other.params[-1]) <= 5000.0


def test_plan_says_when_it_compiles(impossible, monkeypatch, capsys):
    """plan(progress=True) prints a line before a call that compiles the planner (the first
    per N, method and config in a process) and one with the time after; later calls are
    silent, as is progress=False."""
    import glideslope_jax._pipeline as pipeline

    scn, _ = impossible
    monkeypatch.setattr(pipeline, "_COMPILED", set())  # as in a fresh process
    plan(scn, 6, throw=False, progress=False)
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(pipeline, "_COMPILED", set())
    plan(scn, 6, throw=False, progress=True)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "compiling the planner for N=6" in err[0] and "ready (" in err[1], err
    plan(scn, 6, throw=False, progress=True)
    assert capsys.readouterr().err == ""
