"""The ``glideslope`` command line. Every command runs in float64."""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from . import _batch_cli, _montecarlo_cli, _sample_cli, _trade_cli
from ._cli_common import UsageError as UsageError
from ._cli_common import _host_devices as _host_devices
from ._cli_common import _load_json as _load_json
from ._cli_common import _parse_json as _parse_json
from ._cli_common import _x64 as _x64
from ._cli_common import cache_dir as cache_dir
from ._cli_common import compile_message as compile_message
from ._cli_common import compile_note as compile_note
from ._cli_common import one_line
from ._cli_common import split_host_devices as split_host_devices

# ------------------------------------------------------------------------------------------ plan


def _plan_one(d, validate=True, seed=0, note=None):
    """Plan one scenario dict; returns a JSON-ready dict. Raises ValueError on bad input.

    ``note``: optional callable(N) called after the input checks and before the planner
    (firing "search" or "optimize") is first called (the CLI's :func:`compile_note`). An
    explicit firing is only evaluated: a few seconds to compile, and no note, so that an
    input error it finds stays the only line on stderr."""
    import jax.numpy as jnp

    from ._failures import describe_failure
    from ._io import explicit_times, parse_scenario, plan_to_dict
    from ._pipeline import STAGES, plan
    from ._plan import evaluate
    from ._results import RESULTS

    parsed = parse_scenario(d, validate=validate)
    scn, N, (kind, _) = parsed.scenario, parsed.N, parsed.firing
    fov = {"sensor": parsed.sensor, "fov_margin_deg": parsed.fov_margin_deg}
    out = {}
    if scn.target is not None:
        from ._scenario import orbit_summary

        out["dynamics"] = orbit_summary(scn)
    times = explicit_times(parsed)
    if times is not None:
        p = evaluate(scn, jnp.asarray(times, scn.r0.dtype), throw=False)
        code = RESULTS(int(p.result))
        if validate and code in (RESULTS.singular_arc, RESULTS.invalid_input, RESULTS.unreachable_duration):
            # Input the checks above let through but the plan cannot be flown: an input error.
            raise ValueError(describe_failure(p, scn, code))
        out.update(plan_to_dict(p, scn, **fov))
        out["method"] = kind
        return out
    if note is not None:
        note(N, "eccentric target" if scn.target is not None else "")
    res = plan(scn, N, method=kind, seed=seed, throw=False, progress=False)
    out.update(plan_to_dict(res.best, scn, status=res.result, **fov))
    out["method"] = kind
    out["best_stage"] = STAGES[int(res.stage)]
    out["stages"] = {
        "equal": _stage(res.equal),
        "grid": {**_stage(res.grid.plan), "a": float(res.grid.best_a), "n": float(res.grid.best_n),
                 "candidates": int(res.grid.fuel.size), "feasible_candidates": int(res.grid.feasible.sum())},
        "refined": {**_stage(res.refined.plan), "a": float(res.refined.params[0]), "n": float(res.refined.params[1]),
                    **_opt_info(res.refined)},
    }  # fmt: skip
    if kind == "optimize":
        out["stages"]["optimized"] = {**_stage(res.optimized.plan), **_opt_info(res.optimized)}
    return out


def _status(code):
    from ._results import RESULTS

    return RESULTS(int(code)).name


def _stage(p):
    from ._io import _f
    from ._results import RESULTS

    ok = RESULTS(int(p.result)) is RESULTS.ok
    return {"status": _status(p.result), "total_dv": _f(p.total_dv) if ok else None, "feasible": ok,
            "max_fov_deg": _f(p.max_fov_deg) if ok else None,
            "times": [_f(t) for t in p.times] if ok else None}  # fmt: skip


def _opt_info(r):
    import numpy as np

    from ._io import _f

    out = {"iterations": int(r.iterations), "converged": bool(r.converged), "improved": bool(r.improved),
           "stop_reason": r.stop_reason}  # fmt: skip
    if hasattr(r, "final_penalty"):
        out["final_penalty"] = _f(r.final_penalty)
    if hasattr(r, "multipliers"):
        out["kkt_residual"] = _f(r.kkt_residual)
        m = r.multipliers
        vec = lambda x: [_f(v) for v in x]  # noqa: E731
        out["multipliers"] = {
            "fov_mps_per_deg": vec(m.fov), "gap_mps_per_s": vec(m.gap), "dv_mps_per_mps": vec(m.dv),
            "fov_total_mps_per_deg": _f(sum(m.fov)), "active_fov_arcs": [int(i) for i in np.flatnonzero(r.active_fov)],
            "active_gaps": [int(i) for i in np.flatnonzero(r.active_gap)],
            "active_impulses": [int(i) for i in np.flatnonzero(r.active_dv)],
        }  # fmt: skip
    return out


UNITS = {"times": "s", "positions": "m", "dv": "m/s", "dv_norm": "m/s", "total_dv": "m/s", "max_fov_deg": "deg",
         "fov_arc_deg": "deg", "min_gap": "s", "largest_dv": "m/s", "beta": "1 (rho_T ln b)", "b": "1",
         "fov_margin_deg": "deg", "fov_margin_planned_deg": "deg"}  # fmt: skip


def cmd_plan(args):
    _x64()
    d = _load_json(args.scenario)
    try:
        out = _plan_one(d, seed=args.seed, note=compile_note)
    except ValueError as e:
        raise UsageError(str(e)) from None
    from ._io import dumps

    out["units"] = UNITS
    sys.stdout.write(dumps(out, indent=2) + "\n")
    return 0


# ------------------------------------------------------------------------------------- reproduce


TABLE1_TITLE = "Table 1 of Liang, Luo & Tang (2009), from the paper's printed firing times"
_NAMES = {"equal": "equal spacing", "logmap": "log mapping", "optimized": "optimised times"}
_HOW = {"equal": "equal spacing", "logmap": "our grid + optax (a, n)", "optimized": "our Newton times"}


def _row(label, paper, at_paper, ours, digits, tail):
    """One row of the reproduce table: every row has the same label width, so the '|' line up."""
    return f"  {label:<9} | {paper:9.6g} {at_paper:12.{digits}f} | {ours:9.{digits}f}  {tail}"


def table1_lines(table1, printed, ours, grid_best, refined):
    """The lines ``glideslope reproduce`` prints and its CSV rows.

    table1: the paper's columns (:data:`TABLE1`); printed, ours: column -> Plan (ours at the
    paper's times, and our own plans); grid_best: (a, n, fuel) of the grid; refined: (a, n).
    """
    import numpy as np

    hdr = f"  {'':<9} | {'paper':>9} {'ours@paper t':>12} | {'ours':>9}  {'t paper [s]':>11} {'t ours [s]':>10}"
    lines, rows = [], []
    for col, ref in table1.items():
        p, q = printed[col], ours[col]
        lines.append(f"\n{_NAMES[col]}  (ours: {_HOW[col]})")
        lines.append(hdr)
        t_paper = np.asarray(p.times)
        for m in range(len(ref["dv"])):
            lines.append(_row(f"dv{m + 1} m/s", ref["dv"][m], float(p.dv_norm[m]), float(q.dv_norm[m]), 6,
                              f"{t_paper[m]:11.2f} {float(q.times[m]):10.2f}"))  # fmt: skip
            rows.append({"column": col, "impulse": m + 1, "t_paper_s": float(t_paper[m]), "dv_paper_mps": ref["dv"][m],
                         "dv_ours_at_paper_times_mps": float(p.dv_norm[m]), "t_ours_s": float(q.times[m]),
                         "dv_ours_mps": float(q.dv_norm[m])})  # fmt: skip
        saved = ref["total"] - float(q.total_dv)
        lines.append(_row("total m/s", ref["total"], float(p.total_dv), float(q.total_dv), 6,
                          f"saved vs paper: {saved:+.4f} m/s ({100 * saved / ref['total']:+.3f}%)"))  # fmt: skip
        lines.append(_row("max FOV °", ref["max_fov_deg"], float(p.max_fov_deg), float(q.max_fov_deg), 4,
                          f"(limit 20°; ours feasible: {bool(q.feasible)})"))  # fmt: skip
    (ga, gn, gfuel), (a, n) = grid_best, refined
    lines.append(f"\nour log mapping: grid best a = {ga:.1f}, n = {gn:.1f} "
                 f"({gfuel:.6f} m/s; paper a = 8.6, n = 1.3), refined a = {a:.4f}, n = {n:.4f}")  # fmt: skip
    return lines, rows


def cmd_reproduce(args):
    _x64()
    import numpy as np

    from ._cases import TABLE1, paper_approach
    from ._pipeline import PAPER_CONFIG, plan
    from ._plan import evaluate, scenario_beta
    from ._timing import equal_times

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scn = paper_approach()
    beta = scenario_beta(scn)
    printed = {}
    for col, ref in TABLE1.items():
        times = equal_times(scn.duration, 6) if ref["times"] is None else np.asarray(ref["times"])
        printed[col] = evaluate(scn, times, beta)
    print(TABLE1_TITLE, flush=True)
    compile_note(6, "the paper's 90 x 30 grid, then Newton")
    res = plan(scn, 6, method="optimize", config=PAPER_CONFIG, progress=False)
    ours = {"equal": res.equal, "logmap": res.refined.plan, "optimized": res.optimized.plan}
    a, n = float(res.refined.params[0]), float(res.refined.params[1])
    lines, rows = table1_lines(TABLE1, printed, ours, (float(res.grid.best_a), float(res.grid.best_n),
                                                      float(res.grid.best_fuel)), (a, n))  # fmt: skip
    print("\n".join(lines))
    summary = {
        "paper": TABLE1,
        "ours_at_paper_times": {c: _stage(p) | {"dv_norm": [float(x) for x in p.dv_norm]} for c, p in printed.items()},
        "ours": {c: _stage(p) | {"dv_norm": [float(x) for x in p.dv_norm]} for c, p in ours.items()},
        "grid_best": {"a": float(res.grid.best_a), "n": float(res.grid.best_n), "total_dv": float(res.grid.best_fuel)},
        "refined": {"a": a, "n": n},
        "units": {"times": "s", "dv": "m/s", "max_fov_deg": "deg"},
    }
    from ._io import dumps

    (out / "table1.json").write_text(dumps(summary, indent=2))
    with open(out / "table1.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    written = ["table1.csv", "table1.json"]
    try:
        from ._figures import write_figures
    except ImportError:
        write_figures = None
    if write_figures is not None and not args.no_figures:
        written += write_figures(out, res)
    print(f"\nwrote {', '.join(written)} to {out}/")
    return 0


# ------------------------------------------------------------------------------------------ main


_COMMAND_MODULES = (_batch_cli, _sample_cli, _trade_cli, _montecarlo_cli)
"""Modules that add subcommands (batch, sample, trade, montecarlo, in this order), each
through ``add_parser(subparsers)``. They are imported explicitly at the top of this module:
a broken one fails the import of the command line itself, so its commands cannot silently
disappear."""

COMMANDS = ("reproduce", "plan", "batch", "sample", "trade", "montecarlo")
"""Every subcommand :func:`build_parser` registers."""

_HELP = argparse.RawDescriptionHelpFormatter  # descriptions and epilogs keep their lines

_MAIN_EPILOG = """\
examples:
  glideslope reproduce --out out               Table 1 of the paper, CSV, JSON and figures
  glideslope sample --count 100 --out s.jsonl  100 random scenarios
  glideslope batch s.jsonl --out res.jsonl     plan each of them
  glideslope COMMAND --help                    what COMMAND does, its options, an example

Every command runs in float64. reproduce, plan, batch, trade and montecarlo keep compiled
programs in ~/.cache/glideslope_jax (xla and xla-executables), so a second run loads its
planners instead of compiling them (JAX_COMPILATION_CACHE_DIR overrides the folder,
GLIDESLOPE_EXECUTABLE_CACHE=off keeps the planners out; rm -rf ~/.cache/glideslope_jax
clears both); each says on stderr when it starts compiling. On a CPU the tool
makes one XLA host device per core, at most 8 (GLIDESLOPE_HOST_DEVICES=1 turns this off;
a device count already in XLA_FLAGS wins).
Exit codes: 0 done, 2 bad input or argument (the message names the field).
"""

_REPRODUCE_DESCRIPTION = """\
Reproduce Table 1 of Liang, Luo & Tang (2009) on the paper's approach: 10 km to 150 m on
V-bar at 400 km altitude, range rate 10 m/s to 0.1 m/s, T = 4581.91 s, 6 impulses, FOV cone
40 deg, gap at least 100 s, impulses at most 15 m/s. For each column of the table (equal
spacing, log mapping, optimised times) it prints the paper's impulses [m/s], ours at the
paper's printed firing times, and our own plan (the paper's (a, n) grid, refinement and
Newton optimisation of the times), with totals and the largest FOV angle [deg].

The table goes to stdout; table1.csv, table1.json and the figures (PNG) go to --out.
A first run compiles the planner for about 1-2 minutes; later runs reuse the cache."""

_REPRODUCE_EPILOG = """\
examples:
  glideslope reproduce --out out    table on stdout; table1.csv, table1.json, PNGs in out/
  glideslope reproduce --no-figures > table1.txt   table in table1.txt, no figures
"""

SCENARIO_FORMAT = """\
Scenario file (one JSON object): r0, v0, rT, vT (m, m/s; LVLH frame: x V-bar, z R-bar
toward the Earth); altitude (m, default 400000) or mean_motion (rad/s) of a circular
target orbit, or an eccentric one: target {eccentricity (0 <= e < 1), semi_major_axis (m)
or perigee_altitude (m), true_anomaly_deg (at t = 0, deg, default 0)}, planned on the
Yamanaka-Ankersen transition matrix; duration (s, default the b = 1 linear-profile time); impulses (N from 2 to 100, default 6);
constraints {fov_deg (full cone angle, deg), fov_margin_deg (planning margin on the
half-angle, deg, default 0), min_gap (s), max_dv (m/s), axis_angle_deg};
firing: "equal" (default), "search", "optimize", {"logmap": {"a": .., "n": ..}} or
{"times": [0, ..., T]} (s). With fov_margin_deg the planner plans inside the cone of
half-angle fov_deg / 2 - fov_margin_deg; fov_ok and the reported fov_margin_deg (the real
half-angle less the plan's largest FOV angle, deg) are judged against the real cone."""

_PLAN_DESCRIPTION = f"""\
Plan one scenario and print the result as JSON on stdout: status, firing times [s],
impulses [m/s], total dv [m/s], largest FOV angle [deg], and with firing "search" or
"optimize" each stage's plan (equal, grid, refined, optimized) and the optimiser's
multipliers. Units are listed in the result's "units".

{SCENARIO_FORMAT}
"search" plans the (a, n) grid and its refinement; "optimize" adds the Newton
optimisation of the firing times."""

_PLAN_EPILOG = """\
example (the paper's approach, every stage):
  echo '{"r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
         "duration": 4581.91, "impulses": 6, "firing": "optimize",
         "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15}}' > approach.json
  glideslope plan approach.json > result.json
"""


def build_parser():
    """The ``glideslope`` argument parser with every subcommand of :data:`COMMANDS`.

    Builds parsers only: it runs nothing heavy."""
    p = argparse.ArgumentParser(
        prog="glideslope", formatter_class=_HELP, epilog=_MAIN_EPILOG,
        description="Multi-impulse glideslope rendezvous guidance (JAX), after Liang, Luo & Tang (2009).",
    )  # fmt: skip
    sub = p.add_subparsers(
        dest="command",
        required=True,
        metavar="COMMAND",
        help="the command to run; glideslope COMMAND --help tells more",
    )
    r = sub.add_parser("reproduce", help="reproduce Table 1 of the paper (and its figures)", formatter_class=_HELP,
                       description=_REPRODUCE_DESCRIPTION, epilog=_REPRODUCE_EPILOG)  # fmt: skip
    r.add_argument("--out", default="out", metavar="DIR",
                   help="output folder for table1.csv, table1.json and the PNG figures, created if missing "
                        "(default: %(default)s)")  # fmt: skip
    r.add_argument(
        "--no-figures",
        action="store_true",
        help="write only table1.csv and table1.json, not the figures (default: figures are written)",
    )
    r.set_defaults(func=cmd_reproduce)
    q = sub.add_parser("plan", help="plan one scenario from a JSON file; prints the JSON result", formatter_class=_HELP,
                       description=_PLAN_DESCRIPTION, epilog=_PLAN_EPILOG)  # fmt: skip
    q.add_argument("scenario", help="scenario JSON file (format above)")
    q.add_argument("--seed", type=int, default=0,
                   help='seed of the random starts of the firing-time optimisation, any integer; used with '
                        'firing "optimize" only (default: %(default)s)')  # fmt: skip
    q.set_defaults(func=cmd_plan)
    for mod in _COMMAND_MODULES:
        mod.add_parser(sub)
    return p


def main(argv=None):
    _host_devices()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, ValueError) as e:
        print(f"glideslope {args.command}: error: {one_line(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # Run the package's own module, not this copy named __main__: one copy of the command
    # line's module state (UsageError itself lives in _cli_common, shared by every command).
    from glideslope_jax._cli import main as _main

    sys.exit(_main())
