"""The Monte Carlo of closed- and open-loop glideslope guidance: every run's draws from its
own key, closed and open loop of a run on the same draws, one jitted vmap per chunk of runs
(:func:`glideslope_jax._executor.run_local_chunks`), the statistics of each loop."""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._executor import run_local_chunks
from ._guidance_errors import DEFAULT_ERRORS, GuidanceErrors, draw_errors
from ._jit import jit
from ._mc_stats import LoopStatistics, terminal_statistics
from ._plan import Plan
from ._scenario import Scenario, orbit_summary
from ._simulate import DEFAULT_FOV_SAMPLES, DEFAULT_STEPS_PER_ARC, _as_key, _as_plan, _simulate
from ._truth import _check_truth

DEFAULT_CHUNK = 5000
"""Largest number of runs per jitted vmap call (bounds memory; each call compiles once)."""


class MonteCarloResult(NamedTuple):
    """Result of :func:`monte_carlo`.

    Attributes:
        closed_loop: :class:`LoopStatistics` of the re-targeting guidance.
        open_loop: :class:`LoopStatistics` of the nominal impulses flown blind (same draws).
        nominal: the nominal :class:`Plan`. scenario: the :class:`Scenario`.
        errors: the :class:`GuidanceErrors` used.
        trajectories_closed: (k, N-1, S+1, 3) true positions of the first k closed-loop
            runs [m], S+1 samples per arc. trajectories_open: the same runs, open loop.
        runs: number of runs. truth: "nonlinear" or "cw".
        half_fov_deg: () the field-of-view limit the exit probability is counted against [deg].
        wall_time_s: wall time of the simulation, compilation included [s].
    """

    closed_loop: LoopStatistics
    open_loop: LoopStatistics
    nominal: Plan
    scenario: Scenario
    errors: GuidanceErrors
    trajectories_closed: np.ndarray
    trajectories_open: np.ndarray
    runs: int
    truth: str
    half_fov_deg: float
    wall_time_s: float

    def summary(self) -> dict:
        """JSON-ready summary: inputs, nominal plan, both loops' statistics."""
        e = self.errors
        return {
            "runs": self.runs,
            "truth": self.truth,
            "wall_time_s": self.wall_time_s,
            "errors": {
                "nav_pos_sigma_m": float(e.nav_pos_sigma),
                "nav_vel_sigma_mps": float(e.nav_vel_sigma),
                "burn_scale_sigma": float(e.burn_scale_sigma),
                "burn_point_sigma_deg": float(e.burn_point_sigma_deg),
                "init_pos_sigma_m": float(e.init_pos_sigma),
                "init_vel_sigma_mps": float(e.init_vel_sigma),
            },
            "nominal": {
                "times_s": np.asarray(self.nominal.times).tolist(),
                "fuel_mps": float(self.nominal.total_dv),
                "max_fov_deg": float(self.nominal.max_fov_deg),
            },
            "half_fov_deg": self.half_fov_deg,
            "target": orbit_summary(self.scenario),
            "closed_loop": self.closed_loop.summary(),
            "open_loop": self.open_loop.summary(),
        }


_PER_RUN = ("pos_error", "vel_error", "fuel", "max_fov_deg", "singular")


@functools.partial(jit, static_argnames=("truth", "steps", "samples", "keep"), cache_key=())
def _mc_chunk(scn, plan, errors, keys, radius, truth, *, steps, samples, keep):
    N = plan.times.shape[0]

    def one(key):
        draws = draw_errors(key, N, scn.r0.dtype)
        c = _simulate(scn, plan, errors, draws, radius, True, truth=truth, steps=steps, samples=samples)
        o = _simulate(scn, plan, errors, draws, radius, False, truth=truth, steps=steps, samples=samples)
        return c, o

    c, o = jax.vmap(one)(keys)
    pick = lambda r: tuple(getattr(r, f) for f in _PER_RUN)  # noqa: E731
    return pick(c), pick(o), c.trajectory[:keep], o.trajectory[:keep]


class _ChunkCount:
    """A ``progress(done_chunks, n_chunks)`` callable as the executor's progress bar: told
    after each chunk (``update``), it calls ``progress`` with the chunks done so far."""

    def __init__(self, progress, n_chunks):
        self.progress, self.n_chunks, self.done = progress, n_chunks, 0

    def update(self, rows):
        self.done += 1
        self.progress(self.done, self.n_chunks)


def monte_carlo(
    scn: Scenario,
    plan,
    errors: GuidanceErrors = DEFAULT_ERRORS,
    key=0,
    runs=10000,
    *,
    truth="nonlinear",
    steps_per_arc=DEFAULT_STEPS_PER_ARC,
    fov_samples=DEFAULT_FOV_SAMPLES,
    chunk_size=DEFAULT_CHUNK,
    keep_trajectories=50,
    radius=None,
    progress=None,
) -> MonteCarloResult:
    """Monte Carlo of closed- and open-loop glideslope guidance, one jitted vmap per chunk.

    The run keys are ``jax.random.split(key, runs)``; run i uses key i whatever the chunking,
    so a seed fixes every run. Runs are split into equal chunks of at most ``chunk_size``
    (the last padded), each one call of the same compiled function.

    Args:
        scn: the scenario. plan: the nominal :class:`Plan`, or (N,) firing times [s].
        errors: :class:`GuidanceErrors` (default :data:`DEFAULT_ERRORS`).
        key: PRNG key or int seed. runs: static number of runs.
        truth: static, "nonlinear" or "cw". steps_per_arc, fov_samples: static sizes, see
            :func:`simulate_closed_loop`. chunk_size: static largest runs per call.
        keep_trajectories: static number of runs whose sampled trajectories are returned.
        radius: () orbit radius [m] for the nonlinear truth; default from the mean motion
            (unused for an eccentric target: its radius follows its orbit).
        progress: optional callable(done_chunks, n_chunks), called after each chunk.

    Returns:
        :class:`MonteCarloResult`.

    >>> import jax
    >>> jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach, logmap_times
    >>> scn = paper_approach()
    >>> res = monte_carlo(scn, logmap_times(scn.duration, 6, 8.6, 1.3), runs=200, truth="cw")
    >>> bool(res.closed_loop.pos_norm_p997 < res.open_loop.pos_norm_p997)
    True
    """
    _check_truth(truth)
    if runs < 1:
        raise ValueError(f"runs: must be >= 1, got {runs}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size: must be >= 1, got {chunk_size}")
    t0 = time.perf_counter()
    plan = _as_plan(scn, plan)
    n_chunks = -(-runs // chunk_size)
    size = -(-runs // n_chunks)
    keys = jax.random.split(_as_key(key), runs)
    pad = n_chunks * size - runs
    if pad:
        keys = jnp.concatenate([keys, keys[:pad]])
    keep = min(keep_trajectories, size)
    spans = [(lo, min(lo + size, runs)) for lo in range(0, n_chunks * size, size)]

    def run(lo, hi):
        c, o, tc, to = _mc_chunk(
            scn, plan, errors, keys[lo : lo + size], radius, truth, steps=steps_per_arc, samples=fov_samples, keep=keep
        )
        return (c, o, tc, to) if lo == 0 else (c, o, None, None)  # the first chunk's trajectories

    outs = run_local_chunks(run, spans, None if progress is None else _ChunkCount(progress, n_chunks))
    traj_c, traj_o = outs[0][2], outs[0][3]
    cat = lambda j, k: np.concatenate([o[j][k] for o in outs])  # noqa: E731
    half_fov = float(np.degrees(0.5 * float(scn.fov)))
    nominal_fuel = float(plan.total_dv)
    stats = [
        terminal_statistics(*(cat(j, k) for k in range(len(_PER_RUN))), nominal_fuel, half_fov_deg=half_fov)
        for j in (0, 1)
    ]
    wall = time.perf_counter() - t0
    return MonteCarloResult(stats[0], stats[1], plan, scn, errors, traj_c, traj_o, runs, truth, half_fov, wall)
