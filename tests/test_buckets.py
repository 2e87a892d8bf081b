"""Mixed N in one compiled planner (issue #11, item 5): ghost slots.

A plan with ``count`` impulses in N >= count slots has its slots after ``count`` at T with no
impulse and no arc. Checked here against independent references:

* the times of equal spacing and the log mapping, and eq. 10/11's bound, equal the
  count-sized ones;
* the masked evaluation equals the evaluation of the plan at its own size (another
  compiled program, no ghosts): impulses, fuel, field of view, gaps, codes, and the fuel's
  gradient in the firing times;
* ``plan_batch`` with an N per row, all in one 8-slot program, is within the cached
  50-start SLSQP optima of tests/reference/slsqp_optima.json (case 3, N = 6 and the
  approach with N = 8, random N = 6 scenarios), each returned plan exactly feasible at its
  own size, and a row's numbers do not depend on where it sits in the batch.
"""

import json
import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import glideslope_jax as g  # noqa: E402
from glideslope_jax._plan import evaluate_on_table, plan_table, scenario_beta  # noqa: E402
from glideslope_jax._results import RESULTS  # noqa: E402
from glideslope_jax._scenario import Scenario  # noqa: E402
from glideslope_jax._timing import logmap_n_bound  # noqa: E402

SLOTS = 8
REFERENCE = Path(__file__).parent / "reference" / "slsqp_optima.json"


def _scenarios():
    limited = g.Scenario.create([-3000.0, 0.0, 2000.0], [2.0, 0.0, -1.5], [-100.0, 5.0, 60.0], [0.05, 0.0, -0.03],
                                3000.0, fov_deg=90.0, min_gap=50.0, max_dv=8.0)  # fmt: skip
    return [g.paper_approach(), g.paper_departure(6000.0), limited]


def test_times_with_ghost_slots_equal_their_own_size():
    T = 4581.91
    for count in (2, 3, 5, SLOTS):
        own = np.asarray(g.equal_times(T, count))
        slots = np.asarray(g.equal_times(T, SLOTS, count))
        np.testing.assert_allclose(slots[:count], own, rtol=1e-15, atol=0)
        assert np.all(slots[count:] == T)
        for a, n in ((8.6, 1.3), (1.000001, 0.7), (3.0, 2.5)):
            own = np.asarray(g.logmap_times(T, count, a, n))
            slots = np.asarray(g.logmap_times(T, SLOTS, a, n, count))
            np.testing.assert_allclose(slots[:count], own, rtol=1e-14, atol=1e-12)
            assert slots[0] == 0 and np.all(slots[count - 1 :] == T)
        if count >= 3:
            a = jnp.asarray([1.5, 4.0, 9.5])
            for x, y in zip(logmap_n_bound(a, count), logmap_n_bound(a, SLOTS, count)):
                np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-14)


@pytest.fixture(scope="module")
def masked_eval():
    """jit of the 8-slot evaluation with a traced impulse count (one compile)."""

    def run(scn, times, count):
        beta = scenario_beta(scn)
        return evaluate_on_table(scn, times, plan_table(scn, beta, scn.duration), True, 32, count=count)[0]

    return jax.jit(run)


@pytest.mark.parametrize("count", [2, 3, 5, 7, SLOTS])
def test_masked_evaluation_equals_own_size(masked_eval, count):
    for scn in _scenarios():
        T = float(scn.duration)
        own = g.evaluate(scn, g.logmap_times(T, count, 4.0, 0.8), throw=False)
        p = masked_eval(scn, g.logmap_times(T, SLOTS, 4.0, 0.8, count), count)
        assert int(p.result) == int(own.result)
        for f in ("total_dv", "max_fov_deg", "min_gap", "largest_dv", "beta"):
            np.testing.assert_allclose(float(getattr(p, f)), float(getattr(own, f)), rtol=1e-12, err_msg=f)
        for f in ("positions", "v_minus", "v_plus", "dv", "dv_norm"):
            np.testing.assert_allclose(np.asarray(getattr(p, f))[:count], np.asarray(getattr(own, f)), rtol=1e-12,
                                       atol=1e-12, err_msg=f)  # fmt: skip
        np.testing.assert_allclose(np.asarray(p.fov_arc_deg)[: count - 1], np.asarray(own.fov_arc_deg), rtol=1e-12)
        # Ghosts: no impulse, at rT with vT, no arc.
        assert np.all(np.asarray(p.dv_norm)[count:] == 0)
        np.testing.assert_array_equal(np.asarray(p.positions)[count:], np.broadcast_to(scn.rT, (SLOTS - count, 3)))
        assert np.all(np.asarray(p.fov_arc_deg)[count - 1 :] == 0)


def test_masked_gradient_equals_own_size():
    """d fuel / d interior times through the ghost slots equals the unmasked gradient."""
    scn = g.paper_approach()
    T = scn.duration
    beta = scenario_beta(scn)
    table = plan_table(scn, beta, T)
    count = 5

    def fuel(inner, slots, c):
        t = jnp.concatenate([jnp.zeros(1), inner, jnp.full(slots - count + 1, T)])
        return evaluate_on_table(scn, t, table, False, 32, compact=True, count=c)[0].total_dv

    inner = g.logmap_times(T, count, 8.6, 1.3)[1:-1]
    own = jax.jit(jax.grad(lambda x: fuel(x, count, None)))(inner)
    masked = jax.jit(jax.grad(lambda x: fuel(x, SLOTS, count)))(inner)
    np.testing.assert_allclose(np.asarray(masked), np.asarray(own), rtol=1e-10)
    assert np.all(np.isfinite(np.asarray(masked)))


def _rebuild(d):
    f = lambda v: jnp.asarray(math.inf if v is None else v, jnp.float64)  # noqa: E731
    return Scenario(**{k: f(d[k]) for k in Scenario._fields if k in d})


@pytest.fixture(scope="module")
def mixed():
    """The reference scenarios with N = 6 and 8 planned in one batch by one 8-slot program
    (buckets (2, 8): N = 6 rows have two ghost slots), and the same rows in reverse order."""
    ref = json.loads(REFERENCE.read_text())
    entries = list(ref["named"].values()) + ref["random"]["cases"][:8]
    scns = g.stack_scenarios([_rebuild(e["scenario"]) for e in entries])
    Ns = np.array([int(e["N"]) for e in entries])
    b = g.plan_batch(scns, Ns, chunk=4, progress=False, buckets=(2, SLOTS))
    rev = np.arange(len(entries))[::-1]
    scns_rev = jax.tree_util.tree_map(lambda x: np.asarray(x)[rev], scns)
    b_rev = g.plan_batch(scns_rev, Ns[rev], chunk=4, progress=False, buckets=(2, SLOTS))
    return entries, scns, Ns, b, b_rev


def test_mixed_batch_is_within_the_reference_optima(mixed):
    entries, scns, Ns, b, _ = mixed
    assert sorted(set(Ns.tolist())) == [6, 8]
    worst = []
    for j, e in enumerate(entries):
        N = int(Ns[j])
        assert int(b.status[j]) == RESULTS.ok, e["name"]
        assert int(b.impulses[j]) == N
        best = g.trim_plan(jax.tree_util.tree_map(lambda x, j=j: np.asarray(x)[j], b.best), N)
        assert best.times.shape == (N,) and best.fov_arc_deg.shape == (N - 1,)
        # Slots after the row's own N are NaN in the batch result.
        assert np.all(np.isnan(np.asarray(b.best.times)[j, N:]))
        scn = jax.tree_util.tree_map(lambda x, j=j: x[j], scns)
        check = g.evaluate(scn, best.times, throw=False)
        assert bool(check.feasible) and int(check.result) == RESULTS.ok, e["name"]
        assert float(check.total_dv) == pytest.approx(float(best.total_dv), rel=1e-10), e["name"]
        worst.append((float(best.total_dv) / e["fuel"] - 1, e["name"]))
    named = [w for w, name in worst if name in ("case3", "departure_T6000", "approach_T6000", "approach_N8")]
    assert len(named) == 4 and max(named) <= 5e-5, worst
    assert max(w for w, _ in worst) <= 1e-4, worst


def test_mixed_batch_rows_do_not_depend_on_their_place(mixed):
    _, _, Ns, b, b_rev = mixed
    rev = np.arange(Ns.size)[::-1]
    for name, x, y in zip(g.Plan._fields, b.best, b_rev.best):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[rev], err_msg=name)
    np.testing.assert_array_equal(b.status, b_rev.status[rev])


@pytest.mark.parametrize(
    "Ns, match",
    [
        ([6, 1], "row 1: N = 1"),
        ([6, 101], "row 1: N = 101"),
        ([6.0, 4.0], "one integer N per row"),
        ([6, 6, 6], r"shape \(2,\)"),
    ],  # fmt: skip
)
def test_bad_impulse_counts_name_the_field(Ns, match):
    scns = g.stack_scenarios([g.paper_approach(), g.paper_approach()])
    with pytest.raises(ValueError, match="impulses: .*" + match):
        g.plan_batch(scns, np.asarray(Ns))
