"""Euler-Lagrange closed form (paper §III-A, eq. 31-33).

The Euler-Lagrange equation of the snap integral is ``y^(8) = 0`` (eq. 32): on
every segment the optimum is a 7th-order polynomial (yaw: ``y^(4) = 0``, a cubic),
fixed by position..jerk at both ends through the 8x8 matrix of eq. (33).

The paper applies it to one segment with full boundary conditions. Multi-segment
problems (a grasp: start -> pickup -> end) need the same closed form plus the
junction derivatives the waypoints leave free. Those follow in closed form too:
with each segment written in its endpoint derivatives ``d`` (``c = A^-1 S d``,
A of eq. 33 in normalized time, ``S = diag(T^k)``), the total cost is a quadratic
``d^T K d`` with block-tridiagonal K, and the free derivatives solve
``K_ff d_f = -K_fp d_p`` (the unconstrained form of Richter, Bry and Roy 2013).
The result is the same trajectory the equality QP (eq. 34-37) finds at any
order >= 7, since between fixed endpoints the QP's optimum is again the
Euler-Lagrange polynomial.

Pure math, no I/O. Everything is vectorized; :func:`solve_segments_batch` solves
many independent single segments in one call.
"""

from __future__ import annotations

import numpy as np

from offboard.planner.polynomial import hermite_cost_matrix, hermite_matrix_inverse

__all__ = ["solve_segment", "solve_segments_batch", "solve_hermite", "hermite_coefficients", "hermite_cost_gradient"]

_POW = {r: np.arange(r, dtype=float) for r in (2, 4)}


def _scales(durations_s: np.ndarray, r: int) -> np.ndarray:
    """(n, 2r) endpoint scales s = [T^0..T^(r-1), T^0..T^(r-1)] (real -> tau units)."""
    p = durations_s[:, None] ** _POW[r]
    return np.concatenate([p, p], axis=1)


def solve_segment(duration_s: float, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Coefficients of one 7th-order (or cubic) segment from full boundary conditions (eq. 33).

    Args:
        duration_s: T, s.
        start, end: (r, m) derivatives 0..r-1 at the start and end in real time units
            (r = 4: position..jerk of m axes, m; r = 2: yaw and yaw rate).

    Returns:
        (2r, m) monomial coefficients in normalized time tau = t / T.
    """
    r = start.shape[0]
    p = duration_s ** _POW[r]
    return hermite_matrix_inverse(r) @ np.concatenate([start * p[:, None], end * p[:, None]])


def solve_segments_batch(durations_s: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Many independent segments at once: (N,) durations, (N, r, m) boundary values -> (N, 2r, m)."""
    r = start.shape[1]
    s = _scales(durations_s, r)
    bc = np.concatenate([start, end], axis=1) * s[:, :, None]
    return hermite_matrix_inverse(r) @ bc


def solve_hermite(
    durations_s: np.ndarray, mask: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal node derivatives of a chain of Euler-Lagrange segments.

    Args:
        durations_s: (n,) segment durations T_i, s.
        mask: (n + 1, r) True where derivative k at node i is pinned.
        values: (n + 1, r, m) pinned values in real units (ignored where free).

    Returns:
        nodes: (n + 1, r, m) every node derivative, pinned or optimal.
        cost: (m,) optimal cost of eq. (29) (r = 4) or eq. (30) (r = 2) per axis.

    The caller checks well-posedness first (:func:`offboard.planner.spec.check_well_posed`);
    then ``K_ff`` is positive definite.
    """
    n = durations_s.shape[0]
    r = mask.shape[1]
    m = values.shape[2]
    s = _scales(durations_s, r)
    w = durations_s ** (1.0 - 2.0 * r)
    M = hermite_cost_matrix(r)[None] * (s[:, :, None] * s[:, None, :]) * w[:, None, None]
    x = values.reshape((n + 1) * r, m).copy()
    pinned = mask.ravel()
    if pinned.all():
        nodes = x.reshape(n + 1, r, m)
    else:
        K = np.zeros((n + 1, r, n + 1, r))
        i = np.arange(n)
        K[i, :, i, :] += M[:, :r, :r]
        K[i + 1, :, i + 1, :] += M[:, r:, r:]
        K[i, :, i + 1, :] += M[:, :r, r:]
        K[i + 1, :, i, :] += M[:, r:, :r]
        K = K.reshape((n + 1) * r, (n + 1) * r)
        free = np.flatnonzero(~pinned)
        fixed = np.flatnonzero(pinned)
        K_ff = K[np.ix_(free, free)]
        rhs = -K[np.ix_(free, fixed)] @ x[fixed]
        x[free] = np.linalg.solve(K_ff, rhs)
        nodes = x.reshape(n + 1, r, m)
    e = np.concatenate([nodes[:-1], nodes[1:]], axis=1) * s[:, :, None]  # (n, 2r, m), tau units
    cost = np.einsum("nim,nij,njm->m", e, hermite_cost_matrix(r)[None] * w[:, None, None], e)
    return nodes, cost


def hermite_coefficients(durations_s: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(n, 2r, m) monomial coefficients in tau of each segment from its node derivatives."""
    r = nodes.shape[1]
    e = np.concatenate([nodes[:-1], nodes[1:]], axis=1) * _scales(durations_s, r)[:, :, None]
    return hermite_matrix_inverse(r) @ e


def hermite_cost_gradient(durations_s: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """d(cost)/dT_i summed over axes, at the optimal nodes, (n,), (cost units)/s.

    By the envelope theorem the free node derivatives, being optimal, contribute
    nothing; only the explicit dependence of ``T^(1-2r) (s d)^T H0 (s d)`` on T
    remains: ``(1 - 2r) T^-2r q + 2 T^(1-2r) (s d)^T H0 (s' d)``, s' = ds/dT.
    """
    r = nodes.shape[1]
    T = durations_s
    e = np.concatenate([nodes[:-1], nodes[1:]], axis=1)  # real units
    s = _scales(T, r)
    p = _POW[r]
    ds1 = p * T[:, None] ** np.maximum(p - 1.0, 0.0)
    ds = np.concatenate([ds1, ds1], axis=1)
    se = e * s[:, :, None]
    dse = e * ds[:, :, None]
    H0 = hermite_cost_matrix(r)
    q = np.einsum("nim,ij,njm->n", se, H0, se)
    dq = 2.0 * np.einsum("nim,ij,njm->n", se, H0, dse)
    return (1.0 - 2.0 * r) * T ** (-2.0 * r) * q + T ** (1.0 - 2.0 * r) * dq
