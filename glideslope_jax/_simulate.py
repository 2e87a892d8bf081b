"""One closed- or open-loop run of a nominal plan on the truth model.

For burns m = 0..N-1 at the nominal times t_m:

1. measured state = true state + navigation error (Gaussian, per axis, :func:`measure`);
2. commanded impulse: closed loop, CW targeting from the *measured* position to waypoint
   r_{m+1} in t_{m+1} - t_m (:func:`retarget_impulse`); the last burn nulls the velocity
   to vT, dv = vT - v_measured. Open loop: the nominal plan's dv_m, whatever the state;
3. executed impulse = commanded impulse with a magnitude scale error and a pointing error
   (:func:`execute_burn`);
4. the truth (:mod:`._truth`, which need not be the CW model the guidance uses) coasts to
   t_{m+1}, sampled at a fixed number of points for the field of view.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._fov import los_angle, safe_norm
from ._guidance import execute_burn, measure, retarget_impulse
from ._guidance_errors import NO_ERRORS, GuidanceErrors, draw_errors
from ._jit import jit
from ._plan import Plan, evaluate
from ._scenario import Scenario, dynamics
from ._truth import _check_truth, truth_arc

DEFAULT_STEPS_PER_ARC = 256
"""RK4 steps per arc of the nonlinear truth. On the paper's approach (arcs up to 1409 s, a
step under 5.6 s) halving the step moves the end state by about 1e-7 m."""
DEFAULT_FOV_SAMPLES = 32
"""Position samples per arc (plus the arc's start) for the largest line-of-sight angle."""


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


def _simulate(scn, plan, errors, draws, radius, closed, *, truth, steps, samples):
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


@functools.partial(jit, fast_compile=True, static_argnames=("closed", "truth", "steps", "samples"), cache_key=())
def _simulate_key(scn, plan, errors, key, radius, closed, *, truth, steps, samples):
    draws = draw_errors(key, plan.times.shape[0], scn.r0.dtype)
    return _simulate(scn, plan, errors, draws, radius, closed, truth=truth, steps=steps, samples=samples)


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
    return _simulate_key(
        scn, plan, errors, _as_key(key), radius, True, truth=truth, steps=steps_per_arc, samples=fov_samples
    )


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
    return _simulate_key(
        scn, plan, errors, _as_key(key), radius, False, truth=truth, steps=steps_per_arc, samples=fov_samples
    )
