"""How long a newcomer waits: each CLI command's first call, and the README's snippet, cold.

Each command runs in a fresh process, in the order a newcomer meets them, with one XLA
compile cache (a new temporary folder as ``JAX_COMPILATION_CACHE_DIR``) that starts empty,
as on a fresh machine: a command reuses what the commands before it compiled (the CLI's
``plan``, ``montecarlo`` and ``reproduce`` share programs; the snippet's one-device programs
are not the CLI's). The wall time is everything a user waits for: start-up, tracing,
compiling and the work itself. Then the same command runs again with the cache filled (the
second run of a day). The scenario is the README's
``approach.json`` ("Using it"); the batch is ``glideslope sample --count 50 --seed 0``.
``--suite`` also times the whole test suite (``python -m pytest``) with an empty cache, as
CI runs it (several minutes). Writes benchmarks/results/bench_first_calls.json.

The last row is the README's eccentric-target snippet (a YA planner, compiled by nothing
before it). Run: ``python benchmarks/bench_first_calls.py [--suite]`` (about 6 minutes
without the suite).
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
RESULTS_DIR = ROOT / "benchmarks" / "results"

APPROACH = {
    "r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
    "altitude": 400000, "duration": 4581.91, "impulses": 6,
    "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15, "axis_angle_deg": 0},
    "firing": "optimize",
}  # fmt: skip

SNIPPET = """
import jax
jax.config.update("jax_enable_x64", True)
import glideslope_jax as gs
scn = gs.Scenario.create([10000, 0, 0], [-10, 0, 0], [150, 0, 0], [-0.1, 0, 0], 4581.91,
                         fov_deg=40, min_gap=100, max_dv=15)
p = gs.evaluate(scn, gs.logmap_times(scn.duration, 6, 8.6, 1.3))
best = gs.plan(scn, 6)
print(float(best.best.total_dv))
"""

ECCENTRIC_SNIPPET = """
import jax
jax.config.update("jax_enable_x64", True)
import glideslope_jax as gs
scn = gs.Scenario.create([10000, 0, 0], [-10, 0, 0], [150, 0, 0], [-0.1, 0, 0], 4581.91,
                         fov_deg=40, min_gap=100, max_dv=15,
                         target={"eccentricity": 0.1, "perigee_altitude": 400e3, "true_anomaly_deg": 0})
best = gs.plan(scn, 6)
print(float(best.best.total_dv))
"""


def commands(work: Path):
    """(name, argv) of every timed command, in the order a newcomer meets them."""
    gl = [sys.executable, "-m", "glideslope_jax"]
    scn = str(work / "approach.json")
    return [
        ("README snippet (plan() in a script)", [sys.executable, "-c", SNIPPET]),
        ("glideslope plan approach.json", gl + ["plan", scn]),
        ("glideslope sample --count 50", gl + ["sample", "--count", "50", "--seed", "0", "--out", str(work / "s.jsonl")]),
        ("glideslope batch (50 sampled rows)", gl + ["batch", str(work / "s.jsonl"), "--out", str(work / "r.jsonl")]),
        ("glideslope trade approach.json", gl + ["trade", scn, "--out", str(work / "trade")]),
        ("glideslope montecarlo --runs 1000", gl + ["montecarlo", scn, "--runs", "1000", "--out", str(work / "mc")]),
        ("glideslope reproduce", gl + ["reproduce", "--out", str(work / "out")]),
        ("README eccentric snippet (plan() on YA)", [sys.executable, "-c", ECCENTRIC_SNIPPET]),
    ]  # fmt: skip


def timed(argv, env, cwd):
    t = time.perf_counter()
    r = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"{argv} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-2000:]}")
    return wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", action="store_true", help="also time the whole test suite, cold (several minutes)")
    ap.add_argument(
        "--suite-only",
        action="store_true",
        help="time only the test suite; keep the commands' rows of an existing --out file",
    )
    ap.add_argument("--out", default=str(RESULTS_DIR / "bench_first_calls.json"))
    args = ap.parse_args(argv)
    rows = []
    if args.suite_only:
        rows = json.loads(Path(args.out).read_text())["rows"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "approach.json").write_text(json.dumps(APPROACH))
        env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(work / "xla"), HOME=str(work / "home"))
        print(f"{'command':<40} {'cold [s]':>9} {'cached [s]':>11}", flush=True)
        for name, cmd in [] if args.suite_only else commands(work):
            cold = timed(cmd, env, work)
            warm = timed(cmd, env, work)
            rows.append({"command": name, "cold_s": cold, "cached_s": warm})
            print(f"{name:<40} {cold:9.1f} {warm:11.1f}", flush=True)
        suite = None
        if args.suite or args.suite_only:
            suite_env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(work / "suite_xla"))
            suite = timed([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"], suite_env, ROOT)
            print(f"{'python -m pytest (whole suite)':<40} {suite:9.1f}", flush=True)
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run(git + ["rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(git + ["status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
    out = {
        "benchmark": "first_calls",
        "commit": commit + ("+changes" if dirty.stdout.strip() else ""),
        "description": "wall time of each CLI command's first call with an empty XLA cache, then cached",
        "cores": os.cpu_count(),
        "rows": rows,
        "suite_cold_s": suite,
    }
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
