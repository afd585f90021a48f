"""Equality-constrained QP (paper §III-B-1, eq. 34-37) at any polynomial order.

The problem is ``min c^T G c`` subject to ``H c = d`` (eq. 34-35): pinned
derivatives at vertices and continuity up to jerk (yaw: up to yaw rate) at the
junctions, with c the coefficients of every segment.

Numerical soundness. The paper notes that the KKT matrix of eq. (37) is
near-singular: G is only semidefinite and, in the basis ``1, t, .., t^n`` over
absolute times, its entries span tens of orders of magnitude at order 11. Three
changes make the solve sound at order 11 and well beyond (tested to 15):

1. Each segment lives in normalized time tau in [0, 1] (:mod:`.polynomial`).
2. Each segment's unknowns are not monomial coefficients but
   ``[a_0 .. a_(r-1), b_0 .. b_(n-r)]``: the Taylor terms that the cost cannot
   see, and the coefficients of the r-th derivative (snap, for position) in the
   orthonormal Legendre basis on [0, 1]. In these unknowns G is *diagonal*,
   ``T^(1-2r) diag(0, .., 0, 1, .., 1)``, exactly (Parseval), instead of a
   Hilbert-like matrix with condition number ~1e16 at order 13.
3. The KKT system (37) is solved by the null-space method: an orthonormal basis
   Z of ``ker H`` from a QR factorization of ``H^T``, a particular solution, and
   the reduced system ``(Z^T G Z) w = -Z^T G c_p``, which is positive definite
   exactly when the problem is well-posed. This gives the same (c, lambda) as
   eq. (37) without factorizing an indefinite, near-singular matrix.

The result is converted back to monomial coefficients in tau for evaluation.
Pure math, no I/O.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.linalg

from offboard.planner.polynomial import basis_row

__all__ = ["legendre_basis_change", "EqualityQP", "QPError", "build_equality_qp", "null_space_form", "solve_equality_qp"]


class QPError(ValueError):
    """The equality constraints are inconsistent or do not determine the optimum."""


@lru_cache(maxsize=None)
def legendre_basis_change(degree: int, r: int) -> np.ndarray:
    """B with ``c = B x``: monomial coefficients c (in tau) from unknowns x (module docstring).

    Columns 0..r-1 are tau^k; column r + j is the r-fold integral from 0 of the
    orthonormal shifted Legendre polynomial ``sqrt(2j+1) P_j(2 tau - 1)``.
    """
    from numpy.polynomial import Legendre, Polynomial

    B = np.zeros((degree + 1, degree + 1))
    for k in range(r):
        B[k, k] = 1.0
    for j in range(degree - r + 1):
        Lj = Legendre.basis(j, domain=[0.0, 1.0]).convert(kind=Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0])
        p = (np.sqrt(2 * j + 1) * Lj).integ(r, lbnd=0.0)
        coef = p.coef
        B[: len(coef), r + j] = coef
    B.setflags(write=False)
    return B


class EqualityQP:
    """The assembled constraints ``C x = d`` and diagonal cost of one problem.

    Attributes:
        degree, r: polynomial degree and cost derivative (4: snap, 2: yaw acceleration).
        durations_s: (n,) segment durations.
        C: (n_constraints, n (degree + 1)) constraint matrix over the unknowns x.
        d: (n_constraints, m) right-hand sides, one column per axis.
        weights: (n (degree + 1),) diagonal of G in the unknowns x.
        rows_info: one (kind, node, order) per row, for messages.
        scales: (n (degree + 1),) the unknowns' size in physical units (T^k, T^r), by
            which the null-space solve scales them.
    """

    def __init__(self, degree, r, durations_s, C, d, weights, rows_info):
        self.degree, self.r = degree, r
        self.durations_s = durations_s
        self.C, self.d, self.weights = C, d, weights
        self.rows_info = rows_info
        # Unknowns in physical units: a_k ~ T^k y^(k)/k!, b_j ~ T^r y^(r); dividing by
        # those powers of T makes segments of very different durations comparable.
        nv = degree + 1
        powers = np.concatenate([np.arange(r, dtype=float), np.full(nv - r, float(r))])
        self.scales = (durations_s[:, None] ** powers[None, :]).ravel()

    @property
    def n_vars(self) -> int:
        return self.C.shape[1]

    def basis(self) -> np.ndarray:
        return legendre_basis_change(self.degree, self.r)

    def to_coefficients(self, x: np.ndarray) -> np.ndarray:
        """(n, degree + 1, m) monomial coefficients in tau from unknowns (n (degree+1), m)."""
        n = self.durations_s.shape[0]
        X = x.reshape(n, self.degree + 1, -1)
        return self.basis()[None] @ X


def build_equality_qp(
    durations_s: np.ndarray, mask: np.ndarray, values: np.ndarray, degree: int, r: int
) -> EqualityQP:
    """Assemble H c = d of eq. (35) over the unknowns of the module docstring.

    Args:
        durations_s: (n,) segment durations, s.
        mask: (n + 1, K) True where derivative k is pinned at node i (K may exceed r).
        values: (n + 1, K, m) pinned values, real units.
        degree: polynomial degree (>= 2r - 1).
        r: cost derivative; continuity is imposed on derivatives 0..r-1.
    """
    n = durations_s.shape[0]
    nv = degree + 1
    B = legendre_basis_change(degree, r)
    n_orders = max(mask.shape[1], r)
    # Rows of d^k/dtau^k at tau = 0 and 1, in the unknowns of one segment.
    at0 = [basis_row(degree, k, 0.0) @ B for k in range(n_orders)]
    at1 = [basis_row(degree, k, 1.0) @ B for k in range(n_orders)]
    rows, rhs, info = [], [], []
    m = values.shape[2]
    for node in range(n + 1):
        for k in range(n_orders):
            pinned = k < mask.shape[1] and mask[node, k]
            if pinned:
                # Pin on each adjacent segment, scaled to tau units: row . x = T^k value.
                for seg, row_k in ((node - 1, at1[k]), (node, at0[k])):
                    if 0 <= seg < n:
                        row = np.zeros(n * nv)
                        row[seg * nv : (seg + 1) * nv] = row_k
                        rows.append(row)
                        rhs.append(values[node, k] * durations_s[seg] ** k)
                        info.append(("pin", node, k))
            elif k < r and 0 < node < n:
                # Continuity: T_a^-k y_a^(k)(1) = T_b^-k y_b^(k)(0), scaled by T_a^k.
                row = np.zeros(n * nv)
                row[(node - 1) * nv : node * nv] = at1[k]
                row[node * nv : (node + 1) * nv] = -at0[k] * (durations_s[node - 1] / durations_s[node]) ** k
                rows.append(row)
                rhs.append(np.zeros(m))
                info.append(("continuity", node, k))
    w_seg = np.concatenate([np.zeros(r), np.ones(nv - r)])
    weights = (durations_s[:, None] ** (1.0 - 2.0 * r) * w_seg[None, :]).ravel()
    return EqualityQP(degree, r, durations_s, np.array(rows), np.array(rhs).reshape(len(rows), m), weights, info)


def null_space_form(problem: EqualityQP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every solution of ``C x = d`` as ``x = x_p + Z w``, and the reduced Hessian.

    The factorization runs on the unknowns scaled to physical units
    (``x = S x~``, ``S = diag(problem.scales)``): on a 0.05 s segment between 4 s
    ones the raw unknowns differ by orders of magnitude in size and in weight
    (T^-7), and an orthonormal null-space basis of the raw C would mix them.

    Returns:
        x_p: (n_vars, m) particular solutions, one per axis.
        Z: (n_vars, n_vars - n_constraints) basis of ker C (orthonormal in the scaled unknowns).
        Hr: ``Z^T G Z``, positive definite when the problem is well-posed.

    Raises:
        QPError: more constraints than unknowns, or linearly dependent ones.
    """
    C, d, wdiag, S = problem.C, problem.d, problem.weights, problem.scales
    n_c, n_x = C.shape
    if n_c > n_x:
        raise QPError(f"{n_c} constraints for {n_x} unknowns: over-constrained; lower the pins or raise the order")
    Cs = C * S[None, :]
    # Rows scaled to unit norm too (a pin row and a continuity row of a short segment differ).
    row_norm = np.linalg.norm(Cs, axis=1)
    Cs /= row_norm[:, None]
    Q, R = scipy.linalg.qr(Cs.T, mode="full")
    diag = np.abs(np.diag(R[:n_c, :n_c]))
    if diag.size and diag.min() < 1e-10 * max(diag.max(), 1.0):
        bad = problem.rows_info[int(np.argmin(diag))]
        raise QPError(
            f"constraints are linearly dependent at node {bad[1]} ({bad[0]} of derivative {bad[2]}): "
            "a segment is pinned more times than its order allows"
        )
    Y, Zs = Q[:, :n_c], Q[:, n_c:]
    x_p = S[:, None] * (Y @ scipy.linalg.solve_triangular(R[:n_c, :n_c], d / row_norm[:, None], trans="T"))
    Z = S[:, None] * Zs
    Hr = (Z.T * wdiag[None, :]) @ Z
    return x_p, Z, Hr


def solve_equality_qp(problem: EqualityQP) -> tuple[np.ndarray, np.ndarray]:
    """Solve eq. (34-37) by the null-space method, with one step of iterative refinement.

    Returns:
        x: (n_vars, m) optimal unknowns, one column per axis.
        cost: (m,) optimal cost per axis.

    Raises:
        QPError: inconsistent constraints (too many at one segment) or a cost that
            is not positive definite on the constraint set (not well-posed).
    """
    x_p, Z, Hr = null_space_form(problem)
    W = problem.weights[:, None]
    try:
        cf = scipy.linalg.cho_factor(Hr)
    except np.linalg.LinAlgError:
        raise QPError("the cost is not positive definite on the constraints: too few boundary conditions") from None
    x = x_p - Z @ scipy.linalg.cho_solve(cf, Z.T @ (W * x_p))
    # Refinement: the optimality residual Z^T G x should be 0; remove what rounding left.
    x -= Z @ scipy.linalg.cho_solve(cf, Z.T @ (W * x))
    cost = np.einsum("im,i,im->m", x, problem.weights, x)
    return x, cost
