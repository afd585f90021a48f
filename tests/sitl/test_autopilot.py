"""PX4 mode, arming, failsafe and setpoint rules of sitl_stub.autopilot (pure, no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard import frames
from offboard.config import CONFIG_DIR
from sitl_stub.autopilot import (
    MAV_CMD,
    MAV_RESULT,
    AttitudeDemand,
    AttitudeSetpoint,
    Autopilot,
    AutopilotParams,
    CommandLong,
    GripperAction,
    IdleDemand,
    MessageInterval,
    MessageRequest,
    NavState,
    PositionDemand,
    RateDemand,
    StatusText,
    VisionOdometry,
    custom_mode_of,
    nav_state_of,
)

DT = 0.01
THRUST_MAX_N = 14.0


def make(**params) -> Autopilot:
    return Autopilot(AutopilotParams(**params), lambda c: c * THRUST_MAX_N)


def cmd(ap: Autopilot, t: float, command: int, *params: float):
    p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
    return ap.handle_command(t, CommandLong(int(command), p)).result


def setpoint(ap: Autopilot, t: float, mask: int = 7, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5):
    ap.handle_attitude_target(t, AttitudeSetpoint(int(t * 1000), mask, np.array(q), np.array(rates), thrust))


class Flight:
    """Feed an autopilot a vehicle state step by step: on the ground or hovering at z."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.t = 0.0
        self.z = 0.0
        self.on_ground = True

    def run(self, duration_s: float, stream: bool = False, vz: float = 0.0):
        demand = None
        for _ in range(int(round(duration_s / DT))):
            if stream:
                setpoint(self.ap, self.t)
            demand = self.ap.update(self.t, np.array([0.0, 0.0, self.z]), np.array([0.0, 0.0, vz]), 0.0, self.on_ground)
            self.t += DT
        return demand

    def airborne(self, z: float = 2.0) -> None:
        self.z, self.on_ground = z, False

    def ground(self) -> None:
        self.z, self.on_ground = 0.0, True


def offboard_flying(**params):
    ap = make(**params)
    f = Flight(ap)
    setpoint(ap, 0.0)
    assert cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.ACCEPTED
    assert cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.ACCEPTED
    f.airborne()
    f.run(0.5, stream=True)
    assert ap.nav_state is NavState.OFFBOARD and not ap.landed
    return ap, f


# --- custom_mode encoding ---------------------------------------------------------------


@pytest.mark.parametrize("state", list(NavState))
def test_custom_mode_round_trip(state):
    """GIVEN every PX4 navigation state WHEN encoded as custom_mode THEN main mode sits in bits
    16-23, sub mode in 24-31, and it decodes back."""
    main, sub = state.value
    cm = custom_mode_of(state)
    assert (cm >> 16) & 0xFF == main and (cm >> 24) & 0xFF == sub and cm & 0xFFFF == 0
    assert nav_state_of(cm) is state


def test_offboard_custom_mode_is_px4_value():
    """GIVEN OFFBOARD and AUTO.LOITER WHEN encoded THEN they are PX4's well-known numbers."""
    assert custom_mode_of(NavState.OFFBOARD) == 393216
    assert custom_mode_of(NavState.AUTO_LOITER) == (4 << 16) | (3 << 24)


def test_heartbeat_base_mode_carries_armed_and_custom_flags():
    """GIVEN a disarmed then armed autopilot WHEN base_mode is read THEN CUSTOM_MODE_ENABLED is
    always set and SAFETY_ARMED only while armed."""
    ap = make()
    assert ap.base_mode & 1 and not ap.base_mode & 128
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    assert ap.base_mode & 1 and ap.base_mode & 128


# --- offboard check -----------------------------------------------------------------------


def test_offboard_rejected_without_setpoints():
    """GIVEN no setpoint ever WHEN DO_SET_MODE OFFBOARD THEN TEMPORARILY_REJECTED (PX4's answer), mode unchanged."""
    ap = make()
    assert cmd(ap, 1.0, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED
    assert ap.nav_state is NavState.POSCTL
    assert any(isinstance(o, StatusText) and "Offboard" in o.text for o in ap.drain())


def test_offboard_accepted_while_setpoints_arrive():
    """GIVEN a setpoint younger than COM_OF_LOSS_T WHEN DO_SET_MODE OFFBOARD THEN ACCEPTED."""
    ap = make(COM_OF_LOSS_T=0.5)
    setpoint(ap, 1.0)
    assert cmd(ap, 1.4, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.ACCEPTED
    assert ap.nav_state is NavState.OFFBOARD


def test_offboard_rejected_when_last_setpoint_is_stale():
    """GIVEN the last setpoint older than COM_OF_LOSS_T WHEN DO_SET_MODE OFFBOARD THEN rejected."""
    ap = make(COM_OF_LOSS_T=0.5)
    setpoint(ap, 1.0)
    assert cmd(ap, 1.6, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED


def test_setpoint_with_invalid_quaternion_is_not_a_signal():
    """GIVEN only setpoints with a zero quaternion (attitude used) WHEN switching to OFFBOARD THEN rejected."""
    ap = make()
    setpoint(ap, 1.0, mask=7, q=(0.0, 0.0, 0.0, 0.0))
    assert cmd(ap, 1.0, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED


@pytest.mark.parametrize(
    "main,sub,expected",
    [
        (3, 0, NavState.POSCTL),
        (4, 3, NavState.AUTO_LOITER),
        (4, 6, NavState.AUTO_LAND),
        (4, 2, NavState.AUTO_TAKEOFF),
    ],
)
def test_runnable_modes_are_accepted(main, sub, expected):
    """GIVEN a mode the stub can run WHEN DO_SET_MODE THEN ACCEPTED and the heartbeat mode follows."""
    ap = make()
    assert cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, main, sub) == MAV_RESULT.ACCEPTED
    assert ap.nav_state is expected and nav_state_of(ap.custom_mode) is expected


@pytest.mark.parametrize("main,sub", [(1, 0), (2, 0), (5, 0), (7, 0), (4, 4), (4, 5), (4, 77)])
def test_modes_needing_rc_or_mission_are_rejected(main, sub):
    """GIVEN no RC and no mission WHEN switching to MANUAL/ALTCTL/ACRO/STAB/MISSION/RTL/unknown THEN
    TEMPORARILY_REJECTED and the mode is kept."""
    ap = make()
    assert cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, main, sub) == MAV_RESULT.TEMPORARILY_REJECTED
    assert ap.nav_state is NavState.POSCTL


# --- offboard loss failsafe ------------------------------------------------------------------


def test_offboard_loss_holds_then_lands():
    """GIVEN OFFBOARD in the air WHEN setpoints stop THEN after COM_OF_LOSS_T it holds (AUTO.LOITER,
    failsafe) and after COM_FAIL_ACT_T more it lands."""
    ap, f = offboard_flying(COM_OF_LOSS_T=1.0, COM_FAIL_ACT_T=2.0)
    t_last = f.t - DT
    f.run(0.9)
    assert ap.nav_state is NavState.OFFBOARD
    f.run(0.2)
    assert ap.nav_state is NavState.AUTO_LOITER and ap.failsafe
    assert f.t - t_last >= 1.0
    d = f.run(1.8)
    assert ap.nav_state is NavState.AUTO_LOITER and isinstance(d, PositionDemand) and d.track_z
    d = f.run(0.3)
    assert ap.nav_state is NavState.AUTO_LAND
    assert isinstance(d, PositionDemand) and not d.track_z and d.velocity_enu_m_s[2] < 0


def test_offboard_loss_action_hold_stays_in_hold():
    """GIVEN COM_OBL_RC_ACT = 5 (Hold) WHEN setpoints stop THEN it holds and does not land."""
    ap, f = offboard_flying(COM_FAIL_ACT_T=0.5, COM_OBL_RC_ACT=5)
    f.run(3.0)
    assert ap.nav_state is NavState.AUTO_LOITER


def test_offboard_returns_when_setpoints_resume_during_hold():
    """GIVEN an offboard-loss failsafe in its hold delay WHEN setpoints resume THEN back to OFFBOARD."""
    ap, f = offboard_flying(COM_FAIL_ACT_T=5.0)
    f.run(1.5)
    assert ap.failsafe
    f.run(0.1, stream=True)
    assert ap.nav_state is NavState.OFFBOARD and not ap.failsafe


def test_user_mode_change_clears_failsafe():
    """GIVEN an offboard-loss failsafe WHEN the user selects AUTO.LAND THEN the failsafe clears and it lands."""
    ap, f = offboard_flying()
    f.run(1.5)
    assert cmd(ap, f.t, MAV_CMD.DO_SET_MODE, 1, 4, 6) == MAV_RESULT.ACCEPTED
    assert ap.nav_state is NavState.AUTO_LAND and not ap.failsafe


# --- arming, disarming, kill, land detector ------------------------------------------------------


def test_arm_and_disarm_on_ground():
    """GIVEN a landed vehicle WHEN armed then disarmed THEN both ACCEPTED; armed on ground idles."""
    ap = make()
    assert cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.ACCEPTED
    d = ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert d == IdleDemand(armed=True)
    assert cmd(ap, 0.02, MAV_CMD.COMPONENT_ARM_DISARM, 0) == MAV_RESULT.ACCEPTED
    assert ap.update(0.03, np.zeros(3), np.zeros(3), 0.0, True) == IdleDemand(armed=False)


def test_arm_in_offboard_without_signal_is_rejected():
    """GIVEN OFFBOARD selected and its setpoints gone WHEN arming THEN rejected (mode cannot run)."""
    ap = make()
    setpoint(ap, 0.0)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    ap.user_intention = NavState.OFFBOARD  # still selected
    assert cmd(ap, 5.0, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.TEMPORARILY_REJECTED


def test_disarm_in_air_denied_but_kill_disarms():
    """GIVEN a flying vehicle WHEN disarm THEN TEMPORARILY_REJECTED; WHEN disarm with param2 21196
    (kill) THEN ACCEPTED, motors off at once."""
    ap, f = offboard_flying()
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 0) == MAV_RESULT.TEMPORARILY_REJECTED
    assert ap.armed
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 0, 21196) == MAV_RESULT.ACCEPTED
    assert not ap.armed and ap.killed
    assert f.run(DT, stream=True) == IdleDemand(armed=False)


def test_land_detector_and_auto_disarm():
    """GIVEN a flight WHEN it touches down and stays still THEN landed after LNDMC_TRIG_TIME and
    disarmed COM_DISARM_LAND later."""
    ap, f = offboard_flying(LNDMC_TRIG_TIME=1.0, COM_DISARM_LAND=2.0)
    cmd(ap, f.t, MAV_CMD.NAV_LAND)
    f.ground()
    f.run(0.9)
    assert not ap.landed
    f.run(0.2)
    assert ap.landed and ap.armed
    f.run(1.8)
    assert ap.armed
    f.run(0.3)
    assert not ap.armed


def test_land_detector_bounds_vertical_and_horizontal_speed_separately():
    """GIVEN ground contact WHEN the vehicle slides at 0.8 m/s (under PX4's LNDMC_XY_VEL_MAX 1.5, over
    LNDMC_Z_VEL_MAX 0.5) THEN it is detected landed after LNDMC_TRIG_TIME; WHEN it moves vertically at
    0.6 m/s (over LNDMC_Z_VEL_MAX) or horizontally at 2 m/s THEN it is not."""

    def landed_after(velocity):
        ap, f = offboard_flying(LNDMC_TRIG_TIME=0.5)
        f.ground()
        for _ in range(100):
            ap.update(f.t, np.zeros(3), np.array(velocity, float), 0.0, True)
            f.t += DT
        return ap.landed

    assert landed_after([0.8, 0.0, 0.0])
    assert not landed_after([0.0, 0.0, -0.6])
    assert not landed_after([2.0, 0.0, 0.0])


def test_preflight_auto_disarm():
    """GIVEN armed on the ground WHEN it never takes off for COM_DISARM_PRFLT THEN disarmed."""
    ap = make(COM_DISARM_PRFLT=3.0)
    f = Flight(ap)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    f.run(2.9)
    assert ap.armed
    f.run(0.2)
    assert not ap.armed


def test_takeoff_climbs_to_takeoff_altitude_then_holds():
    """GIVEN armed WHEN NAV_TAKEOFF (no altitude) THEN the demand targets MIS_TAKEOFF_ALT, and once
    there the mode becomes AUTO.LOITER."""
    ap = make(MIS_TAKEOFF_ALT=2.5)
    f = Flight(ap)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    assert cmd(ap, 0.0, MAV_CMD.NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == MAV_RESULT.ACCEPTED
    d = f.run(DT)
    assert isinstance(d, PositionDemand) and d.position_enu_m[2] == pytest.approx(2.5)
    f.airborne(1.0)
    f.run(0.1)
    assert ap.nav_state is NavState.AUTO_TAKEOFF
    f.airborne(2.45)
    f.run(0.1)
    assert ap.nav_state is NavState.AUTO_LOITER


# --- SET_ATTITUDE_TARGET interpretation ---------------------------------------------------------------


@pytest.mark.parametrize(
    "mask,rates,thrust,feedforward",
    [
        (128 | 6, (math.nan, 0.0, 0.0), 0.5, "yaw"),  # body rates: a NaN roll rate
        (128, (0.0, 0.0, math.inf), 0.5, "yaw"),  # body rates: an infinite yaw rate
        (0, (0.0, 0.0, math.nan), 0.5, "yaw"),  # attitude: the yaw rate feeds forward
        (0, (math.nan, 0.0, 0.0), 0.5, "all"),  # attitude: every rate feeds forward
        (7, (0.0, 0.0, 0.0), math.nan, "yaw"),  # attitude: a NaN thrust
    ],
)
def test_setpoint_with_a_non_finite_value_in_use_is_dropped(mask, rates, thrust, feedforward):
    """GIVEN a SET_ATTITUDE_TARGET whose rates or thrust in use are NaN or infinite WHEN it arrives THEN
    it is no offboard signal and never becomes a demand (nothing non-finite reaches the physics)."""
    ap = make(attitude_rate_feedforward=feedforward)
    setpoint(ap, 0.0, mask, rates=rates, thrust=thrust)
    assert ap.last_setpoint is None
    assert cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED


def test_setpoint_with_a_non_finite_value_not_in_use_is_flown():
    """GIVEN NaN in fields PX4 does not use (ignored rates, roll/pitch rates with an attitude, the thrust
    with bit 64) WHEN the setpoint streams THEN OFFBOARD is accepted and the demand is finite."""
    for mask, rates, thrust in [(7, (math.nan,) * 3, 0.5), (0, (math.nan, math.nan, 0.1), 0.5), (7 | 64, (0.0,) * 3, math.nan)]:
        d = offboard_demand(mask, rates=rates, thrust=thrust)
        assert isinstance(d, AttitudeDemand), (mask, rates, thrust)
        assert np.all(np.isfinite(d.body_rate_ff_flu_rad_s)) and math.isfinite(d.thrust_n)


def offboard_demand(mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5):
    ap = make()
    setpoint(ap, 0.0, mask, q, rates, thrust)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    setpoint(ap, 0.01, mask, q, rates, thrust)
    return ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)


def test_mask_7_attitude_and_thrust_without_rates():
    """GIVEN type_mask 7 (MAVSDK's set_attitude) WHEN in OFFBOARD THEN an attitude demand, rates
    zeroed, the NED/FRD quaternion turned into ENU/FLU, thrust through the thrust model."""
    q_ned = frames.quat_from_euler_zyx(0.1, -0.2, 0.3)
    d = offboard_demand(7, q=q_ned, rates=(1.0, 2.0, 3.0), thrust=0.5)
    assert isinstance(d, AttitudeDemand)
    np.testing.assert_allclose(d.body_rate_ff_flu_rad_s, 0.0)
    np.testing.assert_allclose(
        frames.quat_to_rotmat(d.attitude_q_enu_flu),
        frames.quat_to_rotmat(frames.quat_ned_frd_to_enu_flu(q_ned)),
        atol=1e-12,
    )
    assert d.thrust_n == pytest.approx(0.5 * THRUST_MAX_N)


def test_mask_3_keeps_yaw_rate_feed_forward():
    """GIVEN type_mask 3 (roll, pitch rates ignored) WHEN a yaw rate of +1 rad/s FRD THEN the demand
    carries -1 rad/s about FLU z (and no roll/pitch rate)."""
    d = offboard_demand(3, rates=(5.0, 5.0, 1.0))
    assert isinstance(d, AttitudeDemand)
    np.testing.assert_allclose(d.body_rate_ff_flu_rad_s, [0.0, 0.0, -1.0])


def test_mask_128_is_body_rates_and_thrust():
    """GIVEN type_mask 128 (attitude ignored) WHEN rates (0.1, 0.2, 0.3) FRD THEN a rate demand
    (0.1, -0.2, -0.3) FLU with the thrust."""
    d = offboard_demand(128, q=(0.0, 0.0, 0.0, 0.0), rates=(0.1, 0.2, 0.3), thrust=0.25)
    assert isinstance(d, RateDemand)
    np.testing.assert_allclose(d.body_rate_flu_rad_s, [0.1, -0.2, -0.3])
    assert d.thrust_n == pytest.approx(0.25 * THRUST_MAX_N)


def test_thrust_is_clipped_to_unit_range():
    """GIVEN a normalized thrust of 1.7 WHEN interpreted THEN it is clipped to 1 (full thrust)."""
    d = offboard_demand(7, thrust=1.7)
    assert d.thrust_n == pytest.approx(THRUST_MAX_N)


# --- every command's ACK ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "command,params,result,output",
    [
        (MAV_CMD.COMPONENT_ARM_DISARM, (1,), MAV_RESULT.ACCEPTED, None),
        (MAV_CMD.COMPONENT_ARM_DISARM, (0.5,), MAV_RESULT.ACCEPTED, None),  # rounds to 0 -> disarm (no-op)
        (MAV_CMD.COMPONENT_ARM_DISARM, (3,), MAV_RESULT.UNSUPPORTED, None),
        (MAV_CMD.DO_SET_MODE, (1, 4, 3), MAV_RESULT.ACCEPTED, None),
        (MAV_CMD.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 490.0), MAV_RESULT.ACCEPTED, None),
        (MAV_CMD.NAV_LAND, (), MAV_RESULT.ACCEPTED, None),
        (MAV_CMD.DO_GRIPPER, (1, 1), MAV_RESULT.ACCEPTED, GripperAction(1, True)),
        (MAV_CMD.DO_GRIPPER, (1, 0), MAV_RESULT.ACCEPTED, GripperAction(1, False)),
        (MAV_CMD.DO_GRIPPER, (1, 5), MAV_RESULT.DENIED, None),
        (MAV_CMD.SET_MESSAGE_INTERVAL, (31, 20000), MAV_RESULT.ACCEPTED, MessageInterval(31, 20000)),
        (MAV_CMD.REQUEST_MESSAGE, (148,), MAV_RESULT.ACCEPTED, MessageRequest(148)),
        (MAV_CMD.REQUEST_MESSAGE, (242,), MAV_RESULT.ACCEPTED, MessageRequest(242)),
        (MAV_CMD.REQUEST_AUTOPILOT_CAPABILITIES, (1,), MAV_RESULT.ACCEPTED, MessageRequest(148)),
        (MAV_CMD.GET_HOME_POSITION, (), MAV_RESULT.ACCEPTED, MessageRequest(242)),
        (MAV_CMD.DO_FLIGHTTERMINATION, (1,), MAV_RESULT.DENIED, None),  # disarmed: nothing to terminate
        (31000, (), MAV_RESULT.UNSUPPORTED, None),
        (MAV_CMD.DO_FLIGHTTERMINATION, (0,), MAV_RESULT.DENIED, None),
        (MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN, (1,), MAV_RESULT.ACCEPTED, None),  # disarmed: reboots
        (MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN, (0,), MAV_RESULT.ACCEPTED, None),  # nothing for the autopilot
        (MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN, (2,), MAV_RESULT.DENIED, None),  # no shutdown in SITL
    ],
)
def test_every_command_is_acknowledged(command, params, result, output):
    """GIVEN a disarmed autopilot WHEN a command arrives THEN exactly one ACK with the expected result,
    addressed to the sender, plus the expected side output."""
    ap = make()
    ack = ap.handle_command(0.0, CommandLong(int(command), tuple(map(float, params)) + (0.0,) * (7 - len(params)), 42, 190))
    assert ack.result == result and ack.command == int(command)
    assert (ack.target_system, ack.target_component) == (42, 190)
    out = ap.drain()
    assert sum(1 for o in out if o is ack or (hasattr(o, "result") and o.command == int(command))) == 1
    if output is not None:
        assert output in out


# --- flight termination and reboot ------------------------------------------------------------------


@pytest.mark.parametrize("param1,result", [(1, MAV_RESULT.ACCEPTED), (2, MAV_RESULT.ACCEPTED), (0, MAV_RESULT.DENIED),
                                           (0.5, MAV_RESULT.DENIED), (-1, MAV_RESULT.DENIED), (math.nan, MAV_RESULT.DENIED)])
def test_flight_termination_result_codes(param1, result):
    """GIVEN an armed vehicle in flight WHEN DO_FLIGHTTERMINATION THEN param1 > 0.5 is ACCEPTED and stops the
    motors; anything else is DENIED and changes nothing (PX4's Commander::handle_command)."""
    ap, f = offboard_flying()
    assert cmd(ap, f.t, MAV_CMD.DO_FLIGHTTERMINATION, param1) == result
    if result == MAV_RESULT.ACCEPTED:
        assert ap.terminated and not ap.armed
        assert f.run(DT, stream=True) == IdleDemand(armed=False)
    else:
        assert not ap.terminated and ap.armed and ap.nav_state is NavState.OFFBOARD


def test_termination_latches_until_reboot():
    """GIVEN a terminated vehicle WHEN arm THEN TEMPORARILY_REJECTED with a critical STATUSTEXT, mode changes
    refused, HEARTBEAT in TERMINATION with system_status MAV_STATE_FLIGHT_TERMINATION (8); WHEN reboot while
    armed THEN DENIED; WHEN reboot (param1 1) THEN ACCEPTED, a fresh boot: standby, POSCTL, home where the
    vehicle lies, and arming accepted again."""
    ap, f = offboard_flying()
    assert cmd(ap, f.t, MAV_CMD.DO_FLIGHTTERMINATION, 1) == MAV_RESULT.ACCEPTED
    f.ground()
    f.z = 0.0
    f.run(3.0)
    assert ap.nav_state is NavState.TERMINATION and ap.custom_mode == 10 << 16
    assert ap.system_status == 8 and not ap.prearm_ok(f.t)
    ap.drain()
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.TEMPORARILY_REJECTED
    assert any(isinstance(o, StatusText) and o.severity <= 2 and "terminat" in o.text for o in ap.drain())
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 1, 21196) == MAV_RESULT.TEMPORARILY_REJECTED
    assert cmd(ap, f.t, MAV_CMD.DO_SET_MODE, 1, 4, 3) == MAV_RESULT.TEMPORARILY_REJECTED
    assert not ap.armed and ap.nav_state is NavState.TERMINATION
    f.run(1.0)
    ap.update(f.t, np.array([3.0, 4.0, 0.0]), np.zeros(3), 0.0, True)
    assert cmd(ap, f.t, MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN, 1) == MAV_RESULT.ACCEPTED
    assert not ap.terminated and ap.system_status == 3 and ap.nav_state is NavState.POSCTL
    assert ap.home_enu_m == pytest.approx([3.0, 4.0, 0.0])
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.ACCEPTED


def test_reboot_denied_while_armed():
    """GIVEN an armed vehicle WHEN PREFLIGHT_REBOOT_SHUTDOWN(1) THEN DENIED and it stays armed."""
    ap = make()
    assert cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.ACCEPTED
    assert cmd(ap, 0.0, MAV_CMD.PREFLIGHT_REBOOT_SHUTDOWN, 1) == MAV_RESULT.DENIED
    assert ap.armed


def test_offboard_loss_terminate_action_latches():
    """GIVEN COM_OBL_RC_ACT 6 (Terminate) WHEN offboard setpoints stop for COM_OF_LOSS_T + COM_FAIL_ACT_T
    THEN the vehicle is terminated (latched, system_status 8) and arming is refused until a reboot."""
    ap, f = offboard_flying(COM_OBL_RC_ACT=6, COM_FAIL_ACT_T=1.0)
    f.run(3.0)
    assert ap.terminated and not ap.armed and ap.system_status == 8
    assert cmd(ap, f.t, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.TEMPORARILY_REJECTED


def test_takeoff_altitude_is_amsl():
    """GIVEN the world origin (and home) at 488 m AMSL WHEN NAV_TAKEOFF to 491 m AMSL THEN the target is 3 m up."""
    ap = make(origin_alt_m=488.0)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 491.0)
    d = ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert d.position_enu_m[2] == pytest.approx(3.0)


@pytest.mark.parametrize("alt_amsl,expected_z", [(491.0, 3.0), (489.0, 2.5), (5.0, 2.5), (math.nan, 2.5)])
def test_takeoff_altitude_is_raised_to_the_minimum(alt_amsl, expected_z):
    """GIVEN home at 488 m AMSL and MIS_TAKEOFF_ALT 2.5 WHEN NAV_TAKEOFF to an AMSL altitude below home + 2.5 m
    (e.g. a relative altitude sent in a COMMAND_INT with GLOBAL_RELATIVE_ALT, which PX4 v1.16 reads as AMSL)
    or NaN THEN the target is home + MIS_TAKEOFF_ALT (PX4's "Using minimum takeoff altitude")."""
    ap = make(origin_alt_m=488.0, MIS_TAKEOFF_ALT=2.5)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    assert cmd(ap, 0.0, MAV_CMD.NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_amsl) == MAV_RESULT.ACCEPTED
    d = ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert d.position_enu_m[2] == pytest.approx(expected_z)


# --- vision odometry ---------------------------------------------------------------------------


def test_vision_odometry_health_and_staleness():
    """GIVEN ODOMETRY arriving WHEN it stops for longer than vision_timeout_s THEN vision_ok drops
    and a warning STATUSTEXT is produced; it recovers when odometry resumes."""
    ap = make(vision_timeout_s=0.3)
    f = Flight(ap)
    odom = VisionOdometry(0, np.zeros(3), np.array([1.0, 0, 0, 0]), 2)
    for _ in range(10):
        ap.handle_odometry(f.t, odom)
        f.run(DT)
    assert ap.vision_ok
    ap.drain()
    f.run(0.4)
    assert not ap.vision_ok
    assert any(isinstance(o, StatusText) and "lost" in o.text for o in ap.drain())
    ap.handle_odometry(f.t, odom)
    f.run(DT)
    assert ap.vision_ok


def test_vision_required_to_arm_when_configured():
    """GIVEN require_vision_to_arm WHEN arming without vision THEN rejected; with fresh vision THEN accepted."""
    ap = make(require_vision_to_arm=True)
    assert cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.TEMPORARILY_REJECTED
    ap.handle_odometry(0.0, VisionOdometry(0, np.zeros(3), np.array([1.0, 0, 0, 0]), 2))
    ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert cmd(ap, 0.01, MAV_CMD.COMPONENT_ARM_DISARM, 1) == MAV_RESULT.ACCEPTED


# --- closed loop: autopilot + inner loop + physics (no sockets) ------------------------------------


def closed_loop(law: str = "se3"):
    from dataclasses import replace

    from offboard.config import load_vehicle
    from offboard.control.thrust import ThrustModel
    from sitl_stub.attitude_loop import InnerLoop
    from sitl_stub.physics import PhysicsOptions, Quadrotor
    from sitl_stub.sim import SitlConfig, VehicleSim
    from sitl_stub.world import World

    vehicle = load_vehicle("hummingbird")
    config = SitlConfig()
    quad = Quadrotor(vehicle, World(), PhysicsOptions())
    tm = ThrustModel.from_config(vehicle)
    params = AutopilotParams(MIS_TAKEOFF_ALT=1.0, MPC_LAND_SPEED=1.0, LNDMC_TRIG_TIME=0.3, COM_DISARM_LAND=0.5)
    ap = Autopilot(params, tm.normalized_to_newtons, quad.state.position_enu_m, 0.0)
    inner = InnerLoop(vehicle, replace(config.inner_loop, law=law), config.position_loop)
    return VehicleSim(0, vehicle, quad, ap, inner, tm, [], config.rates_hz), tm


def fly(v, seconds: float, each=None):
    from sitl_stub.sim import SimParams

    dt = SimParams().physics_dt_s  # the loop's default step
    for _ in range(int(round(seconds / dt))):
        if each is not None:
            each(v.quad.state.t_s)
        v.step(dt)


@pytest.mark.parametrize("law", ["se3", "px4"])
def test_takeoff_hold_land_disarm_closed_loop(law):
    """GIVEN the physics and the inner loop (law se3 or px4) WHEN armed and NAV_TAKEOFF THEN it climbs to
    MIS_TAKEOFF_ALT (1 m here) and holds within 0.1 m; WHEN NAV_LAND THEN it lands, is detected landed
    (LNDMC_TRIG_TIME) and disarms (COM_DISARM_LAND)."""
    v, _ = closed_loop(law)
    ap = v.autopilot
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    fly(v, 2.5)
    assert ap.nav_state is NavState.AUTO_LOITER
    fly(v, 1.0)
    p = v.quad.state.position_enu_m
    assert abs(p[2] - 1.0) < 0.1 and np.hypot(p[0], p[1]) < 0.1
    cmd(ap, v.quad.state.t_s, MAV_CMD.NAV_LAND)
    fly(v, 3.0)
    assert ap.landed and not ap.armed
    assert v.quad.state.position_enu_m[2] < 0.05


def test_offboard_attitude_setpoint_is_tracked_closed_loop():
    """GIVEN OFFBOARD with a setpoint of 10 deg right roll, facing east (NED/FRD Euler angles) WHEN flown
    1 s THEN the measured NED/FRD roll and yaw match and the vehicle accelerates south (ENU -y)."""
    v, tm = closed_loop()
    ap = v.autopilot
    hover = tm.hover_normalized(v.vehicle.hover_thrust_n)
    q_ned = frames.quat_from_euler_zyx(math.radians(10), 0.0, math.radians(90))  # roll right, facing east
    sp = lambda t: ap.handle_attitude_target(t, AttitudeSetpoint(int(t * 1000), 7, q_ned, np.zeros(3), hover * 1.3))  # noqa: E731
    sp(0.0)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    fly(v, 1.0, sp)
    q_meas_ned = frames.quat_enu_flu_to_ned_frd(v.quad.state.attitude_q_enu_flu)
    roll, pitch, yaw = frames.euler_zyx_from_rotmat(frames.quat_to_rotmat(q_meas_ned))
    assert math.degrees(roll) == pytest.approx(10.0, abs=1.0)
    assert math.degrees(yaw) == pytest.approx(90.0, abs=2.0)
    # rolling right while facing east tilts the thrust toward south: ENU y decreases
    assert v.quad.state.velocity_enu_m_s[1] < 0


def test_rate_setpoint_is_tracked_closed_loop():
    """GIVEN OFFBOARD with body rates (0, 0, 1 rad/s) FRD (type_mask 128) WHEN flown THEN the yaw rate
    converges to -1 rad/s about FLU z (clockwise seen from above)."""
    v, tm = closed_loop("px4")
    ap = v.autopilot
    hover = tm.hover_normalized(v.vehicle.hover_thrust_n)
    sp = lambda t: ap.handle_attitude_target(  # noqa: E731
        t, AttitudeSetpoint(int(t * 1000), 128, np.zeros(4), np.array([0.0, 0.0, 1.0]), hover * 1.2)
    )
    sp(0.0)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    fly(v, 1.0, sp)
    assert v.quad.state.omega_flu_rad_s[2] == pytest.approx(-1.0, abs=0.1)


def test_request_for_a_message_the_stub_cannot_send_is_refused():
    """GIVEN the set of messages the links can send WHEN REQUEST_MESSAGE names another one THEN DENIED;
    WHEN SET_MESSAGE_INTERVAL names one THEN FAILED (PX4's answers for an id with no stream), so a client
    such as MAVSDK does not wait for it."""
    ap = Autopilot(AutopilotParams(), lambda c: c, available_message_ids=frozenset({148, 242}))
    assert cmd(ap, 0.0, MAV_CMD.REQUEST_MESSAGE, 148) == MAV_RESULT.ACCEPTED
    assert cmd(ap, 0.0, MAV_CMD.REQUEST_MESSAGE, 397) == MAV_RESULT.DENIED
    assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, 24, 100000) == MAV_RESULT.FAILED
    assert not [o for o in ap.drain() if isinstance(o, MessageInterval)]


@pytest.mark.parametrize("message_id", [-1.0, 2.0**24, 1e300, math.inf, -math.inf, math.nan])
def test_message_interval_for_an_id_outside_mavlink_fails(message_id):
    """GIVEN a message id that is no MAVLink 2 id (negative, >= 2^24, infinite, NaN) WHEN
    SET_MESSAGE_INTERVAL names it, on a stub that would accept any id THEN FAILED, nothing queued."""
    ap = Autopilot(AutopilotParams(), lambda c: c, available_message_ids=None)
    assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, message_id, 20000) == MAV_RESULT.FAILED
    assert not [o for o in ap.drain() if isinstance(o, MessageInterval)]


def test_heartbeat_interval_cannot_be_changed():
    """GIVEN SET_MESSAGE_INTERVAL for HEARTBEAT (id 0), to stop it or to change its rate WHEN handled
    THEN FAILED and no interval is queued: as PX4, the 1 Hz heartbeat that tells GCSs the link is
    alive cannot be silenced by a client."""
    ap = make()
    for interval_us in (-1, 0, 100000):
        assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, 0, interval_us) == MAV_RESULT.FAILED
    assert not [o for o in ap.drain() if isinstance(o, MessageInterval)]


@pytest.mark.parametrize(
    "interval,expected",
    [(-1, -1), (-5, -1), (-math.inf, -1), (math.inf, -1), (0, 0), (math.nan, 0), (20000, 20000), (1e30, round(1e30))],
)
def test_message_interval_disable_default_and_rate(interval, expected):
    """GIVEN a message the links can send WHEN SET_MESSAGE_INTERVAL with interval -1 (or any negative),
    0 (or NaN), a positive value, or +inf THEN ACCEPTED and the stream is stopped, set to its default rate
    or to that interval (PX4's set_message_interval: +inf gives rate 1e6 / inf = 0, stopped); no value
    raises (+inf crashed the loop once)."""
    ap = make()
    assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, 31, interval) == MAV_RESULT.ACCEPTED
    assert MessageInterval(31, expected) in ap.drain()


@pytest.mark.parametrize("index", [2, 3, 6])
def test_message_interval_with_unsupported_extras_fails(index):
    """GIVEN SET_MESSAGE_INTERVAL with a non-zero param3 (rate), param4 or param7 (response target) WHEN
    handled THEN FAILED and nothing changes (PX4 main supports none of them); NaN there is ignored."""
    ap = make()
    params = [31.0, 20000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    params[index] = 1.0
    assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, *params) == MAV_RESULT.FAILED
    params[index] = math.nan
    assert cmd(ap, 0.0, MAV_CMD.SET_MESSAGE_INTERVAL, *params) == MAV_RESULT.ACCEPTED


def test_parameters_by_px4_name():
    """GIVEN the PX4 parameters WHEN set within bounds THEN they apply at once (COM_OF_LOSS_T changes the
    offboard check); out of bounds, unknown or read-only (MAV_SYS_ID) THEN refused and unchanged."""
    ap = make()
    assert ap.param_value("COM_OF_LOSS_T") == 1.0 and ap.param_value("MAV_SYS_ID") == 1
    assert ap.set_param("COM_OF_LOSS_T", 0.2)
    setpoint(ap, 0.0)
    assert cmd(ap, 0.3, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED
    assert not ap.set_param("COM_OF_LOSS_T", -1.0) and ap.param_value("COM_OF_LOSS_T") == 0.2
    assert not ap.set_param("MAV_SYS_ID", 7) and ap.param_value("MAV_SYS_ID") == 1
    assert not ap.set_param("NOT_A_PARAM", 1.0) and ap.param_value("NOT_A_PARAM") is None
    assert ap.set_param("COM_OBL_RC_ACT", 5.0) and ap.param_value("COM_OBL_RC_ACT") == 5


# --- configuration ---------------------------------------------------------------------------------


def test_default_sitl_config_loads_with_px4_defaults():
    """GIVEN configs/sitl/default.toml WHEN loaded THEN the PX4 parameters have PX4's defaults where PX4
    has them and the telemetry rates are the onboard ones."""
    from sitl_stub.sim import load_sitl_config

    c = load_sitl_config("default")
    assert c.autopilot.COM_OF_LOSS_T == 1.0 and c.autopilot.COM_DISARM_LAND == 2.0
    assert c.rates_hz["ATTITUDE_QUATERNION"] == 50.0 and c.rates_hz["HEARTBEAT"] == 1.0
    assert c.inner_loop.law == "se3" and c.signing_key_file is None


@pytest.mark.parametrize(
    "text,key",
    [
        ("[autopilot]\nCOM_OF_LOSS_TT = 1.0\n", "autopilot.COM_OF_LOSS_TT"),
        ("[autopilot]\nCOM_OF_LOSS_T = -1.0\n", "autopilot.COM_OF_LOSS_T"),
        ("[inner_loop]\nlaw = 'lqr'\n", "inner_loop.law"),
        ("[telemetry_rates_hz]\nGPS_RAW_INT = 5.0\n", "telemetry_rates_hz.GPS_RAW_INT"),
        ("[sim]\nphysics_dt_s = 0.5\n", "sim.physics_dt_s"),
    ],
)
def test_bad_sitl_config_names_the_key(tmp_path, text, key):
    """GIVEN a stub config with a typo or an out-of-range value WHEN loaded THEN ConfigError names file and key."""
    from offboard.config import ConfigError
    from sitl_stub.sim import load_sitl_config

    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_sitl_config(f)


# --- PX4's reading of SET_ATTITUDE_TARGET and ODOMETRY details -------------------------------------


def test_mask_0_feeds_forward_only_yaw_rate_like_px4_unless_all():
    """GIVEN type_mask 0 (attitude and every rate) WHEN interpreted as PX4 does THEN only the yaw rate
    feeds forward; WITH attitude_rate_feedforward = "all" THEN every rate does (eq. 59's Omega_d)."""
    d = offboard_demand(0, rates=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(d.body_rate_ff_flu_rad_s, [0.0, 0.0, -0.3])
    ap = make(attitude_rate_feedforward="all")
    setpoint(ap, 0.0, 0, rates=(0.1, 0.2, 0.3))
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    d = ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    np.testing.assert_allclose(d.body_rate_ff_flu_rad_s, [0.1, -0.2, -0.3])


def test_setpoint_without_attitude_or_roll_pitch_rates_is_no_offboard_signal():
    """GIVEN SET_ATTITUDE_TARGET with the attitude ignored and the roll rate ignored (mask 129) WHEN it
    streams THEN it is no offboard signal (PX4 publishes no offboard_control_mode): OFFBOARD is refused."""
    ap = make()
    setpoint(ap, 0.0, mask=129)
    assert cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6) == MAV_RESULT.TEMPORARILY_REJECTED


def test_throttle_ignore_gives_zero_thrust_and_thrust_body_is_used_when_set():
    """GIVEN bit 64 (throttle ignored) THEN PX4 leaves the thrust at zero; GIVEN bit 32 (thrust_body set)
    THEN the thrust is -thrust_body[2] (FRD, up is -z)."""
    assert offboard_demand(7 | 64, thrust=0.8).thrust_n == 0.0
    ap = make()
    sp = AttitudeSetpoint(0, 7 | 32, np.array([1.0, 0, 0, 0]), np.zeros(3), 0.0, np.array([0.0, 0.0, -0.4]))
    ap.handle_attitude_target(0.0, sp)
    cmd(ap, 0.0, MAV_CMD.COMPONENT_ARM_DISARM, 1)
    cmd(ap, 0.0, MAV_CMD.DO_SET_MODE, 1, 6)
    d = ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert d.thrust_n == pytest.approx(0.4 * THRUST_MAX_N)


@pytest.mark.parametrize("estimator_type,fused,text", [(2, True, None), (3, True, None), (0, True, None),
                                                       (6, False, "MOCAP"), (5, False, "unsupported")])  # fmt: skip
def test_odometry_estimator_types_as_px4(estimator_type, fused, text):
    """GIVEN ODOMETRY of each estimator_type WHEN received THEN VISION/VIO/UNKNOWN feed external vision,
    MOCAP is not fused (warned), GPS-like types are refused (critical text), as PX4's receiver does."""
    ap = make()
    ap.handle_odometry(0.0, VisionOdometry(0, np.zeros(3), np.array([1.0, 0, 0, 0]), estimator_type))
    ap.update(0.01, np.zeros(3), np.zeros(3), 0.0, True)
    assert ap.vision_ok is fused
    texts = [o.text for o in ap.drain() if isinstance(o, StatusText)]
    if text is not None:
        assert any(text in t for t in texts)


@pytest.mark.parametrize("path", sorted((CONFIG_DIR / "sitl").glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_sitl_config_loads(path):
    """GIVEN each file in configs/sitl WHEN loaded THEN it validates (no typo, every value in bounds)."""
    from sitl_stub.sim import load_sitl_config

    c = load_sitl_config(path)
    assert c.inner_loop.law in ("se3", "px4")


# --- the simulator's float paths against the numpy ones ------------------------------------------


def test_float_frame_conversion_of_setpoint_attitude_is_offboard_frames():
    """GIVEN random quaternions of every scale WHEN converted NED/FRD -> ENU/FLU on floats (the
    autopilot's per-setpoint path) THEN the result is offboard.frames' to rounding, and a zero
    quaternion is refused the same way."""
    from sitl_stub.autopilot import quat_ned_frd_to_enu_flu_floats

    rng = np.random.default_rng(4)
    for _ in range(2000):
        q = rng.normal(size=4) * 10.0 ** rng.integers(-3, 4)
        np.testing.assert_allclose(
            quat_ned_frd_to_enu_flu_floats(*q.tolist()), frames.quat_ned_frd_to_enu_flu(q), rtol=0, atol=1e-15
        )
    with pytest.raises(ValueError):
        quat_ned_frd_to_enu_flu_floats(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        frames.quat_ned_frd_to_enu_flu(np.zeros(4))


@pytest.mark.parametrize("law", ["se3", "px4"])
def test_wrench_from_floats_is_the_wrench_of_the_vehicle_state(law):
    """GIVEN random states and attitude, rate and position demands
    WHEN the inner loop's float path (the simulator's) and its VehicleState path answer them, each
    with its own integrators
    THEN thrust, moments and the reported targets agree (eq. 59's arithmetic on floats)."""
    from dataclasses import replace

    from offboard.config import load_vehicle
    from offboard.control.se3 import attitude_moments
    from offboard.types import VehicleState
    from sitl_stub.attitude_loop import InnerLoop
    from sitl_stub.autopilot import AttitudeDemand, PositionDemand, RateDemand
    from sitl_stub.sim import SitlConfig

    vehicle = load_vehicle("hummingbird")
    config = SitlConfig()
    a = InnerLoop(vehicle, replace(config.inner_loop, law=law), config.position_loop)
    b = InnerLoop(vehicle, replace(config.inner_loop, law=law), config.position_loop)
    rng = np.random.default_rng(9)
    demand = None
    for i in range(600):
        q = rng.normal(size=4)
        x = (*rng.uniform(-2, 2, 6).tolist(), *(q / np.linalg.norm(q)).tolist(), *rng.uniform(-3, 3, 3).tolist())
        state = VehicleState(0.001 * i, np.array(x[0:3]), np.array(x[3:6]), np.array(x[6:10]), np.array(x[10:13]))
        if i % 7 == 0:  # a new demand now and then; the same object in between, as the autopilot gives it
            kind = (i // 7) % 3
            qd = rng.normal(size=4)
            if kind == 0:
                demand = AttitudeDemand(qd / np.linalg.norm(qd), rng.uniform(-1, 1, 3), float(rng.uniform(1, 8)))
            elif kind == 1:
                demand = RateDemand(rng.uniform(-1, 1, 3), float(rng.uniform(1, 8)))
            else:
                demand = PositionDemand(rng.uniform(-1, 1, 3), np.zeros(3), float(rng.uniform(-3, 3)))
        ta, ma = a.wrench_floats(0.001, state.t_s, x, demand)
        tb, mb = b.wrench(0.001, state, demand)
        assert ta == tb
        np.testing.assert_allclose(ma, mb, rtol=1e-12, atol=1e-15)
        if isinstance(demand, AttitudeDemand) and law == "se3":  # and eq. (59) as offboard.control has it
            R_d = frames.quat_to_rotmat(demand.attitude_q_enu_flu)
            ref = attitude_moments(frames.quat_to_rotmat(state.attitude_q_enu_flu), state.omega_flu_rad_s, R_d,
                                   demand.body_rate_ff_flu_rad_s, np.zeros(3), vehicle.inertia_kg_m2, a.k_R,
                                   a.k_Omega)  # fmt: skip
            np.testing.assert_allclose(ma, ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(a.last_attitude_q_enu_flu, b.last_attitude_q_enu_flu)
        np.testing.assert_array_equal(a.last_body_rate_flu_rad_s, b.last_body_rate_flu_rad_s)
        assert a.last_thrust_n == b.last_thrust_n


def test_state_floats_is_the_vehicle_state_with_and_without_a_rigid_payload():
    """GIVEN a vehicle in flight, then holding a rigid payload (centre of mass off the body origin)
    WHEN its state is read as floats and as a VehicleState
    THEN they are the same numbers."""
    from offboard.config import load_vehicle
    from offboard.types import VehicleState
    from sitl_stub.physics import PhysicsOptions, Quadrotor
    from sitl_stub.world import GraspTarget, World

    vehicle = load_vehicle("hummingbird")
    target = GraspTarget(center_enu_m=np.array([0.0, 0.0, 0.9]), capture_radius_m=0.05, mass_kg=0.05)
    quad = Quadrotor(vehicle, World(grasp_target=target), PhysicsOptions(pendulum=False))
    q = np.array([0.98, 0.1, -0.1, 0.1])
    quad.reset(VehicleState(0.0, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -0.3]), q / np.linalg.norm(q),
                            np.array([0.2, -0.1, 0.3])))  # fmt: skip
    for attached in (False, True):
        if attached:
            quad._attach(target)
            assert quad.payload_attached and quad._com_flu != (0.0, 0.0, 0.0)
        s = quad.state
        expected = (*s.position_enu_m, *s.velocity_enu_m_s, *s.attitude_q_enu_flu, *s.omega_flu_rad_s)
        assert quad.state_floats() == tuple(float(v) for v in expected)
