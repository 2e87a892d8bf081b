"""Mixed N in one batch: ``glideslope batch`` on sampled rows with N from 4 to 10, cold.

Rows of several N share the batch planner's bucket programs (``glideslope_jax.BUCKETS``: a
row with N impulses runs in the smallest bucket >= N, its slots after N ghosts). This times
``glideslope batch`` on ``glideslope sample --count COUNT`` rows (N uniform from 4 to 10),
each run in a fresh process with an empty XLA compile cache (a new temporary
``JAX_COMPILATION_CACHE_DIR``), wall time including start-up, for:

- the library's buckets (the real ``glideslope batch`` command), then again with the cache
  it filled;
- two buckets for N = 3..10 (``BUCKETS`` with 6 added: 3..6 and 7..10; ``glideslope batch
  --buckets``), empty and filled cache;
- one planner per N (every N its own bucket, ``--buckets 2,3,...,100``: what ``glideslope
  batch`` did before buckets).

It also compares the rows' fuel between the buckets and one planner per N (the random
starts of the Newton stage are drawn for the bucket's slots, so a row can end in another
local optimum). Writes benchmarks/results/bench_mixed_n.json.

Run: ``python benchmarks/bench_mixed_n.py [--count 1000]`` (about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "benchmarks" / "results"


def run(argv, cache):
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=3600)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{argv} failed:\n{r.stderr[-3000:]}")
    m = re.search(r"(\d+) rows in ([\d.]+) s", r.stderr)
    return {"wall_s": round(wall, 1), "reported_s": float(m.group(2)) if m else None,
            "stderr_head": r.stderr.splitlines()[:4]}  # fmt: skip


def rows(path):
    return {r["id"]: r for r in map(json.loads, Path(path).read_text().splitlines())}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import glideslope_jax as gs

    gl = [sys.executable, "-m", "glideslope_jax"]
    two = ",".join(map(str, sorted({*gs.BUCKETS, 6})))
    per_n = ",".join(map(str, range(2, 101)))
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run(git + ["rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    out = {"benchmark": "mixed_n", "commit": commit, "cores": os.cpu_count(), "count": args.count, "seed": args.seed,
           "buckets": list(gs.BUCKETS)}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = tmp / "s.jsonl"
        subprocess.run(gl + ["sample", "--count", str(args.count), "--seed", str(args.seed), "--out", str(src)],
                       check=True, capture_output=True)  # fmt: skip
        Ns = [json.loads(x)["impulses"] for x in src.read_text().splitlines()]
        out["rows_per_N"] = {int(n): Ns.count(n) for n in sorted(set(Ns))}
        variants = [
            ("glideslope batch (BUCKETS: N 3 to 10 in one), empty cache", gl + ["batch"], "a"),
            ("glideslope batch (BUCKETS: N 3 to 10 in one), cache filled", gl + ["batch"], "a"),
            ("two buckets (N <= 6, 7 to 10), empty cache", gl + ["batch", "--buckets", two], "b"),
            ("two buckets (N <= 6, 7 to 10), cache filled", gl + ["batch", "--buckets", two], "b"),
            ("one planner per N, empty cache", gl + ["batch", "--buckets", per_n], "c"),
        ]
        timings = {}
        for name, argv, cache in variants:
            res = tmp / f"{cache}.jsonl"
            timings[name] = run(argv + [str(src), "--out", str(res)], tmp / f"cache_{cache}")
            print(f"{name}: {timings[name]['wall_s']} s wall", file=sys.stderr, flush=True)
        out["timings"] = timings
        a, c = rows(tmp / "a.jsonl"), rows(tmp / "c.jsonl")
        same_status = sum(a[k]["status"] == c[k]["status"] for k in a)
        both = [k for k in a if a[k]["status"] == c[k]["status"] == "ok"]
        rel = np.array([(a[k]["total_dv"] - c[k]["total_dv"]) / c[k]["total_dv"] for k in both])
        out["fuel_buckets_vs_per_N"] = {
            "same_status": same_status, "rows": len(a), "ok_both": len(both),
            "within_1e-8": int(np.sum(np.abs(rel) <= 1e-8)),
            "buckets_lower_by_more": int(np.sum(rel < -1e-8)), "buckets_higher_by_more": int(np.sum(rel > 1e-8)),
            "largest_lower": float(rel.min()), "largest_higher": float(rel.max()),
        }  # fmt: skip
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    (RESULTS_DIR / "bench_mixed_n.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
