"""Typed controller gains and limits, loaded from ``configs/gains/<vehicle>.toml``.

One file per vehicle with the tables ``[se3]``, ``[pid]``, ``[lqr]``,
``[thrust_model]``, ``[hover_estimator]`` and ``[limits]``. Units are in the key
names; every value is checked on load with :class:`offboard.config.Table`, so a
bad file fails with a :class:`~offboard.config.ConfigError` naming the file and
the dotted key (``configs/gains/x.toml: pid.position_p_1_s2: element 2 = -1.0 is
below the minimum 0.0``). Limits are checked against the vehicle they are for
(thrust between idle and full rotor thrust, hover thrust inside the range).

Nothing in :mod:`offboard.control` hard-codes a gain or a limit: it all comes
from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offboard.config import ConfigError, Table, VehicleParams, load_toml, resolve_config

__all__ = [
    "resolve_gains",
    "SE3Gains",
    "PIDGains",
    "LQRGains",
    "ThrustModelConfig",
    "HoverEstimatorConfig",
    "ControlLimits",
    "ControllerGains",
    "load_gains",
]


@dataclass(frozen=True)
class SE3Gains:
    """Gains of the geometric controller (eq. 52-59), diagonal, body/world axes.

    Attributes:
        k_position_n_per_m: k_p of eq. (52-53), per world axis (ENU), N/m.
        k_velocity_n_s_per_m: k_d of eq. (52-53), per world axis, N s/m.
        k_attitude_n_m_per_rad: k_R of eq. (59), per body axis (FLU), N m/rad.
        k_omega_n_m_s_per_rad: k_Omega of eq. (59), per body axis, N m s/rad.
    """

    k_position_n_per_m: np.ndarray
    k_velocity_n_s_per_m: np.ndarray
    k_attitude_n_m_per_rad: np.ndarray
    k_omega_n_m_s_per_rad: np.ndarray


@dataclass(frozen=True)
class PIDGains:
    """Gains of the PID cascade (eq. 39 position, eq. 46 attitude), per axis.

    Attributes:
        position_p_1_s2, position_i_1_s3, position_d_1_s: k_p, k_i, k_d of eq. (39),
            per world axis (ENU); the law outputs an acceleration, hence the units.
        position_integral_limit_m_s2: bound on |k_i * integral| per axis (anti-windup), m/s^2.
        attitude_p_n_m_per_rad, attitude_i_n_m_per_rad_s, attitude_d_n_m_s_per_rad:
            k_p, k_i, k_d of eq. (46) per Euler angle (roll, pitch, yaw).
        attitude_integral_limit_n_m: bound on |k_i * integral| per axis, N m.
    """

    position_p_1_s2: np.ndarray
    position_i_1_s3: np.ndarray
    position_d_1_s: np.ndarray
    position_integral_limit_m_s2: np.ndarray
    attitude_p_n_m_per_rad: np.ndarray
    attitude_i_n_m_per_rad_s: np.ndarray
    attitude_d_n_m_s_per_rad: np.ndarray
    attitude_integral_limit_n_m: np.ndarray


@dataclass(frozen=True)
class LQRGains:
    """Weights of the LQR (eq. 50-51): Bryson's rule plus one scale (§VIII-B).

    ``Q = q_r_scale * diag(1 / max_state^2)`` and ``R = diag(1 / max_input^2)``.
    The largest roll/pitch and body rate come from the vehicle limits, the largest
    inputs from the thrust limits and the mixer; the rest are here.

    Attributes:
        q_r_scale: the one tuning knob, ratio of state to input weight (> 0).
        max_position_error_m: Bryson bound on the position error per axis, m.
        max_velocity_error_m_s: Bryson bound on the velocity error per axis, m/s.
        max_yaw_error_rad: Bryson bound on the yaw error, rad.
        attitude_q_r_scale: the same knob for the attitude-only LQR
            (:class:`~offboard.control.lqr.LQRAttitudeController`, an autopilot inner
            loop), which must be several times faster than the position loop it serves.
    """

    q_r_scale: float
    max_position_error_m: np.ndarray
    max_velocity_error_m_s: np.ndarray
    max_yaw_error_rad: float
    attitude_q_r_scale: float


@dataclass(frozen=True)
class ThrustModelConfig:
    """How collective thrust in newtons maps to the autopilot's normalized command.

    Attributes:
        kind: ``"linear"`` (f = c) or ``"px4_quadratic"`` (f = (1 - a) c + a c^2,
            a = THR_MDL_FAC).
        thr_mdl_fac: PX4's THR_MDL_FAC in [0, 1] (0 for ``linear``).
        thrust_max_n: collective thrust at command 1, N.
    """

    kind: str
    thr_mdl_fac: float
    thrust_max_n: float


@dataclass(frozen=True)
class HoverEstimatorConfig:
    """Online hover-thrust (mass) estimator (§VIII-D), a scalar Kalman filter on 1/m.

    Attributes:
        enabled: whether position controllers use the estimate instead of the nominal mass.
        accel_noise_m_s2: standard deviation of the vertical acceleration measurement, m/s^2.
        mass_rate_noise_kg_s: random-walk intensity of the mass, kg/sqrt(s): how fast it may change.
        initial_mass_std_kg: prior standard deviation of the mass, kg.
        min_mass_kg, max_mass_kg: the estimate is kept inside these bounds, kg.
        gate_sigma: innovations beyond this many standard deviations are rejected.
    """

    enabled: bool
    accel_noise_m_s2: float
    mass_rate_noise_kg_s: float
    initial_mass_std_kg: float
    min_mass_kg: float
    max_mass_kg: float
    gate_sigma: float


@dataclass(frozen=True)
class ControlLimits:
    """Saturation limits of the position-level controllers (§VI and a flight stack's).

    Attributes:
        thrust_min_n: eps of §VI, the least collective thrust commanded, N (> 0).
        thrust_max_n: the most collective thrust commanded, N.
        max_tilt_rad: largest commanded angle between b3 and a3, rad (< pi/2).
        horizontal_thrust_margin_n: horizontal thrust kept available when the total
            saturates (PX4's MPC_THR_XY_MARG), N.
    """

    thrust_min_n: float
    thrust_max_n: float
    max_tilt_rad: float
    horizontal_thrust_margin_n: float


@dataclass(frozen=True)
class ControllerGains:
    """All gains and limits of one vehicle (one file in ``configs/gains/``)."""

    vehicle_name: str
    se3: SE3Gains
    pid: PIDGains
    lqr: LQRGains
    thrust_model: ThrustModelConfig
    hover_estimator: HoverEstimatorConfig
    limits: ControlLimits
    source: str


def _positive_vector(t: Table, key: str) -> np.ndarray:
    v = t.vector(key, 3, lo=0.0)
    if np.any(v <= 0.0):
        raise t.error(key, "every element must be > 0")
    return v


def _read_se3(t: Table) -> SE3Gains:
    g = SE3Gains(
        k_position_n_per_m=_positive_vector(t, "k_position_n_per_m"),
        k_velocity_n_s_per_m=_positive_vector(t, "k_velocity_n_s_per_m"),
        k_attitude_n_m_per_rad=_positive_vector(t, "k_attitude_n_m_per_rad"),
        k_omega_n_m_s_per_rad=_positive_vector(t, "k_omega_n_m_s_per_rad"),
    )
    t.reject_unknown()
    return g


def _read_pid(t: Table) -> PIDGains:
    g = PIDGains(
        position_p_1_s2=_positive_vector(t, "position_p_1_s2"),
        position_i_1_s3=t.vector("position_i_1_s3", 3, lo=0.0),
        position_d_1_s=_positive_vector(t, "position_d_1_s"),
        position_integral_limit_m_s2=t.vector("position_integral_limit_m_s2", 3, lo=0.0),
        attitude_p_n_m_per_rad=_positive_vector(t, "attitude_p_n_m_per_rad"),
        attitude_i_n_m_per_rad_s=t.vector("attitude_i_n_m_per_rad_s", 3, lo=0.0),
        attitude_d_n_m_s_per_rad=_positive_vector(t, "attitude_d_n_m_s_per_rad"),
        attitude_integral_limit_n_m=t.vector("attitude_integral_limit_n_m", 3, lo=0.0),
    )
    # Routh-Hurwitz of the hover-linearized position loop s^3 + kd s^2 + kp s + ki.
    kp, ki, kd = g.position_p_1_s2, g.position_i_1_s3, g.position_d_1_s
    for i in range(3):
        if ki[i] >= kp[i] * kd[i]:
            raise t.error(
                "position_i_1_s3",
                f"axis {i}: k_i = {ki[i]} must be below k_p * k_d = {kp[i] * kd[i]} "
                "or the hover-linearized loop is unstable",
            )
    t.reject_unknown()
    return g


def _read_lqr(t: Table) -> LQRGains:
    g = LQRGains(
        q_r_scale=t.number("q_r_scale", lo=0.0, lo_open=True, hi=1e9),
        max_position_error_m=_positive_vector(t, "max_position_error_m"),
        max_velocity_error_m_s=_positive_vector(t, "max_velocity_error_m_s"),
        max_yaw_error_rad=math.radians(t.number("max_yaw_error_deg", lo=0.0, lo_open=True, hi=180.0)),
        attitude_q_r_scale=t.number("attitude_q_r_scale", lo=0.0, lo_open=True, hi=1e9),
    )
    t.reject_unknown()
    return g


def _read_limits(t: Table, vehicle: VehicleParams) -> ControlLimits:
    lo = t.number("thrust_min_n", lo=0.0, lo_open=True)
    hi = t.number("thrust_max_n", lo=0.0, lo_open=True)
    mg = vehicle.hover_thrust_n
    if lo >= mg:
        raise t.error("thrust_min_n", f"{lo} N must be below the hover thrust m g = {mg:.3f} N")
    top = vehicle.rotor_thrust_max_total_n
    if hi <= mg or hi > top * (1 + 1e-9):
        raise t.error("thrust_max_n", f"{hi} N must lie in (m g = {mg:.3f}, full rotor thrust {top:.3f}] N")
    tilt = math.radians(t.number("max_tilt_deg", lo=0.0, lo_open=True, hi=89.0))
    margin = t.number("horizontal_thrust_margin_n", lo=0.0)
    if margin >= hi:
        raise t.error("horizontal_thrust_margin_n", f"{margin} N must be below thrust_max_n = {hi} N")
    t.reject_unknown()
    return ControlLimits(lo, hi, tilt, margin)


def _read_thrust_model(t: Table, limits: ControlLimits, vehicle: VehicleParams) -> ThrustModelConfig:
    kind = t.string("kind", choices=("linear", "px4_quadratic"))
    if kind == "px4_quadratic":
        fac = t.number("thr_mdl_fac", lo=0.0, hi=1.0)
    else:
        fac = 0.0
        if t.has("thr_mdl_fac") and t.number("thr_mdl_fac") != 0.0:
            raise t.error("thr_mdl_fac", "must be 0 (or absent) for kind = 'linear'")
    has_max, has_hover = t.has("thrust_max_n"), t.has("hover_thrust_normalized")
    if has_max == has_hover:
        raise t.error("thrust_max_n", "give exactly one of thrust_max_n and hover_thrust_normalized")
    if has_max:
        thrust_max = t.number("thrust_max_n", lo=0.0, lo_open=True)
    else:
        c = t.number("hover_thrust_normalized", lo=0.0, lo_open=True, hi=1.0)
        thrust_max = vehicle.hover_thrust_n / ((1.0 - fac) * c + fac * c * c)
    if thrust_max < limits.thrust_max_n * (1 - 1e-9):
        key = "thrust_max_n" if has_max else "hover_thrust_normalized"
        raise t.error(
            key,
            f"full command gives {thrust_max:.3f} N, less than limits.thrust_max_n = {limits.thrust_max_n} N",
        )
    t.reject_unknown()
    return ThrustModelConfig(kind, fac, thrust_max)


def _read_hover_estimator(t: Table, vehicle: VehicleParams) -> HoverEstimatorConfig:
    enabled = t.boolean("enabled")
    accel = t.number("accel_noise_m_s2", lo=0.0, lo_open=True)
    rate = t.number("mass_rate_noise_kg_s", lo=0.0)
    std0 = t.number("initial_mass_std_kg", lo=0.0, lo_open=True)
    lo = t.number("min_mass_kg", lo=0.0, lo_open=True)
    hi = t.number("max_mass_kg", lo=0.0, lo_open=True)
    if not lo < vehicle.mass_kg < hi:
        raise t.error("min_mass_kg", f"[{lo}, {hi}] kg must contain the vehicle mass {vehicle.mass_kg} kg")
    gate = t.number("gate_sigma", lo=0.0, lo_open=True)
    t.reject_unknown()
    return HoverEstimatorConfig(enabled, accel, rate, std0, lo, hi, gate)


def load_gains(name_or_path: str | Path, vehicle: VehicleParams) -> ControllerGains:
    """Load and validate a gains file (a path, or a name in ``configs/gains/``).

    Args:
        name_or_path: e.g. ``"hummingbird"`` or ``"configs/gains/hummingbird.toml"``.
        vehicle: the vehicle the gains are for; limits are checked against it.

    Raises:
        ConfigError: naming the file and key of the first bad value.
    """
    path = resolve_config(name_or_path, "gains")
    top = Table(load_toml(path), str(path))
    name = top.string("vehicle")
    if name != vehicle.name:
        raise top.error("vehicle", f"gains are for {name!r}, not for vehicle {vehicle.name!r}")
    limits = _read_limits(top.table("limits"), vehicle)
    gains = ControllerGains(
        vehicle_name=name,
        se3=_read_se3(top.table("se3")),
        pid=_read_pid(top.table("pid")),
        lqr=_read_lqr(top.table("lqr")),
        thrust_model=_read_thrust_model(top.table("thrust_model"), limits, vehicle),
        hover_estimator=_read_hover_estimator(top.table("hover_estimator"), vehicle),
        limits=limits,
        source=str(path),
    )
    top.reject_unknown()
    return gains


def resolve_gains(gains: ControllerGains | str | Path | None, vehicle: VehicleParams) -> ControllerGains:
    """``gains`` itself, or loaded from a name/path, or (``None``) from ``configs/gains/<vehicle.name>.toml``."""
    if isinstance(gains, ControllerGains):
        if gains.vehicle_name != vehicle.name:
            raise ConfigError(f"{gains.source}: gains are for {gains.vehicle_name!r}, not {vehicle.name!r}")
        return gains
    return load_gains(vehicle.name if gains is None else gains, vehicle)
