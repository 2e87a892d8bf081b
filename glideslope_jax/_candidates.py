"""Many candidate firing times evaluated on one profile table (a grid's candidates): the
same functions as :func:`glideslope_jax.evaluate_on_table`, composed so that the
field-of-view search runs once on every candidate's arcs as flat arrays."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ._fov import arc_fov_max
from ._fov_reported import arc_fov_classes, refinement_rounds
from ._plan import _Arcs, _assemble, _evaluate_parts
from ._profile_table import ProfileTable
from ._results import RESULTS
from ._scenario import Scenario, dynamics

VERDICT_BATCH = 64
"""Arcs refined per round by :func:`settled_best` (a multiple of ROW_GROUP): the paper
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


def candidate_verdicts(scn: Scenario, times, table: ProfileTable, fov_samples):
    """The sampled verdicts of many candidates (a grid's): Plans (C,) whose fuel, impulses and
    gaps are exact and whose verdicts count every arc that its samples cannot decide as
    within the cone; the candidates' parts (C,), what their Plans are made from; and the
    arcs' classes (ok, need), each (C, N-1) bool
    (:func:`glideslope_jax._fov_reported.arc_fov_classes`). :func:`settled_best` refines
    the arcs that need it and gives the exact verdicts and the best candidate's exact Plan.

    The Plans' angles stand in for the verdict (0 within the cone or undecided, pi outside):
    only the verdicts, the fuel and the impulses of these Plans are to be read.
    """
    C, N = times.shape
    parts, arcs = jax.vmap(lambda t: _evaluate_parts(scn, t, table, compact=False))(times)
    flat = jax.tree_util.tree_map(lambda x: x.reshape(-1), arcs)
    ok, need = arc_fov_classes(dynamics(scn), flat, scn.axis, limit=0.5 * scn.fov, samples=fov_samples)
    # The verdict's stand-in angles: 0 within the cone, pi outside (finite: not an input error).
    ang = jnp.where(ok | need, 0.0, jnp.pi).reshape(C, N - 1)
    none = jnp.zeros((N - 1, 1), ang.dtype)
    plans = jax.vmap(lambda p, f: _assemble(scn, table, p, f, none)[0])(parts, ang)
    return plans, parts, (ok.reshape(C, N - 1), need.reshape(C, N - 1))


def _codes(result, arc_ok):
    # A Plan whose arcs are not all within the cone is infeasible where it was ok.
    inside = jnp.all(arc_ok, axis=1)
    return jnp.where((result == RESULTS.ok) & ~inside, RESULTS.infeasible_constraints, result).astype(result.dtype)


def _gathered_arcs(parts, idx, A):
    # The arcs idx (flat: candidate * A + arc) of candidates' parts (C,), gathered straight
    # from the parts (no flat copy of every arc), as _evaluate_parts makes its arcs.
    cand, arc = idx // A, idx % A
    at = lambda x, j: x[cand, j]  # noqa: E731
    return _Arcs(
        at(parts.times, arc), at(parts.dts, arc), tuple(at(p, arc) for p in parts.pos),
        tuple(at(v, arc) for v in parts.v_plus), tuple(at(p, arc + 1) for p in parts.pos),
    )  # fmt: skip


def settled_best(scn: Scenario, table: ProfileTable, result, parts, classes, *, fov_samples, choose):
    """The exact verdicts of :func:`candidate_verdicts`' Plans and the exact Plan of the best:
    (result codes (C,), the best candidate's index k, its Plan).

    ``result``: the Plans' result codes (C,); ``parts``, ``classes``: at least C candidates'
    parts and arc classes (the first C are read). ``choose(result) -> k`` picks the best
    candidate from result codes (C,). Each arc that ``classes`` marks as undecided is refined
    (:func:`glideslope_jax._fov_reported.refinement_rounds`), VERDICT_BATCH arcs a round, and a Plan
    with an arc outside the cone is ``infeasible_constraints`` where it was ``ok``
    (``feasible`` is ``result == ok``, as in a Plan). One more round refines the best
    candidate's arcs (its last arc repeated to fill the round; an arc's numbers do not
    depend on the others'), whose maxima make its Plan exact: the maxima
    :func:`glideslope_jax.evaluate` finds on concrete values. One copy of the refinement
    serves both, the program's largest part.
    """
    C = result.shape[0]
    ok, need = (x[:C] for x in classes)
    A = ok.shape[1]
    # The parts are read where they are (a padded grid's slice of them was a copy of all).
    frozen = lax.stop_gradient(parts)  # the refinement is not differentiated; the Plan's fuel is
    fill = jnp.minimum(jnp.arange(VERDICT_BATCH), A - 1)

    def best_arcs(done):
        return choose(_codes(result, done.reshape(C, A))) * A + fill

    done, ang = refinement_rounds(
        dynamics(scn), lambda idx: _gathered_arcs(frozen, idx, A), scn.axis, ok.reshape(-1), need.reshape(-1),
        limit=0.5 * scn.fov, samples=fov_samples, batch=VERDICT_BATCH, last_round=best_arcs,
    )  # fmt: skip
    codes = _codes(result, done.reshape(C, A))
    k = choose(codes)
    best = jax.tree_util.tree_map(lambda x: x[k], parts)
    return codes, k, _assemble(scn, table, best, ang[:A], jnp.zeros((A, 1), ang.dtype))[0]
