"""Why a plan failed, in words: its singular arcs and the constraint it breaks."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._results import RESULTS
from ._scenario import Scenario, dynamics


def singular_arcs(scn: Scenario, plan):
    """Indices of the arcs of a (concrete, single) plan whose targeting is singular."""
    pos = jnp.asarray(plan.positions)
    times = jnp.asarray(plan.times)
    comp = lambda a: (a[:, 0], a[:, 1], a[:, 2])  # noqa: E731
    singular = dynamics(scn).target(times[:-1], jnp.diff(times), comp(pos[:-1]), comp(pos[1:]))[2]
    return np.nonzero(np.asarray(singular))[0].tolist()


def describe_singular(scn: Scenario, plan) -> str:
    """A one-line message naming the first singular arc of a plan: which firing times, the gap
    in orbital periods, and which singularity (in-plane or out-of-plane)."""
    arcs = singular_arcs(scn, plan)
    if not arcs:
        return f"times: {RESULTS.singular_arc.message} (singular_arc)"
    m = arcs[0]
    t = np.asarray(plan.times, float)
    n = float(scn.mean_motion)
    dt = t[m + 1] - t[m]
    x = n * dt
    period = 2 * np.pi / n
    dy = float(np.asarray(plan.positions)[m + 1, 1] - np.cos(x) * np.asarray(plan.positions)[m, 1])
    half = abs(x / np.pi - round(x / np.pi)) < 1e-6 and dy != 0 and round(x / np.pi) % 2 == 1
    if scn.target is not None:
        why = "the eccentric target's transition matrix cannot be inverted over this arc"
    elif abs(x / (2 * np.pi) - round(x / (2 * np.pi))) < 1e-6:
        why = "the gap is a whole number of orbital periods"
    elif half:
        why = "the gap is an odd number of half orbital periods and the arc has out-of-plane motion"
    else:
        why = f"n dt = {x:.6g} rad is a root of the in-plane targeting determinant 8 (1 - cos n dt) - 3 n dt sin n dt"
    more = f" ({len(arcs)} singular arcs in all)" if len(arcs) > 1 else ""
    return (
        f"times: arc {m} from t[{m}] = {t[m]:.6g} s to t[{m + 1}] = {t[m + 1]:.6g} s (gap {dt:.6g} s = "
        f"{dt / period:.6g} orbital periods) cannot be targeted: {why}{more} (singular_arc)"
    )


def describe_failure(plan, scn: Scenario | None, code) -> str:
    """One line saying why a (concrete, single) plan's status is not ok."""
    code = RESULTS(int(code))
    if code is RESULTS.singular_arc and scn is not None:
        return describe_singular(scn, plan)
    if code is RESULTS.infeasible_constraints:
        parts = []
        if not bool(plan.fov_ok):
            parts.append(f"largest field-of-view angle {float(plan.max_fov_deg):.6g} deg over half the cone")
        if not bool(plan.gap_ok):
            parts.append(f"smallest gap {float(plan.min_gap):.6g} s under min_gap")
        if not bool(plan.dv_ok):
            parts.append(f"largest impulse {float(plan.largest_dv):.6g} m/s over max_dv")
        detail = "; ".join(parts) if parts else "no stage met every constraint"
        return f"{code.name}: {code.message} (best plan: {detail})"
    if code is RESULTS.invalid_input and not np.all(np.isfinite(np.asarray(plan.dv_norm))):
        return f"{code.name}: the impulses overflow to non-finite numbers (an input too large for the arithmetic)"
    return f"{code.name}: {code.message}"
