"""The paper's approach on eccentric target orbits (Yamanaka-Ankersen dynamics).

Part 1: the approach (10 km to 150 m on V-bar, T = 4581.91 s, the paper's constraints) with
the target at perigee of orbits with a 400 km perigee altitude and e = 0, 0.1 and 0.5,
each planned end to end by ``gs.plan`` (the default configuration), then flown open loop
with no errors on the exact two-body relative motion: its fuel, largest FOV angle and miss.
Part 2: what CW targeting costs there. The equal-spacing plan (N = 6) of an e = 0.3 target,
planned with YA and, at the same times, with CW (the orbit's mean motion, as if the orbit
were circular), both flown
open loop on the exact motion about the e = 0.3 target, for the 10 km approach and the same
geometry scaled to 1 km (r0, rT, v0, vT times 0.1) and to 5 km and 500 m: a YA plan's miss
is the linearisation error (quadratic in the size), a CW plan's the model error (linear).
Writes benchmarks/results/eccentric.json and docs/figures/eccentric_trajectories.png.

    python benchmarks/eccentric_study.py
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_grid import RESULTS_DIR, machine_info  # noqa: E402

import glideslope_jax as gs  # noqa: E402
from glideslope_jax import trajectory  # noqa: E402

FIGURE = Path(__file__).resolve().parent.parent / "docs" / "figures" / "eccentric_trajectories.png"
APPROACH = dict(r0=[10000.0, 0, 0], v0=[-10.0, 0, 0], rT=[150.0, 0, 0], vT=[-0.1, 0, 0])
CONSTRAINTS = dict(fov_deg=40.0, min_gap=100.0, max_dv=15.0)


def scenario(e, scale=1.0):
    geo = {k: [scale * x for x in v] for k, v in APPROACH.items()}
    target = {"eccentricity": e, "perigee_altitude": 400e3, "true_anomaly_deg": 0.0}
    return gs.Scenario.create(**geo, duration=gs.PAPER_T, target=target, **CONSTRAINTS)


def miss(scn, plan):
    run = gs.simulate_open_loop(scn, plan, gs.NO_ERRORS)
    return float(np.linalg.norm(np.asarray(run.pos_error)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(RESULTS_DIR / "eccentric.json"))
    args = ap.parse_args(argv)
    planned = []
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for e in (0.0, 0.1, 0.5):
        scn = scenario(e)
        t = time.perf_counter()
        res = gs.plan(scn, 6)
        wall = time.perf_counter() - t
        p = res.best
        row = {"eccentricity": e, "total_dv_mps": float(p.total_dv), "max_fov_deg": float(p.max_fov_deg),
               "times_s": np.asarray(p.times).tolist(), "best_stage": gs.STAGES[int(res.stage)],
               "open_loop_miss_m": miss(scn, p), "first_call_s": wall}  # fmt: skip
        planned.append(row)
        print(f"e = {e}: {row['total_dv_mps']:.4f} m/s, max FOV {row['max_fov_deg']:.3f} deg, "
              f"open-loop miss {row['open_loop_miss_m']:.3g} m ({wall:.1f} s)", file=sys.stderr)  # fmt: skip
        tt, r = trajectory(scn, p)
        ax.plot(r[:, 0], r[:, 2], label=f"e = {e:g}: {row['total_dv_mps']:.2f} m/s")
        ax.plot(np.asarray(p.positions)[:, 0], np.asarray(p.positions)[:, 2], "k.", ms=4)
    ax.invert_yaxis()
    ax.set_xlabel("x, V-bar [m]")
    ax.set_ylabel("z, R-bar (toward the Earth) [m]")
    ax.set_title("Paper approach planned on targets at perigee (400 km), Yamanaka-Ankersen")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=130)
    plt.close(fig)

    misses = []
    for scale in (1.0, 0.5, 0.1, 0.05):
        scn = scenario(0.3, scale)
        times = gs.equal_times(scn.duration, 6)
        ya = gs.evaluate(scn, times)
        # CW with the orbit's mean motion sqrt(mu / a^3), as if the orbit were circular.
        cw = gs.evaluate(scn._replace(target=None), times)
        misses.append({"range_m": 10000.0 * scale, "ya_miss_m": miss(scn, ya), "cw_miss_m": miss(scn, cw),
                       "ya_fuel_mps": float(ya.total_dv), "cw_fuel_mps": float(cw.total_dv)})  # fmt: skip
        print(f"{10 * scale:g} km: YA miss {misses[-1]['ya_miss_m']:.4g} m, CW miss {misses[-1]['cw_miss_m']:.4g} m",
              file=sys.stderr)  # fmt: skip
    out = {"benchmark": "eccentric", "machine": machine_info(), "planned": planned, "misses_e0.3": misses}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out} and {FIGURE}", file=sys.stderr)


if __name__ == "__main__":
    main()
