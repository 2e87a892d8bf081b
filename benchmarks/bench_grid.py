"""Grid evaluation throughput: log-mapping candidates per second, JAX against vectorised NumPy.

The same candidates (the paper's (a, n) grid, and a 4x finer one) are evaluated four ways,
in one process, with the CPU split into one XLA host device per core as the CLI does:

* ``jax grid``: ``glideslope_jax.grid_search``, what a user calls: the beta root, one profile
  table, every candidate with its exact continuous field-of-view maximum, the feasibility
  mask, the argmin and the best plan; on its default devices (one, for CPU host devices:
  ``grid_devices``) and again with the candidates split over every host device;
* ``jax vmap``: ``jax.jit(jax.vmap(evaluate_on_table), compiler_options=COMPILER_OPTIONS)``
  (the library's XLA options, as its own programs) over the candidates' firing times on one
  shared profile table (impulses, fuel, field of view, verdict); also timed with XLA's
  default options (plain ``jax.jit``), to show what COMPILER_OPTIONS buys;
* ``jax candidates``: ``glideslope_jax.evaluate_candidates`` on the same times and table (the
  same functions, the field-of-view search run once on every candidate's arcs as flat arrays);
* ``numpy``: ``benchmarks/numpy_model.py``'s vectorised ``evaluate`` on the same times, at its
  own settings (64 RK4 steps and 32 field-of-view samples per arc, no refinement) and at the
  RK4 step count it needs for 1e-9 relative fuel.

Compile time is kept apart (the first call); run times are the best of several rounds, each
calling every method once in turn (so a drift in the machine's speed slows all alike), with
``block_until_ready``. Run: ``python benchmarks/bench_grid.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import sys
import time
from pathlib import Path

from glideslope_jax import split_host_devices

split_host_devices()  # before JAX starts its CPU backend: one device per core, as the CLI

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy_model as nm  # noqa: E402

import glideslope_jax as gs  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"
N_IMPULSES = 6
PAPER_A = np.round(np.arange(11, 101) / 10.0, 10)
PAPER_N = np.round(np.arange(1, 31) / 10.0, 10)


def machine_info() -> dict:
    """CPU model, cores, devices, versions and load: what a timing needs to be read."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import scipy

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_avg_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "jax_devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
        "jaxlib": getattr(__import__("jaxlib"), "__version__", "?"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def best_of(fn, repeats):
    """Best wall time [s] of ``repeats`` calls (results blocked on), and the last result."""
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best, out


def best_of_interleaved(fns, repeats):
    """{name: (best wall time [s], last result)} of ``repeats`` rounds that call every
    function once each, in turn: a machine whose speed drifts over seconds then slows every
    method alike, and their ratios hold."""
    best = {k: (np.inf, None) for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            out = jax.block_until_ready(fn())
            best[k] = (min(best[k][0], time.perf_counter() - t), out)
    return best


def timed_first(fn):
    t, c = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t, time.process_time() - c, out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--numpy-steps", type=int, default=64, help="the NumPy baseline's RK4 steps per arc")
    p.add_argument("--numpy-fov-samples", type=int, default=32)
    p.add_argument("--refine", type=int, nargs="+", default=[1, 2], help="grid refinements: 1 = the paper's grid")
    p.add_argument("--out", default=str(RESULTS_DIR / "bench_grid.json"))
    args = p.parse_args(argv)
    spa, fs = args.numpy_steps, args.numpy_fov_samples

    scn = gs.paper_approach()
    beta = gs.scenario_beta(scn)
    T = float(scn.duration)
    sc = nm.paper_approach()
    beta_np = nm.scenario_beta(sc)

    def vmapped_fn(scn, beta, times):
        # What a grid needs of each candidate (and what the NumPy model returns): impulse sizes,
        # fuel, the field-of-view maximum and the constraint verdict.
        table = gs.plan_table(scn, beta, scn.duration)
        p = jax.vmap(lambda t: gs.evaluate_on_table(scn, t, table, False, gs.FOV_SAMPLES)[0])(times)
        return {"dv_norm": p.dv_norm, "total_dv": p.total_dv, "max_fov_deg": p.max_fov_deg, "feasible": p.feasible}

    vmapped = jax.jit(vmapped_fn, compiler_options=gs.COMPILER_OPTIONS)

    def candidates_fn(scn, beta, times):
        # The same, through evaluate_candidates: the field-of-view search on the flat arcs.
        table = gs.plan_table(scn, beta, scn.duration)
        p = gs.evaluate_candidates(scn, times, table, gs.FOV_SAMPLES)[0]
        return {"dv_norm": p.dv_norm, "total_dv": p.total_dv, "max_fov_deg": p.max_fov_deg, "feasible": p.feasible}

    candidates = jax.jit(candidates_fn, compiler_options=gs.COMPILER_OPTIONS)
    # The same program with XLA's default CPU options, for the README's note on COMPILER_OPTIONS.
    vmapped_default = jax.jit(vmapped_fn)

    def np_eval(times_np, steps):
        return nm.evaluate(sc["r0"], sc["v0"], sc["rT"], sc["vT"], sc["n"], times_np, beta_np,
                           steps_per_arc=steps, fov_samples=fs)  # fmt: skip

    rows = []
    for k in args.refine:
        a = np.round(np.linspace(PAPER_A[0], PAPER_A[-1], k * (PAPER_A.size - 1) + 1), 10)
        n = np.round(np.linspace(PAPER_N[0], PAPER_N[-1], k * (PAPER_N.size - 1) + 1), 10)
        aa, nn = np.meshgrid(a, n, indexing="ij")
        C = aa.size
        times_np = nm.logmap_times(aa.ravel(), nn.ravel(), T, N_IMPULSES)
        times_j = jnp.asarray(times_np)
        a_j, n_j = jnp.asarray(a), jnp.asarray(n)
        print(f"\n{a.size} x {n.size} = {C} candidates on {len(jax.devices())} devices", flush=True)

        grid_fn = functools.partial(gs.grid_search, scn, N_IMPULSES, a_j, n_j)
        vmap_fn = functools.partial(vmapped, scn, beta, times_j)
        np_fn = functools.partial(np_eval, times_np, spa)

        # The same search with its candidates split over every host device (grid_search's
        # default on a CPU is one device, whose program already uses every core).
        split_fn = functools.partial(gs.grid_search, scn, N_IMPULSES, a_j, n_j, devices=jax.devices())
        c_grid, cpu_grid, g = timed_first(grid_fn)
        timed_first(split_fn)
        c_vmap, cpu_vmap, _ = timed_first(vmap_fn)
        cand_fn = functools.partial(candidates, scn, beta, times_j)
        c_cand, _, _ = timed_first(cand_fn)
        vmap_default_fn = functools.partial(vmapped_default, scn, beta, times_j)
        c_vdef, _, _ = timed_first(vmap_default_fn)
        np_fn()  # NumPy's first call too, so no method's first round is its warm-up
        timed = best_of_interleaved(
            {
                "grid": grid_fn,
                "split": split_fn,
                "vmap": vmap_fn,
                "cand": cand_fn,
                "vdef": vmap_default_fn,
                "np": np_fn,
            },
            args.repeats,
        )
        (t_grid, g), (t_split, g_split), (t_vmap, pv) = timed["grid"], timed["split"], timed["vmap"]
        (t_cand, pc), (t_vdef, p_vdef), (t_np, r_np) = timed["cand"], timed["vdef"], timed["np"]
        fuel_j = np.asarray(pv["total_dv"])
        rel = lambda f, ref=fuel_j: float(np.max(np.abs(f - ref) / ref))  # noqa: E731
        # The step count NumPy's RK4 needs for 1e-9 relative fuel (against the exact kernel).
        steps_exact, rel_exact = spa, rel(r_np["total_dv"])
        while rel_exact > 1e-9 and steps_exact < 4096:
            steps_exact *= 2
            rel_exact = rel(np_eval(times_np, steps_exact)["total_dv"])
        t_np_exact, _ = best_of(functools.partial(np_eval, times_np, steps_exact), max(2, args.repeats // 2))

        dfov = np.asarray(pv["max_fov_deg"]) - r_np["max_fov_deg"]
        grid_vs_vmap = float(np.nanmax(np.abs(np.asarray(g.fuel).ravel() - fuel_j)))
        row = {
            "grid": f"{a.size}x{n.size}",
            "candidates": C,
            "devices": len(jax.devices()),
            "fov_samples": gs.FOV_SAMPLES,
            "profile_nodes": gs.PROFILE_NODES,
            "numpy_steps_per_arc": spa,
            "numpy_fov_samples": fs,
            "jax_grid_compile_s": c_grid,
            "jax_grid_compile_cpu_s": cpu_grid,
            "jax_grid_run_s": t_grid,
            "jax_vmap_compile_s": c_vmap,
            "jax_vmap_compile_cpu_s": cpu_vmap,
            "jax_vmap_run_s": t_vmap,
            "numpy_run_s": t_np,
            "jax_grid_cands_per_s": C / t_grid,
            "jax_grid_devices": len(gs.grid_devices()),
            "jax_grid_split_cands_per_s": C / t_split,
            "jax_grid_split_fuel_bitwise_equal": bool(np.array_equal(np.asarray(g.fuel), np.asarray(g_split.fuel))),
            "jax_vmap_cands_per_s": C / t_vmap,
            "jax_candidates_compile_s": c_cand,
            "jax_candidates_cands_per_s": C / t_cand,
            "jax_candidates_fuel_bitwise_equal_vmap": bool(np.array_equal(np.asarray(pc["total_dv"]), fuel_j)),
            "jax_vmap_xla_default_compile_s": c_vdef,
            "jax_vmap_xla_default_cands_per_s": C / t_vdef,
            "jax_vmap_xla_default_max_abs_fuel_diff_mps": float(
                np.max(np.abs(np.asarray(p_vdef["total_dv"]) - fuel_j))
            ),
            "numpy_cands_per_s": C / t_np,
            "speedup_grid_vs_numpy": t_np / t_grid,
            "speedup_vmap_vs_numpy": t_np / t_vmap,
            "numpy_rel_fuel_err": rel(r_np["total_dv"]),
            "numpy_exact_steps_per_arc": steps_exact,
            "numpy_exact_rel_fuel_err": rel_exact,
            "numpy_exact_run_s": t_np_exact,
            "numpy_exact_cands_per_s": C / t_np_exact,
            "speedup_grid_vs_numpy_exact": t_np_exact / t_grid,
            "fov_refined_minus_sampled_deg": {"min": float(np.min(dfov)), "max": float(np.max(dfov))},
            "max_abs_fuel_diff_grid_vs_vmap_mps": grid_vs_vmap,
            "grid_best": {"a": float(g.best_a), "n": float(g.best_n), "fuel_mps": float(g.best_fuel)},
        }
        rows.append(row)
        print(f"  compile (first call): jax grid {c_grid:.2f} s ({cpu_grid:.2f} s CPU), "
              f"jax vmap {c_vmap:.2f} s ({cpu_vmap:.2f} s CPU)")  # fmt: skip
        print(f"  {'method':<28} {'run [s]':>10} {'cand/s':>12} {'vs numpy':>9}")
        for name, t in (("jax grid_search", t_grid), ("  same, split over devices", t_split),
                        ("jax jit+vmap evaluate", t_vmap), ("jax jit evaluate_candidates", t_cand),
                        ("  same, XLA default options", t_vdef),
                        (f"numpy, {spa} RK4 steps", t_np), (f"numpy, {steps_exact} RK4 steps", t_np_exact)):  # fmt: skip
            print(f"  {name:<28} {t:10.4f} {C / t:12.0f} {t_np / t:8.2f}x")
        print(f"  numpy relative fuel error: {row['numpy_rel_fuel_err']:.1e} at {spa} steps, {rel_exact:.1e} at "
              f"{steps_exact}; refined - sampled FOV max in [{np.min(dfov):.2e}, {np.max(dfov):.2e}] deg; "
              f"grid best a = {float(g.best_a):.3f}, n = {float(g.best_n):.3f}, {float(g.best_fuel):.6f} m/s")  # fmt: skip

    out = {
        "benchmark": "grid",
        "description": "log-mapping grid evaluation throughput on the paper approach case, N = 6",
        "dtype": "float64",
        "repeats": args.repeats,
        "machine": machine_info(),
        "rows": rows,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
