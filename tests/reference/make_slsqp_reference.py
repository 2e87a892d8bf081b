"""Independent optimality references for tests/test_optimality.py (issue #11, "Optimality test").

For each scenario, the best exactly-feasible total dv found by scipy SLSQP (a test-only
dependency) from 50 starts, on the package's own model:

* variables: the interior firing times (t_0 = 0 and t_{N-1} = T fixed), in units of 1000 s;
* objective: total dv of ``_evaluate(scn, times, beta, False, 32)``;
* constraints c(x) >= 0: each arc's continuous field-of-view maximum ``p.fov_arc_deg`` below
  half the cone angle, every impulse <= max_dv, every gap >= min_gap, each met with a tiny
  margin (below) so that converged points pass the exact check;
* derivatives: exact, by jax (one jitted function per N; the scenario is traced);
* a result counts only if ``_evaluate(scn, times, beta, True, 32)`` (root checked, continuous
  FOV maximum) says ``feasible`` with result ``ok``: the exact check.

Starts (50 in all): the best plan of ``grid_search(scn, N)`` (log-mapping grid) when one is
found, equal spacing, and random starts uniform on the simplex of gap slacks (Dirichlet), so
every gap is above the minimum.

Scenarios: four named cases (case 3, departure and approach at T = 6000 s, approach N = 8),
and the first 50 rows of ``sample_scenarios(COUNT, seed=SEED)`` (built with
``scenario_from_dict(row, validate=False)``, N forced to 6) for which SLSQP finds an exactly
feasible plan (a row none of whose first SCREEN starts ends feasible is dropped early).
Every scenario's fields are stored in the JSON so the test rebuilds it bit for bit even if
sampling changes.

Run from the repository root (about 12 minutes on 2 idle cores; 29 on 2 shared ones)::

    python tests/reference/make_slsqp_reference.py [--out tests/reference/slsqp_optima.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

import glideslope_jax as g  # noqa: E402
from glideslope_jax._batch_cli import sample_scenarios  # noqa: E402
from glideslope_jax._io import scenario_from_dict  # noqa: E402
from glideslope_jax._plan import _evaluate  # noqa: E402
from glideslope_jax._results import RESULTS  # noqa: E402

OUT = Path(__file__).with_name("slsqp_optima.json")
STARTS = 50
SEED = 11  # seed of sample_scenarios
COUNT = 120  # rows sampled; the first RANDOM_CASES exactly-feasible ones are kept
RANDOM_CASES = 50
RANDOM_N = 6
START_SEED = 0  # seed of the Dirichlet starts
# A sampled row is dropped when none of its first SCREEN starts ends exactly feasible (an
# infeasible row would otherwise run all 50 starts to maxiter); kept rows run all 50.
SCREEN = 10
MAXITER = 200
FTOL = 1e-12
FOV_SAMPLES = 32

SLSQP_SCALE = 1000.0  # SLSQP's variables are the interior times in units of 1000 s
# Constraints are met with these tiny margins, so that converged points pass the exact check
# (a point on 20 deg to 1e-12 may come out 1e-12 above it). Their cost is ~1e-8 m/s.
SLSQP_FOV_MARGIN_DEG = 1e-7
SLSQP_GAP_MARGIN_S = 1e-7
SLSQP_DV_MARGIN = 1e-9

NAMED = {
    "case3": (lambda: g.paper_approach(), 6),
    "departure_T6000": (lambda: g.paper_departure(6000.0), 6),
    "approach_T6000": (lambda: g.paper_approach(6000.0), 6),
    "approach_N8": (lambda: g.paper_approach(), 8),
}

FIELDS = ("r0", "v0", "rT", "vT", "duration", "mean_motion", "fov", "min_gap", "max_dv", "axis")


# --------------------------------------------------------------------------------------------
# SLSQP on the package's model (as tests/test_solver.py)
# --------------------------------------------------------------------------------------------


def _times_from_x(x, scn):
    return jnp.concatenate([jnp.zeros(1, x.dtype), x * SLSQP_SCALE, scn.duration[None]])


def _slsqp_objective(x, scn, beta):
    return _evaluate(scn, _times_from_x(x, scn), beta, False, FOV_SAMPLES).total_dv


def _slsqp_constraints(x, scn, beta):
    """Inequalities c(x) >= 0: per-arc FOV maximum, every impulse, every gap.

    An absent FOV or impulse limit (inf) gives the constant 1 (always met): an infinite
    constraint value would stall SLSQP's line search near its start.
    """
    times = _times_from_x(x, scn)
    p = _evaluate(scn, times, beta, False, FOV_SAMPLES)
    lim = jnp.degrees(0.5 * scn.fov)
    fov_c = jnp.where(
        jnp.isfinite(lim), jnp.where(jnp.isfinite(lim), lim, 0.0) - SLSQP_FOV_MARGIN_DEG - p.fov_arc_deg, 1.0
    )
    dvm = jnp.where(jnp.isfinite(scn.max_dv), scn.max_dv, 0.0)
    dv_c = jnp.where(jnp.isfinite(scn.max_dv), dvm - SLSQP_DV_MARGIN - p.dv_norm, 1.0)
    return jnp.concatenate([fov_c, dv_c, (jnp.diff(times) - scn.min_gap - SLSQP_GAP_MARGIN_S) / SLSQP_SCALE])


@jax.jit
def _slsqp_derivatives(x, scn, beta):
    """Objective, its gradient, the constraints and their Jacobian, in one compilation per N."""
    f, df = jax.value_and_grad(_slsqp_objective)(x, scn, beta)
    return f, df, _slsqp_constraints(x, scn, beta), jax.jacfwd(_slsqp_constraints)(x, scn, beta)


_eval_jit = jax.jit(_evaluate, static_argnums=(3, 4))


def exact_check(scn, times, beta):
    """The exact check: root checked, continuous FOV maximum. Returns (feasible, Plan)."""
    p = _eval_jit(scn, jnp.asarray(times), beta, True, FOV_SAMPLES)
    return bool(p.feasible) and int(p.result) == RESULTS.ok, p


def slsqp_starts(scn, N, grid_times, seed=START_SEED, total=STARTS):
    """The grid's best plan (when found), equal spacing, and random Dirichlet gap-slack starts."""
    T, tau = float(scn.duration), float(scn.min_gap)
    starts = [] if grid_times is None else [np.asarray(grid_times)[1:-1]]
    starts.append(np.asarray(g.equal_times(T, N))[1:-1])
    rng = np.random.default_rng(seed)
    while len(starts) < total:
        w = rng.dirichlet(np.ones(N - 1))
        gaps = tau + (T - (N - 1) * tau) * w
        starts.append(np.cumsum(gaps)[:-1])
    return starts


def slsqp_best(scn, N, starts, screen=None):
    """Best total dv over the starts whose SLSQP result passes the exact check.

    ``screen``: give up (no feasible plan) when none of the first ``screen`` starts gives one.
    """
    beta = g.scenario_beta(scn)
    memo = {}

    def at(x, k):
        key = np.asarray(x, dtype=float).tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = [np.asarray(v) for v in _slsqp_derivatives(jnp.asarray(x), scn, beta)]
        return memo[key][k]

    cons = {"type": "ineq", "fun": lambda x: at(x, 2), "jac": lambda x: at(x, 3)}
    best, best_times, n_feasible = math.inf, None, 0
    for i, s in enumerate(starts):
        if screen is not None and i == screen and n_feasible == 0:
            break
        res = minimize(
            lambda x: float(at(x, 0)),
            np.asarray(s) / SLSQP_SCALE,
            jac=lambda x: at(x, 1),
            method="SLSQP",
            constraints=[cons],
            options={"maxiter": MAXITER, "ftol": FTOL},
        )
        if not np.all(np.isfinite(res.x)):
            continue
        ok, p = exact_check(scn, _times_from_x(jnp.asarray(res.x), scn), beta)
        if ok:
            n_feasible += 1
            if float(p.total_dv) < best:
                best, best_times = float(p.total_dv), np.asarray(p.times)
    return best, best_times, n_feasible


# --------------------------------------------------------------------------------------------
# Scenarios and their JSON form
# --------------------------------------------------------------------------------------------


def _num(v):
    """A float for strict JSON: None for inf (no constraint); repr round-trips exactly."""
    v = float(v)
    return None if math.isinf(v) else v


def scenario_json(scn):
    d = {}
    for k in FIELDS:
        v = np.asarray(getattr(scn, k))
        d[k] = [float(x) for x in v] if v.ndim else _num(v)
    d["fov_deg"] = None if d["fov"] is None else math.degrees(d["fov"])
    return d


def solve(name, scn, N, extra, screen=None):
    t0 = time.perf_counter()
    gr = g.grid_search(scn, N, throw=False)
    grid_times = np.asarray(gr.plan.times) if bool(gr.found) else None
    best, times, n_feasible = slsqp_best(scn, N, slsqp_starts(scn, N, grid_times), screen)
    dt = time.perf_counter() - t0
    grid_fuel = float(gr.best_fuel) if bool(gr.found) else None
    entry = {
        "name": name,
        "N": N,
        "fuel": best if n_feasible else None,
        "times": None if times is None else [float(t) for t in times],
        "n_feasible": n_feasible,
        "n_starts": STARTS,
        "grid_found": bool(gr.found),
        "grid_fuel": grid_fuel,
        "scenario": scenario_json(scn),
        **extra,
    }
    fuel = f"{best:.9f} m/s" if n_feasible else "none feasible"
    grid = f"{grid_fuel:.6f}" if grid_fuel is not None else "-"
    print(f"  {name:>18}  N={N}  {fuel:>18}  feasible {n_feasible:2d}/{STARTS}  grid {grid}  {dt:5.1f} s", flush=True)
    return entry


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--random", type=int, default=RANDOM_CASES, help="random scenarios to keep")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    print(f"named cases ({STARTS} SLSQP starts each):", flush=True)
    named = {}
    for name, (build, N) in NAMED.items():
        named[name] = solve(name, build(), N, {})
        if named[name]["fuel"] is None:
            sys.exit(f"{name}: SLSQP found no exactly feasible plan")
    print(f"random scenarios: sample_scenarios({COUNT}, seed={SEED}), N = {RANDOM_N}:", flush=True)
    rows = sample_scenarios(COUNT, seed=SEED)
    random_cases, skipped = [], []
    for i, row in enumerate(rows):
        if len(random_cases) >= args.random:
            break
        scn = scenario_from_dict(row, validate=False)[0]
        e = solve(row["id"], scn, RANDOM_N, {"row": i, "row_impulses": row["impulses"], "row_data": row}, SCREEN)
        if e["fuel"] is None:
            skipped.append(i)
        else:
            random_cases.append(e)
    if len(random_cases) < args.random:
        sys.exit(f"only {len(random_cases)} of {COUNT} sampled rows feasible; raise COUNT")
    out = {
        "description": (
            "Best exactly-feasible total dv [m/s] of a 50-start scipy SLSQP per scenario "
            "(tests/reference/make_slsqp_reference.py); scenario fields in SI units, "
            "fov = full cone angle [rad], null = no constraint."
        ),
        "settings": {
            "starts": STARTS,
            "maxiter": MAXITER,
            "ftol": FTOL,
            "fov_samples": FOV_SAMPLES,
            "start_seed": START_SEED,
            "screen_starts_random": SCREEN,
            "margins": {"fov_deg": SLSQP_FOV_MARGIN_DEG, "gap_s": SLSQP_GAP_MARGIN_S, "dv": SLSQP_DV_MARGIN},
            "jax": jax.__version__,
            "scipy": __import__("scipy").__version__,
        },
        "named": named,
        "random": {
            "sample_seed": SEED,
            "sample_count": COUNT,
            "N": RANDOM_N,
            "rows": [e["row"] for e in random_cases],
            "skipped_rows": skipped,
            "cases": random_cases,
        },
    }
    Path(args.out).write_text(json.dumps(out, indent=1, allow_nan=False) + "\n")
    print(f"wrote {args.out}: {len(named)} named, {len(random_cases)} random "
          f"({len(skipped)} rows skipped) in {time.perf_counter() - t_start:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
