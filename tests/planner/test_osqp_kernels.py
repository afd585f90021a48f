"""The OSQP method's compiled kernels against independent truth.

* The refinement (:func:`offboard.planner.osqp_qp._refine`, an active-set loop on the
  range-space form) against cvxopt's interior-point solution of the same reduced QP,
  with the KKT conditions checked directly on its result, from OSQP-like, empty and
  wrong starting active sets; its LU fallback for dependent active rows against the
  closed-form solution of a small KKT system.
* The dense-grid check (:func:`offboard.planner.osqp_qp._dense_check`) against a brute
  force numpy evaluation of the polynomials on the same grid.
* Each kernel compiles one specialization, whichever kind of problem is planned.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from offboard.bench.planner import problem_specs
from offboard.planner import parse_spec, plan
from offboard.planner import osqp_qp
from offboard.planner.spec import Limits

REST = {"velocity": [0.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0], "jerk": [0.0, 0.0, 0.0]}


def tour_spec(vmax_fraction: float = 0.8, order: int = 7) -> dict:
    """Problem (d) of issue 2 (the benchmark's own problem (c)): 10 waypoints, rest at both ends,
    |v_a| <= ``vmax_fraction`` of the free peak, at polynomial ``order``."""
    c = problem_specs()["c"]
    free = plan(c, "euler-lagrange")
    t = np.linspace(free.start_time_s, free.end_time_s, 20001)
    peak = np.abs(free.position_derivative(t, 1)).max(axis=0)
    return {**c, "order": order, "limits": {"velocity_m_s": (vmax_fraction * peak).tolist()}}


def reduced_qp(axis: int, order: int = 7):
    """(P, L, q, w_unc, A, lower, upper) of one axis of (d) as OSQP gets it."""
    pr = parse_spec(tour_spec(order=order))
    lim = pr.limits
    red = (osqp_qp._hermite_reduced if order == 7 else osqp_qp._legendre_reduced)(pr, lim.samples_per_segment, {1})
    keep = red.structure.keep
    A = osqp_qp._axis_rows(red, lim, keep)
    lower, upper = osqp_qp._axis_bounds(red, lim, keep)
    P = red.P
    L = np.linalg.cholesky(P)
    q = np.ascontiguousarray(red.q[:, axis])
    w_unc = -np.linalg.solve(P, q)
    return P, L, q, w_unc, np.ascontiguousarray(A), lower[axis].copy(), upper[axis].copy()


def cvxopt_qp(P, q, A, lower, upper):
    """(w, y) of min 1/2 w^T P w + q^T w s.t. lower <= A w <= upper by cvxopt; y in OSQP's
    convention (> 0 on an upper bound, < 0 on a lower)."""
    from cvxopt import matrix, solvers

    solvers.options["show_progress"] = False
    solvers.options["abstol"] = solvers.options["reltol"] = solvers.options["feastol"] = 1e-10
    s = 1.0 / np.max(np.abs(P))
    G = np.vstack([A, -A])
    h = np.concatenate([upper, -lower])
    sol = solvers.qp(matrix(s * P), matrix(s * q), matrix(G), matrix(h))
    assert sol["status"] == "optimal"
    z = np.array(sol["z"]).ravel() / s
    m = A.shape[0]
    return np.array(sol["x"]).ravel(), z[:m] - z[m:]


def assert_kkt(P, q, A, lower, upper, w, tol=1e-9):
    """The KKT conditions of the QP at w, checked directly: primal feasibility, and multipliers
    of the rows active at w (least squares on stationarity) with the sign of their bound and a
    stationarity residual at rounding level."""
    Aw = A @ w
    scale = max(1.0, np.abs(Aw).max())
    assert np.all(Aw <= upper + tol * scale) and np.all(Aw >= lower - tol * scale)
    at_upper = np.abs(Aw - upper) <= 1e-8 * scale
    at_lower = np.abs(Aw - lower) <= 1e-8 * scale
    act = at_upper | at_lower
    g = P @ w + q
    if not act.any():
        assert np.max(np.abs(g)) <= 1e-8 * max(1.0, np.abs(q).max())
        return
    lam, *_ = np.linalg.lstsq(A[act].T, -g, rcond=None)  # P w + q + A_act^T lam = 0
    resid = g + A[act].T @ lam
    assert np.max(np.abs(resid)) <= 1e-8 * max(1.0, np.abs(q).max(), np.abs(P @ w).max())
    side = np.where(at_upper[act], 1.0, -1.0)
    assert np.all(lam * side >= -1e-7 * max(1.0, np.abs(lam).max()))


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("start", ["cvxopt duals", "empty", "split multipliers"])
def test_refinement_is_the_optimum_cvxopt_finds_and_meets_the_kkt_conditions(axis, start):
    """GIVEN one axis of problem (d) (velocity bounds active on every axis)
    WHEN the refinement starts from cvxopt's active set, from no active row at all, or from
    cvxopt's active set with every active row's multiplier shared with its inactive
    neighbours (what OSQP's loose pass may return: rows that are not active at the optimum)
    THEN it certifies, its w is cvxopt's to 1e-6 relative, and the KKT conditions hold at it
    (every row within its bounds, active rows' multipliers of the right sign).
    """
    P, L, q, w_unc, A, lower, upper = reduced_qp(axis)
    w_ref, y_ref = cvxopt_qp(P, q, A, lower, upper)
    y = y_ref.copy()
    y[np.abs(y) < 1e-6 * max(1.0, np.abs(y).max())] = 0.0  # cvxopt's duals of inactive rows are ~1e-10, not 0
    if start == "empty":
        y[:] = 0.0
    elif start == "split multipliers":
        for i in np.flatnonzero(y_ref * (y != 0.0)):
            for j in (i - 1, i + 1):
                if 0 <= j < y.size and y[j] == 0.0:
                    y[j] = 0.3 * y[i]
        assert np.count_nonzero(y) > np.count_nonzero(np.abs(y_ref) > 1e-6 * np.abs(y_ref).max())
    assert np.count_nonzero(np.abs(y_ref) > 1e-6 * np.abs(y_ref).max()) >= 1  # the bounds are active
    w, certified = osqp_qp._refine(P, L, q, w_unc, A, lower, upper, np.zeros_like(w_unc), y)
    assert certified
    assert np.max(np.abs(w - w_ref)) <= 1e-6 * max(1.0, np.abs(w_ref).max())
    assert_kkt(P, q, A, lower, upper, w)
    # The result depends only on the final active set: every start gives the same w.
    w_cvx, _ = osqp_qp._refine(P, L, q, w_unc, A, lower, upper, np.zeros_like(w_unc), y_ref)
    assert np.max(np.abs(w - w_cvx)) <= 1e-12 * max(1.0, np.abs(w).max())


def test_refinement_at_order_11_null_space_coordinates():
    """GIVEN axis x of (d) at order 11 (null-space unknowns, dense rows)
    WHEN refined from cvxopt's active set THEN certified, cvxopt's optimum, KKT conditions hold."""
    P, L, q, w_unc, A, lower, upper = reduced_qp(0, order=11)
    w_ref, y = cvxopt_qp(P, q, A, lower, upper)
    w, certified = osqp_qp._refine(P, L, q, w_unc, A, lower, upper, np.zeros_like(w_unc), y)
    assert certified
    assert np.max(np.abs(w - w_ref)) <= 1e-6 * max(1.0, np.abs(w_ref).max())
    assert_kkt(P, q, A, lower, upper, w)


@pytest.mark.parametrize("seed", range(12))
def test_refinement_on_random_qps(seed):
    """GIVEN random strictly convex QPs (6 unknowns, 14 two-sided rows, some bounds active)
    WHEN refined from cvxopt's active set and from none
    THEN every certified answer is cvxopt's optimum and meets the KKT conditions, and the
    start from cvxopt's active set is always certified.
    """
    rng = np.random.default_rng(seed)
    n, m = 6, 14
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.5 * np.eye(n)
    q = rng.normal(size=n) * 3.0
    A = rng.normal(size=(m, n))
    w_unc = -np.linalg.solve(P, q)
    mid = A @ w_unc
    half = rng.uniform(0.2, 2.0, m) * np.abs(mid).max() / 2
    centre = rng.uniform(-1.0, 1.0, m) * half
    lower, upper = centre - half, centre + half
    lower[::5] = -osqp_qp._OSQP_INFTY  # some one-sided rows
    L = np.linalg.cholesky(P)
    w_ref, y_ref = cvxopt_qp(P, q, A, np.maximum(lower, -1e6), upper)
    for y, must in ((y_ref, True), (np.zeros(m), False)):
        w, certified = osqp_qp._refine(P, L, q, w_unc, A, lower, upper, np.zeros(n), y)
        assert certified or not must
        if certified:
            assert np.max(np.abs(w - w_ref)) <= 1e-6 * max(1.0, np.abs(w_ref).max())
            assert_kkt(P, q, A, lower, upper, w)


def test_refinement_gives_up_on_an_infeasible_set_of_rows():
    """GIVEN rows that contradict each other (w_0 <= -1 and w_0 >= 1)
    WHEN refined THEN not certified, and OSQP's w comes back unchanged."""
    P = np.eye(3)
    L = np.eye(3)
    q = np.zeros(3)
    A = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    lower, upper = np.array([-10.0, 1.0]), np.array([-1.0, 10.0])
    w_osqp = np.array([0.1, 0.2, 0.3])
    w, certified = osqp_qp._refine(P, L, q, np.zeros(3), A, lower, upper, w_osqp, np.array([1.0, -1.0]))
    assert not certified
    assert w is w_osqp


def test_dependent_active_rows_are_solved_by_lu_on_the_kkt_system():
    """GIVEN P = delta I (delta = 1e-3) and active rows e_0 and e_0 + eps e_1 with eps = 2^-27,
    so that the range-space matrix A P^-1 A^T = [[1, 1], [1, 1 + eps^2]] / delta rounds to a
    singular one (its Cholesky fails), while partial pivoting on the KKT system, which
    starts on the constraint rows, keeps it regular
    WHEN the equality step solves it
    THEN the LU fallback gives the closed-form solution w = (b_0, c, -q_2 / delta),
    lam_1 = -(delta c + q_1) / eps, lam_0 = -(delta b_0 + q_0) - lam_1.
    """
    eps, delta, n = 2.0**-27, 1e-3, 3
    P, L = delta * np.eye(n), np.sqrt(delta) * np.eye(n)
    q = np.array([0.5, -0.25, 2.0])
    A = np.array([[1.0, 0.0, 0.0], [1.0, eps, 0.0]])
    B = np.linalg.solve(L, A.T)
    S = B.T @ B
    assert S[1, 1] - S[0, 1] ** 2 / S[0, 0] <= 0.0  # the range-space Cholesky cannot go on
    b0, c = 0.75, 1.5
    upper = np.array([b0, b0 + eps * c])
    lower = upper - 10.0
    side = np.array([1, 1], dtype=np.int64)
    rows = np.array([0, 1], dtype=np.int64)
    w, lam = np.empty(n), np.empty(2)
    assert osqp_qp._equality_step(L, P, q, -q / delta, A, lower, upper, side, rows, 2, w, lam)
    lam1 = -(delta * c + q[1]) / eps
    assert w == pytest.approx([b0, c, -q[2] / delta], rel=1e-9)
    assert lam[1] == pytest.approx(lam1, rel=1e-9)
    assert lam[0] == pytest.approx(-(delta * b0 + q[0]) - lam1, rel=1e-9)


def test_exactly_dependent_active_rows_are_singular():
    """GIVEN the same row active twice (the KKT system is singular) WHEN the equality step
    solves it THEN it reports the singularity (the refinement then gives up)."""
    P, L, q = np.eye(2), np.eye(2), np.zeros(2)
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    upper = np.array([1.0, 1.0])
    w, lam = np.empty(2), np.empty(2)
    ok = osqp_qp._equality_step(L, P, q, q.copy(), A, upper - 5, upper, np.array([1, 1]), np.array([0, 1]), 2, w, lam)
    assert not ok


# --- dense-grid check ---------------------------------------------------------------------


def brute_force_violations(times, coeffs, limits: Limits, vehicle, n_samples):
    """The dense check's answer by plain numpy polynomial evaluation, point by point."""
    t = np.linspace(times[0], times[-1], 10 * n_samples + 1)
    n = coeffs.shape[0]
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 1)
    T = np.diff(times)
    tau = (t - times[seg]) / T[seg]
    d = np.empty((3, t.size, 3))
    for k in range(3):
        for p in range(t.size):
            for a in range(3):
                poly = np.polynomial.Polynomial(coeffs[seg[p], :, a]).deriv(k) if k else np.polynomial.Polynomial(coeffs[seg[p], :, a])
                d[k, p, a] = poly(tau[p]) / T[seg[p]] ** k
    out = []

    def first(values, bound, name, upper=True):
        bad = values > bound + 1e-6 if upper else values < bound - 1e-6
        if bad.any():
            i = int(np.argmax(bad))
            out.append((t[i], name, values[i], bound))

    for a in range(3):
        if limits.velocity_m_s is not None:
            first(np.abs(d[1, :, a]), limits.velocity_m_s[a], f"|velocity {'xyz'[a]}| m/s")
    for a in range(3):
        if limits.acceleration_m_s2 is not None:
            first(np.abs(d[2, :, a]), limits.acceleration_m_s2[a], f"|acceleration {'xyz'[a]}| m/s^2")
    for a in range(3):
        if limits.position_max_m is not None:
            first(d[0, :, a], limits.position_max_m[a], f"position {'xyz'[a]} m")
        if limits.position_min_m is not None:
            first(d[0, :, a], limits.position_min_m[a], f"position {'xyz'[a]} m", upper=False)
    if vehicle is not None:
        acc = d[2].copy()
        acc[:, 2] += vehicle.gravity_m_s2
        u1 = vehicle.mass_kg * np.linalg.norm(acc, axis=1)
        first(u1, vehicle.thrust_max_n, "thrust N")
        first(u1, vehicle.thrust_min_n, "thrust N", upper=False)
    return out


@pytest.mark.parametrize("seed", range(10))
def test_dense_check_finds_the_first_violation_of_every_limit_as_brute_force_does(seed):
    """GIVEN a random piecewise polynomial (random degree 7 or 11, 1-6 segments of random
    durations, one very short) and random bounds on every quantity (some exceeded, some not,
    some absent), thrust included
    WHEN the dense check runs
    THEN its violations are brute force numpy's: same order, same grid time and bound
    exactly, same value to 1e-12 relative.
    """
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(1, 7))
    deg = int(rng.choice([7, 11]))
    T = rng.uniform(0.3, 3.0, n)
    if n > 2:
        T[1] = 0.01  # shorter than the grid spacing: no grid point on it
    times = np.concatenate([[rng.uniform(-1, 1)], T]).cumsum()
    coeffs = rng.normal(size=(n, deg + 1, 3)) * rng.uniform(0.1, 2.0)
    ns = int(rng.integers(2, 15))
    t = np.linspace(times[0], times[-1], 10 * ns * n + 1)
    evaluated = osqp_qp._grid_derivatives(times, coeffs, t, [0, 1, 2])

    def bound(k, frac):  # a bound that a fraction of the grid exceeds (frac <= 0: none)
        return np.quantile(np.abs(evaluated[k]), 1.0 - frac, axis=0) if frac > 0 else np.abs(evaluated[k]).max(axis=0) + 1.0

    pick = rng.uniform(size=6)
    lim = Limits(
        velocity_m_s=bound(1, rng.uniform(-0.3, 0.3)) if pick[0] < 0.8 else None,
        acceleration_m_s2=bound(2, rng.uniform(-0.3, 0.3)) if pick[1] < 0.6 else None,
        position_min_m=np.quantile(evaluated[0], rng.uniform(0, 0.2), axis=0) if pick[2] < 0.5 else None,
        position_max_m=np.quantile(evaluated[0], rng.uniform(0.8, 1.0), axis=0) if pick[3] < 0.5 else None,
        thrust=pick[4] < 0.5,
        samples_per_segment=ns,
    )
    vehicle = None
    if lim.thrust:
        acc = evaluated[2] + [0.0, 0.0, 9.81]
        u1 = 0.5 * np.linalg.norm(acc, axis=1)
        vehicle = SimpleNamespace(mass_kg=0.5, gravity_m_s2=9.81, thrust_min_n=float(np.quantile(u1, 0.1)),
                                  thrust_max_n=float(np.quantile(u1, rng.uniform(0.7, 1.0))))
    got = osqp_qp._dense_check(times, coeffs, SimpleNamespace(limits=lim), vehicle, n * ns)
    want = brute_force_violations(times, coeffs, lim, vehicle, n * ns)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g[0] == w[0] and g[1] == w[1] and g[3] == w[3]
        assert g[2] == pytest.approx(w[2], rel=1e-12, abs=1e-12)


def test_dense_check_grid_matches_brute_force_evaluation():
    """GIVEN a random 4-segment degree-7 polynomial WHEN the dense check's evaluation is read
    back THEN position, velocity and acceleration are numpy's polynomial values to 1e-12."""
    rng = np.random.default_rng(7)
    times = np.array([0.0, 0.7, 2.0, 2.05, 4.0])
    coeffs = rng.normal(size=(4, 8, 3))
    t = np.linspace(0.0, 4.0, 481)
    got = osqp_qp._grid_derivatives(times, coeffs, t, [0, 1, 2])
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, 3)
    tau = (t - times[seg]) / np.diff(times)[seg]
    for k in range(3):
        want = np.array([[np.polynomial.Polynomial(coeffs[s, :, a]).deriv(k)(x) / np.diff(times)[s] ** k for a in range(3)]
                         for s, x in zip(seg, tau)])
        assert np.max(np.abs(got[k] - want)) <= 1e-12 * max(1.0, np.abs(want).max())


# --- one specialization per kernel --------------------------------------------------------


def test_each_kernel_compiles_one_specialization():
    """GIVEN plans of every kind (order 7 per axis, order 11 per axis, thrust-coupled, a
    position box with one open side, the test helpers above)
    WHEN they have run THEN every compiled kernel of the OSQP method has exactly one
    signature (each compile costs seconds of CI time)."""
    plan(tour_spec(), "osqp")
    plan(tour_spec(order=11), "osqp")
    spec = tour_spec()
    spec["limits"] = {"position_max_m": [10.0, 10.0, 10.0], "acceleration_m_s2": [3.0, 3.0, 3.0]}
    plan(spec, "osqp")
    spec["limits"] = {"thrust": True, "velocity_m_s": [5.0, 5.0, 5.0]}
    spec["waypoints"] = spec["waypoints"][:4]
    plan(spec, "osqp")
    test_dense_check_grid_matches_brute_force_evaluation()
    kernels = {name: v for name, v in vars(osqp_qp).items() if hasattr(v, "signatures") and hasattr(v, "py_func")}
    entry = {"_refine_kernel", "_grid_kernel", "_hermite_kernel", "_hermite_finish", "_pins_kernel"}
    assert entry <= set(kernels)
    for name, k in kernels.items():  # helpers called only from compiled code may have none
        assert len(k.signatures) == (1 if name in entry else len(k.signatures[:1])), (name, k.signatures)


# --- order-7 reduced problem and pin check ------------------------------------------------


def pinned_tour_spec() -> dict:
    """(d) with a velocity pinned at waypoint 3, an acceleration at waypoint 6, a position box
    and acceleration limits too (three limited orders, pinned and free unknowns mixed)."""
    spec = tour_spec()
    spec["waypoints"][3]["velocity"] = [0.3, -0.2, 0.1]
    spec["waypoints"][6]["acceleration"] = [0.5, 0.0, -0.4]
    spec["limits"] = {**spec["limits"], "acceleration_m_s2": [4.0, 4.0, 4.0],
                      "position_min_m": [-20.0, -20.0, -20.0], "position_max_m": [20.0, 20.0, 20.0]}
    return spec


@pytest.mark.parametrize("make", [tour_spec, pinned_tour_spec])
def test_order_7_reduced_problem_is_the_trajectory_it_describes(make):
    """GIVEN (d), and (d) with interior pins and three limited orders
    WHEN the order-7 reduced problem is built (one compiled pass) and random unknowns W are
    turned into a trajectory by its finish()
    THEN for every W: rows[k] W + offsets[k] are the trajectory's own k-th derivatives at the
    sample points (Trajectory.position_derivative); the reported cost is the snap integral by
    Gauss-Legendre quadrature and the quadratic 1/2 w^T P w + q^T w plus the cost at W = 0;
    the pins hold; L L^T = P and w0 = -P^-1 q; and A, lower, upper are the numpy
    construction's (_axis_rows, _axis_bounds) on the structure's rows.
    """
    from offboard.planner.trajectory import Trajectory

    pr = parse_spec(make())
    lim = pr.limits
    orders = {k for k, b in ((1, lim.velocity_m_s), (2, lim.acceleration_m_s2), (0, lim.position_max_m)) if b is not None}
    red = osqp_qp._hermite_reduced(pr, lim.samples_per_segment, orders)
    L, w0, A, lower, upper, status = red.per_axis
    assert status == 0
    assert np.allclose(L @ L.T, red.P, rtol=1e-12, atol=1e-12 * np.abs(red.P).max())
    assert np.allclose(w0.T, -np.linalg.solve(red.P, red.q), rtol=1e-9, atol=1e-9 * np.abs(w0).max())
    keep = red.structure.keep
    assert np.array_equal(A, osqp_qp._axis_rows(red, lim, keep))
    lo, hi = osqp_qp._axis_bounds(red, lim, keep)
    assert np.array_equal(lower, lo) and np.array_equal(upper, hi)
    ns = lim.samples_per_segment
    T = pr.durations_s
    t = np.concatenate([pr.times_s[i] + np.linspace(0.0, 1.0, ns) * T[i] for i in range(T.size)])
    t = np.minimum(t, pr.times_s[-1])
    _, cost0 = red.finish(np.zeros((red.n, 3)))
    rng = np.random.default_rng(3)
    for _ in range(3):
        W = rng.normal(size=(red.n, 3))
        coeffs, cost = red.finish(W)
        traj = Trajectory(pr.times_s, coeffs, np.zeros((T.size, 4)))
        for k in orders:
            # the sample at tau = 1 of segment i is evaluated on segment i + 1 by the trajectory: continuity
            want = traj.position_derivative(t, k)
            got = red.rows[k] @ W + red.offsets[k]
            assert np.max(np.abs(got - want)) <= 1e-9 * max(1.0, np.abs(want).max())
        assert cost == pytest.approx(traj.snap_cost_by_quadrature(), rel=1e-9)
        quad = sum(0.5 * W[:, a] @ red.P @ W[:, a] + red.q[:, a] @ W[:, a] for a in range(3))
        assert cost == pytest.approx(cost0 + quad, rel=1e-9)
        for i, v in enumerate(pr.vertices):
            for k, val in v.constraints.items():
                assert np.allclose(traj.position_derivative(pr.times_s[i], k), val, atol=1e-9)


def test_pin_check_agrees_with_a_plain_evaluation():
    """GIVEN random pins (positions, velocities, accelerations at random waypoints) and random
    limits, thrust included
    WHEN the compiled pin check runs THEN it says what a plain Python evaluation of the
    conditions says (|v|, |a| beyond their bounds by 1e-12, a position outside the box, a
    pinned acceleration needing a thrust outside [min, max])."""
    from offboard.planner.osqp_qp import _any_pin_beyond_limits, vehicle_of

    rng = np.random.default_rng(11)
    verdicts = []
    for trial in range(60):
        spec = {"waypoints": [{"t": float(i), "position": rng.uniform(-2, 2, 3).tolist()} for i in range(4)], "order": 7}
        for w in spec["waypoints"]:
            for key in ("velocity", "acceleration"):
                if rng.uniform() < 0.4:
                    w[key] = rng.uniform(-2, 2, 3).tolist()
        spec["waypoints"][0].update(REST)
        limits = {"velocity_m_s": rng.uniform(0.5, 2.5, 3).tolist()}
        if rng.uniform() < 0.5:
            limits["acceleration_m_s2"] = rng.uniform(0.5, 2.5, 3).tolist()
        if rng.uniform() < 0.5:
            limits["position_min_m"] = rng.uniform(-2.5, -1.0, 3).tolist()
            limits["position_max_m"] = rng.uniform(1.0, 2.5, 3).tolist()
        limits["thrust"] = bool(rng.uniform() < 0.5)
        spec["limits"] = limits
        pr = parse_spec(spec)
        lim = pr.limits
        vehicle = vehicle_of(pr) if lim.thrust else None
        want = False
        for v in pr.vertices:
            for k, bound in ((1, lim.velocity_m_s), (2, lim.acceleration_m_s2)):
                if bound is not None and k in v.constraints and np.any(np.abs(v.constraints[k]) > bound + 1e-12):
                    want = True
            if 0 in v.constraints and lim.position_min_m is not None:
                want |= bool(np.any(v.constraints[0] < lim.position_min_m) or np.any(v.constraints[0] > lim.position_max_m))
            if vehicle is not None and 2 in v.constraints:
                u1 = vehicle.mass_kg * np.linalg.norm(v.constraints[2] + [0.0, 0.0, vehicle.gravity_m_s2])
                want |= not vehicle.thrust_min_n <= u1 <= vehicle.thrust_max_n
        assert _any_pin_beyond_limits(pr, vehicle) == want
        verdicts.append(want)
    assert 10 <= sum(verdicts) <= 50  # both verdicts are exercised
