"""Honest results under bad input (issue #12), table-driven.

Each class of bad input goes through the command line in-process (exit code 2, one line on
stderr naming the field, no traceback) and through the Python API (ValueError naming the
field); valid edge cases give finite numbers; a batch keeps every row; all JSON is strict.
"""

import csv
import json
import math
import re
import time
import types

import numpy as np
import pytest

import glideslope_jax as g
from glideslope_jax import _batch, _pipeline
from glideslope_jax._batch_cli import plan_rows, write_rows
from glideslope_jax._cli import _opt_info, main
from glideslope_jax._io import PLAN_NUMBERS, dumps

T = 4581.91
N_ORBIT = float(g.mean_motion(400e3))
PERIOD = 2 * math.pi / N_ORBIT
ROOT_8_84 = 8.83874284415204  # in-plane targeting determinant 8 (1 - cos x) - 3 x sin x = 0, not 2 pi k
BASE = {"r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0], "duration": T,
        "impulses": 6, "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15}, "firing": "equal"}  # fmt: skip
OOP = {"r0": [9000, 800, -1200], "v0": [-8.9, -0.7, 1.2], "rT": [150, 20, -10], "vT": [-0.1, 0, 0]}
DEL = object()  # a patch value that removes the key


def _reject(*_):
    raise ValueError("NaN or Infinity in JSON output")


def strict_loads(s):
    """A JSON parser that rejects NaN, Infinity and -Infinity."""
    return json.loads(s, parse_constant=_reject)


def scenario(**patch):
    d = json.loads(json.dumps(BASE))
    for k, v in patch.items():
        if v is DEL:
            d.pop(k, None)
        else:
            d[k] = v
    return d


@pytest.fixture(autouse=True)
def _one_host_device(monkeypatch):
    # main() would otherwise set XLA_FLAGS for later subprocesses of this test session.
    monkeypatch.setenv("GLIDESLOPE_HOST_DEVICES", "1")


@pytest.fixture
def cli(tmp_path, capsys):
    """Run ``glideslope plan`` on a dict (or raw bytes) in-process: (rc, stdout, stderr)."""

    def run(d, *, raw=None, command="plan"):
        path = tmp_path / "scenario.json"
        path.write_bytes(raw if raw is not None else json.dumps(d).encode())
        capsys.readouterr()
        rc = main([command, str(path)])
        out, err = capsys.readouterr()
        return rc, out, err

    return run


def assert_usage_error(rc, out, err, field):
    assert rc == 2, (out, err)
    assert out == ""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert re.match(f"glideslope plan: error: {field}", lines[0]), lines[0]


# ---- 1. singular arcs are input errors naming the arc ----------------------------------------

SINGULAR = [
    ("one period, N = 2", {"firing": {"times": [0, PERIOD]}, "impulses": DEL, "duration": DEL}, "arc 0"),
    ("one period, second arc", {"firing": {"times": [0, 1000, 1000 + PERIOD]}, "impulses": 3, "duration": DEL},
     "arc 1"),
    ("two periods", {"firing": {"times": [0, 1000, 1000 + 2 * PERIOD]}, "impulses": 3, "duration": DEL}, "arc 1"),
    ("half period out of plane", {**OOP, "firing": {"times": [0, 1000, 1000 + PERIOD / 2]}, "impulses": 3,
                                  "duration": DEL}, "arc 1"),
    ("in-plane determinant root", {"firing": {"times": [0, ROOT_8_84 / N_ORBIT, ROOT_8_84 / N_ORBIT + 500]},
                                   "impulses": 3, "duration": DEL, "constraints": None}, "arc 0"),
]  # fmt: skip


@pytest.mark.parametrize("name, patch, arc", SINGULAR, ids=[s[0] for s in SINGULAR])
def test_singular_arc_cli(cli, name, patch, arc):
    rc, out, err = cli(scenario(**patch))
    assert_usage_error(rc, out, err, "times")
    assert arc in err and "singular_arc" in err and "orbital periods" in err


@pytest.mark.parametrize("name, patch, arc", SINGULAR, ids=[s[0] for s in SINGULAR])
def test_singular_arc_api(name, patch, arc):
    d = scenario(**patch)
    scn = g.Scenario.create(d["r0"], d["v0"], d["rT"], d["vT"], d["firing"]["times"][-1])
    with pytest.raises(ValueError, match=f"^times: {arc} "):
        g.evaluate(scn, d["firing"]["times"])
    p = g.evaluate(scn, d["firing"]["times"], throw=False)
    assert g.RESULTS(int(p.result)) is g.RESULTS.singular_arc
    assert not bool(p.feasible)


# ---- 2. NaN never becomes zero fuel; overflow blames the right field --------------------------

OVERFLOW = [
    ({"v0": [-1e300, 0, 0]}, "v0"),
    ({"v0": [-1e160, 0, 0]}, "v0"),
    ({"r0": [1e200, 0, 0]}, "r0"),
    ({"rT": [0, 1e300, 0]}, "rT"),
    ({"vT": [-1e9, 0, 0]}, "vT"),
    ({"duration": 1e300}, "duration"),
    ({"altitude": 1e300}, "altitude"),
    ({"mean_motion": 1e3}, "mean_motion"),
    ({"constraints": {"min_gap": 1e400}}, "constraints.min_gap"),  # json.dumps writes Infinity
    ({"firing": {"times": [0, 1e5, 1e300]}, "impulses": 3, "duration": DEL}, "duration|times"),
]


@pytest.mark.parametrize("patch, field", OVERFLOW, ids=[f for _, f in OVERFLOW])
def test_overflow_cli(cli, patch, field):
    rc, out, err = cli(scenario(**patch))
    assert_usage_error(rc, out, err, f"({field})")
    assert "Warning" not in err


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"r0": [1e200, 0, 0]}, "r0"),
        ({"v0": [-1e300, 0, 0]}, "v0"),
        ({"rT": [150, 0, 1e300]}, "rT"),
        ({"duration": 1e300}, "duration"),
        ({"mean_motion": 1e3}, "mean_motion"),
    ],
)
def test_overflow_api(kw, field):
    args = {"r0": BASE["r0"], "v0": BASE["v0"], "rT": BASE["rT"], "vT": BASE["vT"], "duration": T, **kw}
    with pytest.raises(ValueError, match=f"^{field}:"):
        g.Scenario.create(**args)


def test_nan_is_never_zero_fuel(scn):
    times = [0.0, 1000.0, T]
    with pytest.raises(ValueError, match="^beta"):
        g.evaluate(scn, times, beta=float("nan"))
    p = g.evaluate(scn, times, beta=float("nan"), throw=False)
    assert g.RESULTS(int(p.result)) is g.RESULTS.invalid_input and not bool(p.feasible)
    # Without the input checks, an overflowing v0 still reaches the kernel: it must say so.
    raw = g.Scenario.create(BASE["r0"], [-1e300, 0, 0], BASE["rT"], BASE["vT"], T, validate=False)
    p = g.evaluate(raw, times, throw=False)
    assert g.RESULTS(int(p.result)) is g.RESULTS.invalid_input and not bool(p.feasible)
    assert not float(p.total_dv) == 0.0
    assert "invalid_input" in repr(p)


def test_grid_search_names_the_bad_input(scn):
    """grid_search checks its grids and scenario inside its program; the error names the field.
    One grid shape throughout (one compile); the good grid finds the paper's case-2 optimum."""
    a, n = [8.6, 9.0], [1.3, 1.4]
    assert float(g.grid_search(scn, 6, a, n).best_a) == 8.6
    for bad_a, bad_n, field in [([8.6, -1.0], n, "a"), ([8.6, float("nan")], n, "a"), (a, [1.3, 0.0], "n"),
                                ([[8.6, 9.0]], n, "a"), ([], n, "a")]:  # fmt: skip
        with pytest.raises(ValueError, match=f"^{field}:"):
            g.grid_search(scn, 6, bad_a, bad_n)
    raw = g.Scenario.create(BASE["r0"], [float("nan"), 0, 0], BASE["rT"], BASE["vT"], T, validate=False)
    with pytest.raises(ValueError, match="^scenario:"):
        g.grid_search(raw, 6, a, n)
    # Without throw the bad row is marked, not raised.
    assert not bool(g.grid_search(raw, 6, a, n, throw=False).found)


# ---- 3 and 5. malformed values: CLI exit 2 naming the field ----------------------------------

TIMES3 = {"firing": {"times": [0, 1000, T]}, "impulses": 3}
MALFORMED = [
    # duration next to explicit times
    ({**TIMES3, "duration": [T]}, "duration"),
    ({**TIMES3, "duration": {"s": T}}, "duration"),
    ({**TIMES3, "duration": str(T)}, "duration"),
    ({**TIMES3, "duration": 1000.0}, "duration"),
    # constraints that are not an object
    ({"constraints": []}, "constraints"),
    ({"constraints": 0}, "constraints"),
    ({"constraints": False}, "constraints"),
    ({"constraints": "fov"}, "constraints"),
    ({"constraints": {"fov_deg": "40"}}, "constraints.fov_deg"),
    ({"constraints": {"fov_deg": 400}}, "fov_deg"),
    ({"constraints": {"min_gap": True}}, "constraints.min_gap"),
    # altitudes
    ({"altitude": -1000}, "altitude"),
    ({"altitude": -7e6}, "altitude"),
    ({"altitude": "400000"}, "altitude"),
    # unknown top-level keys
    ({"errors": {"nav_pos_sigma": 1}}, "errors"),
    ({"impulse": 6}, "impulse"),
    # log map parameters
    ({"firing": {"logmap": {"a": 8.6, "n": 1e6}}}, "firing.logmap"),
    ({"firing": {"logmap": {"a": 1, "n": 1.3}}}, "firing.logmap.a"),
    ({"firing": {"logmap": {"a": 8.6, "n": "1.3"}}}, "firing.logmap.n"),
    # vectors
    ({"r0": [True, 0, 0]}, "r0"),
    ({"r0": ["10000", 0, 0]}, "r0"),
    ({"v0": [-10, 0]}, "v0"),
    ({"rT": [10000, 0, 0]}, "rT"),
    ({"rT": [10000, 0, 1e-4]}, "rT"),
    # N and explicit times, bounded before allocation
    ({"impulses": 1000000000000}, "impulses"),
    ({"impulses": 101}, "impulses"),
    ({"impulses": 1}, "impulses"),
    ({"impulses": 6.0}, "impulses"),
    ({"firing": {"times": list(np.linspace(0, T, 101))}, "impulses": DEL}, "firing.times"),
    ({"firing": {"times": [0, "1000", T]}, "impulses": 3}, r"firing.times\[1\]"),
]


@pytest.mark.parametrize("patch, field", MALFORMED, ids=[f"{i}-{f}" for i, (_, f) in enumerate(MALFORMED)])
def test_malformed_cli(cli, patch, field):
    rc, out, err = cli(scenario(**patch))
    assert_usage_error(rc, out, err, field)
    assert "argument of type" not in err and "not iterable" not in err


@pytest.mark.parametrize(
    "raw, what",
    [
        (b'{"r0": [10000, 0, 0], "v0": "\xff\xfe"}', "not valid UTF-8"),
        (b"[" * 100000 + b"]" * 100000, "nested too deeply"),
        (b'{"r0": [1' + b"0" * 5000 + b", 0, 0]}", "unreadable JSON"),
        (b'{"r0": [10000, 0, 0], ', "malformed JSON"),
    ],
    ids=["utf8", "nesting", "long-int", "truncated"],
)
def test_unreadable_plan_file_names_the_file(cli, tmp_path, raw, what):
    rc, out, err = cli(None, raw=raw)
    assert_usage_error(rc, out, err, str(tmp_path / "scenario.json"))
    assert what in err


@pytest.mark.parametrize(
    "old, new, field",
    [
        (f'"duration": {T}', '"duration": NaN', "duration"),
        (f'"duration": {T}', '"duration": -Infinity', "duration"),
        ('"min_gap": 100', '"min_gap": NaN', "constraints.min_gap"),
        ('"r0": [10000, 0, 0]', '"r0": [NaN, 0, 0]', r"r0\[0\]"),
    ],
)
def test_nan_literal_in_plan_file(cli, old, new, field):
    text = json.dumps(scenario())
    assert old in text
    rc, out, err = cli(None, raw=text.replace(old, new).encode())
    assert_usage_error(rc, out, err, field)


def test_over_large_n_fails_fast(cli, scn):
    t0 = time.perf_counter()
    rc, out, err = cli(scenario(impulses=10**12))
    assert_usage_error(rc, out, err, "impulses")
    with pytest.raises(ValueError, match="^N: .*at most 100"):
        g.equal_times(T, 10**12)
    with pytest.raises(ValueError, match="^times: at most 100"):
        g.evaluate(scn, np.linspace(0.0, T, 10**6))
    assert time.perf_counter() - t0 < 1.0
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="at most 100"):
        g.plan(scn, 10**12)
    assert time.perf_counter() - t0 < 2.0


# ---- 5. the Python API: ValueError naming the field, never TypeError ---------------------------

API_BAD = [
    ({"fov_deg": "40"}, "fov_deg"),
    ({"min_gap": "100"}, "min_gap"),
    ({"max_dv": [15]}, "max_dv"),
    ({"duration": "4581.91"}, "duration"),
    ({"duration": [T]}, "duration"),
    ({"duration": float("nan")}, "duration"),
    ({"altitude": -1000.0}, "altitude"),
    ({"altitude": True}, "altitude"),
    ({"r0": [True, 0, 0]}, "r0"),
    ({"r0": np.array([True, False, False])}, "r0"),
    ({"r0": ["10000", 0, 0]}, "r0"),
    ({"v0": "abc"}, "v0"),
    ({"vT": [-0.1, 0, None]}, "vT"),
    ({"axis_angle_deg": "0"}, "axis_angle_deg"),
]


@pytest.mark.parametrize("kw, field", API_BAD, ids=[f"{i}-{f}" for i, (_, f) in enumerate(API_BAD)])
def test_api_rejects_with_value_error(kw, field):
    args = {"r0": BASE["r0"], "v0": BASE["v0"], "rT": BASE["rT"], "vT": BASE["vT"], "duration": T, **kw}
    with pytest.raises(ValueError, match=f"^{field}:"):
        g.Scenario.create(**args)


@pytest.mark.parametrize("times", ["0,1,2", b"012", {"t": 1}, [0, "1000", T], [0, None, T], 5.0, [[0, 1], [2, 3]]])
def test_evaluate_times_not_a_list_of_numbers(scn, times):
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, times)


def test_api_accepts_numpy_and_jax_numbers():
    import jax.numpy as jnp

    s = g.Scenario.create(np.array(BASE["r0"]), jnp.array(BASE["v0"], float), BASE["rT"], (-0.1, 0, 0),
                          np.float64(T), fov_deg=jnp.float64(40.0), min_gap=np.int64(100))  # fmt: skip
    assert float(s.duration) == T and float(s.min_gap) == 100.0


# ---- valid edge cases: honest, finite results ------------------------------------------------


def _assert_honest(p):
    code = g.RESULTS(int(p.result))
    assert bool(p.feasible) == (code is g.RESULTS.ok)
    assert code in (g.RESULTS.ok, g.RESULTS.infeasible_constraints), code
    for f in ("times", "positions", "dv", "dv_norm", "total_dv", "fov_arc_deg", "beta"):
        assert np.all(np.isfinite(np.asarray(getattr(p, f)))), f
    assert float(p.total_dv) > 0


APPROACH = (BASE["r0"], BASE["v0"], BASE["rT"], BASE["vT"])
EDGES = [
    ("N=2", APPROACH, {"duration": T}, 2),
    ("N=3", APPROACH, {"duration": T}, 3),
    ("N=50", APPROACH, {"duration": T}, 50),
    ("rT at origin", ([10000, 0, 0], [-10, 0, 0], [0, 0, 0], [-0.1, 0, 0]), {"duration": T}, 6),
    ("r0 at origin", ([0, 0, 0], [0.1, 0, 0], [10000, 0, 0], [10, 0, 0]), {"duration": 6000.0}, 6),
    ("1e6 m range", ([1e6, 0, 0], [-100, 0, 0], [150, 0, 0], [-0.1, 0, 0]), {}, 6),
    ("1e6 m out of plane", ([0, 1e6, 0], [0, -100, 0], [0, 150, 0], [0, -0.1, 0]), {}, 6),
    ("huge axis angle", APPROACH, {"duration": T, "fov_deg": 40, "axis_angle_deg": 1e300}, 6),
    ("axis angle 720 deg", APPROACH, {"duration": T, "fov_deg": 40, "axis_angle_deg": 720.0}, 6),
]


@pytest.mark.parametrize("name, vecs, kw, N", EDGES, ids=[e[0] for e in EDGES])
def test_valid_edge_cases_are_honest(name, vecs, kw, N):
    s = g.Scenario.create(*vecs, **kw)
    _assert_honest(g.evaluate(s, g.equal_times(s.duration, N)))


def test_huge_axis_angle_is_the_reduced_angle():
    a = g.Scenario.create(*APPROACH, T, fov_deg=40, axis_angle_deg=1e300)
    b = g.Scenario.create(*APPROACH, T, fov_deg=40, axis_angle_deg=math.fmod(1e300, 360.0))
    np.testing.assert_array_equal(np.asarray(a.axis), np.asarray(b.axis))


@pytest.mark.parametrize("k, rel", [(1, 1e-3), (1, -1e-3), (2, 1e-2)])
def test_near_singular_gap_is_honest(scn, k, rel):
    gap = k * PERIOD * (1 + rel)
    times = [0.0, 1000.0, 1000.0 + gap]
    s = g.paper_approach(duration=times[-1])
    _assert_honest(g.evaluate(s, times))


# ---- 4 and 6. strict JSON and honest rows ----------------------------------------------------


def _assert_honest_row(row):
    assert row["feasible"] == (row["status"] == "ok")
    if row["status"] == "ok":
        assert "error" not in row
        for k in PLAN_NUMBERS:
            assert row[k] is not None and np.all(np.isfinite(np.asarray(row[k], float))), k
        assert row["total_dv"] > 0
    else:
        assert isinstance(row["error"], str) and row["error"]
        assert "\n" not in row["error"]
        for k in PLAN_NUMBERS:
            assert row[k] is None, k


@pytest.mark.parametrize(
    "patch, status",
    [
        ({}, "ok"),
        ({"firing": {"logmap": {"a": 8.6, "n": 1.3}}}, "ok"),
        ({"constraints": {"fov_deg": 1.0}}, "infeasible_constraints"),
        ({"rT": [0, 0, 0], "constraints": None}, "ok"),
        ({"impulses": 2, "constraints": {"max_dv": 0.5}}, "infeasible_constraints"),
    ],
)
def test_plan_output_is_strict_and_honest(cli, patch, status):
    rc, out, err = cli(scenario(**patch))
    assert rc == 0, err
    row = strict_loads(out)
    assert row["status"] == status
    _assert_honest_row(row)
    if status == "infeasible_constraints":
        assert "infeasible_constraints" in row["error"]


def test_dumps_writes_null_for_non_finite():
    s = dumps({"a": float("nan"), "b": [np.float64(np.inf), -math.inf, 1.5], "c": np.array([np.nan, 2.0]),
               "d": np.int32(3), "e": np.bool_(True)})  # fmt: skip
    assert strict_loads(s) == {"a": None, "b": [None, None, 1.5], "c": [None, 2.0], "d": 3, "e": True}


def test_final_penalty_nan_is_null():
    r = types.SimpleNamespace(iterations=3, final_penalty=np.float64(np.nan), converged=np.bool_(False),
                              improved=np.bool_(False), stop_reason="steps")  # fmt: skip
    assert strict_loads(dumps(_opt_info(r)))["final_penalty"] is None


def _fake_planner(plans_holder):
    """plan_batch and plan stand-ins built from evaluated plans, with NaN where a real
    optimiser can leave one (final_penalty), so the writers' handling is exercised fast."""

    def fake_plan_batch(scns, Ns, **kw):
        N = int(np.max(Ns))  # these tests' rows share one N
        plans = g.evaluate_batch(scns, np.stack([np.asarray(g.equal_times(float(T), N))] * scns.r0.shape[0]))
        B = plans.total_dv.shape[0]
        nan = np.full(B, np.nan)
        return g.BatchResult(
            np.asarray(plans.result), plans, np.zeros(B, np.int32), np.full((B, 4), np.nan),
            np.stack([nan, nan], 1), np.stack([nan, nan], 1), np.zeros(B, np.int32), nan, nan, np.zeros(B, bool),
            np.full(B, N),
        )  # fmt: skip

    def fake_plan(scn, N, *, method="optimize", seed=0, throw=True, config=None, progress=None):
        p = g.evaluate(scn, g.equal_times(scn.duration, N), throw=False)
        ref = types.SimpleNamespace(plan=p, params=np.array([np.nan, 1.0]), iterations=1, final_penalty=np.nan,
                                    converged=False, improved=False, stop_reason="steps")  # fmt: skip
        grid = types.SimpleNamespace(plan=p, best_a=np.nan, best_n=1.0, fuel=np.zeros(4), feasible=np.zeros(4, bool))
        return types.SimpleNamespace(best=p, result=p.result, stage=0, equal=p, grid=grid, refined=ref, optimized=ref)

    return fake_plan_batch, fake_plan


def test_planned_rows_and_plan_search_are_strict(cli, monkeypatch, tmp_path, capsys):
    fake_plan_batch, fake_plan = _fake_planner(None)
    monkeypatch.setattr(_batch, "plan_batch", fake_plan_batch)
    monkeypatch.setattr(_pipeline, "plan", fake_plan)
    rows = [scenario(id="p", firing="optimize"), scenario(id="q", firing="search", constraints={"fov_deg": 1.0})]
    out = plan_rows(rows, progress=False)
    path = tmp_path / "rows.jsonl"
    write_rows(path, out)
    parsed = [strict_loads(line) for line in path.read_text().splitlines()]
    assert [r["status"] for r in parsed] == ["ok", "infeasible_constraints"]
    assert parsed[0]["final_penalty"] is None and parsed[0]["grid_a"] is None
    for r in parsed:
        _assert_honest_row(r)
    for method in ("optimize", "search"):
        rc, text, err = cli(scenario(firing=method))
        assert rc == 0, err
        res = strict_loads(text)
        assert res["stages"]["refined"]["final_penalty"] is None and res["stages"]["grid"]["a"] is None


# ---- 3. a batch keeps every row; killers cost only their own row ------------------------------


def _good_rows():
    return [
        scenario(id="g0"),
        scenario(id="g1", firing={"logmap": {"a": 8.6, "n": 1.3}}),
        scenario(id="g2", impulses=3, duration=6000.0, constraints=None),
        scenario(id="g3", firing={"times": [0, 2000, 3500, T]}, impulses=4),
        scenario(id="g4", duration=6000.0, firing={"logmap": {"a": 2, "n": 1}}),
    ]


KILLERS = [
    (b'{"id": "u", "r0": [10000, 0, 0], "v0": "\xff"}', "invalid_input", "not valid UTF-8"),
    (b"[" * 100000 + b"]" * 100000, "invalid_input", "nested too deeply"),
    (json.dumps(scenario(id="bigN", impulses=1000000000000)).encode(), "invalid_input", "impulses"),
    (json.dumps(scenario(id="manyT", firing={"times": list(range(1000))}, impulses=DEL)).encode(), "invalid_input",
     "firing.times"),
    (b'{"id": "longint", "impulses": 1' + b"0" * 5000 + b"}", "invalid_input", "unreadable JSON"),
    (b"5", "invalid_input", "scenario: must be a JSON object"),
    (b'["r0"]', "invalid_input", "scenario: must be a JSON object"),
    (b'{"id": "trunc", "r0": [1', "invalid_input", "malformed JSON"),
    (json.dumps(scenario(id="r0rT", rT=[10000, 0, 0])).encode(), "invalid_input", "rT"),
    (json.dumps(scenario(id="nanT")).replace(f'"duration": {T}', '"duration": NaN').encode(), "invalid_input",
     "duration"),
    (json.dumps(scenario(id="ovf", v0=[-1e300, 0, 0])).encode(), "invalid_input", "v0"),
    (json.dumps(scenario(id="cons", constraints=0)).encode(), "invalid_input", "constraints"),
    (json.dumps(scenario(id="errkey", errors={})).encode(), "invalid_input", "errors"),
    (json.dumps(scenario(id="short", duration=500.0)).encode(), "unreachable_duration", "duration"),
    (json.dumps(scenario(id="lm", firing={"logmap": {"a": 8.6, "n": 1e6}})).encode(), "invalid_input",
     "firing.logmap"),
    (json.dumps(scenario(id="sing", firing={"times": [0, 1000, 1000 + PERIOD]}, impulses=3, duration=DEL)).encode(),
     "singular_arc", "arc 1"),
]  # fmt: skip


@pytest.fixture(scope="module")
def batches(tmp_path_factory):
    """The good rows alone, and with every row killer between them, through `glideslope batch`."""
    d = tmp_path_factory.mktemp("batch")
    good = [json.dumps(r).encode() for r in _good_rows()]
    mixed, rest = [], list(good)
    for i, (line, *_) in enumerate(KILLERS):
        mixed.append(line)
        if i % 3 == 0 and rest:
            mixed.append(rest.pop(0))
    mixed += rest
    res = {}
    for name, lines in (("clean", good), ("mixed", mixed)):
        src, dst = d / f"{name}.jsonl", d / f"{name}.out.jsonl"
        src.write_bytes(b"\n".join(lines) + b"\n")
        rc = main(["batch", str(src), "--out", str(dst)])
        res[name] = (rc, dst.read_text().splitlines(), mixed if name == "mixed" else good)
    return res


def test_batch_keeps_every_row(batches):
    rc, out, lines = batches["mixed"]
    assert rc == 0
    assert len(out) == len(lines)
    rows = [strict_loads(s) for s in out]
    killers = {k[0]: k for k in KILLERS}
    for line, row in zip(lines, rows):
        _assert_honest_row(row)
        if line in killers:
            _, status, what = killers[line]
            assert row["status"] == status, row
            assert what in row["error"], row["error"]
            assert "argument of type" not in row["error"]
        else:
            assert row["status"] in ("ok", "infeasible_constraints"), row


def test_good_rows_byte_identical_without_the_bad(batches):
    _, clean, _ = batches["clean"]
    _, mixed, lines = batches["mixed"]
    ids = {json.loads(s)["id"]: s for s in mixed if isinstance(json.loads(s)["id"], str)}
    assert len(clean) == len(_good_rows())
    for s in clean:
        assert ids[json.loads(s)["id"]] == s


def test_batch_csv_bad_lines(tmp_path, capsys):
    hdr = "id,r0_x,r0_y,r0_z,v0_x,v0_y,v0_z,rT_x,rT_y,rT_z,vT_x,vT_y,vT_z,duration,impulses,firing"
    good = "a,10000,0,0,-10,0,0,150,0,0,-0.1,0,0,4581.91,6,equal"
    src = tmp_path / "in.csv"
    src.write_bytes("\n".join([hdr, good, good.replace("a,", "b,").replace(",6,", ",1e12,"),
                               good.replace("a,", "c,").replace(",6,", ",abc,")]).encode()
                    + b"\nd,1\xff,0,0,-10,0,0,150,0,0,-0.1,0,0,4581.91,6,equal\n" + good.replace("a,", "e,").encode())  # fmt: skip
    dst = tmp_path / "out.jsonl"
    assert main(["batch", str(src), "--out", str(dst)]) == 0
    rows = [strict_loads(s) for s in dst.read_text().splitlines()]
    assert [r["status"] for r in rows] == ["ok", "invalid_input", "invalid_input", "invalid_input", "ok"]
    assert "impulses" in rows[1]["error"] and "impulses" in rows[2]["error"] and "UTF-8" in rows[3]["error"]
    for r in rows:
        _assert_honest_row(r)
    # CSV out: streamed through a part file that is gone at the end.
    dst = tmp_path / "out.csv"
    assert main(["batch", str(src), "--out", str(dst)]) == 0
    assert not (tmp_path / "out.csv.part.jsonl").exists()
    with open(dst, newline="") as f:
        got = list(csv.DictReader(f))
    # (a row whose line could not be read has its index as id)
    assert [r["id"] for r in got] == [str(r["id"]) for r in rows] == ["a", "b", "2", "3", "e"]
    assert [r["status"] for r in got] == [r["status"] for r in rows]


# ---- the other commands: same checks, strict output ------------------------------------------


@pytest.mark.parametrize(
    "opts, field",
    [
        (["--impulses", "1000000000000"], "--impulses"),
        (["--impulses", "4,x"], "--impulses"),
        (["--durations", "1000000000"], "--durations"),
    ],
)
def test_trade_options_checked_before_work(tmp_path, capsys, opts, field):
    src = tmp_path / "s.json"
    src.write_text(json.dumps(scenario()))
    t0 = time.perf_counter()
    rc = main(["trade", str(src), "--out", str(tmp_path / "o"), *opts])
    err = capsys.readouterr().err
    assert rc == 2 and time.perf_counter() - t0 < 1.0
    assert err.startswith(f"glideslope trade: error: {field}") and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "raw, what",
    [
        (b'{"r0": "\xff"}', "not valid UTF-8"),
        (b"[" * 100000 + b"]" * 100000, "nested too deeply"),
        (json.dumps(scenario(bogus=1)).encode(), "bogus: unknown key"),
        (json.dumps(scenario(impulses=10**12)).encode(), "impulses"),
    ],
)
def test_montecarlo_bad_file(tmp_path, capsys, raw, what):
    src = tmp_path / "mc.json"
    src.write_bytes(raw)
    rc = main(["montecarlo", str(src), "--runs", "10", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and what in err and "Traceback" not in err, err
    if "UTF-8" in what or "nested" in what:
        assert str(src) in err


def test_sample_output_is_strict(tmp_path, capsys):
    dst = tmp_path / "s.jsonl"
    assert main(["sample", "--count", "3", "--out", str(dst)]) == 0
    rows = [strict_loads(s) for s in dst.read_text().splitlines()]
    assert len(rows) == 3 and all(set(r) >= {"r0", "v0", "rT", "vT", "duration"} for r in rows)


# --------------------------------------------------------------------------------------------
# Python batch entry points: bad sizes and shapes name the field before any work
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"N": 10**12}, "impulses"), ({"N": 1}, "impulses"), ({"N": True}, "impulses"), ({"seed": "x"}, "seed")],
)
def test_plan_batch_rejects_bad_arguments(kwargs, field):
    batch = g.stack_scenarios([g.paper_approach(), g.paper_approach(5000.0)])
    args = {"N": 6, **kwargs}
    with pytest.raises(ValueError, match=f"^{field}:"):
        g.plan_batch(batch, args.pop("N"), progress=False, **args)
    with pytest.raises(ValueError, match=f"^{field}:"):
        g.plan(g.paper_approach(), kwargs.get("N", 6), seed=kwargs.get("seed", 0))


@pytest.mark.parametrize("chunk", [0, -64, 2.5, True, "64"])
def test_plan_batch_rejects_bad_chunk(chunk):
    batch = g.stack_scenarios([g.paper_approach(), g.paper_approach(5000.0)])
    with pytest.raises(ValueError, match="^chunk:"):
        g.plan_batch(batch, 6, progress=False, chunk=chunk)


@pytest.mark.parametrize(
    "times", [np.zeros((2, 1)), np.zeros((3, 6)), np.zeros((2, 10**3)), np.zeros(6), [["a", "b"], ["c", "d"]]]
)
def test_evaluate_batch_rejects_bad_times(times):
    batch = g.stack_scenarios([g.paper_approach(), g.paper_approach(5000.0)])
    with pytest.raises(ValueError, match="^times:"):
        g.evaluate_batch(batch, times, progress=False)
