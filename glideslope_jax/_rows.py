"""The rows of ``glideslope batch`` and ``glideslope sample`` files: scenario rows read from
.jsonl or .csv (a line that cannot be read costs only its own row), result rows written as
.jsonl or .csv, and the streamed JSON lines of a batch appended durably and turned into CSV."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import NamedTuple

from ._cli_common import one_line

VEC_KEYS = ("r0", "v0", "rT", "vT")
AXES = ("x", "y", "z")
CSV_CONSTRAINTS = ("fov_deg", "fov_margin_deg", "min_gap", "max_dv", "axis_angle_deg")
"""The constraint columns of a batch CSV file."""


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
                    yield BadLine(f"line {i}: {one_line(e)}")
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
        return BadLine(f"line {i}: unreadable JSON: {one_line(e)}")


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
