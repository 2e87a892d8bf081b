"""Truth dynamics for closed-loop simulation: exact Keplerian relative motion, or CW.

The guidance law plans with the Clohessy-Wiltshire model (MODEL.md section 1); a simulation
that also *propagates* with CW can never show the model's own error. The nonlinear truth here
is the exact motion of two point masses about a point-mass Earth, the target on a circular
orbit, written in the target's rotating LVLH frame of MODEL.md (x along-track, z toward the
Earth's centre, y = z cross x) and integrated by fixed-step RK4.

Derivation (all vectors in LVLH components). The target sits at radius R on a circular orbit,
so the Earth's centre is at (0, 0, R) as seen from the target and the chaser, at relative
position rho = (x, y, z), is at r_c = (x, y, z - R) from the Earth's centre; the target itself
is at r_t = (0, 0, -R). The orbit normal is r_t x v_t / |..| = (-z_hat) x x_hat = -y_hat, so
the frame turns at the constant omega = (0, -n, 0). In a frame turning at constant omega,

    rho'' = -2 omega x rho' - omega x (omega x rho) + g(r_c) - g(r_t),   g(r) = -mu r / |r|^3,

which with omega = (0, -n, 0) and mu = n^2 R^3 is :func:`relative_acceleration`. Expanding
|r_c|^-3 = R^-3 (1 + 3 z / R + ...) gives back x'' = 2 n z', y'' = -n^2 y,
z'' = -2 n x' + 3 n^2 z, the CW equations (tests/test_closedloop.py checks the Jacobian).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from ._cw import MU_EARTH, cw_position, cw_propagate
from ._jit import jit
from ._timing import _traced

TRUTH_MODELS = ("nonlinear", "cw")
"""Names accepted by ``truth=``: exact two-body relative motion (RK4), or the planner's closed-form
linear model (CW; Yamanaka-Ankersen for an eccentric target)."""


def orbit_radius(n, mu=MU_EARTH):
    """Radius of the circular orbit with mean motion n, Kepler's third law R = (mu / n^2)^(1/3) [m].

    Args:
        n: () mean motion [rad/s]. mu: () gravitational parameter [m^3/s^2].

    >>> import jax
    >>> jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import mean_motion
    >>> round(float(orbit_radius(mean_motion(400e3))))
    6778137
    """
    return (mu / jnp.asarray(n) ** 2) ** (1.0 / 3.0)


def inverse_cube_ratio_minus_one(q):
    """(1 + q)^(-3/2) - 1, without cancellation for small q and without log/exp.

    With q = |r_c|^2 / R^2 - 1 this is (R / |r_c|)^3 - 1: the chaser's gravity relative to the
    target's is of order 1e-3 for kilometre offsets, and forming the two 8.7 m/s^2 terms and
    subtracting would throw away three of its digits. With s = sqrt(1 + q),
    s - 1 = q / (1 + s) exactly, so (1 + q)^(3/2) - 1 = q [1 + (1 + q) / (1 + s)] and
    (1 + q)^(-3/2) - 1 = -that / (1 + q)^(3/2). One square root and divisions: the RK4
    inner loop of a Monte Carlo is bound by this function, and log1p/expm1 cost several
    times as much.

    Args:
        q: (...) > -1.

    >>> import jax
    >>> jax.config.update("jax_enable_x64", True)
    >>> round(float(inverse_cube_ratio_minus_one(1e-12)) / -1.5e-12, 9)  # -3/2 q to first order
    1.0
    """
    s = jnp.sqrt(1.0 + q)
    p = (1.0 + q) * s
    return -q * (1.0 + (1.0 + q) / (1.0 + s)) / p


def relative_acceleration(r, v, n, radius):
    """Exact relative acceleration of a chaser about a target on a circular Keplerian orbit.

    rho'' = -2 omega x rho' - omega x (omega x rho) - mu r_c / |r_c|^3 + mu r_t / R^3 with
    omega = (0, -n, 0), r_c = (x, y, z - R), r_t = (0, 0, -R), mu = n^2 R^3 (see the module
    docstring for the frame). Written as

        a_x =  2 n v_z + n^2 x - n^2 (1 + k) x
        a_y =          -       n^2 (1 + k) y
        a_z = -2 n v_x + n^2 z - n^2 (1 + k) z + n^2 R k,    k = (R / |r_c|)^3 - 1,

    so that the target's own gravity cancels analytically and the acceleration at rho = 0,
    v = 0 is exactly zero.

    Args:
        r: (..., 3) position relative to the target [m]. v: (..., 3) velocity [m/s].
        n: () target's mean motion [rad/s]. radius: () target's orbit radius R [m].

    Returns:
        (..., 3) acceleration [m/s^2].
    """
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    # |r_c|^2 / R^2 - 1 = (x^2 + y^2 + z^2 - 2 R z) / R^2, exact for small offsets.
    q = (x * x + y * y + z * z - 2.0 * radius * z) / (radius * radius)
    k = inverse_cube_ratio_minus_one(q)
    n2 = n * n
    ax = 2.0 * n * v[..., 2] - n2 * k * x
    ay = -n2 * (1.0 + k) * y
    az = -2.0 * n * v[..., 0] - n2 * k * z + n2 * radius * k
    return jnp.stack([ax, ay, az], axis=-1)


def eccentric_relative_acceleration(r, v, rates):
    """Exact relative acceleration of a chaser about a target on an eccentric Keplerian orbit.

    As :func:`relative_acceleration` in a frame whose rate w = theta-dot about -y changes:
    with w' = theta-ddot, m = mu / R^3 and R the target's radius at that moment,

        a_x =  2 w v_z + w^2 x + w' z - m (1 + k) x
        a_y =                          - m (1 + k) y
        a_z = -2 w v_x + w^2 z - w' x - m (1 + k) z + m R k,    k = (R / |r_c|)^3 - 1

    (the Euler term -w' x rho added to the circular case's; for e = 0, w = n, w' = 0 and
    m = n^2, it is :func:`relative_acceleration`).

    Args:
        r: (..., 3) position relative to the target [m]. v: (..., 3) velocity [m/s].
        rates: (w, w', m, R) of :meth:`glideslope_jax.TargetOrbit.rates` at that time.

    Returns:
        (..., 3) acceleration [m/s^2].
    """
    w, wd, m, radius = rates
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    q = (x * x + y * y + z * z - 2.0 * radius * z) / (radius * radius)
    k = inverse_cube_ratio_minus_one(q)
    w2 = w * w
    ax = 2.0 * w * v[..., 2] + (w2 - m * (1.0 + k)) * x + wd * z
    ay = -m * (1.0 + k) * y
    az = -2.0 * w * v[..., 0] + (w2 - m * (1.0 + k)) * z - wd * x + m * radius * k
    return jnp.stack([ax, ay, az], axis=-1)


def _eccentric_rk4_step(state, t, h, orbit):
    """One RK4 step of :func:`eccentric_relative_acceleration` from time t [s]."""

    def f(s, tt):
        acc = eccentric_relative_acceleration(s[..., :3], s[..., 3:], orbit.rates(tt))
        return jnp.concatenate([s[..., 3:], acc], axis=-1)

    k1 = f(state, t)
    k2 = f(state + 0.5 * h * k1, t + 0.5 * h)
    k3 = f(state + 0.5 * h * k2, t + 0.5 * h)
    k4 = f(state + h * k3, t + h)
    return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step(state, h, n, radius):
    """One classical fourth-order Runge-Kutta step of :func:`relative_acceleration`.

    Args:
        state: (..., 6) [x y z vx vy vz] [m, m/s]. h: () step [s].

    Returns:
        (..., 6) the state after h.
    """

    def f(s):
        return jnp.concatenate([s[..., 3:], relative_acceleration(s[..., :3], s[..., 3:], n, radius)], axis=-1)

    k1 = f(state)
    k2 = f(state + 0.5 * h * k1)
    k3 = f(state + 0.5 * h * k2)
    k4 = f(state + h * k3)
    return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def truth_arc(n, dt, r0, v0, *, truth="nonlinear", steps=512, samples=32, radius=None, orbit=None, t0=0.0):
    """Coast one arc with the truth model, sampling the position along it.

    Args:
        n: () mean motion [rad/s]. dt: () arc duration [s].
        r0: (3,) position [m] and v0: (3,) velocity [m/s] at the arc's start (after a burn).
        truth: static, "nonlinear" (RK4 of :func:`relative_acceleration`) or "cw" (the
            planner's linear model: CW, or Yamanaka-Ankersen with ``orbit``).
        steps: static RK4 steps on the arc (nonlinear only); must be a multiple of samples.
        samples: static number of equal sub-intervals at whose ends the position is sampled.
        radius: () orbit radius R [m]; default :func:`orbit_radius` of n (nonlinear only).
        orbit: an eccentric target's :class:`glideslope_jax.TargetOrbit` (then n and radius
            are unused, and the nonlinear truth is :func:`eccentric_relative_acceleration`).
        t0: () the arc's start time [s] (with ``orbit``: where the target is on its orbit).

    Returns:
        r (3,) [m] and v (3,) [m/s] at the arc's end, and (samples + 1, 3) positions at
        t = j dt / samples, j = 0..samples [m] (the first is r0).
    """
    _check_truth(truth)
    if truth == "cw":
        if orbit is None:
            positions = lambda tau: cw_position(n, tau, r0[None, :], v0[None, :])  # noqa: E731
            r1, v1 = cw_propagate(n, dt, r0, v0)
        else:
            from ._ya import YA

            positions = lambda tau: YA(orbit).state(t0, tau, r0[None, :], v0[None, :])[0]  # noqa: E731
            r1, v1 = YA(orbit).state(t0, dt, r0, v0)
        frac = jnp.linspace(0.0, 1.0, samples + 1, dtype=jnp.result_type(dt, r0))
        return r1, v1, positions(dt * frac).at[0].set(r0)
    if steps % samples:
        raise ValueError(f"steps: {steps} RK4 steps per arc must be a multiple of samples = {samples}")
    per = steps // samples
    h = dt / steps
    if orbit is None:
        radius = orbit_radius(n) if radius is None else radius
        advance = lambda s, t: rk4_step(s, h, n, radius)  # noqa: E731
    else:
        # The frame's rate follows the target along its orbit: each step starts at its time.
        advance = lambda s, t: _eccentric_rk4_step(s, t, h, orbit)  # noqa: E731

    def step(carry, _):
        s, i = carry
        return (advance(s, t0 + i * h), i + 1), None

    def chunk(carry, _):
        # Unrolled: a handful of RK4 steps between samples is cheaper inline than as a loop.
        carry, _ = lax.scan(step, carry, None, length=per, unroll=min(per, 8))
        return carry, carry[0][:3]

    init = (jnp.concatenate([r0, v0]), jnp.zeros((), jnp.result_type(dt)))
    (s_end, _), pos = lax.scan(chunk, init, None, length=samples)
    return s_end[:3], s_end[3:], jnp.concatenate([r0[None], pos])


def propagate_truth(n, t, r0, v0, *, truth="nonlinear", steps=512, radius=None, orbit=None, t0=0.0):
    """Coast a relative state for time t with the truth model.

    Args:
        n: () mean motion [rad/s]. t: () duration [s], >= 0.
        r0: (3,) position [m]. v0: (3,) velocity [m/s].
        truth: static, "nonlinear" (exact two-body relative motion, fixed-step RK4) or "cw".
        steps: static number of RK4 steps (nonlinear only).
        radius: () target's orbit radius [m]; default from n by Kepler's third law.
        orbit: an eccentric target's :class:`glideslope_jax.TargetOrbit` (n, radius unused).
        t0: () start time [s] (with ``orbit``).

    Returns:
        r (3,) [m], v (3,) [m/s] at time t.

    >>> import jax
    >>> jax.config.update("jax_enable_x64", True)
    >>> import jax.numpy as jnp
    >>> from glideslope_jax import mean_motion
    >>> r, v = propagate_truth(mean_motion(400e3), 100.0, jnp.array([1000.0, 0, 0]), jnp.zeros(3))
    >>> round(float(r[2]), 6)  # a V-bar point is off the circular orbit and rises (z < 0)
    -0.001415
    """
    r0, v0 = jnp.asarray(r0), jnp.asarray(v0)
    run = _propagate if _traced(n, t, r0, v0, radius, orbit, t0) else _propagate_jit
    return run(n, t, r0, v0, radius, orbit, t0=t0, truth=truth, steps=steps)


def _propagate(n, t, r0, v0, radius, orbit, *, t0, truth, steps):
    r, v, _ = truth_arc(n, t, r0, v0, truth=truth, steps=steps, samples=1, radius=radius, orbit=orbit, t0=t0)
    return r, v


# On concrete values one program (inside a trace, inline, as profile_table): run eagerly, its
# RK4 loops were each compiled on first use with XLA's default options (12 s of compile for
# an eccentric truth's four calls in tests/test_eccentric.py).
_propagate_jit = jit(_propagate, fast_compile=True, static_argnames=("truth", "steps"), cache_key=())


def _check_truth(truth):
    if truth not in TRUTH_MODELS:
        raise ValueError(f"truth: must be one of {TRUTH_MODELS}, got {truth!r}")
