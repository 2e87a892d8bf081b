"""The target's Keplerian orbit about the Earth, the frame of the Yamanaka-Ankersen motion
(:mod:`._ya`): its elements, checked, and what the motion reads from it (the true anomaly at
a time, by the Kepler solve of :mod:`._kepler`, and the frame's rates)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ._checks import _scalar
from ._cw import MU_EARTH, R_EARTH
from ._kepler import true_anomaly, true_anomaly_trig


def _k2(e, a, mu):
    return jnp.sqrt(mu / (a * (1.0 - e * e)) ** 3)


class TargetOrbit(NamedTuple):
    """The target's Keplerian orbit about the Earth (a point mass, mu = MU_EARTH).

    A pytree of () arrays, traced like every physical number of a scenario (a new orbit does
    not recompile). Build it with :meth:`create`, which checks the values.

    Attributes:
        eccentricity: () e, 0 <= e < 1.
        semi_major_axis: () a [m]; the perigee radius a (1 - e) is at least the Earth's radius.
        true_anomaly0: () the target's true anomaly at t = 0, the first firing time [rad].
    """

    eccentricity: jnp.ndarray
    semi_major_axis: jnp.ndarray
    true_anomaly0: jnp.ndarray

    @classmethod
    def create(cls, eccentricity, *, semi_major_axis=None, perigee_altitude=None, true_anomaly_deg=0.0):
        """Build and check an orbit; errors name the field (``target.<name>``).

        Args:
            eccentricity: e, 0 <= e < 1.
            semi_major_axis: a [m]; or give ``perigee_altitude`` [m] above the Earth's
                equatorial radius (a = (R_EARTH + h_p) / (1 - e)).
            true_anomaly_deg: true anomaly at t = 0 [deg].

        >>> orbit = TargetOrbit.create(0.1, perigee_altitude=400e3)
        >>> round(float(orbit.semi_major_axis))
        7531263
        """
        e = _orbit_number("eccentricity", eccentricity)
        if not 0.0 <= e < 1.0:
            raise ValueError(f"target.eccentricity: must be in [0, 1) (a closed orbit), got {e}")
        if (semi_major_axis is None) == (perigee_altitude is None):
            raise ValueError("target.semi_major_axis, target.perigee_altitude: give exactly one of them")
        if semi_major_axis is not None:
            a = _orbit_number("semi_major_axis", semi_major_axis)
            where = "semi_major_axis"
        else:
            a = (R_EARTH + _orbit_number("perigee_altitude", perigee_altitude)) / (1.0 - e)
            where = "perigee_altitude"
        if not a * (1.0 - e) >= R_EARTH:
            raise ValueError(
                f"target.{where}: the perigee radius a (1 - e) = {a * (1.0 - e):.6g} m is below the Earth's "
                f"radius {R_EARTH:g} m"
            )
        if a > MAX_SEMI_MAJOR_AXIS:
            raise ValueError(
                f"target.{where}: the semi-major axis must be at most {MAX_SEMI_MAJOR_AXIS:g} m, got {a:.6g}"
            )
        th = np.radians(np.fmod(_orbit_number("true_anomaly_deg", true_anomaly_deg), 360.0))
        dtype = jnp.result_type(float)
        return cls(jnp.asarray(e, dtype), jnp.asarray(a, dtype), jnp.asarray(th, dtype))

    @classmethod
    def circular(cls, mean_motion):
        """The circular orbit of a mean motion n [rad/s] (e = 0, a = (mu / n^2)^(1/3))."""
        n = jnp.asarray(mean_motion)
        zero = jnp.zeros_like(n)
        return cls(zero, (MU_EARTH / n**2) ** (1.0 / 3.0), zero)

    @property
    def mean_motion(self):
        """() the orbit's mean motion sqrt(mu / a^3) [rad/s]."""
        return jnp.sqrt(MU_EARTH / self.semi_major_axis**3)

    def anomaly(self, t):
        """(...) the target's true anomaly at time t [s] (continuous in t) [rad]."""
        return true_anomaly(t, self.eccentricity, self.semi_major_axis, self.true_anomaly0)

    def anomaly_trig(self, t):
        """(sin, cos) of :meth:`anomaly` at time t [s], each (...) [-]: one Kepler solve and
        one sincos (:func:`glideslope_jax._kepler.true_anomaly_trig`)."""
        return true_anomaly_trig(t, self.eccentricity, self.semi_major_axis, self.true_anomaly0)

    def k2(self):
        """() k^2 = sqrt(mu / p^3), p = a (1 - e^2) [rad/s]; theta-dot = k^2 rho^2."""
        return _k2(self.eccentricity, self.semi_major_axis, MU_EARTH)

    def rates(self, t, trig=None):
        """The frame's motion at time t: theta-dot [rad/s], theta-ddot [rad/s^2] and
        mu / R^3 [1/s^2], R the target's orbit radius, and R [m], each (...). ``trig``:
        sincos of the true anomaly at t, if the caller has it (no Kepler solve then)."""
        e, k2 = self.eccentricity, self.k2()
        sn, cs = self.anomaly_trig(t) if trig is None else trig
        rho = 1.0 + e * cs
        k4 = k2 * k2
        p = self.semi_major_axis * (1.0 - e * e)
        return k2 * rho**2, -2.0 * k4 * e * sn * rho**3, k4 * rho**3, p / rho


MAX_SEMI_MAJOR_AXIS = 1e9
"""Largest semi-major axis of a target orbit [m]."""


def _orbit_number(name, v):
    return _scalar(f"target.{name}", v, validate=True, positive=False)
