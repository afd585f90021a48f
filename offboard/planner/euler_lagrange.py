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

Pure math, no I/O. :func:`solve_chain`, the hot path, is compiled with numba:
a solve is a few dozen small loops, where numpy's per-call overhead (about
0.5-1 us a call on this machine) alone cost 20-40 us. :func:`solve_segments_batch`
solves many independent single segments in one vectorized numpy call.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from offboard.planner.cholesky import factor_lower, solve_factored
from offboard.planner.polynomial import cost_matrix, hermite_cost_matrix, hermite_matrix_inverse

__all__ = [
    "solve_chain",
    "solve_hermite",
    "solve_segments_batch",
    "HermiteStructure",
    "segment_costs",
    "hermite_coefficients",
    "hermite_cost_gradient",
]

_POW = {r: np.arange(r, dtype=float) for r in (2, 4)}
_POW2 = {r: np.concatenate([p, p]) for r, p in _POW.items()}


def _scales(durations_s: np.ndarray, r: int) -> np.ndarray:
    """(n, 2r) endpoint scales s = [T^0..T^(r-1), T^0..T^(r-1)] (real -> tau units)."""
    p = durations_s[:, None] ** _POW[r]
    return np.concatenate([p, p], axis=1)


def solve_segments_batch(durations_s: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Many independent segments at once: (N,) durations, (N, r, m) boundary values -> (N, 2r, m)."""
    r = start.shape[1]
    s = _scales(durations_s, r)
    bc = np.concatenate([start, end], axis=1) * s[:, :, None]
    return hermite_matrix_inverse(r) @ bc


class HermiteStructure:
    """Index bookkeeping of the closed form for one pin pattern, built once
    (:meth:`for_mask` shares it between problems; its arrays are read-only).

    The global unknowns are the node derivatives, flattened node-major
    (``i * r + k``); segment i covers unknowns ``i r .. i r + 2r - 1``.
    ``in_free`` numbers the free ones (what :func:`solve_chain` solves for).
    The flat indices ``sel_*``/``idx_*`` scatter the entries of every segment's
    cost matrix straight into the blocks ``K_ff`` (free x free) and ``K_fp``
    (free x pinned) with one ``bincount``; the OSQP method builds its cost so.
    """

    def __init__(self, mask: np.ndarray) -> None:
        n_nodes, r = mask.shape
        n = n_nodes - 1
        w = 2 * r  # unknowns per segment
        pinned = mask.ravel()
        self.r = r
        self.n_segments = n
        self.free = np.flatnonzero(~pinned)
        self.fixed = np.flatnonzero(pinned)
        self.n_free, self.n_fixed = self.free.size, self.fixed.size
        self.size_ff, self.size_fp = self.n_free * self.n_free, self.n_free * self.n_fixed
        in_free = np.full(pinned.size, -1)
        in_free[self.free] = np.arange(self.n_free)
        self.in_free = in_free  # global unknown -> its index among the free ones, or -1
        # Segment i's endpoint unknowns [node i derivs, node i+1 derivs] as one gather.
        self.endpoints = np.arange(n)[:, None] * r + np.arange(w)[None, :]
        # Segment cost T^(1-2r) (s d)^T H0 (s d) = (s~ d)^T H0 (s~ d), s~_k = T^(k + 1/2 - r).
        self.exponent_sw = _POW2[r] + 0.5 - r
        self.kernel_matrices = _KERNEL_MATRICES[r]
        for arr in (self.free, self.fixed, self.in_free, self.endpoints):
            arr.setflags(write=False)  # shared by every problem with this pin pattern

    @functools.cached_property
    def _scatter(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(sel_ff, idx_ff, sel_fp, idx_fp), built on first use (only the OSQP method needs them):
        entry ``sel`` of the flattened (n, 2r, 2r) segment costs goes to flat entry ``idx`` of
        K_ff (n_free x n_free) or K_fp (n_free x n_fixed)."""
        n, r, w = self.n_segments, self.r, 2 * self.r
        in_fixed = np.full(self.in_free.size, -1)
        in_fixed[self.fixed] = np.arange(self.n_fixed)
        seg = np.arange(n)[:, None, None] * r
        a = np.arange(w)
        gi = np.broadcast_to(seg + a[None, :, None], (n, w, w))
        gj = np.broadcast_to(seg + a[None, None, :], (n, w, w))
        fi, fj, pj = self.in_free[gi].ravel(), self.in_free[gj].ravel(), in_fixed[gj].ravel()
        ff = (fi >= 0) & (fj >= 0)
        fp = (fi >= 0) & (pj >= 0)
        return np.flatnonzero(ff), fi[ff] * self.n_free + fj[ff], np.flatnonzero(fp), fi[fp] * self.n_fixed + pj[fp]

    sel_ff = property(lambda self: self._scatter[0])
    idx_ff = property(lambda self: self._scatter[1])
    sel_fp = property(lambda self: self._scatter[2])
    idx_fp = property(lambda self: self._scatter[3])

    @staticmethod
    def for_mask(mask: np.ndarray) -> "HermiteStructure":
        """The structure of a pin pattern, shared by every problem with that pattern (an LRU
        cache: replanning one mission shape with new numbers builds it once)."""
        mask = np.asarray(mask, dtype=bool)  # the cache key is the bytes of a bool array
        return _structure_for(mask.shape, mask.tobytes())


@functools.lru_cache(maxsize=256)
def _structure_for(shape: tuple[int, int], mask_bytes: bytes) -> HermiteStructure:
    return HermiteStructure(np.frombuffer(mask_bytes, dtype=bool).reshape(shape))


# [H0, A^-1] of each continuity order r, stacked: one argument of the compiled kernel.
_KERNEL_MATRICES = {r: np.stack([hermite_cost_matrix(r), hermite_matrix_inverse(r)]) for r in (2, 4)}


def solve_chain(
    durations_s: np.ndarray, values: np.ndarray, structure: HermiteStructure, with_nodes: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """The optimal chain: (coefficients (n, 2r, m) in tau, every node derivative (n + 1, r, m)).

    Args:
        durations_s: (n,) segment durations T_i, s.
        values: (n + 1, >= r, m) pinned values in real units, C-contiguous (the first r
            derivative orders are read; ignored where free).
        structure: the pin pattern's :class:`HermiteStructure`.
        with_nodes: also return the node derivatives (else None in their place).

    Raises:
        numpy.linalg.LinAlgError: ``K_ff`` is not positive definite, i.e. the pins
            do not determine the optimum (the caller checks well-posedness first,
            :func:`offboard.planner.spec.check_well_posed`), or a duration is not > 0.
    """
    n, r, m = structure.n_segments, structure.r, values.shape[2]
    coeffs = np.empty((n, 2 * r, m))
    nodes = np.empty((n + 1, r, m)) if with_nodes else _NO_NODES
    # Outputs allocated here and a bool returned: numba boxes returned arrays slowly.
    if not _chain_kernel(durations_s, values, structure.in_free, structure.kernel_matrices, coeffs, nodes):
        if not np.all(durations_s > 0.0):
            raise np.linalg.LinAlgError(f"segment durations must be > 0, got {durations_s.tolist()}")
        raise np.linalg.LinAlgError("K_ff is not positive definite: the pins leave the optimum undetermined")
    return coeffs, nodes if with_nodes else None


_NO_NODES = np.empty((0, 0, 0))


@numba.njit(cache=True, nogil=True)
def _chain_kernel(T, values, in_free, mats, coeffs, nodes):  # pragma: no cover (compiled)
    """Compiled body of :func:`solve_chain` (numba: a few microseconds where numpy's
    per-call overhead alone was 20-40 us). Loops over the 2r x 2r segment blocks only.

    1. ``K_ff d_f = -K_fp d_p`` assembled segment by segment from H0 and s~ (above);
    2. Cholesky ``K_ff = L L^T`` in place and two triangular solves. No diagonal
       scaling is needed: Cholesky's accuracy is that of the best-scaled matrix
       whatever the scaling (van der Sluis; Demmel 1989), which the mixed-duration
       test (0.05 s between 4 s segments, entries spanning 1e13) confirms;
    3. each segment's coefficients ``A^-1 (s * [d_i, d_i+1])``, s_k = T^k.
    Fills ``coeffs`` and, unless it is empty, ``nodes``; returns False when K_ff is not positive
    definite or a duration is not > 0.
    """
    h0, ainv = mats[0], mats[1]
    n, m = T.shape[0], values.shape[2]
    w = h0.shape[0]
    r = w // 2
    n_free = 0
    for f in in_free:
        n_free = max(n_free, f + 1)
    K = np.zeros((n_free, n_free))
    b = np.zeros((m, n_free))  # a row per axis: each a contiguous right-hand side
    s = np.empty(w)
    for i in range(n):
        t = T[i]
        if not t > 0.0:  # a zero, negative or NaN duration: no chain (and no division by zero)
            return False
        p = 1.0 / np.sqrt(t) ** (w - 1)  # s~_k = T^(k + 1/2 - r)
        for k in range(r):
            s[k] = p
            s[k + r] = p
            p *= t
        for j in range(w):
            fj = in_free[i * r + j]
            if fj < 0:
                continue
            for l in range(w):
                v = h0[j, l] * s[j] * s[l]
                q = i * r + l
                fl = in_free[q]
                if fl >= 0:
                    K[fj, fl] += v
                else:
                    for a in range(m):
                        b[a, fj] -= v * values[q // r, q % r, a]
    if not factor_lower(K):  # Cholesky, L in the lower triangle of K
        return False
    for a in range(m):
        solve_factored(K, b[a])
    coeffs[:] = 0.0
    for i in range(n):
        t = T[i]
        p = 1.0
        for k in range(r):  # s_k = T^k, real -> tau units
            s[k] = p
            s[k + r] = p
            p *= t
        for k in range(w):
            q = i * r + k
            f = in_free[q]
            for a in range(m):
                d = b[a, f] if f >= 0 else values[q // r, q % r, a]  # node derivative, real units
                for j in range(w):
                    coeffs[i, j, a] += ainv[j, k] * s[k] * d
    if nodes.shape[0] > 0:
        for q in range((n + 1) * r):
            f = in_free[q]
            for a in range(m):
                nodes[q // r, q % r, a] = b[a, f] if f >= 0 else values[q // r, q % r, a]
    return True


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
    # The compiled kernel is specialized on array types: hand it the types the planner's own
    # callers use (C-contiguous float64 durations, read-only pins), so no second compile.
    values = np.array(values, dtype=float, order="C")
    values.setflags(write=False)
    durations = np.ascontiguousarray(durations_s, dtype=float)
    return solve_chain(durations, values, structure or HermiteStructure(mask), True)[1]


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
