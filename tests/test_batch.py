"""Batch planning: one row out per row in, bad rows marked, good rows untouched, sharding."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import glideslope_jax as gs
from glideslope_jax._batch_cli import plan_rows, sample_scenarios
from glideslope_jax._cli import _plan_one
from glideslope_jax._fov_finish import FINISH_TOL
from glideslope_jax._io import scenario_from_dict

jax.config.update("jax_enable_x64", True)

# The default configuration: the program test_solver and test_optimality compile too (shared
# through the persistent compilation cache), and what plan() and `glideslope batch` run.
CFG = gs.SolverConfig()

PERIOD = 2 * np.pi / float(gs.mean_motion(400e3))


def _good(i):
    return gs.paper_approach(3000.0 + 5.0 * i)


def _bad_rows():
    good = gs.paper_approach()
    nan = good._replace(r0=good.r0.at[1].set(jnp.nan))
    short = good._replace(duration=jnp.asarray(500.0))  # below rho_T / rhodot_0 = 985 s
    same = good._replace(rT=good.r0)
    return {"invalid_input": [nan, same], "unreachable_duration": [short]}


@pytest.fixture(scope="module")
def evaluated():
    """1,000 rows of the paper's approach at various T with equal spacing, and bad rows."""
    scns = [_good(i) for i in range(1000)]
    times = np.stack([np.asarray(gs.equal_times(s.duration, 6)) for s in scns])
    bad = _bad_rows()
    pos = {10: ("invalid_input", bad["invalid_input"][0]), 500: ("unreachable_duration", bad["unreachable_duration"][0]),
           700: ("invalid_input", bad["invalid_input"][1])}  # fmt: skip
    for i, (_, s) in pos.items():
        scns[i] = s
        times[i] = np.asarray(gs.equal_times(s.duration, 6))
    # A singular arc: one gap of exactly one orbital period.
    sing = gs.paper_approach(PERIOD + 1000.0)
    scns[900] = sing
    times[900] = np.array([0.0, 250.0, 500.0, 750.0, 1000.0, PERIOD + 1000.0])
    pos[900] = ("singular_arc", sing)
    plans = gs.evaluate_batch(gs.stack_scenarios(scns), times, chunk=256)
    return scns, times, plans, pos


def test_evaluate_batch_rows_match_single(evaluated):
    scns, times, plans, pos = evaluated
    assert plans.total_dv.shape == (1000,)
    for i, (name, _) in pos.items():
        assert gs.RESULTS(int(plans.result[i])).name == name, i
    good = [i for i in range(1000) if i not in pos]
    assert np.all(plans.result[good] == gs.RESULTS.ok)
    for i in good[::97]:
        p = gs.evaluate(scns[i], times[i])
        np.testing.assert_allclose(plans.dv[i], np.asarray(p.dv), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(plans.max_fov_deg[i], float(p.max_fov_deg), rtol=1e-10)


def test_batch_cli_rows_equal_glideslope_plan():
    """Rows with explicit firing through the batch path equal `glideslope plan` of each."""
    rows = [
        {"id": "eq", "r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0], "firing": "equal",
         "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15}},
        {"id": "lm", "r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
         "duration": 6000, "firing": {"logmap": {"a": 2, "n": 1}}},
        {"id": "bad", "r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
         "duration": 500, "firing": "equal"},
        {"id": "broken", "r0": [10000, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0]},
    ]  # fmt: skip
    out = plan_rows(rows, progress=False)
    assert [r["id"] for r in out] == ["eq", "lm", "bad", "broken"]
    assert [r["status"] for r in out] == ["ok", "ok", "unreachable_duration", "invalid_input"]
    assert "r0" in out[3]["error"]
    for row, res in zip(rows[:2], out[:2]):
        single = _plan_one(row)
        np.testing.assert_allclose(res["dv"], single["dv"], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(res["total_dv"], single["total_dv"], rtol=1e-10)


@pytest.fixture(scope="module")
def planned():
    """A planned batch with bad rows in it, and the same batch with them replaced."""
    good = [_good(i) for i in range(16)]
    bad = _bad_rows()
    mixed = list(good)
    mixed[3] = bad["invalid_input"][0]
    mixed[9] = bad["unreachable_duration"][0]
    mixed[12] = bad["invalid_input"][1]
    b_mixed = gs.plan_batch(gs.stack_scenarios(mixed), 6, config=CFG, chunk=2, progress=False)
    b_clean = gs.plan_batch(gs.stack_scenarios(good), 6, config=CFG, chunk=2, progress=False)
    return good, b_mixed, b_clean


def test_bad_rows_get_status_and_leave_others_alone(planned):
    _, b_mixed, b_clean = planned
    names = [gs.RESULTS(int(s)).name for s in b_mixed.status]
    assert names[3] == "invalid_input" and names[12] == "invalid_input"
    assert names[9] == "unreachable_duration"
    others = [i for i in range(16) if i not in (3, 9, 12)]
    assert all(names[i] == "ok" for i in others)
    for f in ("total_dv", "times", "dv"):
        a, b = getattr(b_mixed.best, f)[others], getattr(b_clean.best, f)[others]
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_planned_rows_equal_single_plan(planned):
    """Optimised rows of a batch equal plan() of the same scenario, seed and config.

    plan() runs the batch planner's program on a pair of copies; the 4-device test below
    shows that another chunk layout does not change a row either."""
    good, b, _ = planned
    for i in (0, 7, 15):
        r = gs.plan(good[i], 6, config=CFG, throw=False)
        np.testing.assert_allclose(b.best.total_dv[i], float(r.best.total_dv), rtol=1e-10)
        np.testing.assert_allclose(b.best.times[i], np.asarray(r.best.times), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(b.best.dv[i], np.asarray(r.best.dv), rtol=1e-10, atol=1e-12)


def test_batch_stage_fuel_never_worse_than_grid(planned):
    _, b, _ = planned
    ok = b.status == gs.RESULTS.ok
    best = b.best.total_dv[ok]
    grid = b.stage_dv[ok, 1]
    assert np.all(best <= np.where(np.isfinite(grid), grid, np.inf) + 1e-12)
    assert np.all(b.best.feasible[ok])


def test_sample_is_reproducible_and_reachable():
    a, b = sample_scenarios(50, seed=3), sample_scenarios(50, seed=3)
    assert a == b
    assert len({r["impulses"] for r in sample_scenarios(300, seed=1)}) == 7
    for r in a:
        gs.Scenario.create(r["r0"], r["v0"], r["rT"], r["vT"], r["duration"])  # raises if unreachable


def test_four_devices_equal_one_device(planned):
    """Evaluation and planning over 4 host devices equal the 1-device results bit for bit."""
    _, _, b_clean = planned
    code = textwrap.dedent(
        """
        import json, sys, numpy as np, jax
        jax.config.update("jax_enable_x64", True)
        # The workers' settings (conftest.py): then the planner the planned fixture compiled
        # for one device is the executable cache's program here, loaded, not compiled again.
        jax.config.update("jax_numpy_dtype_promotion", "strict")
        jax.config.update("jax_numpy_rank_promotion", "raise")
        import glideslope_jax as gs
        from glideslope_jax import _replicas
        assert len(jax.devices()) == 4, jax.devices()
        loads, load = [], _replicas.replicated
        _replicas.replicated = lambda c, d: loads.append(len(d)) or load(c, d)
        scns = [gs.paper_approach(3000.0 + 5.0 * i) for i in range(64)]
        times = np.stack([np.asarray(gs.equal_times(s.duration, 6)) for s in scns])
        p = gs.evaluate_batch(gs.stack_scenarios(scns), times, chunk=32)
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(sys.argv[1]).items()}
        cfg = gs.SolverConfig(**dict(cfg, newton=gs.NewtonConfig(*cfg["newton"])))
        b = gs.plan_batch(gs.stack_scenarios(scns[:8]), 6, config=cfg, chunk=8, progress=False)
        grid = gs.grid_search(gs.paper_approach(), 6, devices=jax.devices())  # split over the 4 devices
        print(json.dumps({"dv": p.total_dv.tolist(), "fov": p.max_fov_deg.tolist(), "plan": b.best.total_dv.tolist(),
                          "loads": loads,
                          "grid": np.asarray(grid.fuel).ravel().tolist(),
                          "feasible": np.asarray(grid.feasible).ravel().tolist(),
                          "best": [float(grid.plan.total_dv), float(grid.plan.max_fov_deg)]}))
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    cfg = json.dumps(CFG._asdict())
    out = subprocess.run([sys.executable, "-c", code, cfg], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    four = json.loads(out.stdout.strip().splitlines()[-1])
    good = [_good(i) for i in range(64)]
    t_good = np.stack([np.asarray(gs.equal_times(s.duration, 6)) for s in good])
    one = gs.evaluate_batch(gs.stack_scenarios(good), t_good, chunk=32)
    # Evaluated rows: bit for bit (each device's program does a row's arithmetic as the
    # one-device program does).
    np.testing.assert_array_equal(four["dv"], one.total_dv)
    np.testing.assert_array_equal(four["fov"], one.max_fov_deg)
    # The planned rows: bit for bit the clean planned batch's first 8 rows (one device, in
    # chunks of 2): each device runs the one-device planner's programs...
    np.testing.assert_array_equal(four["plan"], b_clean.best.total_dv[:8])
    # ... its four programs, each loaded once for the four devices (not compiled again).
    assert four["loads"] == [4] * 4
    # A grid's candidates are independent: split over 4 devices they come out bit for bit.
    grid = gs.grid_search(gs.paper_approach(), 6)
    np.testing.assert_array_equal(np.asarray(four["grid"]), np.asarray(grid.fuel).ravel())
    # Their verdicts, settled after the candidates are gathered, and the best's exact Plan.
    np.testing.assert_array_equal(np.asarray(four["feasible"]), np.asarray(grid.feasible).ravel())
    np.testing.assert_allclose(four["best"], [float(grid.plan.total_dv), float(grid.plan.max_fov_deg)], rtol=1e-12)


@pytest.fixture(scope="module")
def sampled32():
    """32 sampled N = 6 scenarios planned in the default configuration in chunks of 32."""
    rows = [r for r in sample_scenarios(300, seed=2) if r["impulses"] == 6][:32]
    scns = [scenario_from_dict(r, validate=False)[0] for r in rows]
    batch = gs.stack_scenarios(scns)
    return scns, batch, gs.plan_batch(batch, 6, config=CFG, chunk=32, progress=False)


def test_rows_do_not_depend_on_chunk_size(sampled32):
    """Sampled scenarios (every geometry and constraint level) planned in chunks of 32 and of 4
    rows come out the same plans bit for bit, and alone with plan() to 1e-10. A row's
    arithmetic does not depend on its neighbours: every sum runs in a fixed order whatever the
    chunk's shape, and the Newton stage's iterations (line-search choices included) follow
    the same path, so ulps are not amplified into other local optima."""
    scns, batch, b32 = sampled32
    b4 = gs.plan_batch(batch, 6, config=CFG, chunk=4, progress=False)
    assert np.sum(b32.status == gs.RESULTS.ok) >= 16
    # Bit for bit: XLA's YNNPACK fusions, which rounded large chunks' reductions and dots
    # differently, are off in every program (COMPILER_OPTIONS).
    for f in ("total_dv", "times", "dv", "max_fov_deg"):
        np.testing.assert_array_equal(getattr(b32.best, f), getattr(b4.best, f))
    np.testing.assert_array_equal(b32.stage_dv, b4.stage_dv)
    for i in (0, 5, 11):
        r = gs.plan(scns[i], 6, config=CFG, throw=False)
        np.testing.assert_allclose(b32.best.total_dv[i], float(r.best.total_dv), rtol=1e-10)
        np.testing.assert_allclose(b32.best.times[i], np.asarray(r.best.times), rtol=1e-10, atol=1e-9)


def test_planned_rows_report_what_evaluate_gives(sampled32):
    """Every row's reported field-of-view maxima and verdicts equal evaluate's of its own
    times. The planner searches with unfinished maxima (its grid, the Newton stage's
    iterates) and finishes the Plans it reports; rows where that matters (a sharp hump the
    Newton steps of the search leave more than 1e-6 deg low) are among these."""
    scns, _, b = sampled32
    mattered = 0

    @jax.jit
    def unfinished(scn, p):
        comp = lambda a: tuple(a[:, k] for k in range(3))  # noqa: E731
        t, pos, vp = p.times, p.positions, p.v_plus
        return gs.arc_fov_max(gs.CW(scn.mean_motion), t[:-1], jnp.diff(t), comp(pos[:-1]), comp(vp[:-1]),
                              comp(pos[1:]), scn.axis, gs.FOV_SAMPLES, compact=True, finish=False)[0]  # fmt: skip

    for i, scn in enumerate(scns):
        if int(b.status[i]) != gs.RESULTS.ok:
            continue
        p = gs.evaluate(scn, b.best.times[i])
        # Within 1e-9 deg from 0.01 deg on. Below, a maximum is resolved to FINISH_TOL in
        # its cosine, FINISH_TOL / sin(angle) rad (a cosine within some ulps of 1 cannot tell
        # points of the arc apart more finely), and the two searches may stop at other points;
        # never further apart than the field-of-view search's 1e-6 deg guarantee.
        ang = np.radians(np.asarray(p.fov_arc_deg))
        near_axis = np.minimum(np.degrees(FINISH_TOL / np.maximum(np.sin(ang), 1e-300)), 1e-6)
        tol = np.where(ang >= np.radians(0.01), 1e-9, near_axis)
        assert np.all(np.abs(b.best.fov_arc_deg[i] - np.asarray(p.fov_arc_deg)) <= tol), (i, b.best.fov_arc_deg[i])
        assert bool(b.best.fov_ok[i]) == bool(p.fov_ok) and bool(b.best.feasible[i])
        raw = np.degrees(np.asarray(unfinished(scn, p)))
        mattered += int(np.any(np.asarray(p.fov_arc_deg) - raw > 1e-6))
    assert np.sum(b.status == gs.RESULTS.ok) >= 16
    assert mattered >= 1, mattered


# Four of bench_batch's sampled N = 6 rows (sample_scenarios(80000, seed=0)'s N = 6 rows 6048,
# 7947, 8325 and 8944), each with a feasible plan (found by 8cd0e56's planner) that a rule
# stopping slow phase-1 starts lost: their starts get inside the constraints late.
SLOW_PHASE1 = [
    ({"r0": [-66.664, 15.422, 369.101], "v0": [-0.007362, -0.000415, 0.040761], "rT": [-429.526, -5.043, 2378.179],
      "vT": [-0.199752, -0.011266, 1.105977], "duration": 4238.522, "impulses": 6,
      "constraints": {"fov_deg": 76.65, "min_gap": 300.2, "max_dv": 3.267}},
     [0.0, 542.6541443771436, 1986.8737037339363, 3299.0540407380777, 3599.9094385846442, 4238.522]),
    ({"r0": [191.465, 1.804, 243.668], "v0": [0.163833, -0.002026, 0.208502], "rT": [2015.786, -20.759, 2565.381],
      "vT": [1.089727, -0.013478, 1.386836], "duration": 5010.207, "impulses": 6,
      "constraints": {"fov_deg": 35.14, "min_gap": 388.8, "max_dv": 2.738}},
     [0.0, 1905.2717491235962, 3481.6395899638214, 4002.120088361577, 4620.777222444592, 5010.207]),
    ({"r0": [3247.951, 18.809, -5171.705], "v0": [-1.765179, -0.006643, 2.810691], "rT": [98.832, 6.958, -157.369],
      "vT": [-0.079688, -0.0003, 0.126887], "duration": 5620.368, "impulses": 6,
      "constraints": {"fov_deg": 81.38, "min_gap": 357.8, "max_dv": 5.02}},
     [0.0, 461.1912131364571, 821.2157478756518, 1774.2668213172283, 3747.444485661628, 5620.368]),
    ({"r0": [7203.037, -29.693, 2119.272], "v0": [-4.828378, 0.015973, -1.420601], "rT": [410.324, -7.221, 120.725],
      "vT": [-0.062069, 0.000205, -0.018262], "duration": 6535.273, "impulses": 6,
      "constraints": {"fov_deg": 54.84, "min_gap": 437.5, "max_dv": 6.087}},
     [0.0, 492.21852102493915, 929.7540590539721, 2428.119622189114, 4377.632731012441, 6535.273]),
]  # fmt: skip


def test_rows_with_a_feasible_plan_are_planned_feasible():
    """A row with a feasible plan (checked here by the exact evaluation) is never reported
    infeasible, and its plan is no worse than the known one."""
    scns = [scenario_from_dict(r, validate=False)[0] for r, _ in SLOW_PHASE1]
    known = [gs.evaluate(s, np.asarray(t)) for s, (_, t) in zip(scns, SLOW_PHASE1)]
    assert all(bool(p.feasible) for p in known)
    b = gs.plan_batch(gs.stack_scenarios(scns), 6, config=CFG, chunk=32, progress=False)
    assert np.all(b.status == gs.RESULTS.ok), b.status
    fuel = np.array([float(p.total_dv) for p in known])
    assert np.all(b.best.total_dv <= fuel * (1 + 1e-9)), (b.best.total_dv, fuel)


def test_host_rows_stack_like_device_rows():
    """Rows built with NumPy fields (scenario_from_dict(host=True), as glideslope batch
    parses them) hold the same numbers as device rows, and stack_scenarios of either (its host
    path) equals jnp.stack leaf for leaf, eccentric and circular rows mixed; a traced row
    still stacks (jnp.stack)."""
    rows = sample_scenarios(40, seed=4)
    rows[3]["target"] = {"eccentricity": 0.2, "perigee_altitude": 5e5}
    rows[5]["duration"] = -1.0  # a bad row stays a row (its status says why)
    dev = [scenario_from_dict(r, validate=False)[0] for r in rows]
    host = [scenario_from_dict(r, validate=False, host=True)[0] for r in rows]
    assert all(isinstance(x, np.ndarray) for x in (host[0].r0, host[0].duration, host[0].axis))
    for d, h in zip(dev, host):
        for x, y in zip(jax.tree_util.tree_leaves(d), jax.tree_util.tree_leaves(h)):
            np.testing.assert_array_equal(np.asarray(x), y)
            assert np.asarray(x).dtype == y.dtype
    circ = gs.TargetOrbit.circular
    ref = jax.tree_util.tree_map(
        lambda *xs: jnp.stack(xs), *[s if s.target is not None else s._replace(target=circ(s.mean_motion)) for s in dev]
    )
    for stacked in (gs.stack_scenarios(dev), gs.stack_scenarios(host)):
        for x, y in zip(jax.tree_util.tree_leaves(stacked), jax.tree_util.tree_leaves(ref), strict=True):
            assert isinstance(x, jax.Array) and x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y)
    traced = jax.jit(lambda T: gs.stack_scenarios([dev[0]._replace(duration=T), dev[1]]).duration)(5000.0)
    np.testing.assert_array_equal(traced, [5000.0, float(dev[1].duration)])
