"""Primal-dual interior-point Newton refinement of the firing times (the paper's case 3).

The time optimisation has N - 2 unknowns and about 5N constraints, so it is solved with
Newton steps on the perturbed KKT conditions, with the exact Hessian of the Lagrangian
from JAX (forward over reverse; N - 2 passes), instead of thousands of first-order steps.
Every iterate is strictly inside every constraint (the line search rejects any step that
leaves them), so the best iterate is an exactly feasible plan, and the multipliers at the
optimum say what each constraint costs in fuel.

Constraints c(x) >= 0 (MODEL.md section 6), x = interior times / T:

* field of view: limit - angle [deg] at each arc's two refined local maxima
  (:func:`glideslope_jax.arc_fov_humps`, differentiable by the envelope theorem) and at each
  interior firing point, so the maximum moving between a hump and an arc's end is no kink;
* minimum gap: (t_{m+1} - t_m - max(min_gap, GAP_FLOOR)) / T;
* largest impulse: max_dv - |dv_m| [m/s] (a constant where max_dv is infinite).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._fov import arc_fov_humps_hinted, norm3, point_angle
from ._jit import jit
from ._numerics import fsum, psum, sym_eig
from ._plan import (
    FOV_SAMPLES,
    Plan,
    arc_slots,
    evaluate_on_table,
    impulses_on_table,
    plan_table,
    raise_for,
    scenario_beta,
)
from ._profile import ProfileTable
from ._results import RESULTS
from ._scenario import Scenario, check_reachable, dynamics, line
from ._timing import check_times, ghost_mask

GAP_FLOOR = 0.01
"""Smallest gap between impulses the Newton stage plans [s] (or 1 % of an equal gap, if
smaller), whatever the scenario's min_gap: closer impulses are one impulse in practice, and
their arc's CW targeting is ill-conditioned."""


class NewtonConfig(NamedTuple):
    """Settings of the interior-point solver.

    Attributes:
        max_iter: static cap on Newton iterations (per start).
        line_search: static number of trial steps (1, 1/2, ..., 1/16, then coarser), evaluated at once.
        starts: static number of starts (see :func:`glideslope_jax.plan`).
        mu0: first barrier weight (relative to the start's fuel). tol: KKT residual at which
            a start stops (scaled: fuel relative to the start's, times relative to T).
        spread: log-normal spread of the random starts.
    """

    max_iter: int = 40
    line_search: int = 10
    starts: int = 8
    mu0: float = 1e-3
    tol: float = 1e-8
    spread: float = 0.3

    def static(self):
        return self.max_iter, self.line_search, self.starts

    def traced(self, dtype):
        return tuple(jnp.asarray(v, dtype) for v in (self.mu0, self.tol, self.spread))


class Multipliers(NamedTuple):
    """Lagrange multipliers at an optimum: the fuel each constraint costs.

    Attributes:
        fov: (N-1,) m/s per degree of field of view, per arc (its humps and its end point).
        gap: (N-1,) m/s per second of minimum gap, per gap.
        dv: (N,) m/s per m/s of impulse limit, per impulse.

    Each is d(optimal fuel) / d(bound) for that constraint alone (a tighter bound costs this
    much more fuel to first order); zero for an inactive constraint. ``fov`` has the sign of
    tightening the half-angle limit: relaxing the cone by 1 deg saves ``fov.sum()`` m/s.
    """

    fov: jnp.ndarray
    gap: jnp.ndarray
    dv: jnp.ndarray


class NewtonResult(NamedTuple):
    """Result of :func:`newton_times`.

    Attributes:
        plan: the returned plan (exactly evaluated); never worse than ``start_plan`` when the
            start was feasible.
        start_plan: the plan of the first start.
        params: (N-2,) interior times [s].
        improved: () bool, the solver found a feasible plan better than its start.
        converged: () bool, the winning start met the KKT tolerance.
        iterations: () Newton iterations of the winning start.
        kkt_residual: () scaled KKT residual there (stationarity and complementarity).
        multipliers: :class:`Multipliers` at the returned plan (NaN if the start won).
        active_fov, active_gap, active_dv: bool masks of the active constraints.
        result: () int32 code (``ok``; ``infeasible_constraints`` without a feasible start).
        duration_multipliers: (2,) m/s per s of the duration bounds (T_min, T_max) of a
            free-duration solve (:func:`newton_times` with ``duration_bounds``): raising
            T_min by 1 s costs ``[0]``, lowering T_max by 1 s costs ``[1]`` (objective units:
            fuel + time_weight * T); None for a fixed duration.
    """

    plan: Plan
    start_plan: Plan
    params: jnp.ndarray
    improved: jnp.ndarray
    converged: jnp.ndarray
    iterations: jnp.ndarray
    kkt_residual: jnp.ndarray
    multipliers: Multipliers
    active_fov: jnp.ndarray
    active_gap: jnp.ndarray
    active_dv: jnp.ndarray
    result: jnp.ndarray
    duration_multipliers: jnp.ndarray | None = None

    def __repr__(self):
        if isinstance(self.iterations, jax.core.Tracer) or np.ndim(self.iterations) != 0:
            return f"NewtonResult(<{np.shape(self.params)} interior times>)"
        m = self.multipliers
        lines = [repr(self.plan), f"  Newton: {self.stop_reason}"]
        if np.all(np.isfinite(np.asarray(m.fov))):
            lines.append("  what the constraints cost (Lagrange multipliers; d fuel / d bound):")
            lines.append(f"    field of view {float(np.sum(m.fov)):.6g} m/s per deg of half-angle (by arc: "
                         + " ".join(f"{v:.3g}" for v in np.asarray(m.fov)) + ")")  # fmt: skip
            lines.append(f"    minimum gap {float(np.sum(m.gap)):.6g} m/s per s (by gap: "
                         + " ".join(f"{v:.3g}" for v in np.asarray(m.gap)) + ")")  # fmt: skip
            lines.append(f"    impulse limit {float(np.sum(m.dv)):.6g} m/s per m/s")
            if self.duration_multipliers is not None:
                d = np.asarray(self.duration_multipliers)
                lines.append(f"    duration bounds {d[0]:.6g} (T_min), {d[1]:.6g} (T_max) m/s per s")
            act = [f"FOV arc {i}" for i in np.flatnonzero(self.active_fov)]
            act += [f"gap {i}" for i in np.flatnonzero(self.active_gap)]
            act += [f"impulse {i}" for i in np.flatnonzero(self.active_dv)]
            lines.append("    active: " + (", ".join(act) if act else "none"))
        return "\n".join(lines)

    __str__ = __repr__

    @property
    def stop_reason(self) -> str:
        """Why the solver stopped, in words (concrete results only)."""
        if bool(self.converged):
            return f"converged: KKT residual {float(self.kkt_residual):.1e} after {int(self.iterations)} Newton steps"
        if not bool(self.improved):
            return "no start improved on the given plan; the start was returned"
        return f"iteration cap or line search stall, KKT residual {float(self.kkt_residual):.1e}"


def time_constraints(scn: Scenario, times, table: ProfileTable, fov_samples: int, count=None):
    """Fuel and constraint values c >= 0 of firing times, in the solver's units (module
    docstring). Traceable; the impulses and the hump search are computed once.

    Args:
        scn: scenario. times: (N,) firing times [s]. table: the profile of times[-1].

    Returns:
        total dv [m/s], and (fov (3N-4,) [deg]: two humps per arc then the interior points,
        gap (N-1,) [fraction of T], dv (N,) [m/s]).

    ``count``: optional () traced number of impulses <= N (ghost slots at T, see
    :func:`glideslope_jax.evaluate_on_table`): a ghost's constraints are the constant 1.
    """
    return _time_constraints(scn, times, table, fov_samples, count)[:2]


def _time_constraints(scn, times, table, fov_samples, count=None, hint=None):
    """:func:`time_constraints`, and the fractions (N-1, 2) of each arc at its refined humps
    (:func:`glideslope_jax._fov.arc_fov_humps_hinted`); with ``hint`` (such fractions from a nearby
    point) the humps are polished from there instead of searched (trial points)."""
    N = times.shape[0]
    T = times[-1]
    pos, _, v_plus, dv, _ = impulses_on_table(scn, times, table, count)
    dv_norm = norm3(dv)
    arc = arc_slots(N, count)
    first = lambda v: tuple(arc(x[:-1]) for x in v)  # noqa: E731
    humps, frac = arc_fov_humps_hinted(
        dynamics(scn), arc(times[:-1]), arc(jnp.diff(times)), first(pos), first(v_plus), scn.axis, fov_samples,
        hint=hint,
    )  # fmt: skip
    knots = point_angle(tuple(x[1:-1] for x in pos), scn.axis)
    # An absent limit (inf) is a constant constraint, as an absent impulse limit below.
    lim = jnp.degrees(0.5 * scn.fov)
    has_fov = jnp.isfinite(lim)
    fov = jnp.where(has_fov, jnp.where(has_fov, lim, 0.0) - jnp.degrees(jnp.concatenate([humps.ravel(), knots])), 1.0)
    # Impulses closer than GAP_FLOOR are one impulse, and the CW targeting of so short an arc
    # loses digits (its chord is a difference of nearly equal positions): the solver keeps
    # them at least that far apart even without a minimum gap.
    arcs = N - 1 if count is None else count - 1
    floor = jnp.minimum(GAP_FLOOR, 0.01 * T / arcs)
    gap = (jnp.diff(times) - jnp.maximum(scn.min_gap, floor)) / T
    finite = jnp.isfinite(scn.max_dv)
    dv_c = jnp.where(finite, jnp.where(finite, scn.max_dv, 0.0) - dv_norm, 1.0)
    if count is not None:
        fov, gap, dv_c = (jnp.where(g, 1.0, c) for g, c in zip(ghost_constraints(N, count), (fov, gap, dv_c)))
    return fsum(dv_norm), (fov, gap, dv_c), frac


def ghost_constraints(N, count):
    """Masks (fov (3N-4,), gap (N-1,), dv (N,)) of the constraints that belong to no impulse
    or arc of a plan with ``count`` impulses in N slots (:func:`time_constraints`' layout)."""
    arc_ghost = jnp.arange(N - 1) >= count - 1
    # Interior points 1..N-2: point m is interior to the plan while m <= count - 2.
    knot_ghost = jnp.arange(1, N - 1) > count - 2
    fov = jnp.concatenate([jnp.repeat(arc_ghost, 2), knot_ghost])
    return fov, arc_ghost, ghost_mask(N, count)


class _State(NamedTuple):
    x: jnp.ndarray
    lam: jnp.ndarray
    mu: jnp.ndarray
    scale: jnp.ndarray
    inside: jnp.ndarray
    it: jnp.ndarray
    done: jnp.ndarray
    converged: jnp.ndarray
    best_x: jnp.ndarray
    best_f: jnp.ndarray
    best_c: jnp.ndarray
    best_lam: jnp.ndarray
    best_kkt: jnp.ndarray


def band_pattern(N):
    """Which interior times (N-2,) each constraint of :func:`time_constraints` depends on, as
    a static (5N-5, N-2) bool array: an arc's humps and its gap on the arc's two ends, a
    knot on its own time, an impulse on its two arcs' three times. Every row spans at most
    three consecutive times, so the Lagrangian's Hessian has bandwidth 2."""
    n, rows = N - 2, []
    for m in range(N - 1):  # humps: two per arc m, on t_m and t_{m+1}
        rows += [(m - 1, m)] * 2
    rows += [(m - 1,) for m in range(1, N - 1)]  # knots
    rows += [(m - 1, m) for m in range(N - 1)]  # gaps
    rows += [(m - 2, m - 1, m) for m in range(N)]  # impulses
    pat = np.zeros((len(rows), n), bool)
    for r, js in enumerate(rows):
        for j in js:
            if 0 <= j < n:
                pat[r, j] = True
    return pat


_COLORS = 5
"""Seed directions of the compressed Hessian: variable j gets seed j mod 5, so the five
columns a row of a bandwidth-2 Hessian touches have five different seeds."""


def lagrangian_derivs(fc, x, lam, pattern=None):
    """f, c, grad f, the Jacobian J (m, n) of c and the symmetric Hessian of the Lagrangian
    f - lam . c at x (forward over reverse), and fc's hint.

    ``pattern``: optional static (m, n) bool sparsity of J (:func:`band_pattern`) for a
    Lagrangian whose Hessian has bandwidth 2: then 5 seed directions serve any n (Curtis,
    Powell & Reid compression, each column read back from its own seed) instead of n.
    """
    n = x.shape[0]

    def lagrangian(y):
        f, c, hint = fc(y, None)
        return f - psum(lam * c), (f, c, hint)

    def outs(y):
        g, (f, c, hint) = jax.grad(lagrangian, has_aux=True)(y)
        return g, f, c, lax.stop_gradient(hint)

    if pattern is None or n <= _COLORS:
        prim, tang = jax.vmap(lambda v: jax.jvp(outs, (x,), (v,)))(jnp.eye(n, dtype=x.dtype))
        (_, f, c, hint), (H, df, Jt, _) = jax.tree_util.tree_map(lambda p: p[0], prim), tang
        return f, c, df, Jt.T, 0.5 * (H + H.T), hint
    color = np.arange(n) % _COLORS
    seeds = jnp.asarray(np.arange(_COLORS)[:, None] == color[None, :], x.dtype)
    prim, tang = jax.vmap(lambda v: jax.jvp(outs, (x,), (v,)))(seeds)
    (g, f, c, hint), (Hs, _, Js, _) = jax.tree_util.tree_map(lambda p: p[0], prim), tang
    # Column j of H (within the band) and of J (within the pattern) from seed j mod 5.
    band = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]) <= 2
    H = jnp.where(band, Hs[color].T, 0.0)
    J = jnp.where(pattern, Js[color].T, 0.0)
    # grad f from the reverse pass: grad L + J^T lam.
    return f, c, g + J.T @ lam, J, 0.5 * (H + H.T), hint


def _interior_point(fc, x0, m, max_iter, line_search, mu0, tol, fixed=None, pattern=None):
    """Primal-dual interior-point Newton on min f(x) s.t. c(x) >= 0, from a strictly feasible x0.

    ``fc(x, hint) -> (f, c, hint)`` with c of static size m; ``hint`` (None: a full
    evaluation) is what the full evaluation at the current iterate returns, for the cheaper
    evaluation of the trial steps (the field of view's humps polished from the current ones). Newton steps on grad f - J^T lam = 0,
    lam c = mu with the exact Hessian of the Lagrangian (made positive definite by its
    eigenvalues' magnitudes); the barrier merit f - mu sum log c picks the step by a
    vectorised backtracking search that also keeps c > 0; mu falls superlinearly once the
    barrier problem is solved to 10 mu (Fiacco-McCormick). mu and the tolerance are relative
    to f at the first strictly feasible iterate. A start outside the constraints is first
    brought inside by Gauss-Newton steps on the violations (phase 1: least squares of
    min(0, c - margin) over the same derivatives and trial steps); one that cannot be stops
    with best_f = inf. Traceable and vmappable. Only two copies of fc are traced (the
    Newton derivatives and the trial steps), which keeps the compile small.

    ``fixed``: optional (n,) bool, variables fc does not depend on (a ghost impulse's time):
    their block of the Newton systems is the identity and their step zero. ``pattern``: the
    static sparsity of c's Jacobian for the compressed Hessian (:func:`lagrangian_derivs`).

    Returns the final _State (best_* is the best iterate; best_kkt its scaled KKT residual).
    """
    dtype = x0.dtype
    # Trial steps 1, 1/2, ..., 1/16, then ever coarser (1/64, 1/256, 1/2048, ...): a short
    # search that still reaches the small steps an iterate near the boundary can need.
    k = np.arange(line_search)
    alphas = jnp.asarray(0.5 ** np.where(k < 5, k, 5 + (k - 5) * (k - 4) // 2 + (k - 5)), dtype)
    eps = jnp.finfo(dtype).eps
    inf = jnp.asarray(jnp.inf, dtype)
    margin = 1e-4

    def derivs(x, lam):
        return lagrangian_derivs(fc, x, lam, pattern)

    def errors(df, J, lam, c, scale):
        """The KKT residual and the barrier problem's error as a function of mu."""
        stat = jnp.max(jnp.abs(df - J.T @ lam)) / scale
        s_d = jnp.maximum(1.0, psum(jnp.abs(lam)) / (100.0 * m * scale))
        kkt = jnp.maximum(stat, jnp.max(lam * c) / scale)
        return kkt, lambda mu: jnp.maximum(stat / s_d, jnp.max(jnp.abs(lam * c - mu)) / scale)

    def merit(f, c, mu):
        ok = jnp.all(c > 0) & jnp.isfinite(f) & jnp.all(jnp.isfinite(c))
        return jnp.where(ok, f - mu * psum(jnp.log(jnp.where(c > 0, c, 1.0))), jnp.inf)

    def violation(c):
        # Phase 1's merit: squared shortfall below a small margin inside each constraint.
        return jnp.where(jnp.all(jnp.isfinite(c)), 0.5 * psum(jnp.minimum(c - margin, 0.0) ** 2), jnp.inf)

    def body(s: _State):
        f, c, df, J, H, hint = derivs(s.x, s.lam)
        feasible = jnp.all(c > 0) & jnp.isfinite(f) & jnp.all(jnp.isfinite(c))
        first = feasible & ~s.inside
        # The first point inside fixes the scale of mu and of the tolerance, and the first
        # multipliers.
        scale = jnp.where(first, jnp.where(feasible & (jnp.abs(f) > 0), jnp.abs(f), 1.0), s.scale)
        mu = jnp.where(first, mu0 * scale, s.mu)
        lam = jnp.where(first, mu / jnp.where(c > 0, c, 1.0), s.lam)
        mu_min = 0.1 * tol * scale
        kkt, e_of = errors(df, J, lam, c, scale)
        e_mu = e_of(mu)
        for _ in range(3):
            shrink = (e_mu <= 10 * mu / scale) & (mu > mu_min)
            mu = jnp.where(shrink, jnp.maximum(mu_min, jnp.minimum(0.2 * mu, mu**1.5 / jnp.sqrt(scale))), mu)
            e_mu = jnp.where(shrink, e_of(mu), e_mu)
        conv = (kkt <= tol) & (mu <= mu_min) & feasible
        # The current point, judged with its own derivatives (a converged one wins ties).
        better = feasible & ((f < s.best_f) | (conv & (f <= s.best_f + tol * scale)))
        best = [
            jnp.where(better, a, b)
            for a, b in ((s.x, s.best_x), (f, s.best_f), (c, s.best_c), (lam, s.best_lam), (kkt, s.best_kkt))
        ]
        sig = lam / c
        M = H + J.T @ (sig[:, None] * J)
        # Phase 1 (outside): a Gauss-Newton step on the violated constraints.
        r1 = jnp.where(jnp.isfinite(c), jnp.minimum(c - margin, 0.0), 0.0)
        J1 = jnp.where(jnp.isfinite(J) & (r1 < 0)[:, None], J, 0.0)
        G = J1.T @ J1
        if fixed is not None:
            M, G = M + jnp.diag(fixed.astype(dtype)), G + jnp.diag(fixed.astype(dtype))
        # Both systems through one eigen-decomposition call (pure jnp: see sym_eig).
        (w, w1), (V, V1) = jax.vmap(sym_eig)(jnp.stack([M, G]))
        w = jnp.maximum(jnp.abs(w), 1e-10 * jnp.maximum(jnp.max(jnp.abs(w)), 1.0))
        grad_phi = df - mu * (J.T @ (1.0 / c))
        dx = -(V @ ((V.T @ grad_phi) / w))
        # G is positive semidefinite: a ridge of 1e-10 of its largest diagonal entry (of the
        # free variables: the fixed ones' identity block is not part of the problem's scale).
        g_diag = jnp.diag(G) if fixed is None else jnp.where(fixed, 0.0, jnp.diag(G))
        w1 = w1 + 1e-10 * jnp.maximum(jnp.max(g_diag), 1e-300)
        dx1 = -(V1 @ ((V1.T @ (J1.T @ r1)) / w1))
        dx = jnp.where(feasible, dx, jnp.where(jnp.all(jnp.isfinite(dx1)), dx1, 0.0))
        if fixed is not None:
            dx = jnp.where(fixed, 0.0, dx)
        dlam = mu / c - lam - sig * (J @ dx)
        # The trial steps at once (one vmapped evaluation); the longest that passes Armijo.
        # Trial points polish the current humps instead of searching (a third of the cost);
        # the accepted point is judged with the full search at the next iteration.
        fs, cs, _ = jax.vmap(lambda a: fc(s.x + a * dx, hint))(alphas)
        phis = jax.vmap(lambda f_, c_: merit(f_, c_, mu))(fs, cs)
        phi0 = merit(f, c, mu)
        ok = phis <= phi0 + 1e-4 * alphas * (grad_phi @ dx) + 10 * eps * jnp.abs(phi0)
        k = jnp.argmax(ok)
        # Phase 1 takes the longest step that reduces the violation (or gets inside).
        vs = jax.vmap(violation)(cs)
        in_trial = jax.vmap(lambda f_, c_: jnp.all(c_ > 0) & jnp.isfinite(f_) & jnp.all(jnp.isfinite(c_)))(fs, cs)
        ok = jnp.where(feasible, ok, (vs < violation(c)) | in_trial)
        k = jnp.argmax(ok)
        found = ok[k] & ~conv
        x_new = jnp.where(found, s.x + alphas[k] * dx, s.x)
        c_new = jnp.where(found, cs[k], c)
        # Fraction to the boundary for the multipliers, then IPOPT's safeguard around mu/c.
        neg = dlam < 0
        a_lam = jnp.minimum(1.0, jnp.min(jnp.where(neg, -0.995 * lam / jnp.where(neg, dlam, -1.0), 1.0)))
        c_pos = jnp.where(c_new > 0, c_new, 1.0)
        lam_new = jnp.clip(lam + a_lam * dlam, mu / (1e10 * c_pos), 1e10 * mu / c_pos)
        lam_new = jnp.where(found & feasible, lam_new, lam)
        # The accepted point becomes the best only once the next iteration has judged it
        # with the full field-of-view search (a trial's humps were only polished).
        done = conv | ~found | (s.it + 1 >= max_iter)
        return _State(x_new, lam_new, mu, scale, s.inside | feasible, s.it + 1, done, conv, *best)

    # Every field of the start state derives from x0: under vmap the whole carry is then
    # batched from the start, and the while loop's batching rule traces its (large) body
    # once instead of once per field it would promote.
    zero = 0.0 * x0[0]
    lam0 = jnp.zeros(m, dtype) + zero
    no = zero != 0
    inf0 = inf + zero
    s0 = _State(x0, lam0, zero, zero + 1, no, zero.astype(jnp.int32), no, no, x0, inf0, lam0, lam0, inf0)
    return lax.while_loop(lambda s: ~s.done, body, s0)


def _newton_core(
    scn, table, starts_times, N, cfg_static, cfg_traced, fov_samples, c_shift=None, start_plan=None, count=None,
    free=None,
):  # fmt: skip
    """Traceable: the interior-point solver from each row of ``starts_times`` (K, N) [s]
    (vmapped), the best exactly feasible result. Row 0 is the start the result is judged
    against; ``start_plan`` is its exact Plan if the caller has it (else it is evaluated
    here). ``c_shift`` (m,) tightens each constraint by that much (sensitivity tests).
    ``count``: optional () traced number of impulses <= N (ghost slots at T, see
    :func:`glideslope_jax.evaluate_on_table`); the ghosts' times are held fixed.

    ``free``: optional (T_min, T_max, time_weight), traced: T is a variable too (each start's
    own last time is its start), the objective fuel + time_weight * T, T_min <= T <= T_max
    two more constraints; each trial builds its own profile table (beta by the root's
    implicit derivative), so this is for single scenarios, not batches."""
    max_iter, line_search, _ = cfg_static
    mu0, tol, _ = cfg_traced
    T_ref = scn.duration
    m_fov = 3 * N - 4
    m = m_fov + 2 * N - 1 + (2 if free is not None else 0)
    ghost_t = None if count is None else jnp.arange(N) >= count - 1
    if free is not None and count is not None:
        raise ValueError("a free duration with ghost slots is not supported")

    def duration(x):
        return T_ref if free is None else x[-1] * T_ref

    def times_of(x):
        T = duration(x)
        inner = x if free is None else x[:-1]
        t = jnp.concatenate([jnp.zeros(1, x.dtype), inner * T, T[None]])
        return t if count is None else jnp.where(ghost_t, T, t)

    def table_of(T):
        return table if free is None else plan_table(scn, scenario_beta(scn, T), T)

    def fc(x, hint):
        T = duration(x)
        f, c, frac = _time_constraints(scn, times_of(x), table_of(T), fov_samples, count, hint)
        c = jnp.concatenate(c)
        if free is not None:
            lo, hi, w = free
            f = f + w * T
            c = jnp.concatenate([c, jnp.stack([T - lo, hi - T]) / T_ref])
        if c_shift is not None:
            c = c - c_shift
        return f, c, frac

    if free is None:
        x0s = starts_times[:, 1:-1] / T_ref
    else:
        x0s = jnp.concatenate([starts_times[:, 1:-1] / starts_times[:, -1:], starts_times[:, -1:] / T_ref], axis=1)
    fixed = None if count is None else ghost_t[1:-1]
    # The time constraints' Hessian is banded: five seed directions instead of N - 2 (the
    # duration couples every time, so a free duration keeps the dense form).
    pattern = band_pattern(N) if free is None else None
    runs = jax.vmap(lambda x0: _interior_point(fc, x0, m, max_iter, line_search, mu0, tol, fixed, pattern))(x0s)
    k = jnp.argmin(runs.best_f)
    found = jnp.isfinite(runs.best_f[k])
    # The winner (and the start, unless given), evaluated exactly: default sampling, the
    # beta root checked; compact, since it runs once.
    win = jnp.where(found, times_of(runs.best_x[k]), starts_times[0])

    def exact_one(t):
        tab = table_of(t[-1])
        return evaluate_on_table(scn, t, tab, True, FOV_SAMPLES, compact=True, count=count)[0]

    exact = jax.vmap(exact_one)
    if start_plan is None:
        both = exact(jnp.stack([starts_times[0], win]))
        start_plan = jax.tree_util.tree_map(lambda x: x[0], both)
        plan = jax.tree_util.tree_map(lambda x: x[1], both)
    else:
        plan = jax.tree_util.tree_map(lambda x: x[0], exact(win[None]))
    w = 0.0 if free is None else free[2]
    start_fuel = jnp.where(start_plan.feasible, start_plan.total_dv + w * start_plan.times[-1], jnp.inf)
    improved = found & plan.feasible & (plan.total_dv + w * plan.times[-1] < start_fuel)
    keep_start = ~improved & start_plan.feasible
    plan = jax.tree_util.tree_map(lambda a, b: jnp.where(keep_start, a, b), start_plan, plan)
    lam, c = runs.best_lam[k], runs.best_c[k]
    T_win = T_ref if free is None else plan.times[-1]
    if free is not None:
        lam_T, lam, c = lam[-2:], lam[:-2], c[:-2]
    if count is not None:
        # A ghost's constant constraint keeps a multiplier of about mu: it costs nothing.
        ghost_c = jnp.concatenate(ghost_constraints(N, count))
        lam, c = jnp.where(ghost_c, 0.0, lam), jnp.where(ghost_c, 1.0, c)
    lf, lg, ld = lam[:m_fov], lam[m_fov : m_fov + N - 1], lam[m_fov + N - 1 :]
    zero1 = jnp.zeros(1, lam.dtype)
    # Per arc: its two humps and its end point (the last arc ends at rT, a constant).
    fov = lf[0 : 2 * (N - 1) : 2] + lf[1 : 2 * (N - 1) : 2] + jnp.concatenate([lf[2 * (N - 1) :], zero1])
    nan = jnp.where(keep_start | ~found, jnp.nan, 1.0)
    mult = Multipliers(fov * nan, lg / T_win * nan, ld * nan)
    # Active: the multiplier outweighs the slack (at a KKT point lam c = mu, so the two
    # split at sqrt(mu); a constant constraint has no multiplier to speak of).
    act = (lam > c) & ~keep_start & found
    af, ag, ad = act[:m_fov], act[m_fov : m_fov + N - 1], act[m_fov + N - 1 :]
    af = af[0 : 2 * (N - 1) : 2] | af[1 : 2 * (N - 1) : 2] | jnp.concatenate([af[2 * (N - 1) :], zero1 > 0])
    ok = plan.result == RESULTS.ok
    code = jnp.where(
        ok, RESULTS.ok, jnp.where(start_plan.result == RESULTS.ok, RESULTS.infeasible_constraints, start_plan.result)
    )
    return NewtonResult(
        plan, start_plan, plan.times[1:-1], improved, runs.converged[k] & improved, runs.it[k],
        runs.best_kkt[k], mult, af, ag, ad, code.astype(jnp.int32), None if free is None else lam_T / T_ref * nan,
    )  # fmt: skip


@functools.partial(jit, static_argnums=(3, 4, 6))
def _newton_jit(scn, beta, starts_times, N, cfg_static, cfg_traced, fov_samples, c_shift, free=None):
    table = plan_table(scn, beta, scn.duration)
    return _newton_core(scn, table, starts_times, N, cfg_static, cfg_traced, fov_samples, c_shift, free=free)


def newton_times(
    scn: Scenario,
    times0,
    *,
    more_starts=None,
    config: NewtonConfig | None = None,
    fov_samples: int = FOV_SAMPLES,
    duration_bounds=None,
    time_weight: float = 0.0,
    throw: bool = True,
) -> NewtonResult:
    """Optimise the interior firing times by interior-point Newton steps (exact Hessian).

    Minimises the fuel over the N - 2 interior times at fixed T under the field-of-view,
    minimum-gap and impulse constraints (module docstring), from ``times0`` and any
    ``more_starts`` at once (vmap); returns the best exactly feasible plan, never worse than
    ``times0``, with the Lagrange multipliers of every constraint.

    Args:
        scn: scenario. times0: (N,) start times [s], 0 first, scn.duration last; it should
            meet every constraint strictly (starts that do not are skipped).
        more_starts: optional (K, N) further start times [s].
        config: :class:`NewtonConfig`. fov_samples: static samples per arc in the search.
        duration_bounds: optional (T_min, T_max) [s]: the duration is a variable too (each
            start's last time is where it starts; traced, so new bounds do not recompile),
            and the objective is fuel + ``time_weight`` * T [m/s; time_weight in m/s per s].
            The returned plan's last time is its duration; ``duration_multipliers`` says
            what each bound costs. beta follows T through the root's implicit derivative.

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach, logmap_times
    >>> scn = paper_approach()
    >>> r = newton_times(scn, logmap_times(scn.duration, 6, 8.6, 1.3))
    >>> round(float(r.plan.total_dv), 4), bool(r.converged)
    (17.6164, True)
    """
    cfg = NewtonConfig() if config is None else config
    times0 = jnp.asarray(times0, jnp.result_type(float))
    N = int(times0.shape[0])
    if throw:
        check_times(times0, "times0", min_count=3)
    starts = times0[None]
    if more_starts is not None:
        starts = jnp.concatenate([starts, jnp.asarray(more_starts, times0.dtype).reshape(-1, N)])
    if throw and not np.all(np.diff(np.asarray(starts), axis=1) > 0):
        raise ValueError("times0: must be strictly increasing")
    free, extra = None, 0
    if duration_bounds is not None:
        free = _duration_bounds(scn, starts, duration_bounds, time_weight, times0.dtype, throw)
        extra = 2
    beta = scenario_beta(scn)
    res = _newton_jit(
        scn, beta, starts, N, cfg.static(), cfg.traced(times0.dtype), fov_samples,
        jnp.zeros(5 * N - 5 + extra, times0.dtype), free,
    )  # fmt: skip
    if throw:
        raise_for(res.result)
    return res


def _duration_bounds(scn, starts, bounds, time_weight, dtype, throw):
    """(T_min, T_max, time_weight) as traced arrays, checked: 0 < T_min < T_max, both
    reachable by the profile (:func:`check_reachable`), every start's duration inside."""
    try:
        lo, hi = (float(v) for v in bounds)
        w = float(time_weight)
    except (TypeError, ValueError):
        raise ValueError(f"duration_bounds: need two numbers (T_min, T_max) [s], got {bounds!r}") from None
    if throw:
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            raise ValueError(f"duration_bounds: need 0 < T_min < T_max, finite, got ({lo}, {hi})")
        if not np.isfinite(w):
            raise ValueError(f"time_weight: must be finite, got {w}")
        rho_T, rd0, rdT = (float(v) for v in line(scn)[1:])
        for name, T in (("T_min", lo), ("T_max", hi)):
            try:
                check_reachable(T, rd0, rdT, rho_T)
            except ValueError as err:
                raise ValueError(f"duration_bounds: {name} = {T:.6g} s: {err}") from None
        T0 = np.asarray(starts)[:, -1]
        if not np.all((T0 > lo) & (T0 < hi)):
            raise ValueError(
                f"duration_bounds: every start's duration (its last time) must lie strictly inside ({lo}, {hi})"
            )
    return tuple(jnp.asarray(v, dtype) for v in (lo, hi, w))
