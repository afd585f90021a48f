"""The one controller interface, its factory, and scalar helpers shared by the controllers.

Every controller (``se3``, ``pid``, ``lqr``, ``lqr_full``) is a class built from
``(vehicle: VehicleParams, gains: ControllerGains)`` with::

    update(t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust
    reset() -> None

``t_s`` is the time of the state (the mocap capture time), never a clock read.
Controllers with memory (PID integrators, the hover-thrust estimator) take dt
from successive ``t_s``; the first call after construction or :meth:`reset`
integrates nothing.

The helpers work on plain Python floats: in the per-pose hot path a few dozen
float operations are cheaper than the same number of small numpy calls.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

from offboard.config import VehicleParams
from offboard.types import AttitudeThrust, FlatOutput, VehicleState

__all__ = ["Controller", "CONTROLLER_NAMES", "make_controller"]

CONTROLLER_NAMES = ("se3", "pid", "lqr", "lqr_full")


@runtime_checkable
class Controller(Protocol):
    """A position-level (or full-state) quadrotor controller."""

    name: str

    def update(self, t_s: float, state: VehicleState, reference: FlatOutput) -> AttitudeThrust:
        """One control step: the setpoint for the autopilot (and moments if full-state)."""
        ...

    def reset(self) -> None:
        """Forget integrators, estimates and the previous time stamp."""
        ...


def make_controller(name: str, vehicle: VehicleParams, gains=None) -> Controller:
    """Build a controller by name.

    Args:
        name: one of :data:`CONTROLLER_NAMES`: ``se3`` (eq. 52-59), ``pid`` (eq. 38-46),
            ``lqr`` (eq. 47-51, cascade: attitude + thrust) or ``lqr_full``
            (full state: thrust + moments).
        vehicle: the vehicle parameters.
        gains: a :class:`~offboard.control.gains.ControllerGains`, a gains file name
            or path, or ``None`` for ``configs/gains/<vehicle.name>.toml``.
    """
    from offboard.control.gains import resolve_gains

    g = resolve_gains(gains, vehicle)
    if name == "se3":
        from offboard.control.se3 import SE3Controller

        return SE3Controller(vehicle, g)
    if name == "pid":
        from offboard.control.pid import PIDController

        return PIDController(vehicle, g)
    if name == "lqr":
        from offboard.control.lqr import LQRController

        return LQRController(vehicle, g)
    if name == "lqr_full":
        from offboard.control.lqr import LQRFullStateController

        return LQRFullStateController(vehicle, g)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")


# --- scalar helpers (plain floats, hot path) --------------------------------


def euler_zyx_from_quat(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """Z-Y-X ``(roll, pitch, yaw)`` (eq. 14) of a unit quaternion body -> world, rad."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    r10, r00 = 2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)
    # atan2, not asin: asin loses digits near +-90 deg (as offboard.frames.euler_zyx_from_rotmat).
    pitch = math.atan2(2.0 * (qw * qy - qx * qz), math.hypot(r10, r00))
    return roll, pitch, math.atan2(r10, r00)


def quat_from_euler_zyx(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``[w, x, y, z]`` (w >= 0) of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def quat_from_rotmat(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float, float]:
    """Quaternion ``[w, x, y, z]`` (w >= 0) of a rotation matrix (Shepperd's method)."""
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 1e-300))
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(max(1.0 - r00 + r11 - r22, 1e-300))
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - r00 - r11 + r22, 1e-300))
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return w * n, x * n, y * n, z * n


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped into [-pi, pi) (scalar form of :func:`offboard.frames.wrap_angle`)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def flat_feedforward(
    b1x: float, b1y: float, b1z: float,
    b2x: float, b2y: float, b2z: float,
    b3x: float, b3y: float, b3z: float,
    cpsi: float, spsi: float, tn: float,
    jx: float, jy: float, jz: float,
    sx: float, sy: float, sz: float,
    dyaw: float, ddyaw: float,
) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """Body rates and angular acceleration from jerk and snap, §II-B (eq. 15-23).

    Expressed on the axes ``b1, b2, b3`` (built from the heading ``psi`` as in
    eq. 11-12), with ``tn = u1/m = |r'' + g a3|``. The same algebra as
    :func:`offboard.planner.flatness.flat_to_state`, one sample, plain floats:

    * ``u1'/m = b3 . j`` (eq. 16), ``h = (j - (b3 . j) b3) / tn`` (eq. 17),
      ``Omega1 = -b2 . h``, ``Omega2 = b1 . h`` (eq. 18-19);
    * ``Omega3`` from the derivative of ``b1 . c2 = 0`` (eq. 21 in vector form);
    * the angular acceleration from eq. (22-23) projected on b1, b2 and the
      second derivative of the same identity.

    Returns ``(w1, w2, w3, dw1, dw2, dw3)``, rad/s and rad/s^2.
    """
    bj = b3x * jx + b3y * jy + b3z * jz
    hx, hy, hz = (jx - bj * b3x) / tn, (jy - bj * b3y) / tn, (jz - bj * b3z) / tn
    w1 = -(b2x * hx + b2y * hy + b2z * hz)
    w2 = b1x * hx + b1y * hy + b1z * hz
    b1c1 = b1x * cpsi + b1y * spsi
    b2c1 = b2x * cpsi + b2y * spsi
    b3c1 = b3x * cpsi + b3y * spsi
    b2c2 = b2y * cpsi - b2x * spsi
    b3c2 = b3y * cpsi - b3x * spsi
    w3 = (w2 * b3c2 + dyaw * b1c1) / b2c2
    s1 = b1x * sx + b1y * sy + b1z * sz
    s2 = b2x * sx + b2y * sy + b2z * sz
    v1 = s1 - 2.0 * bj * w2 - tn * w3 * w1
    v2 = s2 + 2.0 * bj * w1 - tn * w3 * w2
    dw1 = -v2 / tn
    dw2 = v1 / tn
    d_b2c2 = w1 * b3c2 - dyaw * b2c1
    d_b3c2 = -w1 * b2c2 - dyaw * b3c1
    d_b1c1 = w3 * b2c1 - w2 * b3c1
    dw3 = (dw2 * b3c2 + w2 * d_b3c2 + ddyaw * b1c1 + dyaw * d_b1c1 - w3 * d_b2c2) / b2c2
    return w1, w2, w3, dw1, dw2, dw3


def reference_feedforward(
    ax: float, ay: float, az: float,
    jx: float, jy: float, jz: float,
    sx: float, sy: float, sz: float,
    cpsi: float, spsi: float, dyaw: float, ddyaw: float, g: float,
) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """:func:`flat_feedforward` on the reference's own axes (eq. 9-12), in one call.

    Returns ``(w1, w2, w3, dw1, dw2, dw3)`` (rad/s, rad/s^2), all zero where the map
    is singular: a free-fall reference (``r'' = -g a3``, no thrust direction, eq. 9)
    or one with b3 along c2 (no heading, eq. 11).
    """
    tz = az + g
    tn = math.sqrt(ax * ax + ay * ay + tz * tz)
    if tn < 1e-6:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    b3x, b3y, b3z = ax / tn, ay / tn, tz / tn
    b1x, b1y, b1z = cpsi * b3z, spsi * b3z, -spsi * b3y - cpsi * b3x
    n = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
    if n < 1e-9:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    b1x, b1y, b1z = b1x / n, b1y / n, b1z / n
    return flat_feedforward(
        b1x, b1y, b1z,
        b3y * b1z - b3z * b1y, b3z * b1x - b3x * b1z, b3x * b1y - b3y * b1x,
        b3x, b3y, b3z, cpsi, spsi, tn, jx, jy, jz, sx, sy, sz, dyaw, ddyaw,
    )  # fmt: skip
