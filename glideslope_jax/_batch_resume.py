"""``glideslope batch --resume``: the rows of an earlier run's output that a resumed run keeps."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._rows import iter_rows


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
