"""The first call of ``evaluate`` (the README snippet's) now against an earlier commit, fresh
processes alternating.

A first call is almost all tracing and compiling, and the machine's speed drifts between
minutes, so this runs the same script in a fresh process with each package in turn, ``--reps``
times: the earlier commit's package (``git archive REV glideslope_jax``, as
``bench_batch_ab.py`` extracts it) and this checkout's. Each child times
``evaluate(scn, logmap_times(T, 6, 8.6, 1.3))`` on the paper's approach, beta solved inside,
after ``logmap_times`` has run. No compile cache is on. Prints both means and writes
benchmarks/results/first_call_ab.json.

Run: ``python benchmarks/first_call_ab.py --rev 0e7f108 [--reps 5]`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_batch_ab import old_package

CHILD = """
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
gs = __import__(sys.argv[1])
scn = gs.paper_approach()
times = gs.logmap_times(scn.duration, 6, 8.6, 1.3)
t0 = time.perf_counter()
jax.block_until_ready(gs.evaluate(scn, times).total_dv)
print(time.perf_counter() - t0)
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the earlier commit")
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    old_package(args.rev, tmp)
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "GLIDESLOPE_EXECUTABLE_CACHE")}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp), env.get("PYTHONPATH", "")])
    times = {"old": [], "new": []}
    for rep in range(args.reps):
        for key, module in (("old", "glideslope_jax_old"), ("new", "glideslope_jax")):
            out = subprocess.run([sys.executable, "-c", CHILD, module], env=env, capture_output=True, text=True,
                                 check=True).stdout  # fmt: skip
            times[key].append(float(out.strip().splitlines()[-1]))
            print(f"rep {rep} {key}: {times[key][-1]:.2f} s", flush=True)
    mean = {k: sum(v) / len(v) for k, v in times.items()}
    print(
        f"evaluate first call, mean of {args.reps}: {args.rev} {mean['old']:.2f} s, this checkout {mean['new']:.2f} s"
    )
    out = {"benchmark": "first_call_ab", "old": args.rev, "reps": args.reps, "seconds": times, "mean_s": mean,
           "cores": os.cpu_count()}  # fmt: skip
    path = Path(__file__).parent / "results" / "first_call_ab.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
