"""The OSQP method's structure cache: one solver per problem structure, no state across problems.

Problems with the same structure (pin pattern, order, samples per segment, kinds
of limits) share index arrays and one OSQP solver that is updated with each
problem's numbers. These tests check that a cached solver gives every problem its
own answer (bit for bit the answer of a fresh solver), that the answer is the
optimum an independent solver (cvxopt on the monomial statement) finds, that
errors and threads do not leave state behind, and that the dense-grid check sees
what the trajectory's own evaluation sees.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from offboard.planner import PlanError, parse_spec, plan
from offboard.planner import osqp_qp
from offboard.planner.spec import InfeasibleError
from tests.planner.monomial_qp import MonomialQP

REST = {"velocity": [0.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0], "jerk": [0.0, 0.0, 0.0]}


def tour(times, points, vmax, samples=12, order=7, **limits) -> dict:
    """A rest-to-rest tour through ``points`` at ``times``, free interior derivatives, |v| <= vmax."""
    wps = [{"t": float(t), "position": list(map(float, p))} for t, p in zip(times, points)]
    wps[0].update(REST)
    wps[-1].update(REST)
    return {"waypoints": wps, "order": order,
            "limits": {"velocity_m_s": list(vmax), "samples_per_segment": samples, **limits}}  # fmt: skip


# A and B share the structure (5 waypoints, rest at the ends, velocity limits, 12 samples)
# and differ in every number; both have active bounds on x.
SPEC_A = tour([0.0, 1.5, 3.0, 4.2, 6.0], [[0, 0, 1], [1.5, 0.5, 1.2], [3.0, -0.5, 1.0], [3.5, 1.0, 1.4], [5.0, 1.0, 1.0]], [1.85, 1.5, 5.0])
SPEC_B = tour([0.0, 1.0, 2.6, 4.0, 5.0], [[0, 1, 2], [1.0, 1.5, 2.2], [2.5, 0.0, 2.5], [4.0, 0.5, 2.0], [4.5, 0.0, 2.0]], [2.1, 1.6, 5.0])


def solved(spec):
    """(coefficients, cost, violations, OSQP iterations) of the OSQP plan."""
    traj = plan(spec, "osqp")
    return traj.position_coeffs, traj.cost, traj.limit_violations, traj.osqp_iterations


def assert_same(r1, r2):
    assert np.array_equal(r1[0], r2[0])
    assert r1[1:] == r2[1:]


@pytest.fixture(autouse=True)
def empty_cache():
    osqp_qp.clear_structure_cache()
    yield
    osqp_qp.clear_structure_cache()


def test_the_bounds_are_active_so_the_solver_has_work():
    """GIVEN the two tours WHEN planned unconstrained THEN their peak |v_x| exceeds the bound
    (so the OSQP answers below are constrained optima, not the closed form)."""
    for spec, axis in ((SPEC_A, 0), (SPEC_B, 0), (SPEC_B, 1)):
        free = plan({k: v for k, v in spec.items() if k != "limits"}, "euler-lagrange")
        t = np.linspace(free.start_time_s, free.end_time_s, 2001)
        assert np.abs(free.position_derivative(t, 1)[:, axis]).max() > spec["limits"]["velocity_m_s"][axis] * 1.05


def test_a_then_b_then_a_gives_a_its_own_answer_exactly():
    """GIVEN problems A and B of one structure
    WHEN A, B, A are planned in turn (B and the second A on the cached, updated solver)
    THEN the second A equals the first bit for bit (coefficients, cost, violations,
    iterations), B equals B planned on a fresh cache, and both shared one cache entry.
    """
    a1 = solved(SPEC_A)
    b = solved(SPEC_B)
    assert len(osqp_qp._STRUCTURES) == 1
    a2 = solved(SPEC_A)
    assert_same(a1, a2)
    osqp_qp.clear_structure_cache()
    assert_same(b, solved(SPEC_B))
    assert not np.allclose(a1[0], b[0])


def _cvxopt_axis(spec: dict, axis: int, degree: int = 7):
    """cvxopt's optimum of one axis: |r'| <= bound at the spec's samples, in monomials."""
    qp = MonomialQP(spec, axis, degree)
    bound = spec["limits"]["velocity_m_s"][axis]
    G, h = [], []
    for i in range(qp.n):
        for tau in np.linspace(0.0, 1.0, spec["limits"]["samples_per_segment"]):
            r = qp.row(i, 1, tau)
            G += [r, -r]
            h += [bound, bound]
    return qp.solve(G, h)


@pytest.mark.parametrize("axis", [0, 1])
def test_a_solve_on_a_reused_solver_is_the_optimum_cvxopt_finds(axis):
    """GIVEN A planned first (it sets up the cached solver)
    WHEN B is planned on the updated solver
    THEN each axis of B is cvxopt's optimum of that axis: cost to 1e-6 relative,
    trajectory to 1e-6 m, and the samples meet the bound.
    """
    solved(SPEC_A)
    traj = plan(SPEC_B, "osqp")
    status, cost, coeffs = _cvxopt_axis(SPEC_B, axis)
    assert status == "optimal"
    tau = np.linspace(0.0, 1.0, 201)
    powers = tau[:, None] ** np.arange(8)
    ours = powers @ traj.position_coeffs[:, :, axis].T
    theirs = powers @ coeffs.T
    assert np.max(np.abs(ours - theirs)) <= 1e-6
    T = traj.durations_s
    x, wt = np.polynomial.legendre.leggauss(20)  # the axis' snap integral, exact for degree 7
    total = 0.0
    for i in range(traj.n_segments):
        p = np.polynomial.Polynomial(traj.position_coeffs[i, :, axis]).deriv(4)
        total += 0.5 * float(np.sum(wt * p(0.5 * (x + 1)) ** 2)) / T[i] ** 7
    assert total == pytest.approx(cost, rel=1e-6)
    samples = np.concatenate([traj.times_s[i] + np.linspace(0, 1, 12) * T[i] for i in range(traj.n_segments)])
    v = traj.position_derivative(samples, 1)[:, axis]
    assert np.max(np.abs(v)) <= SPEC_B["limits"]["velocity_m_s"][axis] + 1e-9


def test_an_infeasible_problem_does_not_spoil_the_cached_solver():
    """GIVEN A planned once
    WHEN the same structure with a bound too tight to meet is planned (InfeasibleError)
    THEN planning A again gives the first answer exactly.
    """
    a1 = solved(SPEC_A)
    tight = tour([0.0, 1.5, 3.0, 4.2, 6.0], [[0, 0, 1], [1.5, 0.5, 1.2], [3.0, -0.5, 1.0], [3.5, 1.0, 1.4], [5.0, 1.0, 1.0]], [1.0, 5.0, 5.0])
    with pytest.raises(InfeasibleError):
        plan(tight, "osqp")
    assert_same(a1, solved(SPEC_A))


def test_different_structures_get_different_solvers():
    """GIVEN A, A with a pinned interior velocity, A at 8 samples, A with an acceleration limit
    and A at order 9
    WHEN planned one after another, then each again
    THEN there is one cache entry per structure and each answer equals its first one.
    """
    pinned = {**SPEC_A, "waypoints": [dict(w) for w in SPEC_A["waypoints"]]}
    pinned["waypoints"][2]["velocity"] = [0.5, 0.0, 0.0]
    specs = [
        SPEC_A,
        pinned,
        tour([0.0, 1.5, 3.0, 4.2, 6.0], [[0, 0, 1], [1.5, 0.5, 1.2], [3.0, -0.5, 1.0], [3.5, 1.0, 1.4], [5.0, 1.0, 1.0]], [1.85, 1.5, 5.0], samples=8),
        {**SPEC_A, "limits": {**SPEC_A["limits"], "acceleration_m_s2": [5.0, 5.0, 5.0]}},
        {**SPEC_A, "order": 9},
    ]
    first = [solved(s) for s in specs]
    assert len(osqp_qp._STRUCTURES) == len(specs)
    for s, r in zip(reversed(specs), reversed(first)):
        assert_same(r, solved(s))


def test_the_cache_is_bounded():
    """GIVEN more structures than the cache holds (samples per segment 2 .. max + 4)
    WHEN each is planned THEN the cache keeps at most its maximum, and an evicted
    structure, planned again, gives its first answer.
    """
    specs = [{**SPEC_A, "limits": {**SPEC_A["limits"], "samples_per_segment": n}} for n in range(2, osqp_qp._MAX_STRUCTURES + 6)]
    first = [solved(s) for s in specs]
    assert len(osqp_qp._STRUCTURES) == osqp_qp._MAX_STRUCTURES
    assert_same(first[0], solved(specs[0]))


def test_threads_planning_one_structure_get_their_own_answers():
    """GIVEN A and B (one structure) answered on a fresh cache
    WHEN four threads plan A or B ten times each, concurrently
    THEN every answer equals the sequential one.
    """
    want = {"A": solved(SPEC_A), "B": solved(SPEC_B)}
    osqp_qp.clear_structure_cache()
    errors: list[str] = []

    def work(name: str) -> None:
        spec = SPEC_A if name == "A" else SPEC_B
        for _ in range(10):
            got = solved(spec)
            if not (np.array_equal(got[0], want[name][0]) and got[1:] == want[name][1:]):
                errors.append(name)

    threads = [threading.Thread(target=work, args=(n,)) for n in "ABAB"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_dense_check_sees_what_the_trajectory_evaluates():
    """GIVEN A planned by OSQP (its bound on x is exceeded between samples)
    WHEN its violations are compared with Trajectory.position_derivative on the same grid
    THEN the grid evaluation agrees to 1e-12, every violation is the first grid point beyond
    the bound (by 1e-6) with the value the trajectory gives there, and no other limit is exceeded.
    """
    traj = plan(SPEC_A, "osqp")
    n_grid = 10 * traj.n_segments * 12 + 1
    t = np.linspace(traj.start_time_s, traj.end_time_s, n_grid)
    for k in (0, 1, 2):
        ours = osqp_qp._grid_derivatives(traj.times_s, traj.position_coeffs, t, [k])[k]
        assert np.max(np.abs(ours - traj.position_derivative(t, k))) <= 1e-12 * max(1.0, np.abs(ours).max())
    v = np.abs(traj.position_derivative(t, 1))
    bound = np.array(SPEC_A["limits"]["velocity_m_s"])
    beyond = v > bound + 1e-6
    assert beyond[:, 0].any()
    want = []
    for a in range(3):
        if beyond[:, a].any():
            i = int(np.argmax(beyond[:, a]))
            want.append((t[i], f"|velocity {'xyz'[a]}| m/s", v[i, a], bound[a]))
    assert len(traj.limit_violations) == len(want)
    for got, w in zip(traj.limit_violations, want):
        assert got[0] == w[0] and got[1] == w[1] and got[3] == w[3]
        assert got[2] == pytest.approx(w[2], rel=1e-12)


def test_a_pin_beyond_its_bound_is_named_as_before():
    """GIVEN A with waypoint 2 pinned to v_x = 2 m/s, beyond |v_x| <= 1.85
    WHEN planned THEN the PlanError names the waypoint and the bound (the vectorized
    pre-check must not hide the message)."""
    spec = {**SPEC_A, "waypoints": [dict(w) for w in SPEC_A["waypoints"]]}
    spec["waypoints"][2]["velocity"] = [2.0, 0.0, 0.0]
    with pytest.raises(PlanError, match=r"limits.velocity_m_s: infeasible: waypoint 2 pins velocity"):
        plan(spec, "osqp")
