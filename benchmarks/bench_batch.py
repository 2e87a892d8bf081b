"""Batch planning throughput: scenarios per second and peak memory against batch size.

Usage: python benchmarks/bench_batch.py [--sizes 100,1000,10000] [--method optimize]
                                        [--compare-adam 64]
Samples scenarios with the CLI's sampler, keeps those with N = 6 (one compiled shape), plans
them with plan_batch (the default SolverConfig, as plan() and the CLI) over one XLA host
device per core, as the CLI does, and reports compile time apart from run time.
``--compare-adam K`` also plans the first K rows with ADAM_CONFIG (the first-order pipeline)
and reports its fuel relative to the default's.
Writes benchmarks/results/bench_batch.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

from glideslope_jax._cli import _host_devices

_host_devices()  # before JAX starts its CPU backend: one device per core, as the CLI

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402
from glideslope_jax._batch_cli import sample_scenarios  # noqa: E402
from glideslope_jax._io import scenario_from_dict  # noqa: E402


def _cpu():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="100,1000,10000")
    ap.add_argument("--method", default="optimize", choices=("search", "optimize"))
    ap.add_argument("--chunk", type=int, default=64)
    ap.add_argument("--compare-adam", type=int, default=0, metavar="K")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = [r for r in sample_scenarios(8 * max(sizes), seed=0) if r["impulses"] == 6]
    rows = (rows * (max(sizes) // len(rows) + 1))[: max(sizes)]
    scns = gs.stack_scenarios([scenario_from_dict(r, validate=False)[0] for r in rows])
    take = lambda k: jax.tree_util.tree_map(lambda x: x[:k], scns)  # noqa: E731
    t0 = time.perf_counter()
    gs.plan_batch(take(args.chunk), 6, method=args.method, chunk=args.chunk, progress=False)
    compile_s = time.perf_counter() - t0
    results = []
    print(f"devices: {jax.devices()}")
    print(f"compile + first chunk: {compile_s:.1f} s")
    print(f"{'scenarios':>10} {'time [s]':>10} {'scen/s':>9} {'ms/scen':>9} {'peak RSS [MB]':>14}  statuses")
    for k in sizes:
        t0 = time.perf_counter()
        b = gs.plan_batch(take(k), 6, method=args.method, chunk=args.chunk, progress=False)
        dt = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        counts = {gs.RESULTS(int(s)).name: int(c) for s, c in zip(*np.unique(b.status, return_counts=True))}
        results.append({"scenarios": k, "seconds": dt, "per_second": k / dt, "peak_rss_mb": rss, "status": counts})
        print(f"{k:10d} {dt:10.2f} {k / dt:9.1f} {1000 * dt / k:9.2f} {rss:14.0f}  {counts}")
    quality = None
    if args.compare_adam:
        k = args.compare_adam
        adam = gs.plan_batch(take(k), 6, method=args.method, config=gs.ADAM_CONFIG, chunk=args.chunk, progress=False)
        ref = gs.plan_batch(take(k), 6, method=args.method, chunk=args.chunk, progress=False)
        both = (ref.status == 0) & (adam.status == 0)
        ratio = adam.best.total_dv[both] / ref.best.total_dv[both]
        quality = {"rows": k, "ok_default": int(np.sum(ref.status == 0)), "ok_adam": int(np.sum(adam.status == 0)),
                   "ratio_median": float(np.median(ratio)), "ratio_mean": float(np.mean(ratio)),
                   "ratio_max": float(np.max(ratio)), "ratio_min": float(np.min(ratio))}  # fmt: skip
        print(f"ADAM_CONFIG's fuel over the default's on {k} rows: {quality}")
    out = {
        "benchmark": "bench_batch", "method": args.method, "config": "default", "chunk": args.chunk, "N": 6,
        "compile_s": compile_s, "results": results, "adam_vs_default": quality, "machine": {"cpu": _cpu(), "cores": os.cpu_count(),
        "devices": [str(d) for d in jax.devices()]}, "jax": jax.__version__, "numpy": np.__version__,
        "dtype": "float64",
    }  # fmt: skip
    path = Path(__file__).parent / "results" / "bench_batch.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
