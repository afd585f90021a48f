"""Trajectory types in the literature's vocabulary: Vertex, Segment, Trajectory.

A :class:`Vertex` is a waypoint with constraints by derivative order (as in
mav_trajectory_generation); a :class:`Trajectory` is piecewise polynomial in x, y,
z (ENU, m) and yaw (rad), each segment in normalized time
``tau = (t - t_i) / T_i`` with monomial coefficients (see
:mod:`offboard.planner.polynomial`). Evaluation is vectorized over arrays of
times. Pure math, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from offboard.planner.polynomial import cost_matrix, derivative_factors
from offboard.types import FlatOutput

__all__ = ["Derivative", "Vertex", "Segment", "Trajectory"]


class Derivative(IntEnum):
    """Derivative orders of position (and, for 0..2, of yaw)."""

    POSITION = 0
    VELOCITY = 1
    ACCELERATION = 2
    JERK = 3
    SNAP = 4


@dataclass(frozen=True)
class Vertex:
    """A waypoint: constraints by derivative order at one time.

    Attributes:
        time_s: when the vertex is reached, s; ``None`` asks for time allocation.
        constraints: derivative order -> ENU vector (3,) in m/s^k; orders 0..3 (4 for
            the QP methods at order >= 9). Orders not given are free (optimized).
        yaw_constraints: derivative order -> value, rad/s^k; orders 0..1.
    """

    time_s: float | None
    constraints: dict[int, np.ndarray] = field(default_factory=dict)
    yaw_constraints: dict[int, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Segment:
    """One polynomial piece.

    Attributes:
        start_time_s: t_i, s.
        duration_s: T_i, s.
        position_coeffs: (degree + 1, 3) monomial coefficients in tau of x, y, z (m).
        yaw_coeffs: (yaw_degree + 1,) monomial coefficients in tau of yaw (rad).
    """

    start_time_s: float
    duration_s: float
    position_coeffs: np.ndarray
    yaw_coeffs: np.ndarray


class Trajectory:
    """Piecewise-polynomial flat-output trajectory y(t) = [r(t), psi(t)].

    Args:
        times_s: (n + 1,) strictly increasing segment boundaries, s.
        position_coeffs: (n, degree + 1, 3) monomial coefficients in normalized time.
        yaw_coeffs: (n, yaw_degree + 1) monomial coefficients in normalized time.
        cost: the optimal value of eq. (29) summed over x, y, z (m^2/s^7), if known.
        yaw_cost: eq. (30) for yaw (rad^2/s^3), if known.

    Outside ``[times_s[0], times_s[-1]]`` the end segments are extrapolated; use
    :meth:`clamp_time` (done by :meth:`sample` with ``clamp=True``) to hold the
    end state instead.
    """

    def __init__(
        self,
        times_s: np.ndarray,
        position_coeffs: np.ndarray,
        yaw_coeffs: np.ndarray,
        cost: float | None = None,
        yaw_cost: float | None = None,
        method: str = "",
    ) -> None:
        self.times_s = times_s
        self.position_coeffs = position_coeffs
        self.yaw_coeffs = yaw_coeffs
        self._cost = cost
        self._yaw_cost = yaw_cost
        self.method = method
        self._tables: tuple | None = None  # built on first evaluation (planning stays cheap)
        # Set by the OSQP method: limits exceeded between its sample points.
        self.limit_violations: tuple = ()

    def _derivative_tables(self) -> tuple:
        """Coefficients of each derivative, pre-multiplied by j!/(j-k)!, and T^-k."""
        if self._tables is None:
            deg, ydeg = self.degree, self.yaw_degree
            pos = [self.position_coeffs[:, k:, :] * derivative_factors(deg, k)[k:, None] for k in range(5)]
            yaw = [self.yaw_coeffs[:, k:] * derivative_factors(ydeg, k)[k:] for k in range(3)]
            inv_T_pow = self.durations_s[:, None] ** -np.arange(5.0)
            self._tables = (pos, yaw, inv_T_pow)
        return self._tables

    @property
    def durations_s(self) -> np.ndarray:
        return np.diff(self.times_s)

    @property
    def degree(self) -> int:
        return self.position_coeffs.shape[1] - 1

    @property
    def yaw_degree(self) -> int:
        return self.yaw_coeffs.shape[1] - 1

    @property
    def cost(self) -> float:
        """eq. (29) summed over x, y, z, m^2/s^7 (from the solver, or from the coefficients)."""
        if self._cost is None:
            self._cost = self._cost_from_coefficients(self.position_coeffs, 4)
        return self._cost

    @property
    def yaw_cost(self) -> float:
        """eq. (30), rad^2/s^3."""
        if self._yaw_cost is None:
            self._yaw_cost = self._cost_from_coefficients(self.yaw_coeffs[..., None], 2)
        return self._yaw_cost

    def _cost_from_coefficients(self, coeffs: np.ndarray, r: int) -> float:
        Q = cost_matrix(coeffs.shape[1] - 1, r)
        w = self.durations_s ** (1.0 - 2.0 * r)
        return float(np.einsum("n,njd,jk,nkd->", w, coeffs, Q, coeffs))

    # --- structure ---------------------------------------------------------

    @property
    def n_segments(self) -> int:
        return self.position_coeffs.shape[0]

    @property
    def start_time_s(self) -> float:
        return float(self.times_s[0])

    @property
    def end_time_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])

    @property
    def segments(self) -> list[Segment]:
        return [
            Segment(float(self.times_s[i]), float(self.durations_s[i]), self.position_coeffs[i], self.yaw_coeffs[i])
            for i in range(self.n_segments)
        ]

    def clamp_time(self, t_s):
        return np.clip(t_s, self.times_s[0], self.times_s[-1])

    # --- evaluation ---------------------------------------------------------

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seg = np.searchsorted(self.times_s, t, side="right") - 1
        np.clip(seg, 0, self.n_segments - 1, out=seg)
        tau = (t - self.times_s[seg]) / self.durations_s[seg]
        return seg, tau

    def position_derivative(self, t_s, k: int) -> np.ndarray:
        """k-th time derivative (0..4) of position at ``t_s`` (scalar or (N,)), ENU, m/s^k.

        Returns (3,) for a scalar time, (N, 3) for an array.
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        seg, tau = self._locate(t)
        pos, _, inv = self._derivative_tables()
        out = self._eval(pos[k][seg], tau) * inv[seg, k][:, None]
        return out[0] if np.ndim(t_s) == 0 else out

    def yaw_derivative(self, t_s, k: int):
        """k-th time derivative (0..2) of yaw at ``t_s``, rad/s^k (float or (N,))."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        seg, tau = self._locate(t)
        _, yaw, inv = self._derivative_tables()
        out = self._eval(yaw[k][seg][..., None], tau)[:, 0] * inv[seg, k]
        return float(out[0]) if np.ndim(t_s) == 0 else out

    @staticmethod
    def _eval(coeffs: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Horner's rule over (N, deg + 1, m) coefficients at (N,) normalized times."""
        acc = coeffs[:, -1, :].copy()
        tcol = tau[:, None]
        for j in range(coeffs.shape[1] - 2, -1, -1):
            acc *= tcol
            acc += coeffs[:, j, :]
        return acc

    def sample(self, t_s, clamp: bool = True) -> FlatOutput:
        """Flat outputs and derivatives at ``t_s`` (scalar, or (N,) array -> vectorized).

        With ``clamp`` (default) times outside the trajectory hold its end points.
        """
        scalar = np.ndim(t_s) == 0
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if clamp:
            t = np.clip(t, self.times_s[0], self.times_s[-1])
        seg, tau = self._locate(t)
        pos_tables, yaw_tables, inv_T_pow = self._derivative_tables()
        inv = inv_T_pow[seg]
        # One power table serves every derivative: tau^j for j = 0..max degree.
        powers = tau[:, None] ** np.arange(max(self.degree, self.yaw_degree) + 1)
        pos = []
        for k in range(5):
            d = pos_tables[k][seg]
            pos.append(np.einsum("nj,njd->nd", powers[:, : d.shape[1]], d) * inv[:, k, None])
        yaw = []
        for k in range(3):
            d = yaw_tables[k][seg]
            yaw.append(np.einsum("nj,nj->n", powers[:, : d.shape[1]], d) * inv[:, k])
        if scalar:
            return FlatOutput(
                float(t[0]), pos[0][0], pos[1][0], pos[2][0], pos[3][0], pos[4][0],
                float(yaw[0][0]), float(yaw[1][0]), float(yaw[2][0]),
            )
        return FlatOutput(t, *pos, *yaw)

    def snap_cost_by_quadrature(self, points_per_segment: int = 64) -> float:
        """eq. (29) summed over x, y, z by Gauss-Legendre quadrature (independent of ``cost``)."""
        x, w = np.polynomial.legendre.leggauss(points_per_segment)
        total = 0.0
        for i in range(self.n_segments):
            t = self.times_s[i] + 0.5 * (x + 1.0) * self.durations_s[i]
            s = self.position_derivative(t, 4)
            total += 0.5 * self.durations_s[i] * float(np.sum(w[:, None] * s * s))
        return total

    def to_dict(self) -> dict:
        """JSON-ready description: times and coefficients with the basis stated."""
        return {
            "basis": "monomials in tau = (t - start_time_s) / duration_s, tau in [0, 1], ascending powers",
            "frame": "ENU, m; yaw rad about +z",
            "segments": [
                {
                    "start_time_s": s.start_time_s,
                    "duration_s": s.duration_s,
                    "x": s.position_coeffs[:, 0].tolist(),
                    "y": s.position_coeffs[:, 1].tolist(),
                    "z": s.position_coeffs[:, 2].tolist(),
                    "yaw": s.yaw_coeffs.tolist(),
                }
                for s in self.segments
            ],
        }
