"""Print Markdown tables of the benchmark results in benchmarks/results/*.json (for the README).

Reads the files written by ``bench_grid.py``, ``bench_case3.py``, ``bench_compile.py``,
``bench_batch.py``, ``bench_mixed_n.py``, ``bench_first_calls.py`` and ``eccentric_study.py``
(other JSON files there are listed on stderr and skipped). Run:
``python benchmarks/make_readme_table.py [RESULTS_DIR]``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def _f(x, fmt="{:.3g}"):
    return "-" if x is None else fmt.format(x)


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def machine_line(m):
    load = m.get("load_avg_1_5_15")
    load_s = f", load average {load[0]:.1f} during the run" if load else ""
    return (f"_{m.get('cpu', '?')}, {m.get('cores_usable', m.get('cores', '?'))} cores, "
            f"{', '.join(m.get('jax_devices', []))}; jax {m.get('jax', '?')}, numpy {m.get('numpy', '?')}, "
            f"scipy {m.get('scipy', '?')}{load_s}._")  # fmt: skip


def grid_table(d):
    rows = []
    for r in d["rows"]:
        rows.append([
            f"{r['grid']} ({r['candidates']})",
            f"{r['jax_grid_cands_per_s']:,.0f}",
            f"{r['jax_vmap_cands_per_s']:,.0f}",
            f"{r['jax_candidates_cands_per_s']:,.0f}" if "jax_candidates_cands_per_s" in r else "-",
            f"{r['numpy_cands_per_s']:,.0f} ({r['numpy_rel_fuel_err']:.0e})",
            f"{r['numpy_exact_cands_per_s']:,.0f} ({r['numpy_exact_steps_per_arc']} steps)",
            f"{r['speedup_grid_vs_numpy']:.1f}x / {r['speedup_grid_vs_numpy_exact']:.1f}x",
            f"{r['jax_grid_compile_s']:.1f}",
        ])  # fmt: skip
    r0 = d["rows"][0]
    rounds = "rounds interleaving every method" if "jax_candidates_cands_per_s" in r0 else "runs"
    head = (f"**Grid evaluation throughput** ({d['dtype']}, best of {d['repeats']} {rounds}, {r0['devices']} XLA host "
            f"devices; JAX: one profile table of {r0['profile_nodes']} RK4 steps per scenario, "
            f"{r0['fov_samples']} FOV samples per arc, Newton refinement where an arc decides a verdict "
            "(grid_search) or of every arc (the other JAX columns); NumPy: "
            f"{r0['numpy_steps_per_arc']} RK4 steps and {r0['numpy_fov_samples']} FOV samples per arc, best "
            "sample kept; in brackets its relative fuel error against the exact kernel)")  # fmt: skip
    notes = [
        f"{r['grid']}: {r['jax_vmap_xla_default_cands_per_s']:,.0f} cand/s (compile "
        f"{r['jax_vmap_xla_default_compile_s']:.1f} s)"
        for r in d["rows"] if "jax_vmap_xla_default_cands_per_s" in r
    ]  # fmt: skip
    extra = ["", "The jit+vmap column compiled with XLA's default options (plain `jax.jit`, no "
             "`COMPILER_OPTIONS`): " + "; ".join(notes) + "."] if notes else []  # fmt: skip
    split_rows = [r for r in d["rows"] if "jax_grid_split_cands_per_s" in r]
    if split_rows:
        same = all(r["jax_grid_split_fuel_bitwise_equal"] for r in split_rows)
        split = "; ".join(f"{r['grid']}: {r['jax_grid_split_cands_per_s']:,.0f} cand/s" for r in split_rows)
        extra += ["", f"grid_search ran on {r0['jax_grid_devices']} device(s) (its default: one, for CPU host "
                  "devices, whose program uses every core); with the candidates split over all "
                  f"{r0['devices']} host devices: {split}"
                  + ("; the same fuel bit for bit." if same else "; the fuel differs (see the JSON).")]  # fmt: skip
    return "\n".join([head, "", _table(
        ["grid (candidates)", "JAX grid_search [cand/s]", "JAX jit+vmap evaluate [cand/s]",
         "JAX jit evaluate_candidates [cand/s]", "NumPy [cand/s]",
         "NumPy at 1e-9 fuel [cand/s]", "grid_search vs NumPy (both)", "JAX compile [s]"], rows), *extra, "",
        machine_line(d["machine"])])  # fmt: skip


def case3_table(d):
    rows = []
    for r in d["rows"]:
        ex = r.get("exact") or {}
        rows.append([
            r["method"],
            _f(r.get("time_to_target_s"), "{:.2f}"),
            _f(r.get("time_to_tight_target_s"), "{:.2f}"),
            _f(ex.get("fuel_mps"), "{:.4f}"),
            _f(ex.get("max_fov_deg"), "{:.4f}"),
            "yes" if ex.get("feasible") else "no",
            _f(r.get("plan_compile_s"), "{:.1f}") if "plan_compile_s" in r else "-",
        ])  # fmt: skip
    ours, de = d["rows"][0], d["rows"][1]
    speed = ""
    if ours.get("time_to_tight_target_s") and de.get("time_to_target_s"):
        speed = (f"`plan()` reaches {d['tight_target_mps']} m/s in {1e3 * ours['time_to_tight_target_s']:.1f} ms, "
                 f"{de['time_to_target_s'] / ours['time_to_tight_target_s']:.0f}x less time than differential "
                 f"evolution takes to {d['target_mps']} m/s; {ours['newton_iterations']} Newton steps, KKT residual "
                 f"{ours['kkt_residual']:.0e}.")  # fmt: skip
    head = (
        f"**Table 1 case 3** (time to a feasible plan of {d['target_mps']} m/s or better; the paper's GA gave "
        f"{d['paper_mps']} m/s; feasibility by the exact continuous FOV check; times exclude compilation)"
    )
    return "\n".join([head, "", _table(
        ["method", f"to {d['target_mps']} m/s [s]", f"to {d.get('tight_target_mps', '-')} m/s [s]",
         "final fuel [m/s]", "exact max FOV [deg]", "feasible", "compile [s]"], rows), "", speed.strip(), "",
        machine_line(d["machine"])])  # fmt: skip


def compile_table(d):
    parts = []
    if d.get("rows"):
        rows = [[r["entry_point"], f"{r['trace_lower_s']:.2f}", f"{r['compile_s']:.2f}",
                 f"{r['trace_lower_cpu_s'] + r['compile_cpu_s']:.2f}", f"{r['run_s']:.4f}"] for r in d["rows"]]  # fmt: skip
        parts += ["**Compile time of the jitted entry points** (float64, default static settings)", "",
                  _table(["entry point", "trace + lower [s]", "XLA compile [s]", "CPU total [s]", "run [s]"], rows),
                  ""]  # fmt: skip
    p = d.get("precision")
    if p:
        a, b, c = p["float64"], p["float32"], p["float32_vs_float64"]
        rows = [
            ["evaluate, first call [s]", f"{a['evaluate_first_call_s']:.2f}", f"{b['evaluate_first_call_s']:.2f}"],
            ["evaluate, run [s]", f"{a['evaluate_run_s']:.4f}", f"{b['evaluate_run_s']:.4f}"],
            ["grid 90 x 30, first call [s]", f"{a['grid_first_call_s']:.2f}", f"{b['grid_first_call_s']:.2f}"],
            ["grid 90 x 30, run [s]", f"{a['grid_run_s']:.4f}", f"{b['grid_run_s']:.4f}"],
            ["Table 1 totals, largest error [m/s]", "0",
             f"{max(e['total_dv_abs_err_mps'] for e in c['table1'].values()):.1e}"],
            ["Table 1 max FOV, largest error [deg]", "0",
             f"{max(e['max_fov_abs_err_deg'] for e in c['table1'].values()):.1e}"],
            ["grid fuel, largest error [m/s]", "0", f"{c['grid_fuel_max_abs_err_mps']:.1e}"],
            ["grid feasible verdicts differing", "0", f"{c['grid_feasible_mismatches']}"],
            ["grid best (a, n) [-]", f"({c['grid_best_64'][0]:.1f}, {c['grid_best_64'][1]:.1f})",
             f"({c['grid_best_32'][0]:.1f}, {c['grid_best_32'][1]:.1f})"],
        ]  # fmt: skip
        parts += ["**float64 against float32** (each in a fresh process; errors against float64)", "",
                  _table(["", "float64", "float32"], rows), ""]  # fmt: skip
    parts.append(machine_line(d["machine"]))
    return "\n".join(parts)


def batch_table(d):
    rows = [[f"{r['scenarios']:,}", f"{r['seconds']:.1f}", f"{r['per_second']:.1f}", f"{1000 / r['per_second']:.2f}",
             f"{r['peak_rss_mb']:.0f}", ", ".join(f"{k} {v}" for k, v in r["status"].items())]
            for r in d["results"]]  # fmt: skip
    m = d["machine"]
    head = (f"**Batch planning** (`python benchmarks/bench_batch.py`: distinct sampled scenarios with N = "
            f"{d['N']}, the `{d['config']}` configuration, every stage, {d['dtype']}, {len(m['devices'])} XLA host "
            f"devices on {m['cores']} cores; compile {d['compile_s']:.0f} s apart)")  # fmt: skip
    parts = [head, "", _table(["scenarios", "time [s]", "scenarios/s", "ms/scenario", "peak RSS [MB]", "statuses"],
                              rows)]  # fmt: skip
    q = d.get("adam_vs_default")
    if q:
        parts += ["", f"Fuel of `ADAM_CONFIG` (the first-order pipeline) over the default's on the first {q['rows']} "
                  f"rows: median ratio {q['ratio_median']:.4f}, mean {q['ratio_mean']:.4f}, range "
                  f"{q['ratio_min']:.3f}..{q['ratio_max']:.3f} ({q['ok_adam']} feasible rows against "
                  f"{q['ok_default']})."]  # fmt: skip
    parts += ["", f"_{m['cpu']}, {m['cores']} cores, {', '.join(m['devices'])}; jax {d['jax']}, numpy {d['numpy']}._"]
    return "\n".join(parts)


def first_calls_table(d):
    rows = [[f"`{r['command']}`", f"{r['cold_s']:.1f}", f"{r['cached_s']:.1f}"] for r in d["rows"]]
    cmd = "python benchmarks/bench_first_calls.py" + (" --suite" if d.get("suite_cold_s") else "")
    head = (f"**First calls** (`{cmd}`: each command in a fresh process "
            f"on {d['cores']} cores, in this order, with one XLA compile cache (and beside it the CLI's executable "
            "cache) that starts empty (a command reuses what the ones above it compiled, as on a fresh machine), "
            "then each again with the caches filled; "
            f"wall time, start-up included; commit {d.get('commit', '?')})")  # fmt: skip
    parts = [head, "", _table(["command", "first run [s]", "cached [s]"], rows)]
    if d.get("suite_cold_s"):
        parts += ["", f"The whole test suite (`python -m pytest`, 2 workers) with an empty compile cache: "
                  f"{d['suite_cold_s'] / 60:.1f} min."]  # fmt: skip
    return "\n".join(parts)


def mixed_n_table(d):
    t = d["timings"]
    rows = [[name, f"{r['wall_s']:.1f}"] for name, r in t.items()]
    per_n = ", ".join(f"N={n}: {k}" for n, k in d["rows_per_N"].items())
    head = (f"**Mixed N** (`python benchmarks/bench_mixed_n.py`: `glideslope batch` on `glideslope sample --count "
            f"{d['count']} --seed {d['seed']}` ({per_n}), each run a fresh process on {d.get('cores', '?')} cores with "
            f"an empty XLA compile cache unless it says filled; wall time, start-up and compilation included; commit "
            f"{d.get('commit', '?')})")  # fmt: skip
    f = d["fuel_buckets_vs_per_N"]
    tail = (f"Buckets against one planner per N, row by row: the same status on {f['same_status']} of {f['rows']} "
            f"rows; of the {f['ok_both']} feasible in both, the same fuel to 1e-8 on {f['within_1e-8']}, lower in "
            f"the bucket on {f['buckets_lower_by_more']} (by up to {-100 * f['largest_lower']:.1f} %), higher on "
            f"{f['buckets_higher_by_more']} (by up to {100 * f['largest_higher']:.1f} %): the random Newton starts "
            "are drawn for the bucket's slots.")  # fmt: skip
    return "\n".join([head, "", _table(["run", "wall [s]"], rows), "", tail])


def eccentric_table(d):
    """``eccentric_study.py``: the approach planned per eccentricity, and the open-loop misses."""
    rows = [[f"{r['eccentricity']:g}", f"{r['total_dv_mps']:.4f}", f"{r['max_fov_deg']:.3f}", r["best_stage"],
             ", ".join(f"{t:.1f}" for t in r["times_s"]), f"{r['open_loop_miss_m']:.1f}"] for r in d["planned"]]  # fmt: skip
    a = _table(["e", "fuel [m/s]", "largest FOV angle [deg]", "best stage", "firing times [s]",
                "open-loop miss, nonlinear truth [m]"], rows)  # fmt: skip
    m = d["misses_e0.3"]
    rows = [[f"{r['range_m'] / 1e3:g} km", f"{r['ya_fuel_mps']:.4f}", f"{r['ya_miss_m']:.4g}", f"{r['cw_fuel_mps']:.4f}",
             f"{r['cw_miss_m']:.4g}"] for r in m]  # fmt: skip
    b = _table(
        ["approach from", "YA plan fuel [m/s]", "YA plan miss [m]", "CW plan fuel [m/s]", "CW plan miss [m]"], rows
    )
    return a + "\n\n" + b + "\n\n" + machine_line(d["machine"])


def stream_table(d):
    """``bench_batch.py --stream``: glideslope batch on files of growing size."""
    rows = [[f"{r['rows']:,}", f"{r['seconds']:.1f}", f"{r['per_second']:.1f}", f"{r['ms_per_row']:.2f}",
             f"{r['peak_rss_mb']:.0f}"] for r in d["results"]]  # fmt: skip
    m = d.get("machine", {})
    return (_table(["rows", "wall [s]", "rows/s", "ms per row", "peak RSS [MB]"], rows)
            + f"\n\n_`glideslope batch --method {d['method']} --chunk {d['chunk']}`, N = 6, compile cache warm; "
            f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores; jax {d.get('jax', '?')}._")  # fmt: skip


MAKERS = {
    "grid": grid_table, "case3": case3_table, "compile": compile_table, "bench_batch": batch_table,
    "first_calls": first_calls_table, "mixed_n": mixed_n_table, "eccentric": eccentric_table,
    "bench_batch_stream": stream_table,
}  # fmt: skip
ORDER = ("grid", "case3", "compile", "bench_batch", "bench_batch_stream", "mixed_n", "first_calls", "eccentric")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0]) if argv else RESULTS_DIR
    found = {}
    for path in sorted(folder.glob("*.json")):
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            print(f"skipped {path.name}: {e}", file=sys.stderr)
            continue
        kind = d.get("benchmark") if isinstance(d, dict) else None
        if kind is None and path.name == "bench_mixed_n.json":  # written before it named itself
            kind = "mixed_n"
        if kind not in MAKERS:
            print(
                f"skipped {path.name}: not a bench_grid/case3/compile/batch/stream/mixed_n/first_calls/eccentric result",
                file=sys.stderr,
            )
            continue
        if kind in found:  # e.g. bench_mixed_n_rerun_*.json beside bench_mixed_n.json: the first name wins
            print(f"skipped {path.name}: another {kind} result came first", file=sys.stderr)
            continue
        found[kind] = d
    if not found:
        print(f"no benchmark results in {folder}", file=sys.stderr)
        return 1
    print("\n\n".join(MAKERS[k](found[k]) for k in ORDER if k in found))
    return 0


if __name__ == "__main__":
    sys.exit(main())
