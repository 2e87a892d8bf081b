"""The paper's scenarios (MODEL.md section 7), as ready-made :class:`Scenario` objects."""

from __future__ import annotations

from ._scenario import Scenario

PAPER_T = 4581.91
"""Transfer time of the paper's cases 1-4 [s] (the b = 1 time, rounded as printed)."""


def paper_approach(duration=PAPER_T, constrained=True) -> Scenario:
    """Approach from 10 km to 150 m on V-bar at 400 km (cases 1-6).

    Constraints of cases 2 and 3 (FOV 40 deg, gap 100 s, impulses 15 m/s) unless
    ``constrained=False``.
    """
    kw = dict(fov_deg=40.0, min_gap=100.0, max_dv=15.0) if constrained else {}
    return Scenario.create([10000.0, 0, 0], [-10.0, 0, 0], [150.0, 0, 0], [-0.1, 0, 0], duration, **kw)


def paper_departure(duration=6000.0, constrained=True) -> Scenario:
    """Departure from 150 m to 10 km on V-bar (Figs. 5-6); FOV 40 deg, gap 100 s, 15 m/s."""
    kw = dict(fov_deg=40.0, min_gap=100.0, max_dv=15.0) if constrained else {}
    return Scenario.create([150.0, 0, 0], [0.1, 0, 0], [10000.0, 0, 0], [10.0, 0, 0], duration, **kw)


TABLE1 = {
    "equal": {
        "times": None,
        "dv": [7.53541, 7.94913, 3.16461, 1.25985, 0.501556, 0.134712],
        "total": 20.5453,
        "max_fov_deg": 10.7366,
    },
    "logmap": {
        "times": [0.0, 1408.8, 2548.34, 3389.33, 4045.95, 4581.91],
        "dv": [9.0803, 6.6335, 1.7734, 0.5921, 0.2471, 0.0756],
        "total": 18.4020,
        "max_fov_deg": 19.9256,
        "a": 8.6,
        "n": 1.3,
    },
    "optimized": {
        "times": [0.0, 1408.25, 2856.44, 4375.13, 4478.59, 4581.91],
        "dv": [9.0791, 6.6418, 1.5780, 0.2945, 0.0283, 0.0132],
        "total": 17.635,
        "max_fov_deg": 19.9681,
    },
}
"""Table 1 of the paper as printed (times [s], impulses [m/s], angle [deg])."""
