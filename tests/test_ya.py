"""Yamanaka-Ankersen relative motion (_ya.py): the Kepler solve, the closed-form fundamental
matrix and its inverse, e = 0 against CW, and the STM against two inertial two-body orbits
integrated by scipy (DOP853, rtol 1e-12) and transformed to LVLH."""

import jax
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import glideslope_jax as gs
from glideslope_jax import cw_stm, mean_motion
from glideslope_jax._cw import MU_EARTH, R_EARTH
from glideslope_jax._kepler import eccentric_anomaly, true_anomaly, true_anomaly_trig
from glideslope_jax._orbit import MAX_SEMI_MAJOR_AXIS
from glideslope_jax._ya import ya_fundamental, ya_fundamental_inverse, ya_stm

jax.config.update("jax_enable_x64", True)

_stm = jax.jit(ya_stm)
# The Kepler solve as the library runs it, inside a compiled program (eagerly its loop
# compiled operation by operation, for each shape: about 7 s of the suite).
_kepler = jax.jit(eccentric_anomaly)
_kepler_grad = jax.jit(jax.grad(eccentric_anomaly, argnums=(0, 1)))


@pytest.mark.parametrize("e", [0.0, 0.1, 0.5, 0.8, 0.95, 0.99])
def test_kepler_solve_and_its_derivative(e):
    M = np.linspace(-np.pi, np.pi, 1001)
    E = np.asarray(_kepler(M, e))
    assert np.max(np.abs(E - e * np.sin(E) - M)) < 4 * np.finfo(float).eps * np.pi
    # Against Newton's iteration in extended precision (long double where the platform has it).
    ref, Ml, el = E.astype(np.longdouble), M.astype(np.longdouble), np.longdouble(e)
    for _ in range(6):
        ref = ref - (ref - el * np.sin(ref) - Ml) / (1 - el * np.cos(ref))
    assert float(np.max(np.abs(E - ref))) < 2.5e-15
    h = 1e-6
    for m in (-2.0, 0.3, 1.7):
        dM, de = _kepler_grad(m, e)
        fd_M = (_kepler(m + h, e) - _kepler(m - h, e)) / (2 * h)
        assert float(dM) == pytest.approx(float(fd_M), rel=1e-7)
        if e > 0:
            fd_e = (_kepler(m, e + h) - _kepler(m, e - h)) / (2 * h)
            assert float(de) == pytest.approx(float(fd_e), rel=1e-7)


def test_kepler_solve_at_the_largest_eccentricity_an_orbit_can_have():
    """A target orbit's perigee is at least the Earth's radius and its semi-major axis at most
    MAX_SEMI_MAJOR_AXIS, so e <= 1 - R_EARTH / MAX_SEMI_MAJOR_AXIS (0.9936): there the
    four Danby steps stay within 1e-12 rad of Newton's iteration in extended precision
    (6.4e-13 measured, against 2.5e-15 up to e = 0.99), near perigee included."""
    e_max = 1.0 - R_EARTH / MAX_SEMI_MAJOR_AXIS
    gs.TargetOrbit.create(e_max - 1e-9, perigee_altitude=0.0)
    with pytest.raises(ValueError, match="semi-major axis must be at most"):
        gs.TargetOrbit.create(e_max + 1e-6, perigee_altitude=0.0)
    M = np.concatenate([np.linspace(-np.pi, np.pi, 20001), np.linspace(-1e-3, 1e-3, 2001)])
    E = np.asarray(_kepler(M, e_max))
    ref, Ml, el = E.astype(np.longdouble), M.astype(np.longdouble), np.longdouble(e_max)
    for _ in range(8):
        ref = ref - (ref - el * np.sin(ref) - Ml) / (1 - el * np.cos(ref))
    assert float(np.max(np.abs(E - ref))) < 1e-12


def test_true_anomaly_is_continuous_and_keplerian():
    e, a = 0.3, 9e6
    t = np.linspace(0.0, 3 * 2 * np.pi * np.sqrt(a**3 / MU_EARTH), 4001)
    th = np.asarray(true_anomaly(t, e, a, 1.0))
    assert th[0] == pytest.approx(1.0, abs=1e-12)
    for th0 in (-3.0, 3.1, 4.0, 7.5, -9.0):  # any revolution and half of the orbit
        assert float(true_anomaly(0.0, e, a, th0)) == pytest.approx(th0, abs=1e-12)
    assert np.all(np.diff(th) > 0)  # no jumps of -2 pi
    # d theta / dt = h / r^2 = sqrt(mu p) (1 + e cos theta)^2 / p^2
    p = a * (1 - e * e)
    rate = np.sqrt(MU_EARTH / p**3) * (1 + e * np.cos(th)) ** 2
    fd = np.gradient(th, t)
    assert np.max(np.abs(fd[1:-1] - rate[1:-1]) / rate[1:-1]) < 1e-5


_trig = jax.jit(true_anomaly_trig)
# Each output's derivatives in (t, e, a, theta0), forward mode as the Newton stage's passes.
_trig_jac = jax.jit(jax.vmap(jax.jacfwd(lambda *x: jax.numpy.stack(true_anomaly_trig(*x)), argnums=(0, 1, 2, 3)),
                             in_axes=(0, None, None, None)))  # fmt: skip


@pytest.mark.parametrize("e", [0.0, 0.3, 0.8, 0.95])
def test_true_anomaly_trig_is_the_sine_and_cosine_of_the_true_anomaly(e):
    """(sin, cos) of the anomaly from E without the anomaly itself: against Kepler's equation
    solved in extended precision and the half-angle formula for theta, over three
    revolutions from three starting anomalies; derivatives against central differences."""
    a = 9e6
    period = 2 * np.pi * np.sqrt(a**3 / MU_EARTH)
    t = np.linspace(-0.4 * period, 3 * period, 3001)
    for th0 in (0.0, 2.0, -3.0):
        sn, cs = (np.asarray(x) for x in _trig(t, e, a, th0))
        # The reference: M from theta0 and t in long double, Newton on Kepler's equation, theta.
        el, al = np.longdouble(e), np.longdouble(a)
        E0 = 2 * np.arctan2(
            np.sqrt(1 - el) * np.sin(np.longdouble(th0) / 2), np.sqrt(1 + el) * np.cos(np.longdouble(th0) / 2)
        )
        M = E0 - el * np.sin(E0) + np.sqrt(np.longdouble(MU_EARTH) / al**3) * t.astype(np.longdouble)
        E = M.copy()
        for _ in range(60):
            E = E - (E - el * np.sin(E) - M) / (1 - el * np.cos(E))
        th = 2 * np.arctan2(np.sqrt(1 + el) * np.sin(E / 2), np.sqrt(1 - el) * np.cos(E / 2))
        # The library's M rounds in float64 (an ulp of |M|), which d theta / dM
        # = (1 + e cos theta)^2 / (1 - e^2)^1.5 magnifies; the solve adds about 1e-15 (above).
        rate = (1 + el * np.cos(th)) ** 2 / (1 - el * el) ** 1.5
        tol = 4 * np.finfo(float).eps * (1 + np.abs(M)) * rate + 2e-15
        assert np.all(np.abs(sn - np.sin(th)) < tol) and np.all(np.abs(cs - np.cos(th)) < tol)
        # The same to rounding as sin and cos of true_anomaly.
        th_lib = np.asarray(true_anomaly(t, e, a, th0))
        assert float(np.max(np.abs(sn - np.sin(th_lib)) + np.abs(cs - np.cos(th_lib)))) < 1e-14
    t5 = np.array([-300.0, 100.0, 2000.0, 0.7 * period, 2.2 * period])
    x0 = (e, a, 2.0)
    J = np.asarray(jax.numpy.stack(_trig_jac(t5, *x0), axis=-1))  # (5, 2, 4)
    for k, h in enumerate((1e-2, 1e-6, 1.0, 1e-6)):
        if k == 1 and e == 0.0:
            continue  # e = 0 is the edge of the orbits: no central difference there
        up, dn = list(x0), list(x0)
        if k == 0:
            fd = (np.stack(_trig(t5 + h, *x0)) - np.stack(_trig(t5 - h, *x0))) / (2 * h)
        else:
            up[k - 1] += h
            dn[k - 1] -= h
            fd = (np.stack(_trig(t5, *up)) - np.stack(_trig(t5, *dn))) / (2 * h)
        scale = np.max(np.abs(fd)) + 1e-30
        assert float(np.max(np.abs(J[:, :, k].T - fd))) < 1e-6 * scale, k


@pytest.mark.parametrize("e", [0.0, 0.1, 0.5, 0.7])
def test_fundamental_matrix_solves_tschauner_hempel_and_inverse_is_exact(e):
    th = np.linspace(-3.0, 3.0, 13)
    P, Q = np.asarray(ya_fundamental(th, 0 * th, e)), np.asarray(ya_fundamental_inverse(th, e))
    assert np.max(np.abs(Q @ P - np.eye(4))) < 1e-14
    # Each column solves x~'' = 2 z~', z~'' = 3 z~ / rho - 2 x~' with dJ/dtheta = 1 / rho^2.
    J0, h = 0.4, 1e-5
    rho = 1 + e * np.cos(th)

    def F(t, J):
        return np.asarray(ya_fundamental(t, J, e))

    dP = (F(th + h, J0 + h / rho**2) - F(th - h, J0 - h / rho**2)) / (2 * h)
    A = np.zeros((len(th), 4, 4))
    A[:, 0, 2] = A[:, 1, 3] = 1.0
    A[:, 2, 3] = 2.0
    A[:, 3, 1], A[:, 3, 2] = 3.0 / rho, -2.0
    np.testing.assert_allclose(dP, A @ F(th, J0 + 0 * th), rtol=0, atol=1e-7)


def test_circular_orbit_gives_cw_exactly():
    a = R_EARTH + 400e3
    n = mean_motion(400e3)
    for t0, t1, th0 in [(0.0, 1000.0, 0.3), (500.0, 4581.91, 2.0), (100.0, 20000.0, -1.0)]:
        P = np.asarray(_stm(t0, t1, 0.0, a, th0))
        C = np.asarray(cw_stm(n, t1 - t0))
        np.testing.assert_allclose(P, C, rtol=1e-12, atol=1e-12 * np.max(np.abs(C)))


def test_transitions_compose():
    e, a, th0 = 0.35, 1.1e7, 0.7
    P02 = np.asarray(_stm(100.0, 5100.0, e, a, th0))
    P12 = np.asarray(_stm(2000.0, 5100.0, e, a, th0))
    P01 = np.asarray(_stm(100.0, 2000.0, e, a, th0))
    np.testing.assert_allclose(P12 @ P01, P02, rtol=0, atol=1e-10 * np.max(np.abs(P02)))


# ---- against the nonlinear two-body truth -------------------------------------------------


def _target(a, e, th):
    p = a * (1 - e * e)
    R = p / (1 + e * np.cos(th)) * np.array([np.cos(th), np.sin(th), 0.0])
    V = np.sqrt(MU_EARTH / p) * np.array([-np.sin(th), e + np.cos(th), 0.0])
    return R, V


def _frame(R, V):
    # MODEL.md's LVLH: z toward the Earth, y opposite the orbit normal, x = y cross z.
    H = np.cross(R, V)
    z, y = -R / np.linalg.norm(R), -H / np.linalg.norm(H)
    return np.stack([np.cross(y, z), y, z]), H / np.dot(R, R)


def _two_body(_, s):
    return np.concatenate([s[3:], -MU_EARTH * s[:3] / np.linalg.norm(s[:3]) ** 3])


def _truth(a, e, th0, x0, t1):
    R, V = _target(a, e, th0)
    C, w = _frame(R, V)
    d = C.T @ x0[:3]
    chaser = np.concatenate([R + d, V + C.T @ x0[3:] + np.cross(w, d)])
    kw = dict(method="DOP853", rtol=1e-12, atol=1e-9)
    tgt = solve_ivp(_two_body, (0.0, t1), np.concatenate([R, V]), **kw).y[:, -1]
    chs = solve_ivp(_two_body, (0.0, t1), chaser, **kw).y[:, -1]
    C, w = _frame(tgt[:3], tgt[3:])
    d = chs[:3] - tgt[:3]
    return np.concatenate([C @ d, C @ (chs[3:] - tgt[3:] - np.cross(w, d))])


@pytest.mark.parametrize("e", [0.05, 0.15, 0.35, 0.7])
@pytest.mark.parametrize("th0", [0.0, 2.5])
def test_stm_against_two_body_truth_is_second_order(e, th0):
    """The STM's error against the exact relative motion is the linearisation's only: it
    falls 4x when the initial separation (and velocity) halves."""
    a = (R_EARTH + 400e3) / (1 - e)  # perigee at 400 km altitude
    x0 = np.array([600.0, 50.0, -150.0, -0.2, 0.02, 0.05])  # m, m/s
    P = np.asarray(_stm(0.0, 2500.0, e, a, th0))
    errs = [np.linalg.norm(_truth(a, e, th0, s * x0, 2500.0)[:3] - (P @ (s * x0))[:3]) for s in (1.0, 0.5)]
    assert 3.9 < errs[0] / errs[1] < 4.1, errs
    # ... and it is small against the separation covered (about 0.1-1 km here).
    assert errs[0] < 0.5
