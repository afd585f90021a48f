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
matrix computed once per vehicle. A held heading (psi' = psi'' = 0 at every sample,
the usual case for perching and grasping) skips the yaw terms, and at psi = 0 the
rotation into C too.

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

# Rows of the per-sample feature matrix built by _kernel (see there for definitions).
# The yaw-rate rows _Y, _Z come last: a held heading uses the first _N_HELD rows only.
_N, _COS_TILT, _S2, _TW1, _S1, _TW2, _BS1, _BTW2, _BW31, _W11, _W22, _W33, _W12, _W23, _W31, _Y, _Z = range(17)
_N_FEATURES = 17
_N_HELD = 15
# Rows of the output matrix: w_i^2 (4), -w_i^2 (4), u1/m, -u1/m, |Omega|^2, -cos(tilt).
_OUT_W_SQ = slice(0, 4)
_OUT_NEG_W_SQ = slice(4, 8)
_OUT_N, _OUT_NEG_N, _OUT_RATE_SQ, _OUT_NEG_COS_TILT = 8, 9, 10, 11


@dataclass(frozen=True)
class _VehicleConstants:
    """What the kernel needs of a vehicle, computed once.

    ``output_map`` (12, 17) maps the feature rows of :func:`_kernel` to the output
    rows above. Omega' is linear in the features (eq. 22-23 and the derivative of
    eq. 21); the moments of eq. (24), ``J Omega' + Omega x J Omega``, are linear in
    Omega' and in the products Omega_i Omega_j; eq. (3) inverted with the mixer is
    linear in u1 and the moments. So ``w^2`` is one matrix product away.
    """

    vehicle: VehicleParams
    limits: FeasibilityLimits
    gravity_m_s2: float
    mass_kg: float
    output_map: np.ndarray
    output_map_held_heading: np.ndarray  # its first _N_HELD columns (no yaw-rate terms)


def _vehicle_constants(vehicle: VehicleParams) -> _VehicleConstants:
    J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    mixer_inv = np.linalg.inv(vehicle.mixer)  # (4 rotors, [u1, u2, u3, u4])

    # Omega' = omega_dot_map @ features (the combinations documented in _kernel).
    omega_dot_map = np.zeros((3, _N_FEATURES))
    omega_dot_map[0, [_S2, _TW1, _W23]] = (-1.0, -2.0, 1.0)
    omega_dot_map[1, [_S1, _TW2, _W31]] = (1.0, -2.0, -1.0)
    omega_dot_map[2, [_BS1, _BTW2, _BW31, _Y, _Z, _W12]] = (1.0, -2.0, -2.0, -2.0, 1.0, -1.0)

    # (Omega x J Omega)_i = eps_ijk Omega_j J_kl Omega_l.
    levi_civita = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        levi_civita[i, j, k], levi_civita[i, k, j] = 1.0, -1.0
    Q = np.einsum("ijk,kl->ijl", levi_civita, J)
    gyroscopic_map = np.zeros((3, _N_FEATURES))
    for row, (j, l) in zip((_W11, _W22, _W33, _W12, _W23, _W31), ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))):
        gyroscopic_map[:, row] = Q[:, j, l] + (Q[:, l, j] if j != l else 0.0)

    moments_map = J @ omega_dot_map + gyroscopic_map  # eq. (24), (3, 17)
    rotor_map = mixer_inv[:, 1:] @ moments_map  # eq. (3) inverted, (4, 17)
    rotor_map[:, _N] += vehicle.mass_kg * mixer_inv[:, 0]

    output_map = np.zeros((12, _N_FEATURES))
    output_map[_OUT_W_SQ] = rotor_map
    output_map[_OUT_NEG_W_SQ] = -rotor_map
    output_map[_OUT_N, _N] = 1.0
    output_map[_OUT_NEG_N, _N] = -1.0
    output_map[_OUT_RATE_SQ, [_W11, _W22, _W33]] = 1.0
    output_map[_OUT_NEG_COS_TILT, _COS_TILT] = -1.0
    return _VehicleConstants(
        vehicle=vehicle,
        limits=FeasibilityLimits.from_vehicle(vehicle),
        gravity_m_s2=vehicle.gravity_m_s2,
        mass_kg=vehicle.mass_kg,
        output_map=output_map,
        output_map_held_heading=output_map[:, :_N_HELD].copy(),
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


def _heading_frame(flat: FlatOutput):
    """r'', r''', r'''' in the heading frame C of eq. (11), and the yaw terms.

    Returns ``(ax, ay, az, jx, jy, jz, sx, sy, sz, yaw_rate, yaw_acc)``: C-frame
    components (x along c1, y along c2, z along a3), each (N,). The yaw terms are
    ``None`` when psi' and psi'' are zero at every sample; with such a constant heading
    the rotation into C is one matrix product per vector, and none at psi = 0.
    """
    acc = flat.acceleration_m_s2
    jerk = flat.jerk_m_s3
    snap = flat.snap_m_s4
    psi = flat.yaw_rad
    dpsi = flat.yaw_rate_rad_s
    ddpsi = flat.yaw_acceleration_rad_s2
    # np.count_nonzero: any element nonzero (NaN counts), for arrays and scalars alike.
    if not (np.count_nonzero(dpsi) or np.count_nonzero(ddpsi)):
        if not np.count_nonzero(psi):
            psi0 = 0.0
        elif not isinstance(psi, np.ndarray) or psi.ndim == 0:
            psi0 = float(psi)
        elif np.count_nonzero(psi != psi[0]) == 0:
            psi0 = float(psi[0])
        else:  # the heading changes although its rate is zero: take it sample by sample
            psi0 = None
        if psi0 == 0.0:
            return (acc[:, 0], acc[:, 1], acc[:, 2], jerk[:, 0], jerk[:, 1], jerk[:, 2],
                    snap[:, 0], snap[:, 1], snap[:, 2], None, None)  # fmt: skip
        if psi0 is not None:
            # C^T v for every sample at once, as (3, N) arrays.
            cpsi, spsi = math.cos(psi0), math.sin(psi0)
            rz_t = np.array([[cpsi, spsi, 0.0], [-spsi, cpsi, 0.0], [0.0, 0.0, 1.0]])
            acc, jerk, snap = rz_t @ acc.T, rz_t @ jerk.T, rz_t @ snap.T
            return acc[0], acc[1], acc[2], jerk[0], jerk[1], jerk[2], snap[0], snap[1], snap[2], None, None
    cpsi = np.cos(psi)
    spsi = np.sin(psi)
    ax, ay = acc[:, 0], acc[:, 1]
    jx, jy = jerk[:, 0], jerk[:, 1]
    sx, sy = snap[:, 0], snap[:, 1]
    return (
        cpsi * ax + spsi * ay, cpsi * ay - spsi * ax, acc[:, 2],
        cpsi * jx + spsi * jy, cpsi * jy - spsi * jx, jerk[:, 2],
        cpsi * sx + spsi * sy, cpsi * sy - spsi * sx, snap[:, 2],
        dpsi, ddpsi,
    )  # fmt: skip


def _kernel(flat: FlatOutput, consts: _VehicleConstants) -> np.ndarray:
    """The output rows (12, N) for N samples: w^2, -w^2, u1/m, -u1/m, |Omega|^2, -cos(tilt).

    The algebra is eq. (9-24) in the heading frame C (module docstring), with
    (a, b, c) = C^T (r'' + g a3), n = u1/m, rho = |c2 x (r'' + g a3)|, beta = b / rho,
    T' = u1'/m, j = r''' and s = r'''' in C coordinates:

    * ``Omega1 = (b (a jx + c jz) - rho^2 jy) / (n^2 rho)``, ``Omega2 = (c jx - a jz) / (n rho)``
      (eq. 18-19), ``Omega3 = beta Omega2 + psi' c n / rho^2`` (eq. 21, vector form);
    * ``Omega1' = Omega2 Omega3 - (b2 . s) / n - 2 (T'/n) Omega1`` and
      ``Omega2' = (b1 . s) / n - 2 (T'/n) Omega2 - Omega3 Omega1`` (eq. 22-23);
    * ``Omega3' = beta (Omega2' - Omega3 Omega1) - Omega1 Omega2
      - 2 psi' (a / rho) (Omega2 + beta Omega3) + psi'' c n / rho^2`` (derivative of eq. 21).

    These are split into the feature rows ``_S2 .. _W31`` (products of at most a few
    per-sample factors) so that every sum and constant factor is absorbed by the fixed
    ``output_map``: e.g. ``Omega2' = S1 - 2 TW2 - W31`` with ``S1 = (b1 . s)/n``,
    ``TW2 = (T'/n) Omega2``, ``W31 = Omega3 Omega1``.
    :func:`offboard.planner.flatness.flat_to_state` is the readable reference.
    """
    a, b, az, jx, jy, jz, sx, sy, sz, dpsi, ddpsi = _heading_frame(flat)
    c = az + consts.gravity_m_s2

    # eq. (9-11): thrust per unit mass n = u1/m, and rho = |c2 x (r'' + g a3)| <= n.
    # (In-place updates below save an allocation per operation; this runs in planning loops.)
    rho_sq = a * a
    rho_sq += c * c
    n = b * b
    n += rho_sq
    np.sqrt(n, out=n)
    rho = np.sqrt(rho_sq)
    if np.minimum.reduce(rho) < _SINGULAR_M_S2:
        # b3 parallel to c2, or free fall (then also n = 0): floor the divisors.
        # In free fall every feature but n comes out 0 (tilt 0, no rates).
        free_fall = n < _SINGULAR_M_S2
        rho = np.maximum(rho, _SINGULAR_M_S2)
        n_div = np.maximum(n, _SINGULAR_M_S2)
        c_div = np.where(free_fall, _SINGULAR_M_S2, c)
    else:
        n_div = n
        c_div = c
    inv_n = np.reciprocal(n_div)
    inv_rho = np.reciprocal(rho)
    inv_n_rho = inv_n * inv_rho
    inv_n2_rho = inv_n_rho * inv_n
    cos_tilt = c_div * inv_n  # b3 . a3

    # eq. (16, 18, 19): T'/n and the first two body rates.
    p = a * jx
    p += c * jz  # a jx + c jz
    thrust_rate_n = b * jy
    thrust_rate_n += p
    thrust_rate_n *= inv_n * inv_n  # (a jx + b jy + c jz) / n^2
    w1 = b * p
    w1 -= rho_sq * jy
    w1 *= inv_n2_rho  # (b (a jx + c jz) - rho^2 jy) / (n^2 rho)
    w2 = c * jx
    w2 -= a * jz
    w2 *= inv_n_rho  # (c jx - a jz) / (n rho)
    beta = b * inv_rho
    # eq. (21), vector form.
    if dpsi is None:
        w3 = w2 * beta
    else:
        cn_rho_sq = c * n_div * (inv_rho * inv_rho)
        w3 = w2 * beta + dpsi * cn_rho_sq
    w3w1 = w3 * w1

    # eq. (22-23): snap along b1 and b2, divided by n.
    snap_b1_n = c * sx
    snap_b1_n -= a * sz
    snap_b1_n *= inv_n_rho  # (c sx - a sz) / (n rho)
    q = a * sx
    q += c * sz
    q *= b
    snap_b2_n = rho_sq * sy
    snap_b2_n -= q
    snap_b2_n *= inv_n2_rho  # (rho^2 sy - b (a sx + c sz)) / (n^2 rho)
    # The feature rows, written in place (cheaper than stacking temporaries).
    features = np.empty((_N_FEATURES if dpsi is not None else _N_HELD, n.shape[0]))
    mul = np.multiply
    features[_N] = n
    features[_COS_TILT] = cos_tilt
    features[_S2] = snap_b2_n
    mul(thrust_rate_n, w1, features[_TW1])
    features[_S1] = snap_b1_n
    thrust_rate_w2 = mul(thrust_rate_n, w2, features[_TW2])
    mul(beta, snap_b1_n, features[_BS1])
    mul(beta, thrust_rate_w2, features[_BTW2])
    mul(beta, w3w1, features[_BW31])
    mul(w1, w1, features[_W11])
    mul(w2, w2, features[_W22])
    mul(w3, w3, features[_W33])
    mul(w1, w2, features[_W12])
    mul(w2, w3, features[_W23])
    features[_W31] = w3w1
    if dpsi is None:
        return consts.output_map_held_heading @ features
    mul(dpsi * (a * inv_rho), w2 + w3 * beta, features[_Y])
    mul(ddpsi, cn_rho_sq, features[_Z])
    return consts.output_map @ features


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
        ValueError: if ``flat`` holds no samples.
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
