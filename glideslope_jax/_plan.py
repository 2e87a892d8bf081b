"""Evaluation of a plan (MODEL.md sections 5 and 6): impulses, fuel, field of view, gaps."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._cw import cw_acceleration, cw_position, cw_state, cw_target
from ._numerics import dot3, fbroadcast, fsum
from ._profile import beta_residual, reachable, sigma_along, solve_beta
from ._results import RESULTS, GlideslopeError, code_from_flags
from ._scenario import Scenario, check_reachable, input_flags, line


class Plan(NamedTuple):
    """An evaluated plan; a pytree, so plans stack under vmap. Angles in degrees.

    Attributes:
        times: (N,) firing times t_m [s].
        positions: (N, 3) impulse points r(t_m) on the ideal line [m].
        v_minus: (N, 3) velocity just before each impulse [m/s] (v_minus[0] = v0).
        v_plus: (N, 3) velocity just after each impulse [m/s] (v_plus[-1] = vT).
        dv: (N, 3) impulse vectors [m/s]. dv_norm: (N,) their sizes [m/s].
        total_dv: () fuel, the sum of the impulse sizes [m/s].
        fov_arc_deg: (N-1,) largest line-of-sight angle to the axis on each arc [deg].
        max_fov_deg: () largest angle over the whole trajectory [deg].
        min_gap: () smallest gap between impulses [s]. largest_dv: () largest impulse [m/s].
        fov_ok, gap_ok, dv_ok: () bool, each constraint met exactly.
        feasible: () bool, all three met.
        beta: () profile parameter rho_T ln b. b: () the paper's b [1/m].
        result: () int32 code, see :class:`RESULTS` (``ok`` = a feasible plan).
    """

    times: jnp.ndarray
    positions: jnp.ndarray
    v_minus: jnp.ndarray
    v_plus: jnp.ndarray
    dv: jnp.ndarray
    dv_norm: jnp.ndarray
    total_dv: jnp.ndarray
    fov_arc_deg: jnp.ndarray
    max_fov_deg: jnp.ndarray
    min_gap: jnp.ndarray
    largest_dv: jnp.ndarray
    fov_ok: jnp.ndarray
    gap_ok: jnp.ndarray
    dv_ok: jnp.ndarray
    feasible: jnp.ndarray
    beta: jnp.ndarray
    b: jnp.ndarray
    result: jnp.ndarray

    def __repr__(self):
        if isinstance(self.total_dv, jax.core.Tracer) or np.ndim(self.total_dv) != 0:
            return f"Plan(<{np.shape(self.times)} times>)"
        lines = [f"Plan: status {RESULTS(int(self.result)).name}, total dv {float(self.total_dv):.6f} m/s"]
        lines.append(f"  beta {float(self.beta):.9g} (b = {float(self.b):.12g})")
        lines.append("     m     t [s]     |dv| [m/s]   dv [m/s]")
        for m, (t, dn, d) in enumerate(zip(np.asarray(self.times), np.asarray(self.dv_norm), np.asarray(self.dv))):
            lines.append(f"  {m:4d} {t:10.3f} {dn:12.6f}   [{d[0]: .5f} {d[1]: .5f} {d[2]: .5f}]")
        mark = lambda ok: "ok" if bool(ok) else "VIOLATED"  # noqa: E731
        lines.append(f"  largest FOV angle {float(self.max_fov_deg):.4f} deg ({mark(self.fov_ok)})")
        lines.append(f"  smallest gap {float(self.min_gap):.3f} s ({mark(self.gap_ok)})")
        lines.append(f"  largest impulse {float(self.largest_dv):.6f} m/s ({mark(self.dv_ok)})")
        return "\n".join(lines)

    __str__ = __repr__


def safe_norm(v, axis=-1):
    """Euclidean norm with a zero (not NaN) gradient at the origin."""
    sq = fsum(v * v, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def los_angle(r, axis):
    """Angle between the line of sight r (target to chaser) and the approach axis [rad].

    atan2(|r x e|, r . e): the 3-D angle, equal to the paper's eq. 13 in the x-z plane
    whenever the chaser is in front of the target (r . e > 0). Eq. 13 takes the absolute
    value of the tangent and so folds a chaser behind the target back into the cone; this
    does not.

    Args:
        r: (..., 3) position [m]. axis: (3,) unit vector.
    """
    return jnp.arctan2(safe_norm(jnp.cross(r, axis)), dot3(r, axis))


def _cos_to_axis(r, axis):
    # cos of the line-of-sight angle: the angle is largest where this is smallest. A sqrt and
    # a divide, where atan2 in float64 costs an order of magnitude more on a CPU.
    nr = safe_norm(r)
    return jnp.where(nr > 0, dot3(r, axis) / jnp.where(nr > 0, nr, 1.0), 1.0)


def _parabola_vertex(x0, x1, x2, f0, f1, f2):
    """Abscissa of the vertex of the parabola through three points (x1 if they are collinear)."""
    d10, d12 = x1 - x0, x1 - x2
    num = d10**2 * (f1 - f2) - d12**2 * (f1 - f0)
    den = d10 * (f1 - f2) - d12 * (f1 - f0)
    ok = jnp.abs(den) > 0
    return jnp.where(ok, x1 - 0.5 * num / jnp.where(ok, den, 1.0), x1)


def _cos_and_slopes(n, t, r0, v0, axis):
    """cos of the line-of-sight angle along a CW arc, and its first two time derivatives.

    With f = (r . e) / |r|: f' = (v . e)/|r| - (r . e)(r . v)/|r|^3 and
    f'' = (a . e)/|r| - (2 (v . e)(r . v) + (r . e)(v . v + r . a))/|r|^3 + 3 (r . e)(r . v)^2/|r|^5,
    with v and a from the closed-form state and the CW equations: one sine and cosine per call.
    """
    r, v = cw_state(n, t, r0, v0)
    a = cw_acceleration(n, r, v)
    nr2 = dot3(r, r)
    inv = 1.0 / jnp.sqrt(jnp.where(nr2 > 0, nr2, 1.0))
    inv3 = inv**3
    re, ve, ae = dot3(r, axis), dot3(v, axis), dot3(a, axis)
    rv = dot3(r, v)
    f = jnp.where(nr2 > 0, re * inv, 1.0)
    f1 = ve * inv - re * rv * inv3
    f2 = ae * inv - (2 * ve * rv + re * (dot3(v, v) + dot3(r, a))) * inv3 + 3 * re * rv * rv * inv3 * inv * inv
    return f, f1, f2


def arc_fov_max(n, dts, r_start, v_plus, axis, samples, refine_iters=2, r_end=None):
    """Largest line-of-sight angle on each coasting arc, continuous in time [rad].

    Samples each arc at ``samples`` equal steps (both ends included), takes the vertex of the
    parabola through the best sample and its neighbours, and polishes it with Newton steps on
    d cos(angle)/dt = 0, whose derivatives are closed form on the CW arc (one sine and cosine
    a step; Newton converges quadratically from the vertex). Every candidate is kept only if
    it beats the best so far, so the result is never below the best sample. The refined time
    is held fixed for differentiation (envelope theorem: d max / d theta is d angle / d theta
    there).

    Args:
        n: () mean motion. dts: (M,) arc durations [s]. r_start, v_plus: (M, 3) state at each
        arc's start. axis: (3,). samples, refine_iters: static sizes (Newton steps). r_end:
        (M, 3) the arcs' end points if known (else propagated).

    Returns:
        (M,) max angle [rad], and (M, samples) the sampled angles [rad], to first order about
        each arc's refined maximum (exact there, below the maximum elsewhere).
    """
    # fbroadcast: the samples' cotangents are summed in a fixed order (see _numerics).
    tau = fbroadcast(dts, samples, 1) * jnp.linspace(0.0, 1.0, samples, dtype=dts.dtype)
    r = cw_position(n, tau, fbroadcast(r_start, samples, 1), fbroadcast(v_plus, samples, 1))
    cos = _cos_to_axis(r, axis)
    j = jnp.clip(jnp.argmin(cos, axis=1), 1, samples - 2)
    dt = lax.stop_gradient(dts)
    h = dt / (samples - 1)
    rs, vs, ns = lax.stop_gradient(r_start), lax.stop_gradient(v_plus), lax.stop_gradient(n)
    take = lambda k: jnp.take_along_axis(lax.stop_gradient(cos), k[:, None], axis=1)[:, 0]  # noqa: E731
    x0, x1, x2 = (j - 1) * h, j * h, (j + 1) * h
    best, c_best = x1, take(j)
    t = jnp.clip(_parabola_vertex(x0, x1, x2, take(j - 1), c_best, take(j + 1)), x0, x2)
    for _ in range(refine_iters + 1):
        f, f1, f2 = _cos_and_slopes(ns, t, rs, vs, axis)
        better = f < c_best
        best, c_best = jnp.where(better, t, best), jnp.where(better, f, c_best)
        # Newton on f' = 0 where f is convex (near a maximum of the angle); else stay put.
        step = jnp.where(f2 > 0, f1 / jnp.where(f2 > 0, f2, 1.0), 0.0)
        t = jnp.clip(t - step, 0.0, dt)
    if r_end is None:
        r_end = cw_position(n, dts, r_start, v_plus)
    r_best = cw_position(n, lax.stop_gradient(best), r_start, v_plus)
    # The arc's ends are candidates too: the largest angle is often where an arc starts.
    ang = los_angle(jnp.stack([r_best, r_start, r_end], axis=1), axis)
    # Sampled angles for smooth maxima, to first order in cos about the refined point:
    # theta ~ theta* - (cos - cos*) / sin theta*. arccos is concave there, so this never
    # puts a sample above the refined maximum, and it costs no atan2 per sample.
    t_star, c_star = ang[:, 0], _cos_to_axis(r_best, axis)
    sin_star = jnp.maximum(jnp.sin(t_star), 1e-12)
    spread = lambda x: fbroadcast(x, samples, 1)  # noqa: E731
    approx = spread(t_star) - (cos - spread(c_star)) / spread(sin_star)
    return jnp.max(ang, axis=1), approx


def evaluate_with_samples(scn: Scenario, times, beta, check_root, steps_per_arc, fov_samples):
    """Traceable core of :func:`evaluate`: the Plan and the sampled angles (N-1, fov_samples)
    [rad] that the smoothed constraints of the optimisers need. Never raises."""
    dtype = jnp.result_type(times, scn.r0)
    times = jnp.asarray(times, dtype)
    u, rho_T, rd0, rdT = line(scn)
    invalid, unreachable = input_flags(scn)
    dts = jnp.diff(times)
    invalid |= ~jnp.all(jnp.isfinite(times)) | ~jnp.all(dts > 0) | (times[0] != 0)
    # Rows that are already invalid still run through the same arithmetic (batches), with
    # harmless stand-in numbers so nothing downstream divides by zero.
    rho_safe = jnp.where(rho_T > 0, rho_T, 1.0)
    # The plan's own T is its last firing time, which need not be scn.duration.
    unreachable = (unreachable | ~reachable(times[-1], rd0, rdT, rho_safe)) & ~invalid
    sig, _ = sigma_along(times, beta, rd0, rdT, rho_safe, steps_per_arc)
    pos = scn.r0 + fbroadcast(sig * rho_T, 3, 1) * u
    pos = pos.at[-1].set(scn.rT)
    n = scn.mean_motion
    vp_arc, vm_arc, singular = cw_target(n, dts, pos[:-1], pos[1:])
    v_minus = jnp.concatenate([scn.v0[None], vm_arc])
    v_plus = jnp.concatenate([vp_arc, scn.vT[None]])
    dv = v_plus - v_minus
    dv_norm = safe_norm(dv)
    fov_arc, theta = arc_fov_max(n, dts, pos[:-1], vp_arc, scn.axis, fov_samples, r_end=pos[1:])
    max_fov = jnp.max(fov_arc)
    min_gap = jnp.min(dts)
    largest = jnp.max(dv_norm)
    fov_ok = max_fov <= 0.5 * scn.fov
    gap_ok = min_gap >= scn.min_gap
    dv_ok = largest <= scn.max_dv
    feasible = fov_ok & gap_ok & dv_ok
    tol = 1e-8 if dtype == jnp.float64 else 1e-4
    not_conv = check_root & ~(beta_residual(beta, times[-1], rd0, rdT, rho_safe) <= tol)
    code = code_from_flags(
        invalid=invalid,
        unreachable=unreachable,
        singular=jnp.any(singular),
        not_converged=not_conv,
        infeasible=~feasible,
    )
    b = jnp.exp(beta / rho_safe)
    plan = Plan(
        times, pos, v_minus, v_plus, dv, dv_norm, fsum(dv_norm), jnp.degrees(fov_arc),
        jnp.degrees(max_fov), min_gap, largest, fov_ok, gap_ok, dv_ok, feasible, beta, b, code,
    )  # fmt: skip
    return plan, theta


def _evaluate(scn: Scenario, times, beta, check_root, steps_per_arc, fov_samples):
    return evaluate_with_samples(scn, times, beta, check_root, steps_per_arc, fov_samples)[0]


_evaluate_jit = jax.jit(_evaluate, static_argnums=(3, 4, 5))


def scenario_beta(scn: Scenario, T=None):
    """beta for a scenario's duration (or for T [s]), by the jitted Newton; traceable."""
    _, rho_T, rd0, rdT = line(scn)
    T = scn.duration if T is None else T
    return solve_beta(T, rd0, rdT, jnp.where(rho_T > 0, rho_T, 1.0))


def evaluate(scn: Scenario, times, beta=None, *, steps_per_arc=64, fov_samples=32, throw=True) -> Plan:
    """Evaluate a plan: impulses, fuel and constraints for given firing times.

    Differentiable (and jit/vmap-able) in ``scn``, ``times`` and ``beta``; when called on
    concrete values with ``throw=True`` it raises :class:`GlideslopeError` for a result other
    than ``ok`` or ``infeasible_constraints``.

    Args:
        scn: the scenario. times: (N,) firing times [s], t_0 = 0, strictly increasing; the
            last is the transfer time. beta: () profile parameter; default solved for
            times[-1] (the root's residual is then checked).
        steps_per_arc: static RK4 steps per arc. fov_samples: static samples per arc for
            the field-of-view maximum (refined to well under 1e-3 deg).

    >>> from glideslope_jax import paper_approach, equal_times
    >>> scn = paper_approach()
    >>> p = evaluate(scn, equal_times(scn.duration, 6))
    >>> round(float(p.total_dv), 4)
    20.5453
    """
    if throw and not _traced(times, beta, scn):
        _check_times(times)
        rho_T, rd0, rdT = (float(x) for x in line(scn)[1:])
        if rho_T > 0 and rd0 > 0 and rdT > 0:
            check_reachable(float(np.asarray(times)[-1]), rd0, rdT, rho_T)
    check_root = beta is None
    if beta is None:
        beta = scenario_beta(scn, jnp.asarray(times)[-1])
    plan = _evaluate_jit(scn, jnp.asarray(times), beta, check_root, steps_per_arc, fov_samples)
    if throw and not _traced(plan.result):
        raise_for(plan.result, allow_infeasible=True)
    return plan


def _traced(*xs):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def _check_times(times):
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"times: need N >= 2 firing times in a 1-D list, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times: must be finite")
    if t[0] != 0:
        raise ValueError(f"times: the first firing time must be 0, got {t[0]}")
    if not np.all(np.diff(t) > 0):
        i = int(np.argmin(np.diff(t) > 0))
        raise ValueError(f"times: must be strictly increasing; t[{i + 1}] = {t[i + 1]} <= t[{i}] = {t[i]}")


def raise_for(code, allow_infeasible=False):
    """Raise GlideslopeError for a result code that is a failure (concrete codes only)."""
    r = RESULTS(int(code))
    if r is RESULTS.ok or (allow_infeasible and r is RESULTS.infeasible_constraints):
        return
    raise GlideslopeError(f"{r.name}: {r.message}")
