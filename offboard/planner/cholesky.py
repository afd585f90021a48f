"""Cholesky factorization and solve for the planner's compiled kernels (numba).

The closed form's chain solve and the OSQP method's refinement solve small
symmetric positive definite systems inside compiled loops, where a LAPACK call
per system would cost more than the arithmetic. These two functions are the one
implementation they share. Pure math, no I/O.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["factor_lower", "solve_factored"]


@numba.njit(cache=True, nogil=True)
def factor_lower(A) -> bool:  # pragma: no cover (compiled)
    """``A = L L^T`` in place: the lower triangle of the square ``A`` becomes ``L`` (only the
    lower triangle is read). False, leaving ``A`` partly factorized, if a pivot is not > 0
    (``A`` not positive definite)."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= A[i, k] * A[j, k]
            A[i, j] = acc / d
    return True


@numba.njit(cache=True, nogil=True)
def solve_factored(L, x) -> None:  # pragma: no cover (compiled)
    """``L L^T y = x`` in place in the 1-D ``x`` (L from :func:`factor_lower`): ``L z = x``
    by forward, then ``L^T y = z`` by back substitution."""
    n = x.shape[0]
    for i in range(n):
        acc = x[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]
