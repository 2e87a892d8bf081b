"""float32: the library works with x64 off, and importing it does not switch x64 on.

Runs in a subprocess, because this test session has x64 on (conftest.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import glideslope_jax as g

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json
import jax
x64_before = bool(jax.config.jax_enable_x64)
import glideslope_jax as g
x64_after = bool(jax.config.jax_enable_x64)
import numpy as np
scn = g.paper_approach()
out = {"x64_before": x64_before, "x64_after": x64_after, "columns": {}}
for col in ("equal", "logmap", "optimized"):
    times = g.equal_times(scn.duration, 6) if col == "equal" else np.asarray(g.TABLE1[col]["times"], np.float32)
    p = g.evaluate(scn, times)
    out["columns"][col] = {
        "total": float(p.total_dv),
        "dv": np.asarray(p.dv_norm).tolist(),
        "dtype": str(p.total_dv.dtype),
        "result": g.RESULTS(int(p.result)).name,
        "max_fov_deg": float(p.max_fov_deg),
    }
print("JSON" + json.dumps(out))
"""


def _start():
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_ENABLE_X64")}
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


# Started at collection, so the float32 run overlaps the rest of the session.
_PROC = _start()


@pytest.fixture(scope="module")
def f32_run():
    try:
        out, err = _PROC.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        _PROC.kill()
        raise
    assert _PROC.returncode == 0, err[-4000:]
    line = [ln for ln in out.splitlines() if ln.startswith("JSON")][-1]
    return json.loads(line[4:])


def test_import_does_not_enable_x64(f32_run):
    assert f32_run["x64_before"] is False
    assert f32_run["x64_after"] is False


@pytest.mark.parametrize("column", ["equal", "logmap", "optimized"])
def test_table1_totals_in_float32(f32_run, column):
    res = f32_run["columns"][column]
    assert res["dtype"] == "float32"
    assert res["result"] == "ok"
    assert abs(res["total"] - g.TABLE1[column]["total"]) <= 1e-3
    # The impulses themselves stay close to the table too.
    assert max(abs(a - b) for a, b in zip(res["dv"], g.TABLE1[column]["dv"], strict=True)) <= 1e-3
