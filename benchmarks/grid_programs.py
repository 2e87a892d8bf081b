"""``grid_search``'s three programs one by one: what each costs to compile, and to run with
warm caches and right after the NumPy baseline.

``grid_search`` on one device runs three programs (``glideslope_jax.grid_program``):
the beta root and profile table (``head``), every candidate's sampled verdicts
(``candidates``) and the refinement, choice and best plan (``select``). For the paper's
approach and 90 x 30 grid, N = 6, this prints for each

* its trace, lowering and XLA compile time, and the CPU time of all three (compiled one
  after the other here: ``grid_search``'s first call compiles them side by side);
* its best run time of ``--reps`` calls with warm caches, and of as many calls each made
  right after one call of ``benchmarks/numpy_model.py``'s ``evaluate`` on the same
  candidates (what ``bench_grid.py``'s interleaved rounds do to ``grid_search``), and the
  same for ``grid_search`` itself and for a program that adds 1 to ten numbers (the part
  of the difference that is not the grid's data: the runtime's idle threads waking).

Writes benchmarks/results/grid_programs.json. Run: ``python benchmarks/grid_programs.py``
(about half a minute).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy_model as nm  # noqa: E402

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import programs as gs_programs  # noqa: E402

N_IMPULSES = 6


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "grid_programs.json"))
    args = p.parse_args(argv)

    scn = gs.paper_approach()
    a, n = jnp.asarray(gs.PAPER_A), jnp.asarray(gs.PAPER_N)
    steps = gs_programs.grid_steps(N_IMPULSES, True, 16384, gs.FOV_SAMPLES, gs.device_mesh(gs.grid_devices()))

    # Each program's arguments after scn, from the grids and the outputs before it, as
    # grid_program chains them: none; a, n and the head's table; a, n, the head's outputs
    # and the candidates.
    more = (lambda o: (), lambda o: (a, n, o[0][0]), lambda o: (a, n, o[0], o[1]))
    programs, outs, rows = {}, [], {}
    for f, extra in zip(steps, more):
        x = (scn,) + extra(outs)
        # The options grid_search compiles them with (LLVM's O1 for the head and the choice).
        name = f.__name__.removeprefix("_grid_")
        light = gs_programs.LIGHT_OPTIMISER if name in ("head", "select") else {}
        jitted = jax.jit(f, compiler_options={**gs.COMPILER_OPTIONS, **gs_programs.ONE_MODULE, **light})
        t0, c0 = time.perf_counter(), time.process_time()
        traced = jitted.trace(*x)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        compiled = lowered.compile()
        t3, c3 = time.perf_counter(), time.process_time()
        outs.append(jax.block_until_ready(compiled(*x)))
        programs[name] = (compiled, x)
        rows[name] = {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2, "cpu_s": c3 - c0}

    sc = nm.paper_approach()
    aa, nn = np.meshgrid(gs.PAPER_A, gs.PAPER_N, indexing="ij")
    times_np = nm.logmap_times(aa.ravel(), nn.ravel(), float(scn.duration), N_IMPULSES)
    beta_np = nm.scenario_beta(sc)

    def numpy_call():
        nm.evaluate(
            sc["r0"], sc["v0"], sc["rT"], sc["vT"], sc["n"], times_np, beta_np, steps_per_arc=64, fov_samples=32
        )

    calls = {k: (lambda c=c, x=x: c(*x)) for k, (c, x) in programs.items()}
    calls["grid_search"] = lambda: gs.grid_search(scn, N_IMPULSES, a, n)
    # A program with next to no work or data: what any dispatch pays after the pause.
    tiny, ten = jax.jit(lambda v: v + 1.0), jnp.ones(10)
    calls["x + 1"] = lambda: tiny(ten)
    jax.block_until_ready(calls["grid_search"]())
    for k, call in calls.items():
        warm, cold = np.inf, np.inf
        for _ in range(args.reps):
            jax.block_until_ready(call())
            t = time.perf_counter()
            jax.block_until_ready(call())
            warm = min(warm, time.perf_counter() - t)
            numpy_call()
            t = time.perf_counter()
            jax.block_until_ready(call())
            cold = min(cold, time.perf_counter() - t)
        rows.setdefault(k, {}).update({"warm_run_s": warm, "after_numpy_run_s": cold})

    print(f"{'program':<12} {'trace':>6} {'lower':>6} {'XLA':>6} {'CPU':>6} [s]   {'warm':>6} {'after NumPy':>11} [ms]")
    for k, r in rows.items():
        comp = (
            f"{r['trace_s']:6.2f} {r['lower_s']:6.2f} {r['compile_s']:6.2f} {r['cpu_s']:6.2f}"
            if "cpu_s" in r
            else " " * 27
        )
        print(f"{k:<12} {comp}       {r['warm_run_s'] * 1e3:6.3f} {r['after_numpy_run_s'] * 1e3:11.3f}")
    out = {"benchmark": "grid_programs", "reps": args.reps, "cores": len(jax.devices()), "programs": rows}
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
