"""``glideslope trade``: fuel against transfer time and against N for one scenario."""

from __future__ import annotations

from pathlib import Path

from ._plan_rows import _planners

MAX_TRADE_DURATIONS = 1000
"""Most durations (and N values) ``glideslope trade`` sweeps."""

_TRADE_DESCRIPTION = """\
Fuel against transfer time and against the number of impulses for one scenario, every
point planned with every stage (grid, refinement, Newton optimisation of the times):
  against T  --durations transfer times evenly spaced from 0.5 to 2 times the scenario's
             duration (clipped to the durations its range-rate profile can reach), with
             the scenario's own N; the fuel-time Pareto front is marked
  against N  each N of --impulses, at the scenario's own duration
The table goes to stdout; trade_T.png, trade_N.png and trade.json go to --out. The
scenario file is the one "glideslope plan" reads (its firing key is not used; a
constraints.fov_margin_deg plans every point inside the tightened cone)."""

_TRADE_EPILOG = """\
example:
  glideslope trade approach.json --out trade --durations 24 --impulses 3,4,5,6,8,10
"""


def add_parser(sub):
    """Add the ``trade`` subcommand to an argparse subparsers object."""
    import argparse

    from ._timing import MAX_IMPULSES

    fmt = argparse.RawDescriptionHelpFormatter
    t = sub.add_parser("trade", help="fuel against T and against N for one scenario, with Pareto plots",
                       formatter_class=fmt, description=_TRADE_DESCRIPTION, epilog=_TRADE_EPILOG)  # fmt: skip
    t.add_argument("scenario", help='scenario JSON file, as for "glideslope plan"')
    t.add_argument(
        "--out", required=True, help="output folder for the PNGs and trade.json, created if missing (required)"
    )
    t.add_argument("--durations", type=int, default=16,
                   help=f"number of transfer times T to plan, 2 to {MAX_TRADE_DURATIONS}, evenly spaced from 0.5 to "
                        "2 times the scenario's duration (default: %(default)s)")  # fmt: skip
    t.add_argument("--impulses", default="4,5,6,7,8",
                   help=f"comma-separated numbers of impulses N to plan at the scenario's duration, each 2 to "
                        f"{MAX_IMPULSES}, at most {MAX_TRADE_DURATIONS} values (default: %(default)s)")  # fmt: skip
    t.set_defaults(func=cmd_trade)


def cmd_trade(args):
    from ._cli_common import UsageError, _load_json, _x64

    _x64()
    from ._io import dumps, scenario_from_dict
    from ._plots import plot_trade
    from ._timing import MAX_IMPULSES
    from ._trade import trade_study

    d = _load_json(args.scenario)
    try:
        scn, N, _ = scenario_from_dict(d)
        try:
            ns = [int(x) for x in args.impulses.split(",")]
        except ValueError:
            raise ValueError(f"--impulses: must be comma-separated integers, got {args.impulses!r}") from None
        if not 2 <= args.durations <= MAX_TRADE_DURATIONS:
            raise ValueError(f"--durations: must be from 2 to {MAX_TRADE_DURATIONS}, got {args.durations}")
        if not 1 <= len(ns) <= MAX_TRADE_DURATIONS:
            raise ValueError(f"--impulses: give 1 to {MAX_TRADE_DURATIONS} values, got {len(ns)}")
        bad = [n for n in ns if not 2 <= n <= MAX_IMPULSES]
        if bad:
            raise ValueError(f"--impulses: each N must be from 2 to {MAX_IMPULSES}, got {bad[0]}")
    except ValueError as e:
        raise UsageError(str(e)) from None
    from ._cli_common import compile_note
    from ._trade import trade_buckets

    # trade_study plans every N in one batch: one program per bucket of N.
    rows = [(None, None, None, n) for n in (N, *ns)]
    compile_note(_planners({("plan", "optimize", scn.target is not None): rows}, True, trade_buckets([N, *ns])))
    res = trade_study(scn, N, n_durations=args.durations, impulses=ns)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    files = plot_trade(res, out)
    (out / "trade.json").write_text(dumps(res.to_dict(), indent=2))
    print(res.table())
    print(f"wrote {', '.join(files + ['trade.json'])} to {out}/")
