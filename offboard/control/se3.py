"""The geometric controller on SE(3) (paper §IV-C, eq. 52-61; Lee, Leok, McClamroch 2010).

Two parts, used at two places:

* **Position law** (:class:`SE3Controller`, eq. 52-53) in the flight app: the
  desired force ``f = k_p e_r + k_d e_r' + m g a3 + m r''_d`` gives
  ``b3_des = f / |f|`` (eq. 52) and ``u1 = f . b3`` with the *current* b3 (eq. 53,
  so thrust drops while the attitude is wrong); ``R_d`` follows from ``b3_des``
  and the reference yaw as in eq. (8-13); the feed-forward body rates and
  angular acceleration follow from the reference jerk and snap (§II-B,
  eq. 15-23), projected on the axes of ``R_d``. The force is limited like a
  flight stack does it (:mod:`offboard.control.saturation`) and the mass is the
  online estimate when the hover-thrust estimator is enabled (§VIII-D).
* **Attitude law** (:func:`attitude_moments`, eq. 54-59) in the autopilot
  simulator's 1 kHz inner loop, and in the tests' closed loops.

Frames: world ENU (a3 up), body FLU (b3 up), ``R`` body -> world. Angular
velocities are body coordinates: ``omega`` is ^B Omega^B, ``omega_d`` is
^D Omega^D (desired frame coordinates, as eq. 58).

Note on eq. (59): the paper prints the last term as
``J (Omega^ R^T R_d Omega_d - R^T R_d Omega_d)``; the second ``Omega_d`` is the
desired angular *acceleration* ^D Omega_d' as in Lee et al. (eq. 16 there); that
is what is implemented.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.config import VehicleParams
from offboard.control.base import flat_feedforward, quat_from_rotmat
from offboard.control.gains import ControllerGains
from offboard.control.saturation import clamp, limit_thrust_vector
from offboard.control.thrust import ThrustModel, hover_estimator_for
from offboard.types import AttitudeThrust, FlatOutput, VehicleState

__all__ = ["attitude_errors", "attitude_moments", "desired_rotation", "SE3Controller"]


def attitude_errors(
    R: np.ndarray, R_d: np.ndarray, omega: np.ndarray, omega_d: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """The error function and errors on SO(3), eq. (54), (57), (58).

    Args:
        R: attitude, body -> world, (3, 3).
        R_d: desired attitude, desired -> world, (3, 3).
        omega: ^B Omega^B, body FLU, rad/s.
        omega_d: ^D Omega^D, desired-frame coordinates, rad/s.

    Returns:
        ``(psi, e_R, e_Omega)``: ``psi = 1/2 tr(I - R_d^T R)`` (= 1 - cos(angle)),
        ``e_R = 1/2 (R_d^T R - R^T R_d)^vee`` (rad-like, body), and
        ``e_Omega = omega - R^T R_d omega_d`` (rad/s, body).
    """
    R = np.asarray(R, dtype=float)
    R_d = np.asarray(R_d, dtype=float)
    E = R_d.T @ R
    psi = 0.5 * (3.0 - float(np.trace(E)))
    S = E - E.T
    e_R = 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
    e_omega = np.asarray(omega, dtype=float) - E.T @ np.asarray(omega_d, dtype=float)
    return psi, e_R, e_omega


def _per_axis(k) -> tuple[float, float, float]:
    """A gain given as a float, a 0-d array or three values, as three floats."""
    if isinstance(k, np.ndarray):
        if k.ndim == 0:
            v = float(k)
            return v, v, v
        return tuple(k.tolist())
    if isinstance(k, (int, float)):
        v = float(k)
        return v, v, v
    return tuple(k)


def attitude_moments(
    R: np.ndarray,
    omega_flu_rad_s,
    R_d: np.ndarray,
    omega_d_flu_rad_s,
    omega_d_dot_flu_rad_s2,
    inertia_kg_m2: np.ndarray,
    k_R,
    k_Omega,
) -> np.ndarray:
    """Moments [u2, u3, u4] (N m, body FLU) of the attitude law, eq. (59).

    ``M = -k_R e_R - k_Omega e_Omega + Omega x J Omega
    - J (Omega^ R^T R_d Omega_d - R^T R_d Omega_d')``, with e_R, e_Omega of
    eq. (57-58). Exponentially stable for ``Psi(0) < 2`` and the rate bound of
    eq. (60).

    Args:
        R: attitude, body -> world, (3, 3).
        omega_flu_rad_s: ^B Omega^B, rad/s, (3,).
        R_d: desired attitude, desired -> world, (3, 3).
        omega_d_flu_rad_s: ^D Omega^D in the desired frame, rad/s, (3,).
        omega_d_dot_flu_rad_s2: its derivative, desired frame, rad/s^2, (3,).
        inertia_kg_m2: J, (3, 3), body axes.
        k_R: attitude gain, N m/rad: a float or one per body axis (3,).
        k_Omega: rate gain, N m s/rad: a float or one per body axis (3,).

    Runs on plain floats (about 40 multiply-adds): the simulator calls it at 1 kHz.
    """
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = R.tolist()
    (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = R_d.tolist()
    w1, w2, w3 = omega_flu_rad_s.tolist() if isinstance(omega_flu_rad_s, np.ndarray) else omega_flu_rad_s
    o1, o2, o3 = omega_d_flu_rad_s.tolist() if isinstance(omega_d_flu_rad_s, np.ndarray) else omega_d_flu_rad_s
    p1, p2, p3 = (
        omega_d_dot_flu_rad_s2.tolist() if isinstance(omega_d_dot_flu_rad_s2, np.ndarray) else omega_d_dot_flu_rad_s2
    )
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = inertia_kg_m2.tolist()
    kr1, kr2, kr3 = _per_axis(k_R)
    kw1, kw2, kw3 = _per_axis(k_Omega)

    # E = R_d^T R.
    e00 = d00 * a00 + d10 * a10 + d20 * a20
    e01 = d00 * a01 + d10 * a11 + d20 * a21
    e02 = d00 * a02 + d10 * a12 + d20 * a22
    e10 = d01 * a00 + d11 * a10 + d21 * a20
    e11 = d01 * a01 + d11 * a11 + d21 * a21
    e12 = d01 * a02 + d11 * a12 + d21 * a22
    e20 = d02 * a00 + d12 * a10 + d22 * a20
    e21 = d02 * a01 + d12 * a11 + d22 * a21
    e22 = d02 * a02 + d12 * a12 + d22 * a22
    # eq. (57): e_R = 1/2 (E - E^T)^vee.
    er1 = 0.5 * (e21 - e12)
    er2 = 0.5 * (e02 - e20)
    er3 = 0.5 * (e10 - e01)
    # R^T R_d = E^T applied to the desired rate and acceleration.
    v1 = e00 * o1 + e10 * o2 + e20 * o3
    v2 = e01 * o1 + e11 * o2 + e21 * o3
    v3 = e02 * o1 + e12 * o2 + e22 * o3
    c1 = e00 * p1 + e10 * p2 + e20 * p3
    c2 = e01 * p1 + e11 * p2 + e21 * p3
    c3 = e02 * p1 + e12 * p2 + e22 * p3
    # eq. (58).
    ew1, ew2, ew3 = w1 - v1, w2 - v2, w3 - v3
    # Omega x J Omega.
    jw1 = j00 * w1 + j01 * w2 + j02 * w3
    jw2 = j10 * w1 + j11 * w2 + j12 * w3
    jw3 = j20 * w1 + j21 * w2 + j22 * w3
    g1 = w2 * jw3 - w3 * jw2
    g2 = w3 * jw1 - w1 * jw3
    g3 = w1 * jw2 - w2 * jw1
    # Omega^ (R^T R_d Omega_d) - R^T R_d Omega_d'.
    h1 = w2 * v3 - w3 * v2 - c1
    h2 = w3 * v1 - w1 * v3 - c2
    h3 = w1 * v2 - w2 * v1 - c3
    # eq. (59).
    return np.array(
        [
            -kr1 * er1 - kw1 * ew1 + g1 - (j00 * h1 + j01 * h2 + j02 * h3),
            -kr2 * er2 - kw2 * ew2 + g2 - (j10 * h1 + j11 * h2 + j12 * h3),
            -kr3 * er3 - kw3 * ew3 + g3 - (j20 * h1 + j21 * h2 + j22 * h3),
        ]
    )


def desired_rotation(b3_des: np.ndarray, yaw_rad: float) -> np.ndarray:
    """``R_d = [b1 b2 b3]`` from a thrust direction and a yaw, eq. (11-13).

    ``b1 = (c2 x b3) / |c2 x b3|`` with ``c2 = (-sin psi, cos psi, 0)``, ``b2 = b3 x b1``.
    """
    b3 = np.asarray(b3_des, dtype=float)
    b3 = b3 / np.linalg.norm(b3)
    c2 = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    b1 = np.cross(c2, b3)
    n = np.linalg.norm(b1)
    if n < 1e-9:
        raise ValueError("b3_des is parallel to c2: heading undefined (eq. 11)")
    b1 /= n
    return np.column_stack([b1, np.cross(b3, b1), b3])


class SE3Controller:
    """Position law of the SE(3) controller, eq. (52-53), with eq. (8-23) feed-forward.

    Output: ``R_d`` (as a quaternion), ^D Omega^D and its derivative from the
    reference jerk and snap, u1 in N (and normalized with the vehicle's thrust
    model). No moments: the attitude law (:func:`attitude_moments`) runs in the
    autopilot.

    The feed-forward divides by the *reference's* thrust per mass ``|r''_d + g a3|``
    (not by the commanded ``|f| / m`` as Mellinger and Kumar's ``h_omega``); the two
    agree at zero error and the feed-forward is zero for a free-fall reference.

    Attributes:
        saturated: whether :func:`~offboard.control.saturation.limit_thrust_vector`
            changed the desired force at the last update (telemetry; no integrator uses it).
        hover_estimator: the online mass estimator, or ``None`` if disabled in the gains.
        thrust_model: newtons <-> the autopilot's normalized thrust command.
    """

    name = "se3"

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        g = gains.se3
        lim = gains.limits
        self.vehicle = vehicle
        self.gains = gains
        self.thrust_model = ThrustModel.from_config(gains.thrust_model)
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._kp = tuple(g.k_position_n_per_m.tolist())
        self._kd = tuple(g.k_velocity_n_s_per_m.tolist())
        self._tmin = lim.thrust_min_n
        self._tmax = lim.thrust_max_n
        self._rate_max = vehicle.max_body_rate_rad_s  # bound of the feed-forward body rates
        self._cos_tilt = math.cos(lim.max_tilt_rad)
        self._tan_tilt = math.tan(lim.max_tilt_rad)
        self._margin = lim.horizontal_thrust_margin_n
        self.hover_estimator = hover_estimator_for(vehicle, gains)
        self.saturated = False

    def reset(self) -> None:
        if self.hover_estimator is not None:
            self.hover_estimator.reset()
        self.saturated = False

    @property
    def mass_kg(self) -> float:
        """The mass the law uses now: the estimate if enabled, else the nominal one, kg."""
        return self.hover_estimator.mass_kg if self.hover_estimator is not None else self._m

    def update(self, t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust:
        """One step of eq. (52-53) and the feed-forward of §II-B.

        Args:
            t_s: time of ``state``, s.
            state: measured state (ENU/FLU).
            reference: flat outputs at ``t_s`` (position to snap, yaw and two derivatives).
        """
        px, py, pz = state.position_enu_m.tolist()
        vx, vy, vz = state.velocity_enu_m_s.tolist()
        qw, qx, qy, qz = state.attitude_q_enu_flu.tolist()
        rx, ry, rz = reference.position_m.tolist()
        rvx, rvy, rvz = reference.velocity_m_s.tolist()
        ax, ay, az = reference.acceleration_m_s2.tolist()
        jx, jy, jz = reference.jerk_m_s3.tolist()
        sx, sy, sz = reference.snap_m_s4.tolist()
        yaw = float(reference.yaw_rad)
        dyaw = float(reference.yaw_rate_rad_s)
        ddyaw = float(reference.yaw_acceleration_rad_s2)
        est = self.hover_estimator
        m = est.mass_kg if est is not None else self._m
        g = self._g
        kpx, kpy, kpz = self._kp
        kdx, kdy, kdz = self._kd

        # eq. (52), numerator: the desired force, world ENU, N.
        fx = kpx * (rx - px) + kdx * (rvx - vx) + m * ax
        fy = kpy * (ry - py) + kdy * (rvy - vy) + m * ay
        fz = kpz * (rz - pz) + kdz * (rvz - vz) + m * (az + g)
        fx, fy, fz, self.saturated = limit_thrust_vector(
            fx, fy, fz, self._cos_tilt, self._tan_tilt, self._tmin, self._tmax, self._margin
        )
        inv = 1.0 / math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx * inv, fy * inv, fz * inv

        # eq. (11-13): b1 = c2 x b3 / |c2 x b3|, b2 = b3 x b1 (b3z > 0 after the tilt limit).
        cpsi, spsi = math.cos(yaw), math.sin(yaw)
        b1x, b1y, b1z = cpsi * b3z, spsi * b3z, -spsi * b3y - cpsi * b3x
        inv = 1.0 / math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
        b1x, b1y, b1z = b1x * inv, b1y * inv, b1z * inv
        b2x = b3y * b1z - b3z * b1y
        b2y = b3z * b1x - b3x * b1z
        b2z = b3x * b1y - b3y * b1x

        # eq. (53): u1 = f . b3 with the measured b3 (third column of R(q)).
        cb3x = 2.0 * (qx * qz + qw * qy)
        cb3y = 2.0 * (qy * qz - qw * qx)
        cb3z = 1.0 - 2.0 * (qx * qx + qy * qy)
        u1 = clamp(fx * cb3x + fy * cb3y + fz * cb3z, self._tmin, self._tmax)

        # §II-B feed-forward on the axes of R_d (eq. 15-23), with u1/m = |r''_d + g a3|,
        # never below eps/m: a reference near free fall (which the planner's feasibility
        # check refuses, but a hand-made one may ask for) must not demand huge rates.
        tz = az + g
        tn = math.sqrt(ax * ax + ay * ay + tz * tz)
        if tn > 1e-6:
            w1, w2, w3, dw1, dw2, dw3 = flat_feedforward(
                b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z, cpsi, spsi, max(tn, self._tmin / m),
                jx, jy, jz, sx, sy, sz, dyaw, ddyaw,
            )
            # Nothing faster than the vehicle's body-rate limit is fed forward (scaled as a vector).
            wn = math.sqrt(w1 * w1 + w2 * w2 + w3 * w3)
            if wn > self._rate_max:
                k = self._rate_max / wn
                w1, w2, w3, dw1, dw2, dw3 = w1 * k, w2 * k, w3 * k, dw1 * k, dw2 * k, dw3 * k
        else:  # a free-fall reference has no thrust direction to differentiate
            w1 = w2 = w3 = dw1 = dw2 = dw3 = 0.0

        if est is not None:
            est.update(t_s, vz, cb3z, u1)

        out = np.array((*quat_from_rotmat(b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z), w1, w2, w3, dw1, dw2, dw3))
        return AttitudeThrust(out[0:4], out[4:7], out[7:10], u1, self.thrust_model.newtons_to_normalized(u1))
