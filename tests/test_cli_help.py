"""The command line explains itself (issue #15): every subcommand, option and argument has a
help line stating its default, every subcommand an example, and ``--help`` runs. Nothing here
plans a scenario or compiles anything."""

import argparse
import importlib
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from glideslope_jax import _cli
from glideslope_jax._batch_cli import sample_scenarios
from glideslope_jax._closedloop import DEFAULT_ERRORS
from glideslope_jax._timing import MAX_IMPULSES


def _subcommands(parser):
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


@pytest.fixture(scope="module")
def subparsers():
    return _subcommands(_cli.build_parser())


def test_every_registered_subcommand_is_present(subparsers):
    assert set(subparsers) == set(_cli.COMMANDS)
    assert f"N from 2 to {MAX_IMPULSES}," in _cli.SCENARIO_FORMAT


@pytest.mark.parametrize(
    "broken",
    [
        "glideslope_jax._batch_cli",
        "glideslope_jax._sample_cli",
        "glideslope_jax._trade_cli",
        "glideslope_jax._montecarlo_cli",
    ],
)
def test_a_broken_subcommand_module_fails_loudly(monkeypatch, broken):
    # The command modules are imported explicitly: one that cannot be imported fails the
    # command line's own import (its commands never silently disappear).
    package, _, name = broken.rpartition(".")
    monkeypatch.setitem(sys.modules, broken, None)  # "import broken" now raises ImportError
    monkeypatch.delattr(sys.modules[package], name)  # (or "from . import" finds the old one)
    monkeypatch.delitem(sys.modules, "glideslope_jax._cli")
    with pytest.raises(ImportError, match=name):
        importlib.import_module("glideslope_jax._cli")


@pytest.mark.parametrize("name", _cli.COMMANDS)
def test_every_argument_has_help_with_its_default(subparsers, name):
    sp = subparsers[name]
    assert sp.description and sp.description.strip(), f"{name}: no description"
    for a in sp._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        what = f"{name} {'/'.join(a.option_strings) or a.dest}"
        assert a.help and a.help is not argparse.SUPPRESS and a.help.strip(), f"{what}: no help"
        if a.required and a.option_strings:
            assert "required" in a.help, f"{what}: does not say it is required"
        elif a.default not in (None, False):
            assert "%(default)s" in a.help, f"{what}: does not state its default"
    sp.format_help()  # a stray % in a help string would raise here


@pytest.mark.parametrize("name", _cli.COMMANDS)
def test_every_subcommand_has_an_example(subparsers, name):
    epilog = subparsers[name].epilog or ""
    assert "example" in epilog and f"glideslope {name} " in epilog
    assert subparsers[name].formatter_class is argparse.RawDescriptionHelpFormatter  # examples keep their lines


def test_help_runs_as_a_command():
    # A fresh interpreter, as a user runs it; the subcommands' --help below run in this
    # process (the same parser and main(), without a start-up of JAX each).
    cmd = [sys.executable, "-m", "glideslope_jax._cli", "--help"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: glideslope")
    assert "example" in r.stdout


@pytest.mark.parametrize("name", _cli.COMMANDS)
def test_help_runs(name, capsys):
    with pytest.raises(SystemExit) as exit_:
        _cli.main([name, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: glideslope {name}")
    assert "example" in out


def test_montecarlo_help_shows_the_default_errors(subparsers):
    text = " ".join(subparsers["montecarlo"].format_help().split())
    e = DEFAULT_ERRORS
    assert (e.nav_pos_sigma, e.nav_vel_sigma, e.burn_scale_sigma) == (1.0, 0.01, 0.01)
    assert abs(e.burn_point_sigma_deg - 1.0) < 1e-12
    for s in ("else 1 m)", "else 0.01 m/s)", "that is 1 %)", "else 1 deg)", "1 m and 0.01 m/s navigation",
              "1 % burn scale, 1 deg burn pointing"):  # fmt: skip
        assert s in text, s


def test_sample_draws_what_its_help_says():
    rows = sample_scenarios(400, seed=3)
    n = np.array([r["impulses"] for r in rows])
    assert set(n) == set(range(4, 11))
    approach = 0
    for r in rows:
        r0, rT = np.linalg.norm(r["r0"]), np.linalg.norm(r["rT"])
        far, near = max(r0, rT), min(r0, rT)
        approach += r0 > rT
        assert 1e3 - 100 < far < 20e3 + 100 and 50 - 40 < near < 500 + 40
        c = r["constraints"]
        assert set(c) in (set(), {"fov_deg", "min_gap", "max_dv"})
        if c:
            assert 20 <= c["fov_deg"] <= 90 and 0 <= c["min_gap"] <= 0.5 * r["duration"] / (r["impulses"] - 1) + 0.05
    assert 0.5 < approach / len(rows) < 0.7
    assert 0.15 < np.mean([not r["constraints"] for r in rows]) < 0.35


def _fake_plan(times, dv):
    dv = np.asarray(dv, float)
    return SimpleNamespace(times=np.asarray(times, float), dv_norm=dv, total_dv=dv.sum(), max_fov_deg=19.99,
                           feasible=True)  # fmt: skip


def test_reproduce_table_rows_line_up():
    table1 = {
        "equal": {"times": None, "dv": [7.5, 7.9, 3.1, 1.2, 0.5, 0.1], "total": 20.5453, "max_fov_deg": 10.7366},
        "logmap": {
            "times": [0, 1, 2, 3, 4, 5],
            "dv": [9.0, 6.6, 1.7, 0.5, 0.2, 0.07],
            "total": 18.4,
            "max_fov_deg": 19.9,
        },
    }
    plans = {c: _fake_plan(np.linspace(0, 4581.91, 6), table1[c]["dv"]) for c in table1}
    lines, rows = _cli.table1_lines(table1, plans, plans, (8.6, 1.3, 18.4), (8.61, 1.31))
    table = [ln for ln in lines if " | " in ln]
    assert len(table) == 2 * (1 + 6 + 2)
    bars = {tuple(i for i, ch in enumerate(ln) if ch == "|") for ln in table}
    assert len(bars) == 1, "\n".join(table)
    assert any(ln.lstrip().startswith("total m/s") for ln in table)
    assert any(ln.lstrip().startswith("max FOV") for ln in table)
    assert len(rows) == 12 and rows[0]["column"] == "equal"
