"""Table 1 case 3 (optimised firing times): time to reach 17.62 m/s or better, feasibly.

* ours: ``glideslope_jax.plan(paper_approach(), 6)`` itself, every stage in the default
  configuration (a 12 x 9 log-mapping grid, then the interior-point Newton stage on the
  times from its best candidates), as a user calls it. Compile time (its first call) is
  reported apart; run times are the best of several repeats.
* scipy ``differential_evolution`` on the NumPy model (``benchmarks/numpy_model.py``), the
  whole population evaluated in one vectorised call, the constraints handled by DE's
  feasibility rules (the three margins of ``numpy_model.fuel_and_constraints``); it stops as
  soon as its best member is feasible at the tight target, or at its time budget.
* scipy SLSQP from many random feasible-gap starts, on ``numpy_model.objective_interior`` and
  ``numpy_model.slsqp_constraints``; the clock runs over the starts until one reaches the
  target, or the budget ends.

The NumPy model samples the field of view (64 points per arc); every final answer is checked
again with the library's exact evaluation (continuous field-of-view maximum), which is the
verdict reported. Run: ``python benchmarks/bench_case3.py`` (about 2-3 minutes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from scipy import optimize  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy_model as nm  # noqa: E402
from bench_grid import RESULTS_DIR, machine_info  # noqa: E402

import glideslope_jax as gs  # noqa: E402

TARGET = 17.62
TIGHT = 17.6165
"""A second, tighter target (issue #11's bar for plan(); DE keeps running for it)."""
PAPER = 17.635


def exact_check(scn, interior):
    """The library's exact verdict on interior times: fuel [m/s], max FOV [deg], feasible."""
    T = float(scn.duration)
    times = np.concatenate([[0.0], np.sort(np.asarray(interior, float)), [T]])
    if not np.all(np.diff(times) > 0):
        return {"fuel_mps": float("nan"), "max_fov_deg": float("nan"), "feasible": False, "times_s": times.tolist()}
    p = gs.evaluate(scn, times, throw=False)
    return {
        "fuel_mps": float(p.total_dv),
        "max_fov_deg": float(p.max_fov_deg),
        "min_gap_s": float(p.min_gap),
        "largest_dv_mps": float(p.largest_dv),
        "feasible": bool(p.feasible),
        "times_s": [float(t) for t in p.times],
    }


def run_ours(scn, repeats):
    def fn():
        return gs.plan(scn, 6)

    t, c = time.perf_counter(), time.process_time()
    r = jax.block_until_ready(fn())
    compile_s, compile_cpu = time.perf_counter() - t, time.process_time() - c
    run = min(_wall(fn) for _ in range(repeats))
    chk = exact_check(scn, np.asarray(r.best.times)[1:-1])
    opt = r.optimized
    return {
        "method": "ours: glideslope_jax.plan(paper_approach(), 6), default configuration",
        "stage": gs.STAGES[int(r.stage)],
        "grid_best": {"a": float(r.grid.best_a), "n": float(r.grid.best_n), "fuel_mps": float(r.grid.best_fuel)},
        "newton_iterations": int(opt.iterations),
        "kkt_residual": float(opt.kkt_residual),
        "fov_multiplier_mps_per_deg": float(np.sum(opt.multipliers.fov)),
        "plan_compile_s": compile_s,
        "plan_compile_cpu_s": compile_cpu,
        "plan_run_s": run,
        "time_to_target_s": run if chk["feasible"] and chk["fuel_mps"] <= TARGET else None,
        "time_to_tight_target_s": run if chk["feasible"] and chk["fuel_mps"] <= TIGHT else None,
        "model_evaluations": None,
        "reached": bool(chk["feasible"] and chk["fuel_mps"] <= TARGET),
        "exact": chk,
    }


def _wall(fn):
    t = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t


class _Cached:
    """Vectorised NumPy evaluations, cached per candidate, so that DE's objective and its
    constraints (called on the same population, or on its feasible part) share them."""

    def __init__(self, sc):
        self.sc, self.cache, self.evals = sc, {}, 0

    def __call__(self, x):  # x (4,) or (4, S) interior times -> fuel (S,), margins (3, S)
        x = np.asarray(x, float).T.reshape(-1, 4)  # (S, 4)
        if len(x) == 0:
            return np.zeros(0), np.zeros((3, 0))
        keys = [row.tobytes() for row in x]
        todo = [i for i, k in enumerate(keys) if k not in self.cache]
        if todo:
            T = float(self.sc["T"])
            xs = x[todo]
            times = np.concatenate([np.zeros((len(xs), 1)), xs, np.full((len(xs), 1), T)], axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                res = nm.evaluate_scenario(self.sc, times, steps_per_arc=64, fov_samples=64)
            g = np.stack(
                [
                    res["min_gap"] - self.sc["min_gap"],
                    0.5 * self.sc["fov_deg"] - res["max_fov_deg"],
                    self.sc["max_dv"] - res["largest_dv"],
                ]
            )  # the margins of numpy_model.fuel_and_constraints
            fuel = np.where(np.isfinite(res["total_dv"]), res["total_dv"], 1e6)
            if len(self.cache) > 20000:
                self.cache.clear()
            for j, i in enumerate(todo):
                self.cache[keys[i]] = (fuel[j], g[:, j])
            self.evals += len(xs)
        vals = [self.cache[k] for k in keys]
        return np.array([v[0] for v in vals]), np.stack([v[1] for v in vals], axis=1)


def run_de(scn, sc, budget, seed):
    model = _Cached(sc)
    T = float(sc["T"])
    bounds = [(100.0, T - 100.0)] * 4
    # The vectorised objective must agree with numpy_model.objective_interior on one point.
    x_chk = np.asarray(gs.TABLE1["optimized"]["times"][1:-1])
    assert abs(model(x_chk[:, None])[0][0] - nm.objective_interior(x_chk, sc)) < 1e-9
    model.evals = 0
    cons = optimize.NonlinearConstraint(lambda x: model(x)[1], 0.0, np.inf)
    state = {"t_hit": None, "t_tight": None, "x_hit": None, "gens": 0}
    t0 = time.perf_counter()

    def callback(intermediate_result):
        state["gens"] += 1
        x = intermediate_result.x
        fuel, g = model(x[:, None])
        ok = bool(np.all(g >= 0))
        if ok and fuel[0] <= TARGET and state["t_hit"] is None:
            state["t_hit"], state["x_hit"] = time.perf_counter() - t0, x.copy()
        if ok and fuel[0] <= TIGHT:
            state["t_tight"] = time.perf_counter() - t0
            return True
        return time.perf_counter() - t0 > budget

    res = optimize.differential_evolution(
        lambda x: model(x)[0], bounds, constraints=cons, vectorized=True, updating="deferred", popsize=15,
        maxiter=100000, tol=0.0, atol=0.0, polish=False, rng=seed, callback=callback,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    chk = exact_check(scn, res.x)
    hit = exact_check(scn, state["x_hit"]) if state["x_hit"] is not None else None
    fuel_np, g_np = model(res.x[:, None])
    reached = bool(hit is not None and hit["feasible"] and hit["fuel_mps"] <= TARGET)
    tight = bool(state["t_tight"] is not None and chk["feasible"] and chk["fuel_mps"] <= TIGHT)
    return {
        "seed": seed,
        "wall_s": wall,
        "generations": state["gens"],
        "model_evaluations": model.evals,
        "time_to_sampled_target_s": state["t_hit"],
        "time_to_target_s": state["t_hit"] if reached else None,
        "time_to_tight_target_s": state["t_tight"] if tight else None,
        "sampled": {"fuel_mps": float(fuel_np[0]), "feasible": bool(np.all(g_np >= 0))},
        "reached": reached,
        "exact_at_target": hit,
        "exact": chk,
    }


def run_de_seeds(scn, sc, budget, seeds):
    runs = [run_de(scn, sc, budget, s) for s in seeds]
    hits = [r["time_to_target_s"] for r in runs if r["reached"]]
    tight = [r["time_to_tight_target_s"] for r in runs if r["time_to_tight_target_s"] is not None]
    best = min(runs, key=lambda r: r["exact"]["fuel_mps"] if r["exact"]["feasible"] else np.inf)
    return {
        "method": f"scipy differential_evolution (vectorised NumPy model, feasibility rules), {len(runs)} seeds",
        "budget_s": budget,
        "wall_s": float(np.median([r["wall_s"] for r in runs])),
        "seeds_reached": len(hits),
        "time_to_target_s": float(np.median(hits)) if len(hits) == len(runs) else None,
        "time_to_target_each_s": [r["time_to_target_s"] for r in runs],
        "time_to_tight_target_s": float(np.median(tight)) if len(tight) == len(runs) else None,
        "time_to_tight_target_each_s": [r["time_to_tight_target_s"] for r in runs],
        "model_evaluations": int(np.median([r["model_evaluations"] for r in runs])),
        "generations": int(np.median([r["generations"] for r in runs])),
        "reached": len(hits) == len(runs),
        "exact": best["exact"],
        "per_seed": runs,
    }


def run_slsqp(scn, sc, budget, seed, max_starts):
    rng = np.random.default_rng(seed)
    T, tau = float(sc["T"]), float(sc["min_gap"])
    cons = nm.slsqp_constraints(sc)
    fun = lambda x: nm.objective_interior(x, sc)  # noqa: E731
    t0 = time.perf_counter()
    starts, t_hit, best, evals = [], None, None, 0
    for k in range(max_starts):
        if time.perf_counter() - t0 > budget:
            break
        w = rng.dirichlet(np.ones(5))  # slack fractions: gaps tau + (T - 5 tau) w, all >= tau
        x0 = np.cumsum(tau + (T - 5 * tau) * w)[:-1]
        with np.errstate(invalid="ignore", divide="ignore"):
            r = optimize.minimize(fun, x0, method="SLSQP", constraints=cons,
                                  options={"maxiter": 200, "ftol": 1e-10, "eps": 1e-4})  # fmt: skip
        # Each SLSQP iteration evaluates the objective and both sampled constraints, each a
        # full model evaluation (finite-difference gradients included); nfev counts the objective.
        evals += 3 * r.nfev
        fuel, g = nm.fuel_and_constraints(r.x, sc)
        ok = bool(np.all(g >= -1e-9))
        starts.append({"start": k, "fuel_mps": fuel, "sampled_feasible": ok, "success": bool(r.success),
                       "nit": int(r.nit), "t_s": time.perf_counter() - t0})  # fmt: skip
        if ok and (best is None or fuel < best[0]):
            best = (fuel, r.x.copy())
        if ok and fuel <= TARGET and t_hit is None:
            # A NumPy-only user would stop here: the sampled model says the target is met.
            t_hit = time.perf_counter() - t0
            break
    wall = time.perf_counter() - t0
    chk = exact_check(scn, best[1]) if best is not None else None
    reached = bool(t_hit is not None and chk is not None and chk["feasible"] and chk["fuel_mps"] <= TARGET)
    return {
        "method": "scipy SLSQP from random starts (NumPy model, sampled FOV, finite-difference gradients)",
        "budget_s": budget,
        "wall_s": wall,
        "starts_run": len(starts),
        "starts_sampled_feasible": int(sum(s["sampled_feasible"] for s in starts)),
        "best_sampled_fuel_mps": None if best is None else best[0],
        "model_evaluations": evals,
        "time_to_sampled_target_s": t_hit,
        "time_to_target_s": t_hit if reached else None,
        "reached": reached,
        "exact": chk,
        "per_start": starts,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--budget", type=float, default=30.0, help="time budget of each scipy method [s]")
    p.add_argument("--max-starts", type=int, default=200, help="most SLSQP starts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--de-seeds", type=int, default=3, help="DE runs (seeds seed, seed+1, ...)")
    p.add_argument("--out", default=str(RESULTS_DIR / "bench_case3.json"))
    args = p.parse_args(argv)

    scn = gs.paper_approach()
    sc = nm.paper_approach()
    print(f"Table 1 case 3: reach {TARGET} m/s or better (paper's GA: {PAPER} m/s), FOV <= 20 deg, gaps >= 100 s",
          flush=True)  # fmt: skip
    ours = run_ours(scn, args.repeats)
    print(f"  ours done: {ours['exact']['fuel_mps']:.6f} m/s", flush=True)
    de = run_de_seeds(scn, sc, args.budget, [args.seed + k for k in range(args.de_seeds)])
    print(f"  DE done: {de['exact']['fuel_mps']:.6f} m/s", flush=True)
    sq = run_slsqp(scn, sc, args.budget, args.seed, args.max_starts)
    print("  SLSQP done", flush=True)

    print(f"\n{'method':<52} {'to 17.62 [s]':>13} {'to 17.6165 [s]':>14} {'final fuel [m/s]':>16} "
          f"{'exact FOV [deg]':>15} {'feasible':>8}")  # fmt: skip
    for r in (ours, de, sq):
        ex = r["exact"] or {}
        tt = r["time_to_target_s"]
        if tt is not None:
            tts = f"{tt:.3f}"
        elif r.get("time_to_sampled_target_s") is not None:
            tts = f"no ({r['time_to_sampled_target_s']:.0f} s*)"
        else:
            tts = f"not in {r.get('wall_s', 0):.0f} s"
        t2 = r.get("time_to_tight_target_s")
        t2s = f"{t2:.3f}" if t2 is not None else "no"
        print(f"{r['method'][:52]:<52} {tts:>13} {t2s:>14} {ex.get('fuel_mps', float('nan')):16.6f} "
              f"{ex.get('max_fov_deg', float('nan')):15.4f} {str(ex.get('feasible')):>8}")  # fmt: skip
    print("  (* the sampled NumPy model said feasible at the target; the exact check says the FOV is exceeded)")
    print(f"\nours: plan() first call (compile) {ours['plan_compile_s']:.1f} s ({ours['plan_compile_cpu_s']:.1f} s CPU), "
          f"then {1e3 * ours['plan_run_s']:.1f} ms a call; {ours['newton_iterations']} Newton steps, KKT residual "
          f"{ours['kkt_residual']:.1e}; the FOV cone costs {ours['fov_multiplier_mps_per_deg']:.4f} m/s per deg")  # fmt: skip
    if de["time_to_target_s"] is not None and ours["time_to_tight_target_s"] is not None:
        print(f"speed-up over DE: {de['time_to_target_s'] / ours['time_to_tight_target_s']:.0f}x (DE to {TARGET}, "
              f"ours to {TIGHT} m/s)")  # fmt: skip
    each = ", ".join("-" if t is None else f"{t:.2f}" for t in de["time_to_target_each_s"])
    print(f"DE: median {de['generations']} generations, {de['model_evaluations']} model evaluations; time to target "
          f"per seed [s]: {each}; "
          f"SLSQP: {sq['starts_run']} starts ({sq['starts_sampled_feasible']} feasible), "
          f"{sq['model_evaluations']} model evaluations, {sq['wall_s']:.1f} s")  # fmt: skip

    out = {
        "benchmark": "case3",
        "description": f"Table 1 case 3: time to a feasible plan of {TARGET} m/s or better",
        "target_mps": TARGET,
        "tight_target_mps": TIGHT,
        "paper_mps": PAPER,
        "dtype": "float64",
        "machine": machine_info(),
        "rows": [ours, de, sq],
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
