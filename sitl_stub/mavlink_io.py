"""MAVLink I/O of the stub: UDP links (pymavlink, MAVLink 2), signing, telemetry rates.

* :class:`UdpLink` binds a local UDP port and sends to a fixed remote address, as
  PX4 SITL's ``mavlink start -u 14580 -o 14540`` does (onboard link: bound to
  14580, sending to 14540; GCS link: bound to 18570, sending to 14550).
* Signing (MAVLink 2, off by default): with a 32-byte key the link signs every
  message it sends and drops every received message that is unsigned or wrongly
  signed, except HEARTBEAT and RADIO_STATUS, which PX4 also accepts unsigned so
  a GCS can still discover the vehicle.
* :class:`MessageScheduler` streams telemetry at PX4's onboard-mode rates,
  changeable with MAV_CMD_SET_MESSAGE_INTERVAL; times are simulated seconds.
* :func:`encode_telemetry` turns a :class:`TelemetrySnapshot` into messages, in
  NED/FRD through :mod:`offboard.frames`; ``time_boot_ms`` is simulated time.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from offboard import frames  # noqa: E402
from sitl_stub.autopilot import (  # noqa: E402
    AttitudeSetpoint,
    CommandLong,
    VisionOdometry,
    quat_ned_frd_to_enu_flu_floats,
)

# ENU/FLU -> NED/FRD is the same map as NED/FRD -> ENU/FLU (both fixed rotations are their own inverses;
# offboard.frames computes both alike): on 4 floats for the telemetry encoders
_q_ned_frd = quat_ned_frd_to_enu_flu_floats

__all__ = [
    "UdpLink",
    "MessageScheduler",
    "TelemetrySnapshot",
    "DEFAULT_RATES_HZ",
    "encode_telemetry",
    "telemetry_payload",
    "decode_command",
    "decode_attitude_target",
    "decode_set_attitude_target_frame",
    "AttitudeTargetFrame",
    "decode_odometry",
    "load_signing_key",
    "statustext_messages",
    "time_boot_ms",
    "mavlink2",
]

UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


# --- SET_ATTITUDE_TARGET by hand ------------------------------------------------------------------
# The lockstep loop receives one SET_ATTITUDE_TARGET per mocap tick; pymavlink's parser (prefix search,
# header and message objects) takes ~15 us for it, struct and one CRC ~2 us. The layout comes from
# pymavlink's own message class, so the two cannot disagree on it.

_SAT = mavlink2.MAVLink_set_attitude_target_message
_SAT_FIELDS = ["time_boot_ms", "q", "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust",
               "target_system", "target_component", "type_mask"]  # fmt: skip
#: the dialect's wire order; with the MAVLink 2 extension ``thrust_body`` (float[3]) after ``type_mask``
_SAT_THRUST_BODY = list(_SAT.ordered_fieldnames) == _SAT_FIELDS + ["thrust_body"]
_SAT_LAYOUT_KNOWN = _SAT_THRUST_BODY or list(_SAT.ordered_fieldnames) == _SAT_FIELDS
_SAT_UNPACK = _SAT.unpacker.unpack
_SAT_SIZE = _SAT.unpacker.size
_SAT_CRC_EXTRA = bytes([_SAT.crc_extra])  # 49 for message 82
_X25 = mavlink2.x25crc
_HEADER_V2 = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
_CRC = struct.Struct("<H")


class _CrcExtra(dict):
    def __missing__(self, cls) -> bytes:
        self[cls] = b = bytes([cls.crc_extra])
        return b


_CRC_EXTRA = _CrcExtra()


class AttitudeTargetFrame:
    """An unsigned SET_ATTITUDE_TARGET decoded by :func:`decode_set_attitude_target_frame`.

    Carries the fields (pymavlink's names; ``q`` and ``thrust_body`` as tuples, ``thrust_body``
    ``None`` when the dialect has no such extension) and the accessors of a pymavlink message that
    the stub reads, so the loop treats both alike.
    """

    __slots__ = ("time_boot_ms", "q", "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust",
                 "target_system", "target_component", "type_mask", "thrust_body", "_seq", "_src")  # fmt: skip

    def get_type(self) -> str:
        return "SET_ATTITUDE_TARGET"

    def get_msgId(self) -> int:
        return _SAT.id

    def get_seq(self) -> int:
        return self._seq

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


def decode_set_attitude_target_frame(data: bytes) -> AttitudeTargetFrame | bool | None:
    """Decode a datagram that is exactly one unsigned MAVLink 2 SET_ATTITUDE_TARGET frame.

    Returns the frame, ``False`` if it is one but its CRC (with CRC_EXTRA 49) is wrong (pymavlink
    would drop it as bad data), or ``None`` for anything else (signed, another message, MAVLink 1,
    several frames or a partial one): the caller hands those to pymavlink. As pymavlink, a payload
    shortened by MAVLink 2's trailing-zero truncation is padded with zeros, and bytes beyond the
    dialect's layout are ignored.
    """
    n = len(data)
    if (
        n < 12 or data[0] != 0xFD or data[2] != 0  # MAVLink 2, no incompat flag (unsigned)
        or data[7] != 82 or data[8] or data[9]  # message id 82, 24-bit little-endian
        or n != data[1] + 12 or not _SAT_LAYOUT_KNOWN  # exactly one frame: header 10 + payload + CRC 2
    ):  # fmt: skip
        return None
    if _X25(data[1:-2] + _SAT_CRC_EXTRA).crc != data[-2] | (data[-1] << 8):
        return False
    payload = data[10:-2]
    if len(payload) < _SAT_SIZE:
        payload += bytes(_SAT_SIZE - len(payload))
    t = _SAT_UNPACK(payload[:_SAT_SIZE])
    f = AttitudeTargetFrame()
    f.time_boot_ms = t[0]
    f.q = t[1:5]
    f.body_roll_rate, f.body_pitch_rate, f.body_yaw_rate, f.thrust = t[5:9]
    f.target_system, f.target_component, f.type_mask = t[9:12]
    f.thrust_body = t[12:15] if _SAT_THRUST_BODY else None
    f._seq = data[4]
    f._src = (data[5], data[6])
    return f

# PX4 "onboard" mode stream rates (mavlink_main.cpp, MAVLINK_MODE_ONBOARD), Hz.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "BATTERY_STATUS": 0.5,
    "ATTITUDE_TARGET": 10.0,
    "HOME_POSITION": 0.5,
    "GLOBAL_POSITION_INT": 10.0,
}


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte MAVLink 2 secret key from a file: 64 hex digits (text) or 32 raw bytes."""
    data = Path(path).read_bytes()
    text = data.strip()
    try:
        if len(text) == 64:
            return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        pass
    if len(data) == 32:
        return data
    raise ValueError(f"{path}: a signing key is 64 hex digits or 32 raw bytes, got {len(data)} bytes")


_EPOCH_2015_S = 1420070400


def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp of the wall clock: 10 us units since 2015-01-01 (wall time by definition)."""
    return int((max(time.time(), _EPOCH_2015_S) - _EPOCH_2015_S) * 100_000)


class UdpLink:
    """One MAVLink 2 UDP link: bound locally, sending to a fixed remote.

    Args:
        name: label for logs (``onboard``, ``gcs``).
        local_port: UDP port to bind (0 = any free port; see :attr:`local_port`).
        remote_port: UDP port to send to.
        system_id, component_id: our MAVLink address.
        bind_host, remote_host: interfaces (default loopback for both).
        signing_key: 32-byte key to sign and require signatures; ``None`` for none.
    """

    def __init__(
        self,
        name: str,
        local_port: int,
        remote_port: int,
        system_id: int = 1,
        component_id: int = 1,
        bind_host: str = "127.0.0.1",
        remote_host: str = "127.0.0.1",
        signing_key: bytes | None = None,
    ) -> None:
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_host, local_port))
        self.sock.setblocking(False)
        self.local_port = self.sock.getsockname()[1]
        self.remote = (remote_host, remote_port)
        self.mav = mavlink2.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.rejected_count = 0
        self.received_count = 0
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("a MAVLink 2 signing key has 32 bytes")
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ALLOWED
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp_now()

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    def fileno(self) -> int:
        return self.sock.fileno()

    def write(self, buf: bytes) -> None:
        """pymavlink's file interface: one datagram per message."""
        try:
            self.sock.sendto(buf, self.remote)
        except OSError:
            pass  # nobody listening yet (ECONNREFUSED on loopback) is not an error for UDP

    def send(self, msg) -> None:
        """Pack (with sequence number and signature) and send one message."""
        if self.mav.signing.sign_outgoing:
            # pymavlink adds 1 (10 us) per signed message, far slower than the clock: brought up to
            # wall time, or after a minute a newly connecting signed client rejects every message
            # ("new stream" more than one minute behind its own timestamp, as the spec says)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp_now())
        self.write(msg.pack(self.mav))
        # the sequence number advances per message on the link, as PX4's (pymavlink's MAVLink.send does
        # this; packing alone does not, and every message went out with sequence number 0)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_payload(self, msg_class, payload: bytes) -> bool:
        """Frame and send one message from its packed payload (``msg_class.unpacker`` layout), unsigned
        links only: the frame is pymavlink's (trailing zeros dropped, CRC with the class's CRC_EXTRA,
        this link's sequence number, which advances). Returns False on a signing link, where nothing
        is sent (the caller packs through pymavlink). ~3 us against ~10 us for pymavlink's objects."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            return False
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        if n != len(payload):
            payload = payload[:n]
        msg_id = msg_class.id
        seq = mav.seq
        head = _HEADER_V2.pack(0xFD, n, 0, 0, seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16)
        crc = _X25(head[1:] + payload + _CRC_EXTRA[msg_class]).crc
        self.write(head + payload + _CRC.pack(crc))
        mav.seq = (seq + 1) % 256
        return True

    def receive(self) -> list:
        """Every complete, accepted message waiting on the socket (non-blocking).

        On an unsigned link, a datagram holding exactly one SET_ATTITUDE_TARGET (the lockstep
        answer) is decoded by hand (:func:`decode_set_attitude_target_frame`, an
        :class:`AttitudeTargetFrame`) when pymavlink's parser holds no partial frame; everything
        else, and every message of a signed link, goes through pymavlink.
        """
        out = []
        fast = self.mav.signing.secret_key is None
        while True:
            try:
                data, _addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if fast and data[:1] == b"\xfd" and self.mav.buf_len() == 0:
                f = decode_set_attitude_target_frame(data)
                if f is not None:
                    if f:  # False: bad CRC, dropped as pymavlink drops bad data
                        self.received_count += 1
                        out.append(f)
                    continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink2.MAVError:
                self.rejected_count += 1
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if "signature" in str(getattr(m, "reason", "")).lower():
                        self.rejected_count += 1
                    continue
                self.received_count += 1
                out.append(m)
        return out

    def close(self) -> None:
        self.sock.close()


class MessageScheduler:
    """Which telemetry messages are due at a simulated time.

    Args:
        rates_hz: message name -> default rate, Hz (0 disables).
    """

    def __init__(self, rates_hz: dict[str, float] | None = None) -> None:
        self.default_rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self._interval_s: dict[str, float | None] = {}
        self._next_s: dict[str, float] = {}
        for name, hz in self.default_rates_hz.items():
            self._interval_s[name] = 1.0 / hz if hz > 0 else None
            self._next_s[name] = 0.0
        self._earliest_s = 0.0  # no message is due before this

    @property
    def next_due_s(self) -> float:
        """No message is due before this simulated time, s (:meth:`due` at an earlier time is empty)."""
        return self._earliest_s

    def known(self, name: str) -> bool:
        return name in self.default_rates_hz

    def interval_s(self, name: str) -> float | None:
        return self._interval_s.get(name)

    def set_interval_us(self, name: str, interval_us: int, t_s: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stops, 0 restores the default."""
        if interval_us < 0:
            self._interval_s[name] = None
        elif interval_us == 0:
            hz = self.default_rates_hz.get(name, 0.0)
            self._interval_s[name] = 1.0 / hz if hz > 0 else None
        else:
            self._interval_s[name] = interval_us * 1e-6
        iv = self._interval_s[name]
        # align to the interval's grid of simulated time, so a 10 ms stream falls on every 10 ms tick
        self._next_s[name] = t_s if iv is None else math.ceil(t_s / iv - 1e-6) * iv
        self._earliest_s = min(self._earliest_s, self._next_s[name])

    def due(self, t_s: float) -> list[str]:
        """Names whose next send time has come; each is rescheduled one interval later."""
        if t_s + 1e-6 < self._earliest_s:
            return []
        out = []
        earliest = math.inf
        for name, iv in self._interval_s.items():
            if iv is None:
                continue
            nxt = self._next_s.get(name, t_s)
            if t_s + 1e-6 >= nxt:
                out.append(name)
                # keep the phase, but never queue a burst after a pause
                nxt += iv
                nxt = nxt if nxt > t_s + 1e-6 else math.ceil(t_s / iv + 1e-6) * iv
                self._next_s[name] = nxt
            earliest = min(earliest, nxt)
        self._earliest_s = earliest
        return out


@dataclass(frozen=True)
class TelemetrySnapshot:
    """Everything the telemetry encoders need, in the project's frames (ENU/FLU).

    Attributes:
        t_s: simulated time, s (``time_boot_ms``/``time_usec`` derive from it).
        position_enu_m, velocity_enu_m_s, attitude_q_enu_flu, omega_flu_rad_s: the estimate.
        home_enu_m: home position (where the vehicle booted), world ENU, m.
        custom_mode, base_mode, system_status: HEARTBEAT fields.
        landed_state: MAV_LANDED_STATE.
        vision_ok, vision_seen: external-vision health (fresh) and presence (ever received).
        prearm_ok: arming would pass (SYS_STATUS pre-arm bit, which MAVSDK's ``is_armable`` reads).
        battery_voltage_v, battery_current_a, battery_remaining: battery (remaining in [0, 1]).
        target_q_enu_flu, target_body_rate_flu_rad_s, target_thrust_normalized, target_type_mask:
            the attitude setpoint in force (ATTITUDE_TARGET).
        origin_lat_deg, origin_lon_deg, origin_alt_m: geodetic position of the world origin.
    """

    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_m_s: np.ndarray
    attitude_q_enu_flu: np.ndarray
    omega_flu_rad_s: np.ndarray
    home_enu_m: np.ndarray
    custom_mode: int
    base_mode: int
    system_status: int
    landed_state: int
    vision_ok: bool
    vision_seen: bool
    prearm_ok: bool
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining: float
    target_q_enu_flu: np.ndarray
    target_body_rate_flu_rad_s: np.ndarray
    target_thrust_normalized: float
    target_type_mask: int
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float


_SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    # a global position exists (the geodetic origin + the local one), so GPS-like health is reported,
    # as PX4 does once EKF2 has an origin; MAVSDK's is_global_position_ok reads this bit
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
)
PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
VISION_BIT = mavlink2.MAV_SYS_STATUS_SENSOR_VISION_POSITION


def time_boot_ms(t_s: float) -> int:
    """``time_boot_ms`` of simulated time ``t_s`` (rounded to the nearest ms, so tick times are exact)."""
    return int(math.floor(t_s * 1000.0 + 0.5)) & 0xFFFFFFFF


def _flat_earth(lat0_deg: float, lon0_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude (deg) of a local offset from a reference (equirectangular; fine over a lab)."""
    r = 6_378_137.0
    lat = lat0_deg + math.degrees(north_m / r)
    lon = lon0_deg + math.degrees(east_m / (r * math.cos(math.radians(lat0_deg))))
    return lat, lon


def _f32(x) -> list[float]:
    return [float(v) for v in x]


_ZERO4 = [0.0, 0.0, 0.0, 0.0]
_NAN21 = [math.nan] * 21


def encode_telemetry(mav: mavlink2.MAVLink, name: str, s: TelemetrySnapshot):
    """The message ``name`` for snapshot ``s`` (``None`` if the stub does not produce it)."""
    t_ms = time_boot_ms(s.t_s)
    t_us = int(round(s.t_s * 1e6))
    if name == "HEARTBEAT":
        return mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode, s.system_status
        )
    # the frequent messages convert frames on plain floats (offboard.frames' maps written out: FLU -> FRD
    # is (x, -y, -z), ENU -> NED is (y, x, -z)); numpy on 3- and 4-vectors costs more than the encoding
    if name == "ATTITUDE_QUATERNION":
        qw, qx, qy, qz = _q_ned_frd(*s.attitude_q_enu_flu)
        wx, wy, wz = s.omega_flu_rad_s
        return mav.attitude_quaternion_encode(t_ms, qw, qx, qy, qz, float(wx), -float(wy), -float(wz), _ZERO4)
    if name == "ATTITUDE":
        q = frames.quat_enu_flu_to_ned_frd(s.attitude_q_enu_flu)
        roll, pitch, yaw = frames.euler_zyx_from_rotmat(frames.quat_to_rotmat(q))
        w = frames.flu_to_frd(s.omega_flu_rad_s)
        return mav.attitude_encode(t_ms, roll, pitch, yaw, *_f32(w))
    if name == "LOCAL_POSITION_NED":
        e, n, u = s.position_enu_m
        ve, vn, vu = s.velocity_enu_m_s
        return mav.local_position_ned_encode(t_ms, float(n), float(e), -float(u), float(vn), float(ve), -float(vu))
    if name == "ODOMETRY":
        e, n, u = s.position_enu_m
        qw, qx, qy, qz = s.attitude_q_enu_flu
        # PX4 sends the velocity in the body frame (MAV_FRAME_BODY_FRD): R^T v, R of the FLU -> ENU attitude
        ve, vn, vu = s.velocity_enu_m_s
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = qw * qx, qw * qy, qw * qz
        bx = (1.0 - 2.0 * (yy + zz)) * ve + 2.0 * (xy + wz) * vn + 2.0 * (xz - wy) * vu
        by = 2.0 * (xy - wz) * ve + (1.0 - 2.0 * (xx + zz)) * vn + 2.0 * (yz + wx) * vu
        bz = 2.0 * (xz + wy) * ve + 2.0 * (yz - wx) * vn + (1.0 - 2.0 * (xx + yy)) * vu
        ox, oy, oz = s.omega_flu_rad_s
        return mav.odometry_encode(
            t_us,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mavlink2.MAV_FRAME_BODY_FRD,
            float(n), float(e), -float(u),
            list(_q_ned_frd(qw, qx, qy, qz)),
            float(bx), -float(by), -float(bz),
            float(ox), -float(oy), -float(oz),
            _NAN21,
            _NAN21,
            0,
            mavlink2.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            100,
        )  # fmt: skip
    if name == "GLOBAL_POSITION_INT":
        p = s.position_enu_m
        lat, lon = _flat_earth(s.origin_lat_deg, s.origin_lon_deg, p[1], p[0])
        v = frames.enu_to_ned(s.velocity_enu_m_s)
        hdg = math.degrees(frames.yaw_enu_to_ned(frames.yaw_from_quat(s.attitude_q_enu_flu))) % 360.0
        return mav.global_position_int_encode(
            t_ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((s.origin_alt_m + p[2]) * 1000)),
            int(round((p[2] - s.home_enu_m[2]) * 1000)),
            *[int(round(x * 100)) for x in v],
            int(round(hdg * 100)) % 36000,
        )
    if name == "SYS_STATUS":
        present = _SENSORS | PREARM_BIT | (VISION_BIT if s.vision_seen else 0)
        health = _SENSORS | (VISION_BIT if s.vision_ok else 0) | (PREARM_BIT if s.prearm_ok else 0)
        return mav.sys_status_encode(
            present,
            present,
            health,
            250,
            int(s.battery_voltage_v * 1000),
            int(s.battery_current_a * 100),
            int(round(s.battery_remaining * 100)),
            0,
            0,
            0,
            0,
            0,
            0,
        )
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(mavlink2.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    if name == "BATTERY_STATUS":
        cells = [int(s.battery_voltage_v * 1000)] + [65535] * 9
        return mav.battery_status_encode(
            0,
            mavlink2.MAV_BATTERY_FUNCTION_ALL,
            mavlink2.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            int(s.battery_current_a * 100),
            -1,
            -1,
            int(round(s.battery_remaining * 100)),
        )
    if name == "ATTITUDE_TARGET":
        q = list(_q_ned_frd(*s.target_q_enu_flu))
        wx, wy, wz = s.target_body_rate_flu_rad_s
        return mav.attitude_target_encode(
            t_ms, s.target_type_mask, q, float(wx), -float(wy), -float(wz), float(s.target_thrust_normalized)
        )
    if name == "HOME_POSITION":
        h = s.home_enu_m
        p = frames.enu_to_ned(h)
        lat, lon = _flat_earth(s.origin_lat_deg, s.origin_lon_deg, h[1], h[0])
        return mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((s.origin_alt_m + h[2]) * 1000)),
            *_f32(p),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            t_us,
        )
    if name == "AUTOPILOT_VERSION":
        caps = (
            mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        )
        # PX4 encodes version as major<<24 | minor<<16 | patch<<8 | type (255 = release)
        version = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF
        return mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18)
    return None


_AQ = mavlink2.MAVLink_attitude_quaternion_message
_LPN = mavlink2.MAVLink_local_position_ned_message
_ODOM = mavlink2.MAVLink_odometry_message
_AT = mavlink2.MAVLink_attitude_target_message
_ODOM_TAIL = (*_NAN21, *_NAN21, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, 0,
              mavlink2.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)  # fmt: skip


def telemetry_payload(name: str, s: TelemetrySnapshot):
    """``(message class, packed payload)`` of the four frequent telemetry messages (ATTITUDE_QUATERNION,
    LOCAL_POSITION_NED, ODOMETRY, ATTITUDE_TARGET: 120 of PX4's ~140 per second), else ``None``.

    The fields are those of :func:`encode_telemetry`, packed straight into the message class's own
    wire layout (``unpacker``) for :meth:`UdpLink.send_payload`, without pymavlink's message objects;
    the bytes are the same (``tests/sitl/test_mavlink_io.py``).
    """
    if name == "ATTITUDE_QUATERNION":
        qw, qx, qy, qz = _q_ned_frd(*s.attitude_q_enu_flu)
        wx, wy, wz = s.omega_flu_rad_s
        return _AQ, _AQ.unpacker.pack(time_boot_ms(s.t_s), qw, qx, qy, qz, wx, -wy, -wz, 0.0, 0.0, 0.0, 0.0)
    if name == "LOCAL_POSITION_NED":
        e, n, u = s.position_enu_m
        ve, vn, vu = s.velocity_enu_m_s
        return _LPN, _LPN.unpacker.pack(time_boot_ms(s.t_s), n, e, -u, vn, ve, -vu)
    if name == "ODOMETRY":
        e, n, u = s.position_enu_m
        qw, qx, qy, qz = s.attitude_q_enu_flu
        ve, vn, vu = s.velocity_enu_m_s
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = qw * qx, qw * qy, qw * qz
        bx = (1.0 - 2.0 * (yy + zz)) * ve + 2.0 * (xy + wz) * vn + 2.0 * (xz - wy) * vu
        by = 2.0 * (xy - wz) * ve + (1.0 - 2.0 * (xx + zz)) * vn + 2.0 * (yz + wx) * vu
        bz = 2.0 * (xz + wy) * ve + 2.0 * (yz - wx) * vn + (1.0 - 2.0 * (xx + yy)) * vu
        ox, oy, oz = s.omega_flu_rad_s
        return _ODOM, _ODOM.unpacker.pack(
            int(round(s.t_s * 1e6)), n, e, -u, *_q_ned_frd(qw, qx, qy, qz), bx, -by, -bz, ox, -oy, -oz, *_ODOM_TAIL
        )
    if name == "ATTITUDE_TARGET":
        wx, wy, wz = s.target_body_rate_flu_rad_s
        return _AT, _AT.unpacker.pack(time_boot_ms(s.t_s), *_q_ned_frd(*s.target_q_enu_flu), wx, -wy, -wz,
                                      float(s.target_thrust_normalized), s.target_type_mask)  # fmt: skip
    return None


MESSAGE_NAMES_BY_ID = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    mavlink2.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: "ATTITUDE_TARGET",
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION",
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
}


_statustext_id = 0


def statustext_messages(mav: mavlink2.MAVLink, severity: int, text: str) -> list:
    """STATUSTEXT messages for ``text``: one if it fits in 50 bytes, else 50-byte chunks sharing an ``id``
    with ``chunk_seq`` 0, 1, ... (the MAVLink 2 convention PX4 follows)."""
    global _statustext_id
    data = text.encode("utf-8", errors="replace")
    if len(data) <= 50:
        return [mav.statustext_encode(severity, data, 0, 0)]
    _statustext_id = _statustext_id % 65535 + 1
    chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
    return [mav.statustext_encode(severity, c, _statustext_id, k) for k, c in enumerate(chunks)]


def decode_command(msg) -> CommandLong:
    """COMMAND_LONG or COMMAND_INT as a :class:`CommandLong` (COMMAND_INT's x, y, z as params 5-7: x and y
    keep their integer degE7 value, unscaled; the frame field is not looked at)."""
    if msg.get_type() == "COMMAND_INT":
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), float(msg.z))
    else:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return CommandLong(
        int(msg.command),
        tuple(float(p) for p in params),
        msg.get_srcSystem(),
        msg.get_srcComponent(),
        int(msg.target_system),
        int(msg.target_component),
    )


def decode_attitude_target(msg) -> AttitudeSetpoint:
    """SET_ATTITUDE_TARGET (pymavlink's message or an :class:`AttitudeTargetFrame`) as an
    :class:`AttitudeSetpoint`, still NED/FRD; vectors as tuples of floats."""
    tb = getattr(msg, "thrust_body", None)
    q = msg.q
    return AttitudeSetpoint(
        int(msg.time_boot_ms),
        int(msg.type_mask),
        (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)),
        float(msg.thrust),
        None if tb is None else (float(tb[0]), float(tb[1]), float(tb[2])),
    )


def decode_odometry(msg) -> VisionOdometry:
    """ODOMETRY with its pose brought to NED the way PX4's receiver does (LOCAL_NED and LOCAL_FRD as
    sent, LOCAL_ENU and LOCAL_FLU converted; any other frame gives a NaN position)."""
    p = np.array([msg.x, msg.y, msg.z], dtype=float)
    frame = int(msg.frame_id)
    if frame in (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_FRD):
        pos = p
    elif frame == mavlink2.MAV_FRAME_LOCAL_ENU:
        pos = frames.enu_to_ned(p)
    elif frame == mavlink2.MAV_FRAME_LOCAL_FLU:
        pos = frames.flu_to_frd(p)
    else:
        pos = np.full(3, np.nan)
    return VisionOdometry(int(msg.time_usec), pos, np.array(msg.q, dtype=float), int(msg.estimator_type), frame)
