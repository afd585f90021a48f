"""Byte layouts of the mocap pose on the wire: the project's own layout and ROS 2 CDR.

Pure code: no I/O, no clock, no Zenoh. Both the app (:mod:`offboard.link.mocap`)
and the simulator (:mod:`sitl_stub.mocap`) use it, so it is a contract and a
change here is a change of the wire format.

Frames and units are those of :mod:`offboard.frames`: world ENU, body FLU,
quaternion ``[w, x, y, z]`` rotating body -> world, SI units. ROS 2 uses the same
frames (REP 103: ENU world, FLU body) but stores quaternions scalar-last
``(x, y, z, w)``; the conversion happens here and nowhere else.

The project's binary pose layout (version 1)
--------------------------------------------

Fixed size, 80 bytes, little-endian, no padding (``struct`` format
``<4sBBHIId3d4d``). Every 8-byte float starts at a multiple of 8, so a C reader
may overlay a packed struct.

======  =====  ========  =============================================================
offset  size   type      field
======  =====  ========  =============================================================
0       4      char[4]   magic ``b"OBPS"`` (OffBoard Pose Sample)
4       1      uint8     version, ``1``
5       1      uint8     flags, reserved, ``0`` (decoders ignore it)
6       2      uint16    frame id: ``0`` = position in world ENU, attitude FLU -> ENU
                         (the only frame defined; other values are rejected)
8       4      uint32    vehicle hash: CRC-32 (zlib) of the UTF-8 vehicle name,
                         ``0`` = not given (see :func:`vehicle_hash`)
12      4      uint32    sequence number, +1 per capture, wraps at 2**32
16      8      float64   capture time ``t_s``, s, on the mocap system's clock
24      24     float64   position ``x, y, z``, world ENU, m
48      32     float64   attitude quaternion ``w, x, y, z``, FLU body -> ENU world
======  =====  ========  =============================================================

ROS 2 ``geometry_msgs/msg/PoseStamped`` in CDR
----------------------------------------------

As rmw_zenoh and zenoh-bridge-ros2dds carry it: a 4-byte encapsulation header
(``00 01 00 00`` = CDR little-endian, ``00 00 00 00`` = CDR big-endian; XCDR1, which
ROS 2 uses by default) followed by the plain CDR body, whose alignment is counted
from the first byte after the header:

======  ==========  ===========================================================
offset  type        field (offsets after the 4-byte header)
======  ==========  ===========================================================
0       int32       header.stamp.sec
4       uint32      header.stamp.nanosec (< 10**9)
8       uint32      header.frame_id length n, including the terminating NUL
12      char[n]     header.frame_id, UTF-8, NUL-terminated
..      pad         0-7 zero bytes up to the next multiple of 8
a       float64 x3  pose.position x, y, z (m)
a+24    float64 x4  pose.orientation x, y, z, w (scalar last)
======  ==========  ===========================================================

rmw_zenoh also requires a Zenoh *attachment* on every message (it drops samples
without one); its layout is in :func:`encode_rmw_zenoh_attachment`.

Errors
------

Every decoder raises :class:`WireError` whose :attr:`WireError.kind` says what is
wrong (:class:`WireErrorKind`) and whose message names the field and value.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from typing import NamedTuple

import numpy as np

from offboard.types import Pose

__all__ = [
    "WireError",
    "WireErrorKind",
    "PoseMessage",
    "PoseStampedMessage",
    "MAGIC",
    "VERSION",
    "POSE_SIZE",
    "FRAME_ENU_FLU",
    "QUATERNION_NORM_TOLERANCE",
    "CDR_LE",
    "CDR_BE",
    "ROS2_POSE_STAMPED_TYPE",
    "ROS2_POSE_STAMPED_DDS_TYPE",
    "ROS2_POSE_STAMPED_TYPE_HASH",
    "RMW_GID_SIZE",
    "vehicle_hash",
    "encode_pose",
    "decode_pose",
    "peek_sequence",
    "encode_pose_stamped",
    "decode_pose_stamped",
    "stamp_from_time",
    "time_from_stamp",
    "encode_rmw_zenoh_attachment",
    "decode_rmw_zenoh_attachment",
]

MAGIC = b"OBPS"
VERSION = 1
FRAME_ENU_FLU = 0
#: Largest accepted | |q| - 1 | of a received quaternion; it is renormalized after the check.
#: Loose enough for float32 producers (|q| error ~1e-7) and hand-typed test data.
QUATERNION_NORM_TOLERANCE = 1e-3

_POSE = struct.Struct("<4sBBHIId3d4d")
POSE_SIZE = _POSE.size  # 80
assert POSE_SIZE == 80

#: Encapsulation identifiers (first two bytes of a serialized payload, big-endian).
CDR_BE = 0x0000
CDR_LE = 0x0001
_ENCAPSULATION_NAMES = {
    0x0000: "CDR_BE",
    0x0001: "CDR_LE",
    0x0002: "PL_CDR_BE",
    0x0003: "PL_CDR_LE",
    0x0006: "CDR2_BE",
    0x0007: "CDR2_LE",
    0x0008: "D_CDR2_BE",
    0x0009: "D_CDR2_LE",
    0x000A: "PL_CDR2_BE",
    0x000B: "PL_CDR2_LE",
}

ROS2_POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
#: The DDS type name, as it appears in rmw_zenoh key expressions.
ROS2_POSE_STAMPED_DDS_TYPE = "geometry_msgs::msg::dds_::PoseStamped_"
#: REP 2011 type hash of geometry_msgs/msg/PoseStamped (Iron and later; Humble has none).
ROS2_POSE_STAMPED_TYPE_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"

_ENCAPSULATION = struct.Struct(">HH")
_STAMP_LE = struct.Struct("<iII")
_STAMP_BE = struct.Struct(">iII")
_POSE7_LE = struct.Struct("<7d")
_POSE7_BE = struct.Struct(">7d")
_CDR_HEADER = 4
#: Longest frame_id accepted from the wire, bytes including NUL (ROS sets no bound; a
#: mocap frame name is a few characters, so anything longer is a corrupt length).
MAX_FRAME_ID_BYTES = 256
_MAX_UINT32 = 0xFFFFFFFF

#: rmw_zenoh's attachment: sequence number (int64), source timestamp (int64, ns),
#: then the 16-byte publisher GID as a zenoh-ext sequence (LEB128 length 16 = 0x10).
RMW_GID_SIZE = 16
_RMW_ATTACHMENT = struct.Struct("<qqB16s")


class WireErrorKind(enum.Enum):
    """What is wrong with a payload (the reason a mocap input counts it under)."""

    SHORT_BUFFER = "short_buffer"
    TRAILING_BYTES = "trailing_bytes"
    BAD_MAGIC = "bad_magic"
    BAD_VERSION = "bad_version"
    BAD_FRAME = "bad_frame"
    BAD_ENCAPSULATION = "bad_encapsulation"
    BAD_STRING = "bad_string"
    BAD_STAMP = "bad_stamp"
    NOT_FINITE = "not_finite"
    NON_UNIT_QUATERNION = "non_unit_quaternion"
    OUT_OF_RANGE = "out_of_range"


class WireError(ValueError):
    """A payload cannot be encoded or decoded; :attr:`kind` says why, the message says where."""

    def __init__(self, kind: WireErrorKind, message: str) -> None:
        super().__init__(f"{kind.value}: {message}")
        self.kind = kind


class PoseMessage(NamedTuple):
    """One mocap pose as carried by the project's binary layout.

    A NamedTuple of plain floats (not numpy) because it is built once per received
    pose on the hot path; :meth:`to_pose` makes the app's :class:`~offboard.types.Pose`.

    Attributes:
        t_s: capture time, s, on the mocap system's clock.
        position_enu_m: (x, y, z), world ENU, m.
        attitude_q_enu_flu: (w, x, y, z), unit quaternion, FLU body -> ENU world.
        sequence: capture counter, uint32, wraps at 2**32.
        vehicle_hash: :func:`vehicle_hash` of the vehicle name, 0 if not given.
        frame_id: :data:`FRAME_ENU_FLU` (the only frame defined).
    """

    t_s: float
    position_enu_m: tuple[float, float, float]
    attitude_q_enu_flu: tuple[float, float, float, float]
    sequence: int = 0
    vehicle_hash: int = 0
    frame_id: int = FRAME_ENU_FLU

    def to_pose(self) -> Pose:
        """The same pose as the app's :class:`~offboard.types.Pose` (numpy arrays)."""
        return Pose(self.t_s, np.array(self.position_enu_m), np.array(self.attitude_q_enu_flu))

    @staticmethod
    def from_pose(pose: Pose, sequence: int = 0, vehicle_hash: int = 0) -> "PoseMessage":
        """A message carrying ``pose`` (ENU, FLU -> ENU [w, x, y, z])."""
        p = pose.position_enu_m
        q = pose.attitude_q_enu_flu
        return PoseMessage(
            float(pose.t_s),
            (float(p[0]), float(p[1]), float(p[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            sequence,
            vehicle_hash,
        )


class PoseStampedMessage(NamedTuple):
    """A ``geometry_msgs/msg/PoseStamped``, with the quaternion reordered to ours.

    Attributes:
        t_s: ``header.stamp`` as seconds (sec + nanosec 1e-9), s.
        position_enu_m: ``pose.position`` (x, y, z), m; ENU by REP 103.
        attitude_q_enu_flu: ``pose.orientation`` as (w, x, y, z), FLU -> ENU by REP 103
            (the wire order is x, y, z, w).
        frame_id: ``header.frame_id``, e.g. ``"map"`` or ``"world"``.
        stamp_sec: ``header.stamp.sec`` as on the wire, int32.
        stamp_nanosec: ``header.stamp.nanosec`` as on the wire, uint32 < 10**9.
    """

    t_s: float
    position_enu_m: tuple[float, float, float]
    attitude_q_enu_flu: tuple[float, float, float, float]
    frame_id: str
    stamp_sec: int
    stamp_nanosec: int

    def to_pose(self) -> Pose:
        """The same pose as the app's :class:`~offboard.types.Pose` (numpy arrays)."""
        return Pose(self.t_s, np.array(self.position_enu_m), np.array(self.attitude_q_enu_flu))


def vehicle_hash(vehicle_name: str) -> int:
    """CRC-32 (zlib, IEEE 802.3) of the UTF-8 vehicle name, never 0 (0 means "not given")."""
    h = zlib.crc32(vehicle_name.encode("utf-8"))
    return h if h != 0 else 1


# --- shared checks ---------------------------------------------------------------


_FIELD_NAMES = ("position.x", "position.y", "position.z", "q.w", "q.x", "q.y", "q.z")
_isfinite = math.isfinite


def _check_unit_quaternion(qw: float, qx: float, qy: float, qz: float, where: str) -> tuple[float, float, float, float]:
    """Renormalized ``(w, x, y, z)`` with ``w >= 0``; WireError if | |q| - 1 | is too large."""
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    # |n - 1| <= tol  <=>  (1 - tol)^2 <= n^2 <= (1 + tol)^2; compare squares (no sqrt on reject).
    if not (_Q_N2_LO <= n2 <= _Q_N2_HI):
        raise WireError(
            WireErrorKind.NON_UNIT_QUATERNION,
            f"{where}: quaternion norm {math.sqrt(n2):.6g} differs from 1 by more than "
            f"{QUATERNION_NORM_TOLERANCE:g}",
        )
    inv = 1.0 / math.sqrt(n2)
    if qw < 0.0:
        inv = -inv
    return (qw * inv, qx * inv, qy * inv, qz * inv)


_Q_N2_LO = (1.0 - QUATERNION_NORM_TOLERANCE) ** 2
_Q_N2_HI = (1.0 + QUATERNION_NORM_TOLERANCE) ** 2


def _first_not_finite(values: tuple[float, ...], names: tuple[str, ...]) -> str:
    for v, name in zip(values, names):
        if not _isfinite(v):
            return f"{name} = {v}"
    return "?"


# --- the project's binary layout -------------------------------------------------


def encode_pose(msg: PoseMessage, *, check: bool = True) -> bytes:
    """Serialize ``msg`` in the binary layout (80 bytes, see the module docstring).

    With ``check`` (the default) a non-finite value, a non-unit quaternion or an
    out-of-range integer raises :class:`WireError`; the simulator passes
    ``check=False`` to inject invalid samples on purpose. The quaternion is sent as
    given (not renormalized).
    """
    t_s = msg.t_s
    px, py, pz = msg.position_enu_m
    qw, qx, qy, qz = msg.attitude_q_enu_flu
    if not 0 <= msg.sequence <= _MAX_UINT32:
        raise WireError(WireErrorKind.OUT_OF_RANGE, f"sequence {msg.sequence} is not a uint32")
    if not 0 <= msg.vehicle_hash <= _MAX_UINT32:
        raise WireError(WireErrorKind.OUT_OF_RANGE, f"vehicle_hash {msg.vehicle_hash} is not a uint32")
    if not 0 <= msg.frame_id <= 0xFFFF:
        raise WireError(WireErrorKind.OUT_OF_RANGE, f"frame_id {msg.frame_id} is not a uint16")
    if check:
        values = (t_s, px, py, pz, qw, qx, qy, qz)
        if not all(map(_isfinite, values)):
            raise WireError(WireErrorKind.NOT_FINITE, _first_not_finite(values, ("t_s",) + _FIELD_NAMES))
        _check_unit_quaternion(qw, qx, qy, qz, "encode_pose")
    return _POSE.pack(MAGIC, VERSION, 0, msg.frame_id, msg.vehicle_hash, msg.sequence, t_s, px, py, pz, qw, qx, qy, qz)


def decode_pose(buf: bytes | bytearray | memoryview) -> PoseMessage:
    """Parse and check one binary-layout payload.

    Returns a :class:`PoseMessage` whose quaternion is renormalized with ``w >= 0``.

    Raises:
        WireError: SHORT_BUFFER / TRAILING_BYTES (size is not 80), BAD_MAGIC,
            BAD_VERSION, BAD_FRAME (frame id other than 0), NOT_FINITE (names the
            field), NON_UNIT_QUATERNION (| |q| - 1 | > :data:`QUATERNION_NORM_TOLERANCE`).
    """
    n = len(buf)
    if n != POSE_SIZE:
        if n < POSE_SIZE:
            raise WireError(WireErrorKind.SHORT_BUFFER, f"pose payload is {n} bytes, expected {POSE_SIZE}")
        raise WireError(
            WireErrorKind.TRAILING_BYTES, f"pose payload is {n} bytes, expected {POSE_SIZE} ({n - POSE_SIZE} extra)"
        )
    magic, version, _flags, frame_id, vhash, seq, t_s, px, py, pz, qw, qx, qy, qz = _POSE.unpack(buf)
    if magic != MAGIC:
        raise WireError(WireErrorKind.BAD_MAGIC, f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WireError(WireErrorKind.BAD_VERSION, f"version {version}, this decoder reads version {VERSION}")
    if frame_id != FRAME_ENU_FLU:
        raise WireError(WireErrorKind.BAD_FRAME, f"frame id {frame_id}, only {FRAME_ENU_FLU} (ENU/FLU) is defined")
    # NaN fails every comparison and inf - inf is NaN: one test covers all eight values.
    if not (t_s - t_s + px - px + py - py + pz - pz + qw - qw + qx - qx + qy - qy + qz - qz == 0.0):
        values = (t_s, px, py, pz, qw, qx, qy, qz)
        raise WireError(WireErrorKind.NOT_FINITE, _first_not_finite(values, ("t_s",) + _FIELD_NAMES))
    q = _check_unit_quaternion(qw, qx, qy, qz, f"sequence {seq}")
    return PoseMessage(t_s, (px, py, pz), q, seq, vhash, frame_id)


_SEQUENCE = struct.Struct("<I")


def peek_sequence(buf: bytes | bytearray | memoryview) -> int | None:
    """The sequence number of a binary-layout payload of the right size and magic, else None.

    Lets a receiver count lost captures even when a sample's values are invalid.
    """
    if len(buf) != POSE_SIZE or buf[:4] != MAGIC:
        return None
    return _SEQUENCE.unpack_from(buf, 12)[0]


# --- ROS 2 CDR geometry_msgs/msg/PoseStamped ------------------------------------


def stamp_from_time(t_s: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time in seconds, ``0 <= nanosec < 10**9`` (rounded to 1 ns)."""
    if not _isfinite(t_s):
        raise WireError(WireErrorKind.NOT_FINITE, f"stamp t_s = {t_s}")
    total_ns = round(t_s * 1e9)
    sec, nanosec = divmod(total_ns, 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise WireError(WireErrorKind.OUT_OF_RANGE, f"stamp {t_s} s does not fit an int32 of seconds")
    return sec, nanosec


def time_from_stamp(sec: int, nanosec: int) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return sec + nanosec * 1e-9


def encode_pose_stamped(
    t_s: float,
    position_enu_m: tuple[float, float, float] | np.ndarray,
    attitude_q_enu_flu: tuple[float, float, float, float] | np.ndarray,
    frame_id: str = "map",
    *,
    little_endian: bool = True,
    check: bool = True,
) -> bytes:
    """Serialize a ``geometry_msgs/msg/PoseStamped`` with its CDR encapsulation header.

    Args:
        t_s: ``header.stamp``, s (rounded to 1 ns; note a float64 of seconds resolves
            ~0.2 us at Unix-epoch times, 1 ns only below ~2**23 s).
        position_enu_m: position, world ENU, m.
        attitude_q_enu_flu: ``[w, x, y, z]``, FLU -> ENU (written x, y, z, w).
        frame_id: ``header.frame_id``, UTF-8, no NUL.
        little_endian: CDR_LE (what every ROS 2 machine in practice sends) or CDR_BE.
        check: refuse non-finite values and non-unit quaternions (the simulator turns
            it off to inject invalid samples).
    """
    px, py, pz = (float(v) for v in position_enu_m)
    qw, qx, qy, qz = (float(v) for v in attitude_q_enu_flu)
    if check:
        values = (px, py, pz, qw, qx, qy, qz)
        if not all(map(_isfinite, values)):
            raise WireError(WireErrorKind.NOT_FINITE, _first_not_finite(values, _FIELD_NAMES))
        _check_unit_quaternion(qw, qx, qy, qz, "encode_pose_stamped")
    # An unchecked non-finite stamp (simulator fault injection) goes out as 0 s.
    sec, nanosec = stamp_from_time(t_s) if (check or _isfinite(t_s)) else (0, 0)
    name = frame_id.encode("utf-8")
    if b"\x00" in name:
        raise WireError(WireErrorKind.BAD_STRING, f"frame_id {frame_id!r} contains a NUL")
    if len(name) + 1 > MAX_FRAME_ID_BYTES:
        raise WireError(WireErrorKind.BAD_STRING, f"frame_id is {len(name) + 1} bytes, limit {MAX_FRAME_ID_BYTES}")
    body_len = 12 + len(name) + 1
    pad = -body_len % 8
    header = _ENCAPSULATION.pack(CDR_LE if little_endian else CDR_BE, 0)
    stamp = (_STAMP_LE if little_endian else _STAMP_BE).pack(sec, nanosec, len(name) + 1)
    pose = (_POSE7_LE if little_endian else _POSE7_BE).pack(px, py, pz, qx, qy, qz, qw)
    return b"".join((header, stamp, name, b"\x00" * (1 + pad), pose))


def decode_pose_stamped(buf: bytes | bytearray | memoryview) -> PoseStampedMessage:
    """Parse and check a CDR ``geometry_msgs/msg/PoseStamped`` (with encapsulation header).

    Accepts CDR_LE and CDR_BE (XCDR1, what ROS 2 sends); up to 7 trailing padding
    bytes are tolerated. The quaternion is reordered to ``(w, x, y, z)`` and
    renormalized with ``w >= 0``.

    Raises:
        WireError: SHORT_BUFFER, BAD_ENCAPSULATION (names the encoding found),
            BAD_STRING (frame_id length or terminator), BAD_STAMP (nanosec >= 1e9),
            TRAILING_BYTES, NOT_FINITE, NON_UNIT_QUATERNION.
    """
    n = len(buf)
    if n < _CDR_HEADER + 12:
        raise WireError(WireErrorKind.SHORT_BUFFER, f"PoseStamped payload is {n} bytes, shorter than its header")
    encapsulation, _options = _ENCAPSULATION.unpack_from(buf, 0)
    if encapsulation == CDR_LE:
        stamp_s, pose_s = _STAMP_LE, _POSE7_LE
    elif encapsulation == CDR_BE:
        stamp_s, pose_s = _STAMP_BE, _POSE7_BE
    else:
        name = _ENCAPSULATION_NAMES.get(encapsulation, "unknown")
        raise WireError(
            WireErrorKind.BAD_ENCAPSULATION,
            f"encapsulation 0x{encapsulation:04x} ({name}); only CDR_LE/CDR_BE (XCDR1) is read",
        )
    sec, nanosec, str_len = stamp_s.unpack_from(buf, _CDR_HEADER)
    if str_len == 0 or str_len > MAX_FRAME_ID_BYTES:
        raise WireError(
            WireErrorKind.BAD_STRING,
            f"frame_id length {str_len} (including NUL) is outside [1, {MAX_FRAME_ID_BYTES}]",
        )
    str_start = _CDR_HEADER + 12
    str_end = str_start + str_len  # one past the NUL
    body_len = 12 + str_len
    pose_at = _CDR_HEADER + body_len + (-body_len % 8)
    need = pose_at + 56
    if n < need:
        raise WireError(
            WireErrorKind.SHORT_BUFFER, f"PoseStamped payload is {n} bytes, frame_id length {str_len} needs {need}"
        )
    if n - need > 7:
        raise WireError(WireErrorKind.TRAILING_BYTES, f"PoseStamped payload has {n - need} bytes after the pose")
    if buf[str_end - 1] != 0:
        raise WireError(WireErrorKind.BAD_STRING, "frame_id is not NUL-terminated")
    try:
        frame_id = bytes(buf[str_start : str_end - 1]).decode("utf-8")
    except UnicodeDecodeError as e:
        raise WireError(WireErrorKind.BAD_STRING, f"frame_id is not UTF-8: {e}") from None
    if nanosec >= 1_000_000_000:
        raise WireError(WireErrorKind.BAD_STAMP, f"header.stamp.nanosec = {nanosec} is not below 10**9")
    px, py, pz, qx, qy, qz, qw = pose_s.unpack_from(buf, pose_at)
    if not (px - px + py - py + pz - pz + qw - qw + qx - qx + qy - qy + qz - qz == 0.0):
        values = (px, py, pz, qw, qx, qy, qz)
        raise WireError(WireErrorKind.NOT_FINITE, _first_not_finite(values, _FIELD_NAMES))
    q = _check_unit_quaternion(qw, qx, qy, qz, f"PoseStamped stamp {sec}.{nanosec:09d}")
    return PoseStampedMessage(sec + nanosec * 1e-9, (px, py, pz), q, frame_id, sec, nanosec)


# --- rmw_zenoh attachment ---------------------------------------------------------


def encode_rmw_zenoh_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh puts on (and requires of) every published message.

    zenoh-ext serialization of ``(int64 sequence_number, int64 source_timestamp,
    uint8[16] source_gid)``: two little-endian int64 and the GID as a sequence
    (LEB128 length ``0x10``, then 16 bytes) -- 33 bytes.
    """
    if len(gid) != RMW_GID_SIZE:
        raise WireError(WireErrorKind.OUT_OF_RANGE, f"gid is {len(gid)} bytes, expected {RMW_GID_SIZE}")
    return _RMW_ATTACHMENT.pack(sequence_number, source_timestamp_ns, RMW_GID_SIZE, bytes(gid))


def decode_rmw_zenoh_attachment(buf: bytes | bytearray | memoryview) -> tuple[int, int, bytes]:
    """``(sequence_number, source_timestamp_ns, gid)`` of an rmw_zenoh attachment."""
    if len(buf) != _RMW_ATTACHMENT.size:
        raise WireError(
            WireErrorKind.SHORT_BUFFER if len(buf) < _RMW_ATTACHMENT.size else WireErrorKind.TRAILING_BYTES,
            f"rmw_zenoh attachment is {len(buf)} bytes, expected {_RMW_ATTACHMENT.size}",
        )
    seq, ts, glen, gid = _RMW_ATTACHMENT.unpack(buf)
    if glen != RMW_GID_SIZE:
        raise WireError(WireErrorKind.BAD_STRING, f"rmw_zenoh attachment gid length {glen}, expected {RMW_GID_SIZE}")
    return seq, ts, gid
