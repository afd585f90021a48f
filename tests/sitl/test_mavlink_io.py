"""The hand decoder of SET_ATTITUDE_TARGET (sitl_stub.mavlink_io) against pymavlink, the reference.

pymavlink packs every frame here and parses it too; the hand decoder must give the same fields,
drop what pymavlink drops (a bad CRC) and leave everything it does not handle (signed frames,
other messages, MAVLink 1, several frames in a datagram) to pymavlink.
"""

from __future__ import annotations

import os
import socket
import struct
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sitl_stub.mavlink_io import (  # noqa: E402
    AttitudeTargetFrame,
    UdpLink,
    decode_attitude_target,
    decode_set_attitude_target_frame,
)

FIELDS = ("time_boot_ms", "target_system", "target_component", "type_mask", "body_roll_rate", "body_pitch_rate",
          "body_yaw_rate", "thrust")  # fmt: skip
KEY = bytes(range(32))


def f32_bits(x: float) -> bytes:
    return struct.pack("<f", x)


def random_frame(rng: np.random.Generator) -> tuple[bytes, dict]:
    """A SET_ATTITUDE_TARGET packed by pymavlink with random header and fields (zeros, NaN, inf
    included, so MAVLink 2's trailing-zero truncation and odd floats occur)."""
    sender = mavlink2.MAVLink(None, srcSystem=int(rng.integers(1, 256)), srcComponent=int(rng.integers(0, 256)))
    sender.seq = int(rng.integers(0, 256))

    def value() -> float:
        kind = rng.integers(0, 8)
        if kind == 0:
            return 0.0
        if kind == 1:
            return float(rng.choice([np.nan, np.inf, -np.inf, -0.0]))
        return float(rng.normal() * 10.0 ** rng.integers(-3, 4))

    zero_tail = rng.random() < 0.3  # target and mask zero: the payload gets truncated
    fields = {
        "time_boot_ms": int(rng.integers(0, 2**32)),
        "target_system": 0 if zero_tail else int(rng.integers(0, 256)),
        "target_component": 0 if zero_tail else int(rng.integers(0, 256)),
        "type_mask": 0 if zero_tail else int(rng.integers(0, 256)),
        "q": [value() for _ in range(4)],
        "body_roll_rate": value(),
        "body_pitch_rate": value(),
        "body_yaw_rate": value(),
        "thrust": 0.0 if zero_tail and rng.random() < 0.5 else value(),
    }
    msg = sender.set_attitude_target_encode(**fields)
    return msg.pack(sender), fields


def parse_with_pymavlink(frame: bytes):
    rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx.robust_parsing = True
    return rx.parse_buffer(frame) or []


def test_hand_decoder_agrees_with_pymavlink_on_random_frames():
    """GIVEN 3000 random SET_ATTITUDE_TARGET frames packed by pymavlink (truncated payloads, NaN, inf, -0)
    WHEN decoded by hand and by pymavlink
    THEN every field, the sequence number and the sender agree bit for bit, and so do the setpoints."""
    rng = np.random.default_rng(11)
    truncated = 0
    for _ in range(3000):
        frame, _ = random_frame(rng)
        truncated += len(frame) < 12 + mavlink2.MAVLink_set_attitude_target_message.unpacker.size
        (ref,) = parse_with_pymavlink(frame)
        assert ref.get_type() == "SET_ATTITUDE_TARGET"
        f = decode_set_attitude_target_frame(frame)
        assert isinstance(f, AttitudeTargetFrame)
        assert f.get_type() == ref.get_type() and f.get_msgId() == ref.get_msgId()
        assert (f.get_seq(), f.get_srcSystem(), f.get_srcComponent()) == (
            ref.get_seq(), ref.get_srcSystem(), ref.get_srcComponent(),
        )  # fmt: skip
        for name in FIELDS:
            a, b = getattr(f, name), getattr(ref, name)
            assert (f32_bits(a) == f32_bits(b)) if isinstance(b, float) else a == b, name
        assert [f32_bits(x) for x in f.q] == [f32_bits(x) for x in ref.q]
        assert f.thrust_body == getattr(ref, "thrust_body", None)
        sa, sb = decode_attitude_target(f), decode_attitude_target(ref)
        assert struct.pack("<II9d", sa.time_boot_ms, sa.type_mask, *sa.q_ned_frd, *sa.body_rate_frd_rad_s,
                           sa.thrust_normalized, 0.0) == struct.pack(
            "<II9d", sb.time_boot_ms, sb.type_mask, *sb.q_ned_frd, *sb.body_rate_frd_rad_s, sb.thrust_normalized, 0.0
        )  # fmt: skip
    assert truncated > 300  # the zero-tail case was exercised


def test_hand_decoder_ignores_payload_bytes_beyond_the_dialect_as_pymavlink():
    """GIVEN a frame whose payload carries 12 more bytes (the thrust_body extension of newer dialects)
    WHEN decoded by hand and by pymavlink
    THEN both read the same fields."""
    rng = np.random.default_rng(5)
    frame, _ = random_frame(rng)
    size = mavlink2.MAVLink_set_attitude_target_message.unpacker.size
    payload = frame[10:-2].ljust(size, b"\x00") + struct.pack("<3f", 0.1, 0.2, -0.4)
    body = bytes([len(payload)]) + frame[2:10] + payload
    crc = mavlink2.x25crc(body + bytes([49])).crc
    long_frame = b"\xfd" + body + struct.pack("<H", crc)
    (ref,) = parse_with_pymavlink(long_frame)
    f = decode_set_attitude_target_frame(long_frame)
    assert isinstance(f, AttitudeTargetFrame)
    assert [f32_bits(getattr(f, n)) if isinstance(getattr(ref, n), float) else getattr(f, n) for n in FIELDS] == [
        f32_bits(getattr(ref, n)) if isinstance(getattr(ref, n), float) else getattr(ref, n) for n in FIELDS
    ]


def test_hand_decoder_rejects_a_bad_crc_like_pymavlink():
    """GIVEN valid frames with one payload or CRC byte changed
    WHEN decoded
    THEN the hand decoder reports a bad frame (False) wherever pymavlink reports bad data."""
    rng = np.random.default_rng(2)
    for _ in range(300):
        frame, _ = random_frame(rng)
        i = int(rng.integers(10, len(frame)))  # payload or CRC
        bad = bytearray(frame)
        bad[i] ^= 1 << int(rng.integers(0, 8))
        bad = bytes(bad)
        assert decode_set_attitude_target_frame(bad) is False
        assert [m.get_type() for m in parse_with_pymavlink(bad)] == ["BAD_DATA"]


def test_hand_decoder_leaves_other_frames_to_pymavlink():
    """GIVEN a signed SET_ATTITUDE_TARGET, another message, a MAVLink 1 frame, two frames in one
    datagram and a cut frame
    WHEN offered to the hand decoder
    THEN it declines each (None), so pymavlink parses them."""
    signer = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    signer.signing.secret_key = KEY
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = 1
    sp = signer.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
    signed = sp.pack(signer)
    plain = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    unsigned = plain.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(plain)
    heartbeat = plain.heartbeat_encode(6, 8, 0, 0, 0).pack(plain)
    v1 = plain.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(
        plain, force_mavlink1=True
    )
    for data in (signed, heartbeat, v1, unsigned + unsigned, unsigned[:-3], unsigned + b"\x00"):
        assert decode_set_attitude_target_frame(data) is None
    assert decode_set_attitude_target_frame(unsigned) is not None


def udp_pair(signing_key: bytes | None = None):
    link = UdpLink("onboard", 0, 9, signing_key=signing_key)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return link, tx, ("127.0.0.1", link.local_port)


def receive_all(link: UdpLink, expected: int, timeout_s: float = 2.0) -> list:
    out: list = []
    deadline = time.monotonic() + timeout_s
    while len(out) < expected and time.monotonic() < deadline:
        out += link.receive()
        time.sleep(0.001)
    return out


def test_unsigned_link_decodes_setpoints_by_hand_and_the_rest_with_pymavlink():
    """GIVEN an unsigned link receiving a setpoint, a heartbeat, two setpoints in one datagram, a setpoint
    with a bad CRC and a frame split over two datagrams
    WHEN it reads them
    THEN the lone setpoint comes from the hand decoder, the others from pymavlink, in order; the bad one
    is dropped."""
    link, tx, addr = udp_pair()
    try:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

        def sp(ms: int) -> bytes:
            return mav.set_attitude_target_encode(ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(mav)

        bad = bytearray(sp(99))
        bad[-1] ^= 0xFF
        split = sp(5)
        for data in (sp(1), mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav), sp(2) + sp(3), bytes(bad),
                     split[:7], split[7:], sp(6)):  # fmt: skip
            tx.sendto(data, addr)
        got = receive_all(link, 7)
        assert [m.get_type() for m in got] == ["SET_ATTITUDE_TARGET", "HEARTBEAT"] + ["SET_ATTITUDE_TARGET"] * 4
        assert [m.time_boot_ms for m in got if m.get_type() == "SET_ATTITUDE_TARGET"] == [1, 2, 3, 5, 6]
        assert isinstance(got[0], AttitudeTargetFrame) and not isinstance(got[2], AttitudeTargetFrame)
        assert isinstance(got[-1], AttitudeTargetFrame)  # after the split frame was completed
    finally:
        tx.close()
        link.close()


def test_signed_link_checks_setpoint_signatures_with_pymavlink():
    """GIVEN a signing link
    WHEN it receives an unsigned, a wrongly signed and a correctly signed setpoint
    THEN only the correctly signed one is accepted, and it was checked by pymavlink (not the hand decoder)."""
    link, tx, addr = udp_pair(KEY)
    try:
        def signed(key: bytes, ms: int) -> bytes:
            m = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
            m.signing.secret_key = key
            m.signing.sign_outgoing = True
            m.signing.timestamp = link.mav.signing.timestamp + 10 * ms  # rising: pymavlink rejects a repeat
            return m.set_attitude_target_encode(ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(m)

        plain = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        tx.sendto(plain.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(plain), addr)
        tx.sendto(signed(bytes(32), 2), addr)
        tx.sendto(signed(KEY, 3), addr)
        got = receive_all(link, 1)
        time.sleep(0.05)
        got += link.receive()
        assert [m.time_boot_ms for m in got] == [3]
        assert not isinstance(got[0], AttitudeTargetFrame) and got[0]._signed
        assert link.rejected_count == 2
    finally:
        tx.close()
        link.close()


@pytest.mark.parametrize("mask", [7, 128, 3])
def test_setpoint_decoded_by_hand_gives_the_same_autopilot_demand(mask):
    """GIVEN one setpoint decoded by hand and by pymavlink
    WHEN each is handed to a fresh autopilot in OFFBOARD
    THEN the demands are equal."""
    from offboard.config import load_vehicle
    from offboard.control.thrust import ThrustModel
    from sitl_stub.autopilot import Autopilot, AutopilotParams, CommandLong

    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    frame = mav.set_attitude_target_encode(20, 1, 1, mask, q.tolist(), 0.3, -0.2, 0.5, 0.6).pack(mav)
    demands = []
    for msg in (decode_set_attitude_target_frame(frame), parse_with_pymavlink(frame)[0]):
        tm = ThrustModel.from_config(load_vehicle("hummingbird"))
        ap = Autopilot(AutopilotParams(), tm.normalized_to_newtons)
        for t in (0.0, 0.01):
            ap.handle_attitude_target(t, decode_attitude_target(msg))
            ap.update(t, np.zeros(3), np.zeros(3), 0.0, True)
        ap.handle_command(0.02, CommandLong(400, (1, 0, 0, 0, 0, 0, 0)))
        ap.handle_command(0.02, CommandLong(176, (1, 6, 0, 0, 0, 0, 0)))
        d = ap.update(0.03, np.zeros(3), np.zeros(3), 0.0, True)
        demands.append(d)
    a, b = demands
    assert type(a) is type(b) and type(a).__name__ in ("AttitudeDemand", "RateDemand")
    for name in a.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_telemetry_frames_are_offboard_frames_conversions():
    """GIVEN random vehicle states (ENU/FLU)
    WHEN ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY and ATTITUDE_TARGET are encoded (on floats)
    THEN their NED/FRD fields are offboard.frames' conversions of the state (float32 on the wire)."""
    from dataclasses import replace

    from offboard import frames
    from sitl_stub.mavlink_io import TelemetrySnapshot, encode_telemetry

    rng = np.random.default_rng(8)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    base = TelemetrySnapshot(
        t_s=1.0, position_enu_m=np.zeros(3), velocity_enu_m_s=np.zeros(3), attitude_q_enu_flu=np.array([1.0, 0, 0, 0]),
        omega_flu_rad_s=np.zeros(3), home_enu_m=np.zeros(3), custom_mode=0, base_mode=0, system_status=3,
        landed_state=1, vision_ok=False, vision_seen=False, prearm_ok=True, battery_voltage_v=12.0,
        battery_current_a=1.0, battery_remaining=0.9, target_q_enu_flu=np.array([1.0, 0, 0, 0]),
        target_body_rate_flu_rad_s=np.zeros(3), target_thrust_normalized=0.5, target_type_mask=7,
        origin_lat_deg=47.0, origin_lon_deg=8.0, origin_alt_m=400.0,
    )  # fmt: skip
    for _ in range(200):
        q, qt = rng.normal(size=4), rng.normal(size=4)
        s = replace(base, position_enu_m=rng.uniform(-5, 5, 3), velocity_enu_m_s=rng.uniform(-3, 3, 3),
                    attitude_q_enu_flu=q / np.linalg.norm(q), omega_flu_rad_s=rng.uniform(-2, 2, 3),
                    target_q_enu_flu=qt / np.linalg.norm(qt), target_body_rate_flu_rad_s=rng.uniform(-2, 2, 3))  # fmt: skip
        got = {}
        for name in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE_TARGET"):
            (m,) = rx.parse_buffer(encode_telemetry(mav, name, s).pack(mav))
            got[name] = m
        tol = dict(rtol=0, atol=2e-6 * 5)  # float32 on the wire
        q_ned = frames.quat_enu_flu_to_ned_frd(s.attitude_q_enu_flu)
        w_frd = frames.flu_to_frd(s.omega_flu_rad_s)
        aq = got["ATTITUDE_QUATERNION"]
        np.testing.assert_allclose([aq.q1, aq.q2, aq.q3, aq.q4], q_ned, **tol)
        np.testing.assert_allclose([aq.rollspeed, aq.pitchspeed, aq.yawspeed], w_frd, **tol)
        lp = got["LOCAL_POSITION_NED"]
        np.testing.assert_allclose([lp.x, lp.y, lp.z], frames.enu_to_ned(s.position_enu_m), **tol)
        np.testing.assert_allclose([lp.vx, lp.vy, lp.vz], frames.enu_to_ned(s.velocity_enu_m_s), **tol)
        od = got["ODOMETRY"]
        R = frames.quat_to_rotmat(s.attitude_q_enu_flu)
        np.testing.assert_allclose([od.x, od.y, od.z], frames.enu_to_ned(s.position_enu_m), **tol)
        np.testing.assert_allclose(od.q, q_ned, **tol)
        np.testing.assert_allclose([od.vx, od.vy, od.vz], frames.flu_to_frd(R.T @ s.velocity_enu_m_s), **tol)
        np.testing.assert_allclose([od.rollspeed, od.pitchspeed, od.yawspeed], w_frd, **tol)
        at = got["ATTITUDE_TARGET"]
        np.testing.assert_allclose(at.q, frames.quat_enu_flu_to_ned_frd(s.target_q_enu_flu), **tol)
        np.testing.assert_allclose([at.body_roll_rate, at.body_pitch_rate, at.body_yaw_rate],
                                   frames.flu_to_frd(s.target_body_rate_flu_rad_s), **tol)  # fmt: skip


def test_bench_client_packer_frames_are_pymavlinks():
    """GIVEN the lean bench client's SetpointPacker and pymavlink on the same connection state
    WHEN both pack random setpoints (the packer sharing the sequence counter)
    THEN the frames are byte for byte pymavlink's, and the sequence number advances as pymavlink's."""
    from sitl_stub.bench_sim import SetpointPacker

    rng = np.random.default_rng(6)
    mine = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    ref = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    packer = SetpointPacker(mine)
    for i in range(600):
        _, f = random_frame(rng)
        args = (f["time_boot_ms"], f["target_system"], f["target_component"], f["type_mask"], f["q"],
                f["body_roll_rate"], f["body_pitch_rate"], f["body_yaw_rate"], f["thrust"])  # fmt: skip
        expected = ref.set_attitude_target_encode(*args).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert packer.pack(*args) == expected, i
        assert mine.seq == ref.seq
    signed = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    signed.signing.secret_key, signed.signing.sign_outgoing = KEY, True
    with pytest.raises(ValueError):
        SetpointPacker(signed)


def random_snapshot(rng):
    from sitl_stub.mavlink_io import TelemetrySnapshot

    q, qt = rng.normal(size=4), rng.normal(size=4)
    return TelemetrySnapshot(
        t_s=float(rng.uniform(0, 5000)), position_enu_m=rng.uniform(-5, 5, 3), velocity_enu_m_s=rng.uniform(-3, 3, 3),
        attitude_q_enu_flu=q / np.linalg.norm(q), omega_flu_rad_s=rng.uniform(-2, 2, 3), home_enu_m=np.zeros(3),
        custom_mode=0, base_mode=0, system_status=3, landed_state=1, vision_ok=False, vision_seen=False,
        prearm_ok=True, battery_voltage_v=12.0, battery_current_a=1.0, battery_remaining=0.9,
        target_q_enu_flu=qt / np.linalg.norm(qt), target_body_rate_flu_rad_s=rng.uniform(-2, 2, 3) * (rng.random() < 0.8),
        target_thrust_normalized=float(rng.uniform(0, 1)) * (rng.random() < 0.8), target_type_mask=int(rng.choice([0, 7, 128])),
        origin_lat_deg=47.0, origin_lon_deg=8.0, origin_alt_m=400.0,
    )  # fmt: skip


def test_fast_telemetry_frames_are_pymavlinks_and_sequence_numbers_advance():
    """GIVEN random snapshots and an unsigned link
    WHEN the four frequent telemetry messages are framed from their payloads (the simulator's path)
    THEN each frame is byte for byte pymavlink's packing of encode_telemetry's message with the same
    sequence number, and the link's sequence number advances by one per message, wrapping at 256, on
    both paths (PX4 numbers its messages; the stub sent all with 0 before)."""
    from sitl_stub.mavlink_io import encode_telemetry, telemetry_payload

    rng = np.random.default_rng(13)
    link = UdpLink("onboard", 0, 9)
    sent: list[bytes] = []
    link.write = sent.append  # the frames, not the socket
    ref = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for i in range(300):
            s = random_snapshot(rng)
            for name in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE_TARGET"):
                ref.seq = link.mav.seq
                expected = encode_telemetry(ref, name, s).pack(ref)
                assert link.send_payload(*telemetry_payload(name, s))
                assert sent[-1] == expected, (i, name)
            seq = link.mav.seq
            link.send(link.mav.heartbeat_encode(6, 12, 0, 0, 0))  # the pymavlink path advances it too
            assert link.mav.seq == (seq + 1) % 256 and sent[-1][4] == seq
        assert [f[4] for f in sent[:300]] == [k % 256 for k in range(300)]
    finally:
        link.close()


def test_fast_telemetry_declines_a_signing_link():
    """GIVEN a signing link WHEN a telemetry payload is offered THEN nothing is sent (the caller signs
    through pymavlink)."""
    from sitl_stub.mavlink_io import telemetry_payload

    link = UdpLink("onboard", 0, 9, signing_key=KEY)
    sent: list[bytes] = []
    link.write = sent.append
    try:
        assert not link.send_payload(*telemetry_payload("LOCAL_POSITION_NED", random_snapshot(np.random.default_rng(1))))
        assert sent == [] and link.mav.seq == 0
    finally:
        link.close()
