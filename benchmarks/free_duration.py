"""Free duration on Table 1's case 3: the interior-point Newton stage with T a variable too,
beside the fixed-T optimum and the first-order (optax) free-T refinement from the same start.

Usage: python benchmarks/free_duration.py [--bounds 4000 6000] [--weights 0,0.001]
Writes benchmarks/results/free_duration.json (the README's "Free duration" numbers).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import glideslope_jax as gs  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def _timed(fn):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bounds", type=float, nargs=2, default=(4000.0, 6000.0), metavar=("T_MIN", "T_MAX"))
    p.add_argument("--weights", default="0,0.001", help="time weights [m/s per s], comma-separated")
    p.add_argument("--out", default=str(RESULTS_DIR / "free_duration.json"))
    args = p.parse_args()
    bounds = tuple(args.bounds)
    scn = gs.paper_approach()
    fixed = gs.plan(scn, 6, progress=False).optimized.plan
    rows = [
        {"method": "plan() at the paper's T (fixed)", "T_s": float(scn.duration), "fuel_mps": float(fixed.total_dv)}
    ]
    for w in (float(x) for x in args.weights.split(",")):
        # The first call compiles; the second is the run time.
        _, first = _timed(
            lambda w=w: gs.newton_times(scn, fixed.times, duration_bounds=bounds, time_weight=w, throw=False)
        )
        r, run = _timed(
            lambda w=w: gs.newton_times(scn, fixed.times, duration_bounds=bounds, time_weight=w, throw=False)
        )
        T = float(r.plan.times[-1])
        exact = gs.evaluate(scn._replace(duration=jax.numpy.asarray(T)), r.plan.times)
        rows.append({
            "method": "newton_times(duration_bounds=...)", "time_weight": w, "T_s": T,
            "fuel_mps": float(r.plan.total_dv), "objective": float(r.plan.total_dv) + w * T,
            "exact_fuel_mps": float(exact.total_dv), "feasible": bool(exact.feasible),
            "converged": bool(r.converged), "kkt_residual": float(r.kkt_residual), "iterations": int(r.iterations),
            "duration_multipliers_mps_per_s": np.asarray(r.duration_multipliers).tolist(),
            "first_call_s": first, "run_s": run,
        })  # fmt: skip
        print(rows[-1], flush=True)
    adam, run = _timed(
        lambda: gs.optimize_times(scn, fixed.times, starts=4, steps=300, duration_bounds=bounds, time_weight=0.0)
    )
    rows.append({
        "method": "optimize_times(duration_bounds=..., starts=4, steps=300) (optax)", "time_weight": 0.0,
        "T_s": float(adam.plan.times[-1]), "fuel_mps": float(adam.plan.total_dv), "first_call_s": run,
    })  # fmt: skip
    print(rows[-1])
    out = {"benchmark": "free_duration", "scenario": "paper_approach (Table 1 case 3), N = 6", "bounds_s": bounds,
           "rows": rows}  # fmt: skip
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
