"""Saturation of thrust and attitude setpoints, the way a flight stack does it.

* :func:`limit_thrust_vector`: the desired force (eq. 52's numerator) limited in
  tilt with **altitude priority** (the vertical component is kept, the horizontal
  one shrinks, as PX4's ``ControlMath::limitTilt`` followed by its thrust
  projection ``T / (b3 . a3)``), then in magnitude with vertical priority and a
  horizontal margin (PX4 ``PositionControl::_velocityControl``), and finally kept
  above ``eps > 0`` (§VI: u1 > eps > 0 keeps the vehicle controllable).
* :func:`limit_tilt_roll_pitch`: the tilt limit for the (linear, unbounded)
  roll/pitch setpoints of the PID and LQR cascades (eq. 41-42).
* :func:`clamp`.

All scalar Python floats: these run every control tick. World ENU (a3 up).
"""

from __future__ import annotations

import math

__all__ = ["limit_thrust_vector", "limit_tilt_roll_pitch", "clamp"]


def clamp(value: float, lo: float, hi: float) -> float:
    """``value`` limited to ``[lo, hi]``."""
    return lo if value < lo else hi if value > hi else value


def limit_thrust_vector(
    fx_n: float,
    fy_n: float,
    fz_n: float,
    cos_max_tilt: float,
    tan_max_tilt: float,
    thrust_min_n: float,
    thrust_max_n: float,
    horizontal_margin_n: float = 0.0,
) -> tuple[float, float, float, bool]:
    """Limit a desired force vector (world ENU, N) in tilt and magnitude.

    1. Vertical floor: ``fz >= thrust_min cos(max_tilt)`` (a quadrotor cannot pull
       down; asking for it yields the least upward thrust).
    2. Tilt: if the angle to a3 exceeds ``max_tilt``, the horizontal part is
       shortened to ``fz tan(max_tilt)`` and ``fz`` is kept: altitude first.
    3. Magnitude: ``|f| <= thrust_max``. The vertical part may use
       ``sqrt(max^2 - min(h, margin)^2)``, the horizontal part what is left
       (and never more than the tilt limit allows).
    4. Floor: ``|f| >= thrust_min`` (eps of §VI), direction kept.

    Returns:
        ``(fx, fy, fz, saturated)``; ``saturated`` tells whether any limit acted
        (integrators use it for anti-windup).
    """
    saturated = False
    fz_floor = thrust_min_n * cos_max_tilt
    if fz_n < fz_floor:
        fz_n = fz_floor
        saturated = True
    h2 = fx_n * fx_n + fy_n * fy_n
    h_max = fz_n * tan_max_tilt
    if h2 > h_max * h_max:
        s = h_max / math.sqrt(h2)
        fx_n *= s
        fy_n *= s
        h2 = h_max * h_max
        saturated = True
    if h2 + fz_n * fz_n > thrust_max_n * thrust_max_n:
        saturated = True
        max2 = thrust_max_n * thrust_max_n
        reserved = min(h2, horizontal_margin_n * horizontal_margin_n)
        fz_top = math.sqrt(max2 - reserved)
        if fz_n > fz_top:
            fz_n = fz_top
        h_tilt = fz_n * tan_max_tilt  # a lower fz must not let the tilt grow past the limit
        h_room2 = min(max2 - fz_n * fz_n, h_tilt * h_tilt)
        if h2 > h_room2:
            s = math.sqrt(h_room2 / h2) if h2 > 0.0 else 0.0
            fx_n *= s
            fy_n *= s
            h2 = h_room2
    n2 = h2 + fz_n * fz_n
    if n2 < thrust_min_n * thrust_min_n:
        s = thrust_min_n / math.sqrt(n2)
        fx_n *= s
        fy_n *= s
        fz_n *= s
        saturated = True
    return fx_n, fy_n, fz_n, saturated


def limit_tilt_roll_pitch(roll_rad: float, pitch_rad: float, max_tilt_rad: float) -> tuple[float, float, bool]:
    """Limit the tilt of a roll/pitch setpoint of the linear laws (eq. 41-42), keeping its direction.

    The hover-linearized laws produce (roll, pitch) proportional to the desired
    horizontal acceleration, unbounded and not periodic. The pair is scaled down
    so that ``hypot(roll, pitch) <= max_tilt_rad``. The true tilt of
    ``Ry(pitch) Rx(roll)``, ``acos(cos(roll) cos(pitch))``, never exceeds that
    hypotenuse (a right spherical triangle is shorter than the flat one), and
    equals it for a single-axis tilt, so the limit holds exactly where it binds
    hardest and conservatively on the diagonals.

    Returns:
        ``(roll, pitch, limited)``.
    """
    h = math.sqrt(roll_rad * roll_rad + pitch_rad * pitch_rad)
    if h <= max_tilt_rad:
        return roll_rad, pitch_rad, False
    s = max_tilt_rad / h
    return roll_rad * s, pitch_rad * s, True
