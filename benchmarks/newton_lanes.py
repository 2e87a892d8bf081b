"""Where a batch chunk's time goes: the Newton stage's lanes (one per row and start).

Inside a vmapped chunk every lane (row x start) of the Newton stage runs until the slowest
lane of the chunk stops, so a chunk costs ``max_iter`` iterations of every lane whenever one
lane reaches the cap. This script measures, on sampled N = 6 rows planned with the default
configuration:

* the Newton stage's share of a batch's time: ``plan_batch`` with the default cap (25) against
  a cap of 1 and against ``method="search"`` (no Newton stage), same rows, interleaved runs;
* each lane's own iteration count (``NewtonResult.start_iterations``), their distribution,
  how many reach the cap, for feasible and infeasible rows apart;
* the lane utilisation of a chunk: mean lane iterations over the chunk's iterations (its
  slowest lane's), which bounds what refilling finished lanes with new work could gain.

Run: ``python benchmarks/newton_lanes.py [--rows 512]`` (about 2 minutes on 2 cores). Writes
benchmarks/results/newton_lanes.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from glideslope_jax import split_host_devices

split_host_devices()  # one XLA host device per core, as the CLI

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from bench_batch import _cpu  # noqa: E402  (this folder is on sys.path when run as a script)

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import NewtonConfig, SolverConfig  # noqa: E402
from glideslope_jax.programs import plan_core  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=512, help="sampled N = 6 rows")
    ap.add_argument("--chunk", type=int, default=64, help="rows per chunk, as glideslope batch")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)

    rows = [r for r in gs.sample_scenarios(args.rows * 8, seed=args.seed) if r["impulses"] == 6][: args.rows]
    scns = gs.stack_scenarios([gs.scenario_from_dict(r)[0] for r in rows])
    default = SolverConfig()
    cap = default.newton.max_iter
    variants = {
        f"default (cap {cap})": (default, "optimize"),
        "cap 1": (default._replace(newton=NewtonConfig(max_iter=1)), "optimize"),
        "search only": (default, "search"),
    }
    best, out = {}, {}
    for name, (cfg, method) in variants.items():  # first calls compile
        out[name] = gs.plan_batch(scns, 6, config=cfg, method=method, chunk=args.chunk, progress=False)
    for _ in range(args.repeats):
        for name, (cfg, method) in variants.items():
            t = time.perf_counter()
            gs.plan_batch(scns, 6, config=cfg, method=method, chunk=args.chunk, progress=False)
            best[name] = min(best.get(name, np.inf), time.perf_counter() - t)
    ms = {k: 1000 * v / len(rows) for k, v in best.items()}
    d = f"default (cap {cap})"
    share = (ms[d] - ms["search only"]) / ms[d]
    print("ms per row:", {k: round(v, 3) for k, v in ms.items()})
    print(f"Newton stage: {100 * share:.0f} % of a batch's time; one iteration of a row's 8 starts "
          f"{(ms[d] - ms['cap 1']) / (cap - 1):.3f} ms")  # fmt: skip

    # Each lane's iterations, from the traced pipeline the batch planner vmaps, compiled with
    # the batch programs' XLA options.
    core = jax.jit(
        jax.vmap(lambda s, k: plan_core(s, k, 6, default, True), in_axes=(0, None)),
        compiler_options=gs.COMPILER_OPTIONS,
    )
    res = core(scns, jax.random.PRNGKey(0))
    it = np.asarray(res.optimized.start_iterations)  # (rows, starts)
    ok = np.asarray(res.result) == 0
    chunk = args.chunk
    whole = it[: it.shape[0] // chunk * chunk].reshape(-1, chunk * it.shape[1])
    chunk_iters = whole.max(axis=1)
    lanes = {
        "mean_lane_iterations": float(it.mean()),
        "lanes_at_cap": float((it >= cap).mean()),
        "feasible_rows": {"rows": int(ok.sum()), "mean": float(it[ok].mean()), "at_cap": float((it[ok] >= cap).mean())},
        "infeasible_rows": {"rows": int((~ok).sum()), "mean": float(it[~ok].mean()) if (~ok).any() else None,
                            "at_cap": float((it[~ok] >= cap).mean()) if (~ok).any() else None},
        "chunk_iterations_mean": float(chunk_iters.mean()),
        "lane_utilisation": float(whole.mean() / chunk_iters.mean()),
        "row_utilisation": float(it.max(axis=1).mean() / chunk_iters.mean()),
        "histogram": np.bincount(it.ravel(), minlength=cap + 1).tolist(),
    }  # fmt: skip
    print(f"lanes: mean {lanes['mean_lane_iterations']:.1f} iterations, {100 * lanes['lanes_at_cap']:.0f} % at the "
          f"cap; chunks of {chunk} rows run {lanes['chunk_iterations_mean']:.1f}: lane utilisation "
          f"{100 * lanes['lane_utilisation']:.0f} %, row utilisation {100 * lanes['row_utilisation']:.0f} %")  # fmt: skip
    result = {
        "benchmark": "newton_lanes", "rows": len(rows), "chunk": chunk, "cap": cap, "devices": len(jax.devices()),
        "ms_per_row": ms, "newton_share": share, "lanes": lanes,
        "machine": {"cpu": _cpu(), "load_avg": list(__import__("os").getloadavg())}, "jax": jax.__version__,
    }  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "newton_lanes.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS / 'newton_lanes.json'}")


if __name__ == "__main__":
    main()
