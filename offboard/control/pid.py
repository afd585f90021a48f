"""PID cascade (paper §IV-A, eq. 38-46), hover-linearized.

* :class:`PIDController` (position level, the flight app): eq. (39) gives the
  desired acceleration from position, integral and velocity errors (plus the
  reference acceleration as feed-forward, as in the paper's ref. [6]); eq. (41-43)
  turn it into roll, pitch and yaw setpoints, eq. (44) into thrust. Body-rate and
  angular-acceleration feed-forward come from the flat outputs (§II-B).
* :class:`PIDAttitudeController` (attitude level, eq. 45-46): moments from
  Euler-angle errors, their integral and the body-rate error, plus the
  feed-forward ``J Omega_des'``.

Flight-stack details the paper leaves out:

* Tilt limit with altitude priority: the roll/pitch setpoint is limited to the
  maximum tilt (direction kept), and eq. (44) is divided by the commanded
  ``b3 . a3 = cos(roll) cos(pitch)`` so a tilted vehicle keeps its height
  (PX4 does the same projection); then ``eps <= u1 <= max`` (§VI).
* Anti-windup: conditional integration and a bound on each integral term. The x
  and y integrals stop, both, while the tilt limit acts (whatever the direction of
  the errors); the z integral stops while thrust saturates in the direction of the
  z error (at ``max`` with the vehicle too low, at ``eps`` with it too high).
* Angles across +-pi (the branch-cut remark of §IV-D): roll and yaw errors are
  wrapped into [-pi, pi), so a reference at 179 deg and a vehicle at -179 deg
  differ by 2 deg, not 358.

Frames: world ENU, body FLU, Z-Y-X Euler angles of eq. (14).
"""

from __future__ import annotations

import math

import numpy as np

from offboard.config import VehicleParams
from offboard.control.base import euler_zyx_from_quat, quat_from_euler_zyx, reference_feedforward, wrap_pi
from offboard.control.gains import ControllerGains
from offboard.control.saturation import limit_tilt_roll_pitch
from offboard.control.thrust import ThrustModel, hover_estimator_for
from offboard.types import AttitudeThrust, FlatOutput, VehicleState

__all__ = ["position_linearization", "PIDController", "PIDAttitudeController"]


def position_linearization(gravity_m_s2: float, yaw_rad: float, mass_kg: float) -> np.ndarray:
    """The 3x3 matrix of eq. (38): ``r'' = G(psi) [roll, pitch, u1] - g a3`` at hover.

    ``G = g [[s, c, 0], [-c, s, 0], [0, 0, 1/(m g)]]`` with ``s, c = sin psi, cos psi``.
    """
    s, c, g = math.sin(yaw_rad), math.cos(yaw_rad), gravity_m_s2
    return g * np.array([[s, c, 0.0], [-c, s, 0.0], [0.0, 0.0, 1.0 / (mass_kg * g)]])


class PIDController:
    """Position PID, eq. (39-44): attitude + thrust setpoints for the autopilot."""

    name = "pid"

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        p = gains.pid
        lim = gains.limits
        self.vehicle = vehicle
        self.gains = gains
        self.thrust_model = ThrustModel.from_config(gains.thrust_model)
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_m_s2
        self._kp = tuple(p.position_p_1_s2.tolist())
        self._ki = tuple(p.position_i_1_s3.tolist())
        self._kd = tuple(p.position_d_1_s.tolist())
        # |k_i * integral| <= limit  <=>  |integral| <= limit / k_i.
        self._int_max = tuple(
            (lim_i / k_i if k_i > 0.0 else 0.0)
            for lim_i, k_i in zip(p.position_integral_limit_m_s2.tolist(), self._ki)
        )
        self._tmin = lim.thrust_min_n
        self._tmax = lim.thrust_max_n
        self._max_tilt = lim.max_tilt_rad
        self.hover_estimator = hover_estimator_for(vehicle, gains)
        self.reset()

    def reset(self) -> None:
        self._ix = self._iy = self._iz = 0.0
        self._t_prev: float | None = None
        if self.hover_estimator is not None:
            self.hover_estimator.reset()

    @property
    def integral_m_s(self) -> tuple[float, float, float]:
        """Integrals of the position error, world ENU, m s."""
        return self._ix, self._iy, self._iz

    def update(self, t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust:
        """One step of eq. (39-44) with feed-forward; integrates over ``t_s - t_prev``."""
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
        kpx, kpy, kpz = self._kp
        kix, kiy, kiz = self._ki
        kdx, kdy, kdz = self._kd
        ex, ey, ez = rx - px, ry - py, rz - pz

        # eq. (39), plus the reference acceleration as feed-forward.
        accx = ax + kpx * ex + kix * self._ix + kdx * (rvx - vx)
        accy = ay + kpy * ey + kiy * self._iy + kdy * (rvy - vy)
        accz = az + kpz * ez + kiz * self._iz + kdz * (rvz - vz)
        # eq. (41-43).
        cpsi, spsi = math.cos(yaw), math.sin(yaw)
        roll = (accx * spsi - accy * cpsi) / g
        pitch = (accx * cpsi + accy * spsi) / g
        roll, pitch, tilt_limited = limit_tilt_roll_pitch(roll, pitch, self._max_tilt)
        # eq. (44), projected on the commanded b3 (altitude priority).
        u1 = m * (accz + g) / (math.cos(roll) * math.cos(pitch))
        thrust_low = u1 < self._tmin
        thrust_high = u1 > self._tmax
        if thrust_low:
            u1 = self._tmin
        elif thrust_high:
            u1 = self._tmax

        # Integrate (anti-windup: no integration into a saturated output).
        t_prev = self._t_prev
        if t_prev is not None:
            dt = t_s - t_prev
            if dt > 0.0:
                if not tilt_limited:
                    mx, my = self._int_max[0], self._int_max[1]
                    ix = self._ix + ex * dt
                    iy = self._iy + ey * dt
                    self._ix = mx if ix > mx else -mx if ix < -mx else ix
                    self._iy = my if iy > my else -my if iy < -my else iy
                if not ((thrust_high and ez > 0.0) or (thrust_low and ez < 0.0)):
                    mz = self._int_max[2]
                    iz = self._iz + ez * dt
                    self._iz = mz if iz > mz else -mz if iz < -mz else iz
        self._t_prev = t_s

        # Feed-forward rates from the flat outputs (§II-B), reference axes.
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


class PIDAttitudeController:
    """Attitude PID, eq. (45-46): moments from Euler-angle errors (the autopilot side).

    ``u_{i+1} = k_p (gamma_des - gamma) + k_i integral + k_d (Omega_des - Omega) + (J Omega_des')_i``
    with roll and yaw errors wrapped into [-pi, pi). The integral of each axis is
    bounded so that ``|k_i * integral| <= attitude_integral_limit_n_m``.
    """

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains) -> None:
        p = gains.pid
        self._kp = tuple(p.attitude_p_n_m_per_rad.tolist())
        self._ki = tuple(p.attitude_i_n_m_per_rad_s.tolist())
        self._kd = tuple(p.attitude_d_n_m_s_per_rad.tolist())
        self._int_max = tuple(
            (lim_i / k_i if k_i > 0.0 else 0.0) for lim_i, k_i in zip(p.attitude_integral_limit_n_m.tolist(), self._ki)
        )
        self._J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self.reset()

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._t_prev: float | None = None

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
        err = (wrap_pi(roll_d - roll), pitch_d - pitch, wrap_pi(yaw_d - yaw))
        t_prev = self._t_prev
        if t_prev is not None and t_s > t_prev:
            dt = t_s - t_prev
            for k in range(3):
                v = self._i[k] + err[k] * dt
                lim = self._int_max[k]
                self._i[k] = lim if v > lim else -lim if v < -lim else v
        self._t_prev = t_s
        rate_err = setpoint.body_rate_flu_rad_s - omega_flu_rad_s
        ff = self._J @ setpoint.angular_acceleration_flu_rad_s2  # eq. (45)
        return np.array(
            [
                self._kp[k] * err[k] + self._ki[k] * self._i[k] + self._kd[k] * float(rate_err[k]) + float(ff[k])
                for k in range(3)
            ]
        )
