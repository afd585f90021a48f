"""Time allocation and the shortest feasible duration (offboard.planner.timing).

Independent truth:

* one rest-to-rest segment of length d costs J(T) = 100800 d^2 / T^7 (the closed-form
  polynomial of eq. 33), so ``J + rho T`` is least at ``T* = (7 * 100800 d^2 / rho)^(1/8)``;
* objectives are recomputed here by planning at explicit times with the equality QP
  (a code path that shares nothing with the closed form behind ``cost_and_gradient``),
  and gradients by central finite differences of those;
* a vertical rest-to-rest descent of d metres in T seconds has acceleration
  ``-d s''(tau) / T^2`` with s the closed-form polynomial: the least thrust
  ``m (g - d max s'' / T^2)`` reaches eps exactly at ``T = sqrt(d max s'' / (g - eps/m))``
  (tilt and body rates stay zero on a vertical line, so thrust is the binding limit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.polynomial import Polynomial

from offboard.config import load_vehicle
from offboard.planner import PlanError, parse_spec, plan
from offboard.planner.timing import allocate_times, cost_and_gradient, shortest_feasible_duration

ZERO = (0.0, 0.0, 0.0)
REST = {"velocity": list(ZERO), "acceleration": list(ZERO), "jerk": list(ZERO)}
SNAP_SHAPE = Polynomial([0, 0, 0, 0, 35, -84, 70, -20])  # x(tau) of the rest-to-rest segment


def tour_spec(weight: float = 10.0, **allocation) -> dict:
    """Four waypoints, times to allocate (only the first has t), yaw turning on the way."""
    return {
        "waypoints": [
            {"t": 0.5, "position": [0.0, 0.0, 1.0], **REST, "yaw": 0.0},
            {"position": [2.0, 1.0, 1.5]},
            {"position": [3.0, -1.0, 1.2], "yaw": 1.0},
            {"position": [5.0, 0.0, 1.0], **REST},
        ],
        "time_allocation": {"weight": weight, **allocation},
    }


def with_times(spec: dict, times) -> dict:
    """The same spec with explicit times (no allocation)."""
    wps = [dict(w, t=float(t)) for w, t in zip(spec["waypoints"], times)]
    return {"waypoints": wps}


def objective(spec: dict, times, weight: float) -> float:
    """J(T) + rho sum(T), with J = snap cost + yaw cost of the QP optimum at these times."""
    traj = plan(with_times(spec, times), "qp")
    return traj.cost + traj.yaw_cost + weight * float(times[-1] - times[0])


def times_from(t0: float, durations) -> np.ndarray:
    return t0 + np.concatenate([[0.0], np.cumsum(durations)])


@pytest.mark.parametrize("weight", [1.0, 10.0, 300.0])
def test_single_segment_gets_the_closed_form_optimal_time(weight):
    """GIVEN one rest-to-rest segment of length d = 2.5 m, times to allocate, weight rho
    WHEN planned
    THEN its duration is T* = (7 * 100800 d^2 / rho)^(1/8), the minimizer of
    100800 d^2 / T^7 + rho T, to 1e-5 relative.
    """
    d = 2.5
    spec = {
        "waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.0], **REST}, {"position": [1.5, 2.0, 1.0], **REST}],
        "time_allocation": {"weight": weight},
    }
    traj = plan(spec)
    expected = (7 * 100800 * d**2 / weight) ** (1 / 8)
    assert traj.duration_s == pytest.approx(expected, rel=1e-5)


def test_allocated_times_beat_uniform_and_nearby_times():
    """GIVEN the four-waypoint tour with times to allocate (weight 10)
    WHEN the times are allocated
    THEN J + rho sum(T), recomputed by the QP at explicit times, is lower than for uniform
    segments of the same total duration, uniform 1 s, 2 s and 3 s segments, and every
    nearby set of times (each segment stretched or shrunk by 2 %).
    """
    spec = tour_spec(10.0)
    allocated = allocate_times(parse_spec(spec)).times_s
    best = objective(spec, allocated, 10.0)
    t0, total, n = allocated[0], allocated[-1] - allocated[0], allocated.size - 1
    assert best < objective(spec, times_from(t0, [total / n] * n), 10.0)
    for T in (1.0, 2.0, 3.0):
        assert best < objective(spec, times_from(t0, [T] * n), 10.0)
    durations = np.diff(allocated)
    rng = np.random.default_rng(3)
    for _ in range(6):
        nearby = durations * (1.0 + 0.02 * rng.choice([-1.0, 1.0], size=n))
        assert best < objective(spec, times_from(t0, nearby), 10.0)


def test_at_the_optimum_the_gradient_vanishes_analytically_and_by_finite_differences():
    """GIVEN the allocated times of the tour (weight 10; no segment at its lower bound)
    WHEN the gradient of J + rho sum(T) is taken analytically (cost_and_gradient + rho) and
    by central finite differences of the QP objective
    THEN both vanish (below 1e-4 rho in every component) and agree with each other.
    """
    weight = 10.0
    spec = tour_spec(weight)
    problem = parse_spec(spec)
    allocated = allocate_times(problem).times_s
    T = np.diff(allocated)
    assert np.all(T > problem.time_allocation.min_segment_s * 1.5)
    _, dJ = cost_and_gradient(problem, T)
    analytic = dJ + weight
    fd = np.empty_like(T)
    for i in range(T.size):
        h = 1e-4 * T[i]
        up, down = T.copy(), T.copy()
        up[i] += h
        down[i] -= h
        fd[i] = (objective(spec, times_from(allocated[0], up), weight) - objective(spec, times_from(allocated[0], down), weight)) / (2 * h)
    assert np.max(np.abs(analytic)) <= 1e-4 * weight, analytic
    assert np.max(np.abs(fd)) <= 1e-4 * weight, fd
    assert np.max(np.abs(fd - analytic)) <= 1e-4 * weight


@pytest.mark.parametrize(
    "durations",
    [[1.0, 1.0, 1.0], [0.7, 2.3, 1.4], [3.0, 0.5, 2.0], [1.9, 1.1, 0.6]],
    ids=["uniform", "uneven", "short-middle", "short-end"],
)
def test_analytic_cost_gradient_matches_finite_differences_at_arbitrary_times(durations):
    """GIVEN the tour at arbitrary (not optimal) segment times
    WHEN cost_and_gradient gives J(T) and dJ/dT
    THEN J equals the snap + yaw cost of the QP at those times (1e-9 relative), and dJ/dT
    equals central finite differences of that QP cost to 1e-6 of its largest component.
    """
    spec = tour_spec()
    problem = parse_spec(spec)
    T = np.array(durations)
    J, dJ = cost_and_gradient(problem, T)
    cost = lambda T: (lambda tr: tr.cost + tr.yaw_cost)(plan(with_times(spec, times_from(0.0, T)), "qp"))
    assert J == pytest.approx(cost(T), rel=1e-9)
    fd = np.empty_like(T)
    for i in range(T.size):
        h = 1e-5 * T[i]
        up, down = T.copy(), T.copy()
        up[i] += h
        down[i] -= h
        fd[i] = (cost(up) - cost(down)) / (2 * h)
    assert np.max(np.abs(dJ - fd)) <= 1e-6 * np.max(np.abs(fd)), (dJ, fd)


def test_yaw_cost_enters_the_gradient():
    """GIVEN a rest-to-rest segment of 2 s where position does not move but yaw turns 1 rad
    WHEN cost_and_gradient is evaluated
    THEN J is the minimum-acceleration yaw cost 12 (1 rad)^2 / T^3 and dJ/dT = -36 / T^4.
    """
    spec = {
        "waypoints": [
            {"t": 0.0, "position": [1.0, 1.0, 1.0], **REST, "yaw": 0.0},
            {"t": 2.0, "position": [1.0, 1.0, 1.0], **REST, "yaw": 1.0},
        ]
    }
    J, dJ = cost_and_gradient(parse_spec(spec), np.array([2.0]))
    assert J == pytest.approx(12.0 / 8.0, rel=1e-12)
    assert dJ[0] == pytest.approx(-36.0 / 16.0, rel=1e-9)


def test_heavier_weight_gives_a_shorter_trajectory():
    """GIVEN the tour
    WHEN times are allocated with weights 1, 10, 100
    THEN the total duration strictly decreases as the weight grows (time costs more).
    """
    totals = [plan(tour_spec(w)).duration_s for w in (1.0, 10.0, 100.0)]
    assert totals[0] > totals[1] > totals[2]


def test_allocated_plan_starts_at_the_given_time_and_meets_every_pin():
    """GIVEN the tour with only the first time (0.5 s) given
    WHEN planned by each method
    THEN the trajectory starts at 0.5 s, its vertex times strictly increase, and it passes
    every waypoint at its allocated time, at rest at both ends.
    """
    spec = tour_spec()
    allocated = allocate_times(parse_spec(spec)).times_s
    for method in ("euler-lagrange", "qp", "osqp"):
        s = dict(spec, limits={"velocity_m_s": 50.0}) if method == "osqp" else spec
        traj = plan(s, method)
        assert traj.start_time_s == 0.5
        assert np.all(np.diff(traj.times_s) > 0)
        assert np.allclose(traj.times_s, allocated, rtol=0, atol=1e-9)
        for w, t in zip(spec["waypoints"], traj.times_s):
            assert np.max(np.abs(traj.position_derivative(t, 0) - w["position"])) <= 1e-9
        for t in (traj.start_time_s, traj.end_time_s):
            for k in (1, 2, 3):
                assert np.max(np.abs(traj.position_derivative(t, k))) <= 1e-9


def test_min_segment_time_is_respected_when_time_is_expensive():
    """GIVEN the tour with a huge weight (1e9) and min_segment_s = 0.4
    WHEN times are allocated
    THEN no segment is shorter than 0.4 s, and the bound is reached.
    """
    traj = plan(tour_spec(1e9, min_segment_s=0.4))
    durations = np.diff(traj.times_s)
    assert np.all(durations >= 0.4 * (1 - 1e-9))
    assert np.min(durations) == pytest.approx(0.4, rel=1e-6)


def test_time_allocation_refuses_a_snap_pin():
    """GIVEN the tour with snap pinned at waypoint 1 and times to allocate
    WHEN planned by the QP at order 11
    THEN PlanError naming the waypoints and snap.
    """
    spec = tour_spec()
    spec["waypoints"][1]["snap"] = list(ZERO)
    spec["order"] = 11
    with pytest.raises(PlanError, match=r"^waypoints:.*snap"):
        plan(spec, "qp")


def test_time_allocation_of_an_ill_posed_problem_is_refused():
    """GIVEN two waypoints with position only and times to allocate
    WHEN planned
    THEN PlanError: position is not well-posed (before any optimization).
    """
    spec = {"waypoints": [{"t": 0.0, "position": list(ZERO)}, {"position": [1.0, 0.0, 0.0]}]}
    with pytest.raises(PlanError, match=r"^waypoints: position is not well-posed"):
        plan(spec)


def _hover_tour(offset) -> dict:
    """A -> B, wait at B (a segment from B at rest to B at rest), -> C; all shifted by offset."""
    o = np.asarray(offset, float)
    points = ([0, 0, 1], [2, 0, 1], [2, 0, 1], [4, 1, 1])
    wps = [{"position": (o + p).tolist(), **REST} for p in points]
    wps[0]["t"] = 0.0
    return {"waypoints": wps, "time_allocation": {"weight": 10.0}}


@pytest.mark.parametrize("offset", [(10.0, 20.0, 0.0), (100.0, 200.0, 10.0)])
def test_time_allocation_is_translation_invariant(offset):
    """GIVEN a tour that stops at B twice (a hover segment B -> B at rest costs 0 whatever its
    duration) and the same tour shifted by `offset` metres
    WHEN times are allocated (weight 10)
    THEN the shifted tour gets the same times to 1e-6 s: the snap cost depends on
    displacements only. In particular the hover segment is at min_segment_s (its cost is 0,
    only rho T counts), and A -> B, a rest-to-rest segment of 2 m, gets the closed-form
    (7 * 100800 * 2^2 / 10)^(1/8) s; and the analytic dJ/dT of the hover segment is 0.
    """
    base = np.diff(allocate_times(parse_spec(_hover_tour((0.0, 0.0, 0.0)))).times_s)
    assert base[0] == pytest.approx((7 * 100800 * 4 / 10.0) ** (1 / 8), rel=1e-6)
    assert base[1] == pytest.approx(0.05, abs=1e-9)
    problem = parse_spec(_hover_tour(offset))
    shifted = np.diff(allocate_times(problem).times_s)
    assert np.max(np.abs(shifted - base)) <= 1e-6, (shifted, base)
    _, dJ = cost_and_gradient(problem, np.array([4.8, 0.2, 4.9]))
    assert abs(dJ[1]) <= 1e-9 * np.max(np.abs(dJ)), dJ


# --- shortest feasible duration -------------------------------------------------------


def _descent(duration_s: float, drop_m: float = 2.0) -> dict:
    return {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 3.0], **REST},
            {"t": duration_s, "position": [0.0, 0.0, 3.0 - drop_m], **REST},
        ]
    }


def _thrust_n(traj, vehicle, n: int = 20001) -> np.ndarray:
    """u1 = m |r'' + g a3| (eq. 10) on a dense grid."""
    t = np.linspace(traj.start_time_s, traj.end_time_s, n)
    a = traj.position_derivative(t, 2)
    a[:, 2] += vehicle.gravity_m_s2
    return vehicle.mass_kg * np.linalg.norm(a, axis=1)


@pytest.mark.parametrize("given_duration_s", [0.8, 10.0], ids=["too-fast", "too-slow"])
def test_shortest_vertical_descent_is_where_thrust_reaches_eps(given_duration_s):
    """GIVEN a 2 m vertical rest-to-rest descent of the Hummingbird, given too fast (0.8 s)
    or too slow (10 s)
    WHEN shortest_feasible_duration searches the time scale
    THEN the duration found is the analytic T = sqrt(d max s'' / (g - eps/m)) within
    0.3 % (bisection tolerance 1e-3 plus sampling); along the returned trajectory
    u1 >= eps - 1 mN on a dense grid, and 1 % faster u1 drops below eps.
    """
    vehicle = load_vehicle("hummingbird")
    s2_max = float(np.max(SNAP_SHAPE.deriv(2)(np.linspace(0.0, 1.0, 200001))))
    eps, m, g = vehicle.thrust_min_n, vehicle.mass_kg, vehicle.gravity_m_s2
    analytic = math.sqrt(2.0 * s2_max / (g - eps / m))
    result = shortest_feasible_duration(parse_spec(_descent(given_duration_s)), vehicle)
    assert result.duration_s == pytest.approx(analytic, rel=3e-3)
    assert result.trajectory.duration_s == pytest.approx(result.duration_s, rel=1e-12)
    assert result.scale == pytest.approx(result.duration_s / given_duration_s, rel=1e-12)
    assert np.min(_thrust_n(result.trajectory, vehicle)) >= eps - 1e-3
    faster = plan(_descent(0.99 * result.duration_s))
    assert np.min(_thrust_n(faster, vehicle)) < eps


def test_no_feasible_duration_is_a_plan_error():
    """GIVEN a descent whose start pins free fall (acceleration (0, 0, -g): u1 = 0 < eps at
    t0 whatever the duration)
    WHEN shortest_feasible_duration searches
    THEN PlanError: no feasible trajectory up to max_scale.
    """
    vehicle = load_vehicle("hummingbird")
    spec = _descent(2.0)
    spec["waypoints"][0]["acceleration"] = [0.0, 0.0, -vehicle.gravity_m_s2]
    with pytest.raises(PlanError, match=r"^waypoints: no feasible trajectory"):
        shortest_feasible_duration(parse_spec(spec), vehicle, max_scale=8.0)


_coordinate = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)


@st.composite
def allocation_specs(draw) -> tuple[dict, float]:
    n = draw(st.integers(2, 5))
    points = draw(st.lists(st.tuples(_coordinate, _coordinate, _coordinate), min_size=n, max_size=n))
    weight = draw(st.floats(1.0, 100.0))
    # Hover segments (no displacement) are covered by the translation test above.
    assume(all(math.dist(a, b) >= 0.5 for a, b in zip(points, points[1:])))
    wps = [{"position": list(p)} for p in points]
    wps[0]["t"] = draw(st.floats(-5.0, 5.0))
    wps[0].update(REST)
    wps[-1].update(REST)
    return {"waypoints": wps, "time_allocation": {"weight": weight}}, weight


@settings(derandomize=True, deadline=None, max_examples=25)
@given(case=allocation_specs())
def test_allocated_times_are_a_stationary_minimum_on_random_tours(case):
    """GIVEN a random tour of 2-5 waypoints with rest at both ends and a random weight
    WHEN its times are allocated
    THEN every segment (consecutive waypoints >= 0.5 m apart) off its lower bound has zero gradient of J + rho sum(T) (analytic,
    below 1e-4 rho), and the objective recomputed by the QP is no higher than for uniform
    segments of the same total duration or for every segment 5 % longer or shorter (never
    below min_segment_s: the optimum is over times at or above it).
    """
    spec, weight = case
    problem = parse_spec(spec)
    allocated = allocate_times(problem).times_s
    T = np.diff(allocated)
    _, dJ = cost_and_gradient(problem, T)
    free = T > problem.time_allocation.min_segment_s * (1 + 1e-6)
    assert np.all(np.abs(dJ + weight)[free] <= 1e-4 * weight), (dJ + weight, T)
    best = objective(spec, allocated, weight)
    t0, n = allocated[0], T.size
    assert best <= objective(spec, times_from(t0, [T.sum() / n] * n), weight) * (1 + 1e-9)
    t_min = problem.time_allocation.min_segment_s
    for factor in (0.95, 1.05):
        other = np.maximum(T * factor, t_min)
        assert best <= objective(spec, times_from(t0, other), weight) * (1 + 1e-9)
