"""Property-based tests of the generators on random well-posed specs (hypothesis).

Specs: 2..6 waypoints, positions in a 10 m box, segment times in [0.5, 3] s from a random
start time. Independent truth, none of it from the planner:

* rest at both ends, position only in between: the clamped degree-7 interpolating spline
  of ``scipy.interpolate.make_interp_spline`` (the unique minimum-snap interpolant);
  position only everywhere (>= 4 waypoints): the same spline with the natural end
  conditions of the free-end optimum, snap = d^5 = d^6 = 0;
* random pins of velocity, acceleration and jerk anywhere: eq. (37) solved literally, a
  KKT system in the paper's basis ``g = [1, s, .., s^7]`` per segment (s = t - t_i, real
  time), written here with numpy;
* invariances of the optimum: it is linear in the pinned values, and shifting time,
  scaling time (cost ~ T^-7) or translating space moves it accordingly.

Deterministic in CI: ``derandomize=True``.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from numpy.polynomial import Polynomial
from scipy.interpolate import CubicSpline, make_interp_spline

from offboard.planner import PlanError, plan

ZERO = (0.0, 0.0, 0.0)
KEYS = ("position", "velocity", "acceleration", "jerk")
LOOSE = {"velocity_m_s": 1e4}  # inactive: each test checks the drawn optimum stays far below it

PROPERTY = settings(derandomize=True, deadline=None, max_examples=25, suppress_health_check=[HealthCheck.too_slow])
FAST_PROPERTY = settings(derandomize=True, deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])

coordinate = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coordinate, coordinate, coordinate)
small = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
small_vector = st.tuples(small, small, small)
duration = st.floats(0.5, 3.0, allow_nan=False, allow_infinity=False)
start_time = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)


@st.composite
def rest_to_rest_specs(draw, min_waypoints: int = 2, max_waypoints: int = 6) -> dict:
    n = draw(st.integers(min_waypoints, max_waypoints))
    t0 = draw(start_time)
    durations = draw(st.lists(duration, min_size=n - 1, max_size=n - 1))
    times = t0 + np.concatenate([[0.0], np.cumsum(durations)])
    points = draw(st.lists(point, min_size=n, max_size=n))
    yaws = draw(st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=n, max_size=n))
    wps = [{"t": float(t), "position": list(p), "yaw": float(y)} for t, p, y in zip(times, points, yaws)]
    for w in (wps[0], wps[-1]):
        w.update(velocity=list(ZERO), acceleration=list(ZERO), jerk=list(ZERO))
    return {"waypoints": wps}


@st.composite
def pinned_specs(draw) -> dict:
    """Position everywhere, velocity at both ends (so well-posed), other derivatives at random."""
    spec = draw(rest_to_rest_specs())
    wps = spec["waypoints"]
    for i, w in enumerate(wps):
        for key in ("velocity", "acceleration", "jerk"):
            w.pop(key, None)
            must = key == "velocity" and i in (0, len(wps) - 1)
            if must or draw(st.booleans()):
                w[key] = list(draw(small_vector))
    return spec


# --- independent evaluation and truth ----------------------------------------------


def dense(traj, n: int = 2001) -> np.ndarray:
    return np.linspace(traj.start_time_s, traj.end_time_s, n)


def side_derivative(traj, vertex: int, k: int, side: str) -> np.ndarray:
    """From the coefficients (monomials in tau = (t - t_i)/T_i): derivative k at a vertex, one side."""
    seg, tau = (vertex - 1, 1.0) if side == "left" else (vertex, 0.0)
    T = traj.durations_s[seg]
    out = np.empty(3)
    for a in range(3):
        p = Polynomial(traj.position_coeffs[seg, :, a])
        out[a] = (p.deriv(k) if k else p)(tau) / T**k
    return out


def pins_of(spec: dict):
    for i, w in enumerate(spec["waypoints"]):
        for k, key in enumerate(KEYS):
            if key in w:
                yield i, k, np.asarray(w[key], float)


def check_pins_continuity_finite(traj, spec: dict) -> None:
    last = traj.n_segments
    for i, k, value in pins_of(spec):
        for side, ok in (("left", i > 0), ("right", i < last)):
            if ok:
                got = side_derivative(traj, i, k, side)
                assert np.max(np.abs(got - value)) <= 1e-9, (i, k, side, got, value)
    for i in range(1, last):
        for k in range(4):
            left, right = side_derivative(traj, i, k, "left"), side_derivative(traj, i, k, "right")
            assert np.max(np.abs(left - right)) <= 1e-9 * max(1.0, float(np.max(np.abs(left)))), (i, k)
    s = traj.sample(dense(traj))
    for f in (s.position_m, s.velocity_m_s, s.acceleration_m_s2, s.jerk_m_s3, s.snap_m_s4, s.yaw_rad, s.yaw_rate_rad_s, s.yaw_acceleration_rad_s2):
        assert np.all(np.isfinite(f))
    assert math.isfinite(traj.cost)


def kkt_reference(spec: dict, degree: int = 7):
    """eq. (37) literally: min sum c^T G c s.t. H c = d, per segment in g = [1, s, .., s^7].

    Returns (times, coeffs (n, degree + 1, 3) in s = t - t_i, cost).
    """
    wps = spec["waypoints"]
    times = np.array([w["t"] for w in wps], float)
    T = np.diff(times)
    n, nv = T.size, degree + 1
    N = n * nv
    fact = lambda j, k: math.factorial(j) / math.factorial(j - k)

    def row(seg, k, s):
        r = np.zeros(N)
        for j in range(k, nv):
            r[seg * nv + j] = fact(j, k) * s ** (j - k)
        return r

    G = np.zeros((N, N))
    for i in range(n):
        for a in range(4, nv):
            for b in range(4, nv):
                G[i * nv + a, i * nv + b] = fact(a, 4) * fact(b, 4) * T[i] ** (a + b - 7) / (a + b - 7)
    pins = {(i, k): v for i, k, v in pins_of(spec)}
    H, d = [], []
    for (i, k), v in pins.items():
        if i > 0:
            H.append(row(i - 1, k, T[i - 1]))
            d.append(v)
        if i < n:
            H.append(row(i, k, 0.0))
            d.append(v)
    for i in range(1, n):
        for k in range(4):
            if (i, k) not in pins:
                H.append(row(i - 1, k, T[i - 1]) - row(i, k, 0.0))
                d.append(np.zeros(3))
    H, d = np.array(H), np.array(d)
    m = H.shape[0]
    K = np.block([[2 * G, H.T], [H, np.zeros((m, m))]])
    rhs = np.vstack([np.zeros((N, 3)), d])
    scale = 1.0 / np.sqrt(np.abs(K).max(axis=1))  # symmetric equilibration of eq. (37)
    sol = np.linalg.solve(K * scale[:, None] * scale[None, :], rhs * scale[:, None]) * scale[:, None]
    c = sol[:N]
    cost = float(np.einsum("id,ij,jd->", c, G, c))
    return times, c.reshape(n, nv, 3), cost


def eval_reference(times, coeffs, t, k=0) -> np.ndarray:
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, coeffs.shape[0] - 1)
    out = np.empty((t.size, 3))
    for i in range(coeffs.shape[0]):
        sel = seg == i
        for a in range(3):
            p = Polynomial(coeffs[i, :, a])
            out[sel, a] = (p.deriv(k) if k else p)(t[sel] - times[i])
    return out


def with_order(spec: dict, method: str, order: int) -> dict:
    out = dict(spec, order=order)
    if method == "osqp":
        out["limits"] = dict(LOOSE)
    return out


# --- properties ------------------------------------------------------------------------


@PROPERTY
@given(spec=rest_to_rest_specs(), order=st.sampled_from([7, 9, 11, 13]))
def test_methods_agree_with_each_other_and_with_the_scipy_spline(spec, order):
    """GIVEN a random rest-to-rest spec with position-only interior waypoints
    WHEN planned by Euler-Lagrange, the QP and OSQP (inactive bound) at a random order
    THEN all three equal scipy's clamped degree-7 interpolating spline to 1e-6 m on a dense
    grid, meet every pin to 1e-9, are continuous up to jerk and finite everywhere.
    """
    wps = spec["waypoints"]
    times = np.array([w["t"] for w in wps])
    pts = np.array([w["position"] for w in wps])
    ends = [(1, np.zeros(3)), (2, np.zeros(3)), (3, np.zeros(3))]
    truth = make_interp_spline(times, pts, k=7, bc_type=(ends, ends))
    t = np.linspace(times[0], times[-1], 2001)
    assert np.max(np.abs(truth(t, 1))) < 0.5 * LOOSE["velocity_m_s"]  # so OSQP's bound is inactive
    for method in ("euler-lagrange", "qp", "osqp"):
        traj = plan(with_order(spec, method, order), method)
        assert np.max(np.abs(traj.position_derivative(t, 0) - truth(t))) <= 1e-6, method
        check_pins_continuity_finite(traj, spec)


@PROPERTY
@given(spec=pinned_specs(), order=st.sampled_from([7, 9, 11, 13]))
def test_random_pins_match_eq_37_solved_literally(spec, order):
    """GIVEN a random spec with position everywhere, velocity at both ends and random
    velocity / acceleration / jerk pins anywhere (non-zero boundary conditions, as a perch)
    WHEN planned by the three methods
    THEN each equals the KKT solution of eq. (37) in the paper's monomial basis to 1e-6 m,
    its cost equals that solution's to 1e-7 relative, and pins, continuity and finiteness hold.
    """
    times, ref, ref_cost = kkt_reference(spec)
    t = np.linspace(times[0], times[-1], 2001)
    truth = eval_reference(times, ref, t)
    assert np.max(np.abs(eval_reference(times, ref, t, 1))) < 0.5 * LOOSE["velocity_m_s"]  # OSQP's bound inactive
    for method in ("euler-lagrange", "qp", "osqp"):
        traj = plan(with_order(spec, method, order), method)
        assert np.max(np.abs(traj.position_derivative(t, 0) - truth)) <= 1e-6, method
        assert math.isclose(traj.cost, ref_cost, rel_tol=1e-7, abs_tol=1e-9), (method, traj.cost, ref_cost)
        check_pins_continuity_finite(traj, spec)


@FAST_PROPERTY
@given(spec=rest_to_rest_specs(min_waypoints=4))
def test_position_only_everywhere_gives_the_natural_spline(spec):
    """GIVEN >= 4 waypoints with position only (end derivatives free)
    WHEN planned by Euler-Lagrange and the QP (order 11)
    THEN the trajectory is the degree-7 interpolating spline with natural ends
    (d^4 = d^5 = d^6 = 0, the free-end optimality conditions), to 1e-6 m.
    """
    for w in spec["waypoints"]:
        for key in ("velocity", "acceleration", "jerk"):
            w.pop(key, None)
    wps = spec["waypoints"]
    times = np.array([w["t"] for w in wps])
    pts = np.array([w["position"] for w in wps])
    natural = [(4, np.zeros(3)), (5, np.zeros(3)), (6, np.zeros(3))]
    truth = make_interp_spline(times, pts, k=7, bc_type=(natural, natural))
    t = np.linspace(times[0], times[-1], 2001)
    for method in ("euler-lagrange", "qp"):
        traj = plan(with_order(spec, method, 11), method)
        assert np.max(np.abs(traj.position_derivative(t, 0) - truth(t))) <= 1e-6, method


@FAST_PROPERTY
@given(a=pinned_specs(), b_points=st.lists(point, min_size=6, max_size=6), b_vectors=st.lists(small_vector, min_size=18, max_size=18), alpha=small)
def test_the_optimum_is_linear_in_the_pinned_values(a, b_points, b_vectors, alpha):
    """GIVEN two specs with the same times and the same pinned (vertex, derivative) pairs
    WHEN the pinned values are combined as a + alpha b
    THEN the planned trajectory is traj(a) + alpha traj(b) (the optimum of a quadratic cost
    under linear constraints is linear in their right-hand side), to 1e-8 relative.
    """
    b = {"waypoints": []}
    vectors = iter(b_vectors)
    for i, w in enumerate(a["waypoints"]):
        wb = {"t": w["t"], "position": list(b_points[i])}
        for key in ("velocity", "acceleration", "jerk"):
            if key in w:
                wb[key] = list(next(vectors))
        b["waypoints"].append(wb)
    combo = {"waypoints": []}
    for wa, wb in zip(a["waypoints"], b["waypoints"]):
        wc = {"t": wa["t"]}
        for key in KEYS:
            if key in wa:
                wc[key] = (np.asarray(wa[key]) + alpha * np.asarray(wb[key])).tolist()
        combo["waypoints"].append(wc)
    ta, tb, tc = (plan(s, "euler-lagrange") for s in (a, b, combo))
    t = dense(ta)
    for k in range(5):
        expected = ta.position_derivative(t, k) + alpha * tb.position_derivative(t, k)
        got = tc.position_derivative(t, k)
        assert np.max(np.abs(got - expected)) <= 1e-8 * max(1.0, float(np.max(np.abs(expected)))), k


@FAST_PROPERTY
@given(spec=pinned_specs(), shift=st.floats(-100.0, 100.0), offset=point)
def test_shifting_time_or_translating_space_moves_the_optimum_with_it(spec, shift, offset):
    """GIVEN a random pinned spec
    WHEN every time is shifted by `shift` s, or every position translated by `offset` m
    THEN the trajectory is the same one shifted in time / translated in space; the cost
    is unchanged in both cases.
    """
    base = plan(spec, "qp")
    shifted = {"waypoints": [dict(w, t=w["t"] + shift) for w in spec["waypoints"]], "order": 11}
    moved = {"waypoints": [dict(w, position=(np.asarray(w["position"]) + offset).tolist()) for w in spec["waypoints"]]}
    ts, tm = plan(shifted, "qp"), plan(moved, "qp")
    t = dense(base)
    assert np.max(np.abs(ts.position_derivative(t + shift, 0) - base.position_derivative(t, 0))) <= 1e-7
    assert np.max(np.abs(tm.position_derivative(t, 0) - base.position_derivative(t, 0) - np.asarray(offset))) <= 1e-7
    assert math.isclose(ts.cost, base.cost, rel_tol=1e-7, abs_tol=1e-9)
    assert math.isclose(tm.cost, base.cost, rel_tol=1e-7, abs_tol=1e-9)


@FAST_PROPERTY
@given(spec=rest_to_rest_specs(), factor=st.floats(0.5, 2.0))
def test_scaling_time_keeps_the_path_and_scales_the_cost_by_the_seventh_power(spec, factor):
    """GIVEN a rest-to-rest spec with position-only interior waypoints
    WHEN every segment time is multiplied by `factor` (start time kept)
    THEN the new trajectory at t0 + factor (t - t0) is the old one at t (the same path,
    flown slower or faster), and the cost is divided by factor^7 (eq. 29: snap ~ T^-4).
    """
    t0 = spec["waypoints"][0]["t"]
    base = plan(spec, "euler-lagrange")
    scaled = {"waypoints": [dict(w, t=t0 + factor * (w["t"] - t0)) for w in spec["waypoints"]]}
    traj = plan(scaled, "euler-lagrange")
    t = dense(base)
    assert np.max(np.abs(traj.position_derivative(t0 + factor * (t - t0), 0) - base.position_derivative(t, 0))) <= 1e-7
    assert math.isclose(traj.cost, base.cost / factor**7, rel_tol=1e-7, abs_tol=1e-9)


@FAST_PROPERTY
@given(spec=rest_to_rest_specs())
def test_yaw_turns_the_short_way_between_consecutive_waypoints(spec):
    """GIVEN random yaws in [-pi, pi] at every waypoint
    WHEN planned
    THEN at each waypoint the planned yaw equals the given one modulo 2 pi, between
    consecutive waypoints it changes by at most pi (never the long way round), and the yaw
    is the clamped cubic spline (the minimizer of eq. 30 with zero end rates) through the
    planned waypoint yaws, to 1e-9 rad.
    """
    traj = plan(spec, "euler-lagrange")
    wps = spec["waypoints"]
    planned = [traj.yaw_derivative(w["t"], 0) for w in wps]
    for w, y in zip(wps, planned):
        assert abs(math.remainder(y - w["yaw"], 2 * math.pi)) <= 1e-9
    for y0, y1 in zip(planned, planned[1:]):
        assert abs(y1 - y0) <= math.pi + 1e-9
    times = np.array([w["t"] for w in wps])
    truth = CubicSpline(times, planned, bc_type="clamped")
    t = dense(traj)
    assert np.max(np.abs(traj.yaw_derivative(t, 0) - truth(t))) <= 1e-9


@PROPERTY
@given(spec=rest_to_rest_specs(min_waypoints=3), order=st.sampled_from([9, 11]), fraction=st.floats(0.8, 0.97))
def test_osqp_with_an_active_velocity_bound_meets_it_or_says_infeasible(spec, order, fraction):
    """GIVEN a random spec and a per-axis velocity bound at `fraction` of the largest |v| the
    unconstrained optimum reaches at OSQP's sample points (so the bound is active)
    WHEN planned by OSQP
    THEN either PlanError says the limits are infeasible, or the bound holds at every sample
    point (1e-6), pins and continuity hold, and the cost is at least the unconstrained one.
    (Order 7, where the feasible set can be very thin, has its own deterministic test in
    test_generators.py.)
    """
    free = plan(dict(spec, order=order), "qp")
    taus = np.linspace(0.0, 1.0, 12)
    samples = np.concatenate([free.times_s[i] + taus * free.durations_s[i] for i in range(free.n_segments)])
    vmax = np.max(np.abs(free.position_derivative(samples, 1)), axis=0)
    bound = np.maximum(fraction * vmax, 1e-3)
    limited = dict(spec, order=order, limits={"velocity_m_s": bound.tolist()})
    try:
        traj = plan(limited, "osqp")
    except PlanError as e:
        assert str(e).startswith("limits") and "infeasible" in str(e), str(e)
        event("infeasible")
        return
    event("feasible")
    v = np.abs(traj.position_derivative(samples, 1))
    assert np.all(v <= bound + 1e-6)
    check_pins_continuity_finite(traj, spec)
    assert traj.cost >= free.cost * (1 - 1e-9)
