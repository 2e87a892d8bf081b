"""Plan the scenario rows of a batch file: each row checked alone (a bad one becomes its own
``invalid_input`` row), the rest grouped for the batch planner, one result row per input row,
in order (what ``glideslope batch`` plans each block of rows with)."""

from __future__ import annotations

import numpy as np

from ._cli_common import one_line
from ._rows import BadLine


def plan_rows(rows, method="optimize", *, chunk=None, seed=0, config=None, progress=None, log=None, offset=0,
              announced=None, client=None, buckets=None):  # fmt: skip
    """Plan scenario dicts; returns one result dict per row, in order, each with id and status.

    Search/optimize rows of every N go through one :func:`plan_batch` call per method (it
    buckets them by N, :data:`glideslope_jax.BUCKETS`), rows with explicit firing (equal,
    logmap, times) through one :func:`evaluate_batch` per N. A row that
    fails the input checks (as ``glideslope plan`` would reject it) never reaches the solver:
    it gets status ``invalid_input`` (or ``unreachable_duration``), null numbers and the
    check's message in ``error``, so it cannot change any other row. Every row whose status
    is not ok has null numbers and an ``error``. A row with ``constraints.fov_margin_deg`` is
    planned inside the tightened cone; its ``fov_ok`` and ``fov_margin_deg`` are judged
    against the real one (:func:`glideslope_jax._io.plan_to_dict`).

    ``log``: optional callable(message) told, before any group is planned, which planners
    compile (when any row is planned, not only evaluated), and before each group its N,
    size and place (the CLI prints these to stderr). ``offset``: the first row's index in the
    whole input (a row without an id gets its index as id). ``announced``: optional set of
    the planners already announced to ``log`` (updated; a streamed batch says it once).
    ``client``: a Dask client whose workers plan the chunks (:func:`glideslope_jax.plan_batch`).
    ``buckets``: the mixed-N planners' slot counts (default :data:`glideslope_jax.BUCKETS`).
    """
    from ._batch import evaluate_batch, plan_batch, stack_scenarios, trim_plan
    from ._io import _f, explicit_times, failed_row, parse_scenario, plan_to_dict
    from ._pipeline import STAGES, SolverConfig, bucket_supported
    from ._plan import Plan
    from ._results import RESULTS
    from ._scenario import UnreachableDurationError

    config = SolverConfig() if config is None else config
    out = [None] * len(rows)
    groups = {}
    for i, d in enumerate(rows):
        rid = d.get("id", offset + i) if isinstance(d, dict) else offset + i
        try:
            if isinstance(d, BadLine):
                raise ValueError(d.error)
            if isinstance(d, dict) and "firing" not in d:
                d = {**d, "firing": method}
            parsed = parse_scenario(d, host=True)  # NumPy fields: stacked below, moved once
            scn, N, (kind, _) = parsed.scenario, parsed.N, parsed.firing
            times = explicit_times(parsed)
        except UnreachableDurationError as e:
            out[i] = {"id": rid, **failed_row(RESULTS.unreachable_duration.name, one_line(e))}
            continue
        except (ValueError, TypeError, OverflowError, RecursionError) as e:
            out[i] = {"id": rid, **failed_row(RESULTS.invalid_input.name, one_line(e))}
            continue
        # Planned rows of every N share one group (the batch planner buckets them by N);
        # circular and eccentric targets are planned apart (CW and Yamanaka-Ankersen programs).
        ecc = scn.target is not None
        key = ("plan", kind, ecc) if times is None else ("eval", N, ecc)
        groups.setdefault(key, []).append((i, rid, scn, N, times, {"sensor": parsed.sensor,
                                                                    "fov_margin_deg": parsed.fov_margin_deg}))  # fmt: skip
    planned = _planners(groups, bucket_supported(config), buckets)
    if announced is not None:
        methods = tuple(sorted({k[1] for k in groups if k[0] == "plan"}))
        planned = [n for n in planned if (n, methods) not in announced]
        announced.update((n, methods) for n in planned)
    if log is not None and planned:
        from ._cli_common import compile_message

        log(compile_message(planned))
    for g, ((what, arg, ecc), items) in enumerate(groups.items(), 1):
        if log is not None:
            target = "eccentric target; " if ecc else ""
            if what == "eval":
                log(f"N={arg}: {len(items)} row{'s' * (len(items) != 1)} (explicit firing, evaluated; "
                    f"{target}group {g} of {len(groups)})")  # fmt: skip
            else:
                ns = sorted({it[3] for it in items})
                span = f"N={ns[0]}" if len(ns) == 1 else f"N from {ns[0]} to {ns[-1]}"
                log(f"{span}: {len(items)} row{'s' * (len(items) != 1)} ({arg}; {target}group {g} of {len(groups)})")
        scns = stack_scenarios([s for _, _, s, _, _, _ in items])
        if what == "eval":
            plans = evaluate_batch(scns, np.stack([t for _, _, _, _, t, _ in items]), progress=progress)
            for j, (i, rid, scn, _, _, fov) in enumerate(items):
                p = Plan(*(np.asarray(x)[j] for x in plans))
                out[i] = {"id": rid, **plan_to_dict(p, scn, **fov), "method": "evaluate"}
            continue
        Ns = np.array([it[3] for it in items])
        b = plan_batch(scns, Ns, method=arg, config=config, seed=seed, chunk=chunk, progress=progress, client=client,
                       buckets=buckets)  # fmt: skip
        for j, (i, rid, scn, N, _, fov) in enumerate(items):
            p = trim_plan(Plan(*(np.asarray(x)[j] for x in b.best)), N)
            row = {"id": rid, **plan_to_dict(p, scn, status=int(b.status[j]), **fov)}
            ok = row["status"] == RESULTS.ok.name
            row["method"] = arg
            row["best_stage"] = STAGES[int(b.stage[j])] if ok else None
            for s, v in zip(STAGES, b.stage_dv[j]):
                row[f"{s}_total_dv"] = _f(v) if ok else None
            row["grid_a"], row["grid_n"] = (_f(b.grid_an[j, 0]), _f(b.grid_an[j, 1])) if ok else (None, None)
            row["iterations"] = int(b.iterations[j])
            row["final_penalty"] = _f(b.final_penalty[j]) if ok else None
            row["kkt_residual"] = _f(b.kkt_residual[j]) if ok else None
            row["converged"] = bool(b.converged[j])
            out[i] = row
    return out


def _planners(groups, share, buckets=None):
    """Names of the planners plan_batch compiles for the planned groups ("N<=10" for a bucket,
    "N=6" for a bucket whose rows share one N: it runs that N's program), in slot order."""
    from ._batch import bucket_of

    names = set()
    for k, items in groups.items():
        if k[0] != "plan":
            continue
        by = {}
        for it in items:
            by.setdefault(bucket_of(it[3], buckets) if share else it[3], set()).add(it[3])
        tag = " (eccentric target)" if len(k) > 2 and k[2] else ""
        for b, ns in by.items():
            names.add((b, f"N<={b}{tag}") if len(ns) > 1 else (min(ns), f"N={min(ns)}{tag}"))
    return [name for _, name in sorted(names)]
