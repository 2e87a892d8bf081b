"""``glideslope batch``: plan a file of scenarios into one result row each, streamed to the
output block by block (``--resume`` continues a killed run), on this machine, a Dask cluster
or a jax.distributed job.

The rows' reading and writing are in :mod:`._rows`, their planning in :mod:`._plan_rows`, the
resume point in :mod:`._batch_resume`; ``glideslope sample`` and ``glideslope trade`` are
:mod:`._sample_cli` and :mod:`._trade_cli`. Every name this module had is importable from it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

# What it uses, and (``x as x``) the names this module had before the split, importable
# from here as before.
from ._batch_resume import _Done, _resume_point
from ._batch_resume import _row_id as _row_id
from ._cli_common import one_line
from ._plan_rows import _planners as _planners
from ._plan_rows import plan_rows
from ._rows import AXES as AXES
from ._rows import CSV_CONSTRAINTS as CSV_CONSTRAINTS
from ._rows import VEC_KEYS as VEC_KEYS
from ._rows import BadLine as BadLine
from ._rows import _append_lines, _jsonl_to_csv, iter_rows
from ._rows import _csv_rows as _csv_rows
from ._rows import _flatten as _flatten
from ._rows import _int as _int
from ._rows import _jsonl_rows as _jsonl_rows
from ._rows import _num as _num
from ._rows import _read_line as _read_line
from ._rows import _row_from_csv as _row_from_csv
from ._rows import read_rows as read_rows
from ._rows import write_rows as write_rows
from ._sample_cli import _SAMPLE_DESCRIPTION as _SAMPLE_DESCRIPTION
from ._sample_cli import _SAMPLE_EPILOG as _SAMPLE_EPILOG
from ._sample_cli import cmd_sample as cmd_sample
from ._sampling import sample_scenarios as sample_scenarios
from ._trade_cli import _TRADE_DESCRIPTION as _TRADE_DESCRIPTION
from ._trade_cli import _TRADE_EPILOG as _TRADE_EPILOG
from ._trade_cli import MAX_TRADE_DURATIONS as MAX_TRADE_DURATIONS
from ._trade_cli import cmd_trade as cmd_trade

_line = one_line
"""The old name of :func:`glideslope_jax._cli_common.one_line` here."""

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


def add_parser(sub):
    """Add the ``batch`` subcommand to an argparse subparsers object (``sample`` and ``trade``
    are :mod:`._sample_cli`'s and :mod:`._trade_cli`'s)."""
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
    b.add_argument("--chunk", type=int, default=None,
                   help="rows planned per compiled chunk, rounded down to a multiple of 4 x the XLA device count "
                        "(method optimize: at most 128 per device); bounds memory, and each size compiles once "
                        "(default: 128 x the XLA device count)")  # fmt: skip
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
        res = plan_rows(block, args.method, chunk=args.chunk, seed=args.seed, config=None, progress=bar, log=log, offset=start,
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
            raise UsageError(f"--distributed: cannot join a jax.distributed job: {one_line(e)}") from None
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
        raise UsageError(f"--scheduler: cannot reach {address}: {one_line(e)}") from None
    workers = len(client.scheduler_info().get("workers", {}))
    _stderr(f"--scheduler: {address}, {workers} worker{'s' * (workers != 1)}; chunks of rows are its tasks")
    return client


def _stderr(message):
    print(message, file=sys.stderr, flush=True)
