"""Bad input raises ValueError naming the offending field (errors read "field: ...")."""

import math

import numpy as np
import pytest

import glideslope_jax as g

R0, V0, RT, VT = [10000.0, 0, 0], [-10.0, 0, 0], [150.0, 0, 0], [-0.1, 0, 0]
T = 4581.91
TIMES = [0.0, 1408.8, 2548.34, 3389.33, 4045.95, T]


@pytest.fixture(scope="module")
def period(scn):
    return 2 * math.pi / float(scn.mean_motion)


def test_glideslope_error_is_value_error():
    assert issubclass(g.GlideslopeError, ValueError)


# ---- durations out of reach -----------------------------------------------------------------


@pytest.mark.parametrize("duration", [500.0, 985.0, 0.0, -100.0])
def test_approach_duration_too_short(duration):
    # An approach needs T > rho_T / rhodot_0 = 985 s.
    with pytest.raises(ValueError, match="^duration"):
        g.Scenario.create(R0, V0, RT, VT, duration)


@pytest.mark.parametrize("duration", [98500.0, 2e5])
def test_departure_duration_too_long(duration):
    # A departure needs T < rho_T / rhodot_0 = 98500 s.
    with pytest.raises(ValueError, match="^duration"):
        g.Scenario.create(RT, [0.1, 0, 0], R0, [10.0, 0, 0], duration)
    with pytest.raises(ValueError, match="^duration"):
        g.paper_departure(duration=duration)


def test_reachable_durations_are_accepted():
    assert float(g.Scenario.create(R0, V0, RT, VT, 986.0).duration) == 986.0
    assert float(g.paper_departure(duration=98000.0).duration) == 98000.0


def test_evaluate_times_ending_out_of_reach(scn):
    # evaluate takes T from times[-1]; an unreachable last time must be reported as such.
    with pytest.raises(ValueError, match="unreachable_duration|duration"):
        g.evaluate(scn, [0.0, 250.0, 500.0])
    dep = g.paper_departure()
    with pytest.raises(ValueError, match="unreachable_duration|duration"):
        g.evaluate(dep, [0.0, 4e4, 1e5])


# ---- the ideal line and its range rates -----------------------------------------------------


def test_r0_equals_rT():
    with pytest.raises(ValueError, match="^rT"):
        g.Scenario.create(R0, V0, R0, VT, T)


@pytest.mark.parametrize("v0", [[10.0, 0, 0], [0.0, 0, 0], [0.0, 3.0, 0.0]])
def test_rhodot_0_not_positive(v0):
    with pytest.raises(ValueError, match="^v0"):
        g.Scenario.create(R0, v0, RT, VT, T)


@pytest.mark.parametrize("vT", [[0.1, 0, 0], [0.0, 0, 0], [0.0, 0.0, -0.2]])
def test_rhodot_T_not_positive(vT):
    with pytest.raises(ValueError, match="^vT"):
        g.Scenario.create(R0, V0, RT, vT, T)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["r0", "v0", "rT", "vT"])
def test_non_finite_vectors(field, bad):
    args = {"r0": list(R0), "v0": list(V0), "rT": list(RT), "vT": list(VT)}
    args[field][1] = bad
    with pytest.raises(ValueError, match=f"^{field}"):
        g.Scenario.create(args["r0"], args["v0"], args["rT"], args["vT"], T)


@pytest.mark.parametrize("bad", [[1.0, 2.0], [[1.0, 2.0, 3.0]], "abc"])
def test_malformed_vector(bad):
    with pytest.raises(ValueError, match="^r0"):
        g.Scenario.create(bad, V0, RT, VT, T)


@pytest.mark.parametrize("value", [0.0, -1e-3, math.nan])
def test_mean_motion_not_positive(value):
    with pytest.raises(ValueError, match="^mean_motion"):
        g.Scenario.create(R0, V0, RT, VT, T, mean_motion=value)


# ---- firing times ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "times",
    [
        [0.0, 2000.0, 1500.0, T],  # decreasing
        [0.0, 1500.0, 1500.0, T],  # repeated
        [0.0, T, 3000.0],  # last is not the largest
    ],
)
def test_times_not_strictly_increasing(scn, times):
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, times)


@pytest.mark.parametrize("first", [10.0, -5.0])
def test_times_first_not_zero(scn, first):
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, [first, 2000.0, 3000.0, T])


def test_times_non_finite(scn):
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, [0.0, math.nan, 3000.0, T])


def test_single_time(scn):
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, [0.0])
    with pytest.raises(ValueError, match="^times"):
        g.evaluate(scn, [T])


def test_bad_times_flagged_without_throw(scn):
    plan = g.evaluate(scn, np.array([0.0, 2000.0, 1500.0, 3000.0, 4000.0, T]), throw=False)
    assert g.RESULTS(int(plan.result)) is g.RESULTS.invalid_input


# ---- singular arcs --------------------------------------------------------------------------


def test_gap_of_one_orbital_period(scn, period):
    with pytest.raises(g.GlideslopeError, match="singular_arc"):
        g.evaluate(scn, [0.0, period, period + 1000.0])
    with pytest.raises(g.GlideslopeError, match="singular_arc"):
        g.evaluate(scn, [0.0, 1000.0, 1000.0 + period])
    plan = g.evaluate(scn, np.array([0.0, period, period + 1000.0]), throw=False)
    assert g.RESULTS(int(plan.result)) is g.RESULTS.singular_arc


def test_gap_of_half_a_period_out_of_plane(period):
    # Out-of-plane motion cannot be targeted over half a period; in the plane it can.
    s3 = g.Scenario.create([9000.0, 800.0, -1200.0], [-8.9, -0.7, 1.2], [150.0, 20.0, -10.0], [-0.1, 0, 0.0], 5000.0)
    with pytest.raises(g.GlideslopeError, match="singular_arc"):
        g.evaluate(s3, [0.0, 0.5 * period, 5000.0])
    planar = g.paper_approach(duration=5000.0)
    plan = g.evaluate(planar, [0.0, 0.5 * period, 5000.0])
    assert g.RESULTS(int(plan.result)) in (g.RESULTS.ok, g.RESULTS.infeasible_constraints)


# ---- time grids: sizes and log-map parameters -----------------------------------------------


@pytest.mark.parametrize("N", [1, 0])
def test_equal_times_needs_two_impulses(N):
    with pytest.raises(ValueError, match=r"\bN\b"):
        g.equal_times(T, N)


@pytest.mark.parametrize("N", [1, 0])
def test_logmap_times_needs_two_impulses(N):
    with pytest.raises(ValueError, match=r"\bN\b"):
        g.logmap_times(T, N, 8.6, 1.3)


A_FIELD = r"^a\b|\ba:|\ba (=|<|>|must)"
N_FIELD = r"^n\b|\bn:|\bn (=|<|>|must)"


@pytest.mark.parametrize("a", [0.0, -1.0, math.nan])
def test_logmap_base_not_positive(a):
    with pytest.raises(ValueError, match=A_FIELD):
        g.logmap_times(T, 6, a, 1.3)


@pytest.mark.parametrize("n", [0.0, -1.0, math.nan])
def test_logmap_exponent_not_positive(n):
    with pytest.raises(ValueError, match=N_FIELD):
        g.logmap_times(T, 6, 8.6, n)


@pytest.mark.parametrize("a", [0.0, -2.0])
def test_logmap_bound_base_not_positive(a):
    with pytest.raises(ValueError, match=A_FIELD):
        g.logmap_n_bound(a, 6)
