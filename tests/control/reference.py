"""The paper's grasp trajectory as a test reference (not a test module).

Two minimum-snap segments per axis (7th-order polynomials, 8 boundary conditions
each, §III and §VIII-B): rest at (0, 0, 1.5) at 0 s -> pickup (1.5, 0, 0.5) at 2 s
with velocity (0.5, 0, 0) and zero acceleration and jerk -> rest at (3, 0, 1.5)
at 4 s. Built here with numpy so the control tests do not depend on the planner.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.types import FlatOutput

START_M = np.array([0.0, 0.0, 1.5])
PICKUP_M = np.array([1.5, 0.0, 0.5])
PICKUP_VELOCITY_M_S = np.array([0.5, 0.0, 0.0])
END_M = np.array([3.0, 0.0, 1.5])
PICKUP_T_S = 2.0
END_T_S = 4.0


def _segment(p0, v0, p1, v1, T):
    """Coefficients (ascending powers) of the 7th-order polynomial with p, v given and a = j = 0 at both ends."""
    rows, rhs = [], []
    for t, p, v in ((0.0, p0, v0), (T, p1, v1)):
        for d, value in ((0, p), (1, v), (2, 0.0), (3, 0.0)):
            rows.append([math.perm(n, d) * t ** (n - d) if n >= d else 0.0 for n in range(8)])
            rhs.append(value)
    return np.linalg.solve(np.array(rows), np.array(rhs))


class GraspReference:
    """Callable ``t -> FlatOutput`` (yaw fixed at ``yaw_rad``); holds the end point after 4 s."""

    def __init__(self, yaw_rad: float = 0.0) -> None:
        self.yaw_rad = yaw_rad
        self.coeffs = []  # [segment][axis] -> (8,)
        for (p0, v0, p1, v1, T) in (
            (START_M, np.zeros(3), PICKUP_M, PICKUP_VELOCITY_M_S, PICKUP_T_S),
            (PICKUP_M, PICKUP_VELOCITY_M_S, END_M, np.zeros(3), END_T_S - PICKUP_T_S),
        ):
            self.coeffs.append([_segment(p0[i], v0[i], p1[i], v1[i], T) for i in range(3)])

    def derivatives(self, t_s: float) -> np.ndarray:
        """(5, 3): position, velocity, acceleration, jerk, snap at ``t_s``."""
        t = min(max(t_s, 0.0), END_T_S)
        seg, tau = (0, t) if t < PICKUP_T_S else (1, t - PICKUP_T_S)
        out = np.zeros((5, 3))
        for i in range(3):
            c = self.coeffs[seg][i]
            for d in range(5):
                out[d, i] = sum(math.perm(n, d) * c[n] * tau ** (n - d) for n in range(d, 8))
        if t_s > END_T_S:
            out[1:] = 0.0
        return out

    def __call__(self, t_s: float) -> FlatOutput:
        d = self.derivatives(t_s)
        return FlatOutput(t_s, d[0], d[1], d[2], d[3], d[4], self.yaw_rad)


def hover_reference(position_m, yaw_rad: float = 0.0):
    """Callable ``t -> FlatOutput`` at rest at ``position_m``."""
    p = np.asarray(position_m, dtype=float)
    return lambda t_s: FlatOutput.hover(p, yaw_rad, t_s)
