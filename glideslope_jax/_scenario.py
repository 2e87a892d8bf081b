"""A rendezvous scenario (MODEL.md sections 1, 2, 6), its ideal line, and input validation.

A :class:`Scenario` is a pytree of arrays only, so scenarios stack into batches and every
physical number stays traced: a new value never recompiles. Sizes (the number of impulses N)
are passed separately, as static arguments.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import _is_number, _scalar, brief
from ._cw import CW, R_EARTH
from ._cw import mean_motion as _mean_motion
from ._jit import jit
from ._numerics import dot3
from ._orbit import MAX_SEMI_MAJOR_AXIS, TargetOrbit
from ._profile import is_approach, linear_transfer_time_host, reachable
from ._ya import YA

# Host checks of one scenario at a time: one dispatch each instead of a dozen eager operations.
_reachable_host = jit(reachable)
_mean_motion_host = jit(_mean_motion)

# Input limits (README, "Input limits and errors"): far beyond any rendezvous, and small
# enough that no intermediate of the kernel (squares of positions, n t phases) overflows or
# loses its argument reduction.
MAX_POSITION = 1e8
"""Largest size of a position component [m]."""
MAX_SPEED = 1e5
"""Largest size of a velocity component [m/s]."""
MAX_DURATION = 1e7
"""Longest transfer time (and firing time) [s]."""
MAX_ALTITUDE = 1e9
"""Highest target altitude [m]."""
MAX_MEAN_MOTION = 0.1
"""Largest mean motion [rad/s]."""
MIN_RANGE = 1e-3
"""Shortest ideal line |rT - r0| [m]."""


class UnreachableDurationError(ValueError):
    """The transfer time has no profile parameter (the message starts with ``duration``)."""


class Scenario(NamedTuple):
    """One glideslope problem. All fields are arrays (a leading batch axis is allowed).

    Attributes:
        r0: (3,) chaser position before the first impulse [m], LVLH (x V-bar, z R-bar).
        v0: (3,) chaser velocity before the first impulse [m/s].
        rT: (3,) position at the last impulse [m].
        vT: (3,) velocity after the last impulse [m/s].
        duration: () transfer time T [s].
        mean_motion: () target's mean motion n [rad/s].
        fov: () full field-of-view cone angle theta_FOV [rad]; inf for no constraint.
        min_gap: () smallest allowed gap between impulses tau [s]; 0 for none.
        max_dv: () largest allowed impulse [m/s]; inf for none.
        axis: (3,) unit vector of the sensor's approach axis, target to chaser.
        target: None for a circular target orbit (Clohessy-Wiltshire dynamics, the paper's),
            or a :class:`glideslope_jax.TargetOrbit` (Yamanaka-Ankersen dynamics; then
            ``mean_motion`` is the orbit's mean motion). The choice is part of the pytree's
            structure: a circular and an eccentric scenario compile different programs.
    """

    r0: jnp.ndarray
    v0: jnp.ndarray
    rT: jnp.ndarray
    vT: jnp.ndarray
    duration: jnp.ndarray
    mean_motion: jnp.ndarray
    fov: jnp.ndarray
    min_gap: jnp.ndarray
    max_dv: jnp.ndarray
    axis: jnp.ndarray
    target: TargetOrbit | None = None

    @classmethod
    def create(
        cls,
        r0,
        v0,
        rT,
        vT,
        duration=None,
        *,
        altitude=None,
        mean_motion=None,
        fov_deg=None,
        min_gap=None,
        max_dv=None,
        axis_angle_deg=None,
        axis=None,
        target=None,
        validate=True,
        host=False,
    ) -> Scenario:
        """Build and check a scenario; errors name the offending field.

        Args:
            r0, v0, rT, vT: 3-vectors [m], [m/s] in the MODEL.md frame.
            duration: transfer time T [s]; default the b = 1 (linear profile) time.
            altitude: target altitude [m] (default 400 km), or give ``mean_motion`` [rad/s].
            fov_deg: full field-of-view cone angle [deg]; None for no constraint.
            min_gap: smallest gap between impulses [s]; None for none.
            max_dv: largest impulse [m/s]; None for none.
            axis_angle_deg: approach axis in the x-z plane, angle A from +x toward +z [deg].
            axis: or the axis as a 3-vector. Default: toward the far end of the line.
            target: an eccentric target orbit: a :class:`glideslope_jax.TargetOrbit`, or a
                dict ``{"eccentricity": e, "semi_major_axis": m | "perigee_altitude": m,
                "true_anomaly_deg": deg}`` (true anomaly at t = 0, default 0). Not with
                ``altitude`` or ``mean_motion``.
            validate: raise ValueError on bad input (default). Batches pass False and read
                the row's status instead.
            host: keep the fields NumPy arrays (of JAX's float dtype) instead of putting them
                on the device: for many rows built to be stacked
                (:func:`glideslope_jax.stack_scenarios` moves each stacked field once), as
                ``glideslope batch`` builds its rows.

        >>> s = Scenario.create([10000, 0, 0], [-10, 0, 0], [150, 0, 0], [-0.1, 0, 0])
        >>> round(float(s.duration), 2)
        4581.91
        """
        dtype = jnp.result_type(float)
        limits = {"r0": (MAX_POSITION, "m"), "v0": (MAX_SPEED, "m/s"), "rT": (MAX_POSITION, "m"),
                  "vT": (MAX_SPEED, "m/s")}  # fmt: skip
        vec = {k: _vector(k, v, validate, limits[k]) for k, v in (("r0", r0), ("v0", v0), ("rT", rT), ("vT", vT))}
        if mean_motion is not None and altitude is not None and validate:
            raise ValueError("altitude, mean_motion: give one or the other, not both")
        orbit = None
        if target is not None:
            both = altitude is not None or mean_motion is not None
            if validate and both:
                raise ValueError("target: give the target's orbit or altitude/mean_motion, not both")
            orbit = _target_orbit(target if not both else "both", validate)
            n = float(orbit.mean_motion)
        elif mean_motion is None:
            alt = 400e3 if altitude is None else _scalar("altitude", altitude, validate, positive=False)
            if validate and alt < 0:
                raise ValueError(f"altitude: {alt} m is below the Earth's surface; must be >= 0")
            if validate and alt > MAX_ALTITUDE:
                raise ValueError(f"altitude: must be at most {MAX_ALTITUDE:g} m, got {alt}")
            n = float(_mean_motion_host(alt)) if math.isfinite(alt) and alt > -6378137.0 else math.nan
        else:
            n = _scalar("mean_motion", mean_motion, validate, positive=True)
            if validate and n > MAX_MEAN_MOTION:
                raise ValueError(f"mean_motion: must be at most {MAX_MEAN_MOTION:g} rad/s, got {n}")
        d = vec["rT"] - vec["r0"]
        rho_T = float(np.linalg.norm(d))
        if validate and rho_T == 0.0:
            raise ValueError("rT: equals r0; the ideal line needs two distinct ends")
        if validate and rho_T < MIN_RANGE:
            raise ValueError(f"rT: only {rho_T:.3g} m from r0; the ideal line must be at least {MIN_RANGE:g} m long")
        u = d / rho_T if rho_T > 0 else np.array([1.0, 0.0, 0.0])
        rd0, rdT = float(vec["v0"] @ u), float(vec["vT"] @ u)
        if validate:
            if not rd0 > 0:
                raise ValueError(
                    f"v0: range rate along the line rhodot_0 = v0 . u = {rd0:.6g} m/s must be > 0 "
                    "(u points from r0 to rT)"
                )
            if not rdT > 0:
                raise ValueError(
                    f"vT: range rate along the line rhodot_T = vT . u = {rdT:.6g} m/s must be > 0 "
                    "(u points from r0 to rT)"
                )
        if duration is None:
            T = float(linear_transfer_time_host(rd0, rdT, rho_T)) if rd0 > 0 and rdT > 0 else float("nan")
        else:
            T = _scalar("duration", duration, validate, positive=True)
        if validate and T > MAX_DURATION:
            raise ValueError(f"duration: must be at most {MAX_DURATION:g} s, got {T}")
        if validate:
            check_reachable(T, rd0, rdT, rho_T)
        fov_d = None if fov_deg is None else _scalar("fov_deg", fov_deg, validate, positive=True)
        if validate and fov_d is not None and fov_d > 360:
            raise ValueError(f"fov_deg: {fov_d} deg is more than a full turn")
        fov = math.inf if fov_d is None else math.radians(fov_d)
        gap = 0.0 if min_gap is None else _scalar("min_gap", min_gap, validate, positive=False)
        if validate and gap < 0:
            raise ValueError(f"min_gap: {gap} s must be >= 0")
        dvm = math.inf if max_dv is None else _scalar("max_dv", max_dv, validate, positive=True)
        if axis is not None and axis_angle_deg is not None and validate:
            raise ValueError("axis, axis_angle_deg: give one or the other, not both")
        if axis_angle_deg is not None:
            # Any finite angle is an angle: reduce it to one turn first, so a huge one keeps its digits.
            A = math.radians(math.fmod(_scalar("axis_angle_deg", axis_angle_deg, validate, positive=False), 360.0))
            e = np.array([math.cos(A), 0.0, math.sin(A)])
        elif axis is not None:
            e = _vector("axis", axis, validate, (math.inf, ""))
            ne = np.linalg.norm(e)
            if validate and ne == 0:
                raise ValueError("axis: must be a non-zero 3-vector")
            e = e / ne if ne > 0 else np.array([1.0, 0.0, 0.0])
        else:
            e = default_axis(vec["r0"], vec["rT"])
        # One transfer of every field (one jnp.asarray each cost more than the checks above).
        fields = [np.asarray(v, dtype) for v in (vec["r0"], vec["v0"], vec["rT"], vec["vT"], T, n, fov, gap, dvm, e)]
        return cls(*(fields if host else jax.device_put(fields)), orbit)


TARGET_KEYS = ("eccentricity", "semi_major_axis", "perigee_altitude", "true_anomaly_deg")
"""Keys of a scenario's ``target`` object."""


def _target_orbit(target, validate):
    """A TargetOrbit from a TargetOrbit or a ``target`` dict; with validate=False a bad one
    becomes NaNs (the row's status says invalid_input)."""
    if isinstance(target, TargetOrbit):
        orbit = TargetOrbit(*(jnp.asarray(x, jnp.result_type(float)) for x in target))
        if validate:
            e, a, th = (float(x) for x in orbit)
            if not (math.isfinite(e) and math.isfinite(a) and math.isfinite(th)):
                raise ValueError("target: the orbit's numbers must be finite")
            TargetOrbit.create(e, semi_major_axis=a)
        return orbit
    try:
        if not isinstance(target, dict):
            raise ValueError(f"target: must be an object with keys {', '.join(TARGET_KEYS)}, got {brief(target)}")
        unknown = sorted(set(target) - set(TARGET_KEYS))
        if unknown:
            raise ValueError(f"target: unknown key {unknown[0]!r}; the keys are {', '.join(TARGET_KEYS)}")
        if "eccentricity" not in target:
            raise ValueError("target.eccentricity: missing (0 <= e < 1)")
        return TargetOrbit.create(
            target["eccentricity"],
            semi_major_axis=target.get("semi_major_axis"),
            perigee_altitude=target.get("perigee_altitude"),
            true_anomaly_deg=0.0 if target.get("true_anomaly_deg") is None else target["true_anomaly_deg"],
        )
    except ValueError:
        if validate:
            raise
        nan = jnp.asarray(math.nan, jnp.result_type(float))
        return TargetOrbit(nan, nan, nan)


def default_axis(r0, rT):
    """Unit vector toward the far end of the line, as seen from the target (numpy)."""
    r0, rT = np.asarray(r0, float), np.asarray(rT, float)
    far = r0 if np.linalg.norm(r0) >= np.linalg.norm(rT) else rT
    nf = np.linalg.norm(far)
    return far / nf if nf > 0 else np.array([1.0, 0.0, 0.0])


def _vector(name, v, validate, limit):
    bound, unit = limit
    if isinstance(v, (list, tuple)):
        ok = len(v) == 3 and all(_is_number(x) for x in v)
    else:
        dt = getattr(v, "dtype", None)
        ok = dt is not None and np.shape(v) == (3,) and np.dtype(dt).kind in "iuf"
    if not ok:
        if validate:
            raise ValueError(f"{name}: must be a list of 3 numbers, got {brief(v)}")
        return np.full(3, np.nan)
    try:
        a = np.asarray([float(x) for x in v], dtype=float)
    except (TypeError, ValueError, OverflowError):
        if validate:
            raise ValueError(f"{name}: must be a list of 3 finite numbers, got {brief(v)}") from None
        return np.full(3, np.nan)
    if validate and not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    if validate and np.max(np.abs(a)) > bound:
        raise ValueError(f"{name}: each component must be at most {bound:g} {unit} in size, got {a.tolist()}")
    return a


def check_reachable(T, rhodot_0, rhodot_T, rho_T):
    """Raise ValueError naming ``duration`` and the reachable range if T has no beta."""
    if bool(_reachable_host(T, rhodot_0, rhodot_T, rho_T)):
        return
    lim = rho_T / rhodot_0
    if is_approach(rhodot_0, rhodot_T):
        rng = f"an approach needs T > rho_T / rhodot_0 = {lim:.6g} s"
    elif rhodot_T > rhodot_0:
        rng = f"a departure needs 0 < T < rho_T / rhodot_0 = {lim:.6g} s"
    else:
        rng = f"equal boundary range rates need T = rho_T / rhodot_0 = {lim:.6g} s"
    raise UnreachableDurationError(f"duration: T = {T:.6g} s cannot be reached by the exponential profile: {rng}")


def line(scn: Scenario):
    """The ideal line (MODEL.md section 2), traceable.

    Returns:
        u (..., 3) unit vector r0 -> rT, rho_T (...) length [m], rhodot_0 and rhodot_T (...)
        boundary range rates [m/s].
    """
    d = scn.rT - scn.r0
    sq = dot3(d, d)
    rho_T = jnp.sqrt(jnp.where(sq > 0, sq, 1.0))
    u = d / rho_T[..., None]
    rho_T = jnp.where(sq > 0, rho_T, 0.0)
    return u, rho_T, dot3(scn.v0, u), dot3(scn.vT, u)


def input_flags(scn: Scenario, ln=None):
    """Traceable: (invalid, unreachable) bool flags for a scenario (batched rows); ``ln``:
    its :func:`line`, if already computed."""
    _, rho_T, rd0, rdT = line(scn) if ln is None else ln
    leaves = [scn.r0, scn.v0, scn.rT, scn.vT, scn.axis]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x), axis=-1) for x in leaves]), axis=0)
    finite &= jnp.isfinite(scn.duration) & jnp.isfinite(scn.mean_motion)
    finite &= ~jnp.isnan(scn.fov) & ~jnp.isnan(scn.min_gap) & ~jnp.isnan(scn.max_dv)
    invalid = ~finite | (rho_T <= 0) | ~(rd0 > 0) | ~(rdT > 0) | ~(scn.mean_motion > 0)
    invalid |= ~(scn.fov > 0) | ~(scn.min_gap >= 0) | ~(scn.max_dv > 0) | ~(scn.duration > 0)
    if scn.target is not None:
        invalid |= ~orbit_ok(scn.target)
    unreachable = ~reachable(scn.duration, rd0, rdT, jnp.where(rho_T > 0, rho_T, 1.0))
    return invalid, unreachable & ~invalid


def scenario_geometry(scn: Scenario):
    """(:func:`line`, invalid, unreachable) of a scenario, traceable: what every evaluation
    of its plans shares, computed once by a caller that evaluates many plans in a loop (the
    Newton stage's iterations: ``geo`` of :func:`glideslope_jax._plan._evaluate_parts`)."""
    ln = line(scn)
    return (ln, *input_flags(scn, ln))


def orbit_ok(orbit: TargetOrbit):
    """Traceable: the orbit is one :meth:`TargetOrbit.create` accepts, or e = 0 exactly with
    a finite a > 0 (a circular row given its orbit by :func:`glideslope_jax.stack_scenarios`,
    which the mean-motion checks of a circular scenario already bound)."""
    e, a, th = orbit
    eccentric = (e > 0) & (e < 1) & (a * (1 - e) >= R_EARTH) & (a <= MAX_SEMI_MAJOR_AXIS)
    return jnp.isfinite(th) & (eccentric | ((e == 0) & jnp.isfinite(a) & (a > 0)))


def dynamics(scn: Scenario) -> CW | YA:
    """The relative dynamics of a scenario's target orbit: Clohessy-Wiltshire for a circular
    one (``target`` None), Yamanaka-Ankersen for a :class:`glideslope_jax.TargetOrbit`."""
    if scn.target is None:
        return CW(scn.mean_motion)
    # A NaN stand-in orbit (an invalid batch row) still runs through the arithmetic: give it
    # harmless numbers, as the kernel does for every other invalid field.
    e, a, th = scn.target
    ok = orbit_ok(scn.target)
    safe = TargetOrbit(jnp.where(ok, e, 0.0), jnp.where(ok, a, R_EARTH + 400e3), jnp.where(ok, th, 0.0))
    return YA(safe)


def orbit_summary(scn: Scenario) -> dict:
    """The target orbit of a (single) scenario as JSON-ready numbers, units in the keys."""
    if scn.target is None:
        return {"orbit": "circular", "model": "clohessy-wiltshire", "mean_motion_rad_per_s": float(scn.mean_motion)}
    e, a, th = (float(x) for x in scn.target)
    return {"orbit": "eccentric", "model": "yamanaka-ankersen", "eccentricity": e, "semi_major_axis_m": a,
            "true_anomaly_deg": math.degrees(th), "period_s": 2 * math.pi / float(scn.mean_motion)}  # fmt: skip
