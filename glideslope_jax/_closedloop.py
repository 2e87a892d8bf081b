"""Closed-loop glideslope guidance with navigation and burn errors, and its Monte Carlo.

The paper plans open loop: every impulse is fixed before the first burn. A glideslope guidance
law as flown re-computes each burn from the state the navigation system measures at that
moment, aiming at the next waypoint of the nominal plan at the next planned time. This module
simulates both, on a truth model that need not be the CW model the guidance uses
(:mod:`glideslope_jax._truth`), and runs thousands of dispersed cases in one jitted vmap.

One run, for burns m = 0..N-1 at the nominal times t_m:

1. measured state = true state + navigation error (Gaussian, per axis, :func:`measure`);
2. commanded impulse: closed loop, CW targeting from the *measured* position to waypoint
   r_{m+1} in t_{m+1} - t_m (:func:`retarget_impulse`); the last burn nulls the velocity
   to vT, dv = vT - v_measured. Open loop: the nominal plan's dv_m, whatever the state;
3. executed impulse = commanded impulse with a magnitude scale error and a pointing error
   (:func:`execute_burn`);
4. the truth coasts to t_{m+1}, sampled at a fixed number of points for the field of view.

Both loops of one run draw the same random numbers (common random numbers), so their
difference is the effect of re-targeting alone.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._cw import cw_target
from ._fov import los_angle, safe_norm
from ._jit import jit
from ._plan import Plan, evaluate
from ._plots import _nominal_path as _nominal_path
from ._plots import error_ellipse as error_ellipse
from ._plots import plot_monte_carlo as plot_monte_carlo  # (the figures: _plots.py)
from ._scenario import Scenario, dynamics, orbit_summary
from ._truth import _check_truth, truth_arc

DEFAULT_STEPS_PER_ARC = 256
"""RK4 steps per arc of the nonlinear truth. On the paper's approach (arcs up to 1409 s, a
step under 5.6 s) halving the step moves the end state by about 1e-7 m."""
DEFAULT_FOV_SAMPLES = 32
"""Position samples per arc (plus the arc's start) for the largest line-of-sight angle."""
DEFAULT_CHUNK = 5000
"""Largest number of runs per jitted vmap call (bounds memory; each call compiles once)."""


class GuidanceErrors(NamedTuple):
    """1-sigma error levels of one Monte Carlo campaign; all Gaussian, zero mean.

    Every field is a float or a () array and stays traced: changing a sigma never recompiles.

    Attributes:
        nav_pos_sigma: navigation position error per LVLH axis [m].
        nav_vel_sigma: navigation velocity error per LVLH axis [m/s].
        burn_scale_sigma: impulse magnitude scale-factor error [fraction, 0.01 = 1 %].
        burn_point_sigma: impulse pointing error [rad], a rotation about a random axis
            perpendicular to the commanded impulse.
        init_pos_sigma: dispersion of the true initial position about r0, per axis [m].
        init_vel_sigma: dispersion of the true initial velocity about v0, per axis [m/s].
    """

    nav_pos_sigma: float = 0.0
    nav_vel_sigma: float = 0.0
    burn_scale_sigma: float = 0.0
    burn_point_sigma: float = 0.0
    init_pos_sigma: float = 0.0
    init_vel_sigma: float = 0.0

    @classmethod
    def create(
        cls,
        nav_pos_sigma=0.0,
        nav_vel_sigma=0.0,
        burn_scale_sigma=0.0,
        burn_point_sigma_deg=0.0,
        init_pos_sigma=0.0,
        init_vel_sigma=0.0,
    ) -> GuidanceErrors:
        """Error levels with the pointing sigma in degrees.

        >>> GuidanceErrors.create(nav_pos_sigma=1.0, burn_point_sigma_deg=180.0).burn_point_sigma
        3.141592653589793
        """
        return cls(
            nav_pos_sigma, nav_vel_sigma, burn_scale_sigma, burn_point_sigma_deg * (math.pi / 180.0),
            init_pos_sigma, init_vel_sigma,
        )  # fmt: skip

    @property
    def burn_point_sigma_deg(self):
        """Pointing error sigma [deg]."""
        return self.burn_point_sigma * (180.0 / math.pi)


NO_ERRORS = GuidanceErrors()
"""All sigmas zero: the nominal plan flown on the truth model."""

DEFAULT_ERRORS = GuidanceErrors.create(
    nav_pos_sigma=1.0, nav_vel_sigma=0.01, burn_scale_sigma=0.01, burn_point_sigma_deg=1.0
)
"""Illustrative error levels for a 10 km approach: 1 m and 1 cm/s navigation, 1 % and 1 deg
burn execution (1-sigma). Not from the paper, which has no errors."""


class ErrorDraws(NamedTuple):
    """Standard-normal draws of one run (scaled by the sigmas inside the simulation).

    Attributes:
        nav_pos: (N, 3) navigation position error at each burn. nav_vel: (N, 3) velocity.
        scale: (N,) impulse scale factor. point_angle: (N,) pointing angle.
        point_dir: (N, 3) raw direction, projected perpendicular to each impulse.
        init_pos: (3,) initial position dispersion. init_vel: (3,) initial velocity.
    """

    nav_pos: jnp.ndarray
    nav_vel: jnp.ndarray
    scale: jnp.ndarray
    point_angle: jnp.ndarray
    point_dir: jnp.ndarray
    init_pos: jnp.ndarray
    init_vel: jnp.ndarray


def draw_errors(key, N, dtype=None) -> ErrorDraws:
    """All random numbers of one run with N burns, from one PRNG key.

    The closed and open loops of a run take the same draws, so they differ only by
    re-targeting (common random numbers).
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    # One draw, sliced: each PRNG call inlines a whole threefry graph, and seven of them
    # tripled the compile time of the Monte Carlo.
    z = jax.random.normal(key, (11 * N + 6,), dtype)
    per = z[: 11 * N].reshape(N, 11)
    return ErrorDraws(per[:, 0:3], per[:, 3:6], per[:, 6], per[:, 7], per[:, 8:11], z[-6:-3], z[-3:])


class Run(NamedTuple):
    """One simulated approach (closed or open loop). A pytree: runs stack under vmap.

    Attributes:
        r_final: (3,) true position at the last burn [m].
        v_final: (3,) true velocity just after the last burn [m/s].
        pos_error: (3,) r_final - rT [m]. vel_error: (3,) v_final - vT [m/s].
        r_burn: (N, 3) true positions at the N burns [m].
        dv_commanded: (N, 3) impulses the guidance asked for [m/s].
        dv: (N, 3) impulses executed, with the burn errors [m/s].
        fuel: () sum of the executed impulse sizes [m/s].
        max_fov_deg: () largest line-of-sight angle to the sensor axis over the sampled
            true trajectory [deg].
        singular: () bool, some re-targeting arc was singular (closed loop only).
        trajectory: (N-1, S+1, 3) true positions at S+1 equally spaced times on each arc [m].
    """

    r_final: jnp.ndarray
    v_final: jnp.ndarray
    pos_error: jnp.ndarray
    vel_error: jnp.ndarray
    r_burn: jnp.ndarray
    dv_commanded: jnp.ndarray
    dv: jnp.ndarray
    fuel: jnp.ndarray
    max_fov_deg: jnp.ndarray
    singular: jnp.ndarray
    trajectory: jnp.ndarray


def measure(r, v, errors: GuidanceErrors, nav_pos, nav_vel):
    """Navigation measurement: true state plus Gaussian error, r + sigma_r xi, v + sigma_v eta.

    Args:
        r, v: (3,) true position [m] and velocity [m/s]. nav_pos, nav_vel: (3,) standard
        normal draws.

    Returns:
        (r_measured, v_measured), each (3,).
    """
    return r + errors.nav_pos_sigma * nav_pos, v + errors.nav_vel_sigma * nav_vel


def retarget_impulse(n, dt, r_meas, v_meas, r_next, *, dynamics=None, t0=0.0):
    """Closed-loop glideslope burn: CW targeting from the measured position (MODEL.md section 5).

    v+ = Prv(dt)^-1 (r_next - Prr(dt) r_meas), dv = v+ - v_meas.

    Args:
        n: () mean motion [rad/s]. dt: () time to the next planned burn [s].
        r_meas, v_meas: (3,) measured state [m, m/s]. r_next: (3,) next waypoint [m].
        dynamics: the planner's dynamics (:class:`glideslope_jax.CW` or
            :class:`glideslope_jax.YA`, whose targeting then replaces CW's; n unused).
        t0: () the burn's time [s] (a time-varying model needs it).

    Returns:
        dv (3,) [m/s] and singular () bool.
    """
    if dynamics is None:
        v_plus, _, singular = cw_target(n, dt, r_meas, r_next)
        return v_plus - v_meas, singular
    comp = lambda a: (a[0], a[1], a[2])  # noqa: E731
    v_plus, _, singular = dynamics.target(t0, dt, comp(r_meas), comp(r_next))
    return jnp.stack(v_plus) - v_meas, singular


def execute_burn(dv_cmd, scale_error, point_angle, point_dir):
    """Executed impulse: dv = (1 + s) [cos(a) dv_cmd + sin(a) |dv_cmd| p].

    This is the commanded impulse scaled by 1 + s and rotated by the angle a about the axis
    dv_cmd x p, where p is the unit part of ``point_dir`` perpendicular to dv_cmd; with
    ``point_dir`` isotropic the rotation axis is uniform over the directions perpendicular
    to the burn. The executed size is exactly (1 + s) |dv_cmd|.

    Args:
        dv_cmd: (3,) commanded impulse [m/s]. scale_error: () s [fraction].
        point_angle: () a [rad]. point_dir: (3,) any vector (an isotropic draw).

    Returns:
        (3,) executed impulse [m/s].
    """
    size = safe_norm(dv_cmd)
    d_hat = dv_cmd / jnp.where(size > 0, size, 1.0)
    w = point_dir - jnp.dot(point_dir, d_hat) * d_hat
    wn = safe_norm(w)
    p = w / jnp.where(wn > 0, wn, 1.0)
    return (1.0 + scale_error) * (jnp.cos(point_angle) * dv_cmd + jnp.sin(point_angle) * size * p)


def _simulate(scn, plan, errors, draws, radius, closed, truth, steps, samples):
    """Traceable core of one run; ``closed``, ``truth``, ``steps``, ``samples`` are static."""
    n = scn.mean_motion
    dts = jnp.diff(plan.times)
    r_start = scn.r0 + errors.init_pos_sigma * draws.init_pos
    v_start = scn.v0 + errors.init_vel_sigma * draws.init_vel
    per_burn = draws._replace(init_pos=None, init_vel=None)
    head = jax.tree_util.tree_map(lambda a: a[:-1], per_burn)
    last = jax.tree_util.tree_map(lambda a: a[-1], per_burn)

    def burn(r, v, d, dv_nominal, target):
        r_m, v_m = measure(r, v, errors, d.nav_pos, d.nav_vel)
        if closed:
            dv_cmd, singular = target(r_m, v_m)
        else:
            dv_cmd, singular = dv_nominal, jnp.zeros((), bool)
        dv = execute_burn(
            dv_cmd, errors.burn_scale_sigma * d.scale, errors.burn_point_sigma * d.point_angle, d.point_dir
        )
        return dv_cmd, dv, singular

    dyn = None if scn.target is None else dynamics(scn)

    def arc(carry, xs):
        r, v = carry
        t0, dt, r_next, dv_nominal, d = xs
        dv_cmd, dv, singular = burn(
            r, v, d, dv_nominal, lambda rm, vm: retarget_impulse(n, dt, rm, vm, r_next, dynamics=dyn, t0=t0)
        )
        r1, v1, pos = truth_arc(
            n, dt, r, v + dv, truth=truth, steps=steps, samples=samples, radius=radius, orbit=scn.target, t0=t0
        )
        return (r1, v1), (r, dv_cmd, dv, singular, pos)

    xs = (plan.times[:-1], dts, plan.positions[1:], plan.dv[:-1], head)
    (r, v), (r_burn, dv_cmd, dv, singular, traj) = lax.scan(arc, (r_start, v_start), xs)
    # The last burn has no arc after it: it nulls the velocity to vT.
    dv_cmd_l, dv_l, _ = burn(r, v, last, plan.dv[-1], lambda rm, vm: (scn.vT - vm, jnp.zeros((), bool)))
    v_final = v + dv_l
    dv = jnp.concatenate([dv, dv_l[None]])
    max_fov = jnp.degrees(jnp.max(los_angle(traj, scn.axis)))
    return Run(
        r, v_final, r - scn.rT, v_final - scn.vT, jnp.concatenate([r_burn, r[None]]),
        jnp.concatenate([dv_cmd, dv_cmd_l[None]]), dv, jnp.sum(safe_norm(dv)), max_fov, jnp.any(singular), traj,
    )  # fmt: skip


@functools.partial(jit, static_argnames=("closed", "truth", "steps", "samples"))
def _simulate_key(scn, plan, errors, key, radius, closed, truth, steps, samples):
    draws = draw_errors(key, plan.times.shape[0], scn.r0.dtype)
    return _simulate(scn, plan, errors, draws, radius, closed, truth, steps, samples)


def _as_plan(scn, plan):
    if isinstance(plan, Plan):
        return plan
    return evaluate(scn, jnp.asarray(plan, scn.r0.dtype))


def _as_key(key):
    if isinstance(key, int | np.integer):
        return jax.random.PRNGKey(int(key))
    return key


def simulate_closed_loop(
    scn: Scenario,
    plan,
    errors: GuidanceErrors = NO_ERRORS,
    key=0,
    *,
    truth="nonlinear",
    steps_per_arc=DEFAULT_STEPS_PER_ARC,
    fov_samples=DEFAULT_FOV_SAMPLES,
    radius=None,
) -> Run:
    """One closed-loop run: every burn re-targeted by CW from the measured state.

    Jitted; differentiable in the scenario, the plan and the sigmas (the draws enter
    linearly, so d/d sigma is the reparameterisation gradient).

    Args:
        scn: the scenario (its mean motion, r0, v0, vT, axis are used).
        plan: the nominal :class:`Plan` (its times, positions, dv), or (N,) firing times
            [s], evaluated by :func:`glideslope_jax.evaluate`.
        errors: :class:`GuidanceErrors` (default :data:`NO_ERRORS`, all zero).
        key: PRNG key or int seed.
        truth: static, "nonlinear" (exact two-body relative motion, RK4) or "cw".
        steps_per_arc: static RK4 steps per arc; a multiple of fov_samples.
        fov_samples: static samples per arc for the field-of-view maximum.
        radius: () target's orbit radius [m]; default from the mean motion (Kepler).

    >>> import jax
    >>> jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach, equal_times, evaluate
    >>> scn = paper_approach()
    >>> plan = evaluate(scn, equal_times(scn.duration, 6))
    >>> run = simulate_closed_loop(scn, plan, truth="cw")
    >>> bool(abs(float(run.fuel) - float(plan.total_dv)) < 1e-9)
    True
    """
    _check_truth(truth)
    plan = _as_plan(scn, plan)
    return _simulate_key(scn, plan, errors, _as_key(key), radius, True, truth, steps_per_arc, fov_samples)


def simulate_open_loop(
    scn: Scenario,
    plan,
    errors: GuidanceErrors = NO_ERRORS,
    key=0,
    *,
    truth="nonlinear",
    steps_per_arc=DEFAULT_STEPS_PER_ARC,
    fov_samples=DEFAULT_FOV_SAMPLES,
    radius=None,
) -> Run:
    """One open-loop run: the nominal impulses executed (with burn errors), no re-targeting.

    Same arguments as :func:`simulate_closed_loop`; the same key gives the same burn-error
    draws. Navigation errors do not affect an open-loop run.
    """
    _check_truth(truth)
    plan = _as_plan(scn, plan)
    return _simulate_key(scn, plan, errors, _as_key(key), radius, False, truth, steps_per_arc, fov_samples)


# --------------------------------------------------------------------------- Monte Carlo


class LoopStatistics(NamedTuple):
    """Monte Carlo statistics of one guidance mode (closed or open loop); numpy arrays.

    Attributes:
        pos_error: (runs, 3) terminal position error r - rT at the last burn [m].
        vel_error: (runs, 3) terminal velocity error v - vT after the last burn [m/s].
        fuel: (runs,) executed fuel, sum of |dv| [m/s].
        max_fov_deg: (runs,) largest sampled line-of-sight angle to the sensor axis [deg].
        singular: (runs,) bool, a re-targeting arc was singular.
        pos_mean: (3,) [m]. pos_cov: (3, 3) [m^2]. pos_3sigma: (3,) 3 sqrt(diag cov) [m].
        pos_norm_p997: () 99.73rd percentile of |pos_error| [m].
        vel_mean: (3,) [m/s]. vel_cov: (3, 3) [m^2/s^2]. vel_3sigma: (3,) [m/s].
        vel_norm_p997: () 99.73rd percentile of |vel_error| [m/s].
        fuel_mean, fuel_std, fuel_p997: () [m/s].
        fuel_excess_mean: () mean fuel minus the nominal plan's fuel [m/s].
        max_fov_deg_mean, max_fov_deg_p997: () [deg].
        p_fov_exit: () fraction of runs whose largest angle exceeds fov / 2.
        p_fov_exit_stderr: () its binomial standard error sqrt(p (1 - p) / runs).
        n_singular: () number of runs with a singular arc.
    """

    pos_error: np.ndarray
    vel_error: np.ndarray
    fuel: np.ndarray
    max_fov_deg: np.ndarray
    singular: np.ndarray
    pos_mean: np.ndarray
    pos_cov: np.ndarray
    pos_3sigma: np.ndarray
    pos_norm_p997: np.ndarray
    vel_mean: np.ndarray
    vel_cov: np.ndarray
    vel_3sigma: np.ndarray
    vel_norm_p997: np.ndarray
    fuel_mean: np.ndarray
    fuel_std: np.ndarray
    fuel_p997: np.ndarray
    fuel_excess_mean: np.ndarray
    max_fov_deg_mean: np.ndarray
    max_fov_deg_p997: np.ndarray
    p_fov_exit: np.ndarray
    p_fov_exit_stderr: np.ndarray
    n_singular: np.ndarray

    def summary(self) -> dict:
        """The scalar and small statistics as plain Python numbers (JSON-ready), units in keys."""
        f = lambda a: np.asarray(a).tolist()  # noqa: E731
        return {
            "pos_error_mean_m": f(self.pos_mean),
            "pos_error_cov_m2": f(self.pos_cov),
            "pos_error_3sigma_m": f(self.pos_3sigma),
            "pos_error_norm_p9973_m": f(self.pos_norm_p997),
            "vel_error_mean_mps": f(self.vel_mean),
            "vel_error_cov_m2ps2": f(self.vel_cov),
            "vel_error_3sigma_mps": f(self.vel_3sigma),
            "vel_error_norm_p9973_mps": f(self.vel_norm_p997),
            "fuel_mean_mps": f(self.fuel_mean),
            "fuel_std_mps": f(self.fuel_std),
            "fuel_p9973_mps": f(self.fuel_p997),
            "fuel_excess_mean_mps": f(self.fuel_excess_mean),
            "max_fov_mean_deg": f(self.max_fov_deg_mean),
            "max_fov_p9973_deg": f(self.max_fov_deg_p997),
            "p_fov_exit": f(self.p_fov_exit),
            "p_fov_exit_stderr": f(self.p_fov_exit_stderr),
            "n_singular": int(self.n_singular),
        }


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


def terminal_statistics(pos_error, vel_error, fuel, max_fov_deg, singular, nominal_fuel, half_fov_deg):
    """Statistics of one loop from per-run arrays (numpy, float64); see :class:`LoopStatistics`."""
    pe, ve = np.asarray(pos_error, float), np.asarray(vel_error, float)
    fuel, fov = np.asarray(fuel, float), np.asarray(max_fov_deg, float)
    runs = pe.shape[0]
    cov = lambda a: np.atleast_2d(np.cov(a, rowvar=False)) if runs > 1 else np.zeros((3, 3))  # noqa: E731
    pc, vc = cov(pe), cov(ve)
    p_exit = float(np.mean(fov > half_fov_deg))
    q = 99.73
    return LoopStatistics(
        pe, ve, fuel, fov, np.asarray(singular, bool),
        pe.mean(0), pc, 3.0 * np.sqrt(np.diag(pc)), np.percentile(np.linalg.norm(pe, axis=1), q),
        ve.mean(0), vc, 3.0 * np.sqrt(np.diag(vc)), np.percentile(np.linalg.norm(ve, axis=1), q),
        fuel.mean(), fuel.std(ddof=1) if runs > 1 else np.float64(0.0), np.percentile(fuel, q),
        fuel.mean() - float(nominal_fuel), fov.mean(), np.percentile(fov, q),
        np.float64(p_exit), np.float64(math.sqrt(p_exit * (1.0 - p_exit) / runs)),
        np.int64(np.sum(singular)),
    )  # fmt: skip


_PER_RUN = ("pos_error", "vel_error", "fuel", "max_fov_deg", "singular")


@functools.partial(jit, static_argnames=("truth", "steps", "samples", "keep"))
def _mc_chunk(scn, plan, errors, keys, radius, truth, steps, samples, keep):
    N = plan.times.shape[0]

    def one(key):
        draws = draw_errors(key, N, scn.r0.dtype)
        c = _simulate(scn, plan, errors, draws, radius, True, truth, steps, samples)
        o = _simulate(scn, plan, errors, draws, radius, False, truth, steps, samples)
        return c, o

    c, o = jax.vmap(one)(keys)
    pick = lambda r: tuple(getattr(r, f) for f in _PER_RUN)  # noqa: E731
    return pick(c), pick(o), c.trajectory[:keep], o.trajectory[:keep]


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
    outs = []
    traj_c = traj_o = None
    for i in range(n_chunks):
        c, o, tc, to = _mc_chunk(
            scn, plan, errors, keys[i * size : (i + 1) * size], radius, truth, steps_per_arc, fov_samples, keep
        )
        outs.append(jax.device_get((c, o)))
        if i == 0:
            traj_c, traj_o = np.asarray(tc), np.asarray(to)
        if progress is not None:
            progress(i + 1, n_chunks)
    cat = lambda j, k: np.concatenate([o[j][k] for o in outs])[:runs]  # noqa: E731
    half_fov = float(np.degrees(0.5 * float(scn.fov)))
    nominal_fuel = float(plan.total_dv)
    stats = [terminal_statistics(*(cat(j, k) for k in range(len(_PER_RUN))), nominal_fuel, half_fov) for j in (0, 1)]
    wall = time.perf_counter() - t0
    return MonteCarloResult(stats[0], stats[1], plan, scn, errors, traj_c, traj_o, runs, truth, half_fov, wall)
