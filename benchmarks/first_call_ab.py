"""The first call of an entry point (``evaluate``, ``plan`` or ``grid_search``) now against an
earlier commit, fresh processes alternating.

A first call is almost all tracing and compiling, and the machine's speed drifts between
minutes, so this runs the same script in a fresh process with each package in turn, ``--reps``
times: the earlier commit's package (``git archive REV glideslope_jax``, as
``bench_batch_ab.py`` extracts it) and this checkout's. On the paper's approach, each child
times one of (``--call``):

- ``evaluate``: ``evaluate(scn, logmap_times(T, 6, 8.6, 1.3))``, beta solved inside, after
  ``logmap_times`` has run (the README snippet's);
- ``plan``: ``plan(scn, 6)``, every stage, the default configuration;
- ``grid_search``: ``grid_search(scn, 6)``, the paper's 90 x 30 grid;
- ``plan_batch``: ``plan_batch`` of 64 sampled N = 6 rows (``sample_scenarios(300, seed=1)``),
  the default configuration, one device (the value printed: the sum of the ok rows' fuel).

``--eccentricity E`` (> 0): each scenario about an eccentric target of that e (perigee
altitude 400 km, the paper's constraints): Yamanaka-Ankersen dynamics.

No compile cache is on. Prints both means and writes
benchmarks/results/first_call_ab[_CALL].json (no suffix for ``evaluate``).

Run: ``python benchmarks/first_call_ab.py --rev 0e7f108 [--call plan] [--reps 5]`` (about a
minute for evaluate, five for plan, three for plan_batch).

Fresh processes matter for a first call: ``bench_batch_ab.py`` times both first calls in one
process, old first, and the second one finds JAX's own caches warm (tracing the same
``jax.numpy`` functions), so its first-call numbers favour the new package; this script does not.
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
call, ecc = sys.argv[2], float(sys.argv[3])
target = {"eccentricity": ecc, "perigee_altitude": 400e3} if ecc > 0 else None
scn = gs.paper_approach()
if target:
    import math
    scn = gs.Scenario.create(scn.r0, scn.v0, scn.rT, scn.vT, scn.duration, fov_deg=math.degrees(float(scn.fov)),
                             min_gap=float(scn.min_gap), max_dv=float(scn.max_dv), target=target)
if call == "evaluate":
    times = gs.logmap_times(scn.duration, 6, 8.6, 1.3)
elif call == "plan_batch":
    import numpy as np
    rows = [{**r, "target": target} for r in gs.sample_scenarios(300, seed=1) if r["impulses"] == 6][:64]
    scns = gs.stack_scenarios([gs.scenario_from_dict(r, validate=False)[0] for r in rows])
t0 = time.perf_counter()
if call == "evaluate":
    out = gs.evaluate(scn, times).total_dv
elif call == "plan":
    out = gs.plan(scn, 6).best.total_dv
elif call == "plan_batch":
    b = gs.plan_batch(scns, 6, progress=False)
    jax.block_until_ready(b.best.total_dv)
    out = np.sum(np.where(np.asarray(b.status) == 0, np.asarray(b.best.total_dv), 0.0))
else:
    out = gs.grid_search(scn, 6).best_fuel
jax.block_until_ready(out)
print(time.perf_counter() - t0, float(out))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the earlier commit")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--call", choices=("evaluate", "plan", "grid_search", "plan_batch"), default="evaluate")
    ap.add_argument("--eccentricity", type=float, default=0.0, help="target orbit's e (0: CW, no target)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    old_rev = old_package(args.rev, tmp)
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "GLIDESLOPE_EXECUTABLE_CACHE")}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp), env.get("PYTHONPATH", "")])
    times, values = {"old": [], "new": []}, {}
    for rep in range(args.reps):
        for key, module in (("old", "glideslope_jax_old"), ("new", "glideslope_jax")):
            cmd = [sys.executable, "-c", CHILD, module, args.call, str(args.eccentricity)]
            out = subprocess.run(cmd, env=env, capture_output=True,
                                 text=True, check=True).stdout  # fmt: skip
            seconds, value = map(float, out.strip().splitlines()[-1].split())
            times[key].append(seconds)
            values[key] = value
            print(f"rep {rep} {key}: {seconds:.2f} s ({value!r})", flush=True)
    mean = {k: sum(v) / len(v) for k, v in times.items()}
    print(
        f"{args.call} first call, mean of {args.reps}: {args.rev} {mean['old']:.2f} s, this checkout {mean['new']:.2f} s"
    )
    out = {"benchmark": "first_call_ab", "call": args.call, "eccentricity": args.eccentricity, "old": old_rev,
           "reps": args.reps, "seconds": times,
           "mean_s": mean, "value": values, "cores": os.cpu_count()}  # fmt: skip
    name = (
        "first_call_ab" + ("" if args.call == "evaluate" else f"_{args.call}") + ("_ecc" if args.eccentricity else "")
    )
    path = Path(__file__).parent / "results" / f"{name}.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
