"""How far the field-of-view maximum of grid candidates' arcs is from dense sampling.

``tests/test_kernel.py`` checks :func:`glideslope_jax.arc_fov_max` to 1e-6 deg against
dense sampling on 1,000 arcs of random plans and on grid arcs of two of the rows used here.
A grid's log-map candidates have arcs that random plans rarely give: long ones (up to about
one orbit), some that dive to the target at their end or swing behind it. This takes every
arc of every candidate of the paper's 90 x 30 grid (CW targets) for the rows of
``sample_scenarios(count, seed)``, computes their maxima as ``evaluate`` does (32 samples,
three Newton steps, compact, and the finish of the humps the Newton steps leave short;
``--no-finish``: without the finish, as a search's candidates are searched), and compares
with 100,001-point dense sampling on a selection per row: the ``--largest`` arcs with the
largest maxima below 90 deg, the ``--largest`` largest above it, and ``--random`` random
ones. A positive error is a maximum the kernel reports too low. Dense sampling is itself a
lower bound: about 1e-8 deg below the maximum on most arcs, up to 1e-5 deg on the sharpest
humps (negative errors that small are its own). The dense positions come from the same CW
closed form as the kernel's samples (``CW.sample_positions``): what is measured is the
search, its Newton polish and its finish, not the transition. ``verdicts_wrong`` counts
checked arcs reported within their scenario's half-angle whose dense maximum is above it.

Run: ``python benchmarks/fov_polish_accuracy.py [--count 40] [--no-finish]`` (about 5 minutes
on 2 cores). Writes benchmarks/results/fov_polish_accuracy.json
(fov_polish_accuracy_unfinished.json with ``--no-finish``).
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import glideslope_jax as gs  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
DENSE = 100_001


def _arcs(scn, N):
    """Every arc of every paper-grid candidate, flat, from the candidates' evaluated Plans: a dict
    of what arc_fov_max takes (t_start, dts, start, v_plus, end)."""
    table = gs.plan_table(scn, gs.scenario_beta(scn), scn.duration)
    aa, nn = np.meshgrid(gs.PAPER_A, gs.PAPER_N, indexing="ij")
    times = jax.vmap(lambda a, n: gs.logmap_times(scn.duration, N, a, n))(
        jnp.asarray(aa.ravel()), jnp.asarray(nn.ravel())
    )
    plans, _ = jax.jit(lambda t: gs.evaluate_candidates(scn, t, table, gs.FOV_SAMPLES))(times)
    comp = lambda a: tuple(a[:, :, i].reshape(-1) for i in range(3))  # noqa: E731
    return {
        "t_start": plans.times[:, :-1].reshape(-1), "dts": jnp.diff(plans.times, axis=1).reshape(-1),
        "start": comp(plans.positions[:, :-1]), "v_plus": comp(plans.v_plus[:, :-1]), "end": comp(plans.positions[:, 1:]),
    }  # fmt: skip


@functools.partial(jax.jit, static_argnames="finish")
def _refined(dyn, a, axis, finish=True):
    """The arcs' maxima as evaluate computes them (compact search) [rad]."""
    return gs.arc_fov_max(
        dyn, a["t_start"], a["dts"], a["start"], a["v_plus"], a["end"], axis, gs.FOV_SAMPLES, compact=True,
        finish=finish,
    )[0]  # fmt: skip


@jax.jit
def _dense(dyn, t0, dt, r, v, axis):
    """One arc's largest angle over DENSE equally spaced times [rad]."""
    one = lambda x: x[None]  # noqa: E731
    px, py, pz = dyn.sample_positions(one(t0), one(dt), tuple(map(one, r)), tuple(map(one, v)), DENSE)
    return jnp.max(gs.los_angle(jnp.stack([px[0], py[0], pz[0]], axis=-1), axis))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=40, help="sampled rows")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--largest", type=int, default=200)
    ap.add_argument("--random", type=int, default=100)
    ap.add_argument("--no-finish", action="store_true", help="the Newton steps' maxima, unfinished")
    args = ap.parse_args(argv)

    rows, report = gs.sample_scenarios(args.count, seed=args.seed), []
    for i, row in enumerate(rows):
        scn, N, _ = gs.scenario_from_dict(row)
        if "target" in row:
            continue  # an eccentric target (none at the defaults): CW arcs only
        dyn, axis = gs.CW(scn.mean_motion), scn.axis
        fl = _arcs(scn, N)
        got = np.degrees(np.asarray(_refined(dyn, fl, axis, finish=not args.no_finish)))
        ok = np.isfinite(got)
        below, above = np.where(ok & (got < 90))[0], np.where(ok & (got >= 90))[0]
        rng = np.random.default_rng(i)
        pick = np.unique(np.concatenate([
            below[np.argsort(-got[below])[: args.largest]], above[np.argsort(-got[above])[: args.largest]],
            rng.choice(np.where(ok)[0], min(args.random, int(ok.sum())), replace=False),
        ]))  # fmt: skip

        ref = np.degrees(np.array([
            float(_dense(dyn, fl["t_start"][k], fl["dts"][k], tuple(c[k] for c in fl["start"]), tuple(c[k] for c in fl["v_plus"]),
                         axis))
            for k in pick
        ]))  # fmt: skip
        err = ref - got[pick]
        low = got[pick] < 90
        worst = int(np.argmax(err))
        entry = {
            "row": i, "N": int(N), "half_angle_deg": float(np.degrees(scn.fov) / 2), "arcs": int(ok.sum()),
            "checked": len(pick), "worst_below_90_deg": float(err[low].max()) if low.any() else None,
            "worst_deg": float(err[worst]), "worst_at_deg": float(got[pick][worst]),
            "worst_arc_orbits": float(fl["dts"][pick[worst]] * dyn.mean_motion / (2 * np.pi)),
            "over_1e-6_below_90": int(np.sum(err[low] > 1e-6)), "over_1e-6": int(np.sum(err > 1e-6)),
            # The verdicts at stake: an arc reported within the cone whose true maximum is not.
            "lowest_reported_over_1e-6_deg": float(got[pick][err > 1e-6].min()) if np.any(err > 1e-6) else None,
            "verdicts_wrong": int(np.sum((got[pick] <= np.degrees(scn.fov) / 2) & (ref > np.degrees(scn.fov) / 2))),
        }  # fmt: skip
        report.append(entry)
        under = "-" if entry["worst_below_90_deg"] is None else f"{entry['worst_below_90_deg']:.1e}"
        print(
            f"row {i:2d} N={N:2d} half-angle {entry['half_angle_deg']:5.1f} deg: worst {entry['worst_deg']:.1e} deg "
            f"at {entry['worst_at_deg']:6.2f} deg; below 90 deg {under} deg, "
            f"{entry['over_1e-6_below_90']} of {int(low.sum())} checked over 1e-6",
            flush=True,
        )
    below = [r["worst_below_90_deg"] for r in report if r["worst_below_90_deg"] is not None]
    summary = {
        "rows": len(report),
        "rows_over_1e-6_below_90": sum(r["over_1e-6_below_90"] > 0 for r in report),
        "rows_over_1e-6": sum(r["over_1e-6"] > 0 for r in report),
        "worst_below_90_deg": max(below),
        "worst_deg": max(r["worst_deg"] for r in report),
        "lowest_reported_over_1e-6_deg": min(
            (r["lowest_reported_over_1e-6_deg"] for r in report if r["lowest_reported_over_1e-6_deg"] is not None),
            default=None,
        ),
        "verdicts_wrong": sum(r["verdicts_wrong"] for r in report),
    }
    print(json.dumps(summary))
    RESULTS.mkdir(exist_ok=True)
    out = {
        "benchmark": "fov_polish_accuracy",
        "count": args.count,
        "seed": args.seed,
        "finish": not args.no_finish,
        "summary": summary,
        "rows": report,
    }
    name = "fov_polish_accuracy_unfinished.json" if args.no_finish else "fov_polish_accuracy.json"
    (RESULTS / name).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
