"""Statistics of one guidance mode over a Monte Carlo's runs (NumPy, float64)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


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


def terminal_statistics(pos_error, vel_error, fuel, max_fov_deg, singular, nominal_fuel, *, half_fov_deg):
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
