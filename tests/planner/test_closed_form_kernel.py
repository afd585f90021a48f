"""The closed form's building blocks, called directly (offboard.planner.euler_lagrange).

The end-to-end agreement of the closed form with the QP, OSQP, scipy's splines
and an exact rational solution is in test_generators.py; here the compiled chain
solver and the batched single-segment solver are checked against their
definitions: a segment's polynomial meets its boundary conditions, the nodes the
chain returns are the derivatives of its own polynomials, and a pin pattern that
leaves the optimum undetermined is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from offboard.planner.euler_lagrange import HermiteStructure, solve_chain, solve_hermite, solve_segments_batch


def _real_time_derivative(coeffs_tau: np.ndarray, T: float, k: int, t: float) -> float:
    """k-th derivative at t (s) of a polynomial given in tau = t / T."""
    p = Polynomial(coeffs_tau).deriv(k) if k else Polynomial(coeffs_tau)
    return float(p(t / T)) / T**k


def test_batched_segments_meet_every_boundary_condition():
    """GIVEN 200 random segments (durations 0.2-5 s, random position..jerk at both ends)
    WHEN solved in one batched call
    THEN each degree-7 polynomial has exactly those derivatives at t = 0 and t = T (1e-9 relative)."""
    rng = np.random.default_rng(7)
    n = 200
    T = rng.uniform(0.2, 5.0, n)
    start, end = rng.normal(size=(n, 4, 3)), rng.normal(size=(n, 4, 3))
    c = solve_segments_batch(T, start, end)
    assert c.shape == (n, 8, 3)
    for i in range(0, n, 7):
        for ax in range(3):
            for k in range(4):
                for t, want in ((0.0, start[i, k, ax]), (T[i], end[i, k, ax])):
                    got = _real_time_derivative(c[i, :, ax], T[i], k, t)
                    assert got == pytest.approx(want, rel=1e-9, abs=1e-9 * T[i] ** -k)


@pytest.mark.parametrize("r", [4, 2])
def test_chain_nodes_are_the_derivatives_of_its_own_polynomials(r):
    """GIVEN a 4-segment chain, rest at both ends, positions pinned inside (r = 4: position..jerk;
    r = 2: yaw and yaw rate)
    WHEN solved with its nodes
    THEN pinned nodes come back unchanged, and every node equals the derivatives of the two
    polynomials that meet there (continuity up to order r - 1)."""
    rng = np.random.default_rng(3)
    T = np.array([1.0, 0.4, 2.5, 1.3])
    m = 3 if r == 4 else 1
    mask = np.zeros((5, r), dtype=bool)
    mask[:, 0] = True
    mask[0, :] = mask[-1, :] = True
    values = np.zeros((5, r, m))
    values[:, 0] = rng.normal(size=(5, m))
    values.setflags(write=False)  # as the planner passes its pins (one compiled specialization)
    coeffs, nodes = solve_chain(T, values, HermiteStructure(mask), with_nodes=True)
    assert coeffs.shape == (4, 2 * r, m) and nodes.shape == (5, r, m)
    np.testing.assert_array_equal(nodes[mask], values[mask])
    for i in range(4):
        for ax in range(m):
            for k in range(r):
                assert _real_time_derivative(coeffs[i, :, ax], T[i], k, 0.0) == pytest.approx(nodes[i, k, ax], abs=1e-9)
                assert _real_time_derivative(coeffs[i, :, ax], T[i], k, T[i]) == pytest.approx(nodes[i + 1, k, ax], abs=1e-9)
    # solve_hermite is the node half of the same solve.
    np.testing.assert_allclose(solve_hermite(T, mask, values), nodes, rtol=0, atol=1e-12)


def test_chain_with_only_end_positions_pinned_is_refused():
    """GIVEN one segment with only its end positions pinned (velocity, acceleration, jerk free:
    any straight line at constant velocity costs zero snap, so no unique optimum)
    WHEN solved
    THEN numpy.linalg.LinAlgError names the undetermined optimum."""
    mask = np.zeros((2, 4), dtype=bool)
    mask[:, 0] = True
    values = np.zeros((2, 4, 3))
    values[1, 0] = [1.0, 2.0, 3.0]
    values.setflags(write=False)
    with pytest.raises(np.linalg.LinAlgError, match="undetermined"):
        solve_chain(np.array([2.0]), values, HermiteStructure(mask))


def test_chain_minimizes_the_snap_integral_over_its_free_derivative():
    """GIVEN rest -> (1, 0, 0) at 1 s with only position pinned -> rest at 3 s (free: velocity,
    acceleration, jerk at the middle node)
    WHEN solved
    THEN moving any free middle derivative by +-1e-3 raises the snap integral (computed by
    Gauss-Legendre quadrature of the polynomials' snap, not by the solver's cost)."""
    T = np.array([1.0, 2.0])
    mask = np.ones((3, 4), dtype=bool)
    mask[1, 1:] = False
    values = np.zeros((3, 4, 3))
    values[1, 0] = [1.0, 0.0, 0.0]
    values.setflags(write=False)
    _, nodes = solve_chain(T, values, HermiteStructure(mask), with_nodes=True)
    x, w = np.polynomial.legendre.leggauss(12)

    def snap_integral(nd: np.ndarray) -> float:
        c = solve_segments_batch(T, nd[:-1], nd[1:])
        total = 0.0
        for i in range(2):
            tau = 0.5 * (x + 1.0)
            for ax in range(3):
                s = Polynomial(c[i, :, ax]).deriv(4)(tau) / T[i] ** 4
                total += 0.5 * T[i] * float(np.sum(w * s * s))
        return total

    best = snap_integral(nodes)
    assert math.isfinite(best) and best > 0.0
    for k in (1, 2, 3):
        for delta in (1e-3, -1e-3):
            moved = nodes.copy()
            moved[1, k, 0] += delta
            assert snap_integral(moved) > best


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_chain_with_a_duration_that_is_not_positive_is_refused(bad):
    """GIVEN a well-posed two-segment chain with one duration 0, negative or NaN WHEN solved
    THEN numpy.linalg.LinAlgError naming the durations (not a division by zero, not a result)."""
    mask = np.ones((3, 4), dtype=bool)
    mask[1, 1:] = False
    values = np.zeros((3, 4, 3))
    values[1, 0] = [1.0, 0.0, 0.0]
    values.setflags(write=False)
    with pytest.raises(np.linalg.LinAlgError, match="durations must be > 0"):
        solve_chain(np.array([1.0, bad]), values, HermiteStructure(mask))
