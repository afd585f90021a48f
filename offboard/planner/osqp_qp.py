"""Numerical QP with inequality constraints, solved by OSQP (paper §III-B-2).

The cost and the equalities are those of the other two methods: minimum snap,
pins at the vertices, continuity up to jerk. On top come inequalities imposed at
``samples_per_segment`` points of every segment (end points included):

* per-axis velocity and acceleration bounds, ``|r'_a| <= v_a``, ``|r''_a| <= a_a``;
* a position box, ``p_min <= r <= p_max``;
* thrust through flatness (§VI, eq. 10): ``m eps <= u1 = m |r'' + g a3| <= u1_max``.
  Both sides are made linear and conservative: the lower bound as
  ``r''_z + g >= eps/m`` (which implies it, since ``|v| >= v_z``), the upper as an
  inner polytope of the ball ``|r'' + g a3| <= u1_max/m``: 26 facet normals
  (cube faces, edges and corners) at distance ``rho cos(gamma)``, gamma being the
  largest angle between any direction and its nearest normal, so every point of
  the polytope lies in the ball.

How it is solved:

1. **The equalities are eliminated first**, so OSQP sees a positive definite
   cost and inequality rows only, and the pins hold to machine precision
   whatever OSQP's tolerance. At order 7 the unknowns are the free junction
   derivatives of the closed form (:mod:`.euler_lagrange`): every sample row
   touches one segment, so the matrices are sparse and built from precomputed
   indices. At higher orders they are the null-space coordinates of the
   equality QP (:mod:`.qp`), ``x = x_p + Z w``.
2. Without thrust limits the three axes are independent and share one cost
   matrix and one constraint matrix: OSQP is set up once and re-solved per axis
   with new bounds (``update``), each warm-started at the unconstrained optimum.
   Thrust couples the axes: then one stacked problem.
3. **OSQP finds the active set; linear algebra finishes.** OSQP runs to a modest
   tolerance, then the equality-constrained QP on the constraints it found
   active is solved exactly (KKT system). The refined point is accepted only
   with a certificate: every inequality holds and every multiplier has the right
   sign, which are the KKT conditions of the convex QP, so it is the exact
   optimum. Otherwise OSQP is run again to a tight tolerance. (This is what
   OSQP's own polishing does; its built-in version also prints to stdout even
   with ``verbose=False``.)
4. Between samples a constraint may still be exceeded: a dense-grid check
   reports every such violation on ``Trajectory.limit_violations``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg.lapack import dposv

from offboard.config import ConfigError, VehicleParams, load_vehicle
from offboard.planner.euler_lagrange import _POW2, hermite_cost_matrix, hermite_matrix_inverse, segment_costs
from offboard.planner.polynomial import basis_row
from offboard.planner.qp import QPError, null_space_form, solve_equality_qp
from offboard.planner.spec import InfeasibleError, PlanError, PlanningProblem
from offboard.planner.trajectory import Trajectory

__all__ = ["solve_osqp", "LimitViolation", "THRUST_FACET_NORMALS", "THRUST_FACET_COS", "vehicle_of"]

_LOOSE_EPS, _LOOSE_MAX_ITER = 1e-3, 4000
_TIGHT_EPS, _TIGHT_MAX_ITER = 1e-9, 50000


def _facet_normals() -> tuple[np.ndarray, float]:
    dirs = [np.array(v, dtype=float) for v in itertools.product((-1, 0, 1), repeat=3) if any(v)]
    normals = np.array([d / np.linalg.norm(d) for d in dirs])
    # Covering angle: the worst direction's angle to its nearest normal, found on a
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
    """(t_s, quantity, value, limit) of the dense-grid check after the OSQP solve."""

    __slots__ = ()

    def __new__(cls, t_s: float, quantity: str, value: float, limit: float):
        return super().__new__(cls, (t_s, quantity, value, limit))

    def __str__(self) -> str:
        t, q, v, lim = self
        return f"{q} = {v:.4g} beyond {lim:.4g} at t = {t:.3f} s (between samples)"


@dataclass
class _Reduced:
    """The position problem in its free unknowns w, the same for every axis.

    Cost ``1/2 w^T P w + q_a^T w`` for axis a; the k-th derivative at the sample
    points is ``rows[k] @ w + offsets[k][:, a]``; ``coefficients(W)`` turns the
    (nz, 3) unknowns into the trajectory's (n, degree + 1, 3) coefficients and
    ``cost(W)`` gives eq. (29) summed over the axes, computed in the well-conditioned
    unknowns (at high order the monomial form of the cost loses digits).
    """

    P: np.ndarray
    q: np.ndarray
    rows: dict[int, sp.csr_matrix]
    offsets: dict[int, np.ndarray]
    coefficients: Callable[[np.ndarray], np.ndarray]
    cost: Callable[[np.ndarray], float]

    @property
    def n(self) -> int:
        return self.P.shape[0]


@lru_cache(maxsize=64)
def _hermite_sample_rows(k: int, n_samples: int) -> np.ndarray:
    """(n_samples, 8): the k-th tau-derivative at the samples in scaled endpoint derivatives."""
    taus = np.linspace(0.0, 1.0, n_samples)
    return np.array([basis_row(7, k, t) for t in taus]) @ hermite_matrix_inverse(4)


def _hermite_reduced(problem: PlanningProblem, n_samples: int, orders: set[int]) -> _Reduced:
    """Order 7: the unknowns are the free node derivatives of the closed form."""
    T = problem.durations_s
    n = T.shape[0]
    mask, values = problem.pin_mask(4), problem.pin_values(4)
    st = problem.cached("hermite-position", mask)
    sw = T[:, None] ** st.exponent_sw
    M = (hermite_cost_matrix(4) * (sw[:, :, None] * sw[:, None, :])).ravel()
    K_ff = np.bincount(st.idx_ff, M[st.sel_ff], st.size_ff).reshape(st.n_free, st.n_free)
    K_fp = np.bincount(st.idx_fp, M[st.sel_fp], st.size_fp).reshape(st.n_free, st.n_fixed)
    x = values.reshape(-1, 3)
    pinned_only = np.zeros_like(x)
    pinned_only[st.fixed] = x[st.fixed]
    s = T[:, None] ** _POW2[4]
    cols = np.broadcast_to(st.endpoints[:, None, :], (n, n_samples, 8))
    free_cols = st.in_free[cols]
    is_free = free_cols >= 0
    row_ids = np.broadcast_to(np.arange(n * n_samples).reshape(n, n_samples, 1), (n, n_samples, 8))
    rows, offsets = {}, {}
    for k in orders:
        # Coefficient of each segment endpoint derivative (real units) in the k-th derivative.
        R = _hermite_sample_rows(k, n_samples)[None, :, :] * (s * T[:, None] ** -float(k))[:, None, :]
        rows[k] = sp.csr_matrix((R[is_free], (row_ids[is_free], free_cols[is_free])), shape=(n * n_samples, st.n_free))
        offsets[k] = np.einsum("nsa,nsad->nsd", R, pinned_only[cols]).reshape(n * n_samples, 3)

    def nodes(W: np.ndarray) -> np.ndarray:
        full = pinned_only.copy()
        full[st.free] = W
        return full

    def coefficients(W: np.ndarray) -> np.ndarray:
        return hermite_matrix_inverse(4) @ (nodes(W)[st.endpoints] * s[:, :, None])

    def cost(W: np.ndarray) -> float:
        return float(segment_costs(T, nodes(W).reshape(n + 1, 4, 3)).sum())

    return _Reduced(2.0 * K_ff, 2.0 * (K_fp @ x[st.fixed]), rows, offsets, coefficients, cost)


def _legendre_reduced(problem: PlanningProblem, n_samples: int, orders: set[int]) -> _Reduced:
    """Any order: null-space coordinates of the equality QP, x = x_p + Z w."""
    from offboard.planner import equality_qps

    pos_qp, _ = equality_qps(problem, problem.durations_s)
    try:
        x_p, Z, Hr = null_space_form(pos_qp)
    except QPError as e:
        raise PlanError(f"waypoints: {e}") from None
    T = problem.durations_s
    n, nv = T.shape[0], pos_qp.degree + 1
    taus = np.linspace(0.0, 1.0, n_samples)
    rows, offsets = {}, {}
    for k in orders:
        local = np.array([basis_row(pos_qp.degree, k, t) for t in taus]) @ pos_qp.basis()
        D = np.zeros((n * n_samples, n * nv))
        for i in range(n):
            D[i * n_samples : (i + 1) * n_samples, i * nv : (i + 1) * nv] = local * T[i] ** -k
        rows[k] = sp.csr_matrix(D @ Z)
        offsets[k] = D @ x_p
    q = 2.0 * (Z.T @ (pos_qp.weights[:, None] * x_p))

    def cost(W: np.ndarray) -> float:
        x = x_p + Z @ W
        return float(np.einsum("im,i,im->", x, pos_qp.weights, x))

    return _Reduced(2.0 * Hr, q, rows, offsets, lambda W: pos_qp.to_coefficients(x_p + Z @ W), cost)


def solve_osqp(problem: PlanningProblem) -> Trajectory:
    """Solve the problem with its inequality limits; see the module docstring."""
    lim = problem.limits
    vehicle = vehicle_of(problem) if lim.thrust else None
    _check_pins_against_limits(problem, vehicle)
    ns = lim.samples_per_segment
    orders = set()
    if lim.velocity_m_s is not None:
        orders.add(1)
    if lim.acceleration_m_s2 is not None or vehicle is not None:
        orders.add(2)
    if lim.position_min_m is not None or lim.position_max_m is not None:
        orders.add(0)
    red = (_hermite_reduced if problem.order == 7 else _legendre_reduced)(problem, ns, orders)

    if red.n == 0:
        # The pins leave no freedom: the only candidate (w empty, so every constrained
        # quantity is its offset) meets the limits or nothing does.
        W, iterations = np.zeros((0, 3)), 0
        if vehicle is None:
            bounds = [_axis_bounds(red, lim, a) for a in range(3)]
        else:
            bounds = [_coupled_constraints(red, lim, vehicle)[1:]]
        if any(np.any(lower > 1e-9) or np.any(upper < -1e-9) for lower, upper in bounds):
            raise InfeasibleError(
                "limits: infeasible: the waypoints fix the trajectory completely and it breaks the limits "
                f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
            )
    elif vehicle is None:
        W, iterations = _solve_per_axis(red, lim, problem)
    else:
        W, iterations = _solve_coupled(red, lim, vehicle, problem)

    coeffs = red.coefficients(W)
    yaw = _yaw(problem)
    traj = Trajectory(problem.times_s, coeffs, yaw, cost=red.cost(W), method="osqp")
    traj.limit_violations = _dense_check(traj, problem, vehicle, problem.durations_s.shape[0] * ns)
    traj.osqp_iterations = iterations
    return traj


def _yaw(problem: PlanningProblem) -> np.ndarray:
    from offboard.planner import equality_qps

    if problem.constant_yaw_coeffs is not None and problem.yaw_order == 3:
        return problem.constant_yaw_coeffs
    _, yaw_qp = equality_qps(problem, problem.durations_s)
    try:
        xy, _ = solve_equality_qp(yaw_qp)
    except QPError as e:
        raise PlanError(f"waypoints: {e}") from None
    return yaw_qp.to_coefficients(xy)[..., 0]


def _per_axis_orders(lim) -> list[int]:
    """Derivative orders with per-axis limits, in the row order of the constraint matrix."""
    orders = []
    if lim.velocity_m_s is not None:
        orders.append(1)
    if lim.acceleration_m_s2 is not None:
        orders.append(2)
    if lim.position_min_m is not None or lim.position_max_m is not None:
        orders.append(0)
    return orders


def _axis_rows(red: _Reduced, lim) -> sp.csr_matrix:
    """Rows of the per-axis limits (velocity, acceleration, position box): the same for every axis."""
    orders = _per_axis_orders(lim)
    if not orders:
        return sp.csr_matrix((0, red.n))
    return sp.vstack([red.rows[k] for k in orders], format="csr")


def _axis_bounds(red: _Reduced, lim, a: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of axis a's per-axis limits on the rows of :func:`_axis_rows`."""
    lo, hi = [], []
    for k in _per_axis_orders(lim):
        if k == 0:
            low = -np.inf if lim.position_min_m is None else lim.position_min_m[a]
            high = np.inf if lim.position_max_m is None else lim.position_max_m[a]
        else:
            bound = (lim.velocity_m_s if k == 1 else lim.acceleration_m_s2)[a]
            low, high = -bound, bound
        lo.append(low - red.offsets[k][:, a])
        hi.append(high - red.offsets[k][:, a])
    if not lo:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(lo), np.concatenate(hi)


def _infeasible(problem: PlanningProblem) -> InfeasibleError:
    return InfeasibleError(
        "limits: infeasible: no trajectory through these waypoints at these times meets the limits "
        f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
    )


def _run(solver: osqp.OSQP, problem: PlanningProblem, P, q, A, lower, upper, w0) -> tuple[np.ndarray, int]:
    """Solve the set-up problem from w0 and finish on its active set (module docstring, 3).

    A loose, short OSQP run usually identifies the active set, and the exact
    refinement certifies the optimum; OSQP's own status does not matter then (on
    thin feasible sets ADMM may creep for thousands of iterations while its
    iterate already has the right active set). Otherwise a tight, long run follows.
    """
    solver.warm_start(x=w0)
    iterations = 0
    passes = ((_LOOSE_EPS, _LOOSE_MAX_ITER), (_TIGHT_EPS, _TIGHT_MAX_ITER))
    for eps, max_iter in passes:
        solver.update_settings(eps_abs=eps, eps_rel=eps, max_iter=max_iter)
        res = solver.solve(raise_error=False)
        iterations += int(res.info.iter)
        status = res.info.status_val
        if status in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            raise _infeasible(problem)
        if np.all(np.isfinite(res.x)):
            w, certified = _refine(P, q, A, lower, upper, res.x, res.y)
            if certified:
                return w, iterations
    if status not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        raise PlanError(f"limits: OSQP did not converge ({res.info.status})")
    return res.x, iterations


def _setup(P: np.ndarray, q: np.ndarray, A: sp.csr_matrix, lower: np.ndarray, upper: np.ndarray) -> osqp.OSQP:
    # algebra named: otherwise each OSQP() probes (imports) the optional CUDA and MKL
    # backends, about 0.1 ms per construction.
    solver = osqp.OSQP(algebra="builtin")
    solver.setup(
        sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), lower, upper,
        verbose=False, eps_abs=_LOOSE_EPS, eps_rel=_LOOSE_EPS, polishing=False, max_iter=_LOOSE_MAX_ITER,
    )
    return solver


def _solve_per_axis(red: _Reduced, lim, problem: PlanningProblem) -> tuple[np.ndarray, int]:
    """Independent axes: one OSQP set-up, three solves with new q and bounds."""
    _, W0, info = dposv(red.P, -red.q)
    if info != 0:
        raise PlanError("waypoints: the cost is not positive definite: too few boundary conditions")
    W = np.empty_like(W0)
    iterations = 0
    solver = None
    A = _axis_rows(red, lim)
    for a in range(3):
        lower, upper = _axis_bounds(red, lim, a)
        q = np.ascontiguousarray(red.q[:, a])  # OSQP's update reads raw memory: no strided views
        if solver is None:
            solver = _setup(red.P, q, A, lower, upper)
        else:
            solver.update(q=q, l=lower, u=upper)
        W[:, a], it = _run(solver, problem, red.P, q, A, lower, upper, np.ascontiguousarray(W0[:, a]))
        iterations += it
    return W, iterations


def _coupled_constraints(red: _Reduced, lim, vehicle: VehicleParams) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """All limits over the stacked unknowns [w_x, w_y, w_z], thrust included (module docstring)."""
    blocks, lo, hi = [], [], []
    A = _axis_rows(red, lim)
    for a in range(3):
        lower, upper = _axis_bounds(red, lim, a)
        if A.shape[0]:
            e = sp.csr_matrix(([1.0], ([0], [a])), shape=(1, 3))
            blocks.append(sp.kron(e, A, format="csr"))
            lo.append(lower)
            hi.append(upper)
    g = vehicle.gravity_m_s2
    D2, off2 = red.rows[2], red.offsets[2]
    zero = sp.csr_matrix(D2.shape)
    blocks.append(sp.hstack([zero, zero, D2], format="csr"))  # r''_z + g >= eps/m
    lo.append(vehicle.thrust_min_n / vehicle.mass_kg - g - off2[:, 2])
    hi.append(np.full(D2.shape[0], np.inf))
    rho = vehicle.thrust_max_n / vehicle.mass_kg * THRUST_FACET_COS
    for nrm in THRUST_FACET_NORMALS:  # n . (r'' + g a3) <= rho cos(gamma)
        blocks.append(sp.hstack([D2 * nrm[0], D2 * nrm[1], D2 * nrm[2]], format="csr"))
        lo.append(np.full(D2.shape[0], -np.inf))
        hi.append(rho - g * nrm[2] - off2 @ nrm)
    return sp.vstack(blocks, format="csr"), np.concatenate(lo), np.concatenate(hi)


def _solve_coupled(red: _Reduced, lim, vehicle: VehicleParams, problem: PlanningProblem) -> tuple[np.ndarray, int]:
    """Thrust couples the axes: one problem in the stacked unknowns [w_x, w_y, w_z]."""
    nz = red.n
    A, lower, upper = _coupled_constraints(red, lim, vehicle)
    P = np.kron(np.eye(3), red.P)
    q = red.q.T.ravel()
    _, w0, info = dposv(P, -q)
    if info != 0:
        raise PlanError("waypoints: the cost is not positive definite: too few boundary conditions")
    solver = _setup(P, q, A, lower, upper)
    w, iterations = _run(solver, problem, P, q, A, lower, upper, w0)
    return w.reshape(3, nz).T, iterations


def _refine(P: np.ndarray, q: np.ndarray, A: sp.csr_matrix, lower: np.ndarray, upper: np.ndarray,
            w: np.ndarray, y: np.ndarray, max_changes: int = 25) -> tuple[np.ndarray, bool]:
    """Exact optimum from OSQP's active set, with a KKT certificate (module docstring, 3).

    Starting from the constraints OSQP found active (non-zero multiplier), solve
    the equality-constrained QP exactly; drop a constraint whose multiplier has
    the wrong sign, add the most violated one, and repeat (a few active-set
    steps: OSQP's guess is nearly right, but it may split one multiplier between
    two neighbouring sample points). Returns (w, True) once every inequality holds
    and every multiplier has the sign of its bound, the KKT conditions of this
    convex QP; otherwise (OSQP's w, False).
    """
    n = w.size
    scale = max(1.0, float(np.abs(y).max())) if y.size else 1.0
    active = {int(i): (1.0 if y[i] > 0 else -1.0) for i in np.flatnonzero(np.abs(y) > 1e-6 * scale)}
    Adense = None
    for _ in range(max_changes):
        idx = np.fromiter(active.keys(), dtype=int, count=len(active))
        side = np.fromiter(active.values(), dtype=float, count=len(active))
        if Adense is None:
            Adense = A.toarray()
        Ad = Adense[idx]
        k = idx.size
        kkt = np.zeros((n + k, n + k))
        kkt[:n, :n] = P
        kkt[:n, n:] = Ad.T
        kkt[n:, :n] = Ad
        rhs = np.concatenate([-q, np.where(side > 0, upper[idx], lower[idx])])
        try:
            sol = np.linalg.solve(kkt, rhs)
        except np.linalg.LinAlgError:
            return w, False
        w_ref, mult = sol[:n], sol[n:]
        # OSQP's convention: a multiplier > 0 presses on the upper bound, < 0 on the lower.
        wrong = mult * side
        if k and wrong.min() < -1e-10 * scale:
            del active[int(idx[int(np.argmin(wrong))])]
            continue
        Aw = Adense @ w_ref
        tol = 1e-9 * max(1.0, float(np.abs(Aw).max())) if Aw.size else 0.0
        over, under = Aw - upper, lower - Aw
        worst = np.maximum(over, under)
        if worst.size == 0 or worst.max() <= tol:
            return w_ref, True
        i = int(np.argmax(worst))
        active[i] = 1.0 if over[i] >= under[i] else -1.0
    return w, False


def vehicle_of(problem: PlanningProblem) -> VehicleParams:
    """The problem's vehicle; a missing or bad vehicle file is a PlanError naming ``vehicle``."""
    try:
        return load_vehicle(problem.vehicle)
    except ConfigError as e:
        raise PlanError(f"vehicle: {e}") from None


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
