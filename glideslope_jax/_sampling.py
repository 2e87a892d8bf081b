"""Random scenarios for batch studies and tests (``glideslope sample``), as scenario dicts in
the JSON format every command reads (:func:`glideslope_jax.scenario_from_dict`)."""

from __future__ import annotations

import numpy as np

from ._profile import linear_transfer_time_host


def sample_scenarios(count, seed=0):
    """Random scenario dicts: approaches and departures in any in-plane direction, with
    out-of-plane offsets, far ends 1-20 km, near ends 50-500 m, reachable durations, N 4-10,
    constraints from none to tight. Deterministic for a seed."""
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
        t_lin = float(linear_transfer_time_host(rd0, rdT, rho_T))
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
