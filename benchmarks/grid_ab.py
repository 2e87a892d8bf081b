"""``grid_search``'s run time (after its first call) now against an earlier commit, in one
process, interleaved.

The machine's speed drifts by tens of percent between minutes, so this extracts the earlier
commit's package (``git archive REV glideslope_jax``, as ``bench_batch_ab.py`` does) and
times both on the paper's approach, N = 6, the paper's 90 x 30 grid and the 4x finer one of
``bench_grid.py``, one JAX device as a library user gets: ``--reps`` rounds, each the best
of 20 calls of old, then of new. Prints the best candidates/s of each and whether the fuel
grids are the same bit for bit (else their largest relative difference), then the profile
table alone (``plan_table`` on the paper approach, jitted: its time old against new and how
far apart the two tables' sigma are); writes benchmarks/results/grid_ab.json.

Run: ``python benchmarks/grid_ab.py --rev b6762aa [--reps 5]`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from bench_batch_ab import old_package


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the earlier commit")
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    old_rev = old_package(args.rev, Path(tempfile.mkdtemp()))
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import glideslope_jax_old as old

    import glideslope_jax as new

    out = {"benchmark": "grid_ab", "old": old_rev, "reps": args.reps, "grids": []}
    for refine in (1, 2):
        # bench_grid.py's grids: the paper's, then its spacing halved.
        a = np.round(np.linspace(new.PAPER_A[0], new.PAPER_A[-1], refine * (new.PAPER_A.size - 1) + 1), 10)
        n = np.round(np.linspace(new.PAPER_N[0], new.PAPER_N[-1], refine * (new.PAPER_N.size - 1) + 1), 10)
        runs = {"old": old, "new": new}
        res = {k: gs.grid_search(gs.paper_approach(), 6, a, n) for k, gs in runs.items()}
        best = {k: np.inf for k in runs}
        for _ in range(args.reps):
            for k, gs in runs.items():
                scn = gs.paper_approach()
                for _ in range(20):
                    t0 = time.perf_counter()
                    jax.block_until_ready(gs.grid_search(scn, 6, a, n).best_fuel)
                    best[k] = min(best[k], time.perf_counter() - t0)
        C = a.size * n.size
        f_old, f_new = (np.asarray(res[k].fuel) for k in ("old", "new"))
        same = bool(np.array_equal(f_old, f_new))
        fin = np.isfinite(f_old) & np.isfinite(f_new)
        rel = float(np.max(np.abs(f_new[fin] - f_old[fin]) / f_old[fin]))
        row = {"grid": f"{a.size}x{n.size}", "candidates": C, "best_run_s": best,
               "cands_per_s": {k: C / v for k, v in best.items()}, "fuel_bitwise_equal": same,
               "fuel_max_rel_diff": rel, "best_fuel": {k: float(r.best_fuel) for k, r in res.items()}}  # fmt: skip
        out["grids"].append(row)
        print(f"{row['grid']}: {args.rev} {C / best['old']:,.0f} cand/s, this checkout {C / best['new']:,.0f} cand/s;"
              f" fuel grids bit for bit: {same} (largest relative difference {rel:.1e})", flush=True)  # fmt: skip
    out["table"] = _table_ab(jax, np, old, new, args.reps)
    t = out["table"]
    print(f"profile table (paper approach, {t['nodes']} steps): {args.rev} {t['best_s']['old'] * 1e3:.3f} ms, "
          f"this checkout {t['best_s']['new'] * 1e3:.3f} ms; sigma apart by at most {t['max_abs_sigma_diff']:.1e}")  # fmt: skip
    path = Path(__file__).parent / "results" / "grid_ab.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


def _table_ab(jax, np, old, new, reps):
    """The profile table of the paper approach (its beta root and duration), jitted with the
    library's XLA options, timed old against new (best of 50 calls a round, interleaved), and
    how far apart the two tables' sigma are at 2,000 times over [0, T]."""
    runs = {"old": old, "new": new}
    fns, args, sig = {}, {}, {}
    for k, gs in runs.items():
        scn = gs.paper_approach()
        beta = gs.scenario_beta(scn)
        fns[k] = jax.jit(lambda s, b, gs=gs: gs.plan_table(s, b, s.duration), compiler_options=gs.COMPILER_OPTIONS)
        args[k] = (scn, beta)
        q = np.linspace(0.0, float(scn.duration), 2000)
        sig[k] = np.asarray(gs.sigma_at(fns[k](*args[k]), q))
    best = {k: np.inf for k in runs}
    for _ in range(reps):
        for k, f in fns.items():
            for _ in range(50):
                t0 = time.perf_counter()
                jax.block_until_ready(f(*args[k]))
                best[k] = min(best[k], time.perf_counter() - t0)
    nodes = int(fns["new"](*args["new"]).t.shape[0] - 1)
    return {"nodes": nodes, "best_s": best, "max_abs_sigma_diff": float(np.max(np.abs(sig["new"] - sig["old"])))}


if __name__ == "__main__":
    main()
