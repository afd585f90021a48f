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
loops (tens of microseconds for a few hundred samples). It does not build
:class:`~offboard.planner.flatness.FlatState` objects: it evaluates the flatness
map column by column in the heading frame C of eq. (11), where with
``(a, b, c) = C^T (r'' + g a3)``, ``n = |(a, b, c)|`` and ``rho = sqrt(a^2 + c^2)``

    b1 = (c, 0, -a) / rho,   b2 = (-a b, rho^2, -b c) / (n rho),   b3 = (a, b, c) / n,

so every dot product of eq. (16-23) is a short polynomial in a, b, c and the
C-frame jerk and snap. The rotor speeds are then one matrix product: ``w^2`` is
linear in ``[u1/m, Omega', Omega_i Omega_j]`` (eq. 24 and 3), with a coefficient
matrix computed once per vehicle.

Singular samples never raise here. Free fall (``r'' = -g a3``) is reported as a
thrust violation (``u1 = 0 < eps``); at b3 parallel to c2 (eq. 11) the body rates
grow without bound and are reported as such.

Frames: world ENU, body FLU. Pure math: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
        name = self.quantity if self.rotor_index is None else f"{self.quantity} {self.rotor_index + 1}"
        text = f"{name} {self.value:.4g} {self.unit} {'>' if self.above else '<'} {self.limit:.4g} {self.unit}"
        if self.unit == "rad":
            text += f" ({math.degrees(self.value):.1f} deg vs {math.degrees(self.limit):.1f} deg)"
        return f"{text} at t = {self.t_s:.3f} s"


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


@dataclass(frozen=True)
class _VehicleConstants:
    """What the kernel needs of a vehicle, computed once.

    ``rotor_map`` (10, 4) maps the features ``[u1/m, Omega'_1..3, Omega_1^2, Omega_2^2,
    Omega_3^2, Omega_1 Omega_2, Omega_2 Omega_3, Omega_3 Omega_1]`` to ``w^2``: the moments
    of eq. (24) are ``J Omega' + Omega x J Omega``, quadratic in Omega, and eq. (3) is
    inverted with the mixer.
    """

    vehicle: VehicleParams
    limits: FeasibilityLimits
    gravity_m_s2: float
    mass_kg: float
    rotor_map: np.ndarray


def _vehicle_constants(vehicle: VehicleParams) -> _VehicleConstants:
    J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    mixer_inv = np.linalg.inv(vehicle.mixer)  # (4 rotors, [u1, u2, u3, u4])
    # (Omega x J Omega)_i = eps_ijk Omega_j J_kl Omega_l = Q[i, j, l] Omega_j Omega_l.
    levi_civita = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        levi_civita[i, j, k], levi_civita[i, k, j] = 1.0, -1.0
    Q = np.einsum("ijk,kl->ijl", levi_civita, J)
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))
    quadratic = np.stack([Q[:, j, l] + (Q[:, l, j] if j != l else 0.0) for j, l in pairs], axis=1)  # (3, 6)
    moments_map = np.concatenate([J, quadratic], axis=1)  # moments = moments_map @ features[1:]
    rotor_map = np.empty((10, 4))
    rotor_map[0] = vehicle.mass_kg * mixer_inv[:, 0]
    rotor_map[1:] = (mixer_inv[:, 1:] @ moments_map).T
    return _VehicleConstants(
        vehicle=vehicle,
        limits=FeasibilityLimits.from_vehicle(vehicle),
        gravity_m_s2=vehicle.gravity_m_s2,
        mass_kg=vehicle.mass_kg,
        rotor_map=rotor_map,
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


def _kernel(flat: FlatOutput, consts: _VehicleConstants):
    """Per-sample thrust/m, cos(tilt), |Omega|^2 and w^2 for N samples.

    Returns ``(thrust_per_mass, cos_tilt, rate_sq, rotor_speed_sq)``: (N,), (N,), (N,)
    and (N, 4). The algebra is eq. (9-24) written in the heading frame C (module
    docstring); :func:`offboard.planner.flatness.flat_to_state` is the readable
    reference it is tested against.
    """
    acc = np.asarray(flat.acceleration_m_s2, dtype=float)
    if acc.ndim == 1:  # a single sample
        flat = _as_one_sample_batch(flat)
        acc = flat.acceleration_m_s2
    jerk = np.asarray(flat.jerk_m_s3, dtype=float).T.copy()  # (3, N), rows contiguous
    snap = np.asarray(flat.snap_m_s4, dtype=float).T.copy()
    psi = flat.yaw_rad
    dpsi = flat.yaw_rate_rad_s
    ddpsi = flat.yaw_acceleration_rad_s2
    cpsi, spsi = np.cos(psi), np.sin(psi)

    # Thrust vector per unit mass, r'' + g a3, in C coordinates (eq. 9-10).
    ax, ay = acc[:, 0], acc[:, 1]
    a = cpsi * ax + spsi * ay
    b = cpsi * ay - spsi * ax
    c = acc[:, 2] + consts.gravity_m_s2
    rho_sq = a * a + c * c
    n = np.sqrt(rho_sq + b * b)  # u1 / m
    rho = np.sqrt(rho_sq)  # |c2 x (r'' + g a3)|, eq. (11); rho <= n
    if np.minimum.reduce(rho) < _SINGULAR_M_S2:
        # b3 parallel to c2, or free fall (then also n = 0): floor the divisors.
        # In free fall everything below comes out 0 (tilt 0, no rates).
        rho = np.maximum(rho, _SINGULAR_M_S2)
        n_div = np.maximum(n, _SINGULAR_M_S2)
        c_div = np.where(n < _SINGULAR_M_S2, _SINGULAR_M_S2, c)
    else:
        n_div, c_div = n, c
    inv_n = 1.0 / n_div
    inv_rho = 1.0 / rho
    inv_n_rho = inv_n * inv_rho
    cos_tilt = c_div * inv_n  # b3 . a3

    # Jerk and snap in C coordinates.
    jx = cpsi * jerk[0] + spsi * jerk[1]
    jy = cpsi * jerk[1] - spsi * jerk[0]
    jz = jerk[2]
    sx = cpsi * snap[0] + spsi * snap[1]
    sy = cpsi * snap[1] - spsi * snap[0]
    sz = snap[2]

    # eq. (16): (u1'/m) = b3 . r'''; eq. (18-19): Omega1 = -b2 . r''' m/u1, Omega2 = b1 . r''' m/u1.
    p = a * jx + c * jz
    thrust_rate = (p + b * jy) * inv_n
    w1 = (b * p - rho_sq * jy) * (inv_n_rho * inv_n)
    w2 = (c * jx - a * jz) * inv_n_rho
    # eq. (21), vector form: Omega3 rho = Omega2 b + psi' c n / rho.
    beta = b * inv_rho
    cn_rho = c * n_div * inv_rho
    w3 = w2 * beta + dpsi * cn_rho * inv_rho

    features = np.empty((10, n.shape[0]))
    features[0] = n
    w1w1 = np.multiply(w1, w1, out=features[4])
    w2w2 = np.multiply(w2, w2, out=features[5])
    w3w3 = np.multiply(w3, w3, out=features[6])
    w1w2 = np.multiply(w1, w2, out=features[7])
    w2w3 = np.multiply(w2, w3, out=features[8])
    w3w1 = np.multiply(w3, w1, out=features[9])
    rate_sq = w1w1 + w2w2 + w3w3

    # eq. (22-23) in body coordinates: b1 . r'''' and b2 . r'''' give Omega1', Omega2'.
    q = a * sx + c * sz
    snap_b1 = (c * sx - a * sz) * inv_rho
    snap_b2 = (rho_sq * sy - b * q) * inv_n_rho
    two_thrust_rate = thrust_rate + thrust_rate
    features[1] = w2w3 - (snap_b2 + two_thrust_rate * w1) * inv_n
    dw2 = (snap_b1 - two_thrust_rate * w2) * inv_n - w3w1
    features[2] = dw2
    # Time derivative of the eq. (21) identity, simplified in C coordinates.
    features[3] = (
        beta * (dw2 - w3w1) - w1w2 - (dpsi + dpsi) * (a * inv_rho) * (w2 + w3 * beta) + ddpsi * cn_rho * inv_rho
    )

    rotor_speed_sq = consts.rotor_map.T @ features  # (4, N), eq. (24) and (3)
    return n, cos_tilt, rate_sq, rotor_speed_sq


def _as_one_sample_batch(flat: FlatOutput) -> FlatOutput:
    return FlatOutput(
        np.atleast_1d(np.asarray(flat.t_s, dtype=float)),
        *(np.atleast_2d(np.asarray(v, dtype=float)) for v in (
            flat.position_m, flat.velocity_m_s, flat.acceleration_m_s2, flat.jerk_m_s3, flat.snap_m_s4)),
        *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (
            flat.yaw_rad, flat.yaw_rate_rad_s, flat.yaw_acceleration_rad_s2)),
    )


def _signed_sqrt(x: float) -> float:
    return math.copysign(math.sqrt(abs(x)), x) if x == x else x


def check_feasibility(
    flat: FlatOutput,
    vehicle: VehicleParams,
    *,
    limits: FeasibilityLimits | None = None,
) -> FeasibilityReport:
    """Check N samples of a flat-output trajectory against thrust, tilt, rate and rotor limits.

    Args:
        flat: the samples: ``t_s`` (N,), vectors (N, 3) ENU, yaw terms (N,) or scalars.
        vehicle: mass, inertia, gravity and mixer (eq. 3-5).
        limits: bounds to check; ``None`` takes them from ``vehicle``
            (:meth:`FeasibilityLimits.from_vehicle`).

    Returns:
        The verdict, the first violation of each quantity and the extremes seen. A
        non-finite sample counts as a violation of every quantity it makes NaN.
    """
    consts = _constants_for(vehicle)
    if limits is None:
        limits = consts.limits
    thrust_per_mass, cos_tilt, rate_sq, rotor_speed_sq = _kernel(flat, consts)
    m = consts.mass_kg

    max_thrust = m * float(np.maximum.reduce(thrust_per_mass))
    min_thrust = m * float(np.minimum.reduce(thrust_per_mass))
    min_cos_tilt = float(np.minimum.reduce(cos_tilt))
    max_rate_sq = float(np.maximum.reduce(rate_sq))
    max_w_sq = float(rotor_speed_sq.max())
    min_w_sq = float(rotor_speed_sq.min())
    # max over samples of the NaN-propagating reductions above: NaN fails every test below.
    max_tilt = math.acos(max(-1.0, min(1.0, min_cos_tilt))) if min_cos_tilt == min_cos_tilt else math.nan
    report = dict(
        max_thrust_n=max_thrust,
        min_thrust_n=min_thrust,
        max_tilt_rad=max_tilt,
        max_body_rate_rad_s=math.sqrt(max_rate_sq) if max_rate_sq == max_rate_sq else math.nan,
        max_rotor_speed_rad_s=_signed_sqrt(max_w_sq),
        min_rotor_speed_rad_s=_signed_sqrt(min_w_sq),
        limits=limits,
    )
    ok = (
        limits.thrust_min_n <= min_thrust
        and max_thrust <= limits.thrust_max_n
        and max_tilt <= limits.max_tilt_rad
        and max_rate_sq <= limits.max_body_rate_rad_s**2
        and limits.rotor_speed_min_rad_s**2 <= min_w_sq
        and max_w_sq <= limits.rotor_speed_max_rad_s**2
    )
    if ok:
        return FeasibilityReport(feasible=True, violations=(), **report)
    violations = _locate_violations(flat, m, limits, thrust_per_mass, cos_tilt, rate_sq, rotor_speed_sq)
    return FeasibilityReport(feasible=False, violations=violations, **report)


def _first_index(bad: np.ndarray) -> int | None:
    """Index of the first True of a boolean (N,) array, or None."""
    i = int(np.argmax(bad))
    return i if bad[i] else None


def _locate_violations(
    flat: FlatOutput,
    mass_kg: float,
    limits: FeasibilityLimits,
    thrust_per_mass: np.ndarray,
    cos_tilt: np.ndarray,
    rate_sq: np.ndarray,
    rotor_speed_sq: np.ndarray,
) -> tuple[Violation, ...]:
    """The first violation of each quantity (the slow path, only for infeasible plans)."""
    n = thrust_per_mass.shape[0]
    t_s = np.broadcast_to(np.asarray(flat.t_s, dtype=float), (n,))
    out: list[Violation] = []

    thrust = mass_kg * thrust_per_mass
    low = ~(thrust >= limits.thrust_min_n)
    high = ~(thrust <= limits.thrust_max_n) & ~low
    i = _first_index(low | high)
    if i is not None:
        limit = limits.thrust_min_n if low[i] else limits.thrust_max_n
        out.append(Violation(float(t_s[i]), "thrust", float(thrust[i]), limit, "N"))

    tilt = np.arccos(np.clip(cos_tilt, -1.0, 1.0))
    tilt[np.isnan(cos_tilt)] = np.nan
    i = _first_index(~(tilt <= limits.max_tilt_rad))
    if i is not None:
        out.append(Violation(float(t_s[i]), "tilt", float(tilt[i]), limits.max_tilt_rad, "rad"))

    rate = np.sqrt(rate_sq)
    i = _first_index(~(rate <= limits.max_body_rate_rad_s))
    if i is not None:
        out.append(Violation(float(t_s[i]), "body rate", float(rate[i]), limits.max_body_rate_rad_s, "rad/s"))

    w_min_sq, w_max_sq = limits.rotor_speed_min_rad_s**2, limits.rotor_speed_max_rad_s**2
    bad_rotor = ~((rotor_speed_sq >= w_min_sq) & (rotor_speed_sq <= w_max_sq))  # (4, N)
    i = _first_index(bad_rotor.any(axis=0))
    if i is not None:
        rotor = int(np.argmax(bad_rotor[:, i]))
        w_sq = float(rotor_speed_sq[rotor, i])
        limit = limits.rotor_speed_min_rad_s if w_sq < w_min_sq else limits.rotor_speed_max_rad_s
        out.append(Violation(float(t_s[i]), "rotor speed", _signed_sqrt(w_sq), limit, "rad/s", rotor))
    return tuple(out)
