"""Open- vs closed-loop terminal error of the paper's approach on the exact (nonlinear) truth.

Part 1, no errors: the paper's log-map plan (Table 1, a = 8.6, n = 1.3) is planned with CW;
flown open loop on the exact two-body relative motion it misses rT by the CW model's error,
flown closed loop (each burn re-targeted by CW from the current state) it misses by what the
last arc alone accumulates.
Part 2: a Monte Carlo of both loops with glideslope_jax.DEFAULT_ERRORS, with its
wall time (first call, compilation included, and a second, warm call).

    python benchmarks/closed_loop_terminal_error.py [--out benchmarks/results/closed_loop.json]
        [--runs 10000] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import (  # noqa: E402
    DEFAULT_ERRORS,
    format_summary,
    monte_carlo,
    simulate_closed_loop,
    simulate_open_loop,
)


def zero_error_runs(scn, plan):
    out = {}
    for truth in ("nonlinear", "cw"):
        for name, sim in (("open_loop", simulate_open_loop), ("closed_loop", simulate_closed_loop)):
            r = sim(scn, plan, truth=truth)
            out[f"{truth}/{name}"] = {
                "pos_error_m": np.asarray(r.pos_error).tolist(),
                "pos_error_norm_m": float(np.linalg.norm(r.pos_error)),
                "vel_error_mps": np.asarray(r.vel_error).tolist(),
                "vel_error_norm_mps": float(np.linalg.norm(r.vel_error)),
                "fuel_mps": float(r.fuel),
                "max_fov_deg": float(r.max_fov_deg),
            }
    # Integration error of the truth itself: halve the RK4 step.
    a = simulate_open_loop(scn, plan, truth="nonlinear", steps_per_arc=256)
    b = simulate_open_loop(scn, plan, truth="nonlinear", steps_per_arc=512)
    out["rk4_step_halving_change_m"] = float(np.max(np.abs(np.asarray(a.r_final - b.r_final))))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "closed_loop.json"))
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    scn = gs.paper_approach()
    times = gs.logmap_times(scn.duration, 6, 8.6, 1.3)
    plan = gs.evaluate(scn, times)
    print(f"paper approach, log-map plan a = 8.6, n = 1.3: nominal fuel {float(plan.total_dv):.4f} m/s")

    z = zero_error_runs(scn, plan)
    print("no navigation or burn errors (terminal error at the last burn):")
    for truth in ("nonlinear", "cw"):
        for name in ("open_loop", "closed_loop"):
            d = z[f"{truth}/{name}"]
            pe = ", ".join(f"{x:.4g}" for x in d["pos_error_m"])
            print(
                f"  {truth:9s} truth, {name.replace('_', ' '):11s}: |dr| = {d['pos_error_norm_m']:.4g} m "
                f"([{pe}] m), |dv| = {d['vel_error_norm_mps']:.3g} m/s, fuel {d['fuel_mps']:.4f} m/s"
            )
    print(f"  RK4 step halving moves the open-loop end point by {z['rk4_step_halving_change_m']:.2e} m")

    t0 = time.perf_counter()
    res = monte_carlo(scn, plan, DEFAULT_ERRORS, args.seed, args.runs, truth="nonlinear")
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = monte_carlo(scn, plan, DEFAULT_ERRORS, args.seed, args.runs, truth="nonlinear")
    warm = time.perf_counter() - t0
    print()
    print(format_summary(res))
    print(f"wall time: {cold:.2f} s first call (compilation included), {warm:.2f} s warm")

    device = jax.devices()[0]
    result = {
        "scenario": "paper_approach, log-map a = 8.6, n = 1.3 (Table 1)",
        "nominal_fuel_mps": float(plan.total_dv),
        "nominal_max_fov_deg": float(plan.max_fov_deg),
        "zero_errors": z,
        "monte_carlo": res.summary(),
        "wall_time_first_call_s": cold,
        "wall_time_warm_s": warm,
        "machine": {
            "device": f"{device.platform}:{device.device_kind}",
            "cpu_count": os.cpu_count(),
            # Wall times are only comparable at a similar load (1-minute average at the end).
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(),
            "jax": jax.__version__,
        },
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
