"""Whether a batch row depends on the device layout: one host device against four.

Each layout runs in a fresh process (``XLA_FLAGS=--xla_force_host_platform_device_count=D``):
``evaluate_batch`` of 64 paper approaches (T = 3000 + 5 i s, equal spacing) in chunks of 32,
and ``plan_batch`` of the first 16 sampled N = 6 rows of ``sample_scenarios(300, seed=2)`` in
chunks of 8, the default configuration (its first call's time, compile included, and the time
spent loading the one-device planner's compiled programs for every device). Prints, per
quantity, how many rows differ between the layouts and by how much (relative), and, in this
process, how often a jitted a*b + c
(100,000 uniform random triples) differs from NumPy's two roundings under the library's
options (XLA's CPU code contracts it into a fused multiply-add) and under
FAST_COMPILE_OPTIONS (LLVM's optimiser off); writes nothing. ``tests/test_batch.py`` asserts
the evaluated and planned rows bit for bit (its own scenarios). ``--xla-flags`` adds XLA flags
to both layouts (``--xla_cpu_max_isa=AVX``: no fused multiply-add instruction).

Run: ``python benchmarks/device_layouts.py`` (about two minutes: each process compiles the
evaluation and the planner).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402

CHILD = """
import sys, time, numpy as np, jax
jax.config.update("jax_enable_x64", True)
import glideslope_jax as gs
try:
    from glideslope_jax import _replicas as ec
except ImportError:  # a revision before 2026-12-25's
    ec = None
loads, load = [], getattr(ec, "replicated", None)
def timed_load(blob, devices):
    t = time.perf_counter()
    out = load(blob, devices)
    loads.append(time.perf_counter() - t)
    return out
if load is not None:
    ec.replicated = timed_load
scns = [gs.paper_approach(3000.0 + 5.0 * i) for i in range(64)]
times = np.stack([np.asarray(gs.equal_times(s.duration, 6)) for s in scns])
p = gs.evaluate_batch(gs.stack_scenarios(scns), times, chunk=32, progress=False)
rows = [r for r in gs.sample_scenarios(300, seed=2) if r["impulses"] == 6][:16]
batch = gs.stack_scenarios([gs.scenario_from_dict(r, validate=False, host=True)[0] for r in rows])
t = time.perf_counter()
b = gs.plan_batch(batch, 6, chunk=8, progress=False)
print(f"  {len(jax.devices())} host devices: plan_batch's first call {time.perf_counter() - t:.1f} s, "
      f"{len(loads)} compiled programs loaded for every device in {sum(loads):.2f} s")
np.savez(sys.argv[1], evaluated_fuel=p.total_dv, evaluated_max_fov=p.max_fov_deg,
         planned_fuel=b.best.total_dv, planned_times=b.best.times, stage_fuel=b.stage_dv)
"""


def _run(devices, out, xla_flags=""):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices} {xla_flags}".strip())
    env["GLIDESLOPE_HOST_DEVICES"] = str(devices)
    env["GLIDESLOPE_EXECUTABLE_CACHE"] = ""
    subprocess.run([sys.executable, "-c", CHILD, out], env=env, check=True)
    return np.load(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", type=int, nargs=2, default=[1, 4], metavar=("A", "B"))
    ap.add_argument("--xla-flags", default="", help="more XLA_FLAGS for both layouts, e.g. --xla_cpu_max_isa=AVX")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        a, b = (_run(d, str(Path(tmp) / f"d{d}.npz"), args.xla_flags) for d in args.devices)
        print(
            f"{args.devices[0]} against {args.devices[1]} host devices{' with ' + args.xla_flags if args.xla_flags else ''}:"
        )
        for k in a.files:
            x, y = a[k], b[k]
            differ = (x != y) & ~(np.isnan(x) & np.isnan(y))
            rows = int(np.any(differ.reshape(x.shape[0], -1), axis=1).sum())
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = float(np.nanmax(np.where(differ, np.abs(x - y) / np.abs(y), 0.0)))
            print(f"  {k:<18} {rows:3d} of {x.shape[0]} rows differ, up to {rel:.1e} relative")
    a_, b_, c_ = np.random.default_rng(0).uniform(-1.0, 1.0, (3, 100_000))
    for name, opts in (("COMPILER_OPTIONS", gs.COMPILER_OPTIONS), ("FAST_COMPILE_OPTIONS", gs.FAST_COMPILE_OPTIONS)):
        got = np.asarray(jax.jit(lambda x, y, z: x * y + z, compiler_options=opts)(a_, b_, c_))
        share = float(np.mean(got != a_ * b_ + c_))
        print(f"a*b + c jitted with {name}: {100 * share:.1f} % of results differ from two roundings")


if __name__ == "__main__":
    main()
