"""sitl_stub over real MAVLink/UDP on 127.0.0.1 with real clients: pymavlink and MAVSDK 4.x.

Every wait is a bounded loop on a message or a condition; nothing sleeps for a result.
"""

from __future__ import annotations

import asyncio
import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sitl_stub.autopilot import NavState  # noqa: E402

#: stub configuration whose lockstep loop waits 2 s (not 50 ms) for an answer: "no missed deadline" then
#: tests the protocol, not the scheduling of a loaded machine (tests/sitl/lockstep_patient.toml)
PATIENT = ("--config", os.path.join(os.path.dirname(__file__), "lockstep_patient.toml"))

pytestmark = pytest.mark.sitl

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))


async def _first(gen, predicate, timeout_s: float):
    """The first item of an async generator satisfying ``predicate``, within ``timeout_s``."""

    async def scan():
        async for x in gen:
            if predicate(x):
                return x

    return await asyncio.wait_for(scan(), timeout_s)


def stream_setpoints(conn, n: int, thrust: float = 0.6, mask: int = 7, time_ms: int = 0):
    for _ in range(n):
        conn.mav.set_attitude_target_send(time_ms, 1, 1, mask, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)


# --- heartbeat and modes --------------------------------------------------------------------------


def test_heartbeat_is_px4_quadrotor_and_mode_names(stub_process, mav_client, mav):
    """GIVEN the stub as a subprocess WHEN pymavlink reads its HEARTBEAT THEN it is PX4 / quadrotor,
    disarmed, and mavutil names the modes: POSCTL at boot, OFFBOARD after the switch, LOITER (PX4's
    AUTO.LOITER) after offboard stops."""
    conn, port = mav_client()
    stub_process(port, "--speed", "4")
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and hb.type == mavlink2.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert mavutil.mode_string_v10(hb) == "POSCTL"

    assert mav.command(conn, 400, 1).result == mavlink2.MAV_RESULT_ACCEPTED
    stream_setpoints(conn, 3, thrust=0.2)
    assert mav.command(conn, 176, 1, 6).result == mavlink2.MAV_RESULT_ACCEPTED

    def offboard_armed(m):
        stream_setpoints(conn, 1, thrust=0.2)
        return m.custom_mode == 393216 and m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED

    hb = mav.recv(conn, "HEARTBEAT", 10, offboard_armed)
    assert hb is not None and mavutil.mode_string_v10(hb) == "OFFBOARD"
    # offboard stop, as MAVSDK does it: stop streaming and select Hold
    assert mav.command(conn, 176, 1, 4, 3).result == mavlink2.MAV_RESULT_ACCEPTED
    hb = mav.recv(conn, "HEARTBEAT", 10, lambda m: (m.custom_mode >> 16) & 0xFF == 4)
    assert hb is not None and mavutil.mode_string_v10(hb) == "LOITER"


def test_offboard_denied_without_setpoints_over_udp(stub_inprocess, mav_client, mav):
    """GIVEN no setpoint stream WHEN DO_SET_MODE OFFBOARD THEN COMMAND_ACK TEMPORARILY_REJECTED and a STATUSTEXT."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    ack = mav.command(conn, 176, 1, 6)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    first = mav.recv(conn, "STATUSTEXT", 5, lambda m: "Offboard" in m.text)
    assert first is not None and first.id != 0 and first.chunk_seq == 0  # long text: chunked, MAVLink 2 style
    second = mav.recv(conn, "STATUSTEXT", 5, lambda m: m.id == first.id)
    assert second.chunk_seq == 1 and "offboard signal" in first.text + second.text


def test_mission_list_is_empty(stub_inprocess, mav_client, mav):
    """GIVEN the stub (no mission support) WHEN a GCS asks for the mission list THEN MISSION_COUNT 0 comes back."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    conn.mav.mission_request_list_send(1, 1)
    mc = mav.recv(conn, "MISSION_COUNT", 5)
    assert mc is not None and mc.count == 0 and mc.target_system == 255


def test_timesync_is_answered_with_simulated_time(stub_inprocess, mav_client, mav):
    """GIVEN the stub WHEN a TIMESYNC request (tc1 = 0) arrives THEN the answer echoes ts1 and carries the
    simulated time in ns."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    conn.mav.timesync_send(0, 123456789)
    ts = mav.recv(conn, "TIMESYNC", 5, lambda m: m.ts1 == 123456789)
    assert ts is not None and 0 < ts.tc1 <= stub.sim.t_s * 1e9 + 1e9


# --- every command's ACK over the wire -----------------------------------------------------------


@pytest.mark.parametrize(
    "cmd,params,result",
    [
        (400, (1,), mavlink2.MAV_RESULT_ACCEPTED),
        (176, (1, 4, 3), mavlink2.MAV_RESULT_ACCEPTED),
        (22, (0, 0, 0, math.nan, math.nan, math.nan, math.nan), mavlink2.MAV_RESULT_ACCEPTED),
        (21, (), mavlink2.MAV_RESULT_ACCEPTED),
        (211, (1, 1), mavlink2.MAV_RESULT_ACCEPTED),
        (511, (32, 100000), mavlink2.MAV_RESULT_ACCEPTED),
        (512, (242,), mavlink2.MAV_RESULT_ACCEPTED),
        (31010, (), mavlink2.MAV_RESULT_UNSUPPORTED),
    ],
)
def test_commands_are_acknowledged_over_udp(stub_inprocess, mav_client, mav, cmd, params, result):
    """GIVEN the stub WHEN a COMMAND_LONG arrives THEN a COMMAND_ACK for it, addressed to the sender."""
    conn, port = mav_client(source_system=200, source_component=191)
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    ack = mav.command(conn, cmd, *params)
    assert ack is not None and ack.result == result
    assert (ack.target_system, ack.target_component) == (200, 191)


def test_broadcast_commands_are_ignored_except_capability_requests(stub_inprocess, mav_client, mav):
    """GIVEN COMMAND_LONGs with target_system 0 (broadcast) WHEN an arm, then a capabilities request
    arrive THEN, as PX4 (evaluate_target_ok), the arm is ignored (no ACK, not armed: a broadcast must not
    arm every vehicle on the network) and the capabilities request is answered; a command for another
    system id is ignored too."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    conn.mav.command_long_send(0, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # broadcast arm
    conn.mav.command_long_send(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm for system 2
    conn.mav.command_long_send(0, 0, 520, 0, 1, 0, 0, 0, 0, 0, 0)  # broadcast capabilities request
    acks = []
    marker = mav.recv(conn, "COMMAND_ACK", 10, lambda m: acks.append(m.command) or m.command == 520)
    assert marker is not None and marker.result == mavlink2.MAV_RESULT_ACCEPTED
    assert 400 not in acks and not stub.vehicle.autopilot.armed


def test_request_message_sends_autopilot_version_and_home(stub_inprocess, mav_client, mav):
    """GIVEN the stub WHEN MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION and HOME_POSITION THEN both
    messages arrive, AUTOPILOT_VERSION advertising MAVLink 2 and SET_ATTITUDE_TARGET."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    assert mav.command(conn, 512, 148).result == mavlink2.MAV_RESULT_ACCEPTED
    av = mav.recv(conn, "AUTOPILOT_VERSION", 5)
    assert av is not None
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert mav.command(conn, 512, 242).result == mavlink2.MAV_RESULT_ACCEPTED
    home = mav.recv(conn, "HOME_POSITION", 5)
    assert home is not None and home.latitude != 0


def test_set_message_interval_changes_rate(stub_inprocess, mav_client, mav):
    """GIVEN LOCAL_POSITION_NED at 30 Hz WHEN SET_MESSAGE_INTERVAL 250 ms, then -1 THEN successive
    messages are 250 ms apart in time_boot_ms, and then the stream stops (a later marker arrives, it does not)."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    assert mav.command(conn, 511, 32, 250000).result == mavlink2.MAV_RESULT_ACCEPTED
    a = mav.recv(conn, "LOCAL_POSITION_NED", 5)
    b = mav.recv(conn, "LOCAL_POSITION_NED", 5)
    assert b.time_boot_ms - a.time_boot_ms == pytest.approx(250, abs=12)
    assert mav.command(conn, 511, 32, -1).result == mavlink2.MAV_RESULT_ACCEPTED
    seen = []
    marker = mav.recv(
        conn,
        ["LOCAL_POSITION_NED", "HEARTBEAT"],
        10,
        lambda m: seen.append(m.get_type()) or (m.get_type() == "HEARTBEAT" and seen.count("HEARTBEAT") >= 2),
    )
    assert marker is not None
    assert "LOCAL_POSITION_NED" not in seen[seen.index("HEARTBEAT") :]


def test_telemetry_fields_frames_and_landed_state(stub_inprocess, mav_client, mav):
    """GIVEN the vehicle at rest on the ground WHEN telemetry streams THEN EXTENDED_SYS_STATE says ON_GROUND,
    ATTITUDE_QUATERNION is level (NED/FRD identity, yaw east = +90 deg NED), SYS_STATUS has no vision
    bit, and time_boot_ms is simulated time."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    ess = mav.recv(conn, "EXTENDED_SYS_STATE", 5)
    assert ess.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
    aq = mav.recv(conn, "ATTITUDE_QUATERNION", 5)
    # FLU facing east in ENU is FRD facing east in NED: yaw +90 deg about down
    np.testing.assert_allclose(np.abs([aq.q1, aq.q2, aq.q3, aq.q4]), [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-3)
    assert abs(aq.time_boot_ms / 1000.0 - stub.sim.t_s) < 1.0
    ss = mav.recv(conn, "SYS_STATUS", 5)
    assert not ss.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_SENSOR_VISION_POSITION


def test_vision_odometry_in_the_wrong_frame_is_flagged(stub_inprocess, mav_client, mav):
    """GIVEN the vehicle at the world origin WHEN the app's ODOMETRY puts it 1 m north (as a frame or
    origin mix-up would) THEN a STATUSTEXT warns of the 1 m mismatch and names the frame."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    nan21 = [math.nan] * 21

    def send_bad(_m):
        # vehicle at ENU (0, 0, 0); claim NED x = 1 (1 m north): off by 1 m
        conn.mav.odometry_send(
            0, 1, 12, 1.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, nan21, nan21, 0,
            mavlink2.MAV_ESTIMATOR_TYPE_VISION,
        )
        return False

    st = mav.recv(conn, ["STATUSTEXT", "ATTITUDE_QUATERNION"], 10,
                  lambda m: send_bad(m) if m.get_type() != "STATUSTEXT" else "Vision position" in m.text)  # fmt: skip
    assert st is not None and "1.00 m" in st.text and st.chunk_seq == 0


def test_vision_odometry_sets_and_clears_health(stub_inprocess, mav_client, mav):
    """GIVEN ODOMETRY (VISION) from the app WHEN it streams THEN SYS_STATUS reports vision healthy;
    WHEN it stops THEN a STATUSTEXT warns and the health bit clears."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    nan21 = [math.nan] * 21

    def send_odom():
        conn.mav.odometry_send(
            0, 1, 12, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, nan21, nan21, 0,
            mavlink2.MAV_ESTIMATOR_TYPE_VISION,
        )
        return True

    vision = mavlink2.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    ss = mav.recv(conn, "SYS_STATUS", 10, lambda m: send_odom() and m.onboard_control_sensors_health & vision)
    assert ss is not None
    assert mav.recv(conn, "STATUSTEXT", 10, lambda m: "lost" in m.text) is not None
    ss = mav.recv(conn, "SYS_STATUS", 5)
    assert ss.onboard_control_sensors_present & vision and not ss.onboard_control_sensors_health & vision


# --- offboard flight and failsafe over UDP --------------------------------------------------------------


def test_offboard_climb_then_loss_failsafe(stub_inprocess, mav_client, mav):
    """GIVEN armed in OFFBOARD with thrust above hover WHEN setpoints stream THEN the vehicle climbs;
    WHEN they stop THEN after COM_OF_LOSS_T the heartbeat shows AUTO.LOITER and the autopilot is in failsafe."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    assert mav.command(conn, 400, 1).result == mavlink2.MAV_RESULT_ACCEPTED
    stream_setpoints(conn, 2, thrust=0.6)
    assert mav.command(conn, 176, 1, 6).result == mavlink2.MAV_RESULT_ACCEPTED
    lp = mav.recv(conn, "LOCAL_POSITION_NED", 20, lambda m: stream_setpoints(conn, 1, 0.6) or m.z < -1.0)
    assert lp is not None and lp.vz < 0  # NED: climbing
    hb = mav.recv(conn, "HEARTBEAT", 10, lambda m: m.custom_mode == (4 << 16) | (3 << 24))
    assert hb is not None
    assert stub.vehicle.autopilot.failsafe
    st = [s.text for s in stub.vehicle.statustexts]
    assert any("no offboard signal" in s for s in st)


def test_kill_stops_motors_in_flight(stub_inprocess, mav_client, mav):
    """GIVEN a vehicle flying in OFFBOARD WHEN disarm without force THEN TEMPORARILY_REJECTED; WHEN
    ARM_DISARM(0, 21196) THEN ACCEPTED and the heartbeat is disarmed while still in the air."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    mav.command(conn, 400, 1)
    stream_setpoints(conn, 2, thrust=0.6)
    mav.command(conn, 176, 1, 6)
    assert mav.recv(conn, "LOCAL_POSITION_NED", 20, lambda m: stream_setpoints(conn, 1, 0.6) or m.z < -0.5)
    assert mav.command(conn, 400, 0).result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert mav.command(conn, 400, 0, 21196).result == mavlink2.MAV_RESULT_ACCEPTED
    hb = mav.recv(conn, "HEARTBEAT", 5, lambda m: not m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and stub.vehicle.autopilot.killed
    # the motors really stop: the vehicle falls (NED vz > 0) although setpoints keep coming
    falling = mav.recv(conn, "LOCAL_POSITION_NED", 10, lambda m: stream_setpoints(conn, 1, 0.6) or m.vz > 1.0)
    assert falling is not None and not stub.vehicle.autopilot.armed


# --- signing --------------------------------------------------------------------------------------------


def test_signing_rejects_unsigned_and_wrong_key(stub_inprocess, mav_client, mav, tmp_path):
    """GIVEN a signing key WHEN a client sends unsigned, then wrongly signed commands THEN no ACK comes
    back (a later correctly signed command is answered first); HEARTBEAT is accepted unsigned; the
    stub's own messages are signed with the key."""
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4", "--signing-key-file", str(key_file))
    link = stub.vehicle.links[0].link
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None and hb.get_header().incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED

    conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # unsigned heartbeat: allowed
    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # unsigned arm: dropped
    conn.setup_signing(WRONG_KEY, sign_outgoing=True)
    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # wrong key: dropped
    conn.setup_signing(KEY, sign_outgoing=True)
    conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # the marker
    acks = []
    marker = mav.recv(conn, "COMMAND_ACK", 10, lambda m: acks.append(m.command) or m.command == 512)
    assert marker is not None and marker._signed
    assert 400 not in acks
    assert not stub.vehicle.autopilot.armed
    assert mav.wait_until(lambda: link.rejected_count >= 2, 5)
    assert link.rejected_count == 2  # the unsigned heartbeat was not rejected
    # and a signed arm works
    ack = mav.command(conn, 400, 1)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED


def test_signed_messages_reach_a_client_that_connects_after_a_minute(mav_client):
    """GIVEN a signing link whose timestamp lags the clock by two minutes (as pymavlink's +1 per message
    leaves it after a few minutes of running) WHEN a signed client with a wall-clock timestamp (pymavlink's
    setup_signing default) connects THEN it accepts the link's messages: a new stream may be at most one
    minute behind the receiver, so the link must keep its signing timestamp on wall time."""
    from sitl_stub.mavlink_io import UdpLink, signing_timestamp_now

    conn, port = mav_client()
    conn.setup_signing(KEY, sign_outgoing=True)
    link = UdpLink("onboard", 0, port, signing_key=KEY)
    try:
        link.mav.signing.timestamp = signing_timestamp_now() - 120 * 100_000
        for _ in range(3):
            link.send(link.mav.heartbeat_encode(2, 12, 0, 0, 3))
            link.send(link.mav.system_time_encode(0, 1234))
        got = None
        for _ in range(50):
            got = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=0.1)
            if got is not None:
                break
        assert got is not None and got._signed and got.time_boot_ms == 1234
    finally:
        link.close()


def test_signing_off_by_default_accepts_unsigned(stub_inprocess, mav_client, mav):
    """GIVEN no key WHEN an unsigned command arrives THEN it is answered, and the stub's messages are unsigned."""
    conn, port = mav_client()
    stub_inprocess(port, "--speed", "4")
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None and not hb.get_header().incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED
    assert mav.command(conn, 400, 1).result == mavlink2.MAV_RESULT_ACCEPTED


# --- lockstep -----------------------------------------------------------------------------------------


def _lockstep_flight(stub_inprocess, mav_client, mav, seed: int):
    """Fly in lockstep, answering every tick, arming at 1.0 s and starting offboard at 1.1 s of
    simulated time, until 2.5 s; return (vehicle, [(time_boot_ms, q, z) per tick from 1.0 s])."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--lockstep", "--seed", str(seed), "--speed", "4", *PATIENT)
    sim = stub.sim
    assert conn.wait_heartbeat(timeout=10) is not None
    # one ATTITUDE_QUATERNION and LOCAL_POSITION_NED per tick (100 Hz); the former is echoed as the answer
    assert mav.command(conn, 511, 31, 10000).result == mavlink2.MAV_RESULT_ACCEPTED
    assert mav.command(conn, 511, 32, 10000).result == mavlink2.MAV_RESULT_ACCEPTED
    armed = offboard = False
    trace = []
    z_by_ms = {}
    while True:
        m = mav.recv(conn, ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"], 10)
        assert m is not None
        if m.get_type() == "LOCAL_POSITION_NED":
            z_by_ms[m.time_boot_ms] = m.z
            continue
        t_ms = m.time_boot_ms
        if t_ms >= 1000 and not armed:
            conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            armed = True
        if t_ms >= 1100 and not offboard:
            conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            offboard = True
        conn.mav.set_attitude_target_send(t_ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.6)
        if t_ms >= 1000:
            trace.append((t_ms, (m.q1, m.q2, m.q3, m.q4)))
        if t_ms >= 2500:
            break
    vehicle = stub.vehicle
    sim.stop()
    stub.thread.join(5)
    return vehicle, [(t, q, z_by_ms.get(t)) for t, q in trace]


def test_lockstep_waits_for_answers_and_misses_no_deadline(stub_inprocess, mav_client, mav):
    """GIVEN lockstep and a client answering every tick with the tick's time_boot_ms WHEN it arms,
    starts offboard and climbs THEN no deadline is missed, no tick is skipped and the vehicle flies in OFFBOARD."""
    vehicle, trace = _lockstep_flight(stub_inprocess, mav_client, mav, seed=1)
    assert vehicle.missed_deadlines == 0
    times = [t for t, _, _ in trace]
    assert all(b - a == 10 for a, b in zip(times, times[1:]))
    assert vehicle.autopilot.nav_state is NavState.OFFBOARD
    assert trace[-2][2] is not None and trace[-2][2] < -0.1  # NED z: above the ground


def test_lockstep_is_deterministic(stub_inprocess, mav_client, mav):
    """GIVEN the same seed and the same messages at the same ticks WHEN lockstep runs twice THEN the
    attitude and altitude of every tick are identical."""
    _, trace1 = _lockstep_flight(stub_inprocess, mav_client, mav, seed=7)
    _, trace2 = _lockstep_flight(stub_inprocess, mav_client, mav, seed=7)
    assert len(trace1) == len(trace2) > 100
    assert trace1 == trace2


def test_lockstep_without_client_does_not_hang(stub_inprocess, mav_client, mav):
    """GIVEN lockstep and no setpoint stream WHEN time passes THEN simulated time still advances (paced)."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--lockstep", "--speed", "8")
    a = mav.recv(conn, "HEARTBEAT", 10)
    b = mav.recv(conn, "HEARTBEAT", 10)
    assert a is not None and b is not None
    assert mav.wait_until(lambda: stub.sim.t_s > 1.0, 10)


def test_lockstep_a_dropped_setpoint_answers_no_tick(stub_inprocess, mav_client, mav):
    """GIVEN lockstep WHEN a SET_ATTITUDE_TARGET the autopilot drops (NaN thrust) arrives stamped with the
    largest time_boot_ms THEN it does not count as an answer (else every later tick would count as
    answered and the loop would never wait again) nor as a stream; neither does one for another component
    (ignored, as PX4); the next valid setpoint does."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--lockstep", "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    v = stub.vehicle
    conn.mav.set_attitude_target_send(0xFFFFFFFF, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, float("nan"))
    assert mav.wait_until(lambda: v.setpoints_received >= 1, 10)
    assert v.last_setpoint_ms == -1 and v.last_setpoint_wall_s is None
    # stamped with the present tick and 20 ms before it (a setpoint stamped ahead of its arrival by more than
    # a mocap period answers nothing; one stamped before it answers up to its stamp)
    stamp = max(int(round(stub.sim.t_s * 1000)), 20)
    conn.mav.set_attitude_target_send(stamp, 1, 5, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)  # another component's
    conn.mav.set_attitude_target_send(stamp - 20, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    assert mav.wait_until(lambda: v.setpoints_received >= 2, 10)
    assert v.last_setpoint_ms == stamp - 20 and v.setpoints_received == 2


# --- process lifecycle ------------------------------------------------------------------------------------


def test_sigterm_stops_cleanly(stub_process, mav_client):
    """GIVEN the stub process WHEN SIGTERM THEN it exits with code 0."""
    conn, port = mav_client()
    s = stub_process(port, "--speed", "2")
    assert conn.wait_heartbeat(timeout=10) is not None
    assert s.stop() == 0


@pytest.mark.parametrize("args", [["--system-id", "0"], ["--system-id", "250", "--vehicles", "2"], ["--system-id", "300"]])
def test_system_id_out_of_range_is_a_configuration_error(args, capsys):
    """GIVEN system ids outside 1..250 (0 is the broadcast address; above 255 does not fit the MAVLink
    header, and crashed the loop at its first send) WHEN the stub starts THEN it exits with 2 and says why."""
    from sitl_stub.__main__ import main

    assert main(["--no-mocap", "--onboard-port", "0", "--gcs-port", "-1", "--duration", "0.01", *args]) == 2
    assert "system ids" in capsys.readouterr().err


def test_multiple_vehicles_get_offset_ports_and_ids(stub_process, mav):
    """GIVEN --vehicles 2 WHEN started THEN instance 1 has every port + 1 and system id 2, and its
    heartbeat arrives on the client port + 1."""
    base = mav.free_udp_port()
    clients = []
    for i in range(2):
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=255, dialect="common")
        clients.append(c)
    try:
        s = stub_process(base, "--vehicles", "2")
        v0, v1 = s.info["vehicles"]
        assert v1["onboard_remote_port"] == v0["onboard_remote_port"] + 1
        assert v1["system_id"] == v0["system_id"] + 1
        hb = mav.recv(clients[1], "HEARTBEAT", 10)
        assert hb is not None and hb.get_srcSystem() == 2
    finally:
        for c in clients:
            c.close()


# --- MAVSDK 4.x ---------------------------------------------------------------------------------------------


def test_mavsdk_connects_arms_offboard_climbs_and_stop_holds(stub_inprocess, mav):
    """GIVEN MAVSDK 4.x (mavsdk.asyncio) on udpin://0.0.0.0:<port> WHEN it connects, arms, sets an
    attitude setpoint and starts offboard THEN the vehicle climbs; WHEN offboard stops THEN AUTO.LOITER."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = mav.free_udp_port()
    stub = stub_inprocess(port, "--speed", "2")
    vehicle = stub.vehicle

    async def fly():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://0.0.0.0:{port}")
            system = await m.first_autopilot(timeout_s=10.0)
            assert system is not None
            action, offboard = ActionAsync(system), OffboardAsync(system)
            telemetry = TelemetryAsync(system)
            await action.arm()
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.65))
            await offboard.start()
            pos = await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 0.5, 20)
            assert pos.relative_altitude_m > 0.5 and vehicle.quad.state.position_enu_m[2] > 0.5
            assert vehicle.autopilot.nav_state is NavState.OFFBOARD
            await offboard.stop()
            assert vehicle.autopilot.nav_state is NavState.AUTO_LOITER
            assert await _first(telemetry.subscribe_flight_mode(), lambda f: f.name == "HOLD", 10)

    asyncio.run(asyncio.wait_for(fly(), 60))


# --- Zenoh mocap in lockstep, the bench, the live status line ------------------------------------------------


def test_bench_lockstep_with_zenoh_mocap_misses_no_deadline():
    """GIVEN the stub in lockstep publishing mocap on a loopback Zenoh peer session WHEN the bench's hover
    client answers every pose with a SET_ATTITUDE_TARGET stamped with the pose time THEN no deadline is
    missed, every simulated second has its poses, and the client's altitude hold reaches 1 m."""
    from sitl_stub.bench_sim import run

    r = run(duration_s=3.0, transport="zenoh", extra_args=PATIENT)
    assert r["missed_deadlines"] == 0
    assert r["ticks_answered"] >= 3.0 * 150  # mocap default 200 Hz
    assert abs(r["final_altitude_m"] - 1.0) < 0.3
    assert r["rtf"] > 0


def test_bench_lockstep_over_mavlink_only():
    """GIVEN no mocap WHEN the bench client answers ATTITUDE_QUATERNION ticks THEN no deadline is missed (the
    loop waiting up to 2 s for an answer: a tick not seen as answered would still miss)."""
    from sitl_stub.bench_sim import run

    r = run(duration_s=2.0, transport="mavlink", extra_args=PATIENT)
    assert r["missed_deadlines"] == 0 and r["sim_time_s"] >= 2.0


def test_status_line_on_a_tty(mav_client):
    """GIVEN stderr is a terminal WHEN the stub runs THEN it writes a live status line with sim time, mode,
    armed state, position and RTF; it stops cleanly on SIGINT (Ctrl-C) with exit code 0."""
    import json
    import pty
    import select
    import signal
    import subprocess
    import sys
    import time

    conn, port = mav_client()
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--no-mocap", "--print-ports", "--onboard-port", "0",
         "--onboard-remote-port", str(port), "--gcs-port", "-1", "--speed", "4"],
        stdout=subprocess.PIPE, stderr=slave, text=True,
    )  # fmt: skip
    os.close(slave)
    try:
        assert json.loads(proc.stdout.readline())["vehicles"]
        text = b""
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (b"RTF=" in text and b"pos=(" in text and b"POSCTL" in text):
            r, _, _ = select.select([master], [], [], 0.5)
            if r:
                text += os.read(master, 4096)
        line = text.decode(errors="replace")
        assert "RTF=" in line and "POSCTL" in line and "disarmed" in line and "pos=(" in line and "t=" in line
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


def test_mocap_poses_published_per_vehicle_on_zenoh(stub_process, mav):
    """GIVEN --vehicles 2 with mocap on a loopback Zenoh endpoint and a unique key prefix WHEN a subscriber
    listens THEN poses arrive on <prefix>/<name>/mocap/pose and <prefix>/<name>_1/mocap/pose, stamped with
    simulated time, the second vehicle 1.5 m east of the first."""
    import socket
    import threading
    import time

    from offboard.wire import decode_pose
    from offboard.zenoh_config import ZenohConfig, mocap_pose_key
    from sitl_stub.zenoh_io import open_session

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    s.close()
    prefix = f"test{os.getpid()}"
    base = mav.free_udp_port()
    stub_process(
        base, "--vehicles", "2", "--zenoh-listen", endpoint, "--key-prefix", prefix, "--vehicle-name", "cf", mocap=True
    )
    poses: dict[str, list] = {"cf": [], "cf_1": []}
    lock = threading.Lock()
    session = open_session(ZenohConfig(connect_endpoints=(endpoint,), multicast_scouting=False))
    try:
        for name in poses:
            session.declare_subscriber(
                mocap_pose_key(prefix, name),
                lambda sample, name=name: (lock.acquire(), poses[name].append(decode_pose(bytes(sample.payload))), lock.release()),
            )

        def both():
            with lock:
                return len(poses["cf"]) >= 5 and len(poses["cf_1"]) >= 5

        assert mav.wait_until(both, 20)
        with lock:
            a, b = poses["cf"][-1], poses["cf_1"][-1]
        assert b.position_enu_m[0] - a.position_enu_m[0] == pytest.approx(1.5, abs=1e-6)
        assert poses["cf"][1].t_s > poses["cf"][0].t_s >= 0.0
    finally:
        session.close()


def test_parameter_protocol_with_pymavlink(stub_inprocess, mav_client, mav):
    """GIVEN the stub WHEN PARAM_REQUEST_READ, PARAM_SET and PARAM_REQUEST_LIST THEN PARAM_VALUEs come back
    with PX4 names and types (int32 bytewise), and a set value applies."""
    import struct

    conn, port = mav_client()
    stub = stub_inprocess(port, "--speed", "4")
    assert conn.wait_heartbeat(timeout=10) is not None
    conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    pv = mav.recv(conn, "PARAM_VALUE", 5, lambda m: m.param_id == "COM_OF_LOSS_T")
    assert pv is not None and pv.param_value == pytest.approx(1.0) and pv.param_type == mavlink2.MAV_PARAM_TYPE_REAL32
    conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, mavlink2.MAV_PARAM_TYPE_REAL32)
    pv = mav.recv(conn, "PARAM_VALUE", 5, lambda m: m.param_id == "COM_OF_LOSS_T")
    assert pv.param_value == pytest.approx(0.5)
    assert mav.wait_until(lambda: stub.vehicle.autopilot.params.COM_OF_LOSS_T == 0.5, 5)
    conn.mav.param_request_list_send(1, 1)
    seen = {}
    mav.recv(conn, "PARAM_VALUE", 5, lambda m: seen.setdefault(m.param_id, m) and len(seen) == m.param_count)
    assert "MIS_TAKEOFF_ALT" in seen and "COM_OBL_RC_ACT" in seen
    rc = seen["COM_OBL_RC_ACT"]
    assert rc.param_type == mavlink2.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", rc.param_value))[0] == 4


def test_mavsdk_reads_and_writes_a_parameter(stub_inprocess, mav):
    """GIVEN MAVSDK's param plugin WHEN it reads COM_OF_LOSS_T and sets MIS_TAKEOFF_ALT THEN it gets 1.0 s
    and the autopilot takes the new takeoff altitude."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.param import ParamAsync

    port = mav.free_udp_port()
    stub = stub_inprocess(port, "--speed", "2")

    async def go():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://0.0.0.0:{port}")
            system = await m.first_autopilot(timeout_s=10.0)
            param = ParamAsync(system)
            assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            await param.set_param_float("MIS_TAKEOFF_ALT", 4.0)
            assert await param.get_param_int("COM_OBL_RC_ACT") == 4

    asyncio.run(asyncio.wait_for(go(), 60))
    assert stub.vehicle.autopilot.params.MIS_TAKEOFF_ALT == 4.0


def test_mavsdk_takeoff_land_and_telemetry(stub_inprocess, mav):
    """GIVEN MAVSDK WHEN it connects THEN its health says armable with local, global and home position;
    WHEN it arms and takes off (Action.takeoff) THEN telemetry shows armed, in air and an
    altitude near MIS_TAKEOFF_ALT, flight mode HOLD once there; WHEN it lands (Action.land) THEN the
    vehicle lands and auto-disarms, which MAVSDK's telemetry sees."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = mav.free_udp_port()
    stub = stub_inprocess(port, "--speed", "4")
    vehicle = stub.vehicle

    async def go():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://0.0.0.0:{port}")
            system = await m.first_autopilot(timeout_s=10.0)
            action, telemetry = ActionAsync(system), TelemetryAsync(system)
            # what MAVSDK's examples wait for before arming
            health = await _first(telemetry.subscribe_health(), lambda h: h.is_armable, 10)
            assert health.is_global_position_ok and health.is_home_position_ok and health.is_local_position_ok
            await action.arm()
            assert await _first(telemetry.subscribe_armed(), bool, 10)
            await action.takeoff()
            pos = await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.3, 20)
            assert abs(pos.relative_altitude_m - 2.5) < 0.3
            assert await _first(telemetry.subscribe_in_air(), bool, 10)
            assert await _first(telemetry.subscribe_flight_mode(), lambda f: f.name == "HOLD", 10)
            await action.land()
            assert await _first(telemetry.subscribe_armed(), lambda a: not a, 30) is False

    asyncio.run(asyncio.wait_for(go(), 90))
    # Landed on its gear: the body origin rests contact_offset_m above the floor.
    assert vehicle.autopilot.landed
    assert abs(vehicle.quad.state.position_enu_m[2] - vehicle.quad.options.contact_offset_m) < 0.02


def test_odometry_frames_are_converted_like_px4():
    """GIVEN ODOMETRY in LOCAL_NED, LOCAL_ENU, LOCAL_FLU and an unsupported frame WHEN decoded THEN the
    position is NED (ENU swapped and negated, FLU to FRD), or NaN for the unsupported frame."""
    from sitl_stub.mavlink_io import decode_odometry

    mav = mavlink2.MAVLink(None)
    nan21 = [math.nan] * 21

    def odom(frame):
        m = mav.odometry_encode(0, frame, 12, 1.0, 2.0, 3.0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan21, nan21, 0, 2)
        return decode_odometry(m).position_ned_m

    np.testing.assert_allclose(odom(mavlink2.MAV_FRAME_LOCAL_NED), [1, 2, 3])
    np.testing.assert_allclose(odom(mavlink2.MAV_FRAME_LOCAL_ENU), [2, 1, -3])
    np.testing.assert_allclose(odom(mavlink2.MAV_FRAME_LOCAL_FLU), [1, -2, -3])
    assert np.all(np.isnan(odom(mavlink2.MAV_FRAME_BODY_FRD)))


def test_lockstep_with_two_vehicles_waits_for_both(stub_inprocess, mav):
    """GIVEN two vehicles in lockstep, each answered by its own client WHEN both answer every sync point
    THEN neither misses a deadline and both sims advance together (same simulated time on both)."""
    base = mav.free_udp_port()
    conns = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=255, dialect="common") for i in range(2)]
    try:
        stub = stub_inprocess(base, "--lockstep", "--vehicles", "2", "--speed", "4", *PATIENT)
        for i, c in enumerate(conns):
            assert c.wait_heartbeat(timeout=10) is not None
            assert mav.command(c, 511, 31, 10000, target_system=i + 1).result == mavlink2.MAV_RESULT_ACCEPTED
        last = [0, 0]
        while min(last) < 1500:
            for i, c in enumerate(conns):
                m = mav.recv(c, "ATTITUDE_QUATERNION", 10)
                assert m is not None
                last[i] = m.time_boot_ms
                c.mav.set_attitude_target_send(m.time_boot_ms, i + 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.1)
        assert abs(last[0] - last[1]) <= 10
        v0, v1 = stub.sim.vehicles
        assert v0.missed_deadlines == 0 and v1.missed_deadlines == 0
        assert v0.setpoints_received > 100 and v1.setpoints_received > 100
    finally:
        for c in conns:
            c.close()


def test_lockstep_with_mocap_latency_and_nan_dropouts_misses_no_deadline(tmp_path):
    """GIVEN mocap with 10 ms latency, noise and 10 % dropouts published as NaN WHEN the hover client
    answers every pose it can decode THEN lockstep misses no deadline (a NaN pose is no sync point) and
    the hover holds."""
    from sitl_stub.bench_sim import run

    cfg = tmp_path / "mocap.toml"
    cfg.write_text(
        "rate_hz = 200.0\nlatency_s = 0.01\nposition_noise_std_m = 0.0005\n"
        "dropout_probability = 0.1\ndropout_as_nan = true\n"
    )
    r = run(duration_s=2.0, transport="zenoh", extra_args=("--mocap-config", str(cfg), "--seed", "3", *PATIENT))
    assert r["missed_deadlines"] == 0
    assert abs(r["final_altitude_m"] - 1.0) < 0.35


def test_lockstep_stops_waiting_for_a_client_on_another_clock(stub_inprocess, mav_client, mav):
    """GIVEN lockstep and a client streaming setpoints stamped time_boot_ms = 0 (its own clock, never
    answering) WHEN it keeps streaming THEN after 20 missed deadlines the loop stops waiting: simulated
    time runs on and the miss count stays at 20."""
    conn, port = mav_client()
    stub = stub_inprocess(port, "--lockstep", "--speed", "8")
    assert conn.wait_heartbeat(timeout=10) is not None
    v = stub.vehicle

    def stream_and_check():
        conn.mav.set_attitude_target_send(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.1)
        return v.consecutive_misses >= 20

    assert mav.wait_until(stream_and_check, 20)
    t0 = stub.sim.t_s
    assert mav.wait_until(lambda: stream_and_check() and stub.sim.t_s > t0 + 1.0, 20)
    assert v.missed_deadlines == 20
