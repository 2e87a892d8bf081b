"""Pure-NumPy reference implementation of the glideslope guidance model.

Independent of the JAX package: it is the baseline the JAX code is timed against and a second
implementation the tests compare with. The model is the one of ``MODEL.md`` (Liang, Luo & Tang
2009): Clohessy-Wiltshire dynamics in Hablani's LVLH frame (x along-track, y = -orbit normal,
z radial towards the Earth), a straight glideslope line from r0 to rT, the exponential range-rate
profile in beta = rho_T ln b, and CW-targeted impulses at the firing times.

Units are SI throughout: m, s, m/s, rad/s; angles returned in degrees. ``C`` is the number of
candidate time grids evaluated together and ``N`` the number of impulses.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import integrate, optimize

MU_EARTH = 3.986004418e14  # m^3/s^2
R_EARTH = 6378137.0  # m


def mean_motion(altitude_m: float = 400e3) -> float:
    """Mean motion (rad/s) of a circular orbit at ``altitude_m`` (m) above the equatorial radius."""
    return math.sqrt(MU_EARTH / (R_EARTH + altitude_m) ** 3)


# ---------------------------------------------------------------------------------------------
# Clohessy-Wiltshire state transition
# ---------------------------------------------------------------------------------------------


def cw_stm(n: float, t) -> np.ndarray:
    """CW state transition matrix, state [x y z vx vy vz].

    n: mean motion (rad/s); t: time(s) (s), any shape. Returns (*t.shape, 6, 6).
    """
    t = np.asarray(t, dtype=float)
    nt = n * t
    s, c = np.sin(nt), np.cos(nt)
    z, o = np.zeros_like(t), np.ones_like(t)
    rows = [
        [o, z, 6.0 * (nt - s), (4.0 * s - 3.0 * nt) / n, z, 2.0 * (1.0 - c) / n],
        [z, c, z, z, s / n, z],
        [z, z, 4.0 - 3.0 * c, 2.0 * (c - 1.0) / n, z, s / n],
        [z, z, 6.0 * n * (1.0 - c), 4.0 * c - 3.0, z, 2.0 * s],
        [z, -n * s, z, z, c, z],
        [z, z, 3.0 * n * s, -2.0 * s, z, c],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _cw_blocks(n: float, t: np.ndarray):
    """The four 3x3 blocks (Prr, Prv, Pvr, Pvv) of the STM, each (*t.shape, 3, 3)."""
    phi = cw_stm(n, t)
    return phi[..., :3, :3], phi[..., :3, 3:], phi[..., 3:, :3], phi[..., 3:, 3:]


def _max_fov_angle(n, dt, r_m, v_plus, e, samples: int) -> np.ndarray:
    """Largest angle (rad) between r(t) and unit axis e over ``samples`` times per arc.

    dt (C, M) s; r_m, v_plus (C, M, 3) arc start states. Returns (C,).
    """
    C, M = dt.shape
    e0, e1, e2 = (float(c) for c in e)
    frac = np.linspace(0.0, 1.0, samples)
    best_cos = np.full(C, np.inf)
    best = np.zeros((C, 3))
    rows = np.arange(C)
    # One arc at a time bounds memory at (C, samples) per array even for large C; positions are
    # written out component-wise so no 6x6 matrix per sample is ever formed.
    for m in range(M):
        nt = (n * dt[:, m, None]) * frac  # (C, K)
        sn, cs = np.sin(nt), np.cos(nt)
        x0, y0, z0 = (r_m[:, m, i, None] for i in range(3))
        vx, vy, vz = (v_plus[:, m, i, None] / n for i in range(3))
        # The STM rows regrouped on the basis (1, nt, sin, cos), coefficients per candidate:
        # far fewer full-size temporaries than evaluating the printed entries.
        x = (6.0 * z0 - 3.0 * vx) * nt
        x += x0 + 2.0 * vz
        x += (4.0 * vx - 6.0 * z0) * sn
        x -= (2.0 * vz) * cs
        y = y0 * cs
        y += vy * sn
        z = vz * sn
        z += 4.0 * z0 - 2.0 * vx
        z += (2.0 * vx - 3.0 * z0) * cs
        # The angle is a decreasing function of cos = r.e/|r|, so the cheap cosine locates the
        # worst sample and atan2 (accurate at small angles) is taken there only.
        along = x * e0
        along += y * e1
        along += z * e2
        rr = x * x
        rr += y * y
        rr += z * z
        np.sqrt(rr, out=rr)
        along /= rr
        k = np.argmin(along, axis=1)
        ck = along[rows, k]
        better = ck < best_cos
        best_cos = np.where(better, ck, best_cos)
        pick = np.stack([x[rows, k], y[rows, k], z[rows, k]], axis=-1)
        best = np.where(better[:, None], pick, best)
    along = best @ e
    across = np.linalg.norm(np.cross(best, e), axis=-1)
    return np.arctan2(across, along)


# ---------------------------------------------------------------------------------------------
# Range-rate profile and transfer time
# ---------------------------------------------------------------------------------------------


def rhodot(sigma, beta, rd0, rdT):
    """Range rate (m/s) at normalised range sigma = rho/rho_T; beta = rho_T ln b (dimensionless)."""
    return rd0 + (rdT - rd0) * sigma * np.exp(beta * (sigma - 1.0))


def transfer_time(beta: float, rd0: float, rdT: float, rho_T: float) -> float:
    """Transfer time T(beta) (s) = rho_T * int_0^1 dsigma / rhodot(sigma), by adaptive quadrature."""
    dr = rdT - rd0
    beta = float(beta)

    def inv_rate(sig: float) -> float:
        arg = beta * (sig - 1.0)
        if arg > 700.0:  # departure with very negative beta: rhodot is astronomically large
            return 0.0
        return 1.0 / (rd0 + dr * sig * math.exp(arg))

    # For large |beta| the profile changes over a width ~1/|beta| next to sigma = 1 (beta > 0)
    # or over ~exp(beta) next to sigma = 0 (beta < 0); telling quad where keeps it adaptive there.
    points = None
    if beta > 10.0:
        points = [1.0 - 1.0 / beta]
    value, _ = integrate.quad(inv_rate, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200, points=points)
    return rho_T * value


def linear_profile_time(rd0: float, rdT: float, rho_T: float) -> float:
    """Closed-form transfer time (s) of the b = 1 (beta = 0) linear profile."""
    if rdT == rd0:
        return rho_T / rd0
    return rho_T * math.log(rdT / rd0) / (rdT - rd0)


def _approach_beta_floor(rd0: float, rdT: float) -> float:
    """The beta < -1 where min over sigma of rhodot reaches 0 (approach only).

    For beta < -1 the minimum sits at sigma = -1/beta with value
    rd0 - (rd0 - rdT) exp(-1 - beta) / (-beta); below this beta the profile reaches zero speed
    and T is infinite.
    """

    def g(b: float) -> float:
        return rd0 * (-b) - (rd0 - rdT) * math.exp(-1.0 - b)

    lo = -2.0
    while g(lo) > 0.0:
        lo *= 2.0
    return optimize.brentq(g, lo, -1.0, xtol=1e-15, rtol=4 * np.finfo(float).eps)


def solve_beta(T: float, rd0: float, rdT: float, rho_T: float) -> float:
    """beta = rho_T ln b giving transfer time T (s). Raises ValueError for an unreachable T."""
    if not (rd0 > 0.0 and rdT > 0.0 and rho_T > 0.0):
        raise ValueError("range rates and rho_T must be positive")
    T = float(T)
    t_min_or_max = rho_T / rd0
    if rdT == rd0:
        if abs(T - t_min_or_max) > 1e-12 * t_min_or_max:
            raise ValueError("constant range rate: T must equal rho_T / rhodot_0")
        return 0.0
    approach = rdT < rd0
    if approach and not T > t_min_or_max:
        raise ValueError(f"approach needs T > rho_T/rhodot_0 = {t_min_or_max:.6g} s, got {T}")
    if not approach and not (0.0 < T < t_min_or_max):
        raise ValueError(f"departure needs 0 < T < rho_T/rhodot_0 = {t_min_or_max:.6g} s, got {T}")

    def f(b: float) -> float:
        return transfer_time(b, rd0, rdT, rho_T) - T

    f0 = f(0.0)
    if f0 == 0.0:
        return 0.0
    # T(beta) is strictly decreasing for approach and increasing for departure.
    go_up = (f0 > 0.0) == approach
    if go_up:
        a, b = 0.0, 1.0
        while (f(b) > 0.0) == approach:
            a, b = b, 2.0 * b
            if b > 1e12:
                raise ValueError("T too close to its limit rho_T/rhodot_0 to resolve beta")
    elif approach:
        # T diverges as beta falls to the floor, so halve the distance to it until T is passed.
        floor = _approach_beta_floor(rd0, rdT)
        b, a = 0.0, floor / 2.0
        while f(a) < 0.0:
            b, a = a, floor + 0.5 * (a - floor)
            if a - floor < 1e-15 * abs(floor):
                raise ValueError("T too large to resolve beta")
    else:
        b, a = 0.0, -1.0
        while f(a) > 0.0:
            b, a = a, 2.0 * a
            if a < -1e6:
                raise ValueError("T too small to resolve beta")
    lo, hi = min(a, b), max(a, b)
    return optimize.brentq(f, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=500)


@lru_cache(maxsize=256)
def _solve_beta_cached(T: float, rd0: float, rdT: float, rho_T: float) -> float:
    return solve_beta(T, rd0, rdT, rho_T)


# ---------------------------------------------------------------------------------------------
# Firing times and range history
# ---------------------------------------------------------------------------------------------


def equal_times(T, N: int) -> np.ndarray:
    """Equally spaced firing times (N,) in s."""
    return np.linspace(0.0, T, N)


def logmap_times(a, n, T, N: int) -> np.ndarray:
    """Log-mapped firing times t = T log_a(1 + (a-1) s^n), s = linspace(0, 1, N).

    a, n: (C,) (or scalars); T: scalar or (C,) (s). Returns (C, N); a = 1 gives the limit T s^n.
    """
    a = np.atleast_1d(np.asarray(a, dtype=float))[:, None]
    n = np.atleast_1d(np.asarray(n, dtype=float))[:, None]
    T = np.asarray(T, dtype=float)
    T = T[:, None] if T.ndim else T
    sn = np.linspace(0.0, 1.0, N)[None, :] ** n
    am1 = a - 1.0
    # log1p keeps the ratio accurate for a near 1, where log(a) and log(1+(a-1)s^n) both vanish.
    safe = np.where(am1 == 0.0, 1.0, am1)
    frac = np.where(am1 == 0.0, sn, np.log1p(safe * sn) / np.log1p(safe))
    return T * frac


def rho_at_times(times, beta, rd0, rdT, rho_T, steps_per_arc: int = 64) -> np.ndarray:
    """Range along the line rho(t_m) (m) by fixed-step RK4, arc by arc.

    times: (C, N) with times[:, 0] = 0 (s); beta scalar or (C,). Returns (C, N), last = rho_T.
    """
    times = np.atleast_2d(np.asarray(times, dtype=float))
    C, N = times.shape
    beta = np.asarray(beta, dtype=float)
    dr = rdT - rd0
    inv_rho = 1.0 / rho_T

    def f(rho):
        sig = rho * inv_rho
        return rd0 + dr * sig * np.exp(beta * (sig - 1.0))

    out = np.empty((C, N))
    rho = np.zeros(C)
    out[:, 0] = rho
    for m in range(N - 1):
        h = (times[:, m + 1] - times[:, m]) / steps_per_arc
        h2 = 0.5 * h
        h6 = h / 6.0
        for _ in range(steps_per_arc):
            k1 = f(rho)
            k2 = f(rho + h2 * k1)
            k3 = f(rho + h2 * k2)
            k4 = f(rho + h * k3)
            rho = rho + h6 * (k1 + 2.0 * (k2 + k3) + k4)
        out[:, m + 1] = rho
    # beta was solved so that the line ends at rT at T; pin it to remove the RK4 residual.
    out[:, -1] = rho_T
    return out


# ---------------------------------------------------------------------------------------------
# Impulses and constraints
# ---------------------------------------------------------------------------------------------


def line_geometry(r0, v0, rT, vT):
    """Unit direction u (3,), length rho_T (m) and boundary range rates rd0, rdT (m/s)."""
    r0, v0, rT, vT = (np.asarray(x, dtype=float) for x in (r0, v0, rT, vT))
    d = rT - r0
    rho_T = float(np.linalg.norm(d))
    u = d / rho_T
    return u, rho_T, float(v0 @ u), float(vT @ u)


def default_axis(r0, rT) -> np.ndarray:
    """Approach axis: the far end of the line (larger of |r0|, |rT|), normalised."""
    r0, rT = np.asarray(r0, dtype=float), np.asarray(rT, dtype=float)
    far = r0 if np.linalg.norm(r0) >= np.linalg.norm(rT) else rT
    return far / np.linalg.norm(far)


def evaluate(
    r0,
    v0,
    rT,
    vT,
    n,
    times,
    beta,
    steps_per_arc: int = 64,
    fov_samples: int = 64,
    axis=None,
) -> dict:
    """Impulses and constraint measures for C candidate firing-time grids.

    r0, rT (3,) m; v0, vT (3,) m/s; n rad/s; times (C, N) s with times[:, 0] = 0 and
    times[:, -1] = T; beta scalar or (C,). Returns dict of arrays: dv (C, N, 3) m/s,
    dv_norm (C, N), total_dv (C,), max_fov_deg (C,) (angle to ``axis``, sampled on
    ``fov_samples`` points per arc, both ends included), min_gap (C,) s, largest_dv (C,).
    """
    r0, v0, rT, vT = (np.asarray(x, dtype=float) for x in (r0, v0, rT, vT))
    times = np.atleast_2d(np.asarray(times, dtype=float))
    C = times.shape[0]
    u, rho_T, rd0, rdT = line_geometry(r0, v0, rT, vT)
    e = default_axis(r0, rT) if axis is None else np.asarray(axis, dtype=float)
    e = e / np.linalg.norm(e)

    rho = rho_at_times(times, beta, rd0, rdT, rho_T, steps_per_arc)
    r = r0 + rho[..., None] * u  # (C, N, 3)
    dt = np.diff(times, axis=1)  # (C, N-1)

    prr, prv, pvr, pvv = _cw_blocks(n, dt)  # (C, N-1, 3, 3)
    r_m, r_next = r[:, :-1], r[:, 1:]
    rhs = r_next - np.einsum("cmij,cmj->cmi", prr, r_m)
    v_plus = np.linalg.solve(prv, rhs[..., None])[..., 0]  # (C, N-1, 3)
    v_minus_next = np.einsum("cmij,cmj->cmi", pvr, r_m) + np.einsum("cmij,cmj->cmi", pvv, v_plus)

    v_plus_all = np.concatenate([v_plus, np.broadcast_to(vT, (C, 1, 3))], axis=1)
    v_minus_all = np.concatenate([np.broadcast_to(v0, (C, 1, 3)), v_minus_next], axis=1)
    dv = v_plus_all - v_minus_all
    dv_norm = np.linalg.norm(dv, axis=-1)

    max_ang = _max_fov_angle(n, dt, r_m, v_plus, e, fov_samples)
    return {
        "dv": dv,
        "dv_norm": dv_norm,
        "total_dv": dv_norm.sum(axis=1),
        "max_fov_deg": np.degrees(max_ang),
        "min_gap": dt.min(axis=1),
        "largest_dv": dv_norm.max(axis=1),
    }


# ---------------------------------------------------------------------------------------------
# Scenarios and scipy-optimiser helpers
# ---------------------------------------------------------------------------------------------


def paper_approach() -> dict:
    """The paper's approach case (MODEL.md section 7), constraints of cases 2 and 3."""
    return {
        "r0": np.array([10000.0, 0.0, 0.0]),
        "v0": np.array([-10.0, 0.0, 0.0]),
        "rT": np.array([150.0, 0.0, 0.0]),
        "vT": np.array([-0.1, 0.0, 0.0]),
        "n": mean_motion(400e3),
        "T": 4581.91,
        "N": 6,
        "fov_deg": 40.0,
        "min_gap": 100.0,
        "max_dv": 15.0,
    }


def paper_departure() -> dict:
    """The paper's departure case (MODEL.md section 7); no gap or impulse limits are given."""
    return {
        "r0": np.array([150.0, 0.0, 0.0]),
        "v0": np.array([0.1, 0.0, 0.0]),
        "rT": np.array([10000.0, 0.0, 0.0]),
        "vT": np.array([10.0, 0.0, 0.0]),
        "n": mean_motion(400e3),
        "T": 6000.0,
        "N": 6,
        "fov_deg": 40.0,
        "min_gap": 0.0,
        "max_dv": np.inf,
    }


def scenario_beta(sc: dict) -> float:
    """beta for scenario ``sc`` (uses sc['beta'] if given, else solves for sc['T'])."""
    if "beta" in sc:
        return float(sc["beta"])
    _, rho_T, rd0, rdT = line_geometry(sc["r0"], sc["v0"], sc["rT"], sc["vT"])
    return _solve_beta_cached(float(sc["T"]), rd0, rdT, rho_T)


def evaluate_scenario(sc: dict, times, **kw) -> dict:
    """``evaluate`` for a scenario dict and times (C, N) or (N,)."""
    return evaluate(
        sc["r0"],
        sc["v0"],
        sc["rT"],
        sc["vT"],
        sc["n"],
        times,
        scenario_beta(sc),
        axis=sc.get("axis"),
        **kw,
    )


def _full_times(x, sc: dict) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.concatenate([[0.0], x, [float(sc["T"])]])[None, :]


def fuel_and_constraints(x, sc: dict, steps_per_arc: int = 64, fov_samples: int = 64):
    """Fuel (m/s) and constraint margins for interior times x (N-2,) s.

    Returns (total_dv, g) with g = [min_gap - tau (s), fov/2 - max angle (deg),
    dv_max - largest dv (m/s)]; every entry >= 0 when feasible.
    """
    res = evaluate_scenario(sc, _full_times(x, sc), steps_per_arc=steps_per_arc, fov_samples=fov_samples)
    g = np.array(
        [
            res["min_gap"][0] - sc["min_gap"],
            0.5 * sc["fov_deg"] - res["max_fov_deg"][0],
            sc["max_dv"] - res["largest_dv"][0],
        ]
    )
    return float(res["total_dv"][0]), g


def objective_interior(x, sc: dict, penalty: float = 0.0, steps_per_arc: int = 64, fov_samples: int = 64) -> float:
    """Total dv (m/s) for interior times x, plus penalty * sum(violation^2) when penalty > 0.

    Returns 1e6 for an arc that cannot be targeted (singular Prv, e.g. a zero gap), so that
    derivative-free optimisers can step over it.
    """
    try:
        fuel, g = fuel_and_constraints(x, sc, steps_per_arc, fov_samples)
    except np.linalg.LinAlgError:
        return 1e6
    if not np.isfinite(fuel):
        return 1e6
    if penalty > 0.0:
        fuel += penalty * float(np.sum(np.minimum(g, 0.0) ** 2))
    return fuel


def slsqp_constraints(sc: dict, steps_per_arc: int = 64, fov_samples: int = 64) -> list:
    """Inequality constraints (fun(x) >= 0) on interior times x for scipy SLSQP/COBYLA.

    Gaps are given one per arc (linear, exact jacobian); FOV and largest-impulse use the
    sampled trajectory.
    """
    N = int(sc["N"])
    T = float(sc["T"])
    tau = float(sc["min_gap"])
    # gaps = D @ [0, x, T]: build the linear map on x and the constant part once.
    D = np.diff(np.eye(N), axis=0)  # (N-1, N)
    A = D[:, 1:-1]
    b = D[:, -1] * T - tau

    def gaps(x):
        return A @ np.asarray(x, dtype=float) + b

    def fov(x):
        return np.array([fuel_and_constraints(x, sc, steps_per_arc, fov_samples)[1][1]])

    def big_dv(x):
        return np.array([fuel_and_constraints(x, sc, steps_per_arc, fov_samples)[1][2]])

    return [
        {"type": "ineq", "fun": gaps, "jac": lambda x: A},
        {"type": "ineq", "fun": fov},
        {"type": "ineq", "fun": big_dv},
    ]
