"""``glideslope batch``, ``glideslope sample`` and ``glideslope trade``."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

VEC_KEYS = ("r0", "v0", "rT", "vT")
AXES = ("x", "y", "z")


def add_parser(sub):
    b = sub.add_parser("batch", help="plan many scenarios (JSON lines or CSV) into one output row each")
    b.add_argument("scenarios", help="input .jsonl (one scenario object per line, with an id) or .csv")
    b.add_argument("--out", required=True, help="output .jsonl or .csv (format from the extension)")
    b.add_argument("--method", choices=("search", "optimize"), default="optimize",
                   help="stages for rows without a 'firing' key (default: optimize)")  # fmt: skip
    b.add_argument("--chunk", type=int, default=64, help="rows per compiled chunk (default 64)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--full", action="store_true", help="use the full SolverConfig instead of the fast batch one")
    b.set_defaults(func=cmd_batch)
    s = sub.add_parser("sample", help="write random scenarios for trials and benchmarks")
    s.add_argument("--count", type=int, required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="output .jsonl or .csv")
    s.set_defaults(func=cmd_sample)
    t = sub.add_parser("trade", help="fuel against T and against N for one scenario, with Pareto plots")
    t.add_argument("scenario")
    t.add_argument("--out", required=True, help="output folder")
    t.add_argument("--durations", type=int, default=16, help="number of durations to try (default 16)")
    t.add_argument("--impulses", default="4,5,6,7,8", help="comma-separated N values (default 4,5,6,7,8)")
    t.set_defaults(func=cmd_trade)


# ------------------------------------------------------------------------------------ reading


def read_rows(path):
    """Rows of a .jsonl or .csv scenario file as dicts (CSV columns flattened as r0_x, ...)."""
    from ._cli import UsageError

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise UsageError(f"{path}: cannot read ({e.strerror})") from None
    if p.suffix.lower() == ".csv":
        return [_row_from_csv(r) for r in csv.DictReader(text.splitlines())]
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            rows.append({"_error": f"line {i}: malformed JSON: {e.msg}"})
    return rows


def _num(v):
    if v is None or v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return v


def _row_from_csv(r):
    d = {}
    for k in VEC_KEYS:
        d[k] = [_num(r.get(f"{k}_{a}")) for a in AXES]
    for k in ("duration", "altitude", "mean_motion"):
        if r.get(k) not in (None, ""):
            d[k] = _num(r[k])
    if r.get("impulses") not in (None, ""):
        d["impulses"] = int(float(r["impulses"]))
    cons = {k: _num(r[k]) for k in ("fov_deg", "min_gap", "max_dv", "axis_angle_deg") if r.get(k) not in (None, "")}
    if cons:
        d["constraints"] = cons
    if r.get("firing"):
        f = r["firing"]
        d["firing"] = json.loads(f) if f.startswith("{") else f
    if r.get("id") not in (None, ""):
        d["id"] = r["id"]
    return d


# -------------------------------------------------------------------------------------- batch


def plan_rows(rows, method="optimize", chunk=64, seed=0, config=None, progress=None):
    """Plan scenario dicts; returns one result dict per row, in order, each with id and status.

    Rows are grouped by (N, kind): search/optimize rows go through :func:`plan_batch`, rows
    with explicit firing (equal, logmap, times) through :func:`evaluate_batch`. A row that
    cannot be parsed gets status invalid_input and its message.
    """
    from ._batch import evaluate_batch, plan_batch, stack_scenarios
    from ._io import plan_to_dict, scenario_from_dict
    from ._pipeline import FAST, STAGES
    from ._plan import Plan
    from ._results import RESULTS
    from ._timing import equal_times, logmap_times

    config = FAST if config is None else config
    out = [None] * len(rows)
    groups = {}
    for i, d in enumerate(rows):
        rid = d.get("id", i) if isinstance(d, dict) else i
        try:
            if "_error" in d:
                raise ValueError(d["_error"])
            if isinstance(d, dict) and "firing" not in d:
                d = {**d, "firing": method}
            scn, N, (kind, payload) = scenario_from_dict(d, validate=False)
        except (ValueError, TypeError) as e:
            out[i] = {"id": rid, "status": RESULTS.invalid_input.name, "error": str(e)}
            continue
        key = (N, "plan:" + kind) if kind in ("search", "optimize") else (N, "eval")
        if kind == "equal":
            times = np.asarray(equal_times(scn.duration, N))
        elif kind == "logmap":
            times = np.asarray(logmap_times(scn.duration, N, *payload))
        elif kind == "times":
            times = np.asarray(payload, float)
        else:
            times = None
        groups.setdefault(key, []).append((i, rid, scn, times))
    for (N, kind), items in groups.items():
        scns = stack_scenarios([s for _, _, s, _ in items])
        if kind == "eval":
            plans = evaluate_batch(scns, np.stack([t for *_, t in items]), progress=progress)
            for j, (i, rid, _, _) in enumerate(items):
                p = Plan(*(np.asarray(x)[j] for x in plans))
                out[i] = {"id": rid, **plan_to_dict(p), "method": "evaluate"}
            continue
        b = plan_batch(scns, N, method=kind[5:], config=config, seed=seed, chunk=chunk, progress=progress)
        for j, (i, rid, _, _) in enumerate(items):
            p = Plan(*(np.asarray(x)[j] for x in b.best))
            row = {"id": rid, **plan_to_dict(p)}
            row["status"] = RESULTS(int(b.status[j])).name
            row["method"] = kind[5:]
            row["best_stage"] = STAGES[int(b.stage[j])]
            for s, v in zip(STAGES, b.stage_dv[j]):
                row[f"{s}_total_dv"] = None if not math.isfinite(v) else float(v)
            row["grid_a"], row["grid_n"] = float(b.grid_an[j, 0]), float(b.grid_an[j, 1])
            row["iterations"] = int(b.iterations[j])
            row["final_penalty"] = float(b.final_penalty[j])
            row["converged"] = bool(b.converged[j])
            out[i] = row
    return out


def _flatten(row):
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
            flat[k] = json.dumps(v)
        else:
            flat[k] = v
    return flat


def write_rows(path, rows):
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
                f.write(json.dumps(r) + "\n")


def cmd_batch(args):
    from ._cli import _x64

    _x64()
    from ._batch import summarize
    from ._pipeline import SolverConfig
    from ._results import RESULTS

    rows = read_rows(args.scenarios)
    t0 = time.perf_counter()
    out = plan_rows(rows, args.method, args.chunk, args.seed, SolverConfig() if args.full else None)
    dt = time.perf_counter() - t0
    write_rows(args.out, out)
    status = np.array([RESULTS[r["status"]] for r in out])
    fuel = np.array([r.get("total_dv") or np.nan for r in out], float)
    print(summarize(status, fuel), file=sys.stderr)
    print(f"  {len(out)} rows in {dt:.1f} s ({len(out) / max(dt, 1e-9):.1f} scenarios/s, compilation included); "
          f"wrote {args.out}", file=sys.stderr)  # fmt: skip
    return 0


# ------------------------------------------------------------------------------------- sample


def sample_scenarios(count, seed=0):
    """Random scenario dicts: approaches and departures in any in-plane direction, with
    out-of-plane offsets, far ends 1-20 km, near ends 50-500 m, reachable durations, N 4-10,
    constraints from none to tight. Deterministic for a seed."""
    from ._profile import linear_transfer_time

    rng = np.random.default_rng(seed)
    rows = []
    for i in range(count):
        ang = rng.uniform(-np.pi, np.pi)
        e = np.array([np.cos(ang), 0.0, np.sin(ang)])
        far = rng.uniform(1e3, 20e3) * e + np.array([0, rng.normal(0, 0.02) * 1e3, 0])
        near = rng.uniform(50, 500) * e + np.array([0, rng.normal(0, 10.0), 0])
        approach = rng.random() < 0.6
        r0, rT = (far, near) if approach else (near, far)
        rho_T = np.linalg.norm(rT - r0)
        u = (rT - r0) / rho_T
        fast_rate = rho_T / rng.uniform(300, 2000)
        slow_rate = rng.uniform(0.02, 0.3)
        rd0, rdT = (fast_rate, slow_rate) if approach else (slow_rate, fast_rate)
        t_lin = float(linear_transfer_time(rd0, rdT, rho_T))
        t_lim = rho_T / rd0
        if approach:
            T = rng.uniform(max(1.05 * t_lim, 0.6 * t_lin), 1.6 * t_lin)
        else:
            T = rng.uniform(0.6 * t_lin, min(1.4 * t_lin, 0.95 * t_lim))
        N = int(rng.integers(4, 11))
        tight = rng.uniform()
        cons = {}
        if tight > 0.25:
            cons["fov_deg"] = float(np.round(rng.uniform(30, 90) if tight < 0.7 else rng.uniform(20, 40), 2))
            cons["min_gap"] = float(np.round(rng.uniform(0, 0.5) * T / (N - 1), 1))
            cons["max_dv"] = float(np.round(rng.uniform(1.0, 3.0) * fast_rate, 3))
        rows.append({
            "id": f"s{i:06d}", "r0": np.round(r0, 3).tolist(), "v0": np.round(rd0 * u, 6).tolist(),
            "rT": np.round(rT, 3).tolist(), "vT": np.round(rdT * u, 6).tolist(), "duration": round(float(T), 3),
            "impulses": N, "constraints": cons,
        })  # fmt: skip
    return rows


def cmd_sample(args):
    if args.count < 1:
        from ._cli import UsageError

        raise UsageError("--count: must be >= 1")
    rows = sample_scenarios(args.count, args.seed)
    if Path(args.out).suffix.lower() == ".csv":
        flat = []
        for r in rows:
            f = {"id": r["id"]}
            for k in VEC_KEYS:
                f.update({f"{k}_{a}": x for a, x in zip(AXES, r[k])})
            f.update({k: r[k] for k in ("duration", "impulses")})
            f.update({k: r["constraints"].get(k, "") for k in ("fov_deg", "min_gap", "max_dv")})
            flat.append(f)
        write_rows(args.out, flat)
    else:
        write_rows(args.out, rows)
    print(f"wrote {len(rows)} scenarios to {args.out}", file=sys.stderr)
    return 0


# -------------------------------------------------------------------------------------- trade


def cmd_trade(args):
    from ._cli import UsageError, _load_json, _x64

    _x64()
    from ._io import scenario_from_dict
    from ._trade import plot_trade, trade_study

    d = _load_json(args.scenario)
    try:
        scn, N, _ = scenario_from_dict(d)
        ns = [int(x) for x in args.impulses.split(",")]
    except ValueError as e:
        raise UsageError(str(e)) from None
    res = trade_study(scn, N, n_durations=args.durations, impulses=ns)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    files = plot_trade(res, out)
    (out / "trade.json").write_text(json.dumps(res.to_dict(), indent=2))
    print(res.table())
    print(f"wrote {', '.join(files + ['trade.json'])} to {out}/", file=sys.stderr)
    return 0
