"""An independent statement of the planner's QP for the tests (not a test module).

The minimum-snap problem for one axis, written directly in monomials of tau per
segment, the way the paper states eq. (34-35): cost, pins, continuity up to jerk,
and rows for any derivative at any point; solved by cvxopt's interior-point
method, a solver the planner does not use. The OSQP tests compare against it.
"""

from __future__ import annotations

import math

import numpy as np

_KEYS = ("position", "velocity", "acceleration", "jerk")


class MonomialQP:
    """One axis of a spec as ``min x^T P x`` s.t. ``A x = b`` over monomial coefficients in tau."""

    def __init__(self, spec: dict, axis: int, degree: int) -> None:
        wps = spec["waypoints"]
        self.T = np.diff([w["t"] for w in wps])
        self.n, self.nv = self.T.size, degree + 1
        N = self.n * self.nv
        f = self._fact
        self.P = np.zeros((N, N))
        for i in range(self.n):
            for a in range(4, self.nv):
                for c in range(4, self.nv):
                    self.P[i * self.nv + a, i * self.nv + c] = f(a, 4) * f(c, 4) / (a + c - 7) / self.T[i] ** 7
        pins = {(i, k): float(w[key][axis]) for i, w in enumerate(wps) for k, key in enumerate(_KEYS) if key in w}
        A, b = [], []
        for (i, k), v in pins.items():
            for seg, tau in ((i - 1, 1.0), (i, 0.0)):
                if 0 <= seg < self.n:
                    A.append(self.row(seg, k, tau))
                    b.append(v)
        for i in range(1, self.n):
            for k in range(4):
                if (i, k) not in pins:
                    A.append(self.row(i - 1, k, 1.0) - self.row(i, k, 0.0))
                    b.append(0.0)
        self.A, self.b = np.array(A), np.array(b)

    @staticmethod
    def _fact(j: int, k: int) -> float:
        return math.factorial(j) / math.factorial(j - k)

    def row(self, seg: int, k: int, tau: float) -> np.ndarray:
        """Row giving the k-th real-time derivative on segment ``seg`` at ``tau``."""
        r = np.zeros(self.n * self.nv)
        for j in range(k, self.nv):
            r[seg * self.nv + j] = self._fact(j, k) * tau ** (j - k) / self.T[seg] ** k
        return r

    def solve(self, G: list[np.ndarray], h: list[float]) -> tuple[str, float, np.ndarray]:
        """With inequalities ``G x <= h``: (cvxopt status, cost, coefficients (n, degree + 1))."""
        from cvxopt import matrix, solvers

        solvers.options["show_progress"] = False
        scale = 1.0 / np.max(np.abs(self.P))  # same minimizer; keeps cvxopt's stopping tests meaningful
        sol = solvers.qp(matrix(2 * scale * self.P), matrix(np.zeros(self.P.shape[0])), matrix(np.array(G)),
                         matrix(np.array(h)), matrix(self.A), matrix(self.b))  # fmt: skip
        x = np.array(sol["x"]).ravel()
        return sol["status"], float(x @ self.P @ x), x.reshape(self.n, self.nv)
