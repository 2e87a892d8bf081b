"""``glideslope sample``: random scenarios for trials and benchmarks."""

from __future__ import annotations

import sys
from pathlib import Path

from ._rows import AXES, VEC_KEYS, write_rows
from ._sampling import sample_scenarios

_SAMPLE_DESCRIPTION = """\
Write COUNT random scenarios (ids s000000, s000001, ...) for trials and benchmarks,
deterministic for a seed. Each one is drawn as follows (LVLH frame, x V-bar, z R-bar):
  direction  any in-plane direction: angle uniform over the full circle in the x-z plane
  far end    1-20 km along it, plus an out-of-plane (y) offset of 1-sigma 20 m
  near end   50-500 m along it, plus a y offset of 1-sigma 10 m
  kind       approach (far end to near end) with probability 60 %, else departure
  speeds     along the line: the fast end at the distance / (300-2000 s), the slow end
             at 0.02-0.3 m/s (the approach starts fast, the departure ends fast)
  duration   uniform from 0.6 to 1.6 (approach) or 1.4 (departure) times the linear
             profile's (b = 1) transfer time, kept within the reachable durations
  impulses   N uniform from 4 to 10
  constraints  none with probability 25 %; otherwise fov_deg 30-90 deg (45 %) or
             20-40 deg (30 %), together with min_gap 0-0.5 x the equal spacing T/(N-1)
             and max_dv 1-3 x the fast end's speed
Altitude is left at its default (400 km) and firing unset (batch --method decides).
Output: JSON lines, or CSV if --out ends in .csv (columns as batch reads them)."""

_SAMPLE_EPILOG = """\
examples:
  glideslope sample --count 100 --out scenarios.jsonl
  glideslope sample --count 10000 --seed 7 --out scenarios.csv
"""


def add_parser(sub):
    """Add the ``sample`` subcommand to an argparse subparsers object."""
    import argparse

    fmt = argparse.RawDescriptionHelpFormatter
    s = sub.add_parser("sample", help="write random scenarios for trials and benchmarks", formatter_class=fmt,
                       description=_SAMPLE_DESCRIPTION, epilog=_SAMPLE_EPILOG)  # fmt: skip
    s.add_argument("--count", type=int, required=True, help="number of scenarios to write, >= 1 (required)")
    s.add_argument("--seed", type=int, default=0,
                   help="seed of NumPy's random generator, any integer >= 0; the same seed and count give "
                        "the same file (default: %(default)s)")  # fmt: skip
    s.add_argument("--out", required=True, help="output file, .jsonl or .csv (format from the extension; required)")
    s.set_defaults(func=cmd_sample)


def cmd_sample(args):
    if args.count < 1:
        from ._cli_common import UsageError

        raise UsageError("--count: must be >= 1")
    rows = sample_scenarios(args.count, args.seed)
    if Path(args.out).suffix.lower() == ".csv":
        flat = []
        for r in rows:
            f = {"id": r["id"]}
            for k in VEC_KEYS:
                f.update({f"{k}_{a}": x for a, x in zip(AXES, r[k])})
            f.update({k: r[k] for k in ("duration", "impulses")})
            f.update({k: r["constraints"].get(k, "") for k in ("fov_deg", "min_gap", "max_dv")})
            flat.append(f)
        write_rows(args.out, flat)
    else:
        write_rows(args.out, rows)
    print(f"wrote {len(rows)} scenarios to {args.out}", file=sys.stderr)
    return 0
