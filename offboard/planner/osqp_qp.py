"""Numerical QP with inequality constraints, solved by OSQP (paper §III-B-2).

The unknowns, cost and equalities are those of the equality QP (:mod:`.qp`):
per segment and axis the Taylor terms and Legendre snap coefficients, with the
cost diagonal. On top come inequalities imposed at ``samples_per_segment``
points of every segment (end points included):

* per-axis velocity and acceleration bounds, ``|r'_a| <= v_a``, ``|r''_a| <= a_a``;
* a position box, ``p_min <= r <= p_max``;
* thrust through flatness (§VI, eq. 10): ``m eps <= u1 = m |r'' + g a3| <= u1_max``.
  Both sides are made linear and conservative: the lower bound as
  ``r''_z + g >= eps/m`` (which implies it, since ``|v| >= v_z``), the upper as an
  inner polytope of the ball ``|r'' + g a3| <= u1_max/m``: 26 facet normals
  (cube faces, edges and corners) at distance ``rho cos(gamma)``, gamma being the
  largest angle between any direction and its nearest normal, so every point of
  the polytope lies in the ball.

The equalities are eliminated before OSQP sees the problem (``x = x_p + Z w``,
the null-space form of :mod:`.qp`), so pinned derivatives and continuity hold to
machine precision whatever OSQP's tolerance, and OSQP works on a positive
definite P with inequality rows only, warm-started at the equality optimum. Between samples a constraint may still
be exceeded: a dense-grid check after the solve reports every such violation on
``Trajectory.limit_violations``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import osqp
import scipy.sparse as sp

from offboard.config import ConfigError, VehicleParams, load_vehicle
from offboard.planner.polynomial import basis_row
from offboard.planner.qp import EqualityQP, QPError, null_space_form, solve_equality_qp
from offboard.planner.spec import PlanError, PlanningProblem
from offboard.planner.trajectory import Trajectory

__all__ = ["solve_osqp", "LimitViolation", "THRUST_FACET_NORMALS", "THRUST_FACET_COS"]


def _facet_normals() -> tuple[np.ndarray, float]:
    dirs = [np.array(v, dtype=float) for v in itertools.product((-1, 0, 1), repeat=3) if any(v)]
    normals = np.array([d / np.linalg.norm(d) for d in dirs])
    # Covering angle: worst direction's angle to its nearest normal, found on a
    # fine Fibonacci sphere and rounded up (it is attained at the centre of the
    # spherical triangles between a face, an edge and a corner normal).
    k = np.arange(20000) + 0.5
    phi = np.arccos(1 - 2 * k / k.size)
    theta = math.pi * (1 + 5**0.5) * k
    pts = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    worst = float(np.arccos(np.clip((pts @ normals.T).max(axis=1), -1, 1)).max())
    return normals, math.cos(worst + 1e-3)


THRUST_FACET_NORMALS, THRUST_FACET_COS = _facet_normals()


class LimitViolation(tuple):
    """(t_s, quantity, value, limit) of a dense-grid check after the OSQP solve."""

    __slots__ = ()

    def __new__(cls, t_s: float, quantity: str, value: float, limit: float):
        return super().__new__(cls, (t_s, quantity, value, limit))

    def __str__(self) -> str:
        t, q, v, lim = self
        return f"{q} = {v:.4g} beyond {lim:.4g} at t = {t:.3f} s (between samples)"


def _derivative_rows(qp: EqualityQP, k: int, taus: np.ndarray) -> sp.csr_matrix:
    """Sparse (n_seg * n_tau, n_vars) rows giving the real-time k-th derivative at samples."""
    n = qp.durations_s.shape[0]
    nv = qp.degree + 1
    local = np.array([basis_row(qp.degree, k, t) for t in taus]) @ qp.basis()  # (n_tau, nv)
    blocks = [sp.csr_matrix(local * qp.durations_s[i] ** -k) for i in range(n)]
    return sp.block_diag(blocks, format="csr")


def solve_osqp(problem: PlanningProblem) -> Trajectory:
    """Solve the problem with its inequality limits by OSQP; see the module docstring."""
    from offboard.planner import equality_qps

    times = problem.times_s
    durations = np.diff(times)
    pos_qp, yaw_qp = equality_qps(problem, durations)
    lim = problem.limits
    vehicle = vehicle_of(problem) if lim.thrust else None
    _check_pins_against_limits(problem, vehicle)

    nvar = pos_qp.n_vars
    taus = np.linspace(0.0, 1.0, lim.samples_per_segment)
    n_samples = durations.shape[0] * taus.size
    rows_a = [sp.kron(sp.identity(3), pos_qp.C)]  # equalities, all axes
    lo = [pos_qp.d.T.ravel()]
    hi = [pos_qp.d.T.ravel()]

    def per_axis(rows: sp.csr_matrix, axis: int) -> sp.csr_matrix:
        e = sp.csr_matrix(([1.0], ([0], [axis])), shape=(1, 3))
        return sp.kron(e, rows)

    def add(rows: sp.csr_matrix, low: np.ndarray, high: np.ndarray) -> None:
        rows_a.append(rows)
        lo.append(np.broadcast_to(low, rows.shape[0]))
        hi.append(np.broadcast_to(high, rows.shape[0]))

    D0 = _derivative_rows(pos_qp, 0, taus) if (lim.position_min_m is not None or lim.position_max_m is not None) else None
    D1 = _derivative_rows(pos_qp, 1, taus) if lim.velocity_m_s is not None else None
    D2 = _derivative_rows(pos_qp, 2, taus) if (lim.acceleration_m_s2 is not None or lim.thrust) else None
    for a in range(3):
        if D1 is not None:
            add(per_axis(D1, a), -lim.velocity_m_s[a], lim.velocity_m_s[a])
        if lim.acceleration_m_s2 is not None:
            add(per_axis(D2, a), -lim.acceleration_m_s2[a], lim.acceleration_m_s2[a])
        if D0 is not None:
            pmin = -np.inf if lim.position_min_m is None else lim.position_min_m[a]
            pmax = np.inf if lim.position_max_m is None else lim.position_max_m[a]
            add(per_axis(D0, a), pmin, pmax)
    if vehicle is not None:
        g = vehicle.gravity_m_s2
        add(per_axis(D2, 2), vehicle.thrust_min_n / vehicle.mass_kg - g, np.inf)
        rho = vehicle.thrust_max_n / vehicle.mass_kg * THRUST_FACET_COS
        for nrm in THRUST_FACET_NORMALS:
            rows = sp.hstack([D2 * nrm[0], D2 * nrm[1], D2 * nrm[2]], format="csr")
            add(rows, -np.inf, rho - g * nrm[2])

    # Eliminate the equalities (x = x_p + Z w, the null-space form of .qp) so that
    # OSQP sees a positive definite P and only the inequalities: it converges in
    # far fewer iterations than with equality rows, and pins hold exactly.
    try:
        x_p, Z, Hr = null_space_form(pos_qp)
    except QPError as e:
        raise PlanError(f"waypoints: {e}") from None
    A_ineq = sp.vstack(rows_a[1:], format="csr") if len(rows_a) > 1 else sp.csr_matrix((0, 3 * nvar))
    lower = np.concatenate(lo[1:]) if len(lo) > 1 else np.zeros(0)
    upper = np.concatenate(hi[1:]) if len(hi) > 1 else np.zeros(0)
    if Z.shape[1] == 0:
        # The pins leave no freedom: the only candidate is x_p; it meets the limits or nothing does.
        x, iterations = x_p, 0
        Ax = A_ineq @ x_p.T.ravel()
        if np.any(Ax < lower - 1e-9) or np.any(Ax > upper + 1e-9):
            raise PlanError(
                "limits: infeasible: the waypoints fix the trajectory completely and it breaks the limits "
                f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
            )
    else:
        x, iterations = _solve_reduced(problem, pos_qp, x_p, Z, Hr, A_ineq, lower, upper)
    cost = np.einsum("im,i,im->m", x, pos_qp.weights, x)
    try:
        xy, ycost = solve_equality_qp(yaw_qp)
    except QPError as e:
        raise PlanError(f"waypoints: {e}") from None
    traj = Trajectory(
        times, pos_qp.to_coefficients(x), yaw_qp.to_coefficients(xy)[..., 0],
        cost=float(cost.sum()), yaw_cost=float(ycost[0]), method="osqp",
    )
    traj.limit_violations = _dense_check(traj, problem, vehicle, n_samples)
    traj.osqp_iterations = iterations
    return traj


def _solve_reduced(problem, pos_qp, x_p, Z, Hr, A_ineq, lower, upper) -> tuple[np.ndarray, int]:
    """OSQP on the null-space unknowns w (x = x_p + Z w, all three axes stacked)."""
    nz = Z.shape[1]
    Zb = np.kron(np.eye(3), Z)
    A = sp.csc_matrix(A_ineq @ Zb)
    xp_all = x_p.T.ravel()
    offset = A_ineq @ xp_all
    lower, upper = lower - offset, upper - offset
    P = sp.csc_matrix(np.triu(np.kron(np.eye(3), 2.0 * Hr)))
    q = 2.0 * (Zb.T @ (np.tile(pos_qp.weights, 3) * xp_all))
    w0 = -np.linalg.solve(np.kron(np.eye(3), Hr), 0.5 * q)  # the equality-QP optimum: warm start
    solver = osqp.OSQP()
    solver.setup(P, q, A, lower, upper, verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=False, max_iter=20000)
    solver.warm_start(x=w0)
    res = solver.solve(raise_error=False)
    status = res.info.status_val
    if status in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
        raise PlanError(
            "limits: infeasible: no trajectory through these waypoints at these times meets the limits "
            f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
        )
    if status not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        raise PlanError(f"limits: OSQP did not converge ({res.info.status})")
    w = _polish(2.0 * sp.block_diag([Hr] * 3).toarray(), q, A, lower, upper, res.x, res.y)
    return x_p + Z @ w.reshape(3, nz).T, int(res.info.iter)


def vehicle_of(problem: PlanningProblem) -> VehicleParams:
    """The problem's vehicle; a missing or bad vehicle file is a PlanError naming ``vehicle``."""
    try:
        return load_vehicle(problem.vehicle)
    except ConfigError as e:
        raise PlanError(f"vehicle: {e}") from None


def _polish(P: np.ndarray, q: np.ndarray, A: sp.csc_matrix, lower: np.ndarray, upper: np.ndarray, w: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Refine OSQP's answer to machine precision on its active set (as OSQP's own polish).

    The constraints with a non-zero multiplier are taken as equalities at the bound
    they press against; the equality-constrained QP ``min 1/2 w^T P w + q^T w`` is
    solved exactly through its KKT system. The refined point is kept only if it
    still satisfies every inequality; otherwise OSQP's point stands. (OSQP's
    built-in polish prints to stdout even when verbose is off, hence this.)
    """
    if A.shape[0] == 0:
        return np.linalg.solve(P, -q)
    scale = max(1.0, float(np.abs(y).max()))
    active = np.flatnonzero(np.abs(y) > 1e-7 * scale)
    Ad = A[active].toarray() if active.size else np.zeros((0, w.size))
    bound = np.where(y[active] > 0, upper[active], lower[active])
    n, k = w.size, active.size
    kkt = np.block([[P, Ad.T], [Ad, np.zeros((k, k))]])
    try:
        sol = np.linalg.solve(kkt, np.concatenate([-q, bound]))
    except np.linalg.LinAlgError:
        return w
    w_ref = sol[:n]
    Aw = A @ w_ref
    tol = 1e-7 * max(1.0, float(np.abs(Aw).max()))
    if np.all(Aw >= lower - tol) and np.all(Aw <= upper + tol):
        return w_ref
    return w


def _describe_limits(problem: PlanningProblem) -> str:
    lim = problem.limits
    parts = []
    if lim.velocity_m_s is not None:
        parts.append(f"velocity_m_s {lim.velocity_m_s.tolist()}")
    if lim.acceleration_m_s2 is not None:
        parts.append(f"acceleration_m_s2 {lim.acceleration_m_s2.tolist()}")
    if lim.position_min_m is not None:
        parts.append(f"position_min_m {lim.position_min_m.tolist()}")
    if lim.position_max_m is not None:
        parts.append(f"position_max_m {lim.position_max_m.tolist()}")
    if lim.thrust:
        parts.append(f"thrust of vehicle {problem.vehicle}")
    return ", ".join(parts)


def _check_pins_against_limits(problem: PlanningProblem, vehicle) -> None:
    """A pinned value outside its own bound makes the problem infeasible: say which."""
    lim = problem.limits
    for i, v in enumerate(problem.vertices):
        checks = [
            (1, "velocity", lim.velocity_m_s, "velocity_m_s"),
            (2, "acceleration", lim.acceleration_m_s2, "acceleration_m_s2"),
        ]
        for k, name, bound, key in checks:
            if bound is not None and k in v.constraints and np.any(np.abs(v.constraints[k]) > bound + 1e-12):
                raise PlanError(
                    f"limits.{key}: infeasible: waypoint {i} pins {name} {v.constraints[k].tolist()} "
                    f"beyond the bound {bound.tolist()}"
                )
        if 0 in v.constraints:
            p = v.constraints[0]
            if (lim.position_min_m is not None and np.any(p < lim.position_min_m)) or (
                lim.position_max_m is not None and np.any(p > lim.position_max_m)
            ):
                raise PlanError(f"limits.position_min_m: infeasible: waypoint {i} position {p.tolist()} is outside the box")
        if vehicle is not None and 2 in v.constraints:
            t = v.constraints[2] + np.array([0.0, 0.0, vehicle.gravity_m_s2])
            u1 = vehicle.mass_kg * float(np.linalg.norm(t))
            if not vehicle.thrust_min_n <= u1 <= vehicle.thrust_max_n:
                raise PlanError(
                    f"limits.thrust: infeasible: waypoint {i} pins an acceleration needing u1 = {u1:.3f} N, "
                    f"outside [{vehicle.thrust_min_n}, {vehicle.thrust_max_n}] N"
                )


def _dense_check(traj: Trajectory, problem: PlanningProblem, vehicle, n_samples: int) -> tuple[LimitViolation, ...]:
    """Check every limit on a grid 10x denser than the sample points; first violation of each."""
    lim = problem.limits
    t = np.linspace(traj.start_time_s, traj.end_time_s, 10 * n_samples + 1)
    out: list[LimitViolation] = []
    tol = 1e-6

    def first(values: np.ndarray, bound: np.ndarray, name: str, upper: bool = True) -> None:
        bad = values > bound + tol if upper else values < bound - tol
        if np.any(bad):
            i = int(np.argmax(bad))
            out.append(LimitViolation(float(t[i]), name, float(values[i]), float(bound if np.ndim(bound) == 0 else bound[i])))

    axes = "xyz"
    if lim.velocity_m_s is not None:
        v = traj.position_derivative(t, 1)
        for a in range(3):
            first(np.abs(v[:, a]), lim.velocity_m_s[a], f"|velocity {axes[a]}| m/s")
    acc = traj.position_derivative(t, 2) if (lim.acceleration_m_s2 is not None or vehicle is not None) else None
    if lim.acceleration_m_s2 is not None:
        for a in range(3):
            first(np.abs(acc[:, a]), lim.acceleration_m_s2[a], f"|acceleration {axes[a]}| m/s^2")
    if lim.position_min_m is not None or lim.position_max_m is not None:
        p = traj.position_derivative(t, 0)
        for a in range(3):
            if lim.position_max_m is not None:
                first(p[:, a], lim.position_max_m[a], f"position {axes[a]} m")
            if lim.position_min_m is not None:
                first(p[:, a], lim.position_min_m[a], f"position {axes[a]} m", upper=False)
    if vehicle is not None:
        acc = acc.copy()
        acc[:, 2] += vehicle.gravity_m_s2
        u1 = vehicle.mass_kg * np.linalg.norm(acc, axis=1)
        first(u1, vehicle.thrust_max_n, "thrust N")
        first(u1, vehicle.thrust_min_n, "thrust N", upper=False)
    return tuple(out)
