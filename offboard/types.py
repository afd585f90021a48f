"""The value types that cross module boundaries.

All are frozen dataclasses holding numpy arrays (compared by identity, since
arrays have no single truth value). Units are SI and frames are
stated on every field: world **ENU**, body **FLU**, quaternions ``[w, x, y, z]``
rotating body -> world (see :mod:`offboard.frames`). Times are seconds on the
clock of whoever produced the value (mocap capture time for poses); the math
core never reads a clock, it is handed ``t_s``.

Array shapes: a single sample holds ``(3,)`` vectors and float scalars. Vectorized
producers (``Trajectory.sample`` with an array of times) return the same types
with a leading time axis: ``(N, 3)`` vectors and ``(N,)`` scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Pose", "VehicleState", "FlatOutput", "AttitudeThrust"]


@dataclass(frozen=True, slots=True, eq=False)
class Pose:
    """A rigid-body pose, as measured by motion capture.

    Attributes:
        t_s: capture time, s.
        position_enu_m: position of the body origin in the world, ENU, m.
        attitude_q_enu_flu: attitude, unit quaternion [w, x, y, z], FLU body -> ENU world.
    """

    t_s: float
    position_enu_m: np.ndarray
    attitude_q_enu_flu: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class VehicleState:
    """The full rigid-body state of the paper's eq. (6), with attitude as a quaternion.

    Attributes:
        t_s: time of validity, s.
        position_enu_m: r, ENU, m.
        velocity_enu_m_s: r dot, ENU, m/s.
        attitude_q_enu_flu: unit quaternion [w, x, y, z], FLU body -> ENU world (R of eq. 13).
        omega_flu_rad_s: body angular velocity ^B Omega^B in body (FLU) coordinates, rad/s.
    """

    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_m_s: np.ndarray
    attitude_q_enu_flu: np.ndarray
    omega_flu_rad_s: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class FlatOutput:
    """The flat outputs y = [r, psi] (eq. 7) and the derivatives the flatness map needs.

    Attributes:
        t_s: time, s (scalar, or (N,) for a vectorized sample).
        position_m: r, ENU, m.
        velocity_m_s: r', ENU, m/s.
        acceleration_m_s2: r'', ENU, m/s^2.
        jerk_m_s3: r''', ENU, m/s^3.
        snap_m_s4: r'''', ENU, m/s^4.
        yaw_rad: psi, rotation about world z (ENU, 0 = east, counter-clockwise), rad.
        yaw_rate_rad_s: psi', rad/s.
        yaw_acceleration_rad_s2: psi'', rad/s^2.
    """

    t_s: float | np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    jerk_m_s3: np.ndarray
    snap_m_s4: np.ndarray
    yaw_rad: float | np.ndarray
    yaw_rate_rad_s: float | np.ndarray = 0.0
    yaw_acceleration_rad_s2: float | np.ndarray = 0.0

    @staticmethod
    def hover(position_m: np.ndarray, yaw_rad: float = 0.0, t_s: float = 0.0) -> "FlatOutput":
        """A reference at rest at ``position_m`` (ENU, m) with heading ``yaw_rad``."""
        return FlatOutput(
            t_s, np.array(position_m, dtype=float), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), float(yaw_rad)
        )


@dataclass(frozen=True, slots=True, eq=False)
class AttitudeThrust:
    """What a position-level controller asks of the autopilot's attitude loop.

    Attributes:
        attitude_q_enu_flu: desired attitude R_d, unit quaternion [w, x, y, z], FLU -> ENU.
        body_rate_flu_rad_s: feed-forward body angular velocity ^D Omega^D, FLU, rad/s.
        angular_acceleration_flu_rad_s2: feed-forward body angular acceleration, FLU, rad/s^2.
        thrust_n: collective thrust u1 along b3, N (always in [eps, max] after saturation).
        thrust_normalized: the same thrust as the autopilot's normalized command, in [0, 1].
        moments_flu_n_m: body moments [u2, u3, u4], FLU, N m, for controllers that compute
            them (full-state LQR, the simulator's inner loop); ``None`` otherwise.
    """

    attitude_q_enu_flu: np.ndarray
    body_rate_flu_rad_s: np.ndarray
    angular_acceleration_flu_rad_s2: np.ndarray
    thrust_n: float
    thrust_normalized: float
    moments_flu_n_m: np.ndarray | None = None
