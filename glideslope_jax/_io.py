"""Scenario files (JSON objects) to Scenario objects and results to JSON-ready dicts.

The keys are those of ``glideslope plan`` (README): r0, v0, rT, vT [m, m/s]; altitude [m] or
mean_motion [rad/s]; duration [s]; impulses (N); constraints {fov_deg, min_gap, max_dv,
axis_angle_deg}; firing: "equal" | "search" | "optimize" | {"logmap": {"a", "n"}} |
{"times": [...]}. Every error is a ValueError whose message starts with the field's name.
"""

from __future__ import annotations

import math

import numpy as np

from ._plan import Plan
from ._results import RESULTS
from ._scenario import Scenario

SCENARIO_KEYS = {"id", "r0", "v0", "rT", "vT", "altitude", "mean_motion", "duration", "impulses", "constraints",
                 "firing", "errors"}  # fmt: skip
CONSTRAINT_KEYS = {"fov_deg", "min_gap", "max_dv", "axis_angle_deg"}
FIRING_WORDS = ("equal", "search", "optimize")


def parse_firing(firing):
    """Normalise the ``firing`` entry: returns (kind, payload) with kind in
    equal/search/optimize/logmap/times."""
    if firing is None:
        return "equal", None
    if isinstance(firing, str):
        if firing not in FIRING_WORDS:
            raise ValueError(f"firing: must be one of {', '.join(FIRING_WORDS)}, or an object; got {firing!r}")
        return firing, None
    if not isinstance(firing, dict) or len(firing) != 1:
        raise ValueError('firing: must be "equal", "search", "optimize", {"logmap": {...}} or {"times": [...]}')
    ((kind, val),) = firing.items()
    if kind == "logmap":
        if not isinstance(val, dict) or set(val) != {"a", "n"}:
            raise ValueError('firing.logmap: needs exactly the keys "a" and "n"')
        a, n = _number("firing.logmap.a", val["a"]), _number("firing.logmap.n", val["n"])
        if not a > 0:
            raise ValueError(f"firing.logmap.a: must be > 0, got {a}")
        if not n > 0:
            raise ValueError(f"firing.logmap.n: must be > 0, got {n}")
        return "logmap", (a, n)
    if kind == "times":
        if not isinstance(val, list) or len(val) < 2:
            raise ValueError("firing.times: must be a list of at least 2 times [s]")
        t = np.array([_number(f"firing.times[{i}]", x) for i, x in enumerate(val)])
        if t[0] != 0:
            raise ValueError(f"firing.times: the first time must be 0, got {t[0]}")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"firing.times: must be strictly increasing; [{i + 1}] = {t[i + 1]} <= [{i}] = {t[i]}")
        return "times", t
    raise ValueError(f"firing: unknown method {kind!r}")


def _number(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name}: must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {v!r}")
    return x


def _vec(name, v):
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{name}: must be a list of 3 numbers, got {v!r}")
    return [_number(f"{name}[{i}]", x) for i, x in enumerate(v)]


def scenario_from_dict(d, validate=True):
    """Parse a scenario object. Returns (Scenario, N, (firing kind, payload)).

    With ``validate=False`` (batches) physical errors (unreachable T, r0 = rT, ...) do not
    raise: they come back as the row's status. Malformed structure always raises.
    """
    if not isinstance(d, dict):
        raise ValueError(f"scenario: must be a JSON object, got {type(d).__name__}")
    unknown = set(d) - SCENARIO_KEYS
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown key (known: {', '.join(sorted(SCENARIO_KEYS))})")
    for k in ("r0", "v0", "rT", "vT"):
        if k not in d:
            raise ValueError(f"{k}: missing")
    vec = {k: (_vec(k, d[k]) if validate else _vec_loose(k, d[k])) for k in ("r0", "v0", "rT", "vT")}
    cons = d.get("constraints") or {}
    if not isinstance(cons, dict):
        raise ValueError("constraints: must be an object")
    unknown = set(cons) - CONSTRAINT_KEYS
    if unknown:
        raise ValueError(f"constraints.{sorted(unknown)[0]}: unknown key (known: {', '.join(sorted(CONSTRAINT_KEYS))})")
    kw = {}
    for k in CONSTRAINT_KEYS:
        if cons.get(k) is not None:
            kw[k] = _number(f"constraints.{k}", cons[k]) if validate else _loose(cons[k])
    N = d.get("impulses", 6)
    if isinstance(N, bool) or not isinstance(N, int) or N < 2:
        raise ValueError(f"impulses: must be an integer >= 2, got {N!r}")
    kind, payload = parse_firing(d.get("firing"))
    duration = d.get("duration")
    if kind == "times":
        if len(payload) != N and "impulses" in d:
            raise ValueError(f"firing.times: {len(payload)} times but impulses = {N}")
        N = len(payload)
        if duration is not None and abs(float(duration) - payload[-1]) > 1e-9 * payload[-1]:
            raise ValueError(f"duration: {duration} s differs from the last firing time {payload[-1]} s")
        duration = payload[-1]
    if duration is not None:
        duration = _number("duration", duration) if validate else _loose(duration)
    for k in ("altitude", "mean_motion"):
        if d.get(k) is not None:
            kw[k] = _number(k, d[k]) if validate else _loose(d[k])
    scn = Scenario.create(vec["r0"], vec["v0"], vec["rT"], vec["vT"], duration, validate=validate, **kw)
    return scn, N, (kind, payload)


def _loose(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _vec_loose(name, v):
    # Structure is always checked; only the values may be bad (they become the row's status).
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{name}: must be a list of 3 numbers, got {v!r}")
    return [_loose(x) for x in v]


def _f(x):
    x = float(x)
    return x if math.isfinite(x) else None


def plan_to_dict(p: Plan) -> dict:
    """A Plan as plain JSON-ready numbers (units in the key names' docs: s, m, m/s, deg)."""
    return {
        "status": RESULTS(int(p.result)).name,
        "feasible": bool(p.feasible),
        "times": [_f(t) for t in np.asarray(p.times)],
        "positions": [[_f(x) for x in row] for row in np.asarray(p.positions)],
        "dv": [[_f(x) for x in row] for row in np.asarray(p.dv)],
        "dv_norm": [_f(x) for x in np.asarray(p.dv_norm)],
        "total_dv": _f(p.total_dv),
        "max_fov_deg": _f(p.max_fov_deg),
        "fov_arc_deg": [_f(x) for x in np.asarray(p.fov_arc_deg)],
        "min_gap": _f(p.min_gap),
        "largest_dv": _f(p.largest_dv),
        "fov_ok": bool(p.fov_ok),
        "gap_ok": bool(p.gap_ok),
        "dv_ok": bool(p.dv_ok),
        "beta": _f(p.beta),
        "b": _f(p.b),
    }
