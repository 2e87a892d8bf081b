"""Optimality of plan() against cached independent references (issue #11, "Optimality test").

tests/reference/slsqp_optima.json holds, per scenario, the best exactly-feasible total dv of a
50-start scipy SLSQP on the package's model with exact jax derivatives and the continuous
field-of-view check (made by tests/reference/make_slsqp_reference.py; rerun it when the model
changes). This module plans every scenario there with ``plan(scn, N, throw=False)`` in the
default configuration, once (a module fixture; one compile per N), and asserts:

* on the four named cases (case 3, departure / approach at T = 6000 s, approach N = 8):
  within 0.005 % of the reference, and the plan exactly feasible;
* on the 50 random feasible N = 6 scenarios: within 0.01 % on at least 95 % of them, never
  worse than 0.1 %, and every returned plan exactly feasible.

"Exactly feasible": ``evaluate(scn, best.times)`` (root checked, continuous FOV maximum) says
feasible with result ``ok``, at the plan's fuel to 1e-10 relative.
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
from glideslope_jax._results import RESULTS  # noqa: E402
from glideslope_jax._scenario import Scenario  # noqa: E402
from glideslope_jax._time_constraints import GAP_FLOOR  # noqa: E402

REFERENCE = Path(__file__).parent / "reference" / "slsqp_optima.json"
NAMED_TOL = 5e-5  # 0.005 %
RANDOM_TOL = 1e-4  # 0.01 %
RANDOM_WORST_TOL = 1e-3  # 0.1 %
RANDOM_FRACTION = 0.95
FUEL_MATCH_RTOL = 1e-10
NAMED_BUILDERS = {
    "case3": lambda: g.paper_approach(),
    "departure_T6000": lambda: g.paper_departure(6000.0),
    "approach_T6000": lambda: g.paper_approach(6000.0),
    "approach_N8": lambda: g.paper_approach(),
}


def rebuild(d):
    """The Scenario stored in the reference (null = no constraint, i.e. inf)."""
    f = lambda v: jnp.asarray(math.inf if v is None else v, jnp.float64)  # noqa: E731
    return Scenario(**{k: f(d[k]) for k in Scenario._fields if k in d})


@pytest.fixture(scope="module")
def reference():
    return json.loads(REFERENCE.read_text())


@pytest.fixture(scope="module")
def solved(reference):
    return solve_all(reference)


def solve_all(reference):
    """name -> dict(scn, N, ref, fuel, ratio, feasible, ...) for every reference scenario."""
    out = {}
    entries = [("named", e) for e in reference["named"].values()]
    entries += [("random", e) for e in reference["random"]["cases"]]
    for group, e in entries:
        scn, N = rebuild(e["scenario"]), int(e["N"])
        r = g.plan(scn, N, throw=False)
        best = r.best
        fuel = float(best.total_dv)
        ok = int(r.result) == RESULTS.ok and bool(best.feasible)
        check = g.evaluate(scn, best.times, throw=False)
        exact = bool(check.feasible) and int(check.result) == RESULTS.ok
        same_fuel = abs(float(check.total_dv) - fuel) <= FUEL_MATCH_RTOL * abs(fuel)
        ratio = fuel / e["fuel"] if ok else math.inf
        out[e["name"]] = dict(
            group=group, scn=scn, N=N, ref=e["fuel"], fuel=fuel, ratio=ratio, ok=ok,
            exact=exact and same_fuel, check_fuel=float(check.total_dv), stage=int(r.stage),
        )  # fmt: skip
    return out


def summary(rows):
    """Ratios plan / reference over the rows, and the five worst, for an assertion message."""
    ex = np.array([r["ratio"] - 1 for r in rows])
    worst = sorted(rows, key=lambda r: -r["ratio"])[:5]
    return (
        f"{len(rows)} scenarios: ratio - 1 median {np.median(ex):.2e}, max {ex.max():.2e}; "
        f"{int(np.sum(ex > RANDOM_TOL))} above {RANDOM_TOL:g}, {int(np.sum(ex > NAMED_TOL))} above {NAMED_TOL:g}, "
        f"{int(np.sum(ex < 0))} below the reference\nworst: "
        + ", ".join(f"{r['name']}: {r['fuel']:.7f} vs {r['ref']:.7f} ({r['ratio'] - 1:+.2e})" for r in worst)
    )


def test_reference_is_consistent(reference):
    """The cached scenarios are still the named cases, and each reference optimum is itself an
    exactly feasible plan of the model at the stored fuel."""
    for name, e in reference["named"].items():
        stored, built = rebuild(e["scenario"]), NAMED_BUILDERS[name]()
        for k in Scenario._fields:
            np.testing.assert_array_equal(
                np.asarray(getattr(stored, k)), np.asarray(getattr(built, k)), err_msg=f"{name}.{k}"
            )
    cases = list(reference["named"].values()) + reference["random"]["cases"]
    assert len(reference["random"]["cases"]) == 50
    for e in cases:
        scn = rebuild(e["scenario"])
        p = g.evaluate(scn, jnp.asarray(e["times"]), throw=False)
        assert bool(p.feasible) and int(p.result) == RESULTS.ok, e["name"]
        # SLSQP merged some impulses into gaps of microseconds, far below GAP_FLOOR: CW
        # targeting over such an arc loses digits (one ulp of beta moves s000002's fuel by
        # 2.2e-7 relative), so those stored optima reproduce only to 1e-6.
        rel = 1e-10 if min(np.diff(e["times"])) >= GAP_FLOOR else 1e-6
        assert float(p.total_dv) == pytest.approx(e["fuel"], rel=rel), e["name"]
        assert e["n_feasible"] >= 1, e["name"]


@pytest.mark.parametrize("name", list(NAMED_BUILDERS))
def test_named_within_reference(solved, name):
    r = solved[name]
    msg = f"{name} (N={r['N']}): plan {r['fuel']:.9f} m/s vs SLSQP {r['ref']:.9f} m/s ({r['ratio'] - 1:+.2e})"
    assert r["ok"], f"{name}: plan() returned no feasible plan; {msg}"
    assert r["exact"], (
        f"{name}: evaluate(scn, best.times) not exactly feasible at the plan's fuel ({r['check_fuel']!r}); {msg}"
    )
    assert r["ratio"] <= 1 + NAMED_TOL, msg


def test_random_within_reference(solved):
    rows = [dict(r, name=n) for n, r in solved.items() if r["group"] == "random"]
    msg = summary(rows)
    not_exact = [r["name"] for r in rows if not (r["ok"] and r["exact"])]
    assert not not_exact, f"plans not exactly feasible: {not_exact}\n{msg}"
    ex = np.array([r["ratio"] - 1 for r in rows])
    assert np.mean(ex <= RANDOM_TOL) >= RANDOM_FRACTION, msg
    assert ex.max() <= RANDOM_WORST_TOL, msg


if __name__ == "__main__":
    # The README's optimality numbers: python tests/test_optimality.py
    rows = solve_all(json.loads(REFERENCE.read_text()))
    for group in ("named", "random"):
        print(group, summary([dict(r, name=n) for n, r in rows.items() if r["group"] == group]))
