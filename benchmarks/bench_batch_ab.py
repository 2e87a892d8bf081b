"""Batch planning now against an earlier commit, in one process, runs interleaved.

Timings on a shared 2-core machine drift by tens of percent between minutes, so two
``bench_batch.py`` runs made apart compare poorly. This script extracts the package of an
earlier commit (``git archive REV glideslope_jax``) under another name, plans the same
sampled N = 6 rows with both (the default configuration, each at its own default chunk
unless ``--old-chunk`` / ``--new-chunk`` say otherwise), alternating old and new ``--reps``
times after a first call each, and reports the best rows/s of each and how the rows'
status and fuel compare. Writes benchmarks/results/bench_batch_ab.json.

Its first calls are not a fair comparison: the new package's comes second in the process and
finds JAX's own caches warm (tracing the same ``jax.numpy`` functions); the same code against
itself gave 18.7 and 13.8 s. Time first calls in fresh processes:
``first_call_ab.py --call plan_batch``.

Run: ``python benchmarks/bench_batch_ab.py --rev 8cd0e56 [--rows 1024 --reps 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def old_package(rev, into):
    """The package at ``rev`` as ``glideslope_jax_old`` under ``into`` (its imports are relative);
    returns the commit ``rev`` names, abbreviated (for the results: ``HEAD`` moves)."""
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "glideslope_jax"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=arch.stdout, check=True)
    (into / "glideslope_jax").rename(into / "glideslope_jax_old")
    sys.path.insert(0, str(into))
    out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], capture_output=True, check=True)
    return out.stdout.decode().strip()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", required=True, help="the earlier commit")
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--old-chunk", type=int, default=None, help="default: the old plan_batch's")
    ap.add_argument("--new-chunk", type=int, default=None, help="default: plan_batch's")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    old_rev = old_package(args.rev, tmp)

    from glideslope_jax import split_host_devices

    split_host_devices()  # one XLA host device per core, as the CLI
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import glideslope_jax_old as old

    import glideslope_jax as new

    rows = [r for r in new.sample_scenarios(8 * args.rows, seed=args.seed) if r["impulses"] == 6][: args.rows]
    runs = {"old": (old, args.old_chunk), "new": (new, args.new_chunk)}
    batches = {k: gs.stack_scenarios([gs.scenario_from_dict(r)[0] for r in rows]) for k, (gs, _) in runs.items()}

    def plan(k):
        gs, chunk = runs[k]
        kw = {} if chunk is None else {"chunk": chunk}
        t0 = time.perf_counter()
        b = gs.plan_batch(batches[k], 6, progress=False, **kw)
        return b, time.perf_counter() - t0

    res, first, best = {}, {}, {}
    for k in runs:
        res[k], first[k] = plan(k)
        print(f"{k}: first call {first[k]:.1f} s", flush=True)
    for rep in range(args.reps):
        for k in runs:
            dt = plan(k)[1]
            best[k] = min(best.get(k, np.inf), dt)
            print(f"{k} rep {rep}: {args.rows / dt:.1f} rows/s", flush=True)
    a, b = np.asarray(res["old"].best.total_dv), np.asarray(res["new"].best.total_dv)
    same = res["old"].status == res["new"].status
    both = same & (res["new"].status == 0)
    rel = (b[both] - a[both]) / a[both]
    out = {
        "benchmark": "bench_batch_ab", "old": old_rev, "rows": args.rows, "seed": args.seed, "N": 6,
        "old_chunk": args.old_chunk, "new_chunk": args.new_chunk, "devices": [str(d) for d in jax.devices()],
        "cores": os.cpu_count(), "first_call_s": first, "best_rows_per_s": {k: args.rows / v for k, v in best.items()},
        "status_same": int(np.sum(same)), "ok_both": int(np.sum(both)),
        "fuel_rel_new_minus_old": {"max": float(rel.max()), "min": float(rel.min()),
                                   "above_1e-6": int(np.sum(rel > 1e-6)), "below_-1e-6": int(np.sum(rel < -1e-6))},
    }  # fmt: skip
    print(json.dumps(out, indent=2))
    path = ROOT / "benchmarks" / "results" / "bench_batch_ab.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
