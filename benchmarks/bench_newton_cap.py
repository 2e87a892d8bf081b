"""What the Newton stage's iteration cap, start count and line search cost and buy in a batch.

A vmapped chunk runs its Newton loop until the slowest of its rows' starts stops, so the
cap sets the chunk's cost. Plans the same sampled N = 6 rows (the CLI's sampler) with the
default SolverConfig and with variants of its NewtonConfig, over one XLA host device per
core as the CLI does, and reports rows/s after compilation and each variant's fuel against
the default's, row by row. Writes benchmarks/results/bench_newton_cap.json.

Usage: python benchmarks/bench_newton_cap.py [--rows 128] [VARIANT ...], a variant being
NewtonConfig fields such as ``max_iter=40`` or ``max_iter=25,starts=6`` (default: the caps
15, 20, 25, 30, 40, 6 starts, and 2, 6 and 10 trial steps per line search).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from glideslope_jax import split_host_devices

split_host_devices()  # before JAX starts its CPU backend: one device per core, as the CLI

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import sample_scenarios, scenario_from_dict  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "bench_newton_cap.json"
DEFAULT_VARIANTS = [
    "max_iter=15",
    "max_iter=20",
    "max_iter=30",
    "max_iter=40",
    "starts=6",
    "line_search=2",
    "line_search=6",
    "line_search=10",
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=128)
    ap.add_argument("variants", nargs="*", default=DEFAULT_VARIANTS)
    args = ap.parse_args(argv)
    rows = [r for r in sample_scenarios(20 * args.rows, seed=5) if r["impulses"] == 6][: args.rows]
    scns = gs.stack_scenarios([scenario_from_dict(r, validate=False)[0] for r in rows])
    base = gs.SolverConfig()
    configs = {f"default ({base.newton.max_iter} it, {base.newton.starts} starts)": base}
    for spec in args.variants:
        kv = dict(x.split("=") for x in spec.split(","))
        configs[spec] = base._replace(newton=base.newton._replace(**{k: int(v) for k, v in kv.items()}))
    ref, out = None, []
    for name, cfg in configs.items():
        gs.plan_batch(scns, 6, config=cfg, chunk=32, progress=False)  # compile
        t = time.perf_counter()
        b = gs.plan_batch(scns, 6, config=cfg, chunk=32, progress=False)
        wall = time.perf_counter() - t
        dv = np.where(b.status == 0, b.best.total_dv, np.nan)
        row = {"variant": name, "newton": cfg.newton._asdict(), "rows_per_s": len(rows) / wall,
               "ok": int(np.sum(b.status == 0))}  # fmt: skip
        if ref is None:
            ref = dv
        else:
            rel = (dv - ref) / ref
            row |= {"rows_worse_1e-6": int(np.sum(rel > 1e-6)), "rows_better_1e-6": int(np.sum(rel < -1e-6)),
                    "max_rel_worse": float(np.nanmax(rel))}  # fmt: skip
        out.append(row)
        print(json.dumps(row), flush=True)
    OUT.write_text(json.dumps({"benchmark": "newton_cap", "rows": len(rows), "devices": len(jax.devices()),
                               "results": out}, indent=2))  # fmt: skip
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
