"""PX4 behaviour as a pure, clock-free state machine.

The :class:`Autopilot` is fed with simulated time and decoded messages and
answers with command acknowledgements, status texts and, at every control step,
an actuator *demand* for the inner loop (:mod:`sitl_stub.attitude_loop`). It
reads no clock, opens no socket and imports no MAVLink library, so every rule
below is unit-testable (``tests/sitl/test_autopilot.py``).

What it models, after PX4's commander (``Commander::handle_command``), the
failsafe framework and the multicopter land detector:

* **Modes** (``px4_custom_mode.h``): ``custom_mode`` carries the main mode in
  bits 16-23 and the sub mode in bits 24-31. Supported: POSCTL (without RC it
  holds position, see deviations), AUTO.LOITER (hold), AUTO.TAKEOFF, AUTO.LAND
  and OFFBOARD. Modes that need manual control input (MANUAL, STABILIZED, ACRO,
  ALTCTL) and those that need a mission or navigator features the stub lacks
  (MISSION, RTL, FOLLOW_TARGET, PRECLAND) are refused with
  ``MAV_RESULT_TEMPORARILY_REJECTED``, the result PX4 gives when a mode cannot run.
* **Offboard check**: switching to OFFBOARD is accepted only while setpoints
  arrive, the last one younger than ``COM_OF_LOSS_T`` (PX4's ``offboardCheck``);
  otherwise the command is answered ``TEMPORARILY_REJECTED`` (PX4 answers a
  refused mode switch so; not ``DENIED``).
* **Offboard loss**: in OFFBOARD, no setpoint for ``COM_OF_LOSS_T`` starts a
  failsafe: the vehicle holds (AUTO.LOITER) for ``COM_FAIL_ACT_T``, then takes the
  action of ``COM_OBL_RC_ACT`` (4 = Land by default here; 5 = Hold; 6 = Terminate,
  see flight termination; 7 = Disarm; 0-3 need RC or RTL and fall back to Land). The user's intention stays OFFBOARD,
  so fresh setpoints clear the failsafe and return to OFFBOARD, as PX4's
  failsafe framework does for this condition.
* **Arming** (``MAV_CMD_COMPONENT_ARM_DISARM``, 400): arming is refused when the
  current mode cannot run (e.g. OFFBOARD with no setpoints); param2 = 21196 does
  not skip these checks, since PX4 runs them for every external arm command
  (``arm(reason, from_external || !forced)``). Disarming in the air is refused
  unless param2 is 21196, which disarms at once (kill).
* **Flight termination** (``MAV_CMD_DO_FLIGHTTERMINATION``, 185, after ``Commander::handle_command``
  of v1.15/v1.16): param1 > 0.5 while armed is ACCEPTED and terminates; param1 <= 0.5 (or NaN), or
  disarmed, is DENIED. Termination stops the motors at once and latches: the mode is TERMINATION
  (custom main mode 10), HEARTBEAT ``system_status`` is MAV_STATE_FLIGHT_TERMINATION (8), mode changes
  are refused and arming is refused (TEMPORARILY_REJECTED and a critical STATUSTEXT) until a reboot.
* **Reboot** (``MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN``, 246): param1 = 1 while disarmed is ACCEPTED and the
  state machine restarts as from a fresh boot (home at the current position, parameters kept, the
  termination latch cleared); param1 = 0 is ACCEPTED and does nothing; anything else, or armed, DENIED.
* **Land detector**: ``landed`` once the vehicle touches the ground and its
  vertical speed stays below ``LNDMC_Z_VEL_MAX`` and its horizontal speed below
  ``LNDMC_XY_VEL_MAX`` (PX4's default 1.5 m/s) for ``LNDMC_TRIG_TIME``; auto-disarm
  ``COM_DISARM_LAND`` after landing, and ``COM_DISARM_PRFLT`` after arming
  without taking off.
* **SET_ATTITUDE_TARGET** (PX4's ``handle_message_set_attitude_target``): an
  offboard signal only if it carries an attitude (type_mask bit 128 clear) or
  roll and pitch rates (bits 1 and 2 clear). With an attitude: the quaternion
  (FRD -> NED) and, as feed-forward, the yaw rate only (``yaw_sp_move_rate``)
  unless ``attitude_rate_feedforward = "all"``; type_mask 3 is attitude + thrust +
  yaw rate, 7 (MAVSDK's ``set_attitude``) attitude + thrust. With bit 128: body
  rates + thrust. Thrust: normalized, through the vehicle's thrust model; bit 64
  leaves it at zero (as PX4), bit 32 takes ``-thrust_body[2]``. A setpoint whose
  quaternion, used rates or thrust are not finite is dropped (no signal, no demand).
* **Vision odometry** (PX4's ``handle_message_odometry``): ODOMETRY with
  estimator_type UNKNOWN, NAIVE, VISION or VIO is taken as EKF2 takes external
  vision; MOCAP is not fused (warned once), other types are refused. It is
  flagged stale after ``vision_timeout_s`` (the SYS_STATUS vision-position
  health bit and a STATUSTEXT on each change).
* **Parameters**: the PX4 parameters above are readable and settable by name
  (``PARAM_*`` protocol in :mod:`sitl_stub.sim`), within PX4's bounds.

Known deviations from PX4 (kept simple on purpose):

* The position estimate is the simulator's truth; vision odometry sets health
  flags but does not feed an estimator, and losing it does not degrade modes.
* No RC: POSCTL holds position instead of following sticks, and the offboard
  loss actions that need RC (COM_OBL_RC_ACT 0-2) or RTL (3) land instead.
* PX4 keeps the mode in force when it arms; the stub too, but a landed vehicle
  in hold or position mode stays on the ground until a takeoff or offboard
  setpoint lifts it (as PX4's land detector keeps it "landed").
* Termination disarms at once; PX4 keeps the vehicle armed with its outputs locked down for
  ``COM_KILL_DISARM`` (5 s) before "Disarmed by lockdown". A reboot restarts the autopilot state
  only: simulated time (``time_boot_ms``) and the links' stream rates go on (see :mod:`sitl_stub.sim`).
* Only the commands listed in :class:`MAV_CMD` are executed; all others are
  answered UNSUPPORTED, including some that PX4 would run (DO_REPOSITION,
  NAV_RETURN_TO_LAUNCH, MISSION_START, ...). DO_GRIPPER is acknowledged and
  recorded; the physics closes the gripper on contact by itself.

Frames: demands are in the project's ENU/FLU convention (see
:mod:`offboard.frames`); MAVLink NED/FRD quantities are converted with
:mod:`offboard.frames` when they enter (:meth:`Autopilot.handle_attitude_target`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from offboard import frames
from offboard.config import Table

__all__ = [
    "NavState",
    "LandedState",
    "AutopilotParams",
    "CommandLong",
    "CommandAck",
    "StatusText",
    "MessageRequest",
    "MessageInterval",
    "GripperAction",
    "AttitudeSetpoint",
    "VisionOdometry",
    "IdleDemand",
    "AttitudeDemand",
    "RateDemand",
    "PositionDemand",
    "Autopilot",
    "custom_mode_of",
    "nav_state_of",
    "load_autopilot_params",
    "MAV_RESULT",
    "MAV_CMD",
]

# MAVLink numbers used here (common.xml), kept local so this module imports no MAVLink library.
class MAV_RESULT(enum.IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class MAV_CMD(enum.IntEnum):
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_FLIGHTTERMINATION = 185
    DO_GRIPPER = 211
    PREFLIGHT_REBOOT_SHUTDOWN = 246
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520


MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_GUIDED_ENABLED = 8

LNDMC_XY_VEL_MAX_M_S = 1.5  # PX4's LNDMC_XY_VEL_MAX default: largest horizontal speed still landed, m/s

FORCE_MAGIC = 21196  # param2 of ARM_DISARM: skip checks / kill

MSG_ID_HEARTBEAT = 0
MSG_ID_AUTOPILOT_VERSION = 148
MSG_ID_HOME_POSITION = 242

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK)
TYPEMASK_ROLL_RATE_IGNORE = 1
TYPEMASK_PITCH_RATE_IGNORE = 2
TYPEMASK_YAW_RATE_IGNORE = 4
TYPEMASK_THRUST_BODY_SET = 32
TYPEMASK_THROTTLE_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128


class NavState(enum.Enum):
    """PX4 navigation states, valued by their (main mode, sub mode) of ``px4_custom_mode.h``."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    AUTO_FOLLOW_TARGET = (4, 8)
    AUTO_PRECLAND = (4, 9)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STAB = (7, 0)
    TERMINATION = (10, 0)  # PX4_CUSTOM_MAIN_MODE_TERMINATION (v1.16+): flight termination, latched until reboot

    @property
    def label(self) -> str:
        """PX4's own name, e.g. ``AUTO.LOITER``."""
        main, sub = self.value
        if main == 4:
            return "AUTO." + self.name.removeprefix("AUTO_")
        return self.name


_RUNNABLE = {NavState.POSCTL, NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF, NavState.AUTO_LAND, NavState.OFFBOARD}
_BY_MAIN_SUB = {s.value: s for s in NavState}


def custom_mode_of(state: NavState) -> int:
    """HEARTBEAT ``custom_mode`` of a navigation state: main mode << 16 | sub mode << 24."""
    main, sub = state.value
    return (main << 16) | (sub << 24)


def nav_state_of(custom_mode: int) -> NavState | None:
    """Inverse of :func:`custom_mode_of` (``None`` for an unknown pair)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main != 4:
        sub = 0
    return _BY_MAIN_SUB.get((main, sub))


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE, as EXTENDED_SYS_STATE reports it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class AutopilotParams:
    """PX4 parameters the stub honours (names as in PX4; units in the comments).

    Attributes:
        COM_OF_LOSS_T: offboard setpoint timeout, s (PX4 default 1.0).
        COM_OBL_RC_ACT: action after offboard loss (PX4 enum; 4 = Land, 5 = Hold, 6 = Terminate, 7 = Disarm;
            stub default 4, PX4's 0 = Position needs RC).
        COM_FAIL_ACT_T: hold time before a failsafe action, s (PX4 default 5).
        COM_DISARM_LAND: auto-disarm delay after landing, s; <= 0 disables (PX4 default 2).
        COM_DISARM_PRFLT: auto-disarm if no takeoff after arming, s; <= 0 disables (PX4 default 10).
        MIS_TAKEOFF_ALT: takeoff altitude above home, m (PX4 default 2.5).
        MPC_TKO_SPEED: takeoff climb rate, m/s (PX4 default 1.5).
        MPC_LAND_SPEED: landing descent rate, m/s (PX4 default 0.7).
        LNDMC_TRIG_TIME: land detector trigger time, s (PX4 default 1.0).
        LNDMC_Z_VEL_MAX: largest vertical speed still counted as landed, m/s (PX4 default 0.5).
        vision_timeout_s: age after which external vision is stale, s (stub's own; EKF2-like).
        require_vision_to_arm: refuse arming without fresh vision odometry (stub's own).
        attitude_rate_feedforward: with an attitude setpoint, which body rates feed forward:
            ``"yaw"`` (PX4: only the yaw rate, as ``yaw_sp_move_rate``) or ``"all"`` (every
            rate the type_mask does not ignore, as the desired Omega of eq. 59; stub's own).
        system_id: MAV_SYS_ID.
        origin_lat_deg, origin_lon_deg, origin_alt_m: geodetic position of the world (mocap) origin,
            deg, deg, m AMSL (default: PX4 SITL's site). LOCAL_POSITION_NED is in the world frame,
            as PX4's EKF2 reports it when external vision is its position reference.
    """

    COM_OF_LOSS_T: float = 1.0
    COM_OBL_RC_ACT: int = 4
    COM_FAIL_ACT_T: float = 5.0
    COM_DISARM_LAND: float = 2.0
    COM_DISARM_PRFLT: float = 10.0
    MIS_TAKEOFF_ALT: float = 2.5
    MPC_TKO_SPEED: float = 1.5
    MPC_LAND_SPEED: float = 0.7
    LNDMC_TRIG_TIME: float = 1.0
    LNDMC_Z_VEL_MAX: float = 0.5
    vision_timeout_s: float = 0.5
    require_vision_to_arm: bool = False
    attitude_rate_feedforward: str = "yaw"
    system_id: int = 1
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0


def load_autopilot_params(t: Table, system_id: int | None = None) -> AutopilotParams:
    """Read an ``[autopilot]`` table (every key optional, defaults as PX4's)."""
    d = AutopilotParams()
    p = AutopilotParams(
        COM_OF_LOSS_T=t.number("COM_OF_LOSS_T", d.COM_OF_LOSS_T, lo=0.0, lo_open=True, hi=60.0),
        COM_OBL_RC_ACT=t.integer("COM_OBL_RC_ACT", d.COM_OBL_RC_ACT, lo=0, hi=7),
        COM_FAIL_ACT_T=t.number("COM_FAIL_ACT_T", d.COM_FAIL_ACT_T, lo=0.0, hi=25.0),
        COM_DISARM_LAND=t.number("COM_DISARM_LAND", d.COM_DISARM_LAND, lo=-1.0, hi=20.0),
        COM_DISARM_PRFLT=t.number("COM_DISARM_PRFLT", d.COM_DISARM_PRFLT, lo=-1.0, hi=60.0),
        MIS_TAKEOFF_ALT=t.number("MIS_TAKEOFF_ALT", d.MIS_TAKEOFF_ALT, lo=0.0, hi=100.0),
        MPC_TKO_SPEED=t.number("MPC_TKO_SPEED", d.MPC_TKO_SPEED, lo=0.0, lo_open=True, hi=5.0),
        MPC_LAND_SPEED=t.number("MPC_LAND_SPEED", d.MPC_LAND_SPEED, lo=0.0, lo_open=True, hi=5.0),
        LNDMC_TRIG_TIME=t.number("LNDMC_TRIG_TIME", d.LNDMC_TRIG_TIME, lo=0.0, hi=10.0),
        LNDMC_Z_VEL_MAX=t.number("LNDMC_Z_VEL_MAX", d.LNDMC_Z_VEL_MAX, lo=0.0, lo_open=True, hi=5.0),
        vision_timeout_s=t.number("vision_timeout_s", d.vision_timeout_s, lo=0.0, lo_open=True, hi=10.0),
        require_vision_to_arm=t.boolean("require_vision_to_arm", d.require_vision_to_arm),
        attitude_rate_feedforward=t.string(
            "attitude_rate_feedforward", d.attitude_rate_feedforward, choices=("yaw", "all")
        ),
        system_id=t.integer("system_id", d.system_id, lo=1, hi=250),
        origin_lat_deg=t.number("origin_lat_deg", d.origin_lat_deg, lo=-90.0, hi=90.0),
        origin_lon_deg=t.number("origin_lon_deg", d.origin_lon_deg, lo=-180.0, hi=180.0),
        origin_alt_m=t.number("origin_alt_m", d.origin_alt_m, lo=-500.0, hi=9000.0),
    )
    t.reject_unknown()
    if system_id is not None:
        p = AutopilotParams(**{**p.__dict__, "system_id": system_id})
    return p


# --- inputs -------------------------------------------------------------------


@dataclass(frozen=True)
class CommandLong:
    """A COMMAND_LONG (or COMMAND_INT, with x/y/z as params 5-7) as the autopilot sees it."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int = 255
    source_component: int = 190
    target_system: int = 0
    target_component: int = 0


@dataclass(frozen=True)
class AttitudeSetpoint:
    """A decoded SET_ATTITUDE_TARGET, still in MAVLink's frames.

    Attributes:
        time_boot_ms: the sender's timestamp, ms (the lockstep contract uses it).
        type_mask: ATTITUDE_TARGET_TYPEMASK bits.
        q_ned_frd: attitude quaternion [w, x, y, z], FRD body -> NED world (4 floats or an array).
        body_rate_frd_rad_s: roll, pitch, yaw rate, FRD, rad/s (3 floats or an array).
        thrust_normalized: collective thrust in [0, 1].
        thrust_body: the MAVLink 2 extension ``thrust_body`` (normalized, FRD), used with
            type_mask bit 32 (THRUST_BODY_SET); ``None`` when absent.
    """

    time_boot_ms: int
    type_mask: int
    q_ned_frd: tuple[float, float, float, float] | np.ndarray
    body_rate_frd_rad_s: tuple[float, float, float] | np.ndarray
    thrust_normalized: float
    thrust_body: tuple[float, float, float] | np.ndarray | None = None


@dataclass(frozen=True)
class VisionOdometry:
    """An ODOMETRY from the app (external vision), MAVLink frames.

    Attributes:
        time_usec: the sender's timestamp, us.
        position_ned_m: position, NED (LOCAL_ENU and LOCAL_FLU already converted, as PX4's
            receiver does), m; NaN when the frame is one PX4 does not take.
        q_ned_frd: attitude [w, x, y, z] as sent (FRD -> NED for LOCAL_NED; not converted for
            the ENU/FLU frames, and not used by the stub, which flies on its own truth).
        estimator_type: MAV_ESTIMATOR_TYPE (0 unknown, 1 naive, 2 VISION, 3 VIO, 6 MOCAP...).
        frame_id: MAV_FRAME of the pose, as sent.
    """

    time_usec: int
    position_ned_m: np.ndarray
    q_ned_frd: np.ndarray
    estimator_type: int
    frame_id: int = 1


# --- outputs ------------------------------------------------------------------


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: MAV_RESULT
    target_system: int
    target_component: int


@dataclass(frozen=True)
class StatusText:
    """STATUSTEXT: severity is MAV_SEVERITY (2 critical, 4 warning, 6 info)."""

    severity: int
    text: str


@dataclass(frozen=True)
class MessageRequest:
    """Send message ``message_id`` once now (REQUEST_MESSAGE and its ancestors)."""

    message_id: int


@dataclass(frozen=True)
class MessageInterval:
    """Stream ``message_id`` every ``interval_us`` (0 = default rate, -1 = stop)."""

    message_id: int
    interval_us: int


@dataclass(frozen=True)
class GripperAction:
    """MAV_CMD_DO_GRIPPER: ``grab`` True to grab, False to release."""

    instance: int
    grab: bool


@dataclass(frozen=True)
class IdleDemand:
    """Motors off (``armed`` False) or spinning at idle on the ground (``armed`` True)."""

    armed: bool


@dataclass(frozen=True)
class AttitudeDemand:
    """Attitude + thrust (+ body-rate feed-forward): the inner loop's eq. (59) input.

    Attributes:
        attitude_q_enu_flu: R_d, [w, x, y, z], FLU -> ENU.
        body_rate_ff_flu_rad_s: feed-forward angular velocity in the desired frame (D Omega D), FLU, rad/s.
        thrust_n: collective thrust, N.
    """

    attitude_q_enu_flu: np.ndarray
    body_rate_ff_flu_rad_s: np.ndarray
    thrust_n: float


@dataclass(frozen=True)
class RateDemand:
    """Body rates + thrust (SET_ATTITUDE_TARGET with the attitude ignored).

    Attributes:
        body_rate_flu_rad_s: FLU, rad/s.
        thrust_n: N.
    """

    body_rate_flu_rad_s: np.ndarray
    thrust_n: float


@dataclass(frozen=True)
class PositionDemand:
    """What PX4's position controller is asked in hold, takeoff and land.

    Attributes:
        position_enu_m: position setpoint, ENU, m.
        velocity_enu_m_s: velocity feed-forward, ENU, m/s.
        yaw_rad: heading about ENU z, rad.
        track_z: False to ignore the z position and fly ``velocity_enu_m_s[2]`` (landing).
        max_climb_m_s: largest upward speed, m/s.
    """

    position_enu_m: np.ndarray
    velocity_enu_m_s: np.ndarray
    yaw_rad: float
    track_z: bool = True
    max_climb_m_s: float = 3.0


Demand = IdleDemand | AttitudeDemand | RateDemand | PositionDemand


_SQRT_HALF = math.sqrt(0.5)


def quat_ned_frd_to_enu_flu_floats(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float, float]:
    """:func:`offboard.frames.quat_ned_frd_to_enu_flu` on 4 floats (the autopilot's per-setpoint path).

    ``q_enu_flu = q_(ned->enu) * q_ned_frd * q_(flu->frd)`` with ``q_(ned->enu) = (0, s, s, 0)``,
    ``s = sqrt(1/2)``, and ``q_(flu->frd) = (0, 1, 0, 0)``, multiplied out; normalized with ``w >= 0``.
    Raises ValueError for a quaternion with no direction, as the numpy version.
    """
    s = _SQRT_HALF
    # a = (0, s, s, 0) * q
    aw = -s * qx - s * qy
    ax = s * qw + s * qz
    ay = s * qw - s * qz
    az = s * qy - s * qx
    # a * (0, 1, 0, 0)
    w, x, y, z = -ax, aw, az, -ay
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-12 or not math.isfinite(n):
        raise ValueError(f"quaternion {[qw, qx, qy, qz]} has no direction (norm {n})")
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def _used_fields_finite(sp: AttitudeSetpoint, yaw_rate_only: bool) -> bool:
    """Whether every body rate and thrust value the demand will use is finite.

    Used means not ignored by the type_mask; with an attitude and ``yaw_rate_only`` (PX4's
    ``yaw_sp_move_rate``) the roll and pitch rates are not used whatever the mask says.
    """
    mask = sp.type_mask
    p, q, r = sp.body_rate_frd_rad_s  # per axis, written out: this runs for every setpoint
    if not yaw_rate_only:
        if not mask & TYPEMASK_ROLL_RATE_IGNORE and not math.isfinite(p):
            return False
        if not mask & TYPEMASK_PITCH_RATE_IGNORE and not math.isfinite(q):
            return False
    if not mask & TYPEMASK_YAW_RATE_IGNORE and not math.isfinite(r):
        return False
    if mask & TYPEMASK_THRUST_BODY_SET and sp.thrust_body is not None:
        return math.isfinite(sp.thrust_body[2])
    return bool(mask & TYPEMASK_THROTTLE_IGNORE) or math.isfinite(sp.thrust_normalized)


@dataclass
class _Hold:
    position_enu_m: np.ndarray
    yaw_rad: float


class Autopilot:
    """PX4's mode, arming and failsafe logic for one vehicle.

    Args:
        params: the PX4 parameters.
        normalized_to_newtons: the vehicle's thrust model, normalized [0, 1] -> N.
        initial_position_enu_m: where the vehicle boots (home), ENU, m.
        initial_yaw_rad: its heading, rad (ENU).
        available_message_ids: messages the links can send; REQUEST_MESSAGE for others is DENIED and
            SET_MESSAGE_INTERVAL FAILED, as PX4 answers for an id it has no stream for (``None``: accept
            every id).

    Call order per simulation step (all times in simulated seconds, ``t_s``):
    ``handle_*`` for each message received, then :meth:`update` once, which
    returns the demand. :meth:`drain` hands out what must be sent.
    """

    def __init__(
        self,
        params: AutopilotParams,
        normalized_to_newtons: Callable[[float], float],
        initial_position_enu_m: np.ndarray | None = None,
        initial_yaw_rad: float = 0.0,
        available_message_ids: frozenset[int] | None = None,
    ) -> None:
        self.params = params
        self.available_message_ids = available_message_ids
        self._to_newtons = normalized_to_newtons
        self._out: list = []
        self._boot(initial_position_enu_m, initial_yaw_rad)

    def _boot(self, position_enu_m, yaw_rad: float) -> None:
        """The state of a fresh boot at ``position_enu_m`` (home): at construction and after a reboot command.
        Parameters survive (PX4 keeps them in storage), so does the outgoing queue."""
        initial_position_enu_m, initial_yaw_rad = position_enu_m, yaw_rad
        self.armed = False
        self.user_intention = NavState.POSCTL
        self.nav_state = NavState.POSCTL
        self.home_enu_m = np.zeros(3) if initial_position_enu_m is None else np.array(initial_position_enu_m, float)
        self._position_enu_m = self.home_enu_m.copy()
        self._velocity_enu_m_s = np.zeros(3)
        self._yaw_rad = float(initial_yaw_rad)
        self._offboard_cache: tuple = (None, None, None)  # (setpoint, params, its demand), by identity
        self.landed = True
        self._ground_since_s: float | None = 0.0
        self._landed_since_s: float | None = 0.0
        self._armed_at_s: float | None = None
        self._taken_off_since_arming = False
        self._last_setpoint_s: float | None = None
        self.last_setpoint: AttitudeSetpoint | None = None
        self._last_vision_s: float | None = None
        self._odometry_types_warned: set[int] = set()
        self.last_vision: VisionOdometry | None = None
        self.vision_ok = False
        self.failsafe = False
        self._failsafe_since_s: float | None = None
        self._hold: _Hold | None = None
        self._takeoff_target_z_m: float | None = None
        self.killed = False
        self.terminated = False
        self._reboot_requested = False
        self._t_s = 0.0

    # --- status the telemetry reads --------------------------------------------

    @property
    def custom_mode(self) -> int:
        return custom_mode_of(self.nav_state)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode as PX4 fills it."""
        m = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            m |= MAV_MODE_FLAG_SAFETY_ARMED
        s = self.nav_state
        if s is NavState.TERMINATION:
            return m  # no control loop runs: no manual, stabilize, guided or auto flag
        if s in (NavState.MANUAL, NavState.ACRO, NavState.STAB, NavState.ALTCTL, NavState.POSCTL):
            m |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if s not in (NavState.MANUAL, NavState.ACRO):
            m |= MAV_MODE_FLAG_STABILIZE_ENABLED
        if s in (NavState.POSCTL, NavState.OFFBOARD) or s.value[0] == 4:
            m |= MAV_MODE_FLAG_GUIDED_ENABLED
        if s.value[0] == 4 or s is NavState.OFFBOARD:
            m |= MAV_MODE_FLAG_AUTO_ENABLED
        return m

    @property
    def system_status(self) -> int:
        """MAV_STATE: 3 standby, 4 active, 5 critical (failsafe), 8 flight termination.

        As PX4's HEARTBEAT stream (streams/HEARTBEAT.hpp): the termination override wins over the
        arming state, so a terminated vehicle reports 8 until it reboots.
        """
        if self.terminated:
            return 8
        if self.failsafe:
            return 5
        return 4 if self.armed else 3

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.nav_state is NavState.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.nav_state is NavState.AUTO_LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def prearm_ok(self, t_s: float) -> bool:
        """SYS_STATUS's pre-arm bit: armed, or arming would be accepted now."""
        if self.armed:
            return True
        if self.terminated or not self._can_run(t_s, self.nav_state):
            return False
        return self.vision_ok or not self.params.require_vision_to_arm

    def offboard_signal_ok(self, t_s: float) -> bool:
        """PX4's offboard check: the last setpoint is younger than COM_OF_LOSS_T."""
        return self._last_setpoint_s is not None and (t_s - self._last_setpoint_s) < self.params.COM_OF_LOSS_T

    # --- parameters (PX4 names) ------------------------------------------------------

    PARAM_INT = ("COM_OBL_RC_ACT", "MAV_SYS_ID")
    PARAM_NAMES = (
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "COM_FAIL_ACT_T",
        "COM_DISARM_LAND",
        "COM_DISARM_PRFLT",
        "MIS_TAKEOFF_ALT",
        "MPC_TKO_SPEED",
        "MPC_LAND_SPEED",
        "LNDMC_TRIG_TIME",
        "LNDMC_Z_VEL_MAX",
        "MAV_SYS_ID",
    )
    _PARAM_BOUNDS = {
        "COM_OF_LOSS_T": (0.001, 60.0),
        "COM_OBL_RC_ACT": (0, 7),
        "COM_FAIL_ACT_T": (0.0, 25.0),
        "COM_DISARM_LAND": (-1.0, 20.0),
        "COM_DISARM_PRFLT": (-1.0, 60.0),
        "MIS_TAKEOFF_ALT": (0.0, 100.0),
        "MPC_TKO_SPEED": (0.01, 5.0),
        "MPC_LAND_SPEED": (0.01, 5.0),
        "LNDMC_TRIG_TIME": (0.0, 10.0),
        "LNDMC_Z_VEL_MAX": (0.01, 5.0),
    }

    def param_value(self, name: str) -> float | int | None:
        """A parameter by its PX4 name (``None`` if the stub has no such parameter)."""
        if name == "MAV_SYS_ID":
            return self.params.system_id
        if name not in self.PARAM_NAMES:
            return None
        return getattr(self.params, name)

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET: apply a value within PX4's bounds; False (value kept) otherwise or if read-only."""
        if name not in self._PARAM_BOUNDS or not math.isfinite(value):
            return False
        lo, hi = self._PARAM_BOUNDS[name]
        if not lo <= value <= hi:
            return False
        v = int(round(value)) if name in self.PARAM_INT else float(value)
        self.params = replace(self.params, **{name: v})
        return True

    def drain(self) -> list:
        """Every CommandAck, StatusText, MessageRequest, MessageInterval, GripperAction since the last call."""
        out, self._out = self._out, []
        return out

    # --- inputs ----------------------------------------------------------------

    def handle_attitude_target(self, t_s: float, sp: AttitudeSetpoint) -> None:
        """A SET_ATTITUDE_TARGET arrived at ``t_s``.

        As PX4's ``handle_message_set_attitude_target``: it is an offboard signal only if it
        carries an attitude (bit 128 clear) or body rates (roll and pitch rate bits clear).
        """
        mask = sp.type_mask
        attitude = not mask & TYPEMASK_ATTITUDE_IGNORE
        body_rates = not mask & TYPEMASK_ROLL_RATE_IGNORE and not mask & TYPEMASK_PITCH_RATE_IGNORE
        if not (attitude or body_rates):
            return
        if attitude:
            qw, qx, qy, qz = sp.q_ned_frd  # plain floats: numpy on a 4-vector costs more than the test
            finite = math.isfinite(qw) and math.isfinite(qx) and math.isfinite(qy) and math.isfinite(qz)
            if not finite or qw * qw + qx * qx + qy * qy + qz * qz < 1e-6:
                return  # an attitude that is no rotation cannot be flown
        yaw_rate_only = attitude and self.params.attitude_rate_feedforward == "yaw"
        if not _used_fields_finite(sp, yaw_rate_only):
            return  # a NaN or infinite rate or thrust the demand would use must not reach the physics
        self._last_setpoint_s = t_s
        self.last_setpoint = sp
        if self.failsafe and self.user_intention is NavState.OFFBOARD:
            self._clear_failsafe(t_s, "Offboard setpoints regained")

    def handle_odometry(self, t_s: float, odom: VisionOdometry) -> None:
        """An ODOMETRY from the app, sorted as PX4's receiver does by estimator_type: UNKNOWN, NAIVE,
        VISION and VIO feed EKF2's external vision; MOCAP goes to a topic EKF2 does not fuse (warned
        once); the others are refused (critical text, once per type)."""
        et = odom.estimator_type
        if et not in (0, 1, 2, 3):
            if et not in self._odometry_types_warned:
                self._odometry_types_warned.add(et)
                if et == 6:
                    self._text(4, "ODOMETRY estimator_type MOCAP is not fused by EKF2: send VISION")
                else:
                    self._text(2, f"ODOMETRY: estimator_type {et} unsupported")
            return
        if not np.all(np.isfinite(odom.position_ned_m)):
            return
        self._last_vision_s = t_s
        self.last_vision = odom

    def handle_command(self, t_s: float, cmd: CommandLong) -> CommandAck:
        """Execute a command and return (and queue) its acknowledgement."""
        self._t_s = t_s
        mark = len(self._out)
        result = self._execute(t_s, cmd)
        ack = CommandAck(cmd.command, result, cmd.source_system, cmd.source_component)
        self._out.insert(mark, ack)  # the ACK goes out before the texts the command produced
        if self._reboot_requested:
            # PX4 answers the reboot command first, then restarts; here the state restarts at once
            self._boot(np.array(self._position_enu_m, dtype=float), self._yaw_rad)
        return ack

    # --- the step ----------------------------------------------------------------

    def update(
        self,
        t_s: float,
        position_enu_m: np.ndarray | tuple[float, float, float],
        velocity_enu_m_s: np.ndarray | tuple[float, float, float],
        yaw_rad: float,
        on_ground: bool,
    ) -> Demand:
        """Advance the state machine to ``t_s`` with the vehicle's estimate, return the demand.

        Args:
            t_s: simulated time, s.
            position_enu_m, velocity_enu_m_s: the estimate, ENU, m and m/s (arrays, or 3 floats as the
                simulator passes them on its per-step path).
            yaw_rad: heading about ENU z, rad.
            on_ground: ground contact (the physics' touchdown), the land detector's input.
        """
        self._t_s = t_s
        # kept as given (an array or a tuple of floats): read by index, copied into arrays where kept
        self._position_enu_m = position_enu_m
        self._velocity_enu_m_s = velocity_enu_m_s
        self._yaw_rad = float(yaw_rad)
        self._update_vision(t_s)
        self._update_land_detector(t_s, on_ground)
        self._update_offboard_failsafe(t_s)
        self._update_auto_disarm(t_s)
        self._update_mode_completion(t_s)
        return self._demand(t_s)

    # --- internals -----------------------------------------------------------------

    def _text(self, severity: int, text: str) -> None:
        self._out.append(StatusText(severity, text))

    def _execute(self, t_s: float, cmd: CommandLong) -> MAV_RESULT:
        p = cmd.params
        c = cmd.command
        if c == MAV_CMD.COMPONENT_ARM_DISARM:
            action = round(p[0]) if math.isfinite(p[0]) else -1
            forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
            if action == 1:
                return self._arm(t_s)
            if action == 0:
                return self._disarm(t_s, forced, "external command")
            self._text(2, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
            return MAV_RESULT.UNSUPPORTED
        if c == MAV_CMD.DO_SET_MODE:
            return self._set_mode_command(t_s, p)
        if c == MAV_CMD.NAV_TAKEOFF:
            # navigator (Navigator::run, Takeoff::set_takeoff_position, v1.15/v1.16): param7 is AMSL whatever
            # COMMAND_INT's frame says (the receiver passes z on unchanged); NaN, or below home +
            # MIS_TAKEOFF_ALT, takes home + MIS_TAKEOFF_ALT; never below the current altitude
            alt_amsl = p[6]
            min_z = self.home_enu_m[2] + self.params.MIS_TAKEOFF_ALT
            if math.isfinite(alt_amsl) and alt_amsl - self.params.origin_alt_m >= min_z:
                target_z = alt_amsl - self.params.origin_alt_m
            else:
                target_z = min_z
                self._text(6, "Using minimum takeoff altitude: %.2f m" % self.params.MIS_TAKEOFF_ALT)
            target_z = max(target_z, float(self._position_enu_m[2]))
            if not self._change_intention(t_s, NavState.AUTO_TAKEOFF):
                return MAV_RESULT.TEMPORARILY_REJECTED
            self._takeoff_target_z_m = float(target_z)
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.NAV_LAND:
            if not self._change_intention(t_s, NavState.AUTO_LAND):
                return MAV_RESULT.TEMPORARILY_REJECTED
            self._text(6, "Landing at current position")
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.DO_FLIGHTTERMINATION:
            # Commander::handle_command (v1.15/v1.16 and main): DENIED unless param1 > 0.5 (so 0, other small
            # values and NaN are DENIED; 2 terminates as 1 does), DENIED when disarmed, else the user intention
            # becomes TERMINATION (ACCEPTED). No circuit breaker is consulted for the command.
            if not p[0] > 0.5 or not self.armed:
                return MAV_RESULT.DENIED
            self._terminate(t_s, "flight termination command")
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN:
            # Commander::handle_command: param1 (truncated to int) 0 = nothing for the autopilot (ACCEPTED);
            # 1 = reboot, only when disarmed (ACCEPTED, then the reboot); anything else, or armed, DENIED
            # (SITL has no power control for 2 = shutdown; 3 = bootloader is not modelled)
            action = int(p[0]) if math.isfinite(p[0]) else -1
            if action == 0:
                return MAV_RESULT.ACCEPTED
            if action == 1 and not self.armed:
                self._reboot_requested = True
                return MAV_RESULT.ACCEPTED
            return MAV_RESULT.DENIED
        if c == MAV_CMD.DO_GRIPPER:
            action = round(p[1]) if math.isfinite(p[1]) else -1
            if action not in (0, 1):
                return MAV_RESULT.DENIED
            self._out.append(GripperAction(int(p[0]) if math.isfinite(p[0]) else 0, grab=(action == 1)))
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.SET_MESSAGE_INTERVAL:
            return self._set_message_interval(p)
        if c == MAV_CMD.REQUEST_MESSAGE:
            if not math.isfinite(p[0]) or not self._can_send(int(p[0])):
                return MAV_RESULT.DENIED
            self._out.append(MessageRequest(int(p[0])))
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.REQUEST_AUTOPILOT_CAPABILITIES:
            self._out.append(MessageRequest(MSG_ID_AUTOPILOT_VERSION))
            return MAV_RESULT.ACCEPTED
        if c == MAV_CMD.GET_HOME_POSITION:
            self._out.append(MessageRequest(MSG_ID_HOME_POSITION))
            return MAV_RESULT.ACCEPTED
        return MAV_RESULT.UNSUPPORTED

    def _set_message_interval(self, p) -> MAV_RESULT:
        """MAV_CMD_SET_MESSAGE_INTERVAL as PX4's ``MavlinkReceiver::set_message_interval`` (mavlink_receiver.cpp,
        main): FAILED (never DENIED) for HEARTBEAT, for an id with no stream, and for a non-zero param3
        (stream rate), param4 or param7 (response target), which current main does not support (v1.15 took
        param3 as a link data rate instead); interval < 0 (-1) or +inf stops the stream, 0 (or NaN)
        restores its default rate, > 0 is the interval in us; all three ACCEPTED."""
        if not 0.0 <= p[0] < 2**24:  # MAVLink 2 message ids are 24-bit (NaN fails too)
            return MAV_RESULT.FAILED
        message_id = round(p[0])
        if message_id == MSG_ID_HEARTBEAT or not self._can_send(message_id):
            return MAV_RESULT.FAILED
        for extra in (p[2], p[3], p[6]):
            if math.isfinite(extra) and int(extra + 0.5) != 0:
                return MAV_RESULT.FAILED
        interval = p[1]
        if interval < -1e-5 or interval == math.inf:
            interval_us = -1  # +inf: PX4's rate 1e6 / interval is 0, i.e. the stream stops
        elif interval > 1e-5:
            interval_us = max(1, round(interval))
        else:
            interval_us = 0  # includes NaN: PX4's comparisons fall through to the default rate
        self._out.append(MessageInterval(message_id, interval_us))
        return MAV_RESULT.ACCEPTED

    def _can_send(self, message_id: int) -> bool:
        return self.available_message_ids is None or message_id in self.available_message_ids

    def _set_mode_command(self, t_s: float, p) -> MAV_RESULT:
        base_mode = int(p[0]) if math.isfinite(p[0]) else 0
        main = int(p[1]) if math.isfinite(p[1]) else 0
        sub = int(p[2]) if math.isfinite(p[2]) else 0
        desired: NavState | None = None
        if base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == 4:
                desired = _BY_MAIN_SUB.get((4, sub)) if sub > 0 else NavState.AUTO_MISSION
                if desired is None:
                    self._text(3, "Unsupported auto mode")
                    return MAV_RESULT.TEMPORARILY_REJECTED
            else:
                desired = _BY_MAIN_SUB.get((main, 0))
        else:
            if base_mode & MAV_MODE_FLAG_AUTO_ENABLED:
                desired = NavState.AUTO_MISSION
            elif base_mode & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
                if base_mode & MAV_MODE_FLAG_GUIDED_ENABLED:
                    desired = NavState.POSCTL
                elif base_mode & MAV_MODE_FLAG_STABILIZE_ENABLED:
                    desired = NavState.STAB
                else:
                    desired = NavState.MANUAL
        if desired is None:
            return MAV_RESULT.ACCEPTED  # PX4: nothing to change is not a failure
        if desired is NavState.AUTO_TAKEOFF:
            self._takeoff_target_z_m = float(self.home_enu_m[2] + self.params.MIS_TAKEOFF_ALT)
        return MAV_RESULT.ACCEPTED if self._change_intention(t_s, desired) else MAV_RESULT.TEMPORARILY_REJECTED

    def _can_run(self, t_s: float, state: NavState) -> bool:
        if state not in _RUNNABLE:
            return False
        if state is NavState.OFFBOARD:
            return self.offboard_signal_ok(t_s)
        return True

    def _change_intention(self, t_s: float, state: NavState) -> bool:
        if self.terminated or not self._can_run(t_s, state):
            if state is NavState.OFFBOARD:
                self._text(2, "Switching to Offboard is currently not available: no offboard signal")
            else:
                self._text(2, f"Switching to {state.label} is currently not available")
            return False
        self.user_intention = state
        if self.failsafe:
            self._clear_failsafe(t_s, None)
        self._enter(t_s, state)
        return True

    def _enter(self, t_s: float, state: NavState) -> None:
        if state is self.nav_state and self._hold is not None:
            return
        self.nav_state = state
        # position setpoint captured on entry, as PX4's hold and land do
        self._hold = _Hold(np.array(self._position_enu_m, dtype=float), self._yaw_rad)

    def _arm(self, t_s: float) -> MAV_RESULT:
        if self.armed:
            return MAV_RESULT.ACCEPTED
        if self.terminated:
            # PX4: termination is permanent until a reboot; a refused arm command is TEMPORARILY_REJECTED
            self._text(2, "Arming denied: flight terminated, reboot required")
            return MAV_RESULT.TEMPORARILY_REJECTED
        if not self._can_run(t_s, self.nav_state):
            self._text(2, f"Arming denied: {self.nav_state.label} cannot run")
            return MAV_RESULT.TEMPORARILY_REJECTED
        if self.params.require_vision_to_arm and not self.vision_ok:
            self._text(2, "Arming denied: no vision position estimate")
            return MAV_RESULT.TEMPORARILY_REJECTED
        self.armed = True
        self.killed = False
        self._armed_at_s = t_s
        self._taken_off_since_arming = False
        self._hold = _Hold(np.array(self._position_enu_m, dtype=float), self._yaw_rad)
        self._text(6, "Armed by external command")
        return MAV_RESULT.ACCEPTED

    def _disarm(self, t_s: float, forced: bool, reason: str) -> MAV_RESULT:
        if not self.armed:
            return MAV_RESULT.ACCEPTED
        if not forced and not self.landed:
            self._text(2, "Disarming denied: not landed")
            return MAV_RESULT.TEMPORARILY_REJECTED
        if forced and not self.landed:
            self.killed = True
        self._do_disarm(t_s, reason)
        return MAV_RESULT.ACCEPTED

    def _do_disarm(self, t_s: float, reason: str) -> None:
        self.armed = False
        self._armed_at_s = None
        self._taken_off_since_arming = False
        if self.failsafe:
            self._clear_failsafe(t_s, None)
        # PX4's user intention survives disarming except for modes that end with the flight
        if self.user_intention in (NavState.AUTO_LAND, NavState.AUTO_TAKEOFF):
            self.user_intention = NavState.AUTO_LOITER
        if self.terminated:
            self._enter(t_s, NavState.TERMINATION)
        else:
            self._enter(t_s, self.user_intention if self._can_run(t_s, self.user_intention) else NavState.AUTO_LOITER)
        self._text(6, f"Disarmed by {reason}")

    def _kill(self, t_s: float, reason: str) -> None:
        self.killed = True
        self._do_disarm(t_s, reason)

    def _terminate(self, t_s: float, reason: str) -> None:
        """Flight termination: motors off at once and the TERMINATION state latched until a reboot
        (PX4: nav_state TERMINATION sets actuator lockdown and force_failsafe; docs: "permanent until
        after reboot")."""
        self.terminated = True
        self.user_intention = NavState.TERMINATION
        self._text(0, "Flight termination active")
        self._kill(t_s, reason)

    def _start_failsafe(self, t_s: float, text: str) -> None:
        self.failsafe = True
        self._failsafe_since_s = t_s
        self._text(4, text)
        self._enter(t_s, NavState.AUTO_LOITER)

    def _clear_failsafe(self, t_s: float, text: str | None) -> None:
        self.failsafe = False
        self._failsafe_since_s = None
        if text:
            self._text(6, text)
        if self._can_run(t_s, self.user_intention):
            self._enter(t_s, self.user_intention)

    def _update_vision(self, t_s: float) -> None:
        fresh = self._last_vision_s is not None and (t_s - self._last_vision_s) < self.params.vision_timeout_s
        if fresh != self.vision_ok:
            self.vision_ok = fresh
            if fresh:
                self._text(6, "Vision odometry: fusion started")
            elif self._last_vision_s is not None:
                self._text(4, "Vision odometry lost: stale for more than %.2f s" % self.params.vision_timeout_s)

    def _update_land_detector(self, t_s: float, on_ground: bool) -> None:
        vx, vy, vz = self._velocity_enu_m_s  # math on floats: np.linalg.norm costs ~3 us per step
        # PX4's multicopter land detector: vertical and horizontal speed bounded separately
        slow = abs(vz) < self.params.LNDMC_Z_VEL_MAX and math.hypot(vx, vy) < LNDMC_XY_VEL_MAX_M_S
        if on_ground and slow:
            if self._ground_since_s is None:
                self._ground_since_s = t_s
        else:
            self._ground_since_s = None
        if self.landed:
            if not on_ground and self.armed:
                self.landed = False
                self._landed_since_s = None
                self._taken_off_since_arming = True
                if self.nav_state is not NavState.AUTO_TAKEOFF:
                    self._text(6, "Takeoff detected")
        elif self._ground_since_s is not None and t_s - self._ground_since_s >= self.params.LNDMC_TRIG_TIME:
            self.landed = True
            self._landed_since_s = t_s
            self._text(6, "Landing detected")

    def _update_offboard_failsafe(self, t_s: float) -> None:
        if self.user_intention is not NavState.OFFBOARD:
            return
        if not self.failsafe and not self.offboard_signal_ok(t_s):
            if self.armed:
                self._start_failsafe(t_s, "Failsafe activated: no offboard signal, holding")
            else:
                # disarmed: nothing to protect; drop to hold like PX4's mode fallback
                self.user_intention = NavState.AUTO_LOITER
                self._enter(t_s, NavState.AUTO_LOITER)
            return
        if self.failsafe and self._failsafe_since_s is not None:
            if t_s - self._failsafe_since_s >= self.params.COM_FAIL_ACT_T and self.nav_state is NavState.AUTO_LOITER:
                act = self.params.COM_OBL_RC_ACT
                if act == 5:
                    return
                if act == 7:
                    self._text(2, "Failsafe: disarming (offboard loss)")
                    self._kill(t_s, "failsafe")
                    return
                if act == 6:
                    self._text(2, "Failsafe: flight termination (offboard loss)")
                    self._terminate(t_s, "failsafe")
                    return
                self._text(4, "Failsafe: landing (offboard loss)")
                self._enter(t_s, NavState.AUTO_LAND)

    def _update_auto_disarm(self, t_s: float) -> None:
        if not self.armed:
            return
        if (
            self.landed
            and self._taken_off_since_arming
            and self.params.COM_DISARM_LAND > 0
            and self._landed_since_s is not None
            and t_s - self._landed_since_s >= self.params.COM_DISARM_LAND
        ):
            self._do_disarm(t_s, "landing")
            return
        if (
            self.landed
            and not self._taken_off_since_arming
            and self.params.COM_DISARM_PRFLT > 0
            and self._armed_at_s is not None
            and t_s - self._armed_at_s >= self.params.COM_DISARM_PRFLT
        ):
            self._do_disarm(t_s, "auto preflight disarming")

    def _update_mode_completion(self, t_s: float) -> None:
        if self.nav_state is NavState.AUTO_TAKEOFF and self.armed and self._takeoff_target_z_m is not None:
            if self._position_enu_m[2] >= self._takeoff_target_z_m - 0.1:
                self._text(6, "Takeoff complete, holding")
                self.user_intention = NavState.AUTO_LOITER
                self._enter(t_s, NavState.AUTO_LOITER)
                self._hold = _Hold(
                    np.array([*self._hold.position_enu_m[:2], self._takeoff_target_z_m]), self._hold.yaw_rad
                )

    def _demand(self, t_s: float) -> Demand:
        if not self.armed:
            return IdleDemand(armed=False)
        s = self.nav_state
        if s is NavState.OFFBOARD and self.last_setpoint is not None:
            # one setpoint (and the same parameters) gives one demand: built once per setpoint, not
            # per physics step; the inner loop relies on this to convert its attitude once
            sp, params, demand = self._offboard_cache
            if sp is not self.last_setpoint or params is not self.params:
                demand = self._offboard_demand(self.last_setpoint)
                self._offboard_cache = (self.last_setpoint, self.params, demand)
            return demand
        hold = self._hold or _Hold(np.array(self._position_enu_m, dtype=float), self._yaw_rad)
        if s is NavState.AUTO_TAKEOFF:
            target_z = self._takeoff_target_z_m if self._takeoff_target_z_m is not None else hold.position_enu_m[2]
            pos = np.array([hold.position_enu_m[0], hold.position_enu_m[1], target_z])
            return PositionDemand(pos, np.zeros(3), hold.yaw_rad, True, self.params.MPC_TKO_SPEED)
        if self.landed:
            # hold, land and position mode do not take off by themselves
            return IdleDemand(armed=True)
        if s is NavState.AUTO_LAND:
            pos = np.array([hold.position_enu_m[0], hold.position_enu_m[1], self._position_enu_m[2]])
            vel = np.array([0.0, 0.0, -self.params.MPC_LAND_SPEED])
            return PositionDemand(pos, vel, hold.yaw_rad, track_z=False)
        return PositionDemand(hold.position_enu_m.copy(), np.zeros(3), hold.yaw_rad)

    def _offboard_demand(self, sp: AttitudeSetpoint) -> Demand:
        mask = sp.type_mask
        if mask & TYPEMASK_THRUST_BODY_SET and sp.thrust_body is not None and math.isfinite(sp.thrust_body[2]):
            thrust = -float(sp.thrust_body[2])  # FRD: up is -z
        elif mask & TYPEMASK_THROTTLE_IGNORE:
            thrust = 0.0  # PX4 leaves the thrust setpoint at zero
        else:
            thrust = sp.thrust_normalized
        thrust_n = float(self._to_newtons(min(max(thrust, 0.0), 1.0)))
        # FRD -> FLU is (x, -y, -z) (frames.frd_to_flu); plain floats, once per setpoint
        p, q, r = sp.body_rate_frd_rad_s
        p = 0.0 if mask & TYPEMASK_ROLL_RATE_IGNORE else float(p)
        q = 0.0 if mask & TYPEMASK_PITCH_RATE_IGNORE else float(q)
        r = 0.0 if mask & TYPEMASK_YAW_RATE_IGNORE else float(r)
        if mask & TYPEMASK_ATTITUDE_IGNORE:
            return RateDemand(np.array([p, -q, -r]), thrust_n)
        if self.params.attitude_rate_feedforward == "yaw":
            p = q = 0.0  # PX4: the attitude controller takes only the yaw rate as feed-forward
        q_enu_flu = quat_ned_frd_to_enu_flu_floats(*sp.q_ned_frd)
        return AttitudeDemand(np.array(q_enu_flu), np.array([p, -q, -r]), thrust_n)

