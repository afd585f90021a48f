"""Dynamic feasibility of a sampled flat-output trajectory (paper §II-B, §VI).

A plan is feasible when, at every sample, the inputs and the attitude that the
flatness map implies stay within what the vehicle can do:

* collective thrust ``u1 = m |r'' + g a3|`` (eq. 10) in ``[eps, thrust_max]``, with
  ``eps > 0`` the least thrust of §VI;
* tilt, the angle between b3 and a3 (eq. 9), at most ``max_tilt``;
* body rate ``|Omega|`` (eq. 18-21) at most ``max_body_rate``;
* rotor speeds from the inverse mixer (eq. 3, 24) in ``[w_min, w_max]``; a negative
  ``w_i^2`` (inputs no rotor speed can give) is a violation of the lower bound.

:func:`check_feasibility` answers for N samples at once and is meant for planning
loops (a few microseconds for a few hundred samples). It does not build
:class:`~offboard.planner.flatness.FlatState` objects: one compiled pass (numba)
evaluates the flatness map sample by sample in the heading frame C of eq. (11),
where with ``(a, b, c) = C^T (r'' + g a3)``, ``n = |(a, b, c)|`` and
``rho = sqrt(a^2 + c^2)``

    b1 = (c, 0, -a) / rho,   b2 = (-a b, rho^2, -b c) / (n rho),   b3 = (a, b, c) / n,

so every dot product of eq. (16-23) is a short polynomial in a, b, c and the
C-frame jerk and snap; the moments of eq. (24) and the inverse mixer of eq. (3)
follow.

Singular samples never raise here. Free fall (``r'' = -g a3``) is reported as a
thrust violation (``u1 = 0 < eps``); at b3 parallel to c2 (eq. 11) the body rates
grow without bound and are reported as such.

Frames: world ENU, body FLU. Pure math: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from offboard.config import VehicleParams
from offboard.types import FlatOutput

__all__ = ["FeasibilityLimits", "Violation", "FeasibilityReport", "check_feasibility"]

# Below this |r'' + g a3| (m/s^2) or this horizontal-plane norm rho (eq. 11) a sample
# is singular; divisions use this floor instead of zero.
_SINGULAR_M_S2 = 1e-9


@dataclass(frozen=True)
class FeasibilityLimits:
    """Bounds a plan must respect; by default the vehicle's own (:meth:`from_vehicle`).

    Attributes:
        thrust_min_n: eps of §VI, the least collective thrust u1, N (> 0).
        thrust_max_n: the most collective thrust u1, N.
        max_tilt_rad: largest angle between b3 and a3, rad, in (0, pi].
        max_body_rate_rad_s: largest |^B Omega^B|, rad/s.
        rotor_speed_min_rad_s, rotor_speed_max_rad_s: bounds on every w_i, rad/s.
    """

    thrust_min_n: float
    thrust_max_n: float
    max_tilt_rad: float
    max_body_rate_rad_s: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float

    def __post_init__(self) -> None:
        if not 0.0 < self.thrust_min_n < self.thrust_max_n:
            raise ValueError(f"need 0 < thrust_min_n < thrust_max_n, got {self.thrust_min_n}, {self.thrust_max_n}")
        if not 0.0 < self.max_tilt_rad <= math.pi:
            raise ValueError(f"max_tilt_rad must lie in (0, pi], got {self.max_tilt_rad}")
        if not self.max_body_rate_rad_s > 0.0:
            raise ValueError(f"max_body_rate_rad_s must be > 0, got {self.max_body_rate_rad_s}")
        if not 0.0 <= self.rotor_speed_min_rad_s < self.rotor_speed_max_rad_s:
            raise ValueError(
                "need 0 <= rotor_speed_min_rad_s < rotor_speed_max_rad_s, got "
                f"{self.rotor_speed_min_rad_s}, {self.rotor_speed_max_rad_s}"
            )

    @staticmethod
    def from_vehicle(vehicle: VehicleParams) -> "FeasibilityLimits":
        """The limits stated in the vehicle file."""
        return FeasibilityLimits(
            thrust_min_n=vehicle.thrust_min_n,
            thrust_max_n=vehicle.thrust_max_n,
            max_tilt_rad=vehicle.max_tilt_rad,
            max_body_rate_rad_s=vehicle.max_body_rate_rad_s,
            rotor_speed_min_rad_s=vehicle.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s=vehicle.rotor_speed_max_rad_s,
        )


@dataclass(frozen=True)
class Violation:
    """The first sample at which one quantity leaves its bounds.

    Attributes:
        t_s: time of that sample, s.
        quantity: ``"thrust"``, ``"tilt"``, ``"body rate"`` or ``"rotor speed"``.
        value: the quantity there, in ``unit``. For rotor speed it is the signed speed
            ``sign(w^2) sqrt(|w^2|)`` of the offending rotor: negative when no real
            rotor speed gives the inputs. NaN if the trajectory itself is not finite.
        limit: the bound it crosses, in ``unit``.
        unit: ``"N"``, ``"rad"`` or ``"rad/s"``.
        rotor_index: for rotor speed, the rotor (0-based, mixer order); ``None`` otherwise.
    """

    t_s: float
    quantity: str
    value: float
    limit: float
    unit: str
    rotor_index: int | None = None

    @property
    def above(self) -> bool:
        """True if the upper bound is crossed (or the value is NaN), False for the lower one."""
        return not self.value < self.limit

    def __str__(self) -> str:
        """E.g. ``thrust 15.2 N > 14.0 N at t = 1.234 s``; rotors are numbered from 1 as in eq. (3)."""
        name = self.quantity if self.rotor_index is None else f"{self.quantity} (rotor {self.rotor_index + 1})"
        relation = ">" if self.above else "<"
        text = f"{name} {_fmt(self.value)} {self.unit} {relation} {_fmt(self.limit)} {self.unit}"
        if self.unit == "rad":
            text += f" ({math.degrees(self.value):.2f} deg {relation} {math.degrees(self.limit):.2f} deg)"
        return f"{text} at t = {self.t_s:.3f} s"


def _fmt(x: float) -> str:
    """Four significant digits, at least one decimal: 15.2, 14.0, 0.4321, 816.8."""
    text = f"{x:.4g}"
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


@dataclass(frozen=True)
class FeasibilityReport:
    """Verdict of :func:`check_feasibility` and the extremes it saw.

    Attributes:
        feasible: True if no sample violates any limit.
        violations: one per violated quantity, at its first violating sample, in the
            order thrust, tilt, body rate, rotor speed.
        max_thrust_n, min_thrust_n: extremes of u1 over the samples, N.
        max_tilt_rad: largest angle between b3 and a3, rad.
        max_body_rate_rad_s: largest |Omega|, rad/s.
        max_rotor_speed_rad_s, min_rotor_speed_rad_s: extremes of the signed rotor speed
            ``sign(w^2) sqrt(|w^2|)`` over rotors and samples, rad/s (negative: unreachable).
        limits: the limits checked against.
    """

    feasible: bool
    violations: tuple[Violation, ...]
    max_thrust_n: float
    min_thrust_n: float
    max_tilt_rad: float
    max_body_rate_rad_s: float
    max_rotor_speed_rad_s: float
    min_rotor_speed_rad_s: float
    limits: FeasibilityLimits

    @property
    def first(self) -> Violation | None:
        """The earliest violation (ties: in the order of ``violations``), or None."""
        if not self.violations:
            return None
        return min(self.violations, key=lambda v: v.t_s)

    def __str__(self) -> str:
        if self.feasible:
            return "feasible"
        return "infeasible: " + "; ".join(str(v) for v in self.violations)


# --- per-vehicle constants ---------------------------------------------------

# Rows of the kernel's output matrix: w_i^2 (4), -w_i^2 (4), u1/m, -u1/m, |Omega|^2, -cos(tilt).
# The negated rows turn every extreme into one maximum over the samples.
_OUT_W_SQ = slice(0, 4)
_OUT_NEG_W_SQ = slice(4, 8)
_OUT_N, _OUT_NEG_N, _OUT_RATE_SQ, _OUT_NEG_COS_TILT = 8, 9, 10, 11


@dataclass(frozen=True)
class _VehicleConstants:
    """What the kernel needs of a vehicle, computed once."""

    vehicle: VehicleParams
    limits: FeasibilityLimits
    gravity_m_s2: float
    mass_kg: float
    inertia: np.ndarray  # J, (3, 3) kg m^2, body FLU
    mixer_inverse: np.ndarray  # eq. (3) inverted: (4 rotors, [u1, u2, u3, u4])


def _vehicle_constants(vehicle: VehicleParams) -> _VehicleConstants:
    return _VehicleConstants(
        vehicle=vehicle,
        limits=FeasibilityLimits.from_vehicle(vehicle),
        gravity_m_s2=float(vehicle.gravity_m_s2),
        mass_kg=float(vehicle.mass_kg),
        inertia=np.ascontiguousarray(vehicle.inertia_kg_m2, dtype=float),
        mixer_inverse=np.ascontiguousarray(np.linalg.inv(vehicle.mixer), dtype=float),
    )


# Keyed by id(vehicle); the entry holds the vehicle itself, so the id stays unique.
_CONSTANTS_CACHE: dict[int, _VehicleConstants] = {}


def _constants_for(vehicle: VehicleParams) -> _VehicleConstants:
    entry = _CONSTANTS_CACHE.get(id(vehicle))
    if entry is None or entry.vehicle is not vehicle:
        if len(_CONSTANTS_CACHE) > 64:
            _CONSTANTS_CACHE.clear()
        entry = _CONSTANTS_CACHE[id(vehicle)] = _vehicle_constants(vehicle)
    return entry


# --- the kernel ----------------------------------------------------------------


def _kernel(flat: FlatOutput, consts: _VehicleConstants) -> np.ndarray:
    """The output rows (12, N) for N samples: w^2, -w^2, u1/m, -u1/m, |Omega|^2, -cos(tilt).

    Vectors (N, 3) and yaw terms (N,) or (1,) (held for every sample) go to the
    compiled :func:`_rows`, one pass over the samples.
    """
    psi, dpsi, ddpsi = flat.yaw_rad, flat.yaw_rate_rad_s, flat.yaw_acceleration_rad_s2
    acc, jerk, snap = flat.acceleration_m_s2, flat.jerk_m_s3, flat.snap_m_s4
    n = acc.shape[0]
    if not all(type(v) is np.ndarray and v.ndim == 1 for v in (psi, dpsi, ddpsi)):
        psi, dpsi, ddpsi = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (psi, dpsi, ddpsi))
    # The compiled pass does not check bounds: shapes are checked here (the cheap way, on attributes).
    for name, v in (("acceleration_m_s2", acc), ("jerk_m_s3", jerk), ("snap_m_s4", snap)):
        if v.shape != (n, 3):
            raise ValueError(f"check_feasibility: flat.{name} has shape {v.shape}, expected ({n}, 3)")
    for name, v in (("yaw_rad", psi), ("yaw_rate_rad_s", dpsi), ("yaw_acceleration_rad_s2", ddpsi)):
        if v.ndim != 1 or v.shape[0] not in (1, n):
            raise ValueError(f"check_feasibility: flat.{name} has shape {v.shape}, expected ({n},) or a scalar")
    out = np.empty((12, n))
    _rows(acc, jerk, snap, psi, dpsi, ddpsi,
          consts.gravity_m_s2, consts.mass_kg, consts.inertia, consts.mixer_inverse, out)  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _rows(acc, jerk, snap, psi, dpsi, ddpsi, g, mass, J, mixer_inv, out):  # pragma: no cover (compiled)
    """Fill ``out`` (12, N), the rows of :func:`_kernel`, sample by sample.

    The algebra is eq. (9-24) in the heading frame C (module docstring), with
    (a, b, c) = C^T (r'' + g a3), n = u1/m, rho = |c2 x (r'' + g a3)|, beta = b / rho,
    T' = u1'/m, j = r''' and s = r'''' in C coordinates:

    * ``Omega1 = (b (a jx + c jz) - rho^2 jy) / (n^2 rho)``, ``Omega2 = (c jx - a jz) / (n rho)``
      (eq. 18-19), ``Omega3 = beta Omega2 + psi' c n / rho^2`` (eq. 21, vector form);
    * ``Omega1' = Omega2 Omega3 - (b2 . s) / n - 2 (T'/n) Omega1`` and
      ``Omega2' = (b1 . s) / n - 2 (T'/n) Omega2 - Omega3 Omega1`` (eq. 22-23);
    * ``Omega3' = beta (Omega2' - Omega3 Omega1) - Omega1 Omega2
      - 2 psi' (a / rho) (Omega2 + beta Omega3) + psi'' c n / rho^2`` (derivative of eq. 21);
    * moments ``J Omega' + Omega x J Omega`` (eq. 24), rotor speeds squared from eq. (3)
      inverted, ``w^2 = mixer^-1 [u1, u2, u3, u4]``.

    :func:`offboard.planner.flatness.flat_to_state` is the readable reference (and the
    tests' truth). Singular samples never divide by zero: rho and n are floored at
    ``_SINGULAR_M_S2``, and in free fall (n below it) tilt and rates come out 0.
    """
    eps = _SINGULAR_M_S2
    one_psi, one_dpsi, one_ddpsi = psi.shape[0] == 1, dpsi.shape[0] == 1, ddpsi.shape[0] == 1
    for i in range(acc.shape[0]):
        yaw = psi[0] if one_psi else psi[i]
        wz = dpsi[0] if one_dpsi else dpsi[i]
        wz_dot = ddpsi[0] if one_ddpsi else ddpsi[i]
        cp, sp = (1.0, 0.0) if yaw == 0.0 else (math.cos(yaw), math.sin(yaw))
        # C^T v: components along c1, c2, a3.
        a = cp * acc[i, 0] + sp * acc[i, 1]
        b = cp * acc[i, 1] - sp * acc[i, 0]
        c = acc[i, 2] + g
        jx, jy, jz = cp * jerk[i, 0] + sp * jerk[i, 1], cp * jerk[i, 1] - sp * jerk[i, 0], jerk[i, 2]
        sx, sy, sz = cp * snap[i, 0] + sp * snap[i, 1], cp * snap[i, 1] - sp * snap[i, 0], snap[i, 2]
        # eq. (9-11): n = u1/m, rho <= n.
        rho_sq = a * a + c * c
        n = math.sqrt(b * b + rho_sq)
        rho = max(math.sqrt(rho_sq), eps)
        n_div, c_div = (eps, eps) if n < eps else (n, c)
        inv_n, inv_rho = 1.0 / n_div, 1.0 / rho
        # eq. (16, 18, 19, 21): T'/n and the body rates.
        p = a * jx + c * jz
        t_rate = (p + b * jy) * inv_n * inv_n
        w1 = (b * p - rho_sq * jy) * inv_n * inv_n * inv_rho
        w2 = (c * jx - a * jz) * inv_n * inv_rho
        beta = b * inv_rho
        cn_rho_sq = c * n_div * inv_rho * inv_rho
        w3 = w2 * beta + wz * cn_rho_sq
        # eq. (22-23) and the derivative of eq. (21).
        snap_b1 = (c * sx - a * sz) * inv_n * inv_rho
        snap_b2 = (rho_sq * sy - b * (a * sx + c * sz)) * inv_n * inv_n * inv_rho
        dw1 = w2 * w3 - snap_b2 - 2.0 * t_rate * w1
        dw2 = snap_b1 - 2.0 * t_rate * w2 - w3 * w1
        dw3 = beta * (dw2 - w3 * w1) - w1 * w2 - 2.0 * wz * (a * inv_rho) * (w2 + beta * w3) + wz_dot * cn_rho_sq
        # eq. (24): M = J Omega' + Omega x (J Omega).
        h1 = J[0, 0] * w1 + J[0, 1] * w2 + J[0, 2] * w3
        h2 = J[1, 0] * w1 + J[1, 1] * w2 + J[1, 2] * w3
        h3 = J[2, 0] * w1 + J[2, 1] * w2 + J[2, 2] * w3
        m1 = J[0, 0] * dw1 + J[0, 1] * dw2 + J[0, 2] * dw3 + w2 * h3 - w3 * h2
        m2 = J[1, 0] * dw1 + J[1, 1] * dw2 + J[1, 2] * dw3 + w3 * h1 - w1 * h3
        m3 = J[2, 0] * dw1 + J[2, 1] * dw2 + J[2, 2] * dw3 + w1 * h2 - w2 * h1
        u1 = mass * n
        for k in range(4):  # eq. (3) inverted
            w_sq = mixer_inv[k, 0] * u1 + mixer_inv[k, 1] * m1 + mixer_inv[k, 2] * m2 + mixer_inv[k, 3] * m3
            out[k, i] = w_sq
            out[4 + k, i] = -w_sq
        out[8, i] = n
        out[9, i] = -n
        out[10, i] = w1 * w1 + w2 * w2 + w3 * w3
        out[11, i] = -(c_div * inv_n)  # -cos(tilt), b3 . a3 = c / n


def check_feasibility(
    flat: FlatOutput,
    vehicle: VehicleParams,
    *,
    limits: FeasibilityLimits | None = None,
) -> FeasibilityReport:
    """Check N samples of a flat-output trajectory against thrust, tilt, rate and rotor limits.

    Args:
        flat: the samples: ``t_s`` (N,), vectors (N, 3) ENU, yaw terms (N,) or scalars
            (a single sample with (3,) vectors is accepted too).
        vehicle: mass, inertia, gravity and mixer (eq. 3-5).
        limits: bounds to check; ``None`` takes them from ``vehicle``
            (:meth:`FeasibilityLimits.from_vehicle`).

    Returns:
        The verdict, the first violation of each quantity and the extremes seen. A
        non-finite sample violates every quantity it makes NaN; singular samples
        (free fall, b3 along c2) are reported, never raised.

    Raises:
        ValueError: if ``flat`` holds no samples, or its arrays disagree in shape (the message
            names the field).
    """
    consts = _constants_for(vehicle)
    if limits is None:
        limits = consts.limits
    if np.ndim(flat.acceleration_m_s2) != 2:
        flat = _as_batch(flat)
    if flat.acceleration_m_s2.shape[0] == 0:
        raise ValueError("check_feasibility: flat holds no samples")
    out = _kernel(flat, consts)
    (
        max_w_sq_1, max_w_sq_2, max_w_sq_3, max_w_sq_4,
        neg_min_w_sq_1, neg_min_w_sq_2, neg_min_w_sq_3, neg_min_w_sq_4,
        max_n, neg_min_n, max_rate_sq, neg_min_cos_tilt,
    ) = np.maximum.reduce(out, axis=1).tolist()  # fmt: skip
    max_w_sq = max(max_w_sq_1, max_w_sq_2, max_w_sq_3, max_w_sq_4)
    min_w_sq = -max(neg_min_w_sq_1, neg_min_w_sq_2, neg_min_w_sq_3, neg_min_w_sq_4)
    # Python's max() does not propagate NaN; the reduction above did, so look again.
    if max_w_sq_1 != max_w_sq_1 or max_w_sq_2 != max_w_sq_2 or max_w_sq_3 != max_w_sq_3 or max_w_sq_4 != max_w_sq_4:
        max_w_sq = min_w_sq = math.nan
    m = consts.mass_kg
    max_thrust = m * max_n
    min_thrust = -m * neg_min_n
    max_tilt = math.acos(max(-1.0, min(1.0, -neg_min_cos_tilt))) if neg_min_cos_tilt == neg_min_cos_tilt else math.nan
    feasible = (
        limits.thrust_min_n <= min_thrust
        and max_thrust <= limits.thrust_max_n
        and max_tilt <= limits.max_tilt_rad
        and max_rate_sq <= limits.max_body_rate_rad_s * limits.max_body_rate_rad_s
        and limits.rotor_speed_min_rad_s * limits.rotor_speed_min_rad_s <= min_w_sq
        and max_w_sq <= limits.rotor_speed_max_rad_s * limits.rotor_speed_max_rad_s
    )
    return FeasibilityReport(
        feasible,
        () if feasible else _locate_violations(flat.t_s, m, limits, out),
        max_thrust,
        min_thrust,
        max_tilt,
        math.sqrt(max_rate_sq) if max_rate_sq >= 0.0 else math.nan,
        _signed_sqrt(max_w_sq),
        _signed_sqrt(min_w_sq),
        limits,
    )


def _as_batch(flat: FlatOutput) -> FlatOutput:
    """A single-sample FlatOutput ((3,) vectors) as a batch of one."""
    vectors = (flat.position_m, flat.velocity_m_s, flat.acceleration_m_s2, flat.jerk_m_s3, flat.snap_m_s4)
    scalars = (flat.yaw_rad, flat.yaw_rate_rad_s, flat.yaw_acceleration_rad_s2)
    return FlatOutput(
        np.atleast_1d(np.asarray(flat.t_s, dtype=float)),
        *(np.atleast_2d(np.asarray(v, dtype=float)) for v in vectors),
        *(np.atleast_1d(np.asarray(v, dtype=float)) for v in scalars),
    )


def _signed_sqrt(x: float) -> float:
    """``sign(x) sqrt(|x|)``; NaN stays NaN."""
    return math.copysign(math.sqrt(abs(x)), x) if x == x else x


def _first_index(bad: np.ndarray) -> int | None:
    """Index of the first True of a boolean (N,) array, or None."""
    i = int(np.argmax(bad))
    return i if bad[i] else None


def _locate_violations(
    t_s: float | np.ndarray,
    mass_kg: float,
    limits: FeasibilityLimits,
    out: np.ndarray,
) -> tuple[Violation, ...]:
    """The first violation of each quantity (the slow path, only for infeasible plans)."""
    n = out.shape[1]
    t_s = np.broadcast_to(np.asarray(t_s, dtype=float), (n,))
    violations: list[Violation] = []

    # A NaN value is reported against the upper bound, as Violation.above reads it.
    thrust = mass_kg * out[_OUT_N]
    i = _first_index(~((thrust >= limits.thrust_min_n) & (thrust <= limits.thrust_max_n)))  # NaN is bad
    if i is not None:
        limit = limits.thrust_min_n if thrust[i] < limits.thrust_min_n else limits.thrust_max_n
        violations.append(Violation(float(t_s[i]), "thrust", float(thrust[i]), limit, "N"))

    cos_tilt = -out[_OUT_NEG_COS_TILT]
    tilt = np.arccos(np.clip(cos_tilt, -1.0, 1.0))  # clip keeps NaN
    i = _first_index(~(tilt <= limits.max_tilt_rad))
    if i is not None:
        violations.append(Violation(float(t_s[i]), "tilt", float(tilt[i]), limits.max_tilt_rad, "rad"))

    rate = np.sqrt(np.maximum(out[_OUT_RATE_SQ], 0.0))
    i = _first_index(~(rate <= limits.max_body_rate_rad_s))
    if i is not None:
        violations.append(Violation(float(t_s[i]), "body rate", float(rate[i]), limits.max_body_rate_rad_s, "rad/s"))

    w_sq = out[_OUT_W_SQ]  # (4, N)
    w_min_sq = limits.rotor_speed_min_rad_s * limits.rotor_speed_min_rad_s
    w_max_sq = limits.rotor_speed_max_rad_s * limits.rotor_speed_max_rad_s
    bad_rotor = ~((w_sq >= w_min_sq) & (w_sq <= w_max_sq))
    i = _first_index(bad_rotor.any(axis=0))
    if i is not None:
        rotor = int(np.argmax(bad_rotor[:, i]))
        value = float(w_sq[rotor, i])
        limit = limits.rotor_speed_min_rad_s if value < w_min_sq else limits.rotor_speed_max_rad_s
        violations.append(Violation(float(t_s[i]), "rotor speed", _signed_sqrt(value), limit, "rad/s", rotor))
    return tuple(violations)
