"""Minimum-snap planning in the differentially flat space (paper §II-B, §III, §VI, §VII).

``plan(spec, method)`` is the one entry point:

* ``"euler-lagrange"``: the closed form of eq. (31-33), 7th-order position and
  cubic yaw segments, with the free junction derivatives solved in closed form
  (:mod:`.euler_lagrange`). Fastest.
* ``"qp"``: the equality-constrained QP of eq. (34-37) at any order >= 7
  (:mod:`.qp`). Same result as the closed form (Fig. 5: "the three solutions are
  identical") and the place to pin snap.
* ``"osqp"``: the numerical QP of §III-B-2 with inequality constraints at
  sample points: velocity, acceleration, position box, thrust through flatness
  (:mod:`.osqp_qp`).

Pure math: no I/O, no clock (``solve_time_s`` in the CLI is measured there).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from offboard.planner.euler_lagrange import solve_chain
from offboard.planner.qp import QPError, build_equality_qp, solve_equality_qp
from offboard.planner.spec import PlanError, PlanningProblem, check_well_posed, parse_spec
from offboard.planner.trajectory import Derivative, Segment, Trajectory, Vertex

__all__ = [
    "plan",
    "METHODS",
    "PlanError",
    "PlanningProblem",
    "parse_spec",
    "Trajectory",
    "Segment",
    "Vertex",
    "Derivative",
]

METHODS = ("euler-lagrange", "qp", "osqp")
_POS_NAMES = ("position", "velocity", "acceleration", "jerk", "snap")
_YAW_NAMES = ("yaw", "yaw_rate")


def plan(spec: dict[str, Any] | PlanningProblem, method: str = "euler-lagrange") -> Trajectory:
    """Plan a minimum-snap trajectory (yaw: minimum acceleration) for a spec.

    Args:
        spec: the dict form of the spec file (see :mod:`.spec`) or a parsed problem.
        method: one of :data:`METHODS`.

    Raises:
        PlanError: the spec is malformed, not well-posed, or (osqp) infeasible; the
            message names the field.
    """
    if method not in METHODS:
        raise PlanError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    problem = parse_spec(spec)
    if problem.needs_time_allocation:
        from offboard.planner.timing import allocate_times

        problem = allocate_times(problem)
    return solve(problem, method)


def check_problem(problem: PlanningProblem, max_order: int) -> None:
    """Well-posedness of position (cubic null space) and yaw (linear null space)."""
    if problem.quick_well_posed_position and problem.quick_well_posed_yaw:
        return
    times = problem.times_s
    check_well_posed(times, problem.pin_mask(max_order), 4, "position", _POS_NAMES)
    check_well_posed(times, problem.yaw_pins()[0], 2, "yaw", _YAW_NAMES)


def solve(problem: PlanningProblem, method: str) -> Trajectory:
    """Solve a problem whose vertex times are all given (see :func:`plan`)."""
    if method == "euler-lagrange":
        if problem.snap_pinned:
            raise PlanError("waypoints: snap can be pinned only with method qp or osqp (order >= 9)")
        if not (problem.quick_well_posed_position and problem.quick_well_posed_yaw):  # else certainly well-posed
            check_problem(problem, 4)
        return _closed_form(problem)
    if method not in METHODS:
        raise PlanError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    check_problem(problem, 5)
    if method == "qp":
        return _equality_qp(problem, problem.times_s, problem.durations_s)
    from offboard.planner.osqp_qp import solve_osqp

    return solve_osqp(problem)


def _closed_form(problem: PlanningProblem) -> Trajectory:
    durations = problem.durations_s
    pos = solve_chain(durations, problem.position_pins, problem.hermite_structure("position"))[0]
    yaw = problem.constant_yaw_coeffs
    if yaw is None:
        yaw = solve_chain(durations, problem.yaw_pins()[1], problem.hermite_structure("yaw"))[0][..., 0]
    return Trajectory(problem.times_s, pos, yaw, method="euler-lagrange")


def equality_qps(problem: PlanningProblem, durations: np.ndarray):
    """The position and yaw equality QPs of a problem (shared with the OSQP method)."""
    pos = build_equality_qp(durations, problem.pin_mask(5), problem.pin_values(5), problem.order, 4)
    ymask, yvalues = problem.yaw_pins()
    yaw = build_equality_qp(durations, ymask, yvalues, problem.yaw_order, 2)
    return pos, yaw


def _equality_qp(problem: PlanningProblem, times: np.ndarray, durations: np.ndarray) -> Trajectory:
    pos_qp, yaw_qp = equality_qps(problem, durations)
    try:
        x, cost = solve_equality_qp(pos_qp)
        xy, ycost = solve_equality_qp(yaw_qp)
    except QPError as e:
        raise PlanError(f"waypoints: {e}") from None
    return Trajectory(
        times,
        pos_qp.to_coefficients(x),
        yaw_qp.to_coefficients(xy)[..., 0],
        cost=float(cost.sum()),
        yaw_cost=float(ycost[0]),
        method="qp",
    )
