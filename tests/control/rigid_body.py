"""Small rigid-body quadrotor simulator for the control tests (not a test module).

RK4 on eq. (4-5) with quaternion kinematics ``q' = 1/2 q (0, Omega)`` and
renormalization after every step, zero-order hold on the inputs, plain floats
for speed. Rotor limits: the inputs ``[u1, u2, u3, u4]`` are mapped to squared
rotor speeds with the inverse mixer (eq. 3) and kept within the rotor-speed
limits with PX4's mixer priorities (thrust lowered first, or raised with
airmode, then roll/pitch scaled, yaw last), then mapped back. Airmode is on by
default: without it a vehicle commanded to the least thrust eps (§VI) has
almost no moment left, and no attitude law can turn it over.

:func:`simulate` runs the same cascade as the flight app + autopilot: a
position-level controller at the mocap rate whose AttitudeThrust goes through
the thrust model (normalized and back, as the autopilot reads it) into an
inner attitude loop at 1 kHz (the SE(3) attitude law or the PID attitude law),
or, for full-state controllers, their moments applied directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from offboard.config import VehicleParams
from offboard.control.gains import ControllerGains
from offboard.control.lqr import LQRAttitudeController
from offboard.control.pid import PIDAttitudeController
from offboard.control.se3 import attitude_errors, attitude_moments
from offboard.control.thrust import ThrustModel
from offboard.frames import quat_to_rotmat
from offboard.types import AttitudeThrust, FlatOutput, VehicleState


def _fit_scale(level, delta, lo: float, hi: float) -> float:
    """Largest k in [0, 1] with lo <= level + k delta <= hi for every rotor."""
    k = 1.0
    for a, d in zip(level, delta):
        if d > 0.0:
            k = min(k, max(0.0, (hi - a) / d))
        elif d < 0.0:
            k = min(k, max(0.0, (a - lo) / -d))
    return k


class RigidBody:
    """Quadrotor rigid body (eq. 4-5), world ENU, body FLU; ``mass_kg`` may change in flight."""

    def __init__(self, vehicle: VehicleParams, position_m, velocity_m_s=(0, 0, 0), q=(1, 0, 0, 0), omega=(0, 0, 0),
                 rotor_limits: bool = True, airmode: bool = True) -> None:  # fmt: skip
        self.vehicle = vehicle
        self.mass_kg = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        J = np.asarray(vehicle.inertia_kg_m2)
        assert np.allclose(J, np.diag(np.diag(J))), "the test integrator assumes a diagonal inertia"
        self.Jd = tuple(np.diag(J).tolist())
        self.rotor_limits = rotor_limits
        self.airmode = airmode
        self.mixer = vehicle.mixer
        self.mixer_inv = np.linalg.inv(self.mixer)
        self._mixer_inv_rows = tuple(tuple(r) for r in self.mixer_inv.tolist())
        self._mixer_rows = tuple(tuple(r) for r in self.mixer.tolist())
        self.w2_min = vehicle.rotor_speed_min_rad_s**2
        self.w2_max = vehicle.rotor_speed_max_rad_s**2
        qn = np.asarray(q, dtype=float)
        qn = qn / np.linalg.norm(qn)
        self.x = [*map(float, position_m), *map(float, velocity_m_s), *qn.tolist(), *map(float, omega)]

    def _deriv(self, x, u1, m1, m2, m3):
        _, _, _, vx, vy, vz, qw, qx, qy, qz, w1, w2, w3 = x
        a = u1 / self.mass_kg
        b3x = 2.0 * (qx * qz + qw * qy)
        b3y = 2.0 * (qy * qz - qw * qx)
        b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
        jx, jy, jz = self.Jd
        return (
            vx, vy, vz,
            a * b3x, a * b3y, a * b3z - self.g,
            0.5 * (-qx * w1 - qy * w2 - qz * w3),
            0.5 * (qw * w1 + qy * w3 - qz * w2),
            0.5 * (qw * w2 + qz * w1 - qx * w3),
            0.5 * (qw * w3 + qx * w2 - qy * w1),
            (m1 - (w2 * jz * w3 - w3 * jy * w2)) / jx,
            (m2 - (w3 * jx * w1 - w1 * jz * w3)) / jy,
            (m3 - (w1 * jy * w2 - w2 * jx * w1)) / jz,
        )  # fmt: skip

    def saturate(self, u1: float, moments) -> tuple[float, float, float, float]:
        """Inputs the rotors can make (eq. 3), with PX4's priorities when a rotor saturates.

        As PX4's mixer (ControlAllocationSequentialDesaturation): thrust is lowered
        to make room at the top; with ``airmode`` (PX4 MC_AIRMODE = roll/pitch) it
        may also rise to make room at the bottom, without it roll and pitch are
        scaled down instead; yaw gets what is left.
        """
        m1, m2, m3 = (float(x) for x in moments)
        if not self.rotor_limits:
            return float(u1), m1, m2, m3
        lo, hi = self.w2_min, self.w2_max
        cols = self._mixer_inv_rows
        base = [r[0] * u1 for r in cols]
        rp = [r[1] * m1 + r[2] * m2 for r in cols]
        yaw = [r[3] * m3 for r in cols]
        spread = max(rp) - min(rp)
        if spread > hi - lo:  # more differential than the rotors span: scale roll/pitch
            k = (hi - lo) / spread
            rp = [x * k for x in rp]
        over = max(b + x for b, x in zip(base, rp)) - hi
        if over > 0.0:  # thrust is lowered to make room at the top
            base = [b - over for b in base]
        if self.airmode:  # MC_AIRMODE roll/pitch: thrust may also rise to make room at the bottom
            under = lo - min(b + x for b, x in zip(base, rp))
            if under > 0.0:
                base = [b + under for b in base]
        base = [lo if b < lo else hi if b > hi else b for b in base]
        k = _fit_scale(base, rp, lo, hi)  # what still does not fit: roll/pitch give way
        level = [b + k * x for b, x in zip(base, rp)]
        k = _fit_scale(level, yaw, lo, hi)
        w2 = [a + k * y for a, y in zip(level, yaw)]
        w2 = [lo if w < lo else hi if w > hi else w for w in w2]
        return tuple(sum(c * w for c, w in zip(row, w2)) for row in self._mixer_rows)

    def step(self, dt: float, u1: float, moments) -> None:
        u1, m1, m2, m3 = self.saturate(u1, moments)
        x = self.x
        k1 = self._deriv(x, u1, m1, m2, m3)
        k2 = self._deriv([a + 0.5 * dt * b for a, b in zip(x, k1)], u1, m1, m2, m3)
        k3 = self._deriv([a + 0.5 * dt * b for a, b in zip(x, k2)], u1, m1, m2, m3)
        k4 = self._deriv([a + dt * b for a, b in zip(x, k3)], u1, m1, m2, m3)
        x = [a + dt / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        n = 1.0 / math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
        x[6:10] = [c * n for c in x[6:10]]
        self.x = x

    @property
    def position(self) -> np.ndarray:
        return np.array(self.x[0:3])

    @property
    def quaternion(self) -> np.ndarray:
        return np.array(self.x[6:10])

    @property
    def omega(self) -> np.ndarray:
        return np.array(self.x[10:13])

    def state(self, t_s: float) -> VehicleState:
        x = self.x
        return VehicleState(t_s, np.array(x[0:3]), np.array(x[3:6]), np.array(x[6:10]), np.array(x[10:13]))


@dataclass
class SimLog:
    """Time series of one closed-loop run (arrays over the outer-loop ticks)."""

    t_s: list = field(default_factory=list)
    position_m: list = field(default_factory=list)
    reference_m: list = field(default_factory=list)
    psi: list = field(default_factory=list)  # attitude error function vs the reference attitude R_d
    thrust_n: list = field(default_factory=list)
    q: list = field(default_factory=list)

    def arrays(self) -> "SimLog":
        return SimLog(*(np.asarray(v) for v in (self.t_s, self.position_m, self.reference_m, self.psi,
                                                self.thrust_n, self.q)))  # fmt: skip

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(np.asarray(self.position_m) - np.asarray(self.reference_m), axis=1)

    @property
    def tilt_rad(self) -> np.ndarray:
        q = np.asarray(self.q)
        return np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0))


def simulate(
    vehicle: VehicleParams,
    gains: ControllerGains,
    controller,
    reference: Callable[[float], FlatOutput],
    t_end_s: float,
    body: RigidBody,
    *,
    outer_rate_hz: float = 100.0,
    inner_rate_hz: float = 1000.0,
    inner: str = "se3",
    mass_schedule: Callable[[float], float] | None = None,
) -> SimLog:
    """Fly ``controller`` on ``body`` along ``reference`` for ``t_end_s`` seconds.

    Args:
        inner: ``"se3"`` (eq. 59 attitude law), ``"pid"`` (eq. 46), ``"lqr"`` (rotational
            block of eq. 47) or ``"direct"``
            (apply the controller's own moments: full-state LQR; then it runs at
            ``inner_rate_hz``).
        mass_schedule: true mass as a function of time (a grasped payload), kg.
    """
    thrust_model = ThrustModel.from_config(gains.thrust_model)
    J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    kR, kW = gains.se3.k_attitude_n_m_per_rad, gains.se3.k_omega_n_m_s_per_rad
    att_loop = {"pid": PIDAttitudeController, "lqr": LQRAttitudeController}.get(inner)
    att_loop = att_loop(vehicle, gains) if att_loop is not None else None
    dt = 1.0 / inner_rate_hz
    n_steps = int(round(t_end_s * inner_rate_hz))
    log_every = int(round(inner_rate_hz / outer_rate_hz))  # the log is at the outer rate in every mode
    ratio = 1 if inner == "direct" else log_every  # inner steps per controller update
    log = SimLog()
    sp: AttitudeThrust | None = None
    R_d = None
    for k in range(n_steps + 1):
        t = k * dt
        if mass_schedule is not None:
            body.mass_kg = mass_schedule(t)
        state = body.state(t)
        if k % ratio == 0:
            ref = reference(t)
            sp = controller.update(t, state, ref)
            R_d = quat_to_rotmat(sp.attitude_q_enu_flu)
            if k % log_every == 0:
                R = quat_to_rotmat(state.attitude_q_enu_flu)
                log.t_s.append(t)
                log.position_m.append(state.position_enu_m)
                log.reference_m.append(np.asarray(ref.position_m, dtype=float))
                log.psi.append(attitude_errors(R, R_d, state.omega_flu_rad_s, sp.body_rate_flu_rad_s)[0])
                log.thrust_n.append(sp.thrust_n)
                log.q.append(state.attitude_q_enu_flu)
        if k == n_steps:
            break
        if inner == "direct":
            moments = sp.moments_flu_n_m
            u1 = sp.thrust_n
        else:
            u1 = thrust_model.normalized_to_newtons(sp.thrust_normalized)
            if inner == "se3":
                R = quat_to_rotmat(state.attitude_q_enu_flu)
                moments = attitude_moments(R, state.omega_flu_rad_s, R_d, sp.body_rate_flu_rad_s,
                                           sp.angular_acceleration_flu_rad_s2, J, kR, kW)  # fmt: skip
            else:
                moments = att_loop.update(t, state.attitude_q_enu_flu, state.omega_flu_rad_s, sp)
        body.step(dt, u1, moments)
    return log.arrays()
