"""The planning problem: parsed, validated mission specs (the file format of `offboard plan`).

A spec is a TOML or JSON document (or the same as a Python dict)::

    {"waypoints": [
        {"t": 0, "position": [0, 0, 1.5], "velocity": [0, 0, 0],
         "acceleration": [0, 0, 0], "jerk": [0, 0, 0], "yaw": 0},
        {"t": 2, "position": [1.5, 0, 0.5], "velocity": [0.5, 0, 0], "acceleration": [0, 0, 0]},
        {"t": 4, "position": [3, 0, 1.5], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0]}],
     "order": 11, "limits": {}}

Waypoint keys: ``t`` (s; omit on every waypoint but the first to ask for time
allocation), ``position`` (m, ENU, required), ``velocity`` (m/s), ``acceleration``
(m/s^2), ``jerk`` (m/s^3), ``snap`` (m/s^4, QP methods with order >= 9 only),
``yaw`` (rad), ``yaw_rate`` (rad/s). A derivative not given is free.
Top level: ``order`` (polynomial degree of the QP methods, >= 7, default 11),
``yaw_order`` (>= 3, default 3), ``vehicle`` (a name in configs/vehicles or a
path, default ``hummingbird``), ``limits`` (see :class:`Limits`) and
``time_allocation`` (``weight`` in (m^2/s^7)/s, ``min_segment_s``).

Yaw defaults, as a flight stack needs them: with no yaw anywhere the vehicle
keeps yaw 0; the first waypoint's yaw defaults to 0 and the yaw rate at the first
and last waypoints to 0. Yaws of consecutive waypoints are unwrapped so that the
vehicle turns the short way (across +-pi).

Every error is a :class:`PlanError` whose message names the field, e.g.
``waypoints[1].velocity: expected 3 numbers, got 2``. Pure: no I/O here (the CLI
reads the file).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.frames import wrap_angle
from offboard.planner.trajectory import Vertex

__all__ = ["PlanError", "InfeasibleError", "Limits", "TimeAllocation", "PlanningProblem", "parse_spec", "POSITION_KEYS"]

POSITION_KEYS = ("position", "velocity", "acceleration", "jerk", "snap")
_YAW_KEYS = ("yaw", "yaw_rate")
_WAYPOINT_KEYS = {"t", *POSITION_KEYS, *_YAW_KEYS}
_TOP_KEYS = {"waypoints", "order", "yaw_order", "limits", "vehicle", "time_allocation", "name", "description"}


class PlanError(ValueError):
    """A spec is malformed, not well-posed, or infeasible; the message names the field."""


class InfeasibleError(PlanError):
    """The limits cannot be met at the spec's times (more time may help)."""


@dataclass(frozen=True)
class Limits:
    """Inequality constraints of the OSQP method (§III-B-2), imposed at sample points.

    Attributes:
        velocity_m_s: per-axis bound on |r'| (x, y, z), m/s, or None.
        acceleration_m_s2: per-axis bound on |r''|, m/s^2, or None.
        position_min_m, position_max_m: position box, ENU, m, or None.
        thrust: impose eps <= u1 <= u1_max of the vehicle through flatness (§VI).
        samples_per_segment: sample points per segment where the inequalities hold.
    """

    velocity_m_s: np.ndarray | None = None
    acceleration_m_s2: np.ndarray | None = None
    position_min_m: np.ndarray | None = None
    position_max_m: np.ndarray | None = None
    thrust: bool = False
    samples_per_segment: int = 12

    @property
    def any(self) -> bool:
        return (
            self.velocity_m_s is not None
            or self.acceleration_m_s2 is not None
            or self.position_min_m is not None
            or self.position_max_m is not None
            or self.thrust
        )


@dataclass(frozen=True)
class TimeAllocation:
    """Settings of the segment-time optimization (see :mod:`offboard.planner.timing`).

    Attributes:
        weight: rho in ``J(T) + rho * sum(T)``, (m^2/s^7) per s of duration.
        min_segment_s: lower bound of every segment time, s.
    """

    weight: float = 10.0
    min_segment_s: float = 0.05


@dataclass(frozen=True)
class PlanningProblem:
    """A validated planning problem.

    Attributes:
        vertices: the waypoints; ``time_s`` of all but the first is None when times are
            to be allocated.
        order: polynomial degree of the QP methods (the closed form is always 7).
        yaw_order: polynomial degree of yaw in the QP methods (the closed form is 3).
        limits: inequality constraints (OSQP only).
        vehicle: vehicle config name or path.
        time_allocation: settings when times are allocated.
    """

    vertices: tuple[Vertex, ...]
    order: int = 11
    yaw_order: int = 3
    limits: Limits = field(default_factory=Limits)
    vehicle: str = "hummingbird"
    time_allocation: TimeAllocation = field(default_factory=TimeAllocation)

    def __post_init__(self) -> None:
        # Array forms of the vertices, built once: the solvers read only these.
        n = len(self.vertices)
        times = None if any(v.time_s is None for v in self.vertices) else np.array([v.time_s for v in self.vertices])
        mask = np.zeros((n, 5), dtype=bool)
        values = np.zeros((n, 5, 3))
        ymask = np.zeros((n, 2), dtype=bool)
        yvalues = np.zeros((n, 2, 1))
        for i, v in enumerate(self.vertices):
            for k, val in v.constraints.items():
                mask[i, k] = True
                values[i, k] = val
            for k, val in v.yaw_constraints.items():
                ymask[i, k] = True
                yvalues[i, k, 0] = val
        for a in (mask, values, ymask, yvalues):
            a.setflags(write=False)
        object.__setattr__(self, "_times", times)
        object.__setattr__(self, "_pins", (mask, values, ymask, yvalues))
        object.__setattr__(self, "_cache", {})
        object.__setattr__(self, "_durations", None if times is None else times[1:] - times[:-1])
        # Facts of the pin pattern the solvers branch on, decided once here.
        object.__setattr__(self, "snap_pinned", bool(mask[:, 4].any()))
        object.__setattr__(self, "fully_pinned_segment", n == 2 and bool(mask[:, :4].all()))
        object.__setattr__(
            self, "quick_well_posed_position", self.quick_well_posed(mask[:, :4], 4) or self.quick_well_posed(mask, 4)
        )
        object.__setattr__(self, "quick_well_posed_yaw", self.quick_well_posed(ymask, 2))
        # Yaw pinned only to one value with zero rates: that constant is optimal (cost 0).
        given = yvalues[ymask[:, 0], 0, 0]
        constant = bool(np.all(yvalues[ymask[:, 1], 1, 0] == 0.0)) and given.size > 0 and bool(np.all(given == given[0]))
        yaw_coeffs = None
        if constant and n > 1:
            yaw_coeffs = np.zeros((n - 1, 4))
            yaw_coeffs[:, 0] = given[0]
            yaw_coeffs.setflags(write=False)
        object.__setattr__(self, "constant_yaw_coeffs", yaw_coeffs)

    @property
    def durations_s(self) -> np.ndarray:
        """(n_vertices - 1,) segment durations, s."""
        if self._durations is None:
            raise PlanError("waypoints: times are not all given; allocate them first")
        return self._durations

    def hermite_structure(self, which: str):
        """The closed form's :class:`~offboard.planner.euler_lagrange.HermiteStructure` of the
        ``"position"`` (orders 0..3) or ``"yaw"`` (orders 0..1) pins, built once."""
        st = self._cache.get(which)
        if st is None:
            from offboard.planner.euler_lagrange import HermiteStructure

            st = self._cache[which] = HermiteStructure.for_mask(self._pins[0][:, :4] if which == "position" else self._pins[2])
        return st

    @property
    def position_pins(self) -> np.ndarray:
        """(n_vertices, 5, 3) pinned position derivatives 0..4, real units (0 where free); read-only."""
        return self._pins[1]

    def cached(self, key: str, mask: np.ndarray):
        """Solver bookkeeping for a pin pattern (index arrays), built once per problem."""
        st = self._cache.get(key)
        if st is None:
            from offboard.planner.euler_lagrange import HermiteStructure

            st = self._cache[key] = HermiteStructure(mask)
        return st

    @staticmethod
    def quick_well_posed(mask: np.ndarray, n_null: int) -> bool:
        """Sufficient, time-independent well-posedness (see :func:`check_well_posed`)."""
        half = n_null // 2
        return bool((mask[0, :half].all() and mask[-1, :half].all()) or mask[:, :n_null].all(axis=1).any())

    @property
    def needs_time_allocation(self) -> bool:
        return self._times is None

    @property
    def times_s(self) -> np.ndarray:
        """(n_vertices,) vertex times, s."""
        if self._times is None:
            raise PlanError("waypoints: times are not all given; allocate them first")
        return self._times

    def with_times(self, times_s: np.ndarray) -> "PlanningProblem":
        """The same problem with every vertex time set (used by time allocation)."""
        vs = tuple(
            Vertex(float(t), v.constraints, v.yaw_constraints) for t, v in zip(times_s, self.vertices)
        )
        return PlanningProblem(vs, self.order, self.yaw_order, self.limits, self.vehicle, self.time_allocation)

    def pin_mask(self, n_orders: int) -> np.ndarray:
        """(n_vertices, n_orders) bool: which position derivatives are pinned where."""
        return self._pins[0][:, :n_orders]

    def pin_values(self, n_orders: int) -> np.ndarray:
        """(n_vertices, n_orders, 3) pinned values, real units (0 where free)."""
        return self._pins[1][:, :n_orders]

    def yaw_pins(self) -> tuple[np.ndarray, np.ndarray]:
        """(mask (n, 2), values (n, 2, 1)) for yaw and yaw rate."""
        return self._pins[2], self._pins[3]


def _vec(w: dict, key: str, where: str) -> np.ndarray:
    v = w[key]
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        n = len(v) if isinstance(v, (list, tuple)) else type(v).__name__
        raise PlanError(f"{where}.{key}: expected 3 numbers, got {n}")
    out = np.empty(3)
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise PlanError(f"{where}.{key}[{i}]: expected a finite number, got {x!r}")
        out[i] = x
    return out


def _num(d: dict, key: str, where: str, *, lo: float | None = None, positive: bool = False) -> float:
    x = d[key]
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise PlanError(f"{where}{key}: expected a finite number, got {x!r}")
    if positive and x <= 0:
        raise PlanError(f"{where}{key}: must be > 0, got {x}")
    if lo is not None and x < lo:
        raise PlanError(f"{where}{key}: must be >= {lo}, got {x}")
    return float(x)


def _int(d: dict, key: str, default: int, lo: int, hi: int, where: str = "") -> int:
    if key not in d:
        return default
    x = d[key]
    if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
        raise PlanError(f"{where}{key}: expected an integer in [{lo}, {hi}], got {x!r}")
    return x


def _bound_vec(lim: dict, key: str) -> np.ndarray | None:
    if key not in lim:
        return None
    v = lim[key]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v, v]
    out = _vec({key: v}, key, "limits")
    if np.any(out <= 0):
        raise PlanError(f"limits.{key}: bounds must be > 0, got {out.tolist()}")
    return out


def parse_spec(spec: dict[str, Any] | PlanningProblem) -> PlanningProblem:
    """Validate a spec dict into a :class:`PlanningProblem` (see the module docstring)."""
    if isinstance(spec, PlanningProblem):
        return spec
    if not isinstance(spec, dict):
        raise PlanError(f"spec: expected a table/object, got {type(spec).__name__}")
    unknown = sorted(set(spec) - _TOP_KEYS)
    if unknown:
        raise PlanError(f"{unknown[0]}: unknown key (known: {', '.join(sorted(_TOP_KEYS))})")
    wps = spec.get("waypoints")
    if not isinstance(wps, list) or len(wps) < 2:
        n = len(wps) if isinstance(wps, list) else "none"
        raise PlanError(f"waypoints: need a list of at least 2 waypoints, got {n}")
    order = _int(spec, "order", 11, 7, 21)
    yaw_order = _int(spec, "yaw_order", 3, 3, 15)

    vertices: list[Vertex] = []
    prev_t: float | None = None
    prev_yaw: float | None = None
    any_time_missing = False
    for i, w in enumerate(wps):
        where = f"waypoints[{i}]"
        if not isinstance(w, dict):
            raise PlanError(f"{where}: expected a table/object, got {type(w).__name__}")
        unknown = sorted(set(w) - _WAYPOINT_KEYS)
        if unknown:
            raise PlanError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(_WAYPOINT_KEYS))})")
        if "position" not in w:
            raise PlanError(f"{where}.position: required")
        t: float | None
        if "t" in w:
            t = _num(w, "t", where + ".")
            if prev_t is not None and not t > prev_t:
                raise PlanError(f"{where}.t: times must increase strictly, got {t} after {prev_t}")
            if any_time_missing:
                raise PlanError(f"{where}.t: give times on all waypoints or on the first one only")
            prev_t = t
        elif i == 0:
            raise PlanError(f"{where}.t: the first waypoint needs a time (the start time)")
        else:
            t = None
            if prev_t is not None and i > 1 and not any_time_missing:
                raise PlanError(f"{where}.t: give times on all waypoints or on the first one only")
            any_time_missing = True
        cons = {k: _vec(w, key, where) for k, key in enumerate(POSITION_KEYS) if key in w}
        if 4 in cons and order < 9:
            raise PlanError(f"{where}.snap: pinning snap needs order >= 9, got order {order}")
        ycons: dict[int, float] = {}
        if "yaw" in w:
            yaw = _num(w, "yaw", where + ".")
            # Unwrap against the previous given yaw: turn the short way across +-pi.
            if prev_yaw is not None:
                yaw = prev_yaw + float(wrap_angle(yaw - prev_yaw))
            ycons[0] = yaw
            prev_yaw = yaw
        if "yaw_rate" in w:
            ycons[1] = _num(w, "yaw_rate", where + ".")
        vertices.append(Vertex(t, cons, ycons))
    if any_time_missing and any(v.time_s is not None for v in vertices[1:]):
        raise PlanError("waypoints: give times on all waypoints or on the first one only")

    # Yaw defaults (module docstring).
    if 0 not in vertices[0].yaw_constraints:
        vertices[0].yaw_constraints[0] = 0.0
    for j in (0, -1):
        if 1 not in vertices[j].yaw_constraints:
            vertices[j].yaw_constraints[1] = 0.0

    lim = spec.get("limits", {})
    if not isinstance(lim, dict):
        raise PlanError("limits: expected a table/object")
    known_lim = {"velocity_m_s", "acceleration_m_s2", "position_min_m", "position_max_m", "thrust", "samples_per_segment"}
    unknown = sorted(set(lim) - known_lim)
    if unknown:
        raise PlanError(f"limits.{unknown[0]}: unknown key (known: {', '.join(sorted(known_lim))})")
    thrust = lim.get("thrust", False)
    if not isinstance(thrust, bool):
        raise PlanError(f"limits.thrust: expected true or false, got {thrust!r}")
    pmin = _vec(lim, "position_min_m", "limits") if "position_min_m" in lim else None
    pmax = _vec(lim, "position_max_m", "limits") if "position_max_m" in lim else None
    if pmin is not None and pmax is not None and np.any(pmin >= pmax):
        raise PlanError("limits.position_min_m: must be below position_max_m on every axis")
    limits = Limits(
        velocity_m_s=_bound_vec(lim, "velocity_m_s"),
        acceleration_m_s2=_bound_vec(lim, "acceleration_m_s2"),
        position_min_m=pmin,
        position_max_m=pmax,
        thrust=thrust,
        samples_per_segment=_int(lim, "samples_per_segment", 12, 2, 200, "limits."),
    )
    vehicle = spec.get("vehicle", "hummingbird")
    if not isinstance(vehicle, str):
        raise PlanError(f"vehicle: expected a config name or path, got {vehicle!r}")
    ta = spec.get("time_allocation", {})
    if not isinstance(ta, dict):
        raise PlanError("time_allocation: expected a table/object")
    unknown = sorted(set(ta) - {"weight", "min_segment_s"})
    if unknown:
        raise PlanError(f"time_allocation.{unknown[0]}: unknown key (known: min_segment_s, weight)")
    alloc = TimeAllocation(
        weight=_num(ta, "weight", "time_allocation.", positive=True) if "weight" in ta else 10.0,
        min_segment_s=_num(ta, "min_segment_s", "time_allocation.", positive=True) if "min_segment_s" in ta else 0.05,
    )
    return PlanningProblem(tuple(vertices), order, yaw_order, limits, vehicle, alloc)


def check_well_posed(times_s: np.ndarray, mask: np.ndarray, n_null: int, what: str, names: tuple[str, ...]) -> None:
    """Raise :class:`PlanError` unless the pins determine the cost's null space.

    The snap integral (eq. 29) is zero exactly for one cubic across all segments
    (continuity up to jerk ties the pieces together); the yaw-acceleration
    integral (eq. 30) for one straight line. The problem has a unique minimum iff
    no such polynomial other than 0 vanishes on every pinned (time, order) pair,
    i.e. iff the pinned rows of the degree ``n_null - 1`` basis have full rank.
    """
    # Quick sufficient condition: Hermite interpolation at the two ends (value and
    # derivatives 1..n_null/2 - 1 at both) always determines the polynomial.
    # So does a full Taylor expansion at any one vertex.
    half = n_null // 2
    if (mask[0, :half].all() and mask[-1, :half].all()) or mask[:, :n_null].all(axis=1).any():
        return
    t0, span = times_s[0], max(times_s[-1] - times_s[0], 1e-9)
    rows = []
    for i, t in enumerate(times_s):
        tn = (t - t0) / span
        for k in range(mask.shape[1]):
            if mask[i, k] and k < n_null:
                rows.append([math.factorial(j) / math.factorial(j - k) * tn ** (j - k) if j >= k else 0.0 for j in range(n_null)])
    rank = np.linalg.matrix_rank(np.array(rows)) if rows else 0
    if rank < n_null:
        given = [f"{names[k]} at waypoint {i}" for i in range(mask.shape[0]) for k in range(mask.shape[1]) if mask[i, k]]
        raise PlanError(
            f"waypoints: {what} is not well-posed: too few boundary conditions; the constraints "
            f"({', '.join(given) or 'none'}) leave a degree-{n_null - 1} polynomial undetermined: "
            f"pin at least {n_null} independent conditions (e.g. "
            + ("position and velocity at the first and last waypoints)" if n_null == 4 else "yaw at two waypoints, or yaw and yaw rate at one)")
        )
