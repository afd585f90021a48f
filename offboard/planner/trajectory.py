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

import numba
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

    Outside ``[times_s[0], times_s[-1]]`` :meth:`sample` holds the end states
    (``clamp=True``, the default); the derivative accessors extrapolate the end segments.
    """

    _tables: tuple | None = None  # evaluation tables, built on first evaluation (planning stays cheap)
    #: Set by the OSQP method: limits exceeded between its sample points.
    limit_violations: tuple = ()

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

    def _derivative_tables(self) -> tuple:
        """Evaluation tables, built once on first use.

        ``P[i, j, 3 k + d]`` is the coefficient of ``tau^j`` in the k-th time
        derivative of position axis d on segment i, ``c[i, j + k, d] (j + k)!/j! T_i^-k``
        (zero past the degree), so all five derivatives of all three axes are 15
        polynomials in tau on ``P[i]`` (Horner's rule in :meth:`sample`, powers of tau
        in the derivative accessors). ``Y[i, j, k]`` is the same for yaw (orders 0..2).
        """
        if self._tables is None:
            deg, ydeg = self.degree, self.yaw_degree
            inv_T = 1.0 / self.durations_s
            n = self.n_segments
            P = np.zeros((n, 5, deg + 1, 3))
            for k in range(min(5, deg + 1)):
                P[:, k, : deg + 1 - k, :] = (
                    self.position_coeffs[:, k:, :] * derivative_factors(deg, k)[k:, None] * (inv_T**k)[:, None, None]
                )
            Y = np.zeros((n, 3, ydeg + 1))
            for k in range(min(3, ydeg + 1)):
                Y[:, k, : ydeg + 1 - k] = self.yaw_coeffs[:, k:] * derivative_factors(ydeg, k)[k:] * (inv_T**k)[:, None]
            exps = np.arange(max(deg, ydeg) + 1, dtype=float)
            P = np.ascontiguousarray(P.transpose(0, 2, 1, 3).reshape(n, deg + 1, 15))
            Y = np.ascontiguousarray(Y.transpose(0, 2, 1))
            self._tables = (P, Y, exps, np.ascontiguousarray(self.times_s, dtype=float))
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

    # --- evaluation ---------------------------------------------------------

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seg = np.searchsorted(self.times_s, t, side="right") - 1
        np.clip(seg, 0, self.n_segments - 1, out=seg)
        tau = (t - self.times_s[seg]) / self.durations_s[seg]
        return seg, tau

    def position_derivative(self, t_s, k: int) -> np.ndarray:
        """k-th time derivative (0..4) of position at ``t_s`` (scalar or (N,)), ENU, m/s^k.

        Returns (3,) for a scalar time, (N, 3) for an array. Not clamped: outside the
        trajectory the end segments are extrapolated.
        """
        P, _, exps, _ = self._derivative_tables()
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        seg, tau = self._locate(t)
        powers = tau[:, None] ** exps[: self.degree + 1]
        out = np.einsum("nj,njd->nd", powers, P[seg, :, 3 * k : 3 * k + 3])
        return out[0] if np.ndim(t_s) == 0 else out

    def yaw_derivative(self, t_s, k: int):
        """k-th time derivative (0..2) of yaw at ``t_s``, rad/s^k (float or (N,)). Not clamped."""
        _, Y, exps, _ = self._derivative_tables()
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        seg, tau = self._locate(t)
        out = np.einsum("nj,nj->n", tau[:, None] ** exps[: self.yaw_degree + 1], Y[seg, :, k])
        return float(out[0]) if np.ndim(t_s) == 0 else out

    def sample(self, t_s, clamp: bool = True) -> FlatOutput:
        """Flat outputs and derivatives at ``t_s``: a float (the controller's per-tick call,
        a few microseconds) or an (N,) array (vectorized).

        With ``clamp`` (default) times outside the trajectory hold its end points.
        """
        P, Y, _, breaks = self._derivative_tables()
        if np.ndim(t_s) == 0:
            t = float(t_s)
            if clamp:
                t = min(max(t, self.start_time_s), self.end_time_s)
            v = np.empty((1, 15))
            yaw, rate, acc = _sample_one(P, Y, breaks, t, v)
            v = v.reshape(5, 3)
            return FlatOutput(t, v[0], v[1], v[2], v[3], v[4], yaw, rate, acc)
        t_in = np.asarray(t_s, dtype=float)
        shape = t_in.shape
        if t_in.ndim != 1 or not t_in.flags.c_contiguous:
            t_in = np.ascontiguousarray(t_in.reshape(-1))
        t, v, y = np.empty(t_in.size), np.empty((t_in.size, 15)), np.empty((3, t_in.size))
        _sample_many(P, Y, breaks, t_in, clamp, t, v, y)
        v = v.reshape(shape + (5, 3))
        if len(shape) != 1:
            t, y = t.reshape(shape), y.reshape((3,) + shape)
        return FlatOutput(t, v[..., 0, :], v[..., 1, :], v[..., 2, :], v[..., 3, :], v[..., 4, :], y[0], y[1], y[2])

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


# --- compiled evaluation (numba): Horner's rule on the tables of _derivative_tables ---


@numba.njit(cache=True, nogil=True, inline="always")
def _eval_at(P, Y, breaks, t, acc, v, y, row):  # pragma: no cover (compiled)
    """Position..snap into ``v[row]`` (15,: column 3 k + d is derivative k of axis d) and yaw,
    rate, acceleration into ``y[:, row]`` at time t, s (segment by bisection; outside the
    breaks the end segments extend).

    Horner's rule over the 15 columns of ``P[i]`` at once, in the scratch ``acc`` (15,):
    15 independent chains, not 15 dependent ones in a row."""
    n = P.shape[0]
    i = np.searchsorted(breaks, t, side="right") - 1
    i = min(max(i, 0), n - 1)
    tau = (t - breaks[i]) / (breaks[i + 1] - breaks[i])
    top = P.shape[1] - 1
    for c in range(15):
        acc[c] = P[i, top, c]
    for j in range(top - 1, -1, -1):
        for c in range(15):
            acc[c] = acc[c] * tau + P[i, j, c]
    for c in range(15):
        v[row, c] = acc[c]
    for k in range(3):
        a = 0.0
        for j in range(Y.shape[1] - 1, -1, -1):
            a = a * tau + Y[i, j, k]
        y[k, row] = a


@numba.njit(cache=True, nogil=True)
def _sample_many(P, Y, breaks, t_in, clamp, t, v, y):  # pragma: no cover (compiled)
    """``v`` (N, 15), ``y`` (3, N) at the N times ``t_in``, s; the times used (clamped to
    the breaks if ``clamp``) into ``t``."""
    acc = np.empty(15)
    for row in range(t_in.shape[0]):
        x = t_in[row]
        if clamp:
            x = min(max(x, breaks[0]), breaks[-1])
        t[row] = x
        _eval_at(P, Y, breaks, x, acc, v, y, row)


@numba.njit(cache=True, nogil=True)
def _sample_one(P, Y, breaks, t, v):  # pragma: no cover (compiled)
    """``v`` (1, 15) at time t, s; returns (yaw, yaw rate, yaw acceleration)."""
    y = np.empty((3, 1))
    _eval_at(P, Y, breaks, t, np.empty(15), v, y, 0)
    return y[0, 0], y[1, 0], y[2, 0]
