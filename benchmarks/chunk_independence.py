"""Whether a batch row's plan depends on the chunk it is planned in, beyond the tested rows.

``tests/test_batch.py`` checks 32 sampled N = 6 rows on one device: chunks of 32 and of 4
give the same plans bit for bit. This plans the first 32 rows of each N given of
``sample_scenarios(count, seed=2)`` in chunks of 32 and of 4, each configuration in a fresh
process with the device count given (XLA host devices), and reports how many rows' fuel
differs and by how much (relative).

Run: ``python benchmarks/chunk_independence.py [--N 6 7 9] [--devices 1 2]`` (a few minutes:
each configuration compiles its planner). Prints a table; writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = """
import json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import glideslope_jax as gs
N, count = int(sys.argv[1]), int(sys.argv[2])
rows = [r for r in gs.sample_scenarios(count, seed=2) if r["impulses"] == N][:32]
scns = gs.stack_scenarios([gs.scenario_from_dict(r, validate=False)[0] for r in rows])
a = np.asarray(gs.plan_batch(scns, N, chunk=32, progress=False).best.total_dv)
b = np.asarray(gs.plan_batch(scns, N, chunk=4, progress=False).best.total_dv)
rel = np.abs(a - b) / np.abs(b)
print(json.dumps({"rows": len(rows), "differ": int(np.sum(a != b)), "max_rel": float(np.nanmax(rel))}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, nargs="+", default=[6, 7, 9])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--count", type=int, default=600)
    args = ap.parse_args(argv)
    print(f"{'N':>3}{'devices':>9}{'rows':>6}{'differing':>11}{'largest relative':>18}")
    for d in args.devices:
        for N in args.N:
            env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
            env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={d}"
            out = subprocess.run([sys.executable, "-c", CHILD, str(N), str(args.count)], env=env, check=True,
                                 capture_output=True, text=True).stdout  # fmt: skip
            r = json.loads(out.strip().splitlines()[-1])
            print(f"{N:>3}{d:>9}{r['rows']:>6}{r['differ']:>11}{r['max_rel']:>18.1e}", flush=True)


if __name__ == "__main__":
    main()
