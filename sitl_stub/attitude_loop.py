"""The stub autopilot's inner loops: attitude law and the hold/land/takeoff position loop.

Output is a wrench, collective thrust u1 (N) and body moments [u2, u3, u4]
(FLU, N m), for ``Quadrotor.step_wrench``.

Attitude laws (``[inner_loop] law`` in ``configs/sitl/*.toml``):

* ``se3`` (default): the geometric law of eq. (59) of the paper (Lee, Leok,
  McClamroch), via :func:`offboard.control.se3.attitude_moments`, with the
  errors of eq. (57) and (58). The gains are chosen per body axis as a
  second-order response: ``k_R = J wn^2``, ``k_Omega = 2 zeta wn J``.
* ``px4``: PX4's ``mc_att_control`` structure: a quaternion attitude error
  (Brescianini, Hehn, D'Andrea 2013; reduced attitude first, yaw weighted by
  ``MC_YAW_WEIGHT``) times ``MC_*_P`` gives a body-rate setpoint, then a rate
  PID (``mc_rate_control``) gives an angular acceleration, scaled by J plus the
  gyroscopic term into moments. PX4 outputs normalized torque; here the rate
  gains are in 1/s (angular acceleration per rate error) so the law is
  independent of the airframe.

The position loop is PX4's ``PositionControl`` cascade in miniature: P on
position to a velocity setpoint (limited), PI on velocity to an acceleration,
then the thrust vector ``m (a + g a3)`` with PX4's tilt limit, and the desired
attitude from b3 and the yaw (eq. 8-12 construction).

Pure numpy; no I/O, no clock (``dt_s`` is passed in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from offboard import frames
from offboard.config import Table, VehicleParams
from offboard.control.se3 import attitude_moments
from offboard.types import VehicleState
from sitl_stub.autopilot import AttitudeDemand, IdleDemand, PositionDemand, RateDemand
from sitl_stub.physics import _L_J, _L_KR, _L_KW, _L_OD, _L_RD, _L_SIZE, _L_THRUST

__all__ = [
    "InnerLoopParams",
    "PositionLoopParams",
    "InnerLoop",
    "load_inner_loop_params",
    "load_position_loop_params",
    "desired_attitude_from_thrust",
]

_E3 = np.array([0.0, 0.0, 1.0])
_ZERO3 = np.zeros(3)


@dataclass(frozen=True)
class InnerLoopParams:
    """Attitude-law choice and gains.

    Attributes:
        law: ``"se3"`` (eq. 59) or ``"px4"`` (quaternion P + rate PID).
        natural_frequency_rad_s: wn per body axis (FLU) for the se3 gains, rad/s.
        damping: zeta per body axis for the se3 gains.
        attitude_p_1_s: MC_ROLL_P, MC_PITCH_P, MC_YAW_P, 1/s.
        yaw_weight: MC_YAW_WEIGHT in [0, 1].
        rate_p_1_s, rate_i_1_s2, rate_d: rate PID per axis (accel per rate error, 1/s;
            per integrated error, 1/s^2; per rate derivative, dimensionless).
        rate_integrator_limit_rad_s2: |I term| bound, rad/s^2.
        max_rate_rad_s: body-rate setpoint limit of the px4 law per axis, rad/s.
    """

    law: str = "se3"
    natural_frequency_rad_s: np.ndarray = field(default_factory=lambda: np.array([14.0, 14.0, 6.0]))
    damping: np.ndarray = field(default_factory=lambda: np.array([0.9, 0.9, 1.0]))
    attitude_p_1_s: np.ndarray = field(default_factory=lambda: np.array([6.5, 6.5, 2.8]))
    yaw_weight: float = 0.4
    rate_p_1_s: np.ndarray = field(default_factory=lambda: np.array([18.0, 18.0, 8.0]))
    rate_i_1_s2: np.ndarray = field(default_factory=lambda: np.array([10.0, 10.0, 5.0]))
    rate_d: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0]))
    rate_integrator_limit_rad_s2: float = 20.0
    max_rate_rad_s: np.ndarray = field(default_factory=lambda: np.array([3.84, 3.84, 3.49]))


@dataclass(frozen=True)
class PositionLoopParams:
    """PX4 MPC_* gains and limits of the hold/land/takeoff loop (units in the names)."""

    MPC_XY_P: float = 0.95
    MPC_Z_P: float = 1.0
    MPC_XY_VEL_P_ACC: float = 1.8
    MPC_XY_VEL_I_ACC: float = 0.4
    MPC_Z_VEL_P_ACC: float = 4.0
    MPC_Z_VEL_I_ACC: float = 2.0
    MPC_XY_VEL_MAX: float = 5.0
    MPC_Z_VEL_MAX_UP: float = 3.0
    MPC_Z_VEL_MAX_DN: float = 1.5
    MPC_TILTMAX_AIR_deg: float = 45.0


def load_inner_loop_params(t: Table) -> InnerLoopParams:
    d = InnerLoopParams()
    p = InnerLoopParams(
        law=t.string("law", d.law, choices=("se3", "px4")),
        natural_frequency_rad_s=t.vector("natural_frequency_rad_s", 3, list(d.natural_frequency_rad_s), lo=0.1),
        damping=t.vector("damping", 3, list(d.damping), lo=0.05),
        attitude_p_1_s=t.vector("attitude_p_1_s", 3, list(d.attitude_p_1_s), lo=0.0),
        yaw_weight=t.number("yaw_weight", d.yaw_weight, lo=0.0, hi=1.0),
        rate_p_1_s=t.vector("rate_p_1_s", 3, list(d.rate_p_1_s), lo=0.0),
        rate_i_1_s2=t.vector("rate_i_1_s2", 3, list(d.rate_i_1_s2), lo=0.0),
        rate_d=t.vector("rate_d", 3, list(d.rate_d), lo=0.0),
        rate_integrator_limit_rad_s2=t.number(
            "rate_integrator_limit_rad_s2", d.rate_integrator_limit_rad_s2, lo=0.0
        ),
        max_rate_rad_s=t.vector("max_rate_rad_s", 3, list(d.max_rate_rad_s), lo=0.1),
    )
    t.reject_unknown()
    return p


def load_position_loop_params(t: Table) -> PositionLoopParams:
    d = PositionLoopParams()
    kw = {k: t.number(k, getattr(d, k), lo=0.0) for k in d.__dataclass_fields__}
    t.reject_unknown()
    return PositionLoopParams(**kw)


def desired_attitude_from_thrust(thrust_dir_enu: np.ndarray, yaw_rad: float) -> np.ndarray:
    """R_d (3x3, FLU -> ENU) with b3 along ``thrust_dir_enu`` and heading ``yaw_rad`` (eq. 8-12)."""
    # plain floats: np.cross and np.linalg.norm on 3-vectors cost microseconds each, and this
    # runs at every physics step in the hold / takeoff / land modes
    fx, fy, fz = (float(x) for x in thrust_dir_enu)
    n3 = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3x, b3y, b3z = fx / n3, fy / n3, fz / n3
    c1x, c1y = math.cos(yaw_rad), math.sin(yaw_rad)
    b2x, b2y, b2z = -b3z * c1y, b3z * c1x, b3x * c1y - b3y * c1x  # b3 x c1 (c1 has no z)
    n = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    if n < 1e-6:  # b3 horizontal along the heading: pick any b2 orthogonal to b3
        b2x, b2y, b2z = -b3z, 0.0, b3x  # b3 x (0, 1, 0)
        n = math.sqrt(b2x * b2x + b2z * b2z)
    b2x, b2y, b2z = b2x / n, b2y / n, b2z / n
    b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x  # b2 x b3
    return np.array([[b1x, b2x, b3x], [b1y, b2y, b3y], [b1z, b2z, b3z]])


class InnerLoop:
    """Attitude law + position loop of one vehicle; holds the integrators.

    Args:
        vehicle: rigid-body parameters (mass, inertia, thrust limits).
        params: attitude-law gains.
        position: position-loop gains.
    """

    def __init__(self, vehicle: VehicleParams, params: InnerLoopParams, position: PositionLoopParams) -> None:
        self.vehicle = vehicle
        self.params = params
        self.position = position
        J = np.diag(vehicle.inertia_kg_m2)
        wn, zeta = params.natural_frequency_rad_s, params.damping
        self.k_R = J * wn**2
        self.k_Omega = 2.0 * zeta * wn * J
        self._rate_integral = np.zeros(3)
        self._prev_omega: np.ndarray | None = None
        self._vel_integral = np.zeros(3)
        self._last_R_d: np.ndarray | None = None  # R_d of the last step; its quaternion on demand
        self._last_q_d = np.array([1.0, 0.0, 0.0, 0.0])
        self._last_q_d_of: np.ndarray | None = None  # the R_d that _last_q_d was converted from
        self.last_body_rate_flu_rad_s = np.zeros(3)
        self.last_thrust_n = 0.0
        # an AttitudeDemand is the same object from one offboard setpoint to the next (the autopilot
        # caches it), so its R_d and body rates are converted once per setpoint, not per step
        self._attitude_demand: AttitudeDemand | None = None
        self._attitude_R_d = np.eye(3)
        self._attitude_omega_d = _ZERO3
        self._attitude_R_d9: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self._attitude_omega_d3: tuple[float, float, float] = (0.0, 0.0, 0.0)
        # the se3 law's constants as plain floats, for wrench_floats
        self._se3_floats = params.law == "se3"
        self._J9 = tuple(float(x) for x in np.asarray(vehicle.inertia_kg_m2, dtype=float).reshape(-1))
        self._k_R3 = tuple(float(x) for x in self.k_R)
        self._k_Omega3 = tuple(float(x) for x in self.k_Omega)
        # the input of the compiled step (sitl_stub.physics._vehicle_step, mode 2): R_d, Omega_d, thrust, then
        # the constants J, k_R, k_Omega; the demand's part is written once per demand
        self._kernel_input = np.zeros(_L_SIZE)
        self._kernel_input[_L_J : _L_J + 9] = self._J9
        self._kernel_input[_L_KR : _L_KR + 3] = self._k_R3
        self._kernel_input[_L_KW : _L_KW + 3] = self._k_Omega3
        self._kernel_demand: AttitudeDemand | None = None

    @property
    def last_attitude_q_enu_flu(self) -> np.ndarray:
        """The attitude target of the last step, [w, x, y, z], FLU -> ENU (for ATTITUDE_TARGET)."""
        R_d = self._last_R_d
        if R_d is not None:
            # an attitude demand keeps one R_d array from setpoint to setpoint: converted once for it
            if R_d is not self._last_q_d_of:
                self._last_q_d = frames.rotmat_to_quat(R_d)
                self._last_q_d_of = R_d
            self._last_R_d = None
        return self._last_q_d

    def reset(self) -> None:
        self._rate_integral[:] = 0.0
        self._vel_integral[:] = 0.0
        self._prev_omega = None

    def wrench(self, dt_s: float, state: VehicleState, demand) -> tuple[float, np.ndarray] | None:
        """Thrust (N) and moments (FLU, N m) answering ``demand``; ``None`` for motors off.

        ``IdleDemand(armed=True)`` gives zero thrust and moments (the mixer then
        spins the rotors at their idle speed).
        """
        if isinstance(demand, IdleDemand):
            self.reset()
            if not demand.armed:
                return None
            self.last_thrust_n = 0.0
            return 0.0, np.zeros(3)
        R = frames.quat_to_rotmat(state.attitude_q_enu_flu)
        omega = np.asarray(state.omega_flu_rad_s, dtype=float)
        if isinstance(demand, PositionDemand):
            R_d, thrust_n = self._position(dt_s, state, R, demand)
            omega_d = np.zeros(3)
        elif isinstance(demand, AttitudeDemand):
            self._vel_integral[:] = 0.0
            if demand is not self._attitude_demand:
                self._take_attitude_demand(demand)
            R_d, omega_d = self._attitude_R_d, self._attitude_omega_d
            thrust_n = demand.thrust_n
        elif isinstance(demand, RateDemand):
            self._vel_integral[:] = 0.0
            self.last_thrust_n = demand.thrust_n
            self.last_body_rate_flu_rad_s = np.asarray(demand.body_rate_flu_rad_s, float)
            return demand.thrust_n, self._rate_law(dt_s, omega, self.last_body_rate_flu_rad_s)
        else:
            raise TypeError(f"unknown demand {demand!r}")
        self._last_R_d = R_d
        self.last_body_rate_flu_rad_s = omega_d
        self.last_thrust_n = thrust_n
        if self.params.law == "se3":
            J = self.vehicle.inertia_kg_m2
            M = attitude_moments(R, omega, R_d, omega_d, _ZERO3, J, self.k_R, self.k_Omega)
            return thrust_n, np.asarray(M, dtype=float)
        rate_sp = self._px4_attitude(R, R_d) + omega_d
        return thrust_n, self._rate_law(dt_s, omega, rate_sp)

    def _take_attitude_demand(self, demand: AttitudeDemand) -> None:
        """Convert a new attitude demand once (R_d and feed-forward rates, as arrays and as floats)."""
        self._attitude_demand = demand
        w, x, y, z = demand.attitude_q_enu_flu
        w, x, y, z = float(w), float(x), float(y), float(z)
        # R(q) on floats, the arithmetic of frames.quat_to_rotmat
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz = x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        r9 = (
            1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
        )  # fmt: skip
        self._attitude_R_d9 = r9
        self._attitude_R_d = np.array(r9).reshape(3, 3)
        self._attitude_omega_d = np.asarray(demand.body_rate_ff_flu_rad_s, dtype=float)
        self._attitude_omega_d3 = tuple(self._attitude_omega_d.tolist())

    def kernel_input(self, demand) -> np.ndarray | None:
        """For an :class:`AttitudeDemand` under the se3 law, the bookkeeping of :meth:`wrench_floats` (the
        position loop's integrator reset, the targets for ATTITUDE_TARGET) and the array that
        :meth:`sitl_stub.physics.Quadrotor.step_attitude` computes the same eq. (59) from, in the compiled
        step; ``None`` for every other demand and law (the caller takes :meth:`wrench_floats`)."""
        if type(demand) is not AttitudeDemand or not self._se3_floats:
            return None
        vi = self._vel_integral
        if vi[0] or vi[1] or vi[2]:
            vi[:] = 0.0
        if demand is not self._attitude_demand:
            self._take_attitude_demand(demand)
        self._last_R_d = self._attitude_R_d
        self.last_body_rate_flu_rad_s = self._attitude_omega_d
        self.last_thrust_n = demand.thrust_n
        L = self._kernel_input
        if demand is not self._kernel_demand:
            self._kernel_demand = demand
            L[_L_RD : _L_RD + 9] = self._attitude_R_d9
            L[_L_OD : _L_OD + 3] = self._attitude_omega_d3
            L[_L_THRUST] = demand.thrust_n
        return L

    def wrench_floats(self, dt_s: float, t_s: float, x, demand) -> tuple[float, tuple[float, float, float]] | None:
        """:meth:`wrench` with the state as 13 plain floats, the simulator's per-step path.

        ``x = (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz)``: body origin, ENU, m and m/s;
        attitude FLU -> ENU; body rates FLU, rad/s (``t_s``: its time, s). The se3 law answering an
        :class:`AttitudeDemand` (offboard flight) runs on floats, the arithmetic of
        :func:`offboard.control.se3.attitude_moments` without its numpy boundary (about 10 us per
        step at 1 kHz); every other demand and law goes through :meth:`wrench` with a
        :class:`VehicleState` built from ``x``. Moments come back as 3 floats (N m, FLU).
        """
        if type(demand) is not AttitudeDemand or not self._se3_floats:
            return self.wrench(
                dt_s, VehicleState(t_s, np.array(x[0:3]), np.array(x[3:6]), np.array(x[6:10]), np.array(x[10:13])),
                demand,
            )
        vi = self._vel_integral
        if vi[0] or vi[1] or vi[2]:  # as wrench(): the position loop's integrator is reset
            vi[:] = 0.0
        if demand is not self._attitude_demand:
            self._take_attitude_demand(demand)
        self._last_R_d = self._attitude_R_d
        self.last_body_rate_flu_rad_s = self._attitude_omega_d
        thrust_n = demand.thrust_n
        self.last_thrust_n = thrust_n
        _, _, _, _, _, _, qw, qx, qy, qz, w1, w2, w3 = x
        # R(q), body -> world, as frames.quat_to_rotmat
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = qw * qx, qw * qy, qw * qz
        a00, a01, a02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
        a10, a11, a12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
        a20, a21, a22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
        d00, d01, d02, d10, d11, d12, d20, d21, d22 = self._attitude_R_d9
        o1, o2, o3 = self._attitude_omega_d3
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = self._J9
        kr1, kr2, kr3 = self._k_R3
        kw1, kw2, kw3 = self._k_Omega3
        # E = R_d^T R; e_R of eq. (57); R^T R_d Omega_d; e_Omega of eq. (58)
        e00 = d00 * a00 + d10 * a10 + d20 * a20
        e01 = d00 * a01 + d10 * a11 + d20 * a21
        e02 = d00 * a02 + d10 * a12 + d20 * a22
        e10 = d01 * a00 + d11 * a10 + d21 * a20
        e11 = d01 * a01 + d11 * a11 + d21 * a21
        e12 = d01 * a02 + d11 * a12 + d21 * a22
        e20 = d02 * a00 + d12 * a10 + d22 * a20
        e21 = d02 * a01 + d12 * a11 + d22 * a21
        e22 = d02 * a02 + d12 * a12 + d22 * a22
        er1 = 0.5 * (e21 - e12)
        er2 = 0.5 * (e02 - e20)
        er3 = 0.5 * (e10 - e01)
        v1 = e00 * o1 + e10 * o2 + e20 * o3
        v2 = e01 * o1 + e11 * o2 + e21 * o3
        v3 = e02 * o1 + e12 * o2 + e22 * o3
        ew1, ew2, ew3 = w1 - v1, w2 - v2, w3 - v3
        # Omega x J Omega, and Omega^ (R^T R_d Omega_d) (no angular-acceleration feed-forward here)
        jw1 = j00 * w1 + j01 * w2 + j02 * w3
        jw2 = j10 * w1 + j11 * w2 + j12 * w3
        jw3 = j20 * w1 + j21 * w2 + j22 * w3
        g1 = w2 * jw3 - w3 * jw2
        g2 = w3 * jw1 - w1 * jw3
        g3 = w1 * jw2 - w2 * jw1
        h1 = w2 * v3 - w3 * v2
        h2 = w3 * v1 - w1 * v3
        h3 = w1 * v2 - w2 * v1
        # eq. (59)
        return thrust_n, (
            -kr1 * er1 - kw1 * ew1 + g1 - (j00 * h1 + j01 * h2 + j02 * h3),
            -kr2 * er2 - kw2 * ew2 + g2 - (j10 * h1 + j11 * h2 + j12 * h3),
            -kr3 * er3 - kw3 * ew3 + g3 - (j20 * h1 + j21 * h2 + j22 * h3),
        )

    # --- PX4-style law ---------------------------------------------------------

    def _px4_attitude(self, R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
        """Rate setpoint of PX4's AttitudeControl (Brescianini 2013): reduced attitude first."""
        q = frames.rotmat_to_quat(R)
        qd = frames.rotmat_to_quat(R_d)
        e_z = R[:, 2]
        e_z_d = R_d[:, 2]
        # shortest rotation taking the current thrust axis onto the desired one (world frame)
        axis = np.cross(e_z, e_z_d)
        c = float(np.clip(e_z @ e_z_d, -1.0, 1.0))
        qd_red_delta = np.array([1.0 + c, *axis])
        if np.linalg.norm(qd_red_delta) < 1e-6:  # antiparallel: any axis orthogonal to e_z
            qd_red_delta = np.array([0.0, *R[:, 0]])
        qd_red_delta = qd_red_delta / np.linalg.norm(qd_red_delta)
        qd_red = frames.quat_multiply(qd_red_delta, q)
        # mix in the full yaw with MC_YAW_WEIGHT
        q_mix = frames.quat_multiply(frames.quat_conjugate(qd_red), qd)
        w = float(np.clip(q_mix[0], -1.0, 1.0))
        z = float(np.clip(q_mix[3], -1.0, 1.0))
        yw = self.params.yaw_weight
        ang = math.atan2(z, w)
        q_mix_w = np.array([math.cos(yw * ang), 0.0, 0.0, math.sin(yw * ang)])
        qd_final = frames.quat_multiply(qd_red, q_mix_w)
        qe = frames.quat_multiply(frames.quat_conjugate(q), qd_final)
        if qe[0] < 0:
            qe = -qe
        eq = 2.0 * qe[1:]
        rate = self.params.attitude_p_1_s * eq
        return np.clip(rate, -self.params.max_rate_rad_s, self.params.max_rate_rad_s)

    def _rate_law(self, dt_s: float, omega: np.ndarray, rate_sp: np.ndarray) -> np.ndarray:
        p = self.params
        err = rate_sp - omega
        self._rate_integral = np.clip(
            self._rate_integral + p.rate_i_1_s2 * err * dt_s,
            -p.rate_integrator_limit_rad_s2,
            p.rate_integrator_limit_rad_s2,
        )
        d_term = np.zeros(3)
        if self._prev_omega is not None and dt_s > 0:
            d_term = -p.rate_d * (omega - self._prev_omega) / dt_s
        self._prev_omega = omega.copy()
        accel = p.rate_p_1_s * err + self._rate_integral + d_term
        J = self.vehicle.inertia_kg_m2
        return J @ accel + np.cross(omega, J @ omega)

    # --- position loop ------------------------------------------------------------

    def _position(self, dt_s: float, state: VehicleState, R: np.ndarray, d: PositionDemand):
        # plain floats per axis: numpy's clip, norm and array construction on 3-vectors cost more
        # than the arithmetic, and this runs at every physics step in hold / takeoff / land
        pp = self.position
        v = self.vehicle
        px, py, pz = (float(x) for x in state.position_enu_m)
        vx, vy, vz = (float(x) for x in state.velocity_enu_m_s)
        dx, dy, dz = (float(x) for x in d.position_enu_m)
        sx, sy, sz = (float(x) for x in d.velocity_enu_m_s)
        sx += pp.MPC_XY_P * (dx - px)
        sy += pp.MPC_XY_P * (dy - py)
        if d.track_z:
            sz += pp.MPC_Z_P * (dz - pz)
        h = math.hypot(sx, sy)
        if h > pp.MPC_XY_VEL_MAX:
            sx *= pp.MPC_XY_VEL_MAX / h
            sy *= pp.MPC_XY_VEL_MAX / h
        sz = min(max(sz, -pp.MPC_Z_VEL_MAX_DN), min(pp.MPC_Z_VEL_MAX_UP, d.max_climb_m_s))
        ex, ey, ez = sx - vx, sy - vy, sz - vz
        vi = self._vel_integral  # clipped to +-3 m/s^2 per axis
        ix = min(max(float(vi[0]) + pp.MPC_XY_VEL_I_ACC * ex * dt_s, -3.0), 3.0)
        iy = min(max(float(vi[1]) + pp.MPC_XY_VEL_I_ACC * ey * dt_s, -3.0), 3.0)
        iz = min(max(float(vi[2]) + pp.MPC_Z_VEL_I_ACC * ez * dt_s, -3.0), 3.0)
        vi[0], vi[1], vi[2] = ix, iy, iz
        m = v.mass_kg
        fx = m * (pp.MPC_XY_VEL_P_ACC * ex + ix)
        fy = m * (pp.MPC_XY_VEL_P_ACC * ey + iy)
        fz = max(m * (pp.MPC_Z_VEL_P_ACC * ez + iz + v.gravity_m_s2), v.thrust_min_n)
        # PX4's tilt limit: keep the vertical component, shrink the horizontal one
        tilt_max = min(math.radians(pp.MPC_TILTMAX_AIR_deg), v.max_tilt_rad)
        hmax = fz * math.tan(tilt_max)
        fh = math.hypot(fx, fy)
        if fh > hmax:
            fx *= hmax / fh
            fy *= hmax / fh
        R_d = desired_attitude_from_thrust((fx, fy, fz), d.yaw_rad)
        b3z_along = fx * float(R[0, 2]) + fy * float(R[1, 2]) + fz * float(R[2, 2])
        thrust_n = min(max(b3z_along, v.thrust_min_n), v.thrust_max_n)  # eq. (53)
        return R_d, thrust_n
