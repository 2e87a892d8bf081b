"""Whether the Newton stage's pool of lanes gives a start the same iterates whatever lane and
iteration it runs in: the pool alone, on the same inputs, with and without its idle lanes.

``plan_batch`` runs the Newton starts of a chunk's rows in one pool program
(``glideslope_jax.programs.newton_pool``) whose shapes do not depend on the chunk, so a row
planned in a chunk of 32 and in a chunk of 4 differs only in which lanes its starts take and
when (``tests/test_batch.py`` checks 32 sampled N = 6 rows bit for bit;
``benchmarks/chunk_independence.py`` counts the rows that differ through the whole planner).
Here the stages before the pool run once, for the same 32 rows; then the pool runs on all 32
rows and on each block of 4 of them, and each row's pool output (every start's final state)
is compared bit for bit. Each run is a fresh process: the pool and the stages before it
compiled with :data:`glideslope_jax.COMPILER_OPTIONS` (plus an XLA option, for the pool
without idle lanes) as plain ``jax.jit`` of the library's traceable functions.

XLA's CPU code runs some loops of the vmapped derivative pass vectorised over the lanes but
the last four (AVX2) in scalar code, which rounds them otherwise: with no idle lanes
(``--pads 0``) a start's iterates depend on its lane, and LLVM's optimiser off
(``xla_backend_optimization_level`` 0) or scalar code (``xla_cpu_prefer_vector_width`` 64)
show that it is the vectorisation. The pool's idle lanes (``programs.LANE_PAD``) take
those last places.

Run: ``python benchmarks/pool_lanes.py [--N 6] [--pads 8 0] [--options '{}' ...]`` (about a
minute and a quarter per run, four runs). Prints one line per run; writes nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import glideslope_jax as gs
import glideslope_jax.programs

CHILD = """
import json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import glideslope_jax as gs
from glideslope_jax.programs import newton_pool, plan_prefix, pool_inputs
N, opt, pad = int(sys.argv[1]), {**gs.COMPILER_OPTIONS, **json.loads(sys.argv[2])}, int(sys.argv[3])
rows = [r for r in gs.sample_scenarios(300, seed=2) if r["impulses"] == N][:32]
scns = gs.stack_scenarios([gs.scenario_from_dict(r, validate=False)[0] for r in rows])
cfg = gs.SolverConfig()
prefix = jax.jit(jax.vmap(lambda s, k: plan_prefix(s, k, N, cfg, True), in_axes=(0, None)), compiler_options=opt)
pool = jax.jit(lambda inp: newton_pool(inp, N, cfg.newton, cfg.fov_samples, lane_pad=pad), compiler_options=opt)
pre = prefix(scns, jax.random.PRNGKey(0))
whole = jax.tree_util.tree_leaves(pool(pool_inputs(scns, pre, jnp.ones(32, bool))))
differ = []
for lo in range(0, 32, 4):
    rows_of = lambda t: jax.tree_util.tree_map(lambda a: a[lo : lo + 4], t)
    block = jax.tree_util.tree_leaves(pool(pool_inputs(rows_of(scns), rows_of(pre), jnp.ones(4, bool))))
    for j in range(4):
        if not all(np.array_equal(np.asarray(a)[lo + j], np.asarray(b)[j], equal_nan=True) for a, b in zip(whole, block)):
            differ.append(lo + j)
print(json.dumps({"rows": 32, "differ": differ}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=6)
    ap.add_argument("--pads", type=int, nargs="+", default=[gs.programs.LANE_PAD, 0])
    ap.add_argument(
        "--options", nargs="+",
        default=["{}", '{"xla_backend_optimization_level": 0}', '{"xla_cpu_prefer_vector_width": 64}'],
    )  # fmt: skip
    args = ap.parse_args(argv)
    print(f"N = {args.N}: rows (of 32) whose pool output in a block of 4 differs from in the block of 32")
    for pad in args.pads:
        # The XLA options only with no idle lanes: they show where the rounding comes from.
        for o in args.options if pad == 0 else args.options[:1]:
            cmd = [sys.executable, "-c", CHILD, str(args.N), o, str(pad)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode:
                print(f"  {pad} idle lanes, {o}: failed\n{out.stderr[-2000:]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"  {pad} idle lanes, COMPILER_OPTIONS + {o}: {len(r['differ'])} rows {r['differ']}")


if __name__ == "__main__":
    main()
