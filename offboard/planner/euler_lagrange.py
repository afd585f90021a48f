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
from scipy.linalg.lapack import dposv as _dposv

from offboard.planner.polynomial import cost_matrix, hermite_cost_matrix, hermite_matrix_inverse

__all__ = ["solve_segment", "solve_segments_batch", "solve_hermite", "HermiteStructure", "segment_costs", "solve_hermite_coefficients", "hermite_coefficients", "hermite_cost_gradient"]

_POW = {r: np.arange(r, dtype=float) for r in (2, 4)}
_POW2 = {r: np.concatenate([p, p]) for r, p in _POW.items()}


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
    s = duration_s ** _POW2[r]
    return hermite_matrix_inverse(r) @ (np.concatenate((start, end)) * s[:, None])


def solve_segments_batch(durations_s: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Many independent segments at once: (N,) durations, (N, r, m) boundary values -> (N, 2r, m)."""
    r = start.shape[1]
    s = _scales(durations_s, r)
    bc = np.concatenate([start, end], axis=1) * s[:, :, None]
    return hermite_matrix_inverse(r) @ bc


class HermiteStructure:
    """Index bookkeeping of :func:`solve_hermite` for one pin pattern, built once.

    The global unknowns are the node derivatives, flattened node-major
    (``i * r + k``). Segment i's cost matrix (2r x 2r) covers unknowns
    ``i r .. i r + 2r - 1``; its entries are scattered straight into the two
    blocks the solve needs, ``K_ff`` (free x free) and ``K_fp`` (free x pinned),
    with precomputed flat indices (one ``bincount`` each), so no full K is built.
    """

    def __init__(self, mask: np.ndarray) -> None:
        n_nodes, r = mask.shape
        n = n_nodes - 1
        pinned = mask.ravel()
        self.r = r
        self.free = np.flatnonzero(~pinned)
        self.fixed = np.flatnonzero(pinned)
        self.n_free, self.n_fixed = self.free.size, self.fixed.size
        in_free = np.full(pinned.size, -1)
        in_free[self.free] = np.arange(self.n_free)
        in_fixed = np.full(pinned.size, -1)
        in_fixed[self.fixed] = np.arange(self.n_fixed)
        self.in_free = in_free  # global unknown -> its index among the free ones, or -1
        seg = np.arange(n)[:, None, None] * r
        a = np.arange(2 * r)
        gi = np.broadcast_to(seg + a[None, :, None], (n, 2 * r, 2 * r))
        gj = np.broadcast_to(seg + a[None, None, :], (n, 2 * r, 2 * r))
        fi, fj, pj = in_free[gi].ravel(), in_free[gj].ravel(), in_fixed[gj].ravel()
        ff = (fi >= 0) & (fj >= 0)
        fp = (fi >= 0) & (pj >= 0)
        self.sel_ff, self.idx_ff = np.flatnonzero(ff), fi[ff] * self.n_free + fj[ff]
        self.sel_fp, self.idx_fp = np.flatnonzero(fp), fi[fp] * self.n_fixed + pj[fp]
        self.size_ff, self.size_fp = self.n_free * self.n_free, self.n_free * self.n_fixed
        # Both blocks from one gather and one bincount: K_fp's entries follow K_ff's.
        self.sel_k = np.concatenate([self.sel_ff, self.sel_fp])
        self.idx_k = np.concatenate([self.idx_ff, self.size_ff + self.idx_fp])
        # Segment i's endpoint unknowns [node i derivs, node i+1 derivs] as one gather.
        self.endpoints = np.arange(n)[:, None] * r + a[None, :]
        self.exponent_sw = _POW2[r] + 0.5 - r
        self._bound: tuple | None = None

    def bind(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(-pinned values (n_fixed, m), node template with them filled in), memoized
        for the last ``values`` array seen (a problem's pins do not change)."""
        if self._bound is None or self._bound[0] is not values:
            x = values.reshape(-1, values.shape[2])
            template = np.zeros_like(x)
            template[self.fixed] = x[self.fixed]
            self._bound = (values, -x[self.fixed], template)
        return self._bound[1], self._bound[2]


def solve_hermite(
    durations_s: np.ndarray, mask: np.ndarray, values: np.ndarray, structure: HermiteStructure | None = None
) -> np.ndarray:
    """Optimal node derivatives of a chain of Euler-Lagrange segments.

    Args:
        durations_s: (n,) segment durations T_i, s.
        mask: (n + 1, r) True where derivative k at node i is pinned.
        values: (n + 1, r, m) pinned values in real units (ignored where free).
        structure: ``HermiteStructure(mask)``, to reuse across calls with one pin pattern.

    Returns:
        (n + 1, r, m) every node derivative, pinned or optimal; their cost per
        segment and axis is :func:`segment_costs`.

    Raises:
        numpy.linalg.LinAlgError: ``K_ff`` is not positive definite, i.e. the pins
            do not determine the optimum (the caller checks well-posedness first,
            :func:`offboard.planner.spec.check_well_posed`).
    """
    return _solve(durations_s, values, structure or HermiteStructure(mask))[1]


def _solve(durations_s: np.ndarray, values: np.ndarray, st: HermiteStructure) -> tuple[np.ndarray, np.ndarray]:
    """(coefficients (n, 2r, m), nodes (n + 1, r, m)); the hot path of the closed form."""
    r = st.r
    T = durations_s[:, None]
    if st.n_free == 0:
        full = values.reshape(-1, values.shape[2])
    else:
        neg_fixed, template = st.bind(values)
        # Segment cost T^(1-2r) (s d)^T H0 (s d) = (s~ d)^T H0 (s~ d), s~_k = T^(k + 1/2 - r).
        sw = T ** st.exponent_sw
        M = (hermite_cost_matrix(r) * (sw[:, :, None] * sw[:, None, :])).ravel()
        K = np.bincount(st.idx_k, M[st.sel_k], st.size_ff + st.size_fp)
        K_ff = K[: st.size_ff].reshape(st.n_free, st.n_free)
        K_fp = K[st.size_ff :].reshape(st.n_free, st.n_fixed)
        # K_ff is symmetric positive definite (well-posed problem): Cholesky, LAPACK dposv,
        # after a symmetric diagonal scaling to unit diagonal: with short and long segments
        # mixed, entries span T^-7 (and derivative orders T^k), and unscaled the solve
        # would lose digits.
        d = 1.0 / np.sqrt(K_ff.diagonal())
        _, y, info = _dposv(K_ff * np.outer(d, d), (K_fp @ neg_fixed) * d[:, None], overwrite_a=True, overwrite_b=True)
        if info != 0:
            raise np.linalg.LinAlgError("K_ff is not positive definite: the pins leave the optimum undetermined")
        full = template.copy()
        full[st.free] = y * d[:, None]
    e = full[st.endpoints] * (T ** _POW2[r])[:, :, None]
    return hermite_matrix_inverse(r) @ e, full.reshape(values.shape)


def solve_hermite_coefficients(
    durations_s: np.ndarray, values: np.ndarray, structure: HermiteStructure
) -> np.ndarray:
    """(n, 2r, m) monomial coefficients in tau of the optimal chain (see :func:`solve_hermite`)."""
    return _solve(durations_s, values, structure)[0]


def segment_costs(durations_s: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(n, m) cost of every segment per axis, from its node derivatives.

    Computed as ``T^(1-2r) c_hi^T Q0_hi c_hi`` on the coefficients of tau^r and up,
    which depend only on differences of the endpoint values. (The equivalent
    ``e^T H0 e`` in the endpoint derivatives sums terms in the absolute positions
    that cancel: on a short segment far from the origin, times T^(1-2r), that
    cancellation costs every digit.)
    """
    r = nodes.shape[1]
    c_hi = hermite_coefficients(durations_s, nodes)[:, r:, :]
    Q_hi = cost_matrix(2 * r - 1, r)[r:, r:]
    w = durations_s ** (1.0 - 2.0 * r)
    return np.einsum("nim,ij,njm->nm", c_hi, Q_hi, c_hi) * w[:, None]


def hermite_coefficients(durations_s: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(n, 2r, m) monomial coefficients in tau of each segment from its node derivatives."""
    r = nodes.shape[1]
    e = np.concatenate([nodes[:-1], nodes[1:]], axis=1) * _scales(durations_s, r)[:, :, None]
    return hermite_matrix_inverse(r) @ e


def hermite_cost_gradient(durations_s: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """d(cost)/dT_i summed over axes, at the optimal nodes, (n,), (cost units)/s.

    By the envelope theorem the free node derivatives, being optimal, contribute
    nothing; only the explicit dependence of segment i's cost
    ``T^(1-2r) c^T Q0 c``, ``c = A^-1 (s e)``, on T remains:
    ``(1 - 2r)/T cost_i + 2 T^(1-2r) c^T Q0 dc/dT`` with ``dc/dT = A^-1 (s' e)``,
    ``s'_k = k T^(k-1)``. Only the coefficients of tau^r and up enter (see
    :func:`segment_costs`), so no absolute position is involved.
    """
    r = nodes.shape[1]
    T = durations_s
    e = np.concatenate([nodes[:-1], nodes[1:]], axis=1)  # real units
    p = _POW2[r]
    Ainv = hermite_matrix_inverse(r)
    c_hi = (Ainv @ (e * (T[:, None] ** p)[:, :, None]))[:, r:, :]
    dc_hi = (Ainv @ (e * (p * T[:, None] ** np.maximum(p - 1.0, 0.0))[:, :, None]))[:, r:, :]
    Q_hi = cost_matrix(2 * r - 1, r)[r:, r:]
    w = T ** (1.0 - 2.0 * r)
    q = np.einsum("nim,ij,njm->n", c_hi, Q_hi, c_hi) * w
    dq = 2.0 * np.einsum("nim,ij,njm->n", c_hi, Q_hi, dc_hi) * w
    return (1.0 - 2.0 * r) / T * q + dq
