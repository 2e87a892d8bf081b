"""Error levels of a closed-loop guidance campaign and the random draws of one run.

:class:`GuidanceErrors` holds the 1-sigma levels (navigation, burn execution, initial
dispersion); :func:`draw_errors` draws one run's standard-normal numbers from one PRNG key,
which :mod:`._simulate` scales by the levels. A closed- and an open-loop run with the same key
take the same draws (common random numbers).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp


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
