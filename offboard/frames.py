"""Frames, rotations and the one quaternion convention of the project.

Conventions (the only place they are decided):

* World frame **ENU** (x east, y north, z up; the paper's a1, a2, a3).
* Body frame **FLU** (x forward, y left, z up; the paper's b1, b2, b3).
* MAVLink / PX4 use **NED** world and **FRD** body; conversions live here only.
* Quaternions are numpy arrays ``[w, x, y, z]`` (scalar first, Hamilton product)
  and rotate vectors **from the body frame to the world frame**:
  ``v_world = R(q) @ v_body``. The same holds for rotation matrices ``R``
  (the paper's R, eq. 13).

Everything is pure numpy: no I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "quat_to_rotmat",
    "rotmat_to_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_from_yaw",
    "quat_from_euler_zyx",
    "euler_zyx_from_rotmat",
    "yaw_from_quat",
    "hat",
    "vee",
    "wrap_angle",
    "enu_to_ned",
    "ned_to_enu",
    "flu_to_frd",
    "frd_to_flu",
    "quat_enu_flu_to_ned_frd",
    "quat_ned_frd_to_enu_flu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
]

# Rotation taking ENU coordinates to NED coordinates: (e, n, u) -> (n, e, -u).
# It is a proper rotation (det +1): 180 deg about the axis (1, 1, 0)/sqrt(2).
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_Q_ENU_TO_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
# FLU <-> FRD: 180 deg about x. Its own inverse.
_Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` (one of the antipodal pair)."""
    q = np.asarray(q, dtype=float)
    n = math.sqrt(float(q @ q))
    if not n > 1e-12 or not math.isfinite(n):
        raise ValueError(f"quaternion {q.tolist()} has no direction (norm {n})")
    q = q / n
    return -q if q[0] < 0.0 else q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``[w, x, y, z]``.

    With the body -> world convention, ``q_ab * q_bc = q_ac``.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (world -> body if ``q`` is body -> world)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3x3, body -> world) of a unit quaternion ``[w, x, y, z]``."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (``w >= 0``) of a rotation matrix.

    Shepperd's method: picks the largest of the four squared components, so it
    is accurate for every rotation, including 180 deg ones.
    """
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    """Quaternion of a pure rotation by ``yaw_rad`` about the world z axis."""
    return np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of ``Rz(yaw) Ry(pitch) Rx(roll)``, the paper's Z-Y-X convention (eq. 14)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return quat_normalize(
        np.array(
            [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
        )
    )


def euler_zyx_from_rotmat(R: np.ndarray) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` in rad of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (eq. 14).

    Pitch is in [-pi/2, pi/2], roll and yaw in [-pi, pi]. Pitch comes from atan2 (not
    asin, which loses digits near +-pi/2). At gimbal lock (pitch = +-pi/2) only
    yaw -+ roll is defined: roll is returned as 0 and yaw carries the rotation.
    """
    pitch = math.atan2(-float(R[2, 0]), math.hypot(float(R[0, 0]), float(R[1, 0])))
    if math.hypot(float(R[2, 1]), float(R[2, 2])) < 1e-12:
        return 0.0, pitch, math.atan2(-float(R[0, 1]), float(R[1, 1]))
    return math.atan2(float(R[2, 1]), float(R[2, 2])), pitch, math.atan2(float(R[1, 0]), float(R[0, 0]))


def yaw_from_quat(q: np.ndarray) -> float:
    """Z-Y-X yaw (rad, about world z) of a body -> world quaternion (as :func:`euler_zyx_from_rotmat`)."""
    w, x, y, z = q
    r10, r00 = 2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)
    if math.hypot(r10, r00) < 1e-12:  # gimbal lock: the yaw of euler_zyx_from_rotmat
        return math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z))
    return math.atan2(r10, r00)


def hat(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix with ``hat(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` (the paper's ``.^vee`` map, so(3) -> R^3)."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def wrap_angle(angle_rad):
    """Wrap an angle (rad, float or array) into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# --- ENU/FLU <-> NED/FRD ---------------------------------------------------


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """World vector (position m, velocity m/s, ...) from ENU to NED: ``(e, n, u) -> (n, e, -u)``."""
    return np.array([v_enu[1], v_enu[0], -v_enu[2]], dtype=float)


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """World vector from NED to ENU: ``(n, e, d) -> (e, n, -d)``."""
    return np.array([v_ned[1], v_ned[0], -v_ned[2]], dtype=float)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body vector (angular velocity rad/s, force N, ...) from FLU to FRD: ``(x, y, z) -> (x, -y, -z)``."""
    return np.array([v_flu[0], -v_flu[1], -v_flu[2]], dtype=float)


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body vector from FRD to FLU (the same map as :func:`flu_to_frd`)."""
    return np.array([v_frd[0], -v_frd[1], -v_frd[2]], dtype=float)


def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude FLU -> ENU as attitude FRD -> NED (the quaternion MAVLink/PX4 expect).

    ``q_ned_frd = q_(enu->ned) * q_enu_flu * q_(frd->flu)``.
    """
    return quat_normalize(quat_multiply(quat_multiply(_Q_ENU_TO_NED, q_enu_flu), _Q_FLU_TO_FRD))


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude FRD -> NED (MAVLink/PX4) as attitude FLU -> ENU.

    ``q_enu_flu = q_(ned->enu) * q_ned_frd * q_(flu->frd)``; both fixed rotations are
    180 deg turns and hence their own inverses.
    """
    return quat_normalize(quat_multiply(quat_multiply(_Q_ENU_TO_NED, q_ned_frd), _Q_FLU_TO_FRD))


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading about ENU z (0 = east, counter-clockwise) as NED yaw (0 = north, clockwise)."""
    return float(wrap_angle(0.5 * math.pi - yaw_enu_rad))


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw (0 = north, clockwise) as heading about ENU z (0 = east, counter-clockwise)."""
    return float(wrap_angle(0.5 * math.pi - yaw_ned_rad))
