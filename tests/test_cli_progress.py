"""No silent minutes in the CLI (issue #15): before the first call that compiles, plan, batch,
trade and montecarlo say so on stderr, naming N and the cache folder; batch announces each N
group; montecarlo's wall time includes the nominal's planning."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

import glideslope_jax as g
from glideslope_jax import _batch
from glideslope_jax._batch_cli import plan_rows
from glideslope_jax._cli import main

APPROACH = {"r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
            "duration": 4581.91, "impulses": 6, "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15}}  # fmt: skip


def test_plan_says_it_compiles(tmp_path):
    src = tmp_path / "approach.json"
    src.write_text(json.dumps({**APPROACH, "firing": "optimize"}))
    r = subprocess.run([sys.executable, "-m", "glideslope_jax._cli", "plan", str(src)], capture_output=True,
                       text=True, timeout=600, env=os.environ.copy())  # fmt: skip
    assert r.returncode == 0, r.stderr
    cache = os.environ["JAX_COMPILATION_CACHE_DIR"]  # tests/conftest.py sets it
    line = f"compiling the planner for N=6 (about 15-30 s the first time; cached in {cache} afterwards)"
    assert line in r.stderr.splitlines()
    out = json.loads(r.stdout)
    assert out["status"] == "ok" and out["fov_margin_deg"] == pytest.approx(20 - out["max_fov_deg"])


def _fake_plan_batch(scns, Ns, **kw):
    """plan_batch stand-in that plans nothing (and compiles nothing): every row not_converged."""
    B = scns.r0.shape[0]
    N = int(np.max(Ns))
    nan = lambda *shape: np.full((B, *shape), np.nan)  # noqa: E731
    no = np.zeros(B, bool)
    code = np.full(B, int(g.RESULTS.not_converged), np.int32)
    plans = g.Plan(nan(N), nan(N, 3), nan(N, 3), nan(N, 3), nan(N, 3), nan(N), nan(), nan(N - 1), nan(), nan(), nan(),
                   no, no, no, no, nan(), nan(), code)  # fmt: skip
    return g.BatchResult(code, plans, np.zeros(B, np.int32), nan(4), nan(2), nan(2), np.zeros(B, np.int32), nan(), nan(),
                         no, np.broadcast_to(Ns, (B,)))  # fmt: skip


def test_batch_announces_each_group(monkeypatch):
    """Planned rows of every N are one group (the batch planner buckets them: N = 4 and 6
    share one program; 12, alone in the next bucket, runs its own); explicit firing is one
    group per N."""
    log = []

    def planner(scns, Ns, **kw):
        log.append(f"call {np.asarray(Ns).tolist()}")
        return _fake_plan_batch(scns, Ns, **kw)

    monkeypatch.setattr(_batch, "plan_batch", planner)
    rows = [{**APPROACH, "id": "a"}, {**APPROACH, "id": "b", "impulses": 4}, {**APPROACH, "id": "c", "impulses": 12},
            {**APPROACH, "id": "d", "firing": "equal"}]  # fmt: skip
    out = plan_rows(rows, progress=False, log=log.append)
    assert [r["id"] for r in out] == ["a", "b", "c", "d"]
    assert log[0].startswith("compiling the planner for N<=10, N=12 (about 15-30 s each the first time; cached in ")
    assert log[1:] == ["N from 4 to 12: 3 rows (optimize; group 1 of 2)", "call [6, 4, 12]",
                       "N=6: 1 row (explicit firing, evaluated; group 2 of 2)"]  # fmt: skip
    assert [r["status"] for r in out] == ["not_converged"] * 3 + ["ok"]


def test_batch_buckets_option(monkeypatch, tmp_path, capsys):
    """``glideslope batch --buckets``: the planners' slot counts, passed to plan_batch and named
    in the compile note (N = 4 and 6 share the 6-slot program); a bad list is a usage error."""
    seen = []

    def planner(scns, Ns, **kw):
        seen.append(kw["buckets"])
        return _fake_plan_batch(scns, Ns, **kw)

    monkeypatch.setattr(_batch, "plan_batch", planner)
    src, out = tmp_path / "s.jsonl", tmp_path / "r.jsonl"
    src.write_text("".join(json.dumps({**APPROACH, "id": k, "impulses": n}) + "\n" for k, n in (("a", 4), ("b", 6))))
    assert main(["batch", str(src), "--out", str(out), "--buckets", "2,6,100"]) == 0
    assert seen == [(2, 6, 100)]
    assert "compiling the planner for N<=6 (" in capsys.readouterr().err
    assert main(["batch", str(src), "--out", str(out)]) == 0
    assert seen[-1] is None  # the library's BUCKETS
    for bad, msg in (("2,x", "comma-separated integers"), ("1,6", "from 2 to 100, got 1")):
        assert main(["batch", str(src), "--out", str(out), "--buckets", bad]) == 2
        err = capsys.readouterr().err
        assert "glideslope batch: error: --buckets: " in err and msg in err, err


def test_montecarlo_reports_planning_and_total_time(tmp_path, capsys):
    src = tmp_path / "s.json"
    src.write_text(json.dumps({**APPROACH, "firing": "equal"}))
    argv = ["montecarlo", str(src), "--runs", "4", "--truth", "cw", "--plot-runs", "0", "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    cap = capsys.readouterr()
    err = cap.err.splitlines()
    assert "evaluating the nominal (firing equal, N=6) ..." in err
    assert not any(line.startswith("compiling") for line in err)  # nothing to plan
    m = re.search(r"planning ([\d.]+) s, Monte Carlo ([\d.]+) s, total ([\d.]+) s wall", cap.out)
    assert m, cap.out
    plan_s, mc_s, total_s = map(float, m.groups())
    assert total_s >= plan_s + mc_s - 0.02
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["total_time_s"] >= s["planning_time_s"] + s["wall_time_s"] - 1e-9


def test_trade_study_bar_names_each_bucket(capsys):
    """trade_study plans its sweeps in one batch; the bar names the program it is in."""
    r = g.trade_study(g.paper_approach(), 6, n_durations=2, impulses=(6, 5), method="search", progress=True)
    err = capsys.readouterr().err
    assert "planning N<=6" in err and "4/4" in err
    assert r.fuel_vs_N.shape == (2,)
