"""The three trajectory generators of §III against each other and against independent truth.

Euler-Lagrange (eq. 31-33), the equality QP (eq. 34-37) at orders 7-13 and the OSQP
numerical QP (§III-B-2) with inactive inequalities must return one trajectory
(Fig. 5: "the three solutions are identical"). Independent truth used here, none of
it computed by the planner:

* the closed form of a rest-to-rest 7th-order segment,
  ``x(tau) = x0 + (x1 - x0)(35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7)``, whose snap
  integral is ``100800 (x1 - x0)^2 / T^7``;
* the minimum-snap interpolating spline (degree 7, C^6 at the knots, clamped ends)
  from ``scipy.interpolate.make_interp_spline``, and the minimum-acceleration yaw
  spline (clamped cubic) from ``scipy.interpolate.CubicSpline``;
* the snap integral by ``scipy.integrate.quad``;
* optimality checked by perturbation inside the constraint set, with the cost of
  the perturbed trajectory integrated exactly with numpy polynomials.

Polynomials are re-evaluated here from ``position_coeffs`` / ``yaw_coeffs`` (the
documented basis: monomials in ``tau = (t - t_i) / T_i``), so pins and continuity
are checked on both sides of every vertex without going through ``Trajectory``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import quad
from scipy.interpolate import CubicSpline, make_interp_spline

from offboard.planner import METHODS, PlanError, plan
from tests.planner.monomial_qp import MonomialQP

ZERO = [0.0, 0.0, 0.0]
DERIVATIVE_KEYS = {"position": 0, "velocity": 1, "acceleration": 2, "jerk": 3, "snap": 4}
LOOSE_LIMITS = {"velocity_m_s": 50.0}  # never reached by the problems below: inactive

# (method, order); OSQP always gets the loose (inactive) velocity bound.
METHOD_ORDERS = [("euler-lagrange", 7)] + [(m, o) for m in ("qp", "osqp") for o in (7, 9, 11, 13)]
SINGLE_SEGMENT_CASES = METHOD_ORDERS  # osqp at order 7: the fully pinned segment leaves OSQP no unknowns


def _rest(**extra):
    return {"velocity": ZERO, "acceleration": ZERO, "jerk": ZERO, **extra}


def grasp_spec() -> dict:
    """The grasp of §VII / §VIII-B: rest -> pickup at t = 2 s, level, moving +a1 at 0.5 m/s -> rest."""
    return {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.5], **_rest(), "yaw": 0.0},
            {"t": 2.0, "position": [1.5, 0.0, 0.5], "velocity": [0.5, 0.0, 0.0], "acceleration": ZERO},
            {"t": 4.0, "position": [3.0, 0.0, 1.5], **_rest()},
        ]
    }


def perch_spec() -> dict:
    """A perch of §VI / Fig. 8: interrupted while flying -x, ends with a small -z velocity."""
    return {
        "waypoints": [
            {"t": 0.0, "position": [2.0, 0.3, 1.2], "velocity": [-1.0, 0.0, 0.0], "acceleration": ZERO, "yaw": 0.4},
            {"t": 2.5, "position": [0.5, 0.0, 0.6], "velocity": [0.0, 0.0, -0.3], "acceleration": ZERO, "yaw": 0.0},
        ]
    }


def slalom_spec() -> dict:
    """Five waypoints, uneven durations, interior derivatives mostly free, yaw turns."""
    return {
        "waypoints": [
            {"t": 1.0, "position": [0.0, 0.0, 1.0], **_rest(), "yaw": 0.0},
            {"t": 2.0, "position": [1.0, 0.8, 1.3], "yaw": 0.7},
            {"t": 2.6, "position": [1.6, 0.2, 1.1], "velocity": [0.8, -0.6, 0.0]},
            {"t": 4.6, "position": [2.5, -1.0, 1.8], "yaw": -0.5},
            {"t": 5.9, "position": [3.0, 0.0, 1.2], **_rest(), "yaw": 0.2},
        ]
    }


PROBLEMS = {"grasp": grasp_spec, "perch": perch_spec, "slalom": slalom_spec}


def with_method(spec: dict, method: str, order: int) -> dict:
    out = dict(spec, order=order)
    if method == "osqp":
        out["limits"] = dict(LOOSE_LIMITS)
    return out


def dense_times(traj, n: int = 4001) -> np.ndarray:
    return np.linspace(traj.start_time_s, traj.end_time_s, n)


# --- independent evaluation of the documented coefficient basis -------------------


def real_time_poly(traj, seg: int, axis: int) -> Polynomial:
    """Segment ``seg`` of axis ``axis`` as a polynomial in s = t - t_seg (seconds)."""
    T = traj.durations_s[seg]
    c = traj.position_coeffs[seg, :, axis]
    return Polynomial(c / T ** np.arange(c.size))


def real_time_yaw_poly(traj, seg: int) -> Polynomial:
    T = traj.durations_s[seg]
    c = traj.yaw_coeffs[seg]
    return Polynomial(c / T ** np.arange(c.size))


def side_derivative(traj, vertex: int, k: int, side: str) -> np.ndarray:
    """k-th derivative of position at a vertex from the segment on its left or right."""
    if side == "left":
        seg, s = vertex - 1, traj.durations_s[vertex - 1]
    else:
        seg, s = vertex, 0.0
    return np.array([real_time_poly(traj, seg, a).deriv(k)(s) if k else real_time_poly(traj, seg, a)(s) for a in range(3)])


def pinned(spec: dict):
    """(vertex, order, value) of every position derivative pinned in the spec dict."""
    for i, w in enumerate(spec["waypoints"]):
        for key, k in DERIVATIVE_KEYS.items():
            if key in w:
                yield i, k, np.asarray(w[key], dtype=float)


def assert_pins_met(traj, spec: dict, tol: float = 1e-9) -> None:
    n_vertices = traj.n_segments + 1
    for i, k, value in pinned(spec):
        sides = [s for s, ok in (("left", i > 0), ("right", i < n_vertices - 1)) if ok]
        for side in sides:
            got = side_derivative(traj, i, k, side)
            assert np.max(np.abs(got - value)) <= tol, (i, k, side, got, value)


def assert_continuous(traj, up_to: int = 3, tol: float = 1e-9) -> None:
    for i in range(1, traj.n_segments):
        for k in range(up_to + 1):
            left, right = side_derivative(traj, i, k, "left"), side_derivative(traj, i, k, "right")
            scale = max(1.0, float(np.max(np.abs(left))))
            assert np.max(np.abs(left - right)) <= tol * scale, (i, k, left, right)


def quad_snap_cost(traj) -> float:
    """eq. (29) summed over x, y, z by adaptive quadrature on position_derivative(t, 4)."""
    total = 0.0
    for i in range(traj.n_segments):
        a, b = traj.times_s[i], traj.times_s[i + 1]
        # quad's Gauss-Kronrod nodes are interior, so each segment is evaluated on its own polynomial.
        val, _ = quad(lambda t: float(np.sum(traj.position_derivative(t, 4) ** 2)), a, b, epsabs=0.0, epsrel=1e-12, limit=200)
        total += val
    return total


# --- the tests ---------------------------------------------------------------------


@pytest.mark.parametrize("method,order", SINGLE_SEGMENT_CASES)
def test_rest_to_rest_segment_is_the_closed_form_polynomial(method, order):
    """GIVEN one segment of T = 2.5 s from rest at x0 to rest at x1 (position..jerk pinned)
    WHEN it is planned by any method at any order
    THEN x(tau) = x0 + (x1 - x0)(35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7) on a dense grid,
    and the cost is 100800 |x1 - x0|^2 / T^7 (the integral of that polynomial's snap squared).
    """
    x0, x1, T = np.array([0.3, -1.2, 1.0]), np.array([2.3, 0.4, 2.5]), 2.5
    spec = {"waypoints": [{"t": 10.0, "position": x0.tolist(), **_rest()}, {"t": 10.0 + T, "position": x1.tolist(), **_rest()}]}
    traj = plan(with_method(spec, method, order), method)
    t = dense_times(traj)
    tau = (t - 10.0) / T
    shape = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    expected = x0 + (x1 - x0) * shape[:, None]
    assert np.max(np.abs(traj.position_derivative(t, 0) - expected)) <= 1e-9
    assert traj.cost == pytest.approx(100800.0 * float(np.sum((x1 - x0) ** 2)) / T**7, rel=1e-9)


@pytest.mark.parametrize("order", [7, 9, 11, 13])
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_euler_lagrange_qp_and_osqp_are_identical(problem, order):
    """GIVEN a grasp, a perch and a five-waypoint problem
    WHEN planned by Euler-Lagrange, by the equality QP at this order and by OSQP at this
    order with an inactive velocity bound
    THEN the three trajectories agree to 1e-6 m on a dense grid (Fig. 5), their velocity,
    acceleration, jerk and snap agree too, and so do the costs.
    """
    spec = PROBLEMS[problem]()
    ref = plan(spec, "euler-lagrange")
    t = dense_times(ref)
    for method in ("qp", "osqp"):
        traj = plan(with_method(spec, method, order), method)
        assert traj.degree == order
        assert np.max(np.abs(traj.position_derivative(t, 0) - ref.position_derivative(t, 0))) <= 1e-6, method
        for k in range(1, 5):
            r = ref.position_derivative(t, k)
            tol = 1e-6 * max(1.0, float(np.max(np.abs(r))))
            assert np.max(np.abs(traj.position_derivative(t, k) - r)) <= tol, (method, k)
        assert traj.cost == pytest.approx(ref.cost, rel=1e-8), method
        assert np.max(np.abs(traj.yaw_derivative(t, 0) - ref.yaw_derivative(t, 0))) <= 1e-9, method


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_every_pinned_derivative_is_met_on_both_sides_of_its_vertex(problem, method, order):
    """GIVEN a problem with pinned position..jerk at several vertices
    WHEN it is planned by any method
    THEN every pinned derivative is met to 1e-9 by the segment ending and the segment
    starting at its vertex (evaluated from the coefficients, independently of Trajectory).
    """
    spec = PROBLEMS[problem]()
    traj = plan(with_method(spec, method, order), method)
    assert_pins_met(traj, spec)


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
@pytest.mark.parametrize("problem", ["grasp", "slalom"])
def test_junctions_are_continuous_up_to_jerk(problem, method, order):
    """GIVEN a multi-segment problem
    WHEN it is planned by any method
    THEN at every junction position, velocity, acceleration and jerk of the left segment's
    end equal those of the right segment's start, and evaluating the trajectory just left
    and just right of the junction gives the same values.
    """
    traj = plan(with_method(PROBLEMS[problem](), method, order), method)
    assert_continuous(traj, up_to=3)
    for t in traj.times_s[1:-1]:
        for k in range(4):
            left, right = traj.position_derivative(t - 1e-9, k), traj.position_derivative(t + 1e-9, k)
            assert np.max(np.abs(left - right)) <= 1e-6 * max(1.0, float(np.max(np.abs(left)))), (t, k)


@pytest.mark.parametrize("method", ["euler-lagrange", "qp"])
def test_minimum_snap_spline_is_smooth_to_sixth_derivative_where_only_position_is_pinned(method):
    """GIVEN the five-waypoint problem with only position pinned at waypoints 1 and 3
    WHEN it is planned (Euler-Lagrange, QP at order 11)
    THEN derivatives 4, 5 and 6 are also continuous there: the natural condition of the
    optimum (minimum-snap interpolants are C^6 at their knots), not something imposed.
    """
    traj = plan(with_method(slalom_spec(), method, 11), method)
    for vertex in (1, 3):
        for k in (4, 5, 6):
            left, right = side_derivative(traj, vertex, k, "left"), side_derivative(traj, vertex, k, "right")
            assert np.max(np.abs(left - right)) <= 1e-6 * max(1.0, float(np.max(np.abs(left)))), (vertex, k)


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
def test_interpolating_problem_equals_scipy_minimum_snap_spline(method, order):
    """GIVEN waypoints with position only in between and rest (v = a = j = 0) at both ends
    WHEN planned by any method
    THEN the trajectory is the clamped degree-7 interpolating spline that scipy builds
    (the unique minimizer of the snap integral, Holladay's theorem) to 1e-8 m.
    """
    t = np.array([0.0, 1.2, 2.0, 3.5, 4.1])
    pts = np.array([[0, 0, 1], [1, 0.5, 1.4], [1.8, -0.3, 1.1], [2.2, 0.9, 2.0], [3, 0, 1]], dtype=float)
    wps = [{"t": float(ti), "position": p.tolist()} for ti, p in zip(t, pts)]
    wps[0].update(_rest())
    wps[-1].update(_rest())
    traj = plan(with_method({"waypoints": wps}, method, order), method)
    ends = [(1, np.zeros(3)), (2, np.zeros(3)), (3, np.zeros(3))]
    spline = make_interp_spline(t, pts, k=7, bc_type=(ends, ends))
    ts = dense_times(traj)
    for k in range(4):
        truth = spline(ts, nu=k)
        tol = 1e-8 * max(1.0, float(np.max(np.abs(truth))))
        assert np.max(np.abs(traj.position_derivative(ts, k) - truth)) <= tol, k


@pytest.mark.parametrize("method,order", [("euler-lagrange", 7), ("qp", 11), ("qp", 13), ("osqp", 11)])
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_reported_cost_is_the_snap_integral(problem, method, order):
    """GIVEN a planned trajectory
    WHEN its snap integral (eq. 29, summed over x, y, z) is computed by the planner's
    Gauss-Legendre quadrature and, independently, by scipy.integrate.quad on
    position_derivative(t, 4)
    THEN both equal the reported cost to a relative 1e-9.
    """
    traj = plan(with_method(PROBLEMS[problem](), method, order), method)
    assert traj.cost > 0
    assert traj.snap_cost_by_quadrature() == pytest.approx(traj.cost, rel=1e-9)
    assert quad_snap_cost(traj) == pytest.approx(traj.cost, rel=1e-9)


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_qp_at_order_11_satisfies_the_euler_lagrange_condition(problem):
    """GIVEN a problem whose pins are position..jerk at vertices
    WHEN it is solved by the equality QP at order 11
    THEN every segment is a 7th-order polynomial, y^(8) = 0 (eq. 32), although the QP was
    free to use tau^8 .. tau^11: their coefficients are below 1e-8 of the segment's largest
    coefficient (the solve's rounding noise is ~1e-9 of it; a QP that missed the
    Euler-Lagrange optimum would have them at 1e-3 .. 1 of it). For the grasp (T = 2 s) the real-time
    coefficients of s^8 .. s^11 are also below 1e-9 in absolute terms.
    """
    traj = plan(with_method(PROBLEMS[problem](), "qp", 11), "qp")
    for seg in range(traj.n_segments):
        for axis in range(3):
            c_tau = traj.position_coeffs[seg, :, axis]
            assert np.max(np.abs(c_tau[8:])) <= 1e-8 * max(1.0, float(np.max(np.abs(c_tau)))), (seg, axis, c_tau[8:])
            if problem == "grasp":
                c = real_time_poly(traj, seg, axis).coef
                assert np.max(np.abs(c[8:])) <= 1e-9, (seg, axis, c[8:])


def _hermite_bump(T: float, at_end: bool, k: int) -> Polynomial:
    """Degree-7 polynomial on [0, T] with derivatives 0..3 zero at both ends except derivative k
    at the end (at_end) or at the start, which is 1."""
    rows, rhs = [], []
    for where in (0.0, T):
        for j in range(4):
            rows.append([math.factorial(p) / math.factorial(p - j) * where ** (p - j) if p >= j else 0.0 for p in range(8)])
            rhs.append(1.0 if (j == k and (where == T) == at_end) else 0.0)
    return Polynomial(np.linalg.solve(np.array(rows), np.array(rhs)))


def _feasible_perturbations(traj, spec: dict, rng: np.random.Generator):
    """Perturbations p (per segment and axis, real time) that keep every pin and continuity up to jerk.

    * on one segment: s^4 (T - s)^4 q(s), q a random cubic (vanishes to 4th order at both ends);
    * at an interior vertex with derivative k free: Hermite bumps changing derivative k
      equally on both sides;
    * at an end vertex with derivative k free: a Hermite bump on its only segment.
    """
    n = traj.n_segments
    pins = {(i, k) for i, k, _ in pinned(spec)}
    out = []
    for seg in range(n):
        T = traj.durations_s[seg]
        s = Polynomial([0.0, 1.0])
        bump = s**4 * (T - s) ** 4 * Polynomial(rng.normal(size=4))
        p = [[Polynomial([0.0]) for _ in range(3)] for _ in range(n)]
        p[seg] = [bump * float(rng.normal()) for _ in range(3)]
        out.append(p)
    for vertex in range(n + 1):
        for k in range(4):
            if (vertex, k) in pins:
                continue
            p = [[Polynomial([0.0]) for _ in range(3)] for _ in range(n)]
            direction = rng.normal(size=3)
            if vertex > 0:
                h = _hermite_bump(traj.durations_s[vertex - 1], True, k)
                p[vertex - 1] = [h * float(d) for d in direction]
            if vertex < n:
                h = _hermite_bump(traj.durations_s[vertex], False, k)
                p[vertex] = [h * float(d) for d in direction]
            out.append(p)
    return out


def _snap_inner(traj, p) -> tuple[float, float]:
    """(int y'''' p'''', int p'''' p'''') summed over segments and axes, exact polynomial integrals."""
    b = a = 0.0
    for seg in range(traj.n_segments):
        T = traj.durations_s[seg]
        for axis in range(3):
            ys = real_time_poly(traj, seg, axis).deriv(4)
            ps = p[seg][axis].deriv(4) if p[seg][axis].degree() >= 4 else Polynomial([0.0])
            b += float((ys * ps).integ()(T))
            a += float((ps * ps).integ()(T))
    return b, a


@pytest.mark.parametrize("method,order", [("euler-lagrange", 7), ("qp", 11), ("osqp", 11)])
@pytest.mark.parametrize("problem", sorted(PROBLEMS))
def test_no_feasible_perturbation_lowers_the_cost(problem, method, order):
    """GIVEN the optimum of a problem
    WHEN it is perturbed by polynomials that keep every pin and continuity up to jerk (bumps
    inside a segment, changes of a free junction or end derivative)
    THEN the snap integral of the perturbed trajectory, J(eps) = J0 + 2 eps b + eps^2 a,
    is never below J0 for eps = +-1e-3, +-1: the first variation b is zero (to 1e-7 of
    sqrt(J0 a)) in every feasible direction.
    """
    spec = PROBLEMS[problem]()
    traj = plan(with_method(spec, method, order), method)
    J0 = traj.cost
    rng = np.random.default_rng(7)
    perturbations = _feasible_perturbations(traj, spec, rng)
    assert len(perturbations) >= traj.n_segments
    for p in perturbations:
        b, a = _snap_inner(traj, p)
        assert a > 0
        assert abs(b) <= 1e-7 * math.sqrt(J0 * a), (b, a)
        for eps in (1e-3, -1e-3, 1.0, -1.0):
            assert J0 + 2 * eps * b + eps * eps * a >= J0 * (1 - 1e-12)


def test_qp_at_order_11_beats_a_trajectory_with_the_pickup_derivatives_moved():
    """GIVEN the grasp solved by the QP at order 11 (its jerk at the pickup is free)
    WHEN the same problem is solved with the pickup jerk pinned to the optimum's jerk + 0.5
    THEN that constrained trajectory costs strictly more, and pinning it to the optimum's
    own jerk changes nothing.
    """
    spec = with_method(grasp_spec(), "qp", 11)
    best = plan(spec, "qp")
    jerk = side_derivative(best, 1, 3, "left")
    moved = grasp_spec()
    moved["waypoints"][1]["jerk"] = (jerk + np.array([0.5, 0.0, 0.0])).tolist()
    same = grasp_spec()
    same["waypoints"][1]["jerk"] = jerk.tolist()
    assert plan(with_method(moved, "qp", 11), "qp").cost > best.cost * (1 + 1e-6)
    assert plan(with_method(same, "qp", 11), "qp").cost == pytest.approx(best.cost, rel=1e-9)


def _sample_times(traj) -> np.ndarray:
    taus = np.linspace(0.0, 1.0, 12)  # the default samples_per_segment, end points included
    return np.concatenate([traj.times_s[i] + taus * traj.durations_s[i] for i in range(traj.n_segments)])


def test_osqp_with_an_active_velocity_bound_meets_it_at_the_samples_and_costs_more():
    """GIVEN the grasp, whose unconstrained optimum reaches |v_x| > 1.3 m/s
    WHEN it is planned by OSQP with |v_x| <= 1.2 m/s (12 samples per segment)
    THEN |v_x| <= 1.2 m/s + 1e-6 at every sample point, the pins still hold to 1e-9 and
    continuity up to jerk holds, and the cost is above the unconstrained optimum.
    """
    free = plan(with_method(grasp_spec(), "qp", 11), "qp")
    t = dense_times(free)
    assert np.max(np.abs(free.position_derivative(t, 1)[:, 0])) > 1.3  # the bound will be active
    spec = dict(grasp_spec(), order=11, limits={"velocity_m_s": [1.2, 5.0, 5.0]})
    traj = plan(spec, "osqp")
    v = traj.position_derivative(_sample_times(traj), 1)
    assert np.max(np.abs(v[:, 0])) <= 1.2 + 1e-6
    assert_pins_met(traj, spec)
    assert_continuous(traj)
    assert traj.cost > free.cost * (1 + 1e-3)
    assert traj.snap_cost_by_quadrature() == pytest.approx(traj.cost, rel=1e-9)


def test_osqp_cost_grows_as_the_velocity_bound_tightens_and_samples_are_added():
    """GIVEN the grasp with a velocity bound on x
    WHEN the bound goes 1.3 -> 1.2 -> 1.1 m/s, and when the 12 samples per segment become
    23 (a superset: linspace(0, 1, 23) contains linspace(0, 1, 12))
    THEN each tighter problem costs at least as much as the looser one.
    """
    def cost(bound, samples):
        spec = dict(grasp_spec(), order=11, limits={"velocity_m_s": [bound, 5.0, 5.0], "samples_per_segment": samples})
        return plan(spec, "osqp").cost

    c13, c12, c11 = cost(1.3, 12), cost(1.2, 12), cost(1.1, 12)
    assert c13 < c12 < c11
    assert cost(1.2, 23) >= c12 * (1 - 1e-7)


def test_osqp_reports_the_violations_between_samples_it_could_not_prevent():
    """GIVEN the grasp planned by OSQP with |v_x| <= 1.2 m/s at 12 samples per segment
    WHEN the trajectory is checked on a dense grid here
    THEN it exceeds the bound between samples by more than 1 mm/s, limit_violations is not
    empty, and every reported violation is real: the velocity at its time is its value and
    exceeds its limit.
    """
    spec = dict(grasp_spec(), order=11, limits={"velocity_m_s": [1.2, 5.0, 5.0]})
    traj = plan(spec, "osqp")
    t = dense_times(traj, 20001)
    assert np.max(np.abs(traj.position_derivative(t, 1)[:, 0])) > 1.2 + 1e-3
    assert len(traj.limit_violations) >= 1
    for t_s, quantity, value, limit in traj.limit_violations:
        assert "velocity x" in quantity
        assert abs(traj.position_derivative(t_s, 1)[0]) == pytest.approx(value, rel=1e-9)
        assert value > limit == 1.2


def test_osqp_with_an_inactive_bound_reports_no_violation():
    """GIVEN the grasp planned by OSQP with a 50 m/s velocity bound
    WHEN its limit_violations are read
    THEN there are none.
    """
    traj = plan(with_method(grasp_spec(), "osqp", 11), "osqp")
    assert traj.limit_violations == ()


def test_osqp_without_any_limits_is_the_equality_qp():
    """GIVEN the grasp with no limits at all (limits defaults to {})
    WHEN planned by OSQP
    THEN it returns the equality-QP trajectory (there is nothing for OSQP to add).
    """
    spec = dict(grasp_spec(), order=11)
    ref = plan(spec, "qp")
    traj = plan(spec, "osqp")
    t = dense_times(ref)
    assert np.max(np.abs(traj.position_derivative(t, 0) - ref.position_derivative(t, 0))) <= 1e-6


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
def test_grasp_meets_pickup_velocity_and_zero_acceleration(method, order):
    """GIVEN the grasp of §VII (pickup at t = 2 s, velocity (0.5, 0, 0) m/s, acceleration 0)
    WHEN it is planned by any method
    THEN at t = 2 s the trajectory is at the pickup point with velocity (0.5, 0, 0) and
    zero acceleration (to 1e-9), as sampled through Trajectory.sample.
    """
    traj = plan(with_method(grasp_spec(), method, order), method)
    s = traj.sample(2.0)
    assert np.max(np.abs(s.position_m - [1.5, 0.0, 0.5])) <= 1e-9
    assert np.max(np.abs(s.velocity_m_s - [0.5, 0.0, 0.0])) <= 1e-9
    assert np.max(np.abs(s.acceleration_m_s2)) <= 1e-9


@pytest.mark.parametrize("order", [9, 11, 13])
def test_pinned_snap_is_met_and_costs_at_least_the_free_optimum(order):
    """GIVEN the grasp with snap pinned to (0, 0, 2) m/s^4 at the pickup, QP at order >= 9
    WHEN it is planned by the QP
    THEN the snap at the pickup is met to 1e-9 on both sides, continuity up to jerk holds,
    and the cost is at least the unpinned optimum's.
    """
    spec = grasp_spec()
    spec["waypoints"][1]["snap"] = [0.0, 0.0, 2.0]
    spec["order"] = order
    traj = plan(spec, "qp")
    assert_pins_met(traj, spec)
    assert_continuous(traj)
    assert traj.cost >= plan(grasp_spec(), "euler-lagrange").cost * (1 - 1e-9)


def test_pinned_snap_cost_does_not_grow_with_the_order():
    """GIVEN the grasp with a snap pinned at the pickup
    WHEN it is solved at orders 9, 11, 13 (each polynomial space contains the previous one)
    THEN the optimal cost does not increase with the order.
    """
    costs = []
    for order in (9, 11, 13):
        spec = grasp_spec()
        spec["waypoints"][1]["snap"] = [1.0, 0.0, 3.0]
        spec["order"] = order
        costs.append(plan(spec, "qp").cost)
    assert costs[1] <= costs[0] * (1 + 1e-9)
    assert costs[2] <= costs[1] * (1 + 1e-9)


# --- yaw (eq. 30: minimum acceleration, cubic segments) ------------------------------


@pytest.mark.parametrize("method,order", SINGLE_SEGMENT_CASES)
def test_single_segment_yaw_is_the_rest_to_rest_cubic(method, order):
    """GIVEN one segment with yaw 0.2 -> 1.4 rad, yaw rate 0 at both ends (the default)
    WHEN planned by any method
    THEN psi(tau) = psi0 + (psi1 - psi0)(3 tau^2 - 2 tau^3) and the yaw cost is
    12 (psi1 - psi0)^2 / T^3.
    """
    T = 3.0
    spec = {"waypoints": [{"t": 0.0, "position": ZERO, **_rest(), "yaw": 0.2}, {"t": T, "position": [1, 1, 1], **_rest(), "yaw": 1.4}]}
    traj = plan(with_method(spec, method, order), method)
    t = dense_times(traj)
    tau = t / T
    assert np.max(np.abs(traj.yaw_derivative(t, 0) - (0.2 + 1.2 * (3 * tau**2 - 2 * tau**3)))) <= 1e-12
    assert traj.yaw_cost == pytest.approx(12 * 1.2**2 / T**3, rel=1e-9)


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
def test_multi_segment_yaw_is_the_clamped_cubic_spline(method, order):
    """GIVEN the five-waypoint problem with yaw at every waypoint but waypoint 2
    WHEN planned by any method
    THEN yaw and yaw rate equal the clamped cubic spline through the given yaws with zero
    end rates (the minimizer of eq. 30) to 1e-10, once the free waypoint is removed
    (its yaw is optimized, so it is a free interior point, not a knot of the truth).
    """
    spec = slalom_spec()
    traj = plan(with_method(spec, method, order), method)
    knots = [(w["t"], w["yaw"]) for w in spec["waypoints"] if "yaw" in w]
    # With yaw free at waypoint 2 the optimum is the spline through the other knots, which
    # is C^2 there: check against the clamped spline through the given knots.
    tk, yk = np.array(knots).T
    truth = CubicSpline(tk, yk, bc_type="clamped")
    t = dense_times(traj)
    assert np.max(np.abs(traj.yaw_derivative(t, 0) - truth(t))) <= 1e-10
    assert np.max(np.abs(traj.yaw_derivative(t, 1) - truth(t, 1))) <= 1e-9
    assert traj.yaw_degree == 3


def test_qp_with_higher_yaw_order_still_gives_cubic_yaw():
    """GIVEN the five-waypoint problem with yaw_order 7 for the QP
    WHEN planned
    THEN yaw equals the Euler-Lagrange cubic yaw (y^(4) = 0 for eq. 30) to 1e-9.
    """
    ref = plan(slalom_spec(), "euler-lagrange")
    traj = plan(dict(slalom_spec(), yaw_order=7), "qp")
    assert traj.yaw_degree == 7
    t = dense_times(ref)
    assert np.max(np.abs(traj.yaw_derivative(t, 0) - ref.yaw_derivative(t, 0))) <= 1e-9


def _yaw_span(traj) -> tuple[float, float, np.ndarray]:
    t = dense_times(traj)
    y = traj.yaw_derivative(t, 0)
    return float(y[-1] - y[0]), float(np.max(y) - np.min(y)), y


@pytest.mark.parametrize("method", METHODS)
def test_yaw_across_pi_turns_the_short_way(method):
    """GIVEN waypoints with yaw 3.0 rad then -3.0 rad (0.283 rad apart across +-pi)
    WHEN planned
    THEN yaw increases by 2 pi - 6 = 0.283 rad (not -6 rad), never leaves [3.0, 3.0 + 0.284],
    and the heading at the end, wrapped, is -3.0 rad.
    """
    spec = {
        "waypoints": [
            {"t": 0.0, "position": ZERO, **_rest(), "yaw": 3.0},
            {"t": 2.0, "position": [1, 0, 0], **_rest(), "yaw": -3.0},
        ],
        "order": 11,
    }
    if method == "osqp":
        spec["limits"] = dict(LOOSE_LIMITS)
    change, span, y = _yaw_span(plan(spec, method))
    assert change == pytest.approx(2 * math.pi - 6.0, abs=1e-9)
    assert span == pytest.approx(2 * math.pi - 6.0, abs=1e-9)
    assert np.min(y) >= 3.0 - 1e-12
    assert math.remainder(y[-1], 2 * math.pi) == pytest.approx(-3.0, abs=1e-9)


def test_yaw_across_pi_turns_back_the_short_way_too():
    """GIVEN yaws -3.0, 3.0, -3.0 rad at three waypoints
    WHEN planned
    THEN yaw goes -3.0 -> -3.283 -> -3.0 rad: each turn is the short 0.283 rad one.
    """
    spec = {
        "waypoints": [
            {"t": 0.0, "position": ZERO, **_rest(), "yaw": -3.0},
            {"t": 1.5, "position": [1, 0, 0], "yaw": 3.0},
            {"t": 3.0, "position": [2, 0, 0], **_rest(), "yaw": -3.0},
        ]
    }
    traj = plan(spec, "euler-lagrange")
    assert traj.yaw_derivative(1.5, 0) == pytest.approx(-3.0 - (2 * math.pi - 6.0), abs=1e-9)
    assert traj.yaw_derivative(3.0, 0) == pytest.approx(-3.0, abs=1e-9)
    _, span, _ = _yaw_span(traj)
    assert span < 0.3


def test_no_yaw_given_holds_yaw_zero():
    """GIVEN a spec without any yaw
    WHEN planned
    THEN yaw, yaw rate and yaw acceleration are 0 everywhere.
    """
    traj = plan(grasp_spec() | {"waypoints": [{k: v for k, v in w.items() if k != "yaw"} for w in grasp_spec()["waypoints"]]})
    t = dense_times(traj)
    for k in range(3):
        assert np.max(np.abs(traj.yaw_derivative(t, k))) <= 1e-12


# --- Trajectory evaluation ---------------------------------------------------------------


def test_sample_agrees_with_the_derivative_accessors_and_clamps_outside():
    """GIVEN the planned five-waypoint trajectory
    WHEN sampled with Trajectory.sample on a grid (vectorized and scalar)
    THEN every field equals position_derivative / yaw_derivative, and times outside the
    trajectory hold its end state (zero velocity at the rest ends).
    """
    traj = plan(slalom_spec(), "euler-lagrange")
    t = np.linspace(traj.start_time_s, traj.end_time_s, 257)
    s = traj.sample(t)
    fields = (s.position_m, s.velocity_m_s, s.acceleration_m_s2, s.jerk_m_s3, s.snap_m_s4)
    for k, f in enumerate(fields):
        assert np.max(np.abs(f - traj.position_derivative(t, k))) <= 1e-9 * max(1.0, float(np.max(np.abs(f))))
    for k, f in enumerate((s.yaw_rad, s.yaw_rate_rad_s, s.yaw_acceleration_rad_s2)):
        assert np.max(np.abs(f - traj.yaw_derivative(t, k))) <= 1e-12
    one = traj.sample(float(t[100]))
    assert np.allclose(one.position_m, s.position_m[100], atol=1e-12)
    before, after = traj.sample(traj.start_time_s - 5.0), traj.sample(traj.end_time_s + 5.0)
    assert np.allclose(before.position_m, [0, 0, 1], atol=1e-12)
    assert np.allclose(after.position_m, [3, 0, 1.2], atol=1e-12)
    assert np.allclose(after.velocity_m_s, 0, atol=1e-12)


def test_euler_lagrange_is_always_degree_7_with_cubic_yaw():
    """GIVEN a spec asking for order 13
    WHEN planned by Euler-Lagrange
    THEN the segments are 7th-order (eq. 33) and yaw cubic, whatever the order key says.
    """
    traj = plan(dict(grasp_spec(), order=13), "euler-lagrange")
    assert traj.degree == 7
    assert traj.yaw_degree == 3


def test_unknown_method_is_refused_before_planning():
    """GIVEN a valid spec
    WHEN planned with method "lqr"
    THEN PlanError names the method and lists the known ones.
    """
    with pytest.raises(PlanError, match=r"method.*'lqr'.*euler-lagrange"):
        plan(grasp_spec(), "lqr")


# --- OSQP with an active bound against independent solvers ---------------------------------


def _cvxopt_velocity_bounded_axis(spec: dict, axis: int, degree: int, bound: float, samples: int = 12):
    """The inequality QP of §III-B-2 for one axis, written in monomials of tau (MonomialQP) and
    solved by cvxopt: min snap integral, pins, continuity up to jerk, |r'_axis| <= bound at
    `samples` points of each segment. Returns (status, cost, coeffs (n, degree + 1) in tau)."""
    qp = MonomialQP(spec, axis, degree)
    G, h = [], []
    for i in range(qp.n):
        for tau in np.linspace(0.0, 1.0, samples):
            r = qp.row(i, 1, tau)
            G += [r, -r]
            h += [bound, bound]
    return qp.solve(G, h)


def _axis_cost(traj, axis: int) -> float:
    """Snap integral of one axis: d^4/dtau^4 of each segment's tau polynomial, squared, by
    40-point Gauss-Legendre (exact up to degree 79), times T^-7. Evaluating at nodes rather
    than multiplying out the polynomials keeps it accurate at order 21."""
    x, w = np.polynomial.legendre.leggauss(40)
    tau = 0.5 * (x + 1.0)
    total = 0.0
    for seg in range(traj.n_segments):
        snap_tau = Polynomial(traj.position_coeffs[seg, :, axis]).deriv(4)(tau)
        total += 0.5 * float(np.sum(w * snap_tau**2)) / traj.durations_s[seg] ** 7
    return total


@pytest.mark.parametrize("order", [9, 11])
def test_osqp_with_an_active_bound_is_the_optimum_cvxopt_finds(order):
    """GIVEN the grasp with |v_x| <= 1.2 m/s at 12 samples per segment (active)
    WHEN it is planned by OSQP, and the same inequality QP for x is written here in another
    basis and solved by cvxopt's interior-point method
    THEN cvxopt reports an optimum, the x-axis snap cost of the OSQP trajectory equals it to
    1e-6 relative, and the x trajectories agree to 1e-5 m.
    """
    spec = dict(grasp_spec(), order=order, limits={"velocity_m_s": [1.2, 5.0, 5.0]})
    traj = plan(spec, "osqp")
    status, cost, coeffs = _cvxopt_velocity_bounded_axis(grasp_spec(), 0, order, 1.2)
    assert status == "optimal"
    assert _axis_cost(traj, 0) == pytest.approx(cost, rel=1e-6)
    tau = np.linspace(0.0, 1.0, 401)
    for seg in range(traj.n_segments):
        ours = Polynomial(traj.position_coeffs[seg, :, 0])(tau)
        theirs = Polynomial(coeffs[seg])(tau)
        assert np.max(np.abs(ours - theirs)) <= 1e-5


def _grasp_with_pickup_jerk(jx: float) -> dict:
    spec = grasp_spec()
    spec["waypoints"][1]["jerk"] = [jx, 0.0, 0.0]
    return spec


def _sampled_vx_max(traj) -> float:
    return float(np.max(np.abs(traj.position_derivative(_sample_times(traj), 1)[:, 0])))


def test_osqp_at_order_7_matches_a_scalar_search_over_the_one_free_derivative():
    """GIVEN the grasp at order 7, where the only free x unknown is the jerk at the pickup
    (every other derivative is pinned), so the x problem is one-dimensional
    WHEN a bound |v_x| <= 1.33 m/s is imposed at the samples and planned by OSQP
    THEN the result is the closed-form trajectory with that jerk pinned to the feasible value
    nearest the unconstrained optimum, found here by bisection on the sampled |v_x| (1e-6 m);
    and a bound below the least sampled |v_x| any jerk can give is reported infeasible.
    """
    from scipy.optimize import brentq, minimize_scalar

    free = plan(grasp_spec(), "euler-lagrange")
    j_free = float(side_derivative(free, 1, 3, "left")[0])
    vmax = lambda jx: _sampled_vx_max(plan(_grasp_with_pickup_jerk(jx), "euler-lagrange"))
    assert vmax(j_free) > 1.33  # the bound is active
    best = minimize_scalar(vmax, bounds=(j_free - 50.0, j_free + 50.0), method="bounded", options={"xatol": 1e-9})
    assert best.fun < 1.33
    # vmax is convex in the jerk (a max of affine functions): the feasible jerks form one
    # interval, and the cost (convex, least at j_free) is least at its end nearest j_free.
    lo, hi = sorted((j_free, best.x))
    j_star = brentq(lambda j: vmax(j) - 1.33, lo, hi, xtol=1e-12)
    truth = plan(_grasp_with_pickup_jerk(j_star), "euler-lagrange")
    traj = plan(dict(grasp_spec(), order=7, limits={"velocity_m_s": [1.33, 5.0, 5.0]}), "osqp")
    t = dense_times(traj)
    assert np.max(np.abs(traj.position_derivative(t, 0) - truth.position_derivative(t, 0))) <= 1e-6
    assert traj.cost == pytest.approx(truth.cost, rel=1e-7)
    too_low = best.fun - 0.01
    with pytest.raises(PlanError, match=r"^limits: infeasible"):
        plan(dict(grasp_spec(), order=7, limits={"velocity_m_s": [too_low, 5.0, 5.0]}), "osqp")


@pytest.mark.parametrize("method", ["qp", "osqp"])
@pytest.mark.parametrize("order", [15, 17, 19, 21])
def test_reported_cost_is_the_snap_integral_up_to_the_highest_order(method, order):
    """GIVEN the grasp at the high orders the spec accepts (up to 21)
    WHEN planned by the QP or OSQP (inactive bound)
    THEN the trajectory still equals the Euler-Lagrange one (1e-6 m), and its reported cost
    equals the snap integral of its own polynomials (Gauss-Legendre on the tau polynomials
    here, and the planner's quadrature) to 1e-6 relative.
    """
    ref = plan(grasp_spec(), "euler-lagrange")
    traj = plan(with_method(grasp_spec(), method, order), method)
    t = dense_times(ref)
    assert np.max(np.abs(traj.position_derivative(t, 0) - ref.position_derivative(t, 0))) <= 1e-6
    exact = sum(_axis_cost(traj, a) for a in range(3))
    assert exact == pytest.approx(ref.cost, rel=1e-7)
    assert traj.snap_cost_by_quadrature() == pytest.approx(exact, rel=1e-7)
    assert traj.cost == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("method,order", METHOD_ORDERS)
def test_reported_yaw_cost_is_the_yaw_acceleration_integral(method, order):
    """GIVEN the five-waypoint problem (yaw turning at several waypoints)
    WHEN planned
    THEN yaw_cost equals the integral of yaw''^2 (eq. 30) computed here exactly from the
    yaw polynomials, to 1e-9 relative.
    """
    traj = plan(with_method(slalom_spec(), method, order), method)
    exact = 0.0
    for seg in range(traj.n_segments):
        a = real_time_yaw_poly(traj, seg).deriv(2)
        exact += float((a * a).integ()(traj.durations_s[seg]))
    assert exact > 0
    assert traj.yaw_cost == pytest.approx(exact, rel=1e-9)


def test_osqp_solves_a_thin_but_feasible_velocity_bounded_problem():
    """GIVEN a vertical up-down tour at order 7 (z: 1 -> 0 -> 1 -> 0 m at t = 0, 1.906, 4.844,
    7.781 s, rest at the ends) with |v_z| <= 0.74777 m/s at the 12 samples per segment, which
    an LP solved here (scipy HiGHS, same constraints in monomials of tau) finds feasible,
    though only just (0.9 of that bound is infeasible)
    WHEN planned by OSQP
    THEN it returns a trajectory meeting the bound at the samples (not "did not converge").
    """
    from scipy.optimize import linprog

    rest = _rest()
    spec = {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.0], **rest},
            {"t": 1.90625, "position": [0.0, 0.0, 0.0]},
            {"t": 4.84375, "position": [0.0, 0.0, 1.0]},
            {"t": 7.78125, "position": [0.0, 0.0, 0.0], **rest},
        ],
        "order": 7,
    }
    bound = 0.7477748102133515  # 0.75 of the unconstrained optimum's largest sampled |v_z|
    T = np.diff([w["t"] for w in spec["waypoints"]])
    n, nv = T.size, 8
    fact = lambda j, k: math.factorial(j) / math.factorial(j - k)

    def row(seg, k, tau):
        r = np.zeros(n * nv)
        for j in range(k, nv):
            r[seg * nv + j] = fact(j, k) * tau ** (j - k) / T[seg] ** k
        return r

    pins = {(i, k): float(v[2]) for i, k, v in pinned(spec)}
    A = [row(s, k, tau) for (i, k) in pins for s, tau in ((i - 1, 1.0), (i, 0.0)) if 0 <= s < n]
    b = [pins[(i, k)] for (i, k) in pins for s, tau in ((i - 1, 1.0), (i, 0.0)) if 0 <= s < n]
    for i in range(1, n):
        for k in range(4):
            if (i, k) not in pins:
                A.append(row(i - 1, k, 1.0) - row(i, k, 0.0))
                b.append(0.0)
    G = [sign * row(i, 1, tau) for i in range(n) for tau in np.linspace(0, 1, 12) for sign in (1.0, -1.0)]
    lp = linprog(np.zeros(n * nv), A_ub=np.array(G), b_ub=np.full(len(G), bound), A_eq=np.array(A), b_eq=np.array(b),
                 bounds=[(None, None)] * (n * nv), method="highs")
    assert lp.status == 0  # feasible
    traj = plan(dict(spec, limits={"velocity_m_s": [5.0, 5.0, bound]}), "osqp")
    assert np.max(np.abs(traj.position_derivative(_sample_times(traj), 1)[:, 2])) <= bound + 1e-6


@pytest.mark.parametrize(
    "problem,limits,k,axis,bound,upper",
    [
        ("grasp", {"acceleration_m_s2": [1.7, 5.0, 5.0]}, 2, 0, 1.7, None),
        ("slalom", {"position_min_m": [-1.0, -5.0, 0.0], "position_max_m": [5.0, 5.0, 2.0]}, 0, 2, 2.0, True),
        ("slalom", {"position_min_m": [-1.0, -1.01, 0.0], "position_max_m": [5.0, 5.0, 5.0]}, 0, 1, -1.01, False),
    ],
    ids=["acceleration", "box-top", "box-side"],
)
def test_osqp_acceleration_and_position_limits_hold_at_the_samples(problem, limits, k, axis, bound, upper):
    """GIVEN a problem whose unconstrained optimum breaks an acceleration bound or a position
    box (z above 2.0 m, y below -1.01 m for the five-waypoint problem) at OSQP's samples
    WHEN planned by OSQP at order 11 with that limit
    THEN the limit holds at every sample (1e-6), pins and continuity hold, and the cost is
    above the unconstrained optimum.
    """
    spec = dict(PROBLEMS[problem](), order=11)
    free = plan(spec, "qp")
    traj = plan(dict(spec, limits=limits), "osqp")
    s = _sample_times(traj)

    def measure(tr):
        v = tr.position_derivative(s, k)[:, axis]
        return np.abs(v) if upper is None else v

    if upper is None or upper:
        assert np.max(measure(free)) > bound + 1e-3  # active
        assert np.max(measure(traj)) <= bound + 1e-6
    else:
        assert np.min(measure(free)) < bound - 1e-3
        assert np.min(measure(traj)) >= bound - 1e-6
    assert_pins_met(traj, spec)
    assert_continuous(traj)
    assert traj.cost > free.cost * (1 + 1e-6)


# --- uneven segment times against exact rational arithmetic ----------------------------------


def _exact_min_snap(spec: dict) -> tuple[np.ndarray, list]:
    """The minimum-snap trajectory in exact rational arithmetic (fractions.Fraction).

    Each segment is the 7th-order polynomial of its end derivatives 0..3 (eq. 33, real time
    s = t - t_i); the snap integral is the exact quadratic form d^T K d; the free
    derivatives solve K_ff d_f = -K_fp d_p by exact Gauss-Jordan elimination. The spec's
    floats are converted exactly, so the only rounding is the final conversion to float.
    Returns (times, per segment and axis the float coefficients in s).
    """
    from fractions import Fraction as F

    def solve(A, B):
        n = len(A)
        M = [row[:] + rhs[:] for row, rhs in zip(A, B)]
        for c in range(n):
            p = next(r for r in range(c, n) if M[r][c] != 0)
            M[c], M[p] = M[p], M[c]
            M[c] = [v / M[c][c] for v in M[c]]
            for r in range(n):
                if r != c and M[r][c] != 0:
                    f = M[r][c]
                    M[r] = [a - f * b for a, b in zip(M[r], M[c])]
        return [row[n:] for row in M]

    fact = lambda j, k: F(math.factorial(j), math.factorial(j - k))
    wps = spec["waypoints"]
    times = [F(w["t"]) for w in wps]
    n, N = len(times) - 1, 4 * len(times)
    K = [[F(0)] * N for _ in range(N)]
    inverses = []
    for i in range(n):
        T = times[i + 1] - times[i]
        rows = [[fact(j, k) * s ** (j - k) if j >= k else F(0) for j in range(8)] for s in (F(0), T) for k in range(4)]
        inv = solve(rows, [[F(int(a == b)) for b in range(8)] for a in range(8)])
        Q = [[fact(a, 4) * fact(b, 4) * T ** (a + b - 7) / (a + b - 7) if a >= 4 and b >= 4 else F(0) for b in range(8)] for a in range(8)]
        H = [[sum(inv[c][a] * Q[c][e] * inv[e][b] for c in range(4, 8) for e in range(4, 8)) for b in range(8)] for a in range(8)]
        idx = [4 * i + k for k in range(4)] + [4 * (i + 1) + k for k in range(4)]
        for a in range(8):
            for b in range(8):
                K[idx[a]][idx[b]] += H[a][b]
        inverses.append((inv, idx))
    values = [[F(0)] * 3 for _ in range(N)]
    fixed = set()
    for i, k, v in pinned(spec):
        values[4 * i + k] = [F(float(x)) for x in v]
        fixed.add(4 * i + k)
    free = [q for q in range(N) if q not in fixed]
    if free:
        rhs = [[-sum(K[a][b] * values[b][ax] for b in fixed) for ax in range(3)] for a in free]
        for q, sol in zip(free, solve([[K[a][b] for b in free] for a in free], rhs)):
            values[q] = sol
    coeffs = []
    for inv, idx in inverses:
        coeffs.append([[float(sum(inv[a][b] * values[idx[b]][ax] for b in range(8))) for a in range(8)] for ax in range(3)])
    return np.array([float(t) for t in times]), coeffs


@pytest.mark.parametrize("short_s", [0.1, 0.05])
@pytest.mark.parametrize("method,order", METHOD_ORDERS)
def test_a_short_segment_between_long_ones_is_still_exact(method, order, short_s):
    """GIVEN 4 s, `short_s` and 4 s segments (down to time allocation's default min_segment_s,
    0.05 s: a duration ratio of 80) through waypoints at 0.5 m/s, rest at both ends
    WHEN planned
    THEN the trajectory equals the exact rational-arithmetic minimum-snap solution to 1e-6 m.
    """
    rest = _rest()
    spec = {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.0], **rest},
            {"t": 4.0, "position": [2.0, 0.0, 1.0]},
            {"t": 4.0 + short_s, "position": [2.0 + 0.5 * short_s, 0.0, 1.0]},
            {"t": 8.0 + short_s, "position": [4.0, 0.0, 1.0], **rest},
        ]
    }
    times, exact = _exact_min_snap(spec)
    traj = plan(with_method(spec, method, order), method)
    for seg in range(traj.n_segments):
        t = np.linspace(times[seg], times[seg + 1], 401)[1:-1]
        truth = np.stack([Polynomial(exact[seg][ax])(t - times[seg]) for ax in range(3)], axis=1)
        assert np.max(np.abs(traj.position_derivative(t, 0) - truth)) <= 1e-6, seg
