"""LQR about hover (paper §IV-B, eq. 47-51), full-state and cascade forms.

Model (eq. 47): ``q = [r, r', (roll, pitch, yaw), Omega]`` and ``u = [u1, u2, u3, u4]``
linearized at hover with heading psi: ``r''_x = g (s roll + c pitch)``,
``r''_y = g (-c roll + s pitch)``, ``r''_z = du1 / m``, Euler rates = Omega
(small angles), ``Omega' = J^-1 [u2, u3, u4]``.

Weights (eq. 50-51): Bryson's rule. ``R = diag(u_max^-2)`` with ``u1_max`` the
thrust room around hover (``min(T_max - m g, m g - eps)``) and ``u2..u4_max``
the largest moments the mixer can make within the rotor-speed limits;
``Q = q_r_scale * diag(x_max^-2)`` with roll/pitch bounded by the vehicle's
tilt limit, rates by its body-rate limit, and position, velocity and yaw errors
from ``[lqr]`` of the gains file. ``q_r_scale`` is the one tuning knob (§VIII-B).
Gains from ``scipy.linalg.solve_continuous_are``, once, at construction.

Heading: with position and velocity errors expressed in the heading frame C of
the reference yaw (``Rz(-psi)``), ``A(psi)`` becomes ``A(0)`` exactly (and B does
not change), so one gain ``K(0)`` serves every heading: ``K(psi) = K(0) T(psi)``.
The cost is thereby defined in the heading frame.

* :class:`LQRFullStateController` (``lqr_full``): eq. (48) for thrust *and* moments
  (the simulator's inner loop, or a flight stack taking moments), with the
  flatness inputs (eq. 10, 24) as feed-forward.
* :class:`LQRController` (``lqr``): the translational subsystem of eq. (47) with
  roll, pitch and u1 as inputs (the eq. 38 model), giving attitude + thrust
  setpoints for offboard use; tilt limit with altitude priority as in the PID.
* :class:`LQRAttitudeController`: the rotational block of eq. (47) alone, moments
  from an attitude setpoint (an autopilot's inner loop, like eq. 46 for the PID).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from offboard.config import VehicleParams
from offboard.control.base import (
    euler_zyx_from_quat,
    flat_feedforward,
    quat_from_euler_zyx,
    quat_from_rotmat,
    reference_feedforward,
    wrap_pi,
)
from offboard.control.gains import ControllerGains
from offboard.control.saturation import limit_tilt_roll_pitch
from offboard.control.thrust import ThrustModel, hover_estimator_for
from offboard.types import AttitudeThrust, FlatOutput, VehicleState

__all__ = [
    "hover_linearization",
    "translational_model",
    "input_limits",
    "full_state_weights",
    "translational_weights",
    "lqr_gain",
    "attitude_model",
    "attitude_weights",
    "LQRController",
    "LQRFullStateController",
    "LQRAttitudeController",
]


def hover_linearization(vehicle: VehicleParams, yaw_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of eq. (47): 12 states ``[r, r', roll, pitch, yaw, Omega]``, 4 inputs ``[u1, u2, u3, u4]``."""
    g = vehicle.gravity_m_s2
    s, c = math.sin(yaw_rad), math.cos(yaw_rad)
    A = np.zeros((12, 12))
    A[0:3, 3:6] = np.eye(3)
    A[3, 6], A[3, 7] = g * s, g * c
    A[4, 6], A[4, 7] = -g * c, g * s
    A[6:9, 9:12] = np.eye(3)
    B = np.zeros((12, 4))
    B[5, 0] = 1.0 / vehicle.mass_kg
    B[9:12, 1:4] = np.linalg.inv(vehicle.inertia_kg_m2)
    return A, B


def translational_model(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the eq. (38) subsystem in the heading frame: states ``[r_c, r_c']``, inputs ``[roll, pitch, du1]``."""
    g = vehicle.gravity_m_s2
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((6, 3))
    B[3, 1] = g  # x_c'' = g pitch
    B[4, 0] = -g  # y_c'' = -g roll
    B[5, 2] = 1.0 / vehicle.mass_kg
    return A, B


def input_limits(vehicle: VehicleParams, gains: ControllerGains) -> np.ndarray:
    """Bryson bounds of eq. (51): ``[u1_max, u2_max, u3_max, u4_max]``, N and N m.

    ``u1_max``: thrust room about hover; ``u2..u4_max``: the largest moment about
    each body axis the mixer (eq. 3) can make with rotor speeds in their limits.
    """
    lim = gains.limits
    mg = vehicle.hover_thrust_n
    u1 = min(lim.thrust_max_n - mg, mg - lim.thrust_min_n)
    w2_min, w2_max = vehicle.rotor_speed_min_rad_s**2, vehicle.rotor_speed_max_rad_s**2
    rows = vehicle.mixer[1:4]
    moments = np.clip(rows, 0.0, None).sum(axis=1) * w2_max + np.clip(rows, None, 0.0).sum(axis=1) * w2_min
    return np.concatenate([[u1], moments])


def full_state_weights(vehicle: VehicleParams, gains: ControllerGains) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` for the 12-state model by Bryson's rule (eq. 51), Q scaled by ``q_r_scale``."""
    lq = gains.lqr
    tilt = vehicle.max_tilt_rad
    rate = vehicle.max_body_rate_rad_s
    x_max = np.concatenate(
        [
            lq.max_position_error_m,
            lq.max_velocity_error_m_s,
            [tilt, tilt, lq.max_yaw_error_rad],
            [rate, rate, rate],
        ]
    )
    Q = lq.q_r_scale * np.diag(1.0 / x_max**2)
    R = np.diag(1.0 / input_limits(vehicle, gains) ** 2)
    return Q, R


def translational_weights(vehicle: VehicleParams, gains: ControllerGains) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` for the cascade's 6-state model: roll and pitch bounded by the tilt limit."""
    lq = gains.lqr
    x_max = np.concatenate([lq.max_position_error_m, lq.max_velocity_error_m_s])
    Q = lq.q_r_scale * np.diag(1.0 / x_max**2)
    tilt = gains.limits.max_tilt_rad
    u1 = input_limits(vehicle, gains)[0]
    R = np.diag(1.0 / np.array([tilt, tilt, u1]) ** 2)
    return Q, R


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``K = R^-1 B^T P`` with P from ``P A + A^T P + Q - P B R^-1 B^T P = 0`` (ARE, §IV-B)."""
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


_PI = math.pi
_TWO_PI = 2.0 * math.pi

# Non-zero columns of each row of the full-state K when the model decouples:
# u1 <- (z, vz); u2 <- (y, vy, roll, wx); u3 <- (x, vx, pitch, wy); u4 <- (yaw, wz).
_BLOCKS = ((2, 5), (1, 4, 6, 9), (0, 3, 7, 10), (8, 11))


class LQRController:
    """Cascade LQR: position errors -> roll, pitch, thrust setpoints (eq. 38, 47-51)."""

    name = "lqr"

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        lim = gains.limits
        self.vehicle = vehicle
        self.gains = gains
        self.thrust_model = ThrustModel.from_config(gains.thrust_model)
        A, B = translational_model(vehicle)
        Q, R = translational_weights(vehicle, gains)
        self.K = lqr_gain(A, B, Q, R)  # (3, 6): [roll, pitch, du1] from [e_c, e_c']
        self._K = tuple(tuple(row) for row in self.K.tolist())
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._tmin = lim.thrust_min_n
        self._tmax = lim.thrust_max_n
        self._max_tilt = lim.max_tilt_rad
        self.hover_estimator = hover_estimator_for(vehicle, gains)

    def reset(self) -> None:
        if self.hover_estimator is not None:
            self.hover_estimator.reset()

    def update(self, t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust:
        """``[roll, pitch, du1] = K (q_des - q)`` plus the flatness feed-forward."""
        px, py, pz = state.position_enu_m.tolist()
        vx, vy, vz = state.velocity_enu_m_s.tolist()
        qw, qx, qy, qz = state.attitude_q_enu_flu.tolist()
        rx, ry, rz = reference.position_m.tolist()
        rvx, rvy, rvz = reference.velocity_m_s.tolist()
        ax, ay, az = reference.acceleration_m_s2.tolist()
        yaw = float(reference.yaw_rad)
        est = self.hover_estimator
        m = est.mass_kg if est is not None else self._m
        g = self._g
        cpsi, spsi = math.cos(yaw), math.sin(yaw)
        # Errors in the heading frame C: Rz(-psi) e (see the module docstring).
        ex, ey, evx, evy = rx - px, ry - py, rvx - vx, rvy - vy
        e0, e1, e2 = cpsi * ex + spsi * ey, cpsi * ey - spsi * ex, rz - pz
        e3, e4, e5 = cpsi * evx + spsi * evy, cpsi * evy - spsi * evx, rvz - vz
        (k00, k01, k02, k03, k04, k05), (k10, k11, k12, k13, k14, k15), (k20, k21, k22, k23, k24, k25) = self._K
        # Feed-forward from the reference acceleration (eq. 41-42), then the LQR correction.
        roll = (ax * spsi - ay * cpsi) / g + k00 * e0 + k01 * e1 + k02 * e2 + k03 * e3 + k04 * e4 + k05 * e5
        pitch = (ax * cpsi + ay * spsi) / g + k10 * e0 + k11 * e1 + k12 * e2 + k13 * e3 + k14 * e4 + k15 * e5
        du1 = k20 * e0 + k21 * e1 + k22 * e2 + k23 * e3 + k24 * e4 + k25 * e5
        roll, pitch, _ = limit_tilt_roll_pitch(roll, pitch, self._max_tilt)
        u1 = (m * (az + g) + du1) / (math.cos(roll) * math.cos(pitch))
        u1 = self._tmin if u1 < self._tmin else self._tmax if u1 > self._tmax else u1

        jx, jy, jz = reference.jerk_m_s3.tolist()
        sx, sy, sz = reference.snap_m_s4.tolist()
        ff = reference_feedforward(
            ax, ay, az, jx, jy, jz, sx, sy, sz, cpsi, spsi,
            float(reference.yaw_rate_rad_s), float(reference.yaw_acceleration_rad_s2), g,
        )  # fmt: skip

        if est is not None:
            est.update(t_s, vz, 1.0 - 2.0 * (qx * qx + qy * qy), u1)

        out = np.array((*quat_from_euler_zyx(roll, pitch, yaw), *ff))
        return AttitudeThrust(out[0:4], out[4:7], out[7:10], u1, self.thrust_model.newtons_to_normalized(u1))


class LQRFullStateController:
    """Full-state LQR, eq. (48): ``u = K (q_des - q) + u_ff`` for thrust and moments.

    ``q_des`` is the flat state of the reference (eq. 9-21); ``u_ff`` its inputs
    (eq. 10, 24), which at hover is eq. (48)'s ``[m g, 0, 0, 0]``. Angle errors
    are wrapped (roll and yaw into [-pi, pi)). Thrust is kept in ``[eps, max]``.

    Attributes:
        K: the gain, (4, 12).
        block_gains: the non-zero entries of K per row when the model decouples into
            the z, y-roll, x-pitch and yaw loops (diagonal J), else ``None`` (dense path).
    """

    name = "lqr_full"

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        lim = gains.limits
        self.vehicle = vehicle
        self.gains = gains
        self.thrust_model = ThrustModel.from_config(gains.thrust_model)
        A, B = hover_linearization(vehicle, 0.0)
        Q, R = full_state_weights(vehicle, gains)
        self.K = lqr_gain(A, B, Q, R)  # (4, 12)
        self._K = tuple(tuple(row) for row in self.K.tolist())
        # With a diagonal J and diagonal weights the model splits into four independent loops
        # (z; y-roll; x-pitch; yaw), and so does K: then 12 products replace 48.
        mask = np.zeros((4, 12), dtype=bool)
        for row, cols in enumerate(_BLOCKS):
            mask[row, list(cols)] = True
        J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        diagonal_j = bool(np.all(J == np.diag(np.diag(J))))
        small = diagonal_j and np.abs(self.K[~mask]).max() <= 1e-9 * np.abs(self.K).max()
        self._J_diag = tuple(np.diag(J).tolist())
        self.block_gains = tuple(tuple(self.K[r, list(c)].tolist()) for r, c in enumerate(_BLOCKS)) if small else None
        self._J = tuple(tuple(row) for row in np.asarray(vehicle.inertia_kg_m2, dtype=float).tolist())
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._tmin = lim.thrust_min_n
        self._tmax = lim.thrust_max_n
        self.hover_estimator = hover_estimator_for(vehicle, gains)

    def reset(self) -> None:
        if self.hover_estimator is not None:
            self.hover_estimator.reset()

    def update(self, t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust:
        """Thrust and moments of eq. (48) about the reference's flat state."""
        px, py, pz = state.position_enu_m.tolist()
        vx, vy, vz = state.velocity_enu_m_s.tolist()
        qw, qx, qy, qz = state.attitude_q_enu_flu.tolist()
        w1, w2, w3 = state.omega_flu_rad_s.tolist()
        rx, ry, rz = reference.position_m.tolist()
        rvx, rvy, rvz = reference.velocity_m_s.tolist()
        ax, ay, az = reference.acceleration_m_s2.tolist()
        jx, jy, jz = reference.jerk_m_s3.tolist()
        sx, sy, sz = reference.snap_m_s4.tolist()
        yaw_d = float(reference.yaw_rad)
        est = self.hover_estimator
        m = est.mass_kg if est is not None else self._m
        g = self._g
        cpsi, spsi = math.cos(yaw_d), math.sin(yaw_d)

        # Reference flat state: attitude (eq. 9-13, inline), then the
        # rates and accelerations of eq. (15-23). The two singular references get no
        # feed-forward rates (as base.reference_feedforward) instead of a division by zero.
        tz = az + g
        tn = math.sqrt(ax * ax + ay * ay + tz * tz)
        if tn > 1e-6:
            b3x, b3y, b3z = ax / tn, ay / tn, tz / tn
            b1x, b1y, b1z = cpsi * b3z, spsi * b3z, -spsi * b3y - cpsi * b3x
            n = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
            if n > 1e-9:
                b1x, b1y, b1z = b1x / n, b1y / n, b1z / n
            else:  # b3 along c2 (eq. 11): no heading; b1 = c1, its limit as b3 tips up to c2
                b1x, b1y, b1z = cpsi, spsi, 0.0
            b2x, b2y, b2z = b3y * b1z - b3z * b1y, b3z * b1x - b3x * b1z, b3x * b1y - b3y * b1x
            if n > 1e-9:
                rw1, rw2, rw3, dw1, dw2, dw3 = flat_feedforward(
                    b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z, cpsi, spsi, tn, jx, jy, jz, sx, sy, sz,
                    float(reference.yaw_rate_rad_s), float(reference.yaw_acceleration_rad_s2),
                )  # fmt: skip
            else:
                rw1 = rw2 = rw3 = dw1 = dw2 = dw3 = 0.0
        else:  # free-fall reference (eq. 9): level at the reference yaw, no feed-forward
            b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z = cpsi, spsi, 0.0, -spsi, cpsi, 0.0, 0.0, 0.0, 1.0
            tn = rw1 = rw2 = rw3 = dw1 = dw2 = dw3 = 0.0
        roll_d = math.atan2(b2z, b3z)
        pitch_d = -math.asin(-1.0 if b1z < -1.0 else 1.0 if b1z > 1.0 else b1z)
        # Z-Y-X angles of the measured attitude (as euler_zyx_from_quat, inlined).
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        sp = 2.0 * (qw * qy - qx * qz)
        pitch = math.asin(1.0 if sp > 1.0 else -1.0 if sp < -1.0 else sp)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))

        # q_des - q, position and velocity in the heading frame C (module docstring).
        ex, ey, evx, evy = rx - px, ry - py, rvx - vx, rvy - vy
        e0, e1, e2 = cpsi * ex + spsi * ey, cpsi * ey - spsi * ex, rz - pz
        e3, e4, e5 = cpsi * evx + spsi * evy, cpsi * evy - spsi * evx, rvz - vz
        # Roll and yaw errors wrapped into [-pi, pi) (wrap_pi, inlined).
        e6 = (roll_d - roll + _PI) % _TWO_PI - _PI
        e7 = pitch_d - pitch
        e8 = (yaw_d - yaw + _PI) % _TWO_PI - _PI
        e9, e10, e11 = rw1 - w1, rw2 - w2, rw3 - w3
        blocks = self.block_gains
        if blocks is not None:
            (a2, a5), (b1, b4, b6, b9), (c0, c3, c7, c10), (d8, d11) = blocks
            du = (
                a2 * e2 + a5 * e5,
                b1 * e1 + b4 * e4 + b6 * e6 + b9 * e9,
                c0 * e0 + c3 * e3 + c7 * e7 + c10 * e10,
                d8 * e8 + d11 * e11,
            )
        else:
            du = [
                k0 * e0 + k1 * e1 + k2 * e2 + k3 * e3 + k4 * e4 + k5 * e5
                + k6 * e6 + k7 * e7 + k8 * e8 + k9 * e9 + k10 * e10 + k11 * e11
                for (k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11) in self._K
            ]  # fmt: skip
        u1 = m * tn + du[0]
        u1 = self._tmin if u1 < self._tmin else self._tmax if u1 > self._tmax else u1
        # eq. (24) feed-forward: J Omega_d' + Omega_d x J Omega_d.
        if blocks is not None:  # diagonal J
            j00, j11, j22 = self._J_diag
            jw1, jw2, jw3 = j00 * rw1, j11 * rw2, j22 * rw3
            m1 = du[1] + j00 * dw1 + rw2 * jw3 - rw3 * jw2
            m2 = du[2] + j11 * dw2 + rw3 * jw1 - rw1 * jw3
            m3 = du[3] + j22 * dw3 + rw1 * jw2 - rw2 * jw1
        else:
            (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._J
            jw1 = j00 * rw1 + j01 * rw2 + j02 * rw3
            jw2 = j10 * rw1 + j11 * rw2 + j12 * rw3
            jw3 = j20 * rw1 + j21 * rw2 + j22 * rw3
            m1 = du[1] + j00 * dw1 + j01 * dw2 + j02 * dw3 + rw2 * jw3 - rw3 * jw2
            m2 = du[2] + j10 * dw1 + j11 * dw2 + j12 * dw3 + rw3 * jw1 - rw1 * jw3
            m3 = du[3] + j20 * dw1 + j21 * dw2 + j22 * dw3 + rw1 * jw2 - rw2 * jw1

        if est is not None:
            est.update(t_s, vz, 1.0 - 2.0 * (qx * qx + qy * qy), u1)

        out = np.array((*quat_from_rotmat(b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z), rw1, rw2, rw3, dw1, dw2, dw3, m1, m2, m3))
        return AttitudeThrust(
            out[0:4], out[4:7], out[7:10], u1, self.thrust_model.newtons_to_normalized(u1), out[10:13]
        )


def attitude_model(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the rotational block of eq. (47): states ``[roll, pitch, yaw, Omega]``, inputs ``[u2, u3, u4]``."""
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    B = np.zeros((6, 3))
    B[3:6, :] = np.linalg.inv(vehicle.inertia_kg_m2)
    return A, B


def attitude_weights(vehicle: VehicleParams, gains: ControllerGains) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` of the rotational block by Bryson's rule, the bounds of :func:`full_state_weights`,
    Q scaled by ``attitude_q_r_scale`` instead of ``q_r_scale``."""
    Q, R = full_state_weights(vehicle, gains)
    Q = Q[6:12, 6:12] * (gains.lqr.attitude_q_r_scale / gains.lqr.q_r_scale)
    return Q, R[1:4, 1:4]


class LQRAttitudeController:
    """LQR on the rotational block of eq. (47): moments from an attitude setpoint (an autopilot inner loop).

    ``[u2, u3, u4] = K [wrap(gamma_des - gamma), Omega_des - Omega] + J Omega_des'`` with Z-Y-X
    Euler angles (roll and yaw errors wrapped), the same interface as
    :class:`offboard.control.pid.PIDAttitudeController` so a simulator can pick
    SE(3), PID or LQR for its attitude loop.
    """

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        A, B = attitude_model(vehicle)
        Q, R = attitude_weights(vehicle, gains)
        self.K = lqr_gain(A, B, Q, R)  # (3, 6)
        self._J = np.asarray(vehicle.inertia_kg_m2, dtype=float)

    def reset(self) -> None:
        """No memory: nothing to forget."""

    def update(
        self,
        t_s: float,
        attitude_q_enu_flu: np.ndarray,
        omega_flu_rad_s: np.ndarray,
        setpoint: AttitudeThrust,
    ) -> np.ndarray:
        """Moments [u2, u3, u4], N m, FLU, for the measured attitude and a setpoint."""
        roll, pitch, yaw = euler_zyx_from_quat(*attitude_q_enu_flu.tolist())
        roll_d, pitch_d, yaw_d = euler_zyx_from_quat(*setpoint.attitude_q_enu_flu.tolist())
        e = np.array(
            [wrap_pi(roll_d - roll), pitch_d - pitch, wrap_pi(yaw_d - yaw), *(setpoint.body_rate_flu_rad_s - omega_flu_rad_s)]
        )
        return self.K @ e + self._J @ setpoint.angular_acceleration_flu_rad_s2
