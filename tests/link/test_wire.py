"""The byte layouts of offboard.wire: round trips, hand-built bytes, every malformed case."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
import zenoh.ext
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard import wire
from offboard.types import Pose
from offboard.wire import (
    PoseMessage,
    WireError,
    WireErrorKind,
    decode_pose,
    decode_pose_stamped,
    encode_pose,
    encode_pose_stamped,
)

# --- strategies ------------------------------------------------------------------

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
positions = st.tuples(finite, finite, finite)
uint32 = st.integers(min_value=0, max_value=2**32 - 1)


@st.composite
def unit_quaternions(draw):
    """Unit quaternions [w, x, y, z] with w >= 0 (the decoders' representative)."""
    q = np.array(draw(st.tuples(*[st.floats(min_value=-1.0, max_value=1.0)] * 4)))
    n = float(np.linalg.norm(q))
    if n < 1e-3:
        q, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    q = q / n
    if q[0] < 0:
        q = -q
    return tuple(float(v) for v in q)


frame_ids = st.text(
    alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=40
)


# --- binary layout: round trips --------------------------------------------------


@settings(max_examples=300)
@given(st.floats(min_value=-1e9, max_value=1e9), positions, unit_quaternions(), uint32, uint32)
def test_binary_round_trip_is_exact(t_s, p, q, seq, vhash):
    # GIVEN any finite pose WHEN encoded and decoded THEN every field comes back
    msg = PoseMessage(t_s, p, q, seq, vhash)
    buf = encode_pose(msg)
    assert len(buf) == wire.POSE_SIZE == 80
    out = decode_pose(buf)
    assert out.t_s == t_s and out.position_enu_m == p
    assert out.sequence == seq and out.vehicle_hash == vhash and out.frame_id == wire.FRAME_ENU_FLU
    np.testing.assert_allclose(out.attitude_q_enu_flu, q, atol=1e-15)


def test_binary_decoder_renormalizes_and_picks_w_non_negative():
    # GIVEN a quaternion slightly off unit length, with w < 0 (the antipode of a valid one)
    q = (-0.5 * 1.0004, 0.5 * 1.0004, -0.5 * 1.0004, 0.5 * 1.0004)
    buf = encode_pose(PoseMessage(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))
    buf = buf[:48] + struct.pack("<4d", *q)
    out = decode_pose(buf)
    assert math.isclose(math.fsum(v * v for v in out.attitude_q_enu_flu), 1.0, abs_tol=1e-15)
    np.testing.assert_allclose(out.attitude_q_enu_flu, (0.5, -0.5, 0.5, -0.5), atol=1e-15)


def test_binary_layout_matches_the_documented_offsets():
    # GIVEN a payload assembled field by field from the docstring's table
    t_s, p, q = 12.5, (1.0, -2.0, 3.25), (0.5, 0.5, -0.5, 0.5)
    by_hand = b"".join(
        [
            b"OBPS",  # 0 magic
            bytes([1]),  # 4 version
            bytes([0]),  # 5 flags
            (0).to_bytes(2, "little"),  # 6 frame id
            (0xDEADBEEF).to_bytes(4, "little"),  # 8 vehicle hash
            (41).to_bytes(4, "little"),  # 12 sequence
            struct.pack("<d", t_s),  # 16 t_s
            struct.pack("<3d", *p),  # 24 position
            struct.pack("<4d", *q),  # 48 quaternion w, x, y, z
        ]
    )
    assert len(by_hand) == 80
    # THEN the encoder writes exactly these bytes and the decoder reads them back
    assert encode_pose(PoseMessage(t_s, p, q, 41, 0xDEADBEEF)) == by_hand
    out = decode_pose(by_hand)
    assert (out.t_s, out.position_enu_m, out.attitude_q_enu_flu, out.sequence, out.vehicle_hash) == (
        t_s,
        p,
        q,
        41,
        0xDEADBEEF,
    )


def test_pose_conversion_both_ways():
    pose = Pose(3.0, np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    msg = PoseMessage.from_pose(pose, sequence=5, vehicle_hash=wire.vehicle_hash("cf1"))
    back = decode_pose(encode_pose(msg)).to_pose()
    assert back.t_s == 3.0
    np.testing.assert_array_equal(back.position_enu_m, pose.position_enu_m)
    np.testing.assert_array_equal(back.attitude_q_enu_flu, pose.attitude_q_enu_flu)


def test_vehicle_hash_is_crc32_and_never_zero():
    import zlib

    assert wire.vehicle_hash("cf1") == zlib.crc32(b"cf1")
    assert wire.vehicle_hash("cf1") != wire.vehicle_hash("cf2")
    assert all(wire.vehicle_hash(f"v{i}") != 0 for i in range(1000))


# --- binary layout: malformed ----------------------------------------------------

_GOOD = encode_pose(PoseMessage(1.0, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), 7, 9))


def _patched(offset: int, fmt: str, *values) -> bytes:
    b = bytearray(_GOOD)
    struct.pack_into(fmt, b, offset, *values)
    return bytes(b)


@pytest.mark.parametrize(
    ("payload", "kind", "words"),
    [
        (b"", WireErrorKind.SHORT_BUFFER, "0 bytes"),
        (_GOOD[:79], WireErrorKind.SHORT_BUFFER, "79 bytes, expected 80"),
        (_GOOD + b"\x00", WireErrorKind.TRAILING_BYTES, "1 extra"),
        (b"XXXX" + _GOOD[4:], WireErrorKind.BAD_MAGIC, "b'XXXX'"),
        (_patched(4, "<B", 2), WireErrorKind.BAD_VERSION, "version 2"),
        (_patched(6, "<H", 3), WireErrorKind.BAD_FRAME, "frame id 3"),
        (_patched(16, "<d", math.nan), WireErrorKind.NOT_FINITE, "t_s = nan"),
        (_patched(24, "<d", math.inf), WireErrorKind.NOT_FINITE, "position.x = inf"),
        (_patched(40, "<d", -math.inf), WireErrorKind.NOT_FINITE, "position.z = -inf"),
        (_patched(48, "<d", math.nan), WireErrorKind.NOT_FINITE, "q.w = nan"),
        (_patched(72, "<d", math.nan), WireErrorKind.NOT_FINITE, "q.z = nan"),
        (_patched(48, "<4d", 1.01, 0.0, 0.0, 0.0), WireErrorKind.NON_UNIT_QUATERNION, "norm 1.01"),
        (_patched(48, "<4d", 0.0, 0.0, 0.0, 0.0), WireErrorKind.NON_UNIT_QUATERNION, "norm 0"),
    ],
)
def test_binary_malformed_payloads_raise_wire_error_naming_the_problem(payload, kind, words):
    with pytest.raises(WireError) as e:
        decode_pose(payload)
    assert e.value.kind is kind
    assert words in str(e.value)


def test_binary_encoder_checks_unless_told_not_to():
    nan_pose = PoseMessage(1.0, (math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(WireError, match="position.x = nan"):
        encode_pose(nan_pose)
    with pytest.raises(WireError, match="non_unit_quaternion"):
        encode_pose(PoseMessage(1.0, (0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0)))
    with pytest.raises(WireError, match="sequence"):
        encode_pose(PoseMessage(1.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), sequence=2**32))
    # The simulator injects invalid samples on purpose; the decoder catches them.
    with pytest.raises(WireError) as e:
        decode_pose(encode_pose(nan_pose, check=False))
    assert e.value.kind is WireErrorKind.NOT_FINITE


# --- ROS 2 CDR PoseStamped: hand-built bytes -----------------------------------------


def _cdr_by_hand(sec, nanosec, frame_id: bytes, p, q_xyzw, endian="<"):
    """A PoseStamped built field by field following the XCDR1 alignment rules."""
    body = bytearray()
    body += struct.pack(endian + "i", sec)  # header.stamp.sec      @0
    body += struct.pack(endian + "I", nanosec)  # header.stamp.nanosec @4
    body += struct.pack(endian + "I", len(frame_id) + 1)  # string length incl. NUL @8
    body += frame_id + b"\x00"  # @12
    while len(body) % 8:  # float64 aligns to 8, counted from after the encapsulation header
        body += b"\x00"
    body += struct.pack(endian + "3d", *p)
    body += struct.pack(endian + "4d", *q_xyzw)
    header = b"\x00\x01\x00\x00" if endian == "<" else b"\x00\x00\x00\x00"
    return header + bytes(body)


def test_cdr_frame_id_map_needs_no_padding():
    # 12 bytes of stamp + length, then "map\0" ends at 16: the doubles follow directly.
    by_hand = _cdr_by_hand(1700, 250, b"map", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    assert len(by_hand) == 4 + 16 + 56
    assert by_hand[:4] == bytes([0x00, 0x01, 0x00, 0x00])
    assert by_hand[12:20] == struct.pack("<I", 4) + b"map\x00"
    # (float seconds resolve 1 ns only below ~2**23 s; at Unix-epoch times they resolve ~0.2 us)
    assert encode_pose_stamped(1700 + 250e-9, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), "map") == by_hand
    out = decode_pose_stamped(by_hand)
    assert (out.stamp_sec, out.stamp_nanosec, out.frame_id) == (1700, 250, "map")
    assert out.position_enu_m == (1.0, 2.0, 3.0)
    assert out.attitude_q_enu_flu == (1.0, 0.0, 0.0, 0.0)  # scalar first on our side


def test_cdr_frame_id_world_is_padded_to_eight():
    # "world\0" is 6 bytes: 12 + 6 = 18, padded to 24 before the first double.
    q_xyzw = (0.5, -0.5, 0.5, 0.5)
    by_hand = _cdr_by_hand(5, 999_999_999, b"world", (-1.0, 0.5, 2.0), q_xyzw)
    assert len(by_hand) == 4 + 24 + 56
    assert by_hand[4 + 18 : 4 + 24] == b"\x00" * 6
    out = decode_pose_stamped(by_hand)
    assert out.frame_id == "world" and out.stamp_nanosec == 999_999_999
    assert out.attitude_q_enu_flu == (0.5, 0.5, -0.5, 0.5)  # (w, x, y, z) from (x, y, z, w)
    assert math.isclose(out.t_s, 5.999999999, abs_tol=1e-12)
    assert encode_pose_stamped(out.t_s, out.position_enu_m, out.attitude_q_enu_flu, "world") == by_hand


def test_cdr_empty_frame_id_and_big_endian():
    by_hand = _cdr_by_hand(-3, 1, b"", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), endian=">")
    assert len(by_hand) == 4 + 16 + 56  # 12 + 1 = 13, padded to 16
    out = decode_pose_stamped(by_hand)
    assert (out.stamp_sec, out.stamp_nanosec, out.frame_id) == (-3, 1, "")
    assert encode_pose_stamped(-3 + 1e-9, (0.0, 0.0, 0.0), (1, 0, 0, 0), "", little_endian=False) == by_hand


@settings(max_examples=300)
@given(
    st.floats(min_value=-1e8, max_value=1e8),
    positions,
    unit_quaternions(),
    frame_ids,
    st.booleans(),
)
def test_cdr_round_trip(t_s, p, q, frame_id, little_endian):
    buf = encode_pose_stamped(t_s, p, q, frame_id, little_endian=little_endian)
    assert (len(buf) - 4) % 8 == 0
    out = decode_pose_stamped(buf)
    assert out.frame_id == frame_id and out.position_enu_m == p
    assert 0 <= out.stamp_nanosec < 10**9
    assert abs(out.t_s - t_s) <= 0.5e-9 + 2 * math.ulp(t_s)  # 1 ns rounding + float spacing
    np.testing.assert_allclose(out.attitude_q_enu_flu, q, atol=1e-15)


def test_stamp_from_time_splits_negative_times_with_positive_nanoseconds():
    assert wire.stamp_from_time(-0.5) == (-1, 500_000_000)
    assert wire.stamp_from_time(1.9999999999) == (2, 0)  # rounds to the nearest ns, carries
    with pytest.raises(WireError, match="not_finite"):
        wire.stamp_from_time(math.nan)
    with pytest.raises(WireError, match="int32"):
        wire.stamp_from_time(3e9)


# --- ROS 2 CDR PoseStamped: malformed ----------------------------------------------

_CDR_GOOD = _cdr_by_hand(1, 2, b"map", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))


def _cdr_patched(offset: int, fmt: str, *values) -> bytes:
    b = bytearray(_CDR_GOOD)
    struct.pack_into(fmt, b, offset, *values)
    return bytes(b)


@pytest.mark.parametrize(
    ("payload", "kind", "words"),
    [
        (b"", WireErrorKind.SHORT_BUFFER, "0 bytes"),
        (_CDR_GOOD[:10], WireErrorKind.SHORT_BUFFER, "10 bytes"),
        (_CDR_GOOD[:-1], WireErrorKind.SHORT_BUFFER, "needs 76"),
        (_CDR_GOOD + b"\x00" * 8, WireErrorKind.TRAILING_BYTES, "8 bytes after the pose"),
        (b"\x00\x07\x00\x00" + _CDR_GOOD[4:], WireErrorKind.BAD_ENCAPSULATION, "CDR2_LE"),
        (b"\x12\x34\x00\x00" + _CDR_GOOD[4:], WireErrorKind.BAD_ENCAPSULATION, "0x1234"),
        (_cdr_patched(12, "<I", 0), WireErrorKind.BAD_STRING, "length 0"),
        (_cdr_patched(12, "<I", 100000), WireErrorKind.BAD_STRING, "length 100000"),
        (_cdr_patched(12, "<I", 40), WireErrorKind.SHORT_BUFFER, "frame_id length 40"),
        (_cdr_patched(19, "<B", ord("x")), WireErrorKind.BAD_STRING, "not NUL-terminated"),
        (_cdr_patched(16, "<B", 0xFF), WireErrorKind.BAD_STRING, "not UTF-8"),
        (_cdr_patched(8, "<I", 10**9), WireErrorKind.BAD_STAMP, "nanosec = 1000000000"),
        (_cdr_patched(20, "<d", math.nan), WireErrorKind.NOT_FINITE, "position.x = nan"),
        (_cdr_patched(68, "<d", math.inf), WireErrorKind.NOT_FINITE, "q.w = inf"),
        (_cdr_patched(44, "<4d", 0.0, 0.0, 0.0, 0.9), WireErrorKind.NON_UNIT_QUATERNION, "norm 0.9"),
    ],
)
def test_cdr_malformed_payloads_raise_wire_error_naming_the_problem(payload, kind, words):
    with pytest.raises(WireError) as e:
        decode_pose_stamped(payload)
    assert e.value.kind is kind
    assert words in str(e.value)


def test_cdr_tolerates_up_to_seven_padding_bytes():
    assert decode_pose_stamped(_CDR_GOOD + b"\x00" * 4).frame_id == "map"


def test_cdr_encoder_refuses_bad_input():
    with pytest.raises(WireError, match="NUL"):
        encode_pose_stamped(0.0, (0, 0, 0), (1, 0, 0, 0), "a\x00b")
    with pytest.raises(WireError, match="position.y = nan"):
        encode_pose_stamped(0.0, (0, math.nan, 0), (1, 0, 0, 0))
    with pytest.raises(WireError, match="non_unit"):
        encode_pose_stamped(0.0, (0, 0, 0), (0, 0, 0, 0))
    # unchecked (fault injection) goes out and is caught on decode
    bad = encode_pose_stamped(math.nan, (0, math.nan, 0), (1, 0, 0, 0), check=False)
    with pytest.raises(WireError) as e:
        decode_pose_stamped(bad)
    assert e.value.kind is WireErrorKind.NOT_FINITE


# --- rmw_zenoh attachment ------------------------------------------------------------


def test_rmw_zenoh_attachment_matches_zenoh_ext_serialization():
    # rmw_zenoh serializes (int64, int64, std::array<uint8_t, 16>) with zenoh-ext.
    gid = bytes(range(16))
    ours = wire.encode_rmw_zenoh_attachment(42, 1_700_000_000_123_456_789, gid)
    reference = zenoh.ext.z_serialize((zenoh.ext.Int64(42), zenoh.ext.Int64(1_700_000_000_123_456_789), gid))
    assert ours == reference.to_bytes()
    assert len(ours) == 33
    assert wire.decode_rmw_zenoh_attachment(ours) == (42, 1_700_000_000_123_456_789, gid)
    with pytest.raises(WireError, match="gid"):
        wire.encode_rmw_zenoh_attachment(1, 2, b"short")
    with pytest.raises(WireError, match="32 bytes"):
        wire.decode_rmw_zenoh_attachment(ours[:32])
