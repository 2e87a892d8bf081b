"""Many candidate firing times evaluated on one profile table (a grid's candidates): the
same functions as :func:`glideslope_jax.evaluate_on_table`, composed so that the
field-of-view search runs once on every candidate's arcs as flat arrays."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._fov import arc_fov_max, reported_arc_maxima
from ._fov_reported import arc_fov_verdicts
from ._plan import _assemble, _evaluate_parts
from ._profile_table import ProfileTable
from ._scenario import Scenario, dynamics
from ._sharding import ROW_GROUP

VERDICT_BATCH = 64
"""Arcs refined per round by :func:`candidate_verdicts` (a multiple of ROW_GROUP): the paper
grid's 13,500 arcs have about one per cent near the cone's edge."""


def candidate_parts(scn: Scenario, times, table: ProfileTable, fov_samples, *, compact=False, count=None):
    """What :func:`evaluate_candidates` assembles its Plans from: the parts (C,) before the
    field-of-view search, the arcs' maxima (C, N-1) [rad] and sampled angles (C, N-1, S)."""
    C, N = times.shape
    parts, arcs = jax.vmap(lambda t: _evaluate_parts(scn, t, table, count, compact=compact))(times)
    flat = jax.tree_util.tree_map(lambda x: x.reshape(-1), arcs)
    fov_arc, theta = arc_fov_max(
        dynamics(scn), flat.t_start, flat.dts, flat.start, flat.v_plus, flat.end, scn.axis, fov_samples, compact=compact
    )
    return parts, fov_arc.reshape(C, N - 1), theta.reshape(C, N - 1, fov_samples)


def assemble_candidates(scn: Scenario, table: ProfileTable, parts, fov_arc, theta, count=None):
    """Plans (C,) and sampled angles from :func:`candidate_parts` (vmapped over candidates);
    one candidate's, unbatched, from its row of them."""
    if fov_arc.ndim == 1:
        return _assemble(scn, table, parts, fov_arc, theta, count)
    return jax.vmap(lambda p, f, th: _assemble(scn, table, p, f, th, count))(parts, fov_arc, theta)


def evaluate_candidates(scn: Scenario, times, table: ProfileTable, fov_samples, *, compact=False, count=None):
    """:func:`evaluate_on_table` (``check_root`` off) of many plans on one table: Plans (C,)
    and sampled angles (C, N-1, fov_samples) [rad] for firing times (C, N) [s].

    The same functions on the same numbers, composed for speed: the impulses and the Plans
    are vmapped over the candidates, while the field-of-view search, most of the work, runs
    once on all C (N - 1) arcs as flat arrays. Vmapped, it would work on (C, N - 1) arrays,
    which XLA's CPU code runs several times slower when N - 1 is not a multiple of its
    vector width (5 arcs for N = 6).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> import jax.numpy as jnp
    >>> from glideslope_jax import paper_approach, scenario_beta, plan_table, logmap_times
    >>> scn = paper_approach()
    >>> table = plan_table(scn, scenario_beta(scn), scn.duration)
    >>> times = jnp.stack([logmap_times(scn.duration, 6, a, 1.3) for a in (2.0, 8.6)])
    >>> fuel = jax.jit(lambda s, t, tab: evaluate_candidates(s, t, tab, 32)[0].total_dv)
    >>> [round(float(f), 4) for f in fuel(scn, times, table)]
    [20.7285, 18.4021]
    """
    parts, fov_arc, theta = candidate_parts(scn, times, table, fov_samples, compact=compact, count=count)
    return assemble_candidates(scn, table, parts, fov_arc, theta, count)


def candidate_verdicts(scn: Scenario, times, table: ProfileTable, fov_samples, *, count=None):
    """The verdicts of many candidates (a grid's): Plans (C,) whose fuel, impulses, gaps and
    verdicts are exact, and the rows :func:`exact_candidate_plans` makes any of them exact from.

    The field-of-view maximum of each arc is refined only where it decides the verdict
    (:func:`glideslope_jax._fov_reported.arc_fov_verdicts`), and the Plans' angles stand in for the
    verdict (0 within the cone, pi outside): only the verdicts, the fuel and the impulses of
    these Plans are to be read.
    """
    C, N = times.shape
    parts, arcs = jax.vmap(lambda t: _evaluate_parts(scn, t, table, count, compact=False))(times)
    flat = jax.tree_util.tree_map(lambda x: x.reshape(-1), arcs)
    ok = arc_fov_verdicts(dynamics(scn), flat, scn.axis, limit=0.5 * scn.fov, samples=fov_samples, batch=VERDICT_BATCH)
    # The verdict's stand-in angles: 0 within the cone, pi outside (finite: not an input error).
    ang = jnp.where(ok, 0.0, jnp.pi).reshape(C, N - 1)
    none = jnp.zeros((N - 1, 1), ang.dtype)
    plans = jax.vmap(lambda p, f: _assemble(scn, table, p, f, none, count)[0])(parts, ang)
    return plans, (parts, arcs)


def exact_candidate_plans(scn: Scenario, table: ProfileTable, rows, fov_samples, count=None):
    """Exact Plans of candidates from their rows of :func:`candidate_verdicts` (C,), or of
    one candidate from its row: the arcs' maxima refined as the verdicts' are
    (:func:`glideslope_jax._fov.reported_arc_maxima`, as :func:`glideslope_jax.evaluate` on
    concrete values refines them; the arcs padded to a multiple of ROW_GROUP, so the numbers
    are the same)."""
    parts, arcs = rows
    if parts.total.ndim:
        return jax.vmap(lambda p, a: exact_candidate_plans(scn, table, (p, a), fov_samples, count))(parts, arcs)
    M = arcs.dts.shape[0]
    size = -(-M // ROW_GROUP) * ROW_GROUP
    padded = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], size - M)]), arcs)
    fov_arc = reported_arc_maxima(dynamics(scn), padded, scn.axis, fov_samples)
    return _assemble(scn, table, parts, fov_arc[:M], jnp.zeros((M, 1), fov_arc.dtype), count)[0]
