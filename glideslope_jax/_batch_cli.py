"""``glideslope batch``, ``glideslope sample`` and ``glideslope trade``."""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._sampling import sample_scenarios as sample_scenarios

VEC_KEYS = ("r0", "v0", "rT", "vT")
MAX_TRADE_DURATIONS = 1000
"""Most durations (and N values) ``glideslope trade`` sweeps."""
AXES = ("x", "y", "z")
CSV_CONSTRAINTS = ("fov_deg", "fov_margin_deg", "min_gap", "max_dv", "axis_angle_deg")
"""The constraint columns of a batch CSV file."""


_BATCH_DESCRIPTION = """\
Plan many scenarios: one output row per input row, in input order, each with its id and
status (ok, unreachable_duration, infeasible_constraints, invalid_input, singular_arc,
not_converged). A row that cannot be read or fails the input checks gets invalid_input
(or unreachable_duration), null numbers and an error message; it never stops the batch
or changes another row. Counts per status and fuel quantiles go to stderr at the end.

Input: .jsonl, one scenario object per line as for "glideslope plan" plus an "id"; or
.csv with columns id, r0_x, r0_y, r0_z, v0_x, ..., vT_z (m, m/s), duration (s), altitude
(m), mean_motion (rad/s), target_eccentricity, target_semi_major_axis (m) or
target_perigee_altitude (m), target_true_anomaly_deg (deg) for an eccentric target,
impulses, fov_deg (deg), fov_margin_deg (deg), min_gap (s), max_dv (m/s), axis_angle_deg
and firing (a word or a JSON object); leave optional cells empty. A row with fov_margin_deg is planned inside the cone of half-angle fov_deg / 2 -
fov_margin_deg and checked against the real one.
Output: CSV if --out ends in .csv, else JSON lines: the plan (times [s], impulses [m/s],
total_dv [m/s], max_fov_deg [deg], fov_margin_deg = the real half-angle less max_fov_deg
[deg]), each stage's total dv, the grid's (a, n) and the optimiser's iterations and KKT
residual. Planned rows of every N share a few compiled planners (N = 3 to 6 one, 7 to 10
the next, ...: glideslope_jax.BUCKETS); before each group it says on stderr what it plans."""

_BATCH_EPILOG = """\
examples:
  glideslope sample --count 1000 --seed 1 --out scenarios.jsonl
  glideslope batch scenarios.jsonl --out results.jsonl
  glideslope batch scenarios.csv --out results.csv --method search --chunk 128
"""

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
    """Add the ``batch``, ``sample`` and ``trade`` subcommands to an argparse subparsers object."""
    import argparse

    from ._batch import BUCKETS
    from ._timing import MAX_IMPULSES

    fmt = argparse.RawDescriptionHelpFormatter
    b = sub.add_parser("batch", help="plan many scenarios (JSON lines or CSV) into one output row each",
                       formatter_class=fmt, description=_BATCH_DESCRIPTION, epilog=_BATCH_EPILOG)  # fmt: skip
    b.add_argument("scenarios", help="input .jsonl (one scenario object per line, with an id) or .csv (format above)")
    b.add_argument("--out", required=True, help="output file, .csv or .jsonl (format from the extension; required)")
    b.add_argument("--method", choices=("search", "optimize"), default="optimize",
                   help="stages for rows without a firing key: search = (a, n) grid and its refinement, "
                        "optimize = those and the Newton optimisation of the times (default: %(default)s)")  # fmt: skip
    b.add_argument("--chunk", type=int, default=64,
                   help="rows planned per compiled chunk, rounded down to a multiple of 4 x the XLA device count; "
                        "bounds memory, and each size compiles once (default: %(default)s)")  # fmt: skip
    b.add_argument("--seed", type=int, default=0,
                   help="seed of the random starts of the firing-time optimisation (method optimize), any integer "
                        "(default: %(default)s)")  # fmt: skip
    b.add_argument("--flush-every", type=int, default=FLUSH_EVERY, metavar="ROWS",
                   help="rows planned between two writes of the output: memory is bounded by this many "
                        "rows, and a killed run loses at most these (default: %(default)s)")  # fmt: skip
    b.add_argument("--resume", action="store_true",
                   help="continue a run that stopped (killed, out of time): keep the whole blocks of rows already in "
                        "--out, redo the rest (a half-written last line too); give the same --flush-every and "
                        "--chunk, and the file ends with exactly the rows of an uninterrupted run")  # fmt: skip
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (e.g. tcp://10.0.0.5:8786) whose workers plan the chunks as tasks, "
                        "each compiling the planner once; rows come back in order, a lost worker's chunks are "
                        "rerun; needs pip install \"glideslope_jax[dask]\" (default: plan here)")  # fmt: skip
    b.add_argument("--distributed", action="store_true",
                   help="run as one process of a jax.distributed job (start the same command in every process): "
                        "each plans its share of the chunks on its own devices, process 0 writes --out; the "
                        "coordinator comes from the launcher (SLURM, Open MPI) or --coordinator (default: one "
                        "process)")  # fmt: skip
    b.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="with --distributed: the job's coordinator, process 0's address (default: from the launcher)",
    )
    b.add_argument(
        "--num-processes",
        type=int,
        metavar="P",
        help="with --distributed: the job's number of processes (default: from the launcher)",
    )
    b.add_argument(
        "--process-id",
        type=int,
        metavar="I",
        help="with --distributed: this process's index, 0 to P - 1 (default: from the launcher)",
    )
    b.add_argument("--buckets", metavar="N,N,...",
                   help="slot counts of the mixed-N planners, comma-separated integers from 2 to "
                        f"{MAX_IMPULSES}: rows with N impulses share the program of the smallest one >= N "
                        f"(default: glideslope_jax.BUCKETS, {','.join(map(str, BUCKETS))})")  # fmt: skip
    b.add_argument("--full", action="store_true",
                   help="no effect, kept so that old command lines still work: the default configuration "
                        "already plans every stage at full quality")  # fmt: skip
    b.set_defaults(func=cmd_batch)
    s = sub.add_parser("sample", help="write random scenarios for trials and benchmarks", formatter_class=fmt,
                       description=_SAMPLE_DESCRIPTION, epilog=_SAMPLE_EPILOG)  # fmt: skip
    s.add_argument("--count", type=int, required=True, help="number of scenarios to write, >= 1 (required)")
    s.add_argument("--seed", type=int, default=0,
                   help="seed of NumPy's random generator, any integer >= 0; the same seed and count give "
                        "the same file (default: %(default)s)")  # fmt: skip
    s.add_argument("--out", required=True, help="output file, .jsonl or .csv (format from the extension; required)")
    s.set_defaults(func=cmd_sample)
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


# ------------------------------------------------------------------------------------ reading


class BadLine(NamedTuple):
    """A line of a scenario file that could not be read as a row; plan_rows turns it into that
    row's ``invalid_input`` with ``error``."""

    error: str


def read_rows(path):
    """Rows of a .jsonl or .csv scenario file as dicts (CSV columns flattened as r0_x, ...).

    A line that cannot be read (invalid UTF-8, malformed JSON, nested too deeply, a bad CSV
    value) becomes a :class:`BadLine` in its place, so it costs only its own row.
    """
    return list(iter_rows(path))


def iter_rows(path):
    """:func:`read_rows` one row at a time (memory bounded by a row, not the file); the file
    is opened before the first row is asked for, so an unreadable one fails at once."""
    from ._cli_common import UsageError

    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 (closed by the generator)
    except OSError as e:
        raise UsageError(f"{path}: cannot read ({e.strerror})") from None
    return _csv_rows(f) if p.suffix.lower() == ".csv" else _jsonl_rows(f)


def _jsonl_rows(f):
    with f:
        for i, raw in enumerate(f, 1):
            if i == 1 and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            raw = raw.rstrip(b"\r\n")
            if raw.strip():
                yield _read_line(raw, i)


def _csv_rows(f):
    # Undecodable bytes survive as lone surrogates, so that only their own row fails.
    import io

    with io.TextIOWrapper(f, encoding="utf-8-sig", errors="surrogateescape", newline="") as text:
        reader = csv.DictReader(text)
        try:
            for r in reader:
                i = reader.line_num
                vals = [v for v in r.values() if isinstance(v, str)] + [k for k in r if isinstance(k, str)]
                if any(any("\udc80" <= ch <= "\udcff" for ch in v) for v in vals):
                    yield BadLine(f"line {i}: not valid UTF-8")
                    continue
                try:
                    yield _row_from_csv(r)
                except (ValueError, TypeError, OverflowError, RecursionError) as e:
                    yield BadLine(f"line {i}: {' '.join(str(e).split())}")
        except csv.Error as e:
            yield BadLine(f"line {reader.line_num}: malformed CSV: {e}")


def _read_line(raw: bytes, i: int):
    try:
        line = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        return BadLine(f"line {i}: not valid UTF-8 (byte 0x{raw[e.start]:02x} at column {e.start + 1})")
    try:
        return json.loads(line)
    except json.JSONDecodeError as e:
        return BadLine(f"line {i}: malformed JSON at column {e.colno}: {e.msg}")
    except RecursionError:
        return BadLine(f"line {i}: JSON nested too deeply to read")
    except ValueError as e:  # an integer literal with more digits than Python reads, ...
        return BadLine(f"line {i}: unreadable JSON: {' '.join(str(e).split())}")


def _num(v):
    if v is None or v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return v


def _int(name, v):
    try:
        x = float(v)
    except ValueError:
        raise ValueError(f"{name}: must be an integer, got {v!r}") from None
    if not (x.is_integer() and abs(x) < 2**53):
        raise ValueError(f"{name}: must be an integer, got {v!r}")
    return int(x)


def _row_from_csv(r):
    d = {}
    for k in VEC_KEYS:
        d[k] = [_num(r.get(f"{k}_{a}")) for a in AXES]
    for k in ("duration", "altitude", "mean_motion"):
        if r.get(k) not in (None, ""):
            d[k] = _num(r[k])
    from ._scenario import TARGET_KEYS

    target = {k: _num(r[f"target_{k}"]) for k in TARGET_KEYS if r.get(f"target_{k}") not in (None, "")}
    if target:
        d["target"] = target
    if r.get("impulses") not in (None, ""):
        d["impulses"] = _int("impulses", r["impulses"])
    cons = {k: _num(r[k]) for k in CSV_CONSTRAINTS if r.get(k) not in (None, "")}
    if cons:
        d["constraints"] = cons
    if r.get("firing"):
        f = r["firing"]
        try:
            d["firing"] = json.loads(f) if f.startswith("{") else f
        except json.JSONDecodeError as e:
            raise ValueError(f"firing: malformed JSON: {e.msg}") from None
    if r.get("id") not in (None, ""):
        d["id"] = r["id"]
    return d


# -------------------------------------------------------------------------------------- batch


def plan_rows(rows, method="optimize", chunk=64, seed=0, config=None, progress=None, log=None, offset=0,
              announced=None, client=None, buckets=None):  # fmt: skip
    """Plan scenario dicts; returns one result dict per row, in order, each with id and status.

    Search/optimize rows of every N go through one :func:`plan_batch` call per method (it
    buckets them by N, :data:`glideslope_jax.BUCKETS`), rows with explicit firing (equal,
    logmap, times) through one :func:`evaluate_batch` per N. A row that
    fails the input checks (as ``glideslope plan`` would reject it) never reaches the solver:
    it gets status ``invalid_input`` (or ``unreachable_duration``), null numbers and the
    check's message in ``error``, so it cannot change any other row. Every row whose status
    is not ok has null numbers and an ``error``. A row with ``constraints.fov_margin_deg`` is
    planned inside the tightened cone; its ``fov_ok`` and ``fov_margin_deg`` are judged
    against the real one (:func:`glideslope_jax._io.plan_to_dict`).

    ``log``: optional callable(message) told, before any group is planned, which planners
    compile (when any row is planned, not only evaluated), and before each group its N,
    size and place (the CLI prints these to stderr). ``offset``: the first row's index in the
    whole input (a row without an id gets its index as id). ``announced``: optional set of
    the planners already announced to ``log`` (updated; a streamed batch says it once).
    ``client``: a Dask client whose workers plan the chunks (:func:`glideslope_jax.plan_batch`).
    ``buckets``: the mixed-N planners' slot counts (default :data:`glideslope_jax.BUCKETS`).
    """
    from ._batch import evaluate_batch, plan_batch, stack_scenarios, trim_plan
    from ._io import _f, failed_row, firing_times, parse_scenario, plan_to_dict
    from ._pipeline import STAGES, SolverConfig, bucket_supported
    from ._plan import Plan
    from ._results import RESULTS
    from ._scenario import UnreachableDurationError

    config = SolverConfig() if config is None else config
    out = [None] * len(rows)
    groups = {}
    for i, d in enumerate(rows):
        rid = d.get("id", offset + i) if isinstance(d, dict) else offset + i
        try:
            if isinstance(d, BadLine):
                raise ValueError(d.error)
            if isinstance(d, dict) and "firing" not in d:
                d = {**d, "firing": method}
            parsed = parse_scenario(d)
            scn, N, (kind, payload) = parsed.scenario, parsed.N, parsed.firing
            times = None if kind in ("search", "optimize") else firing_times(scn, N, kind, payload)
        except UnreachableDurationError as e:
            out[i] = {"id": rid, **failed_row(RESULTS.unreachable_duration.name, _line(e))}
            continue
        except (ValueError, TypeError, OverflowError, RecursionError) as e:
            out[i] = {"id": rid, **failed_row(RESULTS.invalid_input.name, _line(e))}
            continue
        # Planned rows of every N share one group (the batch planner buckets them by N);
        # circular and eccentric targets are planned apart (CW and Yamanaka-Ankersen programs).
        ecc = scn.target is not None
        key = ("plan", kind, ecc) if kind in ("search", "optimize") else ("eval", N, ecc)
        groups.setdefault(key, []).append((i, rid, scn, N, times, {"sensor": parsed.sensor,
                                                                    "fov_margin_deg": parsed.fov_margin_deg}))  # fmt: skip
    planned = _planners(groups, bucket_supported(config), buckets)
    if announced is not None:
        methods = tuple(sorted({k[1] for k in groups if k[0] == "plan"}))
        planned = [n for n in planned if (n, methods) not in announced]
        announced.update((n, methods) for n in planned)
    if log is not None and planned:
        from ._cli_common import compile_message

        log(compile_message(planned))
    for g, ((what, arg, ecc), items) in enumerate(groups.items(), 1):
        if log is not None:
            target = "eccentric target; " if ecc else ""
            if what == "eval":
                log(f"N={arg}: {len(items)} row{'s' * (len(items) != 1)} (explicit firing, evaluated; "
                    f"{target}group {g} of {len(groups)})")  # fmt: skip
            else:
                ns = sorted({it[3] for it in items})
                span = f"N={ns[0]}" if len(ns) == 1 else f"N from {ns[0]} to {ns[-1]}"
                log(f"{span}: {len(items)} row{'s' * (len(items) != 1)} ({arg}; {target}group {g} of {len(groups)})")
        scns = stack_scenarios([s for _, _, s, _, _, _ in items])
        if what == "eval":
            plans = evaluate_batch(scns, np.stack([t for _, _, _, _, t, _ in items]), progress=progress)
            for j, (i, rid, scn, _, _, fov) in enumerate(items):
                p = Plan(*(np.asarray(x)[j] for x in plans))
                out[i] = {"id": rid, **plan_to_dict(p, scn, **fov), "method": "evaluate"}
            continue
        Ns = np.array([it[3] for it in items])
        b = plan_batch(scns, Ns, method=arg, config=config, seed=seed, chunk=chunk, progress=progress, client=client,
                       buckets=buckets)  # fmt: skip
        for j, (i, rid, scn, N, _, fov) in enumerate(items):
            p = trim_plan(Plan(*(np.asarray(x)[j] for x in b.best)), N)
            row = {"id": rid, **plan_to_dict(p, scn, status=int(b.status[j]), **fov)}
            ok = row["status"] == RESULTS.ok.name
            row["method"] = arg
            row["best_stage"] = STAGES[int(b.stage[j])] if ok else None
            for s, v in zip(STAGES, b.stage_dv[j]):
                row[f"{s}_total_dv"] = _f(v) if ok else None
            row["grid_a"], row["grid_n"] = (_f(b.grid_an[j, 0]), _f(b.grid_an[j, 1])) if ok else (None, None)
            row["iterations"] = int(b.iterations[j])
            row["final_penalty"] = _f(b.final_penalty[j]) if ok else None
            row["kkt_residual"] = _f(b.kkt_residual[j]) if ok else None
            row["converged"] = bool(b.converged[j])
            out[i] = row
    return out


def _planners(groups, share, buckets=None):
    """Names of the planners plan_batch compiles for the planned groups ("N<=10" for a bucket,
    "N=6" for a bucket whose rows share one N: it runs that N's program), in slot order."""
    from ._batch import bucket_of

    names = set()
    for k, items in groups.items():
        if k[0] != "plan":
            continue
        by = {}
        for it in items:
            by.setdefault(bucket_of(it[3], buckets) if share else it[3], set()).add(it[3])
        tag = " (eccentric target)" if len(k) > 2 and k[2] else ""
        for b, ns in by.items():
            names.add((b, f"N<={b}{tag}") if len(ns) > 1 else (min(ns), f"N={min(ns)}{tag}"))
    return [name for _, name in sorted(names)]


def _line(e):
    return " ".join(str(e).split())


def _flatten(row):
    from ._io import dumps

    flat = {}
    for k, v in row.items():
        if isinstance(v, list) and v and isinstance(v[0], list):
            for m, vec in enumerate(v):
                for a, x in zip(AXES, vec):
                    flat[f"{k}_{m}_{a}"] = x
        elif isinstance(v, list):
            for m, x in enumerate(v):
                flat[f"{k}_{m}"] = x
        elif isinstance(v, dict):
            flat[k] = dumps(v)
        else:
            flat[k] = v
    return flat


def write_rows(path, rows):
    """Rows to .csv or .jsonl; strict JSON (a non-finite number is written as null)."""
    from ._io import dumps

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".csv":
        flat = [_flatten(r) for r in rows]
        cols = []
        for r in flat:
            cols += [k for k in r if k not in cols]
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            w.writerows(flat)
    else:
        with open(p, "w") as f:
            for r in rows:
                f.write(dumps(r) + "\n")


FLUSH_EVERY = 2048
"""Rows ``glideslope batch`` plans between two writes of its output (``--flush-every``)."""


def cmd_batch(args):
    from ._cli_common import UsageError, _x64

    if args.flush_every < 1:
        raise UsageError(f"--flush-every: must be >= 1, got {args.flush_every}")
    buckets = _buckets(args.buckets)
    out = Path(args.out)
    # Results stream to JSON lines as each block is planned (to OUT, or for a CSV to a part
    # file beside it, turned into the CSV at the end): a killed run keeps what it wrote.
    part = out.with_name(out.name + ".part.jsonl") if out.suffix.lower() == ".csv" else out
    src = Path(args.scenarios)
    for p in {out, part}:
        if p.exists() and src.exists() and p.samefile(src):
            raise UsageError(f"--out: {args.out} is the input file; write the results to another file")
    _x64()
    if args.scheduler and args.distributed:
        raise UsageError("--scheduler, --distributed: give one or the other (a Dask cluster or a jax.distributed job)")
    # In a jax.distributed job every process reads the whole input and plans its share of
    # each block's chunks; process 0 alone writes the output and the summary.
    writer = _join_distributed(args) if args.distributed else True
    from ._executor import _progress, summarize
    from ._results import RESULTS

    total = sum(1 for _ in iter_rows(args.scenarios))
    done = _resume_point(part, args.scenarios, total, args.flush_every) if args.resume else _Done([], [], [])
    if writer and (not args.resume or not part.exists()):
        part.parent.mkdir(parents=True, exist_ok=True)
        part.write_bytes(b"")
    status = [RESULTS[x] for x in done.status]
    fuel = list(done.fuel)
    if args.resume:
        _stderr(f"--resume: {len(done.ids)} of {total} rows kept from {part}; planning the other "
                f"{total - len(done.ids)}")  # fmt: skip
    bar = _progress(total, "planning", None if writer else False)
    if bar is not None:
        bar.update(len(done.ids))
    rows = iter_rows(args.scenarios)
    for _ in range(len(done.ids)):
        next(rows)
    announced = set()
    client = _dask_client(args.scheduler) if args.scheduler else None
    t0 = time.perf_counter()
    start = len(done.ids)
    while True:
        block = [r for _, r in zip(range(args.flush_every), rows)]
        if not block:
            break
        span = f"rows {start + 1}-{start + len(block)} of {total}: " if total > args.flush_every else ""
        log = (lambda m, span=span: _stderr(span + m)) if writer else None
        res = plan_rows(block, args.method, args.chunk, args.seed, None, progress=bar, log=log, offset=start,
                        announced=announced, client=client, buckets=buckets)  # fmt: skip
        if writer:
            _append_lines(part, res)
        status += [RESULTS[r["status"]] for r in res]
        fuel += [r.get("total_dv") or np.nan for r in res]
        start += len(block)
        if bar is not None:
            bar.update(start - bar.n)  # rows that failed their checks never reach a planner
    dt = time.perf_counter() - t0
    if client is not None:
        client.close()
    if bar is not None:
        bar.close()
    if not writer:
        return 0
    if part != out:
        _jsonl_to_csv(part, out)
        part.unlink()
    print(summarize(np.array(status), np.array(fuel, float)), file=sys.stderr)
    planned = total - len(done.ids)
    print(f"  {planned} rows in {dt:.1f} s ({planned / max(dt, 1e-9):.1f} scenarios/s, compilation included)"
          + (f", {len(done.ids)} from the earlier run" if done.ids else "") + f"; wrote {args.out}",
          file=sys.stderr)  # fmt: skip
    return 0


def _buckets(text):
    """``--buckets``: a tuple of slot counts, or None (the library's BUCKETS)."""
    if text is None:
        return None
    from ._cli_common import UsageError
    from ._timing import MAX_IMPULSES

    try:
        buckets = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--buckets: must be comma-separated integers, got {text!r}") from None
    bad = [n for n in buckets if not 2 <= n <= MAX_IMPULSES]
    if bad:
        raise UsageError(f"--buckets: each slot count must be from 2 to {MAX_IMPULSES}, got {bad[0]}")
    return buckets


def _join_distributed(args):
    """Join the jax.distributed job this process belongs to (the coordinator from the options,
    else from the launcher's environment as jax.distributed.initialize finds it: SLURM, Open
    MPI, ...); True for process 0, the one that writes. A usage error when no job is found."""
    import jax

    from ._cli_common import UsageError

    # Before anything asks JAX for its devices: initialize() must come before the backend starts.
    if not jax.distributed.is_initialized():
        jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU collectives
        try:
            jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=args.num_processes,
                                       process_id=args.process_id)  # fmt: skip
        except (ValueError, RuntimeError) as e:
            raise UsageError(f"--distributed: cannot join a jax.distributed job: {_line(e)}") from None
    me, P = jax.process_index(), jax.process_count()
    if me == 0:
        _stderr(f"--distributed: process 0 of {P} ({len(jax.local_devices())} local device"
                f"{'s' * (len(jax.local_devices()) != 1)} each); this process writes {args.out}")  # fmt: skip
    return me == 0


def _dask_client(address):
    """A ``distributed.Client`` of the scheduler at ``address``; a usage error if Dask is not
    installed or the scheduler does not answer."""
    from ._cli_common import UsageError

    try:
        from distributed import Client
    except ImportError:
        raise UsageError('--scheduler: needs Dask: pip install "glideslope_jax[dask]"') from None
    try:
        # Dask's own connect timeout (distributed.comm.timeouts.connect, 30 s by default).
        client = Client(address)
    except (OSError, TimeoutError, ValueError) as e:
        raise UsageError(f"--scheduler: cannot reach {address}: {_line(e)}") from None
    workers = len(client.scheduler_info().get("workers", {}))
    _stderr(f"--scheduler: {address}, {workers} worker{'s' * (workers != 1)}; chunks of rows are its tasks")
    return client


class _Done(NamedTuple):
    ids: list
    status: list
    fuel: list


def _row_id(d, i):
    return d.get("id", i) if isinstance(d, dict) else i


def _resume_point(part: Path, scenarios, total: int, block: int) -> _Done:
    """The rows of ``part`` that a resumed run keeps: its complete lines, each checked to be
    the result of the input row in its place (else a UsageError: the output belongs to
    another input, and nothing is changed), cut back to a whole number of ``block`` rows
    (the rest, and a last line a killed run left half written, are planned again), so that
    every block is planned with the same rows as in an uninterrupted run, bit for bit."""
    from ._cli_common import UsageError
    from ._io import dumps
    from ._results import RESULTS

    done = _Done([], [], [])
    if not part.exists():
        return done
    ends = []  # byte offset after each complete line
    with open(part, "rb") as f:
        pos = 0
        for k, raw in enumerate(f, 1):
            if not raw.endswith(b"\n"):
                break  # half written by a killed run: redone
            try:
                r = json.loads(raw)
                rid, st = r["id"], RESULTS[r["status"]].name
            except (ValueError, KeyError, TypeError):
                raise UsageError(f"--resume: line {k} of {part} is not a result row of glideslope batch; "
                                 "plan without --resume to overwrite it") from None  # fmt: skip
            done.ids.append(rid)
            done.status.append(st)
            done.fuel.append(r.get("total_dv") or np.nan)
            pos += len(raw)
            ends.append(pos)
    if len(done.ids) > total:
        raise UsageError(f"--resume: {part} has {len(done.ids)} rows, {scenarios} only {total}: the output "
                         "belongs to another input (plan without --resume)")  # fmt: skip
    for i, (d, rid) in enumerate(zip(iter_rows(scenarios), done.ids)):
        if dumps(_row_id(d, i)) != dumps(rid):
            raise UsageError(f"--resume: line {i + 1} of {part} is row {rid!r}, but row {i + 1} of {scenarios} "
                             f"is {_row_id(d, i)!r}: the output belongs to another input (plan without --resume)")  # fmt: skip
    keep = len(done.ids) if len(done.ids) == total else len(done.ids) // block * block
    size = ends[keep - 1] if keep else 0
    if size < part.stat().st_size:
        with open(part, "r+b") as f:
            f.truncate(size)
    return _Done(done.ids[:keep], done.status[:keep], done.fuel[:keep])


def _append_lines(path: Path, rows):
    """Append result rows as JSON lines and make them durable before planning on."""
    import os

    from ._io import dumps

    with open(path, "ab") as f:
        f.write(b"".join((dumps(r) + "\n").encode() for r in rows))
        f.flush()
        os.fsync(f.fileno())


def _jsonl_to_csv(src: Path, dst: Path):
    """The streamed JSON lines as the CSV ``write_rows`` writes (columns: the union of every
    row's, in order of appearance), two passes over the file, then one rename."""
    cols = {}
    with open(src, "rb") as f:
        for raw in f:
            for k in _flatten(json.loads(raw)):
                cols.setdefault(k, None)
    tmp = dst.with_name(dst.name + ".tmp")
    with open(src, "rb") as f, open(tmp, "w", newline="") as g:
        w = csv.DictWriter(g, fieldnames=list(cols))
        w.writeheader()
        for raw in f:
            w.writerow(_flatten(json.loads(raw)))
    tmp.replace(dst)


def _stderr(message):
    print(message, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------- sample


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


# -------------------------------------------------------------------------------------- trade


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
    return 0
