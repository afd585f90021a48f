"""Segment times (beyond the paper, which takes them as given).

Two questions a user of the planner asks:

1. *Where should the waypoints be reached?* :func:`allocate_times` chooses the
   segment times T that minimize ``J(T) + rho * sum(T)``: the optimal snap cost
   (eq. 29) plus yaw-acceleration cost (eq. 30) as functions of the times, plus a
   weight times the total duration. J falls like T^-7, so the weight sets how
   aggressive the result is. The gradient is analytic: by the envelope theorem
   the optimal free junction derivatives contribute nothing, so
   ``dJ/dT_i`` is the explicit derivative of segment i's cost
   (:func:`offboard.planner.euler_lagrange.hermite_cost_gradient`). L-BFGS-B
   minimizes over log T (times stay positive, steps are relative).
2. *How fast can this maneuver be flown?* :func:`shortest_feasible_duration`
   scales all segment times by one factor and bisects on it for the shortest
   trajectory that passes the feasibility check against the vehicle's limits
   (thrust in [eps, max], tilt, body rates, rotor speeds).

Pure math, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from offboard.config import VehicleParams
from offboard.planner.euler_lagrange import hermite_cost_gradient, segment_costs, solve_chain
from offboard.planner.spec import InfeasibleError, PlanError, PlanningProblem
from offboard.planner.trajectory import Trajectory

__all__ = ["allocate_times", "cost_and_gradient", "shortest_feasible_duration", "DurationSearch"]

_NOMINAL_SPEED_M_S = 1.0


def cost_and_gradient(problem: PlanningProblem, durations_s: np.ndarray) -> tuple[float, np.ndarray]:
    """Optimal snap + yaw-acceleration cost for the given segment times, and its gradient.

    Args:
        problem: the waypoints and pins (its own times are ignored).
        durations_s: (n,) segment times, s.

    Returns:
        (J, dJ/dT): J in the units of eq. (29) plus eq. (30); dJ/dT (n,) per second.
    """
    nodes = solve_chain(durations_s, problem.position_pins, problem.hermite_structure("position"), True)[1]
    ynodes = solve_chain(durations_s, problem.yaw_pins()[1], problem.hermite_structure("yaw"), True)[1]
    cost = segment_costs(durations_s, nodes).sum() + segment_costs(durations_s, ynodes).sum()
    grad = hermite_cost_gradient(durations_s, nodes) + hermite_cost_gradient(durations_s, ynodes)
    return float(cost), grad


def allocate_times(problem: PlanningProblem, weight: float | None = None) -> PlanningProblem:
    """Give every vertex a time by minimizing ``J(T) + weight * sum(T)`` (module docstring).

    Args:
        problem: vertices with the first time given and the others ``None`` (others
            given are used as the initial guess).
        weight: rho, overriding ``problem.time_allocation.weight``.

    Returns:
        The problem with all vertex times set.
    """
    from offboard.planner import check_problem

    if any(4 in v.constraints for v in problem.vertices):
        raise PlanError("waypoints: time allocation supports pins up to jerk (no snap)")
    rho = problem.time_allocation.weight if weight is None else weight
    t_min = problem.time_allocation.min_segment_s
    pos = np.array([v.constraints[0] for v in problem.vertices])
    dist = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    T0 = np.maximum(dist / _NOMINAL_SPEED_M_S, max(t_min, 0.5))
    start = problem.vertices[0].time_s or 0.0
    check_problem(problem.with_times(start + np.concatenate([[0.0], np.cumsum(T0)])), 4)

    def objective(z: np.ndarray) -> tuple[float, np.ndarray]:
        T = np.exp(z)
        J, dJ = cost_and_gradient(problem, T)
        return J + rho * T.sum(), (dJ + rho) * T

    res = scipy.optimize.minimize(
        objective, np.log(T0), jac=True, method="L-BFGS-B",
        bounds=[(np.log(t_min), None)] * T0.size, options={"maxiter": 500, "ftol": 1e-12, "gtol": 1e-9},
    )
    T = np.exp(res.x)
    return problem.with_times(start + np.concatenate([[0.0], np.cumsum(T)]))


@dataclass(frozen=True)
class DurationSearch:
    """Result of :func:`shortest_feasible_duration`.

    Attributes:
        trajectory: the shortest feasible trajectory found.
        scale: its segment times over the input's.
        duration_s: its total duration, s.
        evaluations: trajectories planned and checked.
    """

    trajectory: Trajectory
    scale: float
    duration_s: float
    evaluations: int


def _is_feasible(traj: Trajectory, vehicle: VehicleParams, samples_per_segment: int) -> bool:
    from offboard.planner.feasibility import check_feasibility

    t = np.linspace(traj.start_time_s, traj.end_time_s, samples_per_segment * traj.n_segments + 1)
    return check_feasibility(traj.sample(t), vehicle).feasible


def shortest_feasible_duration(
    problem: PlanningProblem,
    vehicle: VehicleParams,
    method: str = "euler-lagrange",
    *,
    rel_tol: float = 1e-3,
    max_scale: float = 64.0,
    min_scale: float = 1e-3,
    samples_per_segment: int = 40,
) -> DurationSearch:
    """Shortest uniform time scaling of ``problem`` that the vehicle can fly.

    Bisection on the scale s of all segment times (times of ``problem`` must be
    given), between ``min_scale`` and ``max_scale``. Feasibility is assumed monotone near the boundary, as for rest-to-rest
    and low-speed boundary conditions; the result is always checked feasible.

    Raises:
        PlanError: nothing up to ``max_scale`` times the given duration is feasible.
    """
    from offboard.planner import solve

    times = problem.times_s
    t0, durations = times[0], np.diff(times)
    evaluations = 0

    def attempt(scale: float) -> Trajectory | None:
        nonlocal evaluations
        evaluations += 1
        scaled = problem.with_times(t0 + np.concatenate([[0.0], np.cumsum(durations * scale)]))
        try:
            traj = solve(scaled, method)
        except InfeasibleError:  # the method's own limits (OSQP) cannot be met in this time
            return None
        return traj if _is_feasible(traj, vehicle, samples_per_segment) else None

    hi, best = 1.0, attempt(1.0)
    while best is None:
        hi *= 2.0
        if hi > max_scale:
            raise PlanError(
                f"waypoints: no feasible trajectory for vehicle {vehicle.name} up to {max_scale}x the given duration"
            )
        best = attempt(hi)
    if hi == 1.0:
        # Feasible as given: look for the infeasible side below, down to min_scale.
        lo = 0.5
        while lo >= min_scale:
            traj = attempt(lo)
            if traj is None:
                break
            hi, best, lo = lo, traj, lo / 2.0
        if lo < min_scale:
            lo = hi  # nothing shorter is allowed: no bisection, but still the dense check below
    else:
        lo = hi / 2.0
    while (hi - lo) / hi > rel_tol:
        mid = 0.5 * (lo + hi)
        traj = attempt(mid)
        if traj is None:
            lo = mid
        else:
            hi, best = mid, traj
    # The bisection samples coarsely; at the boundary a limit may still be crossed
    # between samples (a rotor-speed dip 1 ms wide was seen missed by a 10x grid). Confirm
    # on a grid a hundred times denser (4000 samples per segment by default, about a
    # millisecond of checking), stepping out if needed.
    while not _is_feasible(best, vehicle, 100 * samples_per_segment):
        hi *= 1.0 + rel_tol
        if hi > max_scale:
            raise PlanError(
                f"waypoints: no trajectory for vehicle {vehicle.name} up to {max_scale}x the given duration "
                "passes the dense feasibility check"
            )
        best = attempt(hi) or best
    return DurationSearch(best, hi, best.duration_s, evaluations)
