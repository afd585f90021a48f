"""Perch (§VI) and grasp (§VII, §VIII-B) mission builders, and plan_mission.

The checks are computed here from the trajectory's own derivatives and the vehicle file
(offboard.config.load_vehicle), not from the planner's feasibility module:

* thrust ``u1 = m |r'' + g a3|`` (eq. 10) on a dense grid, against eps = thrust_min_n
  (§VI: "we require u1 > eps > 0") and thrust_max_n;
* tilt, the angle between ``b3 = (r'' + g a3) / |r'' + g a3|`` (eq. 9) and a3;
* at the pickup, zero acceleration makes ``b3 = a3``: the vehicle is level (§VIII-B).

plan_mission promises a trajectory "the vehicle can fly"; where a limit beyond thrust
and tilt matters (body rate, rotor speeds) the planner's check_feasibility is used too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from offboard.config import load_vehicle
from offboard.planner import METHODS, PlanError, plan
from offboard.planner.feasibility import check_feasibility
from offboard.planner.missions import grasp, perch, plan_mission
from offboard.types import FlatOutput
from tests.planner.monomial_qp import MonomialQP

VEHICLE = load_vehicle("hummingbird")


def state(t_s, position, velocity=(0, 0, 0), acceleration=(0, 0, 0), jerk=(0, 0, 0), yaw=0.0, yaw_rate=0.0) -> FlatOutput:
    f = lambda v: np.asarray(v, dtype=float)
    return FlatOutput(float(t_s), f(position), f(velocity), f(acceleration), f(jerk), np.zeros(3), float(yaw), float(yaw_rate), 0.0)


# Interrupted while flying -x, as in Fig. 8; mid-manoeuvre acceleration and jerk.
IN_FLIGHT = state(1.0, [2.0, 0.3, 1.5], velocity=[-1.0, 0.0, 0.0], acceleration=[0.2, 0.0, -0.1], jerk=[0.0, 0.3, 0.0], yaw=0.4, yaw_rate=0.1)
HOVER_HIGH = state(0.0, [0.0, 0.0, 3.0])


def dense(traj, n: int = 20001) -> np.ndarray:
    return np.linspace(traj.start_time_s, traj.end_time_s, n)


def thrust_n(traj, t) -> np.ndarray:
    a = traj.position_derivative(t, 2)
    a[:, 2] += VEHICLE.gravity_m_s2
    return VEHICLE.mass_kg * np.linalg.norm(a, axis=1)


def tilt_rad(traj, t) -> np.ndarray:
    a = traj.position_derivative(t, 2)
    a[:, 2] += VEHICLE.gravity_m_s2
    return np.arccos(np.clip(a[:, 2] / np.linalg.norm(a, axis=1), -1.0, 1.0))


def osqp_samples(traj, samples: int = 12) -> np.ndarray:
    taus = np.linspace(0.0, 1.0, samples)
    return np.concatenate([traj.times_s[i] + taus * traj.durations_s[i] for i in range(traj.n_segments)])


def assert_state(traj, t, position=None, velocity=None, acceleration=None, jerk=None, tol=1e-9):
    for k, want in enumerate((position, velocity, acceleration, jerk)):
        if want is not None:
            got = traj.position_derivative(t, k)
            assert np.max(np.abs(got - np.asarray(want, float))) <= tol, (k, got, want)


def assert_flyable(traj, n: int = 20001) -> None:
    """Thrust in [eps, max] and tilt <= max on a dense grid (here), and the planner's full check."""
    t = dense(traj, n)
    u1 = thrust_n(traj, t)
    assert np.min(u1) >= VEHICLE.thrust_min_n, np.min(u1)  # never below eps (§VI), not even between samples
    assert np.max(u1) <= VEHICLE.thrust_max_n, np.max(u1)
    assert np.max(tilt_rad(traj, t)) <= VEHICLE.max_tilt_rad
    report = check_feasibility(traj.sample(np.linspace(traj.start_time_s, traj.end_time_s, 801)), VEHICLE)
    assert report.feasible, str(report)


# --- perch ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_perch_meets_its_boundary_conditions(method):
    """GIVEN the in-flight state of Fig. 8 (moving -x, accelerating, yawing) and a perch point
    WHEN the perch spec (3 s, descent 0.3 m/s, final acceleration (0, 0, -0.4)) is planned
    THEN the trajectory starts in exactly that state (position..jerk, yaw, yaw rate) and ends
    at the perch point at t0 + 3 s with velocity (0, 0, -0.3), acceleration (0, 0, -0.4),
    zero jerk and the commanded heading.
    """
    perch_point = [0.5, 0.0, 0.6]
    spec = perch(IN_FLIGHT, np.array(perch_point), duration_s=3.0, descent_speed_m_s=0.3,
                 final_acceleration_m_s2=np.array([0.0, 0.0, -0.4]), yaw_rad=-0.2)
    traj = plan(spec, method)
    t0, t1 = IN_FLIGHT.t_s, IN_FLIGHT.t_s + 3.0
    assert traj.start_time_s == t0 and traj.end_time_s == pytest.approx(t1, abs=1e-12)
    assert_state(traj, t0, IN_FLIGHT.position_m, IN_FLIGHT.velocity_m_s, IN_FLIGHT.acceleration_m_s2, IN_FLIGHT.jerk_m_s3)
    assert traj.yaw_derivative(t0, 0) == pytest.approx(0.4, abs=1e-12)
    assert traj.yaw_derivative(t0, 1) == pytest.approx(0.1, abs=1e-9)
    assert_state(traj, t1, perch_point, [0.0, 0.0, -0.3], [0.0, 0.0, -0.4], [0.0, 0.0, 0.0])
    assert traj.yaw_derivative(t1, 0) == pytest.approx(-0.2, abs=1e-9)
    assert traj.yaw_derivative(t1, 1) == pytest.approx(0.0, abs=1e-9)


def test_perch_defaults_land_level_and_keep_the_heading():
    """GIVEN a perch with default final acceleration and yaw
    WHEN planned
    THEN it arrives with zero acceleration (b3 = a3: level at contact) and the start yaw.
    """
    traj = plan(perch(IN_FLIGHT, np.array([0.5, 0.0, 0.6]), duration_s=3.0))
    t1 = traj.end_time_s
    assert_state(traj, t1, velocity=[0.0, 0.0, -0.3], acceleration=[0.0, 0.0, 0.0])
    assert traj.yaw_derivative(t1, 0) == pytest.approx(IN_FLIGHT.yaw_rad, abs=1e-9)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("duration_s", [3.0, 1.0, 0.7])
def test_planned_perch_mission_is_flyable(method, duration_s):
    """GIVEN a perch from the in-flight state 1.5 m along and 0.9 m down, asked in 3, 1 or 0.7 s
    WHEN plan_mission plans it with any method
    THEN the result never goes faster than asked, keeps u1 >= eps (and <= max) and tilt
    within the limit on a dense grid, passes the full feasibility check, and still meets
    the perch boundary conditions at its (possibly stretched) end time.
    """
    spec = perch(IN_FLIGHT, np.array([0.5, 0.0, 0.6]), duration_s=duration_s)
    traj = plan_mission(spec, method, VEHICLE)
    assert traj.duration_s >= duration_s * (1 - 1e-12)
    assert_flyable(traj)
    assert_state(traj, traj.end_time_s, [0.5, 0.0, 0.6], [0.0, 0.0, -0.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_an_easy_perch_is_not_slowed_down():
    """GIVEN a perch in 3 s that the vehicle can fly as asked
    WHEN plan_mission plans it (Euler-Lagrange)
    THEN the duration stays 3 s.
    """
    traj = plan_mission(perch(IN_FLIGHT, np.array([0.5, 0.0, 0.6]), duration_s=3.0), "euler-lagrange", VEHICLE)
    assert traj.duration_s == pytest.approx(3.0, rel=1e-12)


def test_a_fast_vertical_perch_needs_more_time_to_keep_thrust_above_eps():
    """GIVEN a 2 m straight drop from hover to a perch in 1.2 s
    WHEN planned as asked (Euler-Lagrange), and by plan_mission
    THEN as asked u1 falls below eps (near free fall: the paper's §VI warning), while
    plan_mission's trajectory is longer and keeps u1 >= eps on a dense grid.
    """
    spec = perch(HOVER_HIGH, np.array([0.0, 0.0, 1.0]), duration_s=1.2)
    raw = plan(spec, "euler-lagrange")
    assert np.min(thrust_n(raw, dense(raw))) < VEHICLE.thrust_min_n
    traj = plan_mission(spec, "euler-lagrange", VEHICLE)
    assert traj.duration_s > 1.2
    assert_flyable(traj)


def test_osqp_perch_imposes_eps_at_its_samples():
    """GIVEN the same 2 m drop in 1.2 s, planned by OSQP with the spec's limits.thrust
    WHEN the thrust is evaluated at OSQP's sample points (12 per segment)
    THEN u1 >= eps there (the constraint is active: as asked the closed form goes below),
    the boundary conditions still hold, the cost exceeds the unconstrained one, and every
    dip below eps between samples is reported in limit_violations with its true value.
    """
    spec = perch(HOVER_HIGH, np.array([0.0, 0.0, 1.0]), duration_s=1.2)
    free = plan(spec, "euler-lagrange")
    traj = plan(spec, "osqp")
    u1 = thrust_n(traj, osqp_samples(traj))
    assert np.min(u1) >= VEHICLE.thrust_min_n - 1e-6
    assert_state(traj, traj.end_time_s, [0.0, 0.0, 1.0], [0.0, 0.0, -0.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert_state(traj, traj.start_time_s, [0.0, 0.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert traj.cost > free.cost * (1 + 1e-3)
    t = dense(traj)
    dips = thrust_n(traj, t) < VEHICLE.thrust_min_n - 1e-6
    assert bool(np.any(dips)) == any("thrust" in v[1] for v in traj.limit_violations)
    for t_s, quantity, value, limit in traj.limit_violations:
        assert "thrust" in quantity
        assert thrust_n(traj, np.array([t_s]))[0] == pytest.approx(value, rel=1e-9)
        assert value < limit == VEHICLE.thrust_min_n


def _cvxopt_z_with_thrust_floor(spec: dict, degree: int, samples: int = 12):
    """The z problem of a vertical perch with u1 >= eps, written in monomials of tau
    (MonomialQP): min snap integral, pins, continuity up to jerk, and m (r''_z + g) >= eps at
    `samples` points per segment (on a vertical line u1 = m (r''_z + g)); solved by cvxopt.
    Returns (status, cost, coeffs (n, degree + 1))."""
    qp = MonomialQP(spec, 2, degree)
    floor = VEHICLE.thrust_min_n / VEHICLE.mass_kg - VEHICLE.gravity_m_s2
    G = [-qp.row(i, 2, tau) for i in range(qp.n) for tau in np.linspace(0.0, 1.0, samples)]
    return qp.solve(G, [-floor] * len(G))


@pytest.mark.parametrize("order", [9, 11])
def test_osqp_thrust_floor_is_the_optimum_cvxopt_finds(order):
    """GIVEN the 2 m vertical perch in 1.2 s (x = y = 0 throughout) with limits.thrust
    WHEN planned by OSQP (thrust couples the axes: its stacked problem), and the z problem
    with the floor m (r''_z + g) >= eps at the samples is solved here by cvxopt
    THEN the upper thrust bound is inactive (u1 < thrust_max cos 30 deg; the 26 cube
    face/edge/corner normals of its inner polytope are within 28 deg of every direction),
    cvxopt reports an optimum, and the OSQP cost and z trajectory equal cvxopt's (1e-6
    relative, 1e-5 m); x and y stay zero.
    """
    spec = perch(HOVER_HIGH, np.array([0.0, 0.0, 1.0]), duration_s=1.2, order=order)
    traj = plan(spec, "osqp")
    assert np.max(thrust_n(traj, dense(traj))) < math.cos(math.radians(30.0)) * VEHICLE.thrust_max_n
    status, cost, coeffs = _cvxopt_z_with_thrust_floor(spec, order)
    assert status == "optimal"
    assert traj.cost == pytest.approx(cost, rel=1e-6)
    tau = np.linspace(0.0, 1.0, 401)
    for seg in range(traj.n_segments):
        ours = np.polynomial.Polynomial(traj.position_coeffs[seg, :, 2])(tau)
        assert np.max(np.abs(ours - np.polynomial.Polynomial(coeffs[seg])(tau))) <= 1e-5
        assert np.max(np.abs(traj.position_coeffs[seg, :, :2])) <= 1e-12


def test_osqp_refuses_a_fully_pinned_perch_that_breaks_the_thrust_floor():
    """GIVEN the 2 m vertical perch in 1.2 s at order 7: both ends pin position..jerk, so the
    single segment is fixed completely, and as fixed its thrust falls to ~0.01 N < eps
    WHEN planned by OSQP with the spec's limits.thrust
    THEN PlanError (limits: infeasible), as for a fully pinned segment breaking a velocity
    bound; never a trajectory below eps at OSQP's own sample points.
    """
    spec = perch(HOVER_HIGH, np.array([0.0, 0.0, 1.0]), duration_s=1.2, order=7)
    fixed = plan(spec, "euler-lagrange")
    assert np.min(thrust_n(fixed, osqp_samples(fixed))) < VEHICLE.thrust_min_n
    with pytest.raises(PlanError, match=r"^limits(\.thrust)?: infeasible"):
        plan(spec, "osqp")


@pytest.mark.parametrize(
    "kwargs,field",
    [({"duration_s": 0.0}, "duration_s"), ({"duration_s": -1.0}, "duration_s"),
     ({"duration_s": 2.0, "descent_speed_m_s": -0.1}, "descent_speed_m_s")],
)
def test_perch_refuses_bad_arguments(kwargs, field):
    """GIVEN a non-positive duration or a negative descent speed
    WHEN the perch spec is built
    THEN PlanError whose message starts with the argument's name.
    """
    with pytest.raises(PlanError, match=rf"^{field}:"):
        perch(IN_FLIGHT, np.array([0.5, 0.0, 0.6]), **kwargs)


# --- grasp ------------------------------------------------------------------------------


PAPER_START = state(0.0, [0.0, 0.0, 1.5])


def paper_grasp(**kwargs) -> dict:
    """§VIII-B: start and final at the same height 3 m apart along +a1, pickup 1 m lower midway."""
    return grasp(PAPER_START, np.array([1.5, 0.0, 0.5]), np.array([3.0, 0.0, 1.5]), pickup_time_s=2.0, final_time_s=2.0, **kwargs)


@pytest.mark.parametrize("method", METHODS)
def test_grasp_pickup_is_level_and_moving_along_plus_a1(method):
    """GIVEN the paper's grasp (start and final point along +a1), default pickup speed 0.5 m/s
    WHEN planned
    THEN at t = 2 s the vehicle is at the pickup point with velocity (0.5, 0, 0), zero
    acceleration and jerk, so b3 = (r'' + g a3)/|r'' + g a3| = a3 (level) and b3 is not
    rotating; it ends at rest at the final point at t = 4 s.
    """
    traj = plan(paper_grasp(), method)
    assert_state(traj, 2.0, [1.5, 0.0, 0.5], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    a = traj.position_derivative(2.0, 2) + np.array([0.0, 0.0, VEHICLE.gravity_m_s2])
    b3 = a / np.linalg.norm(a)
    assert np.max(np.abs(b3 - [0.0, 0.0, 1.0])) <= 1e-9
    assert traj.end_time_s == pytest.approx(4.0, abs=1e-12)
    assert_state(traj, 4.0, [3.0, 0.0, 1.5], [0, 0, 0], [0, 0, 0], [0, 0, 0])
    assert traj.n_segments == 2  # one problem through the pickup (§VII), not two glued ones


def test_grasp_default_pickup_velocity_follows_the_horizontal_approach_direction():
    """GIVEN a grasp whose final point lies 3 m east and 4 m north of the start (and higher)
    WHEN the spec is built with pickup speed 0.5 m/s
    THEN the pickup velocity is 0.5 m/s along the horizontal start-to-final direction,
    (0.3, 0.4, 0), and a final point straight above the start gives +a1.
    """
    spec = grasp(PAPER_START, np.array([1.0, 2.0, 0.8]), np.array([3.0, 4.0, 2.5]), pickup_time_s=2.0, final_time_s=1.5)
    traj = plan(spec)
    assert_state(traj, 2.0, velocity=[0.3, 0.4, 0.0])
    above = grasp(PAPER_START, np.array([0.5, 0.0, 1.0]), np.array([0.0, 0.0, 2.5]), pickup_time_s=2.0, final_time_s=1.5)
    assert_state(plan(above), 2.0, velocity=[0.5, 0.0, 0.0])


def test_grasp_explicit_pickup_velocity_and_yaw_are_used():
    """GIVEN a grasp with pickup velocity (0.4, 0, -0.1) m/s and yaw 3.0 rad from a start
    yaw of -3.0 rad
    WHEN planned
    THEN the pickup velocity is exactly that, and yaw turns the short way: at the pickup it
    is -3.0 - 0.283 rad (= 3.0 modulo 2 pi), never far from there (not the 6 rad long way).
    """
    start = state(0.0, [0.0, 0.0, 1.5], yaw=-3.0)
    spec = grasp(start, np.array([1.5, 0.0, 0.5]), np.array([3.0, 0.0, 1.5]), pickup_time_s=2.0, final_time_s=2.0,
                 pickup_velocity_m_s=np.array([0.4, 0.0, -0.1]), yaw_rad=3.0)
    traj = plan(spec)
    assert_state(traj, 2.0, velocity=[0.4, 0.0, -0.1], acceleration=[0, 0, 0])
    assert traj.yaw_derivative(2.0, 0) == pytest.approx(-3.0 - (2 * math.pi - 6.0), abs=1e-9)
    yaw = traj.yaw_derivative(dense(traj, 2001), 0)
    assert abs(math.remainder(yaw[-1] - 3.0, 2 * math.pi)) <= 1e-9
    assert np.max(yaw) - np.min(yaw) < 0.5


@pytest.mark.parametrize("method", METHODS)
def test_planned_grasp_mission_is_flyable_and_keeps_the_pickup(method):
    """GIVEN the paper's grasp from the in-flight state
    WHEN plan_mission plans it
    THEN u1 stays within [eps, max] and tilt within the limit on a dense grid, the full
    feasibility check passes, and the pickup (point, velocity along the approach, zero
    acceleration and jerk) is still met at the pickup vertex.
    """
    spec = grasp(IN_FLIGHT, np.array([1.0, 0.0, 0.8]), np.array([-1.0, 0.0, 1.5]), pickup_time_s=2.0, final_time_s=2.0)
    pickup = spec["waypoints"][1]
    traj = plan_mission(spec, method, VEHICLE)
    assert_flyable(traj)
    t_pickup = traj.times_s[1]
    assert_state(traj, t_pickup, pickup["position"], pickup["velocity"], [0, 0, 0], [0, 0, 0])
    approach = np.array([-1.0 - 2.0, 0.0 - 0.3, 0.0])  # final minus start, horizontal part
    assert np.allclose(pickup["velocity"], 0.5 * approach / np.linalg.norm(approach), atol=1e-12)


def test_grasp_refuses_non_positive_times():
    """GIVEN a pickup time of 0 s
    WHEN the grasp spec is built
    THEN PlanError naming pickup_time_s.
    """
    with pytest.raises(PlanError, match=r"^pickup_time_s"):
        grasp(PAPER_START, np.array([1.5, 0.0, 0.5]), np.array([3.0, 0.0, 1.5]), pickup_time_s=0.0, final_time_s=2.0)


def test_mission_specs_are_plain_specs_with_thrust_limits():
    """GIVEN perch and grasp specs
    WHEN inspected
    THEN they are named, carry limits.thrust and the vehicle, and plan with every method to
    the same trajectory where the thrust limit is inactive (the easy 3 s perch).
    """
    p = perch(IN_FLIGHT, np.array([0.5, 0.0, 0.6]), duration_s=3.0)
    g = paper_grasp()
    for spec, name in ((p, "perch"), (g, "grasp")):
        assert spec["name"] == name
        assert spec["limits"] == {"thrust": True}
        assert spec["vehicle"] == "hummingbird"
    ref = plan(p, "euler-lagrange")
    t = dense(ref, 2001)
    for method in ("qp", "osqp"):
        assert np.max(np.abs(plan(p, method).position_derivative(t, 0) - ref.position_derivative(t, 0))) <= 1e-6


def test_osqp_perch_that_is_infeasible_as_asked_is_slowed_down_not_refused():
    """GIVEN a perch from z = 2 m while climbing at 1 m/s to a perch at z = 0 in 1 s, which
    the vehicle cannot fly as asked (Euler-Lagrange and the QP get stretched to ~1.62 s)
    WHEN plan_mission plans it with OSQP (limits.thrust from the spec)
    THEN it is slowed down like the other methods (plan_mission: "if it breaks a vehicle
    limit the times are stretched"), not refused with PlanError: the result lasts at least
    1 s, lands as commanded and keeps u1 in [eps, max] and the tilt within its limit.
    """
    start = state(0.0, [0.0, 0.0, 2.0], velocity=[0.0, 0.0, 1.0])
    spec = perch(start, np.array([0.0, 0.0, 0.0]), duration_s=1.0, descent_speed_m_s=0.0)
    assert plan_mission(spec, "euler-lagrange", VEHICLE).duration_s > 1.5
    traj = plan_mission(spec, "osqp", VEHICLE)
    assert traj.duration_s >= 1.0
    assert_state(traj, traj.end_time_s, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0, 0, 0], [0, 0, 0])
    assert_flyable(traj)


_small = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
_vec = st.tuples(_small, _small, _small)


@settings(derandomize=True, deadline=None, max_examples=40)
# A rotor-speed dip about 1 ms wide that the duration search's 10x confirmation grid missed.
@example(
    position=(0.0, 0.0, 3.0), velocity=(0.24338059823480074, 0.1, 0.75),
    acceleration=(-0.671875, -0.375997920705763, 0.314453125), jerk=(-0.40625, 0.5, 0.3125), yaw=0.0,
    perch_point=(0.0, 0.0, 0.0), duration_s=0.8, descent=0.3, method="euler-lagrange",
)
@given(
    position=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(1.0, 3.0)),
    velocity=_vec, acceleration=_vec, jerk=_vec,
    yaw=st.floats(-math.pi, math.pi), perch_point=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.0, 0.8)),
    duration_s=st.floats(0.8, 4.0), descent=st.floats(0.0, 0.5), method=st.sampled_from(["euler-lagrange", "qp"]),
)
def test_random_perches_from_random_flight_states_are_flyable_and_land_as_commanded(
    position, velocity, acceleration, jerk, yaw, perch_point, duration_s, descent, method
):
    """GIVEN a random in-flight state (|v|, |a|, |j| components up to 1) and a random perch
    point below it, a random requested duration and descent speed
    WHEN plan_mission plans the perch
    THEN it starts in that state, ends at the perch point with velocity (0, 0, -descent),
    zero acceleration and jerk, is not faster than asked, and u1 stays in [eps, max] and the
    tilt within its limit on a dense grid.
    """
    start = state(0.0, position, velocity, acceleration, jerk, yaw=yaw)
    spec = perch(start, np.array(perch_point), duration_s=duration_s, descent_speed_m_s=descent)
    traj = plan_mission(spec, method, VEHICLE)
    assert traj.duration_s >= duration_s * (1 - 1e-12)
    assert_state(traj, 0.0, position, velocity, acceleration, jerk)
    assert_state(traj, traj.end_time_s, perch_point, [0.0, 0.0, -descent], [0, 0, 0], [0, 0, 0])
    assert_flyable(traj, n=4001)
