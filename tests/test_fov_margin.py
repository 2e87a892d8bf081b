"""A planning margin on the field of view (issue #15): ``constraints.fov_margin_deg``.

The planner plans inside the cone of half-angle fov_deg / 2 - margin; the reported FOV check,
the reported margin and the Monte Carlo's P(leave FOV) use the real cone. Bad margins are
input errors naming the field (exit code 2; a batch row's invalid_input).
"""

import copy
import json
import math

import pytest

from glideslope_jax._batch_cli import plan_rows
from glideslope_jax._cli import _plan_one, main
from glideslope_jax._io import parse_scenario

HALF = 20.0  # the README example's half-angle [deg] (fov_deg 40)
APPROACH = {"r0": [10000, 0, 0], "v0": [-10, 0, 0], "rT": [150, 0, 0], "vT": [-0.1, 0, 0],
            "altitude": 400000, "duration": 4581.91, "impulses": 6,
            "constraints": {"fov_deg": 40, "min_gap": 100, "max_dv": 15, "axis_angle_deg": 0},
            "firing": "optimize"}  # fmt: skip


def scenario(margin=None, **patch):
    d = copy.deepcopy(APPROACH)
    if margin is not None:
        d["constraints"]["fov_margin_deg"] = margin
    d.update(patch)
    return d


def write(tmp_path, d, name="scenario.json"):
    path = tmp_path / name
    path.write_text(d if isinstance(d, str) else json.dumps(d))
    return str(path)


@pytest.fixture(scope="module")
def plans():
    """The README example planned without and with a 2 deg margin."""
    return {m: _plan_one(scenario(m)) for m in (None, 2)}


def test_margin_plan_stays_inside_the_tightened_cone(plans):
    p0, p2 = plans[None], plans[2]
    assert p0["status"] == p2["status"] == "ok"
    assert p0["max_fov_deg"] > HALF - 2  # without a margin the optimum rides the limit
    assert p2["max_fov_deg"] <= HALF - 2 + 1e-6
    assert p2["total_dv"] >= p0["total_dv"]
    assert p2["fov_ok"] and p0["fov_ok"]
    assert p2["fov_margin_planned_deg"] == 2 and p0["fov_margin_planned_deg"] == 0
    for p in (p0, p2):
        assert p["fov_margin_deg"] == pytest.approx(HALF - p["max_fov_deg"], abs=1e-12)
    assert p2["fov_margin_deg"] >= 2 - 1e-6


def test_batch_rows_plan_with_the_margin(plans):
    rows = plan_rows([scenario(id="a"), scenario(2, id="b")], chunk=2, progress=False)
    for row, p in zip(rows, (plans[None], plans[2])):
        assert row["status"] == "ok"
        assert row["total_dv"] == pytest.approx(p["total_dv"], rel=1e-9)
        assert row["fov_margin_deg"] == pytest.approx(HALF - row["max_fov_deg"], abs=1e-12)
    assert rows[1]["max_fov_deg"] <= HALF - 2 + 1e-6 and rows[1]["fov_margin_planned_deg"] == 2


def test_evaluated_plan_reports_against_the_real_cone():
    # Equal spacing peaks at 10.74 deg (Table 1): inside the real 20 deg half-angle, outside
    # the 8 deg one a 12 deg margin plans against.
    ok = _plan_one(scenario(2, firing="equal"))
    assert ok["status"] == "ok" and ok["fov_margin_deg"] == pytest.approx(HALF - ok["max_fov_deg"])
    bad = _plan_one(scenario(12, firing="equal"))
    assert bad["status"] == "infeasible_constraints"
    assert bad["fov_ok"] is True  # the real cone holds the plan
    assert "fov_margin_deg" in bad["error"] and bad["fov_margin_deg"] is None


def test_parsed_cones():
    p = parse_scenario(scenario(2))
    assert math.degrees(float(p.scenario.fov)) == pytest.approx(36.0)
    assert math.degrees(float(p.sensor.fov)) == pytest.approx(40.0)
    assert p.fov_margin_deg == 2.0
    q = parse_scenario(scenario())
    assert q.sensor is q.scenario and q.fov_margin_deg == 0.0
    # Unchecked parsing (validate=False) makes a bad margin an invalid row: a NaN cone.
    assert math.isnan(float(parse_scenario(scenario(-1), validate=False).scenario.fov))


def test_monte_carlo_margin_lowers_p_leave_fov(tmp_path, capsys):
    summaries = {}
    for m in (None, 2):
        out = tmp_path / f"mc{m}"
        argv = ["montecarlo", write(tmp_path, scenario(m), f"s{m}.json"), "--runs", "40", "--seed", "0",
                "--truth", "cw", "--plot-runs", "0", "--out", str(out)]  # fmt: skip
        assert main(argv) == 0
        text = capsys.readouterr().out
        assert "nominal FOV margin [deg]" in text
        summaries[m] = json.loads((out / "summary.json").read_text())
    s0, s2 = summaries[None], summaries[2]
    for s in (s0, s2):
        assert s["half_fov_deg"] == pytest.approx(HALF)  # counted against the real cone
    assert s2["fov_margin_planned_deg"] == 2 and s0["fov_margin_planned_deg"] == 0
    assert s2["nominal"]["max_fov_deg"] <= HALF - 2 + 1e-6
    assert s2["nominal"]["fov_margin_deg"] >= 2 - 1e-6
    assert s2["closed_loop"]["p_fov_exit"] < s0["closed_loop"]["p_fov_exit"]


BAD = [
    (-1, "must be >= 0"),
    ("2", "must be a number"),
    (True, "must be a number"),
    (20, "less than the half-angle"),
    (25.5, "less than the half-angle"),
    ("NaN", "must be finite"),  # the JSON literal NaN
]


def _text(margin, drop_fov=False):
    d = scenario(0.5 if margin == "NaN" else margin)
    if drop_fov:
        del d["constraints"]["fov_deg"]
    text = json.dumps(d)
    return text.replace('"fov_margin_deg": 0.5', '"fov_margin_deg": NaN') if margin == "NaN" else text


@pytest.mark.parametrize("command", ["plan", "montecarlo"])
@pytest.mark.parametrize("margin, why", [*BAD, (1, "needs constraints.fov_deg")])
def test_bad_margin_cli_exit_2(tmp_path, capsys, command, margin, why):
    text = _text(margin, drop_fov=why.startswith("needs"))
    argv = [command, write(tmp_path, text)] + (["--out", str(tmp_path / "o")] if command == "montecarlo" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "constraints.fov_margin_deg" in err and why in err
    assert "compiling" not in err  # rejected before anything compiles


def test_bad_margin_batch_rows(tmp_path, capsys):
    lines = [_text(m).replace("{", f'{{"id": "r{i}", ', 1) for i, (m, _) in enumerate(BAD)]
    lines.append(_text(1, drop_fov=True).replace("{", '{"id": "nofov", ', 1))
    src, dst = tmp_path / "in.jsonl", tmp_path / "out.jsonl"
    src.write_text("\n".join(lines) + "\n")
    assert main(["batch", str(src), "--out", str(dst)]) == 0
    rows = [json.loads(line) for line in dst.read_text().splitlines()]
    assert len(rows) == len(BAD) + 1
    for row, (_, why) in zip(rows, [*BAD, (1, "needs constraints.fov_deg")]):
        assert row["status"] == "invalid_input"
        assert row["error"].startswith("constraints.fov_margin_deg") and why in row["error"]
        assert row["fov_margin_deg"] is None


def test_csv_column(tmp_path):
    from glideslope_jax._batch_cli import read_rows

    src = tmp_path / "in.csv"
    src.write_text("id,r0_x,r0_y,r0_z,v0_x,v0_y,v0_z,rT_x,rT_y,rT_z,vT_x,vT_y,vT_z,fov_deg,fov_margin_deg\n"
                   "c,10000,0,0,-10,0,0,150,0,0,-0.1,0,0,40,2\n")  # fmt: skip
    (row,) = read_rows(src)
    assert row["constraints"] == {"fov_deg": 40.0, "fov_margin_deg": 2.0}
