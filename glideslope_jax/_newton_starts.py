"""The Newton stage's start points: the stages' best plan, equal spacing, grid candidates and
random ones, drawn from the planner's key."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._numerics import fcumsum
from ._timing import equal_times, logmap_times, slot_index


def newton_starts(scn, grid, start, key, N, cfg, *, count=None):
    """(K, N) start times of the Newton stage: the best plan so far and equal spacing, then
    about a third each of the next best grid candidates (feasible ones first, then the least
    fuel among the rest: the solver's phase 1 brings a start inside the constraints), random
    log-normal perturbations of the best, and uniform random gap fractions above the minimum
    gap (other basins: with loose constraints the optimum often merges impulses).

    ``grid``: the GridResult; ``start``: the Plan the stages chose; ``cfg``: the
    SolverConfig; ``count``: a bucket row's impulse count (ghost slots at T)."""
    K = cfg.newton.starts
    T = scn.duration
    dtype = T.dtype
    rows = [start.times, equal_times(T, N, count)]
    rest = max(K - 2, 0)
    n_uniform = max(1, rest // 3) if rest else 0
    n_grid = min(rest // 3, grid.fuel.size - 1)
    n_pert = rest - n_uniform - n_grid
    score = jnp.where(grid.feasible, grid.fuel, 1e9 + jnp.where(jnp.isfinite(grid.fuel), grid.fuel, 1e9)).ravel()
    if n_grid > 0:
        _, idx = jax.lax.top_k(-score, n_grid + 1)
        aa, nn = jnp.meshgrid(grid.a, grid.n, indexing="ij")
        for i in idx[1:]:
            rows.append(logmap_times(T, N, aa.ravel()[i], nn.ravel()[i], count))
    # A ghost slot's gap is zero, so it sits at T.
    real_gap = None if count is None else (slot_index(N - 1, count) < count - 1)[None, :]
    arcs = N - 1 if count is None else jnp.asarray(count - 1, dtype)

    def from_gaps(gaps):
        t = jnp.concatenate([jnp.zeros((gaps.shape[0], 1), dtype), fcumsum(gaps)], axis=1)
        t = (t * (T / t[:, -1:])).at[:, -1].set(T)
        return list(t if count is None else jnp.where(slot_index(N, count)[None, :] >= count - 1, T, t))

    k_pert, k_uni = jax.random.split(key)
    if n_pert > 0:
        spread = jnp.asarray(cfg.newton.spread, dtype)
        g = jnp.diff(start.times)[None, :] * jnp.exp(spread * jax.random.normal(k_pert, (n_pert, N - 1), dtype))
        # A select between the products and the sums of from_gaps: XLA's CPU code contracts
        # a product feeding a sum into one fused multiply-add, or not, with the program's
        # other sizes, and these starts came out an ulp apart with the chunk's size. (A gap
        # is positive; a zero one is a ghost slot's.)
        rows += from_gaps(jnp.where(g > 0, g, 0.0))
    if n_uniform > 0:
        w = jax.random.exponential(k_uni, (n_uniform, N - 1), dtype)
        w = w if count is None else jnp.where(real_gap, w, 0.0)
        w = w / fcumsum(w)[:, -1:]
        slack = jnp.maximum(T - arcs * scn.min_gap, 0.0)
        gaps = jnp.where(slack > 0, scn.min_gap + slack * w, T * w)
        rows += from_gaps(gaps if count is None else jnp.where(real_gap, gaps, 0.0))
    return jnp.stack(rows[:K])
