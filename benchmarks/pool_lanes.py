"""Whether the Newton stage's pool of lanes gives a start the same iterates whatever lane and
iteration it runs in: the pool alone, on the same inputs, under several XLA options.

``plan_batch`` runs the Newton starts of a chunk's rows in one pool program
(``glideslope_jax.programs.newton_pool``) whose shapes do not depend on the chunk, so
a row planned in a chunk of 32 and in a chunk of 4 differs only in which lanes its starts
take and when (``tests/test_batch.py`` checks 32 sampled N = 6 rows bit for bit;
``benchmarks/chunk_independence.py`` counts the rows that differ through the whole
planner). Here the stages before the pool run once, for the same 32 rows; then the pool runs
on all 32 rows and on each block of 4 of them, and each row's pool output (every start's
final state) is compared bit for bit. Each option set runs in a fresh process: the pool
and the stages before it compiled with :data:`glideslope_jax.COMPILER_OPTIONS` plus the
option (plain ``jax.jit`` of the library's traceable functions, not ``plan_batch``'s
programs, whose fusion differs: which rows an ulp falls on differs with it).

Run: ``python benchmarks/pool_lanes.py [--N 6] [--options '{}' '{"xla_cpu_prefer_vector_width": 64}']``
(about a minute and a half per option set). Prints one line per option set; writes nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = """
import json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import glideslope_jax as gs
from glideslope_jax.programs import newton_pool, plan_prefix, pool_inputs
N, opt = int(sys.argv[1]), {**gs.COMPILER_OPTIONS, **json.loads(sys.argv[2])}
rows = [r for r in gs.sample_scenarios(300, seed=2) if r["impulses"] == N][:32]
scns = gs.stack_scenarios([gs.scenario_from_dict(r, validate=False)[0] for r in rows])
cfg = gs.SolverConfig()
prefix = jax.jit(jax.vmap(lambda s, k: plan_prefix(s, k, N, cfg, True), in_axes=(0, None)), compiler_options=opt)
pool = jax.jit(lambda inp: newton_pool(inp, N, cfg.newton, cfg.fov_samples), compiler_options=opt)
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
    ap.add_argument(
        "--options", nargs="+",
        default=["{}", '{"xla_backend_optimization_level": 0}', '{"xla_cpu_prefer_vector_width": 64}'],
    )  # fmt: skip
    args = ap.parse_args(argv)
    print(f"N = {args.N}: rows (of 32) whose pool output in a block of 4 differs from in the block of 32")
    for o in args.options:
        out = subprocess.run([sys.executable, "-c", CHILD, str(args.N), o], capture_output=True, text=True)
        if out.returncode:
            print(f"  {o}: failed\n{out.stderr[-2000:]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"  COMPILER_OPTIONS + {o}: {len(r['differ'])} rows {r['differ']}")


if __name__ == "__main__":
    main()
