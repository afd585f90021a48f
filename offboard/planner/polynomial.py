"""Polynomial basis of the trajectory generators (paper §III).

Every segment is a polynomial in **normalized time** ``tau = (t - t_i) / T_i`` on
``[0, 1]``, coefficients in the monomial basis ``g(tau) = [1, tau, ..., tau^n]``
(the paper's ``g``, but over tau instead of t). Normalizing keeps the entries of
every matrix O(1) whatever the durations are, which is what makes the equality
QP sound at order 11 and above (the paper's near-singular KKT matrix comes from
``t^n`` growing with the absolute times). Derivatives scale back to real time as
``d^k y / dt^k = T^-k d^k y / dtau^k``, and the snap integral of eq. (29) as
``int_0^T (y'''')^2 dt = T^-7 int_0^1 (d^4 y/dtau^4)^2 dtau``.

Pure math, no I/O.
"""

from __future__ import annotations

from functools import lru_cache
from math import factorial

import numpy as np

__all__ = [
    "derivative_factors",
    "basis_row",
    "cost_matrix",
    "hermite_matrix_inverse",
    "hermite_cost_matrix",
]


@lru_cache(maxsize=None)
def derivative_factors(degree: int, k: int) -> np.ndarray:
    """``f[j] = j! / (j - k)!`` for j = 0..degree (zero for j < k).

    ``d^k/dtau^k tau^j = f[j] tau^(j - k)``.
    """
    f = np.zeros(degree + 1)
    for j in range(k, degree + 1):
        f[j] = factorial(j) / factorial(j - k)
    f.setflags(write=False)
    return f


def basis_row(degree: int, k: int, tau: float) -> np.ndarray:
    """Row ``d^k g / dtau^k`` at ``tau`` (the rows of eq. 33 in normalized time)."""
    f = derivative_factors(degree, k)
    j = np.arange(degree + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        powers = np.where(j >= k, float(tau) ** np.maximum(j - k, 0), 0.0)
    return f * powers


@lru_cache(maxsize=None)
def cost_matrix(degree: int, r: int) -> np.ndarray:
    """``Q0 = int_0^1 (d^r g/dtau^r)(d^r g/dtau^r)^T dtau`` (the paper's G, normalized).

    Entry (i, j) is ``f_i f_j / (i + j - 2r + 1)`` for i, j >= r, else 0.
    The cost of a segment of duration T is ``T^(1 - 2r) c^T Q0 c``.
    """
    f = derivative_factors(degree, r)
    Q = np.zeros((degree + 1, degree + 1))
    for i in range(r, degree + 1):
        for j in range(r, degree + 1):
            Q[i, j] = f[i] * f[j] / (i + j - 2 * r + 1)
    Q.setflags(write=False)
    return Q


@lru_cache(maxsize=None)
def hermite_matrix_inverse(n_cont: int) -> np.ndarray:
    """Inverse of the boundary-condition matrix of eq. (33), normalized time.

    For a polynomial of degree ``2 n_cont - 1`` the rows are ``d^k g(0)`` and
    ``d^k g(1)`` for k < n_cont (n_cont = 4: the 8x8 matrix of eq. 33 for the
    7th-order minimum-snap segment; n_cont = 2: the cubic of yaw). Maps the
    scaled endpoint derivatives ``[y(0), y'(0), .., y(1), y'(1), ..]`` (tau units)
    to the coefficients.
    """
    degree = 2 * n_cont - 1
    A = np.array(
        [basis_row(degree, k, 0.0) for k in range(n_cont)]
        + [basis_row(degree, k, 1.0) for k in range(n_cont)]
    )
    Ainv = np.linalg.inv(A)
    Ainv.setflags(write=False)
    return Ainv


@lru_cache(maxsize=None)
def hermite_cost_matrix(n_cont: int) -> np.ndarray:
    """Cost of a Hermite segment in its scaled endpoint derivatives.

    ``H0 = A^-T Q0 A^-1`` with A of eq. (33) and Q0 the cost matrix of the
    derivative ``n_cont``; a segment with real-time endpoint derivatives d and
    duration T costs ``T^(1 - 2 n_cont) (s * d)^T H0 (s * d)``, s = [T^k].
    """
    Ainv = hermite_matrix_inverse(n_cont)
    H = Ainv.T @ cost_matrix(2 * n_cont - 1, n_cont) @ Ainv
    H = 0.5 * (H + H.T)
    H.setflags(write=False)
    return H
