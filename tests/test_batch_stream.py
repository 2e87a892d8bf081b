"""`glideslope batch` streams and resumes (issue #16, item 3).

Results are written block by block (``--flush-every``) as they are planned; ``--resume``
keeps the rows already written, redoes a half-written last line and plans the rest. A run
killed with SIGKILL part-way and resumed gives exactly the bytes of an uninterrupted run.

The file has 2,000 rows: explicit firing (evaluated, fast), a planned row (``firing:
search``) every 600 rows, one unreadable line and rows without an id, so every kind of row
sits in more than one block. Every run is a fresh ``glideslope batch`` process
with the same device layout, sharing the tests' compile cache.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

ROWS = 2000
FLUSH = 100
BASE = {"r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0], "duration": 4581.91,
        "impulses": 6, "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15}}  # fmt: skip


def _rows():
    out = []
    for i in range(ROWS):
        r = {**BASE, "id": f"r{i:04d}", "duration": 4000.0 + (i % 97) * 10.0}
        if i % 600 == 137:
            r["firing"] = "search"
        else:
            r["firing"] = "equal" if i % 2 else {"logmap": {"a": 2.0 + (i % 13) * 0.5, "n": 0.8}}
        if i % 250 == 11:
            del r["id"]  # its id is its index
        out.append(json.dumps(r))
    out[1234] = '{"r0": [1, 2'  # unreadable: invalid_input in its place
    return "\n".join(out) + "\n"


def _cmd(src, out, *extra):
    return [sys.executable, "-m", "glideslope_jax._cli", "batch", str(src), "--out", str(out),
            "--flush-every", str(FLUSH), "--chunk", "8", *extra]  # fmt: skip


def _run(*args):
    r = subprocess.run(_cmd(*args), capture_output=True, text=True, timeout=600, env=os.environ.copy())
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    src = d / "in.jsonl"
    src.write_text(_rows())
    full = d / "full.jsonl"
    _run(src, full)
    return d, src, full


def test_uninterrupted_run_has_every_row_in_order(files):
    _, src, full = files
    lines = full.read_text().splitlines()
    assert len(lines) == ROWS
    rows = [json.loads(x) for x in lines]
    expect = [f"r{i:04d}" if i % 250 != 11 else i for i in range(ROWS)]
    expect[1234] = 1234
    assert [r["id"] for r in rows] == expect
    assert rows[1234]["status"] == "invalid_input" and "line 1235" in rows[1234]["error"]
    assert sum(r.get("method") == "search" for r in rows) == 4
    assert all(r["status"] in ("ok", "infeasible_constraints") for i, r in enumerate(rows) if i != 1234)


def test_sigkill_then_resume_gives_the_uninterrupted_rows(files):
    d, src, full = files
    out = d / "killed.jsonl"
    p = subprocess.Popen(_cmd(src, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and p.poll() is None:
            if out.exists() and out.stat().st_size and out.read_bytes().count(b"\n") >= 5 * FLUSH:
                break
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait()
    assert p.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    written = out.read_bytes().count(b"\n")
    assert 5 * FLUSH <= written < ROWS
    r = _run(src, out, "--resume")
    assert f"--resume: {written // FLUSH * FLUSH} of {ROWS} rows kept from" in r.stderr
    assert out.read_bytes() == full.read_bytes()


def test_resume_redoes_a_half_written_last_line(files):
    """A half-written last line is redone, and so is the part of its block before it (a
    block is planned again whole: its rows share chunks, whose last rows can move by an ulp
    with their neighbours)."""
    d, src, full = files
    lines = full.read_bytes().splitlines(keepends=True)
    complete = 750
    out = d / "half.jsonl"
    out.write_bytes(b"".join(lines[:complete]) + lines[complete][: len(lines[complete]) // 2])
    r = _run(src, out, "--resume")
    assert "--resume: 700 of 2000 rows kept from" in r.stderr
    assert out.read_bytes() == full.read_bytes()
    # A finished output: nothing left to plan, the file unchanged.
    r = _run(src, out, "--resume")
    assert "--resume: 2000 of 2000 rows kept from" in r.stderr
    assert out.read_bytes() == full.read_bytes()


def _refused(*args):
    # In this process: a refusal exits before anything is planned (no subprocess start-up).
    from glideslope_jax._cli import main

    return main(_cmd(*args)[3:])


def test_resume_refuses_what_is_not_this_inputs_output(files, capsys):
    """Another input's results, a file that is not results, or the input itself as --out:
    exit 2 and nothing written."""
    d, src, full = files
    other = d / "other.jsonl"
    other.write_text(src.read_text().replace('"r0000"', '"x0000"'))
    before = full.read_bytes()
    assert _refused(other, full, "--resume") == 2
    err = capsys.readouterr().err
    assert "the output belongs to another input" in err and "'x0000'" in err
    assert full.read_bytes() == before
    stranger = d / "stranger.jsonl"
    stranger.write_text('{"id": "r0000", "total_dv": 3}\n' * 3)
    assert _refused(src, stranger, "--resume") == 2
    assert "line 1 of" in capsys.readouterr().err and stranger.read_text().count("\n") == 3
    before = src.read_bytes()
    for extra in ((), ("--resume",)):
        assert _refused(src, src, *extra) == 2
        assert "is the input file" in capsys.readouterr().err
        assert src.read_bytes() == before


def test_csv_output_is_the_streamed_rows(files, tmp_path):
    """A CSV --out streams through OUT.part.jsonl; the CSV made from it at the end is what
    write_rows makes of the same rows (the writer of a whole list)."""
    from glideslope_jax._batch_cli import _jsonl_to_csv, write_rows

    _, _, full = files
    rows = [json.loads(x) for x in full.read_text().splitlines()]
    _jsonl_to_csv(full, tmp_path / "streamed.csv")
    write_rows(tmp_path / "whole.csv", rows)
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
