"""Batch planning throughput: scenarios per second and peak memory against batch size.

Usage: python benchmarks/bench_batch.py [--sizes 100,1000,10000] [--method optimize]
                                        [--compare-adam 64]
       python benchmarks/bench_batch.py --stream 1000,10000,100000 [--method search]
Samples scenarios with the CLI's sampler, keeps those with N = 6 (one compiled shape), plans
them with plan_batch (the default SolverConfig, as plan() and the CLI) over one XLA host
device per core, as the CLI does, and reports compile time apart from run time.
``--compare-adam K`` also plans the first K rows with ADAM_CONFIG (the first-order pipeline)
and reports its fuel relative to the default's.
Writes benchmarks/results/bench_batch.json.

``--stream SIZES``: the command line at scale instead. For each size a JSONL file of that many
sampled N = 6 rows (the sampler's N = 6 rows repeated, with their own ids) is planned by
``glideslope batch`` in a fresh process (streaming: blocks of --flush-every rows, each written
as it is done), after a warm-up run has filled a fresh compile cache, so each wall time is
planning, reading and writing only; peak RSS is the child process's. Writes
benchmarks/results/bench_batch_stream.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

from glideslope_jax import split_host_devices

split_host_devices()  # before JAX starts its CPU backend: one device per core, as the CLI

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import sample_scenarios, scenario_from_dict  # noqa: E402


def _cpu():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def stream(sizes, method, chunk):
    import subprocess
    import sys
    import tempfile

    base = [r for r in sample_scenarios(20000, seed=0) if r["impulses"] == 6]
    results = []
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(work / "xla"))

        def run(k):
            src, out = work / f"rows{k}.jsonl", work / f"out{k}.jsonl"
            with open(src, "w") as f:
                for i in range(k):
                    f.write(json.dumps({**base[i % len(base)], "id": i}) + "\n")
            cmd = [sys.executable, "-m", "glideslope_jax", "batch", str(src), "--out", str(out),
                   "--method", method, *(["--chunk", str(chunk)] if chunk else [])]  # fmt: skip
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            dt = time.perf_counter() - t0
            if proc.returncode:
                raise SystemExit(proc.stderr[-2000:])
            rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
            lines = sum(1 for _ in open(out))
            src.unlink()
            out.unlink()
            return dt, rss, lines

        dt, _, _ = run(chunk or 256)
        print(f"warm-up ({chunk or 256} rows, compiling): {dt:.1f} s", flush=True)
        print(f"{'rows':>8} {'time [s]':>10} {'rows/s':>8} {'ms/row':>8} {'peak RSS [MB]':>14}", flush=True)
        for k in sizes:
            dt, rss, lines = run(k)
            assert lines == k, (lines, k)
            # ru_maxrss of RUSAGE_CHILDREN is the largest child so far: runs go from small to large.
            results.append({"rows": k, "seconds": dt, "per_second": k / dt, "ms_per_row": 1000 * dt / k,
                            "peak_rss_mb": rss})  # fmt: skip
            print(f"{k:8d} {dt:10.1f} {k / dt:8.1f} {1000 * dt / k:8.2f} {rss:14.0f}", flush=True)
    out = {"benchmark": "bench_batch_stream", "method": method, "chunk": chunk, "N": 6, "results": results,
           "machine": {"cpu": _cpu(), "cores": os.cpu_count()}, "jax": jax.__version__}  # fmt: skip
    path = Path(__file__).parent / "results" / "bench_batch_stream.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="100,1000,10000")
    ap.add_argument("--method", default="optimize", choices=("search", "optimize"))
    ap.add_argument(
        "--chunk", type=int, default=None, help="rows per chunk (default: plan_batch's, POOL_ROWS x devices)"
    )
    ap.add_argument("--compare-adam", type=int, default=0, metavar="K")
    ap.add_argument("--stream", metavar="SIZES", help="time glideslope batch on files of these many rows instead")
    args = ap.parse_args()
    if args.stream:
        return stream([int(s) for s in args.stream.split(",")], args.method, args.chunk)
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = [r for r in sample_scenarios(8 * max(sizes), seed=0) if r["impulses"] == 6]
    rows = (rows * (max(sizes) // len(rows) + 1))[: max(sizes)]
    scns = gs.stack_scenarios([scenario_from_dict(r, validate=False)[0] for r in rows])
    take = lambda k: jax.tree_util.tree_map(lambda x: x[:k], scns)  # noqa: E731
    warm = args.chunk or gs.POOL_ROWS * jax.device_count()
    t0 = time.perf_counter()
    gs.plan_batch(take(warm), 6, method=args.method, chunk=args.chunk, progress=False)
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
