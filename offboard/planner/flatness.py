"""Differential flatness of the quadrotor (paper §II-B, eq. 7-24).

The flat outputs ``y = [r, psi]`` and their derivatives (r up to snap, psi up to
its second derivative) determine the whole state and the inputs:

* ``b3 = (r'' + g a3) / |r'' + g a3|`` and ``u1 = m |r'' + g a3|`` (eq. 9-10);
* ``b1 = (c2 x b3) / |c2 x b3|``, ``b2 = b3 x b1``, ``R = [b1 b2 b3]`` (eq. 11-13);
* body rates from the jerk (eq. 15-21), body angular acceleration from the snap
  (eq. 22-23), moments from Euler's equation (eq. 24) and rotor speeds from the
  mixer (eq. 3).

Instead of Euler angles for the third body rate (eq. 21) we use the equivalent
vector form: the construction of eq. (11) keeps ``b1 . c2 = 0`` at all times, and
differentiating that identity gives ``Omega3 (b2.c2) = Omega2 (b3.c2) + psi' (b1.c1)``.
With ``b2.c2 = cos(roll)`` this is eq. (21) exactly, and it extends to the angular
acceleration without trigonometric derivatives.

The inverse, :func:`state_to_flat`, recovers r'' .. r'''' and psi, psi', psi'' from
r, r', R, Omega, Omega', u1, u1', u1'' (eq. 4, 15, 22 solved for the derivatives of
r, and the same eq. (21) identity solved for the yaw terms).

Everything is vectorized over a leading time axis: pass ``(N, 3)`` vectors and
``(N,)`` yaws, get ``(N, ...)`` results. Pure math: no I/O, no clock.

Frames: world ENU (a3 up), body FLU (b3 up), ``R`` rotates body -> world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from offboard.config import VehicleParams
from offboard.frames import wrap_angle
from offboard.types import FlatOutput

__all__ = ["FlatState", "flat_to_state", "state_to_flat", "SingularFlatnessError"]


class SingularFlatnessError(ValueError):
    """The map is singular at some sample.

    Forward map: the flat outputs ask for no thrust (r'' = -g a3, eq. 9) or b3 along
    c2 (eq. 11). Inverse map: b3 is horizontal, so b1 is vertical and the yaw rate
    cannot be read from the body rates (eq. 21 divides by b1 . c1 = 0).
    """


@dataclass(frozen=True)
class FlatState:
    """State and inputs that the flat outputs imply (leading axis = samples).

    Attributes:
        position_m, velocity_m_s: r and r', ENU, (N, 3).
        rotation: R = [b1 b2 b3], body FLU -> world ENU, (N, 3, 3) (eq. 13).
        omega_flu_rad_s: body angular velocity ^B Omega^B, FLU, (N, 3) (eq. 18-21).
        omega_dot_flu_rad_s2: its time derivative, FLU, (N, 3) (from eq. 22-23).
        thrust_n: u1, N, (N,) (eq. 10).
        thrust_rate_n_s: u1', N/s, (N,) (eq. 16).
        thrust_accel_n_s2: u1'', N/s^2, (N,) (eq. 23).
        moments_flu_n_m: [u2, u3, u4], N m, (N, 3) (eq. 24).
        rotor_speed_sq_rad2_s2: w_i^2 from the inverse mixer (eq. 3), (N, 4); a negative
            entry means the inputs are out of reach of any rotor speed.
        t_s: sample times, s, (N,); ``None`` if unknown (a hand-built state).
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    rotation: np.ndarray
    omega_flu_rad_s: np.ndarray
    omega_dot_flu_rad_s2: np.ndarray
    thrust_n: np.ndarray
    thrust_rate_n_s: np.ndarray
    thrust_accel_n_s2: np.ndarray
    moments_flu_n_m: np.ndarray
    rotor_speed_sq_rad2_s2: np.ndarray
    t_s: np.ndarray | None = None

    @property
    def rotor_speed_rad_s(self) -> np.ndarray:
        """Rotor speeds w_i, rad/s, (N, 4); NaN where w_i^2 < 0 (unreachable)."""
        with np.errstate(invalid="ignore"):
            return np.sqrt(self.rotor_speed_sq_rad2_s2)

    @property
    def tilt_rad(self) -> np.ndarray:
        """Angle between b3 and a3, rad, (N,)."""
        return np.arccos(np.clip(self.rotation[:, 2, 2], -1.0, 1.0))

    @property
    def euler_zyx_rad(self) -> np.ndarray:
        """Roll, pitch, yaw (phi, theta, psi) of ``R = Rz(psi) Ry(theta) Rx(phi)`` (eq. 14), rad, (N, 3).

        Pitch is in [-pi/2, pi/2], roll and yaw in (-pi, pi]. The yaw equals the flat
        output psi (wrapped) while b3 points up (b3 . a3 > 0); with b3 pointing down
        eq. (11) flips b1 and the Z-Y-X yaw is psi + pi. At pitch +-pi/2 (b1 vertical,
        gimbal lock) only yaw -+ roll is defined: roll is set to 0 there.
        """
        R = self.rotation
        # atan2 rather than asin: accurate near +-pi/2 too.
        pitch = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 0, 0], R[:, 1, 0]))
        locked = np.hypot(R[:, 2, 1], R[:, 2, 2]) < 1e-12
        roll = np.where(locked, 0.0, np.arctan2(R[:, 2, 1], R[:, 2, 2]))
        yaw = np.where(locked, np.arctan2(-R[:, 0, 1], R[:, 1, 1]), np.arctan2(R[:, 1, 0], R[:, 0, 0]))
        return np.stack([roll, pitch, yaw], axis=1)


def _rows_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (N, 3) arrays."""
    return np.einsum("ij,ij->i", a, b)


def flat_to_state(flat: FlatOutput, vehicle: VehicleParams) -> FlatState:
    """Map flat outputs and their derivatives to state and inputs (eq. 9-24, 3).

    Args:
        flat: the flat outputs; vectors (3,) or (N, 3), yaw terms scalar or (N,).
        vehicle: mass, inertia, gravity and mixer.

    Raises:
        SingularFlatnessError: where ``|r'' + g a3| = 0`` or ``b3 || c2``.
    """
    acc = np.atleast_2d(flat.acceleration_m_s2)
    n = acc.shape[0]
    jerk = np.atleast_2d(flat.jerk_m_s3)
    snap = np.atleast_2d(flat.snap_m_s4)
    psi = np.broadcast_to(np.asarray(flat.yaw_rad, dtype=float), (n,))
    dpsi = np.broadcast_to(np.asarray(flat.yaw_rate_rad_s, dtype=float), (n,))
    ddpsi = np.broadcast_to(np.asarray(flat.yaw_acceleration_rad_s2, dtype=float), (n,))
    m, g = vehicle.mass_kg, vehicle.gravity_m_s2

    # eq. (9-10): thrust direction and magnitude.
    t = acc.copy()
    t[:, 2] += g
    t_norm = np.linalg.norm(t, axis=1)
    if np.any(t_norm < 1e-9):
        i = int(np.argmin(t_norm))
        raise SingularFlatnessError(f"sample {i}: r'' + g a3 = 0, no thrust direction (free fall)")
    b3 = t / t_norm[:, None]
    u1 = m * t_norm

    # eq. (11-13): heading frame C and the body axes.
    cpsi, spsi = np.cos(psi), np.sin(psi)
    zeros = np.zeros(n)
    c1 = np.stack([cpsi, spsi, zeros], axis=1)
    c2 = np.stack([-spsi, cpsi, zeros], axis=1)
    b1 = np.cross(c2, b3)
    b1_norm = np.linalg.norm(b1, axis=1)
    if np.any(b1_norm < 1e-9):
        i = int(np.argmin(b1_norm))
        raise SingularFlatnessError(f"sample {i}: b3 is parallel to c2, heading undefined (eq. 11)")
    b1 /= b1_norm[:, None]
    b2 = np.cross(b3, b1)
    R = np.stack([b1, b2, b3], axis=2)

    # eq. (16-19): thrust rate and the first two body rates from the jerk.
    du1 = m * _rows_dot(b3, jerk)
    h = (m / u1)[:, None] * (jerk - (du1 / m)[:, None] * b3)
    w1 = -_rows_dot(b2, h)
    w2 = _rows_dot(b1, h)
    # eq. (21) in vector form (module docstring).
    b1c1, b2c1, b3c1 = _rows_dot(b1, c1), _rows_dot(b2, c1), _rows_dot(b3, c1)
    b2c2, b3c2 = _rows_dot(b2, c2), _rows_dot(b3, c2)
    w3 = (w2 * b3c2 + dpsi * b1c1) / b2c2
    omega = np.stack([w1, w2, w3], axis=1)

    # eq. (22-23) in body coordinates: m R^T s = u1'' e3 + 2 u1' (W x e3)
    #   + u1 (W' x e3) + u1 W x (W x e3), with W x e3 = (w2, -w1, 0).
    snap_b = np.einsum("nji,nj->ni", R, snap)  # R^T s
    ddu1 = m * snap_b[:, 2] + u1 * (w1 * w1 + w2 * w2)
    wxe3 = np.stack([w2, -w1, zeros], axis=1)
    v = m * snap_b - 2.0 * du1[:, None] * wxe3 - u1[:, None] * np.cross(omega, wxe3)
    dw1 = -v[:, 1] / u1
    dw2 = v[:, 0] / u1
    # Time derivative of the eq. (21) identity.
    d_b2c2 = w1 * b3c2 - dpsi * b2c1
    d_b3c2 = -w1 * b2c2 - dpsi * b3c1
    d_b1c1 = w3 * b2c1 - w2 * b3c1
    dw3 = (dw2 * b3c2 + w2 * d_b3c2 + ddpsi * b1c1 + dpsi * d_b1c1 - w3 * d_b2c2) / b2c2
    omega_dot = np.stack([dw1, dw2, dw3], axis=1)

    # eq. (24): moments, then eq. (3) inverted for the squared rotor speeds.
    J = vehicle.inertia_kg_m2
    moments = omega_dot @ J.T + np.cross(omega, omega @ J.T)
    u = np.concatenate([u1[:, None], moments], axis=1)
    w_sq = np.linalg.solve(vehicle.mixer, u.T).T

    return FlatState(
        position_m=np.atleast_2d(flat.position_m),
        velocity_m_s=np.atleast_2d(flat.velocity_m_s),
        rotation=R,
        omega_flu_rad_s=omega,
        omega_dot_flu_rad_s2=omega_dot,
        thrust_n=u1,
        thrust_rate_n_s=du1,
        thrust_accel_n_s2=ddu1,
        moments_flu_n_m=moments,
        rotor_speed_sq_rad2_s2=w_sq,
        t_s=np.broadcast_to(np.asarray(flat.t_s, dtype=float), (n,)).copy(),
    )


def state_to_flat(
    state: FlatState,
    vehicle: VehicleParams,
    *,
    yaw_near_rad: float | np.ndarray | None = None,
) -> FlatOutput:
    """Recover the flat outputs and their derivatives from state and inputs (§II-B, last line).

    The inverse of :func:`flat_to_state`: from r, r', R, Omega, Omega', u1, u1', u1''
    (all in ``state``) it returns r, r', r'', r''', r'''' and psi, psi', psi''.

    * r'' from eq. (4): ``r'' = (u1 / m) b3 - g a3``;
    * r''' from eq. (15): ``m r''' = u1' b3 + u1 b3'`` with ``b3' = R (Omega x e3)``;
    * r'''' from eq. (22): ``m r'''' = u1'' b3 + 2 u1' b3' + u1 b3''`` with
      ``b3'' = R (Omega' x e3 + Omega x (Omega x e3))``;
    * psi from eq. (11): b1 is perpendicular to c2, so c1 is the horizontal
      direction of b1, signed by b3 . a3 (the Z-Y-X yaw of eq. 14 while b3 points up);
    * psi' from eq. (21) in vector form, ``Omega3 (b2.c2) = Omega2 (b3.c2) + psi' (b1.c1)``,
      and psi'' from its time derivative (module docstring).

    Any rotation with b3 not horizontal is of the form of eq. (11) for exactly one
    psi (mod 2 pi), so every such state has flat outputs; u1 = 0 is allowed here
    (the forward map is singular there, not this one).

    Args:
        state: state and inputs, leading axis = samples (as :func:`flat_to_state`
            returns them); ``state.t_s`` is copied to the result (zeros if ``None``).
        vehicle: mass and gravity.
        yaw_near_rad: psi is only known modulo 2 pi; if given (scalar or (N,)), each
            returned yaw is the member of its 2 pi family nearest to this value, rad.
            Otherwise yaw is in [-pi, pi).

    Raises:
        SingularFlatnessError: where b3 is horizontal (b1 . c1 = 0, eq. 21 divides by it).
    """
    R = np.asarray(state.rotation, dtype=float).reshape(-1, 3, 3)
    n = R.shape[0]
    omega = np.asarray(state.omega_flu_rad_s, dtype=float).reshape(n, 3)
    omega_dot = np.asarray(state.omega_dot_flu_rad_s2, dtype=float).reshape(n, 3)
    u1 = np.broadcast_to(np.asarray(state.thrust_n, dtype=float), (n,))
    du1 = np.broadcast_to(np.asarray(state.thrust_rate_n_s, dtype=float), (n,))
    ddu1 = np.broadcast_to(np.asarray(state.thrust_accel_n_s2, dtype=float), (n,))
    m, g = vehicle.mass_kg, vehicle.gravity_m_s2
    b1, b2, b3 = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    w1, w2, w3 = omega[:, 0], omega[:, 1], omega[:, 2]
    dw1, dw2, dw3 = omega_dot[:, 0], omega_dot[:, 1], omega_dot[:, 2]

    # eq. (4), (15), (22) solved for the derivatives of r.
    acc = (u1 / m)[:, None] * b3
    acc[:, 2] -= g
    db3 = w2[:, None] * b1 - w1[:, None] * b2  # b3' = R (Omega x e3)
    jerk = (du1[:, None] * b3 + u1[:, None] * db3) / m
    # b3'' = R (Omega' x e3 + Omega x (Omega x e3)); body coordinates first.
    ddb3_body = np.stack([dw2 + w3 * w1, -dw1 + w3 * w2, -(w1 * w1 + w2 * w2)], axis=1)
    ddb3 = np.einsum("nij,nj->ni", R, ddb3_body)
    snap = (ddu1[:, None] * b3 + 2.0 * du1[:, None] * db3 + u1[:, None] * ddb3) / m

    # Yaw: eq. (11) gives b1 = (c2 x b3)/|c2 x b3|, so b1 . c2 = 0 and
    # b1 . c1 = (b3 . a3)/|c2 x b3|: c1 is the horizontal direction of +-b1.
    up = np.where(b3[:, 2] >= 0.0, 1.0, -1.0)
    psi = np.arctan2(up * b1[:, 1], up * b1[:, 0])
    cpsi, spsi = np.cos(psi), np.sin(psi)
    b1c1 = b1[:, 0] * cpsi + b1[:, 1] * spsi
    if np.any(np.abs(b1c1) < 1e-9):
        i = int(np.argmin(np.abs(b1c1)))
        raise SingularFlatnessError(f"sample {i}: b3 is horizontal, yaw rate undefined (eq. 21)")
    b2c1 = b2[:, 0] * cpsi + b2[:, 1] * spsi
    b3c1 = b3[:, 0] * cpsi + b3[:, 1] * spsi
    b2c2 = -b2[:, 0] * spsi + b2[:, 1] * cpsi
    b3c2 = -b3[:, 0] * spsi + b3[:, 1] * cpsi
    # eq. (21) in vector form, solved for psi'.
    dpsi = (w3 * b2c2 - w2 * b3c2) / b1c1
    # Its time derivative (the identities used in flat_to_state), solved for psi''.
    d_b2c2 = w1 * b3c2 - dpsi * b2c1
    d_b3c2 = -w1 * b2c2 - dpsi * b3c1
    d_b1c1 = w3 * b2c1 - w2 * b3c1
    ddpsi = (dw3 * b2c2 + w3 * d_b2c2 - dw2 * b3c2 - w2 * d_b3c2 - dpsi * d_b1c1) / b1c1

    if yaw_near_rad is None:
        psi = wrap_angle(psi)
    else:
        near = np.asarray(yaw_near_rad, dtype=float)
        psi = near + wrap_angle(psi - near)
    if state.t_s is None:
        t_s = np.zeros(n)
    else:
        t_s = np.broadcast_to(np.asarray(state.t_s, dtype=float), (n,)).copy()
    return FlatOutput(
        t_s=t_s,
        position_m=np.asarray(state.position_m, dtype=float).reshape(n, 3),
        velocity_m_s=np.asarray(state.velocity_m_s, dtype=float).reshape(n, 3),
        acceleration_m_s2=acc,
        jerk_m_s3=jerk,
        snap_m_s4=snap,
        yaw_rad=psi,
        yaw_rate_rad_s=dpsi,
        yaw_acceleration_rad_s2=ddpsi,
    )
