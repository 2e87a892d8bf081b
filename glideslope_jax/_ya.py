"""Yamanaka-Ankersen (2002) relative motion about an eccentric target orbit.

The state is MODEL.md's LVLH one, [x y z vx vy vz]: x along-track (V-bar), y opposite the
orbit normal (H-bar), z toward the Earth (R-bar), velocities relative to the rotating frame.
With the target's true anomaly theta as the independent variable and the transformed
coordinates x~ = rho x (rho = 1 + e cos theta; ' = d/d theta), the linearised motion obeys
the Tschauner-Hempel equations

    x~'' = 2 z~',    y~'' = -y~,    z~'' = 3 z~ / rho - 2 x~',

whose fundamental matrix Yamanaka & Ankersen give in closed form (their eqs. 82-84, with the
integral J = k^2 (t - t0), k^2 = sqrt(mu / p^3)). Here: the in-plane fundamental matrix and
its inverse, the transformation to and from physical coordinates, and the 6x6 state transition matrix.
For e = 0 it is the CW matrix of :func:`glideslope_jax.cw_stm` (tests/test_ya.py).

:class:`YA` puts this motion, about a :class:`glideslope_jax.TargetOrbit` (:mod:`._orbit`),
behind the evaluation kernel's dynamics seam (the methods of :class:`glideslope_jax.CW`), so
that ``evaluate``, the solvers, batches and the Monte Carlo plan on an eccentric target
unchanged.
The true anomaly from time (the Kepler solve) is in :mod:`._kepler`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ._cw import MU_EARTH, sincos
from ._kepler import true_anomaly
from ._numerics import fbroadcast, last_axis
from ._orbit import TargetOrbit, _k2


def _fundamental_rows(trig, J, e):
    # YA eq. 83, entry by entry (rows of arrays), shared by the matrix and the kernel's
    # component-wise propagation; trig = sincos(theta).
    # One polynomial sin and cos of theta (sincos), the double angle from them: with XLA's own
    # cos and sin here (differentiated twice by the Newton stage) the eccentric planner took
    # about twice as long to trace and compile (commit 8ae66bb); callers share it.
    sn, cs = trig
    rho = 1.0 + e * cs
    s, c = rho * sn, rho * cs
    sp = cs + e * ((cs - sn) * (cs + sn))
    cp = -(sn + e * (2.0 * sn * cs))
    one, zero = jnp.ones_like(rho), jnp.zeros_like(rho)
    return [
        [one, -c * (1 + 1 / rho), s * (1 + 1 / rho), 3 * rho**2 * J],
        [zero, s, c, 2 - 3 * e * s * J],
        [zero, 2 * s, 2 * c - e, 3 * (1 - 2 * e * s * J)],
        [zero, sp, cp, -3 * e * (sp * J + s / rho**2)],
    ]


def _fundamental_inverse_rows(trig, e):
    # YA eq. 84 without its factor 1 / (1 - e^2); trig = sincos(theta).
    sn, cs = trig
    rho = 1.0 + e * cs
    s, c = rho * sn, rho * cs
    zero = jnp.zeros_like(rho)
    return [
        [1.0 - e * e + zero, 3 * e * s * (1 / rho + 1 / rho**2), -e * s * (1 + 1 / rho), -e * c + 2],
        [zero, -3 * s * (1 / rho + e * e / rho**2), s * (1 + 1 / rho), c - 2 * e],
        [zero, -3 * (c / rho + e), c * (1 + 1 / rho) + e, -s],
        [zero, 3 * rho + e * e - 1, -(rho**2), e * s],
    ]


def _stack_rows(rows):
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def ya_fundamental(theta, J, e):
    """In-plane fundamental matrix of the Tschauner-Hempel equations (YA eq. 83).

    Args:
        theta: (...) true anomaly [rad]. J: (...) k^2 (t - t0) [rad]. e: () eccentricity.

    Returns:
        (..., 4, 4) for the transformed state [x~, z~, x~', z~'].
    """
    return _stack_rows(_fundamental_rows(sincos(theta), J, e))


def ya_fundamental_inverse(theta, e):
    """Inverse of :func:`ya_fundamental` at J = 0, in closed form (YA eq. 84).

    Args:
        theta: (...) true anomaly [rad]. e: () eccentricity.
    """
    return _stack_rows(_fundamental_inverse_rows(sincos(theta), e)) / (1.0 - e * e)


def _to_tilde(theta, e, k2):
    """(6, 6) T with [x~ z~ x~' z~' y~ y~'] = T [x y z vx vy vz] at true anomaly theta."""
    rho = 1.0 + e * jnp.cos(theta)
    es = -e * jnp.sin(theta)
    w = 1.0 / (k2 * rho)
    z = jnp.zeros_like(rho)
    rows = [
        [rho, z, z, z, z, z],
        [z, z, rho, z, z, z],
        [es, z, z, w, z, z],
        [z, z, es, z, z, w],
        [z, rho, z, z, z, z],
        [z, es, z, z, w, z],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _from_tilde(theta, e, k2):
    """(6, 6) inverse of :func:`_to_tilde`: x = x~ / rho, vx = k^2 (rho x~' + e sin(theta) x~)."""
    rho = 1.0 + e * jnp.cos(theta)
    es = k2 * e * jnp.sin(theta)
    kr = k2 * rho
    z = jnp.zeros_like(rho)
    rows = [
        [1 / rho, z, z, z, z, z],
        [z, z, z, z, 1 / rho, z],
        [z, 1 / rho, z, z, z, z],
        [es, z, kr, z, z, z],
        [z, z, z, z, es, kr],
        [z, es, z, kr, z, z],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def ya_stm(t0, t1, e, a, theta0, mu=MU_EARTH):
    """Yamanaka-Ankersen state transition matrix from t0 to t1 in MODEL.md's LVLH frame.

    Args:
        t0, t1: () times since t = 0 [s]. e: () eccentricity (0 <= e < 1). a: () semi-major
            axis [m]. theta0: () true anomaly of the target at t = 0 [rad].
        mu: gravitational parameter [m^3/s^2].

    Returns:
        (6, 6) Phi with [x y z vx vy vz](t1) = Phi [x y z vx vy vz](t0).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import cw_stm, mean_motion
    >>> from glideslope_jax._cw import R_EARTH
    >>> import numpy as np
    >>> P = ya_stm(0.0, 1000.0, 0.0, R_EARTH + 400e3, 0.3)
    >>> bool(np.allclose(P, cw_stm(mean_motion(400e3), 1000.0), rtol=1e-12, atol=1e-12))
    True
    """
    k2 = _k2(e, a, mu)
    th0 = true_anomaly(t0, e, a, theta0, mu)
    th1 = true_anomaly(t1, e, a, theta0, mu)
    inplane = ya_fundamental(th1, k2 * (t1 - t0), e) @ ya_fundamental_inverse(th0, e)
    d = th1 - th0
    cd, sd = jnp.cos(d), jnp.sin(d)
    out = jnp.array([[cd, sd], [-sd, cd]])
    prop = jnp.zeros((6, 6), inplane.dtype).at[:4, :4].set(inplane).at[4:, 4:].set(out)
    return _from_tilde(th1, e, k2) @ prop @ _to_tilde(th0, e, k2)


class YA(NamedTuple):
    """Yamanaka-Ankersen dynamics about an eccentric target, behind the kernel's seam.

    The same methods as :class:`glideslope_jax.CW`, with the arc's absolute start time
    ``t0`` [s] used (the motion is time-varying). Each arc's start state is mapped once to
    the constants of the Tschauner-Hempel solution; a position at any time of the arc is then
    a Kepler solve and a few products. For e = 0 the numbers are CW's to rounding.

    Attributes:
        orbit: the :class:`TargetOrbit`.
    """

    orbit: TargetOrbit

    @property
    def mean_motion(self):
        return self.orbit.mean_motion

    def _constants(self, trig0, r0, v0, inv=None):
        # [x~ z~ x~' z~'] at the arc's start through the inverse fundamental matrix (J = 0),
        # and the out-of-plane pair (y~, y~'); trig0 = sincos(theta0), inv its inverse rows
        # when the caller has them.
        e, k2 = self.orbit.eccentricity, self.orbit.k2()
        sn, cs = trig0
        rho = 1.0 + e * cs
        es, w = -e * sn, 1.0 / (k2 * rho)
        (x, y, z), (vx, vy, vz) = r0, v0
        tilde = (rho * x, rho * z, es * x + w * vx, es * z + w * vz)
        inv = _fundamental_inverse_rows(trig0, e) if inv is None else inv
        q = 1.0 / (1.0 - e * e)
        c = tuple(q * (r[0] * tilde[0] + r[1] * tilde[1] + r[2] * tilde[2] + r[3] * tilde[3]) for r in inv)
        return c, (rho * y, es * y + w * vy)

    def _at_end(self, trig0, trig1, J):
        # What _evaluate reads at the arc's end from the (sin, cos) of the anomaly at its two
        # ends: those at the end, of their difference (by angle subtraction: the anomaly itself
        # is never formed) and the fundamental rows.
        (s0, c0), (s1, c1) = trig0, trig1
        return trig1, (s1 * c0 - c1 * s0, c1 * c0 + s1 * s0), _fundamental_rows(trig1, J, self.orbit.eccentricity)

    def _evaluate(self, trig0, trig1, J, consts, velocity=True, shared=None):
        # The state at trig1 from an arc's constants; shared: _at_end's, when the caller has it.
        e, k2 = self.orbit.eccentricity, self.orbit.k2()
        c, (y0, yp0) = consts
        trig1, (sd, cd), rows = self._at_end(trig0, trig1, J) if shared is None else shared
        # Positions need the first two rows only.
        tilde = [r[0] * c[0] + r[1] * c[1] + r[2] * c[2] + r[3] * c[3] for r in rows[: 4 if velocity else 2]]
        xt, zt = tilde[0], tilde[1]
        yt = cd * y0 + sd * yp0
        sn, cs = trig1
        rho = 1.0 + e * cs
        pos = (xt / rho, yt / rho, zt / rho)
        if not velocity:
            return pos, None
        xp, zp = tilde[2], tilde[3]
        ypt = -sd * y0 + cd * yp0
        es, kr = k2 * e * sn, k2 * rho
        return pos, (es * xt + kr * xp, es * yt + kr * ypt, es * zt + kr * zp)

    def state_components(self, t0, tau, r0, v0):
        """(r, v) after ``tau`` [s] from (r0, v0) at time ``t0``, as tuples of components."""
        trig0, trig1 = self.orbit.anomaly_trig(t0), self.orbit.anomaly_trig(t0 + tau)
        return self._evaluate(trig0, trig1, self.orbit.k2() * tau, self._constants(trig0, r0, v0))

    def state(self, t0, tau, r0, v0):
        """(r, v) after ``tau`` [s] from (r0, v0) at time ``t0``: (..., 3) [m], (..., 3) [m/s]."""
        comp = lambda a: (a[..., 0], a[..., 1], a[..., 2])  # noqa: E731
        t0, tau = jnp.asarray(t0), jnp.asarray(tau)
        r, v = self.state_components(t0, tau, comp(r0), comp(v0))
        shape = jnp.broadcast_shapes(*(x.shape for x in r + v))
        return (jnp.stack([jnp.broadcast_to(x, shape) for x in r], axis=-1),
                jnp.stack([jnp.broadcast_to(x, shape) for x in v], axis=-1))  # fmt: skip

    def phase(self, t0, tau, r0, v0):
        """What every state of an arc shares, for :meth:`state_near`: the (sin, cos) of the true
        anomaly at its start ``t0`` [s] and the Tschauner-Hempel constants of its start state (r0, v0), so
        that the field-of-view polish pays one Kepler solve per step, not two and a matrix
        inverse. ``tau`` (the reference sample) buys nothing here."""
        del tau
        trig0 = self.orbit.anomaly_trig(t0)
        return trig0, self._constants(trig0, r0, v0)

    def state_near(self, t0, tau, tau_ref, ref_phase, r0, v0):
        """:meth:`state_components` from the arc's :meth:`phase` (``r0``, ``v0`` are in it)."""
        del tau_ref, r0, v0
        trig0, consts = ref_phase
        return self._evaluate(trig0, self.orbit.anomaly_trig(t0 + tau), self.orbit.k2() * tau, consts)

    def motion_near(self, t0, tau, tau_ref, ref_phase, r0, v0):
        """(r, v) of :meth:`state_near` and the :meth:`acceleration` there, components: one
        Kepler solve and one sincos of the anomaly for both (the field-of-view polish's step)."""
        del tau_ref, r0, v0
        trig0, consts = ref_phase
        trig1, J = self.orbit.anomaly_trig(t0 + tau), self.orbit.k2() * tau
        shared = self._at_end(trig0, trig1, J)
        r, v = self._evaluate(trig0, trig1, J, consts, shared=shared)
        return r, v, self.acceleration(t0 + tau, r, v, trig=shared[0])

    def acceleration(self, t, r, v, trig=None):
        """Acceleration of the linearised relative motion at time t [m/s^2], components.

        In MODEL.md's frame, turning at theta-dot about -y: x'' = 2 w z' + w' z + (w^2 - m) x,
        y'' = -m y, z'' = -2 w x' - w' x + (w^2 + 2 m) z, with w = theta-dot,
        m = mu / R^3 (e = 0: the CW equations). ``trig``: sincos of the anomaly at t, if known.
        """
        w, wd, m, _ = self.orbit.rates(t, trig)
        return (2 * w * v[2] + wd * r[2] + (w * w - m) * r[0], -m * r[1],
                -2 * w * v[0] - wd * r[0] + (w * w + 2 * m) * r[2])  # fmt: skip

    def sample_positions(self, t0, dts, r0, v0, samples):
        """Positions at ``samples`` equal steps over each arc, both ends included.

        Args:
            t0: (M,) arc start times [s]. dts: (M,) durations [s]. r0, v0: start states as
                (x, y, z) components, each (M,). samples: static count S >= 2.

        Returns:
            (x, y, z) position components, each (M, S) [m].
        """
        spread = lambda v: fbroadcast(v, samples, 1)  # noqa: E731
        trig0 = self.orbit.anomaly_trig(t0)
        c, (y0, yp0) = self._constants(trig0, r0, v0)
        tau = spread(dts / (samples - 1)) * last_axis(jnp.arange(samples, dtype=dts.dtype), dts.ndim + 1)
        trig1 = self.orbit.anomaly_trig(spread(t0) + tau)
        consts = (tuple(map(spread, c)), (spread(y0), spread(yp0)))
        return self._evaluate(tuple(map(spread, trig0)), trig1, self.orbit.k2() * tau, consts, velocity=False)[0]

    def target(self, t0, dt, r_start, r_end):
        """Two-point targeting of arcs on components: (v_plus, v_minus, singular), as
        :func:`glideslope_jax.cw_target` (the in-plane and out-of-plane blocks decouple here
        too; singular: the block's condition is beyond working precision)."""
        e, k2 = self.orbit.eccentricity, self.orbit.k2()
        trig0, trig1 = self.orbit.anomaly_trig(t0), self.orbit.anomaly_trig(t0 + dt)
        J = k2 * dt
        # The position rows of the in-plane transition, F(th1, J)[:2] Finv(th0) (2 x 4, on
        # [x~ z~ x~' z~'] at the start), formed once: both blocks of the targeting and the
        # free motion come from it (second derivatives of this are the Newton stage's cost).
        shared = self._at_end(trig0, trig1, J)
        trig1, (sd, cd), rows = shared
        F = rows[:2]
        inv = _fundamental_inverse_rows(trig0, e)
        q = 1.0 / (1.0 - e * e)
        G = [
            [q * (f[0] * inv[0][j] + f[1] * inv[1][j] + f[2] * inv[2][j] + f[3] * inv[3][j]) for j in range(4)]
            for f in F
        ]
        sn0, cs0 = trig0
        rho0 = 1.0 + e * cs0
        es, w = -e * sn0, 1.0 / (k2 * rho0)
        rho1 = 1.0 + e * trig1[1]
        (x0, y0, z0) = r_start
        # x = x~ / rho1; the start's x~ = rho0 x, x~' = es x + w vx (and z alike).
        free = (
            (G[0][0] * rho0 * x0 + G[0][1] * rho0 * z0 + G[0][2] * es * x0 + G[0][3] * es * z0) / rho1,
            (cd * rho0 + sd * es) * y0 / rho1,
            (G[1][0] * rho0 * x0 + G[1][1] * rho0 * z0 + G[1][2] * es * x0 + G[1][3] * es * z0) / rho1,
        )
        px, qx = G[0][2] * w / rho1, G[0][3] * w / rho1
        pz, qz = G[1][2] * w / rho1, G[1][3] * w / rho1
        py = sd * w / rho1
        dx, dy, dz = (b - f for b, f in zip(r_end, free))
        # In-plane block [[px, qx], [pz, qz]]; out-of-plane py.
        det = px * qz - qx * pz
        thresh = float(np.finfo(det.dtype).eps) ** (-2.0 / 3.0)
        singular_in = (px * px + qx * qx + pz * pz + qz * qz) > thresh * jnp.abs(det)
        safe_det = jnp.where(singular_in, 1.0, det)
        vx = (qz * dx - qx * dz) / safe_det
        vz = (px * dz - pz * dx) / safe_det
        singular_out = (jnp.abs(dt) > thresh * jnp.abs(py)) & (dy != 0)
        vy = dy / jnp.where(jnp.abs(py) > 0, py, 1.0)
        v_plus = (vx, vy, vz)
        _, v_minus = self._evaluate(trig0, trig1, J, self._constants(trig0, r_start, v_plus, inv), shared=shared)
        return v_plus, v_minus, singular_in | singular_out
