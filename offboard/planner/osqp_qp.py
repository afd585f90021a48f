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
   equality QP (:mod:`.qp`), ``x = x_p + Z w``. OSQP gets one row per distinct
   sample: a segment's first sample is the previous segment's last (continuity
   up to jerk), and a row no free unknown enters is a constant, checked directly.
2. Without thrust limits the three axes are independent and share one cost
   matrix and one constraint matrix: one OSQP solver is re-solved per axis with
   new q and bounds, each warm-started at the unconstrained optimum. That solver
   is cached per problem *structure* (pin pattern, order, samples per segment,
   kinds of limits; :class:`_Structure`): a mission replanned with new positions,
   times or bounds updates its numbers in the same sparsity instead of setting
   OSQP up again, and every solve starts from the state a fresh set-up would
   have (same answer and iterations, bit for bit). Thrust couples the axes: then
   one stacked problem, set up each time.
3. **OSQP finds the active set; linear algebra finishes.** OSQP runs to a modest
   tolerance, then the equality-constrained QP on the constraints it found
   active is solved exactly (range-space form on the Cholesky factor of the
   cost, the KKT system by LU if the active rows are dependent), with a few
   active-set steps if OSQP's guess was not quite right. The refined point is accepted only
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
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numba
import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg.lapack import dposv

from offboard.config import ConfigError, VehicleParams, load_vehicle
from offboard.planner.cholesky import factor_lower, solve_factored
from offboard.planner.euler_lagrange import _POW2, HermiteStructure, hermite_cost_matrix, hermite_matrix_inverse
from offboard.planner.polynomial import basis_row, cost_matrix, derivative_factors
from offboard.planner.qp import QPError, null_space_form, solve_equality_qp
from offboard.planner.spec import InfeasibleError, Limits, PlanError, PlanningProblem
from offboard.planner.trajectory import Trajectory

__all__ = ["solve_osqp", "LimitViolation", "THRUST_FACET_NORMALS", "THRUST_FACET_COS", "vehicle_of"]

# The loose pass only has to find the active set (the refinement certifies the optimum).
# Settings chosen on 17 velocity/acceleration-limited tours (problem (d) of issue 2 and
# random ones), by OSQP iterations plus refinement steps: eps 2e-3 with termination
# checked every 5 iterations and rho adapted every 5 (OSQP's defaults: 1e-3, 25, 50) cut
# the iterations by half at the same 2 KKT solves per axis. (Starting rho lower, 0.03,
# saved another 10 % but called the thin feasible problem of the tests infeasible.)
_LOOSE_EPS, _LOOSE_MAX_ITER = 2e-3, 4000
_TIGHT_EPS, _TIGHT_MAX_ITER = 1e-9, 50000
_RHO = 0.1  # OSQP's default initial rho, restored before every problem on a reused solver
# OSQP settings of every solver (the loose pass; the tight one changes eps and max_iter only).
_SETTINGS = dict(
    verbose=False, eps_abs=_LOOSE_EPS, eps_rel=_LOOSE_EPS, max_iter=_LOOSE_MAX_ITER, polishing=False, rho=_RHO,
    check_termination=5, adaptive_rho_interval=5,
)
# The per-axis order-7 problem (unknowns: node derivatives in SI units) converges faster
# without OSQP's Ruiz equilibration (17 tours: 1655 -> 1435 iterations, fewer refinement
# steps, and no rescaling on every matrix update); the null-space (order > 7) and thrust
# problems need it (without: 2x and 60x the iterations).
_HERMITE_SCALING = 0
_OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))  # OSQP treats bounds beyond this as infinite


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

    Cost ``1/2 w^T P w + q_a^T w`` for axis a; the k-th derivative (m/s^k) at the
    sample points is ``rows[k] @ w + offsets[k][:, a]`` (``rows[k]`` dense,
    (n_segments * samples, nz)); ``finish(W)`` turns the (nz, 3) unknowns into the
    trajectory's (n, degree + 1, 3) coefficients and eq. (29) summed over the axes,
    computed in well-conditioned terms (at high order the monomial form of the cost
    loses digits). ``structure`` holds the index arrays and the OSQP solver shared by
    every problem of the same structure. ``per_axis``, if given (order 7), is what the
    per-axis solve needs, built with the rest in one compiled pass: (L, w0, A, lower,
    upper, status) with L P's lower Cholesky factor, w0 (3, nz) the unconstrained optimum
    of every axis, A, lower and upper those of :func:`_axis_rows` and :func:`_axis_bounds`
    on the structure's rows, and status bit 1 if P is not positive definite, bit 2 if a
    constant row is out of its bounds.
    """

    P: np.ndarray
    q: np.ndarray
    rows: dict[int, np.ndarray]
    offsets: dict[int, np.ndarray]
    finish: Callable[[np.ndarray], tuple[np.ndarray, float]]
    structure: "_Structure"
    per_axis: tuple | None = None

    @property
    def n(self) -> int:
        return self.P.shape[0]


class _CSCPattern:
    """A fixed CSC sparsity pattern of an (m, n) matrix, filled from its dense form.

    ``data(dense)`` gives the CSC values of ``dense`` on the pattern, so OSQP can be
    updated with new numbers in the same sparsity (``OSQP.update(Px=..., Ax=...)``).
    """

    def __init__(self, mask: np.ndarray) -> None:
        m, n = mask.shape
        r, c = np.nonzero(mask.T)  # column-major: CSC order (column, then row)
        self.shape = (m, n)
        self.take = c * n + r  # flat index in the C-ordered dense matrix: row c, column r
        self.indices = c.astype(np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))]).astype(np.int64)

    def data(self, dense: np.ndarray) -> np.ndarray:
        return dense.ravel()[self.take]  # one gather (a fancy index is a C-contiguous copy)

    def matrix(self, dense: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((self.data(dense), self.indices, self.indptr), shape=self.shape)


class _Structure:
    """What depends only on a problem's structure, built once per structure key.

    The key is (method, order, pin mask, samples per segment, limit kinds): problems
    that share it (a mission replanned with new positions, times or bounds) share
    these index arrays and one OSQP solver, set up once and then updated with the
    new numbers in the same sparsity. The solver is used under ``lock`` and every
    solve resets its state (rho, warm start of x and y, all data), so nothing of
    one problem leaks into the next.
    """

    def __init__(self, n_unknowns: int, p_mask: np.ndarray, row_mask: np.ndarray, n_blocks: int, hermite=None,
                 keep: np.ndarray | None = None, const: np.ndarray | None = None) -> None:
        self.n = n_unknowns
        self.hermite = hermite
        # Sample rows (of each limited order's block) that OSQP gets (None: all), and rows
        # that are constant (no free unknown), checked directly instead.
        self.keep = keep
        self.const = np.zeros(0, dtype=np.intp) if const is None else const
        self.p = _CSCPattern(np.triu(p_mask))
        self.a = _CSCPattern(np.tile(row_mask if keep is None else row_mask[keep], (n_blocks, 1)))
        self.osqp_settings = {} if hermite is None else {"scaling": _HERMITE_SCALING}
        self.solver: _Solver | None = None
        self.lock = threading.Lock()


class _HermiteIndex:
    """Order 7: index arrays of the sample rows in the free node derivatives (one structure)."""

    def __init__(self, mask: np.ndarray, n_samples: int, orders: tuple[int, ...]) -> None:
        st = HermiteStructure(mask)
        n = mask.shape[0] - 1
        cols = np.broadcast_to(st.endpoints[:, None, :], (n, n_samples, 8))
        free_cols = st.in_free[cols]
        is_free = free_cols >= 0
        row_ids = np.broadcast_to(np.arange(n * n_samples).reshape(n, n_samples, 1), (n, n_samples, 8))
        self.st = st
        self.n_samples = n_samples
        # rows[k] (dense) gets R_k's free entries: rows[k].ravel()[dst] = R_k.ravel()[src].
        self.src = np.flatnonzero(is_free)
        self.dst = row_ids[is_free] * st.n_free + free_cols[is_free]
        self.sample_rows = {k: _hermite_sample_rows(k, n_samples) for k in orders}
        # For the compiled build (:func:`_hermite_kernel`): the orders' sample rows stacked in
        # slots (sorted orders), and each slot's order.
        self.orders = tuple(sorted(orders))
        self.sample_stack = np.stack([self.sample_rows[k] for k in self.orders]) if orders else np.zeros((0, n_samples, 8))
        self.slot_order = np.array(self.orders, dtype=np.int64)
        row_mask = np.zeros((n * n_samples, st.n_free), dtype=bool)
        row_mask.ravel()[self.dst] = True
        self.row_mask = row_mask
        p_mask = np.zeros(st.size_ff, dtype=bool)
        p_mask[st.idx_ff] = True
        self.p_mask = p_mask.reshape(st.n_free, st.n_free)


_STRUCTURES: "OrderedDict[tuple, _Structure]" = OrderedDict()
_STRUCTURES_LOCK = threading.Lock()
_MAX_STRUCTURES = 32


def _structure(key: tuple, build: Callable[[], _Structure]) -> _Structure:
    """The cached :class:`_Structure` of ``key`` (least recently used ones are dropped)."""
    with _STRUCTURES_LOCK:
        found = _STRUCTURES.get(key)
        if found is not None:
            _STRUCTURES.move_to_end(key)
            return found
    built = build()
    with _STRUCTURES_LOCK:
        found = _STRUCTURES.setdefault(key, built)
        _STRUCTURES.move_to_end(key)
        while len(_STRUCTURES) > _MAX_STRUCTURES:
            _STRUCTURES.popitem(last=False)
    return found


def clear_structure_cache() -> None:
    """Forget every cached structure and OSQP solver (tests; memory)."""
    with _STRUCTURES_LOCK:
        _STRUCTURES.clear()


@lru_cache(maxsize=64)
def _hermite_sample_rows(k: int, n_samples: int) -> np.ndarray:
    """(n_samples, 8): the k-th tau-derivative at the samples in scaled endpoint derivatives."""
    taus = np.linspace(0.0, 1.0, n_samples)
    return np.array([basis_row(7, k, t) for t in taus]) @ hermite_matrix_inverse(4)


def _hermite_reduced(problem: PlanningProblem, n_samples: int, orders: set[int], lt: np.ndarray | None = None) -> _Reduced:
    """Order 7: the unknowns are the free node derivatives of the closed form.

    ``lt`` is :func:`_limit_table` of the problem's limits (built here if not given).
    """
    mask = problem.pin_mask(4)
    lim = problem.limits
    per_axis_orders = tuple(_per_axis_orders(lim))
    key = ("hermite", mask.shape, mask.tobytes(), n_samples, tuple(sorted(orders)), per_axis_orders)

    def build() -> _Structure:
        h = _HermiteIndex(mask, n_samples, tuple(sorted(orders)))
        # The first sample of segment i > 0 is the last of segment i - 1 (same time, and the
        # node derivatives up to jerk are shared unknowns): one row, not two. A row with no
        # free unknown (a pinned end, a fully pinned segment) is a constant: not for OSQP.
        repeat = np.zeros((h.row_mask.shape[0] // n_samples, n_samples), dtype=bool)
        repeat[1:, 0] = True
        repeat = repeat.ravel()
        const = ~h.row_mask.any(axis=1)
        st = _Structure(h.st.n_free, h.p_mask, h.row_mask, len(per_axis_orders), hermite=h,
                        keep=np.flatnonzero(~repeat & ~const), const=np.flatnonzero(~repeat & const))
        h.axis_slots = np.array([h.orders.index(k) for k in per_axis_orders], dtype=np.int64)
        return st

    structure = _structure(key, build)
    h = structure.hermite
    st = h.st
    T = problem.durations_s
    n, nz = T.shape[0], st.n_free
    if lt is None:
        lt = _limit_table(lim)
    n_rows, m = n * n_samples, h.axis_slots.size * structure.keep.size
    P, qT, L, w0 = np.empty((nz, nz)), np.empty((3, nz)), np.empty((nz, nz)), np.empty((3, nz))
    rows_all, offsets_all = np.empty((len(h.orders), n_rows, nz)), np.empty((len(h.orders), n_rows, 3))
    A, lower, upper = np.empty((m, nz)), np.empty((3, m)), np.empty((3, m))
    pins = problem.position_pins
    status = _hermite_kernel(_c64(T), pins, st.in_free, st.kernel_matrices, h.sample_stack, h.slot_order, h.axis_slots,
                             structure.keep, structure.const, lt, _OSQP_INFTY, P, qT, rows_all, offsets_all, L, w0,
                             A, lower, upper)
    rows = {k: rows_all[i] for i, k in enumerate(h.orders)}
    offsets = {k: offsets_all[i] for i, k in enumerate(h.orders)}

    def finish(W: np.ndarray) -> tuple[np.ndarray, float]:
        coeffs = np.empty((n, 8, 3))
        cost = _hermite_finish(_c64(T), pins, st.in_free, st.kernel_matrices, _Q_HI, _c64(W), coeffs)
        return coeffs, cost

    return _Reduced(P, qT.T, rows, offsets, finish, structure, (L, w0, A, lower, upper, status))


_Q_HI = np.array(cost_matrix(7, 4)[4:, 4:], order="C")  # C-contiguous, writable: a kernel argument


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
    nz = Z.shape[1]
    lim = problem.limits
    mask = problem.pin_mask(5)
    key = ("legendre", problem.order, mask.shape, mask.tobytes(), n_samples, tuple(sorted(orders)), tuple(_per_axis_orders(lim)))
    def build() -> _Structure:
        # The null-space rows are dense: the patterns are full. A segment's first sample is
        # the last of the one before (continuity up to jerk holds for every w): one row, not
        # two (both active would make the refinement's KKT system singular).
        repeat = np.zeros((n, n_samples), dtype=bool)
        repeat[1:, 0] = True
        return _Structure(nz, np.ones((nz, nz), bool), np.ones((n * n_samples, nz), bool), len(_per_axis_orders(lim)),
                          keep=np.flatnonzero(~repeat.ravel()))

    structure = _structure(key, build)
    taus = np.linspace(0.0, 1.0, n_samples)
    rows, offsets = {}, {}
    for k in orders:
        local = np.array([basis_row(pos_qp.degree, k, t) for t in taus]) @ pos_qp.basis()
        D = np.zeros((n * n_samples, n * nv))
        for i in range(n):
            D[i * n_samples : (i + 1) * n_samples, i * nv : (i + 1) * nv] = local * T[i] ** -k
        rows[k] = D @ Z
        offsets[k] = D @ x_p
    q = 2.0 * (Z.T @ (pos_qp.weights[:, None] * x_p))

    def finish(W: np.ndarray) -> tuple[np.ndarray, float]:
        x = x_p + Z @ W
        return pos_qp.to_coefficients(x), float(np.einsum("im,i,im->", x, pos_qp.weights, x))

    return _Reduced(2.0 * Hr, q, rows, offsets, finish, structure)


def solve_osqp(problem: PlanningProblem) -> Trajectory:
    """Solve the problem with its inequality limits; see the module docstring."""
    lim = problem.limits
    vehicle = vehicle_of(problem) if lim.thrust else None
    lt = _limit_table(lim)
    _check_pins_against_limits(problem, vehicle, lt)
    ns = lim.samples_per_segment
    orders = set()
    if lim.velocity_m_s is not None:
        orders.add(1)
    if lim.acceleration_m_s2 is not None or vehicle is not None:
        orders.add(2)
    if lim.position_min_m is not None or lim.position_max_m is not None:
        orders.add(0)
    if problem.order == 7:
        red = _hermite_reduced(problem, ns, orders, lt)
    else:
        red = _legendre_reduced(problem, ns, orders)

    if red.n == 0:
        # The pins leave no freedom: the only candidate (w empty, so every constrained
        # quantity is its offset) meets the limits or nothing does.
        W, iterations = np.zeros((0, 3)), 0
        if vehicle is None:
            lo, hi = _axis_bounds(red, lim)
        else:
            _, lo, hi = _coupled_constraints(red, lim, vehicle)
        if np.any(lo > 1e-9) or np.any(hi < -1e-9):
            raise InfeasibleError(
                "limits: infeasible: the waypoints fix the trajectory completely and it breaks the limits "
                f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
            )
    elif vehicle is None:
        W, iterations = _solve_per_axis(red, lim, problem)
    else:
        W, iterations = _solve_coupled(red, lim, vehicle, problem)

    coeffs, cost = red.finish(W)
    yaw = _yaw(problem)
    traj = Trajectory(problem.times_s, coeffs, yaw, cost=cost, method="osqp")
    traj.limit_violations = _dense_check(problem.times_s, coeffs, problem, vehicle, problem.durations_s.shape[0] * ns, lt)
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


def _axis_rows(red: _Reduced, lim, rows: np.ndarray | None = None) -> np.ndarray:
    """Dense rows of the per-axis limits (velocity, acceleration, position box): the same for every axis.

    One block per limited order; ``rows``: only these sample rows of each block.
    """
    orders = _per_axis_orders(lim)
    if not orders:
        return np.zeros((0, red.n))
    blocks = [red.rows[k] if rows is None else red.rows[k][rows] for k in orders]
    return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)


def _axis_bounds(red: _Reduced, lim, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper), each (3, m) C-contiguous: axis a's bounds on the rows of :func:`_axis_rows`."""
    lo, hi = [], []
    for k in _per_axis_orders(lim):
        if k == 0:
            low = np.full(3, -np.inf) if lim.position_min_m is None else lim.position_min_m
            high = np.full(3, np.inf) if lim.position_max_m is None else lim.position_max_m
        else:
            high = lim.velocity_m_s if k == 1 else lim.acceleration_m_s2
            low = -high
        # (3, rows): the transposed offsets, one contiguous row per axis (OSQP's update reads
        # raw memory: no strided views).
        off = np.ascontiguousarray((red.offsets[k] if rows is None else red.offsets[k][rows]).T)
        lo.append(low[:, None] - off)
        hi.append(high[:, None] - off)
    if not lo:
        return np.zeros((3, 0)), np.zeros((3, 0))
    lower, upper = (lo[0], hi[0]) if len(lo) == 1 else (np.concatenate(lo, axis=1), np.concatenate(hi, axis=1))
    if (lim.position_min_m is None) != (lim.position_max_m is None):
        # An open side of the box is infinite: OSQP's infinity, as its wrapper would clip
        # (the solver is updated directly).
        np.clip(lower, -_OSQP_INFTY, _OSQP_INFTY, out=lower)
        np.clip(upper, -_OSQP_INFTY, _OSQP_INFTY, out=upper)
    return lower, upper


def _infeasible(problem: PlanningProblem) -> InfeasibleError:
    return InfeasibleError(
        "limits: infeasible: no trajectory through these waypoints at these times meets the limits "
        f"({_describe_limits(problem)}); loosen them or lengthen the segment times"
    )


class _Solver:
    """One OSQP solver and the few calls the planner makes on it, on OSQP's hot path.

    The ``osqp.OSQP`` wrapper adds per call what this planner does not use: each
    ``solve()`` builds an info namespace and copies the solution four times, each
    ``update()`` looks up a constant twice and keeps data for derivatives, each
    ``update_settings()`` walks every settings field: about 30 us per solve, 10 per
    update. The extension object under it (``OSQP._solver``, osqp 1.x) is called
    directly when present; otherwise the public methods are used.
    """

    def __init__(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lower: np.ndarray, upper: np.ndarray,
                 **settings) -> None:
        # algebra named: otherwise each OSQP() probes (imports) the optional CUDA and MKL
        # backends, about 0.1 ms per construction.
        self.osqp = osqp.OSQP(algebra="builtin")
        self.osqp.setup(P, q, A, lower, upper, **{**_SETTINGS, **settings})
        self._raw = getattr(self.osqp, "_solver", None)

    def update_matrices(self, Px: np.ndarray, Ax: np.ndarray) -> None:
        """New values of P (upper triangle) and A in the set-up sparsity (CSC order)."""
        Px, Ax = np.ascontiguousarray(Px, dtype=np.float64), np.ascontiguousarray(Ax, dtype=np.float64)
        if self._raw is None:
            self.osqp.update(Px=Px, Ax=Ax)
        else:
            self._raw.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)

    def update_vectors(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """New q and bounds: C-contiguous float64 (OSQP reads raw memory), bounds within +-OSQP_INFTY."""
        # A strided view would be read as if contiguous (wrong numbers, no error): make sure.
        q, lower, upper = (np.ascontiguousarray(v, dtype=np.float64) for v in (q, lower, upper))
        if self._raw is None:
            self.osqp.update(q=q, l=lower, u=upper)
        else:
            self._raw.update_data_vec(q=q, l=lower, u=upper)

    def reset_rho(self) -> None:
        """Back to the initial rho (ADMM adapts it during a solve)."""
        if self._raw is None:
            self.osqp.update_settings(rho=_RHO)
        else:
            self._raw.update_rho(_RHO)

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        self.osqp.warm_start(x=x, y=y)

    def solve(self, tight: bool = False):
        """(x, y, iterations, status value, status text); ``tight``: this solve at the tight tolerance."""
        if tight:
            self.osqp.update_settings(eps_abs=_TIGHT_EPS, eps_rel=_TIGHT_EPS, max_iter=_TIGHT_MAX_ITER)
        try:
            if self._raw is None:
                res = self.osqp.solve(raise_error=False)
                info, x, y = res.info, res.x, res.y
            else:
                self._raw.solve()
                info, sol = self._raw.info, self._raw.solution
                x, y = sol.x, sol.y
        finally:
            if tight:
                self.osqp.update_settings(eps_abs=_LOOSE_EPS, eps_rel=_LOOSE_EPS, max_iter=_LOOSE_MAX_ITER)
        return x, y, int(info.iter), int(info.status_val), info.status


def _run(solver: _Solver, problem: PlanningProblem, P, L, q, A, lower, upper, w0) -> tuple[np.ndarray, int]:
    """Solve the set-up problem from (w0, y = 0) and finish on its active set (module docstring, 3).

    ``w0`` is the unconstrained optimum ``-P^-1 q`` and ``L`` the lower Cholesky factor
    of P (C-ordered; only its lower triangle is read), both reused by the refinement.
    A loose, short OSQP run usually identifies the active set, and the exact
    refinement certifies the optimum; OSQP's own status does not matter then (on
    thin feasible sets ADMM may creep for thousands of iterations while its
    iterate already has the right active set). Otherwise a tight, long run follows,
    continuing from OSQP's iterate. ``A`` is dense here (the refinement's KKT
    system is small and dense).
    """
    solver.warm_start(w0, np.zeros(A.shape[0]))
    iterations = 0
    for tight in (False, True):
        x, y, it, status, status_text = solver.solve(tight)
        iterations += it
        if status in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            raise _infeasible(problem)
        if np.all(np.isfinite(x)):
            w, certified = _refine(P, L, q, w0, A, lower, upper, x, y)
            if certified:
                return w, iterations
    if status not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        raise PlanError(f"limits: OSQP did not converge ({status_text})")
    return x, iterations


def _solve_per_axis(red: _Reduced, lim, problem: PlanningProblem) -> tuple[np.ndarray, int]:
    """Independent axes: one OSQP solver (cached per structure), three solves with new q and bounds."""
    st = red.structure
    if red.per_axis is not None:  # order 7: built with the reduced problem
        L, w0, A, lower, upper, status = red.per_axis
        if status & 1:
            raise PlanError("waypoints: the cost is not positive definite: too few boundary conditions")
        if status & 2:
            raise _infeasible(problem)  # a constant row (no free unknown) out of its bounds
    else:
        chol, W0, info = dposv(red.P, -red.q)
        if info != 0:
            raise PlanError("waypoints: the cost is not positive definite: too few boundary conditions")
        L, w0 = chol.T, np.ascontiguousarray(W0.T)  # C-ordered lower factor; (3, nz), a row per axis
        if st.const.size:
            c_lower, c_upper = _axis_bounds(red, lim, st.const)
            if np.any(c_lower > 1e-9) or np.any(c_upper < -1e-9):
                raise _infeasible(problem)  # a constant row (no free unknown) out of its bounds
        A = _axis_rows(red, lim, st.keep)
        lower, upper = _axis_bounds(red, lim, st.keep)
    W = np.empty((red.n, 3))
    iterations = 0
    if A.shape != st.a.shape:
        # Not the structure's size (a null space of unexpected rank): a one-off solver.
        st = _Structure(red.n, np.ones((red.n, red.n), bool), np.ones((A.shape[0], red.n), bool), 1)
    q = np.ascontiguousarray(red.q.T)  # (3, nz), one contiguous row per axis for OSQP's update
    with st.lock:
        solver = st.solver
        fresh = solver is None
        try:
            if fresh:
                solver = _Solver(st.p.matrix(red.P), q[0], st.a.matrix(A), lower[0], upper[0], **st.osqp_settings)
            else:
                # Same sparsity, new numbers, in the state a fresh set-up would have: a scaling
                # OSQP recomputes its scaling from P, A and the current q on a matrix update, so
                # q goes first (else the last problem's q would set it); rho back to its
                # initial value (ADMM adapts it during a solve).
                if st.osqp_settings.get("scaling", 1):
                    solver.update_vectors(q[0], lower[0], upper[0])
                solver.update_matrices(st.p.data(red.P), st.a.data(A))
                solver.reset_rho()
            for a in range(3):
                if a or not fresh:
                    solver.update_vectors(q[a], lower[a], upper[a])
                W[:, a], it = _run(solver, problem, red.P, L, q[a], A, lower[a], upper[a], w0[a])
                iterations += it
        except BaseException:
            st.solver = None  # a solver left mid-way by an error is not reused
            raise
        st.solver = solver
    return W, iterations


def _coupled_constraints(red: _Reduced, lim, vehicle: VehicleParams) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """All limits over the stacked unknowns [w_x, w_y, w_z], thrust included (module docstring)."""
    blocks, lo, hi = [], [], []
    A = sp.csr_matrix(_axis_rows(red, lim))
    lower, upper = _axis_bounds(red, lim)
    for a in range(3):
        if A.shape[0]:
            e = sp.csr_matrix(([1.0], ([0], [a])), shape=(1, 3))
            blocks.append(sp.kron(e, A, format="csr"))
            lo.append(lower[a])
            hi.append(upper[a])
    g = vehicle.gravity_m_s2
    D2, off2 = sp.csr_matrix(red.rows[2]), red.offsets[2]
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
    """Thrust couples the axes: one problem in the stacked unknowns [w_x, w_y, w_z] (own solver)."""
    nz = red.n
    A, lower, upper = _coupled_constraints(red, lim, vehicle)
    P = np.kron(np.eye(3), red.P)
    q = red.q.T.ravel()
    chol, w0, info = dposv(P, -q)
    if info != 0:
        raise PlanError("waypoints: the cost is not positive definite: too few boundary conditions")
    solver = _Solver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), lower, upper)
    w, iterations = _run(solver, problem, P, chol.T, q, A.toarray(), lower, upper, w0)
    return w.reshape(3, nz).T, iterations


def _refine(P: np.ndarray, L: np.ndarray, q: np.ndarray, w_unc: np.ndarray, A: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, w: np.ndarray, y: np.ndarray, max_changes: int = 25) -> tuple[np.ndarray, bool]:
    """Exact optimum from OSQP's active set, with a KKT certificate (module docstring, 3).

    Starting from the constraints OSQP found active (non-zero multiplier), solve
    the equality-constrained QP exactly; drop a constraint whose multiplier has
    the wrong sign, add the most violated one, and repeat (a few active-set
    steps: OSQP's guess is nearly right, but it may split one multiplier between
    two neighbouring sample points). Returns (w, True) once every inequality holds
    and every multiplier has the sign of its bound, the KKT conditions of this
    convex QP; otherwise (OSQP's w, False). ``A`` is the dense (m, n) constraint
    matrix, ``w_unc = -P^-1 q`` and ``L`` P's lower Cholesky factor, C-ordered (the
    transpose of LAPACK dposv's upper one; only the lower triangle is read). The active
    rows are taken in index order, so the result depends only on the final active
    set, not on the path to it. The loop is :func:`_refine_kernel` (compiled).
    """
    out = np.empty(w_unc.shape[0])
    if _refine_kernel(L, P, q, w_unc, A, lower, upper, y, max_changes, out):
        return out, True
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


def _limit_table(lim) -> np.ndarray:
    """(2, 3, 3) [lower, upper] bound of derivative k (0 position, 1 velocity, 2 acceleration)
    of every axis, +-inf where there is none (velocity and acceleration: -+ their bound)."""
    lt = np.empty((2, 3, 3))
    lt[0], lt[1] = -np.inf, np.inf
    if lim.position_min_m is not None:
        lt[0, 0] = lim.position_min_m
    if lim.position_max_m is not None:
        lt[1, 0] = lim.position_max_m
    for k, bound in ((1, lim.velocity_m_s), (2, lim.acceleration_m_s2)):
        if bound is not None:
            lt[1, k] = bound
            np.negative(bound, out=lt[0, k])
    return lt


def _check_pins_against_limits(problem: PlanningProblem, vehicle, lt: np.ndarray | None = None) -> None:
    """A pinned value outside its own bound makes the problem infeasible: say which.

    ``lt``: :func:`_limit_table` of the problem's limits (built here if not given).
    """
    lim = problem.limits
    if not _any_pin_beyond_limits(problem, vehicle, lt):
        return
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


def _any_pin_beyond_limits(problem: PlanningProblem, vehicle, lt: np.ndarray | None = None) -> bool:
    """The test of :func:`_check_pins_against_limits`' conditions (which then names the first),
    compiled (:func:`_pins_kernel`)."""
    if lt is None:
        lt = _limit_table(problem.limits)
    if vehicle is None:
        return bool(_pins_kernel(problem.pin_mask(5), problem.position_pins, lt, 0.0, 0.0, -np.inf, np.inf))
    return bool(_pins_kernel(problem.pin_mask(5), problem.position_pins, lt, vehicle.mass_kg, vehicle.gravity_m_s2,
                             vehicle.thrust_min_n, vehicle.thrust_max_n))


def _grid_derivatives(times_s: np.ndarray, coeffs: np.ndarray, t: np.ndarray, orders) -> dict[int, np.ndarray]:
    """{k: (N, 3) k-th time derivative of position (k <= 2) at the sorted times t}, m/s^k, as
    the dense check evaluates them (:func:`_grid_kernel`, which returns them on request).

    The same polynomials as ``Trajectory.position_derivative`` (segment i on
    [t_i, t_i+1), the last one closed, tau = (t - t_i) / T_i).
    """
    t = _c64(t)
    values = np.empty((t.size, 9))
    lt = _limit_table(Limits())
    _grid_kernel(_c64(times_s), _c64(coeffs), t, t.size, lt, -np.inf, np.inf, 0.0, 0.0, 0.0,
                 np.empty((2, 10), dtype=np.int64), np.empty((2, 10, 2)), values)
    return {k: values[:, 3 * k : 3 * k + 3] for k in orders}


# Quantities of the dense check (:func:`_grid_kernel`): |r'_a|, |r''_a|, r_a, u1.
_NAMES = tuple([f"|velocity {a}| m/s" for a in "xyz"] + [f"|acceleration {a}| m/s^2" for a in "xyz"]
               + [f"position {a} m" for a in "xyz"] + ["thrust N"])
_NO_VALUES = np.empty((0, 9))
_NO_TIMES = np.empty(0)


def _c64(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous, writable float64 array (a copy only if it is not one): the one
    array type the compiled kernels are specialized on."""
    if a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


def _dense_check(times_s: np.ndarray, coeffs: np.ndarray, problem: PlanningProblem, vehicle, n_samples: int,
                 lt: np.ndarray | None = None) -> tuple[LimitViolation, ...]:
    """Check every limit on a grid 10x denser than the sample points; first violation of each.

    The grid is ``np.linspace(times_s[0], times_s[-1], 10 n_samples + 1)``. Reported in the
    order velocity x, y, z; acceleration x, y, z; position x (max, then min), y, z; thrust
    (max, then min), each at the first grid point beyond its bound by more than 1e-6.
    Evaluation and search are one compiled pass (:func:`_grid_kernel`). ``lt``:
    :func:`_limit_table` of the problem's limits (built here if not given).
    """
    lim = problem.limits
    if (vehicle is None and lim.velocity_m_s is None and lim.acceleration_m_s2 is None
            and lim.position_min_m is None and lim.position_max_m is None):
        return ()
    if lt is None:
        lt = _limit_table(lim)
    if vehicle is None:
        mass = g = 0.0
        u_min, u_max = -np.inf, np.inf
    else:
        mass, g, u_min, u_max = vehicle.mass_kg, vehicle.gravity_m_s2, vehicle.thrust_min_n, vehicle.thrust_max_n
    first, found = np.empty((2, 10), dtype=np.int64), np.empty((2, 10, 2))
    if not _grid_kernel(_c64(times_s), _c64(coeffs), _NO_TIMES, 10 * n_samples + 1, lt, u_min, u_max, mass, g, 1e-6,
                        first, found, _NO_VALUES):
        return ()  # the usual case
    out = []
    for j in range(10):
        for side in (1, 0):  # the upper bound first (position, thrust: max, then min)
            if first[side, j] >= 0:
                if j == 9:
                    bound = u_max if side else u_min
                else:  # |velocity|, |acceleration|: upper bounds only; position: either
                    bound = lt[side, (1, 2, 0)[j // 3], j % 3]
                out.append(LimitViolation(float(found[side, j, 1]), _NAMES[j], float(found[side, j, 0]), float(bound)))
    return tuple(out)

# --- compiled kernels (numba) -------------------------------------------------------------
# The refinement and the dense-grid check are loops over a few dozen numbers, where numpy's
# overhead per call (0.5-1.4 us here) was most of the time. Every kernel gets C-contiguous,
# writable float64 / int64 arrays (one compiled specialization each) and fills outputs its
# caller allocated (numba boxes returned arrays slowly).


@numba.njit(cache=True, nogil=True)
def _refine_kernel(L, P, q, w_unc, A, lower, upper, y, max_changes, w_out):  # pragma: no cover (compiled)
    """The active-set loop of :func:`_refine`: 1 with the certified optimum in ``w_out``, else 0.

    ``L`` is P's lower Cholesky factor (only its lower triangle is read). The active set
    starts from OSQP's multipliers ``y``: row i is active where ``|y_i| > 1e-6 scale``
    (``scale = max(1, max |y|)``), on its upper bound if ``y_i > 0``. Each step solves the
    equality-constrained QP on the active rows (in index order) by :func:`_equality_step`;
    then, the first of the most wrong-signed multipliers below ``-1e-10 scale`` is dropped,
    or else, unless every row holds to ``1e-9`` (absolute, or relative to ``max |A w|``), the
    first most violated row is added on its violated side. Compiled: the steps are small
    dense solves and scans, each a few numpy/LAPACK calls of mostly per-call overhead.
    """
    n = w_unc.shape[0]
    m = A.shape[0]
    scale = 1.0
    if m > 0:
        ymax, nan = 0.0, False
        for i in range(m):
            v = abs(y[i])
            if v != v:
                nan = True
            elif v > ymax:
                ymax = v
        if not nan and ymax > 1.0:  # max(1, max |y|); numpy's max of a NaN is NaN, and max(1.0, nan) 1.0
            scale = ymax
    side = np.zeros(m, dtype=np.int64)  # 0 inactive, +1 on the upper bound, -1 on the lower
    for i in range(m):
        if abs(y[i]) > 1e-6 * scale:
            side[i] = 1 if y[i] > 0 else -1
    rows = np.empty(m, dtype=np.int64)
    lam = np.empty(m)
    for _ in range(max_changes):
        k = np.int64(0)  # not Literal[int](0): numba would compile _equality_step a second time for it
        for i in range(m):
            if side[i] != 0:
                rows[k] = i
                k += 1
        if not _equality_step(L, P, q, w_unc, A, lower, upper, side, rows, k, w_out, lam):
            return 0
        # OSQP's convention: a multiplier > 0 presses on the upper bound, < 0 on the lower.
        if k > 0:
            worst, j, nan = np.inf, -1, False
            for r in range(k):
                v = lam[r] * side[rows[r]]
                if v != v:
                    nan = True  # numpy's min would be NaN: no drop
                    break
                if v < worst:
                    worst, j = v, r
            if not nan and worst < -1e-10 * scale:
                side[rows[j]] = 0
                continue
        if m == 0:
            return 1
        # The most violated row (np.argmax semantics: the first NaN, else the first maximum).
        best, ib, best_over, best_under, nan = -np.inf, 0, 0.0, 0.0, False
        aw_max, aw_nan = 0.0, False
        for i in range(m):
            acc = 0.0
            for c in range(n):
                acc += A[i, c] * w_out[c]
            a = abs(acc)
            if a != a:
                aw_nan = True
            elif a > aw_max:
                aw_max = a
            over, under = acc - upper[i], lower[i] - acc
            v = np.nan if (over != over or under != under) else max(over, under)
            if nan:
                continue
            if v != v:
                best, ib, best_over, best_under, nan = v, i, over, under, True
            elif v > best or i == 0:
                best, ib, best_over, best_under = v, i, over, under
        # Holds to 1e-9 relative to the largest |A w| (NaN compares false: not certified).
        if best <= 1e-9 or (not aw_nan and best <= 1e-9 * aw_max):
            return 1
        side[ib] = 1 if best_over >= best_under else -1
    return 0


@numba.njit(cache=True, nogil=True)
def _equality_step(L, P, q, w_unc, A, lower, upper, side, rows, k, w, lam):  # pragma: no cover (compiled)
    """(w, lam[:k]) of min 1/2 w^T P w + q^T w s.t. A[rows[:k]] w = their active bounds; False if singular.

    Range-space form on P = L L^T: with B = L^-1 As^T (n x k), the multipliers solve
    ``(B^T B) lam = As w_unc - b`` (k x k, positive definite for independent rows; Cholesky)
    and ``w = w_unc - L^-T (B lam)``. If that Cholesky meets a pivot that is not positive
    (dependent active rows: two thrust facets at one sample), the KKT system
    ``[[P, As^T], [As, 0]] [w; lam] = [-q; b]`` is solved by LU with partial pivoting
    instead; an exactly zero pivot there is singular (False).
    """
    n = w_unc.shape[0]
    if k == 0:
        for i in range(n):
            w[i] = w_unc[i]
        return True
    Bt = np.empty((k, n))  # row r: L^-1 a_r (forward substitution)
    rhs = np.empty(k)
    for r in range(k):
        i_r = rows[r]
        acc_b = 0.0
        for i in range(n):
            acc = A[i_r, i]
            acc_b += acc * w_unc[i]
            for j in range(i):
                acc -= L[i, j] * Bt[r, j]
            Bt[r, i] = acc / L[i, i]
        rhs[r] = acc_b - (upper[i_r] if side[i_r] > 0 else lower[i_r])
    S = np.empty((k, k))  # B^T B, lower triangle, factorized in place
    for r in range(k):
        for c in range(r + 1):
            acc = 0.0
            for j in range(n):
                acc += Bt[r, j] * Bt[c, j]
            S[r, c] = acc
    ok = factor_lower(S)
    if ok:
        for i in range(k):  # S S^T lam = rhs
            lam[i] = rhs[i]
        solve_factored(S, lam[:k])
        u = np.zeros(n)  # B lam, then L^T z = u (column-oriented, row access to L)
        for r in range(k):
            for j in range(n):
                u[j] += Bt[r, j] * lam[r]
        for i in range(n - 1, -1, -1):
            z = u[i] / L[i, i]
            u[i] = z
            for j in range(i):
                u[j] -= L[i, j] * z
        for i in range(n):
            w[i] = w_unc[i] - u[i]
        return True
    # Dependent active rows: the (n + k) KKT system by Gaussian elimination, partial pivoting.
    N = n + k
    K = np.zeros((N, N))
    x = np.empty(N)
    for i in range(n):
        for j in range(n):
            K[i, j] = P[i, j]
        x[i] = -q[i]
    for r in range(k):
        i_r = rows[r]
        for j in range(n):
            K[j, n + r] = A[i_r, j]
            K[n + r, j] = A[i_r, j]
        x[n + r] = upper[i_r] if side[i_r] > 0 else lower[i_r]
    for c in range(N):
        p, big = c, abs(K[c, c])
        for i in range(c + 1, N):
            if abs(K[i, c]) > big:
                p, big = i, abs(K[i, c])
        if K[p, c] == 0.0:
            return False
        if p != c:
            for j in range(c, N):
                K[c, j], K[p, j] = K[p, j], K[c, j]
            x[c], x[p] = x[p], x[c]
        piv = K[c, c]
        for i in range(c + 1, N):
            f = K[i, c] / piv
            if f != 0.0:
                for j in range(c + 1, N):
                    K[i, j] -= f * K[c, j]
                x[i] -= f * x[c]
    for i in range(N - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, N):
            acc -= K[i, j] * x[j]
        x[i] = acc / K[i, i]
    for i in range(n):
        w[i] = x[i]
    for r in range(k):
        lam[r] = x[n + r]
    return True


@numba.njit(cache=True, nogil=True)
def _grid_kernel(breaks, coeffs, t_in, n_grid, lt, u_min, u_max, mass, g, tol, first, found, values):  # pragma: no cover (compiled)
    """The dense-grid check in one pass: evaluate and find the first violation of every bound.

    The points are ``t_in`` if it is not empty, else numpy's ``linspace(breaks[0],
    breaks[-1], n_grid)`` (the same numbers: ``i * step + start``, the last one the end);
    segment i holds ``[t_i, t_i+1)``, the last one closed. Quantity j is |r'_a| (j = a),
    |r''_a| (3 + a), r_a (6 + a) or ``u1 = mass |r'' + g a3|`` (9), from the monomial
    coefficients ``coeffs`` (n, d + 1, 3) by Horner's rule; its bounds are ``lt`` (2, 3, 3)
    of :func:`_limit_table` (|r'_a|, |r''_a|: the upper ones) and [u_min, u_max].
    ``first[s, j]`` gets the first point beyond bound s (0 lower, 1 upper) of quantity j
    by more than ``tol`` (-1: none), ``found[s, j]`` the quantity and the time there;
    returns how many bounds are exceeded. Only the orders some finite bound needs are
    evaluated, unless ``values`` (N, 9) is given: then every r^(k)_a (k <= 2) goes to its
    column 3 k + a. Compiled: numpy took a call per segment and order and a pass per bound.
    """
    n, d1 = coeffs.shape[0], coeffs.shape[1]
    # The finite bounds, as checks (quantity, side, bound +- tol), in the order of the quantities.
    check_q = np.empty(20, dtype=np.int64)
    check_s = np.empty(20, dtype=np.int64)
    check_b = np.empty(20)
    n_checks = 0
    for j in range(10):
        if j == 9:
            lo_b, hi_b = u_min, u_max
        elif j < 6:
            lo_b, hi_b = -np.inf, lt[1, 1 + j // 3, j % 3]
        else:
            lo_b, hi_b = lt[0, 0, j - 6], lt[1, 0, j - 6]
        if hi_b < np.inf:
            check_q[n_checks], check_s[n_checks], check_b[n_checks] = j, 1, hi_b + tol
            n_checks += 1
        if lo_b > -np.inf:
            check_q[n_checks], check_s[n_checks], check_b[n_checks] = j, 0, lo_b - tol
            n_checks += 1
    every = values.shape[0] > 0
    need = np.zeros(3, dtype=np.bool_)
    thrust = False
    for c in range(n_checks):
        j = check_q[c]
        need[1 if j < 3 else (0 if 6 <= j < 9 else 2)] = True
        thrust = thrust or j == 9
    if every:
        need[:] = True
    for s in range(2):
        for j in range(10):
            first[s, j] = -1
            found[s, j, 0] = found[s, j, 1] = 0.0
    explicit = t_in.shape[0] > 0
    n_pts = t_in.shape[0] if explicit else n_grid
    start, stop = breaks[0], breaks[n]
    step = (stop - start) / (n_pts - 1) if n_pts > 1 else 0.0
    D = np.zeros((3, d1, 3))  # the segment's coefficients of tau^j in r^(k) (real time)
    d = np.zeros(9)  # r^(k)_a at the point, column 3 k + a
    n_found = 0
    p = 0
    for i in range(n):
        # The points of segment i: from p while before the next break (the last segment: all).
        end = p
        if i == n - 1:
            end = n_pts
        else:
            while end < n_pts and _grid_point(t_in, explicit, end, n_pts, start, step, stop) < breaks[i + 1]:
                end += 1
        if end == p:
            continue
        T = breaks[i + 1] - breaks[i]
        for k in range(3):
            if need[k]:
                scale = T ** -float(k)
                for j in range(d1 - k):
                    f = 1.0
                    for m in range(j + 1, j + k + 1):
                        f *= m  # (j + k)! / j!
                    for a in range(3):
                        D[k, j, a] = coeffs[i, j + k, a] * f * scale
        for p in range(p, end):
            x = _grid_point(t_in, explicit, p, n_pts, start, step, stop)
            tau = (x - breaks[i]) / T
            for k in range(3):
                if need[k]:  # Horner's rule, the three axes as independent chains
                    top = d1 - 1 - k
                    a0, a1, a2 = D[k, top, 0], D[k, top, 1], D[k, top, 2]
                    for j in range(top - 1, -1, -1):
                        a0 = a0 * tau + D[k, j, 0]
                        a1 = a1 * tau + D[k, j, 1]
                        a2 = a2 * tau + D[k, j, 2]
                    d[3 * k], d[3 * k + 1], d[3 * k + 2] = a0, a1, a2
            if every:
                for c in range(9):
                    values[p, c] = d[c]
            u1 = 0.0
            if thrust:
                az = d[8] + g
                u1 = mass * np.sqrt(d[6] * d[6] + d[7] * d[7] + az * az)
            for c in range(n_checks):
                j, side = check_q[c], check_s[c]
                if first[side, j] >= 0:
                    continue
                if j < 6:
                    v = abs(d[3 + j])  # |r'_a| (j = a) or |r''_a| (j = 3 + a): column 3 + j
                elif j < 9:
                    v = d[j - 6]
                else:
                    v = u1
                if (v > check_b[c]) if side else (v < check_b[c]):
                    first[side, j] = p
                    found[side, j, 0], found[side, j, 1] = v, x
                    n_found += 1
        p = end
    return n_found


@numba.njit(cache=True, nogil=True)
def _pins_kernel(mask, values, lt, mass, g, u_min, u_max):  # pragma: no cover (compiled)
    """Whether a pinned value is beyond its own bound: |velocity|, |acceleration| beyond their
    bounds in ``lt`` (:func:`_limit_table`) by more than 1e-12, a position outside the box,
    or a pinned acceleration needing a thrust ``mass |r'' + g a3|`` outside [u_min, u_max].
    ``mask`` (n, 5) and ``values`` (n, 5, 3) are the problem's pins (read-only). Compiled:
    the numpy version was a dozen calls on arrays of a few numbers.
    """
    for i in range(mask.shape[0]):
        for a in range(3):
            if mask[i, 0] and (values[i, 0, a] < lt[0, 0, a] or values[i, 0, a] > lt[1, 0, a]):
                return True
            for k in (1, 2):
                if mask[i, k] and abs(values[i, k, a]) > lt[1, k, a] + 1e-12:
                    return True
        if mask[i, 2] and (u_min > -np.inf or u_max < np.inf):
            az = values[i, 2, 2] + g
            u1 = mass * np.sqrt(values[i, 2, 0] * values[i, 2, 0] + values[i, 2, 1] * values[i, 2, 1] + az * az)
            if not u_min <= u1 <= u_max:
                return True
    return False


@numba.njit(cache=True, nogil=True)
def _hermite_kernel(T, pins, in_free, mats, sample_rows, slot_order, axis_slots, keep, const, lt, infty,
                    P, qT, rows, offsets, L, w0, A, lower, upper):  # pragma: no cover (compiled)
    """The order-7 reduced problem (:func:`_hermite_reduced`) in one pass; returns its status.

    Inputs: durations ``T`` (n,), the problem's pins (n + 1, 5, 3) and the structure's
    ``in_free`` (4 (n + 1),: node derivative -> free unknown or -1), ``mats`` = [H0, A^-1]
    of the closed form, ``sample_rows[o]`` (ns, 8) the tau-derivative of order
    ``slot_order[o]`` at the samples in the scaled endpoint derivatives, ``axis_slots`` the
    slots of the per-axis limits in row order, the rows OSQP gets (``keep``) and the constant
    ones (``const``), the limit table ``lt`` (:func:`_limit_table`) and OSQP's infinity.

    Fills ``P = 2 K_ff`` (nz, nz), ``qT = (2 K_fp x_p)^T`` (3, nz) (the segment costs
    ``(s~ d)^T H0 (s~ d)``, ``s~_k = T^(k + 1/2 - 4)``, scattered as in
    :class:`~offboard.planner.euler_lagrange.HermiteStructure`), the sample rows
    ``rows[o]`` (n ns, nz) and their offsets from the pins ``offsets[o]`` (n ns, 3), P's
    lower Cholesky factor ``L`` and the unconstrained optima ``w0 = -P^-1 q`` (3, nz), and
    the per-axis OSQP data: ``A`` (the kept rows of every per-axis slot, stacked), ``lower``
    and ``upper`` (3, rows: bounds minus offsets, clipped to +-infty). Status: bit 1 if P is
    not positive definite (L, w0 then undefined), bit 2 if a constant row is beyond its
    bounds by more than 1e-9. Compiled: numpy took ~40 calls on arrays of a few dozen numbers.
    """
    h0, ainv = mats[0], mats[1]
    n, nz = T.shape[0], P.shape[0]
    n_slots, ns = sample_rows.shape[0], sample_rows.shape[1]
    P[:, :] = 0.0
    qT[:, :] = 0.0
    rows[:, :, :] = 0.0
    offsets[:, :, :] = 0.0
    sw = np.empty(8)
    s = np.empty(8)
    for i in range(n):
        t = T[i]
        p = 1.0
        for k in range(4):
            e = k + 0.5 - 4.0
            sw[k] = t**e
            sw[k + 4] = sw[k]
            s[k] = p  # T^k: real -> tau units
            s[k + 4] = p
            p *= t
        for j in range(8):
            fj = in_free[i * 4 + j]
            if fj < 0:
                continue
            for l in range(8):
                v = h0[j, l] * (sw[j] * sw[l])
                gl = i * 4 + l
                fl = in_free[gl]
                if fl >= 0:
                    P[fj, fl] += v
                else:
                    for a in range(3):
                        qT[a, fj] += v * pins[gl // 4, gl % 4, a]
        for o in range(n_slots):
            tk = t ** -float(slot_order[o])
            for m in range(ns):
                r = i * ns + m
                for e in range(8):
                    R = sample_rows[o, m, e] * (s[e] * tk)
                    ge = i * 4 + e
                    f = in_free[ge]
                    if f >= 0:
                        rows[o, r, f] = R
                    else:
                        for a in range(3):
                            offsets[o, r, a] += R * pins[ge // 4, ge % 4, a]
    for j in range(nz):
        for l in range(nz):
            P[j, l] *= 2.0
        for a in range(3):
            qT[a, j] *= 2.0
    status = 0
    L[:, :] = 0.0
    for j in range(nz):  # Cholesky P = L L^T: P's lower triangle into L, factorized there
        for i in range(j, nz):
            L[i, j] = P[i, j]
    if not factor_lower(L):
        status |= 1
    if status == 0:
        for a in range(3):  # L L^T w0 = -q
            for i in range(nz):
                w0[a, i] = -qT[a, i]
            solve_factored(L, w0[a])
    mk = keep.shape[0]
    for c in range(axis_slots.shape[0]):
        o = axis_slots[c]
        k = slot_order[o]
        for idx in range(mk):
            r = keep[idx]
            row = c * mk + idx
            for j in range(nz):
                A[row, j] = rows[o, r, j]
            for a in range(3):
                off = offsets[o, r, a]
                lower[a, row] = min(max(lt[0, k, a] - off, -infty), infty)
                upper[a, row] = min(max(lt[1, k, a] - off, -infty), infty)
        for r in const:
            for a in range(3):
                off = offsets[o, r, a]
                if lt[0, k, a] - off > 1e-9 or lt[1, k, a] - off < -1e-9:
                    status |= 2
    return status


@numba.njit(cache=True, nogil=True)
def _hermite_finish(T, pins, in_free, mats, q_hi, W, coeffs):  # pragma: no cover (compiled)
    """Order 7: the coefficients (n, 8, 3) of every segment, ``A^-1 (s * [d_i, d_i+1])`` with
    ``s_k = T^k`` and the node derivatives d free (``W``, (nz, 3)) or pinned, into
    ``coeffs``; returns eq. (29) summed over the axes, ``sum_i T_i^-7 c_hi^T Q_hi c_hi`` on
    the coefficients of tau^4 and up (no absolute position enters). Compiled: a gather, a
    matmul and an einsum on a few hundred numbers.
    """
    ainv = mats[1]
    n = T.shape[0]
    e = np.empty(8)
    cost = 0.0
    for i in range(n):
        t = T[i]
        for a in range(3):
            p = 1.0
            for k in range(4):
                for half in range(2):
                    g = (i + half) * 4 + k
                    f = in_free[g]
                    e[half * 4 + k] = (W[f, a] if f >= 0 else pins[i + half, k, a]) * p
                p *= t
            for j in range(8):
                acc = 0.0
                for k in range(8):
                    acc += ainv[j, k] * e[k]
                coeffs[i, j, a] = acc
        seg = 0.0
        for a in range(3):
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += q_hi[j, k] * coeffs[i, 4 + k, a]
                seg += coeffs[i, 4 + j, a] * acc
        cost += seg * t**-7.0
    return cost


@numba.njit(cache=True, nogil=True, inline="always")
def _grid_point(t_in, explicit, p, n_pts, start, step, stop):  # pragma: no cover (compiled)
    """Point p of :func:`_grid_kernel`'s grid: ``t_in[p]``, or numpy's linspace value."""
    if explicit:
        return t_in[p]
    if p == n_pts - 1 and p > 0:
        return stop
    return float(p) * step + start
