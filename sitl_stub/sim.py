"""The simulation loop: physics + PX4-like autopilot + MAVLink links + mocap, for N vehicles.

Time base: simulated time ``t_s`` advances by fixed physics steps of
``physics_dt_s``. At every step the loop (1) hands each vehicle's true pose to
its mocap publisher (:class:`sitl_stub.mocap.MocapPublisher`, which captures at
its own rate, adds latency and faults, and says which captures it published),
(2) handles the MAVLink messages that arrived and sends the telemetry that is
due (``time_boot_ms`` = simulated time, rounded to the ms), (3) waits or paces
as the mode says, (4) runs one physics step for each vehicle with the
autopilot's demand and the inner loop's wrench.

Real-time mode (``--realtime``, default): simulated time follows the wall
clock times ``speed``.

Lockstep mode (``--lockstep``), the contract with the app:

* A **sync point** of a vehicle is a step at which its mocap publisher published
  a pose; its capture time ``c`` is the newest published capture time (``t_s``
  of the pose). Without mocap (``--no-mocap``) every ``1 / mocap_rate_hz`` of
  simulated time is a sync point with ``c`` = that time.
* A sync point is **answered** once a SET_ATTITUDE_TARGET that the autopilot
  takes as an offboard signal has arrived for the vehicle (on any of its links)
  with ``time_boot_ms >= round(1000 c) - 1``
  (1 ms of slack for the sender's rounding). The app answers by stamping each
  setpoint with the timestamp of the pose it answers (DESIGN.md's tick). A
  MAVLink-only client can echo the ``time_boot_ms`` of the ATTITUDE_QUATERNION
  sent at the sync point (telemetry is sent right after the pose is published).
* A setpoint answers only ticks it can plausibly answer: ticks captured no later
  than the simulated time ``a`` at which it arrives (a pose not yet taken cannot be
  answered: it counts as stamped ``min(time_boot_ms, round(1000 a))``), and only
  if its ``time_boot_ms`` lies at most one mocap period (``ceil(1000 / rate)`` ms,
  the mocap's rate, or ``mocap_rate_hz`` without mocap) ahead of ``a``. One
  stamped further ahead (another clock, a bug) is still applied as a setpoint, but
  answers no tick and does not make the vehicle streaming, so it cannot release
  the sync points that follow it.
* The loop runs the physics step after a sync point only once every
  **streaming** vehicle has answered it, or when ``lockstep_answer_timeout_s`` of
  wall time has passed, which counts as a *missed deadline* for each vehicle
  still silent. A lost capture (dropout, also one published as NaN) is no sync
  point: nothing waits for it.
* A vehicle is streaming while it received such a setpoint within the last
  ``lockstep_stream_window_s`` of wall time. After 20 missed deadlines in a row
  its setpoints evidently follow another clock: the loop stops waiting for it
  (and says so on stderr) until one of them answers a sync point again. When no vehicle streams (before
  offboard starts, after the app stops) the loop does not wait for answers and
  advances at ``speed`` times real time, so it never hangs.
* Messages that arrive while the loop waits at a sync point take effect at that
  step. For a repeatable run the app sends everything of a tick (ODOMETRY,
  commands) before the answering setpoint; what comes after it lands at whatever
  step the wall clock gives.
* Everything simulated is seeded (``--seed``: physics disturbances, mocap noise and
  faults); given the same messages at the same sync points, a run repeats exactly.
* An app driven by another clock (MAVSDK stamps setpoints with its own uptime)
  does not follow this contract: use real-time mode for it.
"""

from __future__ import annotations

import math
import select
import signal
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from offboard import frames
from offboard.config import ConfigError, Table, VehicleParams, load_toml, resolve_config
from offboard.control.thrust import ThrustModel
from offboard.types import Pose, VehicleState
from sitl_stub.attitude_loop import (
    InnerLoop,
    InnerLoopParams,
    PositionLoopParams,
    load_inner_loop_params,
    load_position_loop_params,
)
from sitl_stub.autopilot import (
    Autopilot,
    AutopilotParams,
    CommandAck,
    GripperAction,
    MessageInterval,
    MessageRequest,
    StatusText,
    load_autopilot_params,
)
from sitl_stub.mavlink_io import (
    DEFAULT_RATES_HZ,
    MESSAGE_NAMES_BY_ID,
    MessageScheduler,
    TelemetrySnapshot,
    UdpLink,
    decode_attitude_target,
    decode_command,
    decode_odometry,
    encode_telemetry,
    mavlink2,
    statustext_messages,
    telemetry_payload,
    time_boot_ms,
)

_MOTORS_OFF = np.zeros(4)

__all__ = ["SimParams", "PortPlan", "SitlConfig", "load_sitl_config", "VehicleSim", "Simulation", "MocapSink"]


# --- configuration ---------------------------------------------------------------------


@dataclass(frozen=True)
class SimParams:
    """Loop timing (``[sim]`` table).

    Attributes:
        physics_dt_s: physics and inner-loop step, s.
        mocap_rate_hz: lockstep sync points per simulated second without mocap (``--no-mocap``), Hz.
        lockstep_answer_timeout_s: wall time to wait for a tick's answer, s.
        lockstep_stream_window_s: a vehicle streams while its last setpoint is younger (wall), s.
        status_interval_s: period of the live status line (wall), s.
    """

    physics_dt_s: float = 0.001
    mocap_rate_hz: float = 100.0
    lockstep_answer_timeout_s: float = 0.05
    lockstep_stream_window_s: float = 0.5
    status_interval_s: float = 0.25


@dataclass(frozen=True)
class PortPlan:
    """UDP ports as PX4 SITL (instance i adds i to every port).

    Attributes:
        onboard_local, onboard_remote: onboard link bound to / sending to.
        gcs_local, gcs_remote: GCS link bound to / sending to (``gcs_local`` < 0 disables it).
        bind_host, remote_host: interfaces.
    """

    onboard_local: int = 14580
    onboard_remote: int = 14540
    gcs_local: int = 18570
    gcs_remote: int = 14550
    bind_host: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"

    def for_instance(self, i: int) -> "PortPlan":
        def add(p: int) -> int:
            return p if p <= 0 else p + i

        return replace(
            self,
            onboard_local=add(self.onboard_local),
            onboard_remote=add(self.onboard_remote),
            gcs_local=self.gcs_local if self.gcs_local < 0 else add(self.gcs_local),
            gcs_remote=add(self.gcs_remote),
        )


@dataclass(frozen=True)
class SitlConfig:
    """A ``configs/sitl/*.toml`` file, typed."""

    sim: SimParams = field(default_factory=SimParams)
    autopilot: AutopilotParams = field(default_factory=AutopilotParams)
    inner_loop: InnerLoopParams = field(default_factory=InnerLoopParams)
    position_loop: PositionLoopParams = field(default_factory=PositionLoopParams)
    rates_hz: dict = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    signing_key_file: str | None = None
    source: str = "(defaults)"


def load_sitl_config(name_or_path: str | Path = "default") -> SitlConfig:
    """Load ``configs/sitl/NAME.toml`` (or a path); every key is optional and checked."""
    path = resolve_config(name_or_path, "sitl")
    top = Table(load_toml(path), str(path))
    sim_t = top.table("sim", {})
    d = SimParams()
    sim = SimParams(
        physics_dt_s=sim_t.number("physics_dt_s", d.physics_dt_s, lo=1e-4, hi=0.02),
        mocap_rate_hz=sim_t.number("mocap_rate_hz", d.mocap_rate_hz, lo=1.0, hi=1000.0),
        lockstep_answer_timeout_s=sim_t.number(
            "lockstep_answer_timeout_s", d.lockstep_answer_timeout_s, lo=0.0, lo_open=True, hi=10.0
        ),
        lockstep_stream_window_s=sim_t.number(
            "lockstep_stream_window_s", d.lockstep_stream_window_s, lo=0.0, lo_open=True, hi=60.0
        ),
        status_interval_s=sim_t.number("status_interval_s", d.status_interval_s, lo=0.01, hi=10.0),
    )
    sim_t.reject_unknown()
    ap = load_autopilot_params(top.table("autopilot", {}))
    il = load_inner_loop_params(top.table("inner_loop", {}))
    pl = load_position_loop_params(top.table("position_loop", {}))
    tel = top.table("telemetry_rates_hz", {})
    rates = dict(DEFAULT_RATES_HZ)
    for k in list(tel.data):
        if k not in MESSAGE_NAMES_BY_ID.values():
            raise tel.error(k, f"not a message the stub sends ({', '.join(sorted(MESSAGE_NAMES_BY_ID.values()))})")
        rates[k] = tel.number(k, lo=0.0, hi=1000.0)
    sig = top.table("signing", {})
    key_file = sig.string("key_file", "") or None
    sig.reject_unknown()
    if key_file is not None and not Path(key_file).is_absolute():
        key_file = str((Path(path).parent / key_file).resolve())
    top.reject_unknown()
    return SitlConfig(sim, ap, il, pl, rates, key_file, str(path))


# --- one vehicle -----------------------------------------------------------------------------


class MocapSink(Protocol):
    """What the loop asks of a mocap publisher (``sitl_stub.mocap.MocapPublisher``)."""

    def on_tick(self, t_s: float, true_pose: Pose) -> list[float]: ...


@dataclass
class _LinkState:
    link: UdpLink
    scheduler: MessageScheduler


class VehicleSim:
    """Physics, autopilot, inner loop, links and mocap of one vehicle instance.

    Args:
        index: instance number (MAVLink system id = ``autopilot.params.system_id``).
        vehicle: vehicle parameters.
        quad: the physics (``sitl_stub.physics.Quadrotor``).
        autopilot, inner: the autopilot state machine and its inner loop.
        links: the MAVLink links (onboard first).
        rates_hz: default telemetry rates.
        mocap: the pose publisher, or ``None``.
    """

    def __init__(
        self,
        index: int,
        vehicle: VehicleParams,
        quad,
        autopilot: Autopilot,
        inner: InnerLoop,
        thrust_model: ThrustModel,
        links: list[UdpLink],
        rates_hz: dict,
        mocap: MocapSink | None = None,
    ) -> None:
        self.index = index
        self.vehicle = vehicle
        self.quad = quad
        self.autopilot = autopilot
        self.inner = inner
        self.thrust_model = thrust_model
        # PX4's GCS link ("normal" mode) streams less than the onboard one: here at most 10 Hz per message
        self.links = [
            _LinkState(link, MessageScheduler(rates_hz if i == 0 else {k: min(v, 10.0) for k, v in rates_hz.items()}))
            for i, link in enumerate(links)
        ]
        self.mocap = mocap
        self.last_setpoint_wall_s: float | None = None
        self.last_setpoint_ms: int = -1
        self.missed_deadlines = 0
        self.consecutive_misses = 0
        self.setpoints_received = 0
        self.gripper_closed = True
        self._vision_warn_next_s = -math.inf
        self.statustexts: deque[StatusText] = deque(maxlen=1000)  # the latest texts, for tests and tools
        self._demand = None
        self._mocap_next_event_s = getattr(mocap, "next_event_time_s", -math.inf)
        options = getattr(mocap, "options", None)
        #: mocap capture period and latency (simulated s): how far ahead of the tick a setpoint may be stamped
        #: and still answer it (lockstep), and how old the app's vision estimate may be (_check_vision)
        self.mocap_period_s = 1.0 / options.rate_hz if options is not None else 0.01
        self.mocap_latency_s = float(options.latency_s) if options is not None else 0.0
        self.answer_lead_ms = math.ceil(1000.0 * self.mocap_period_s - 1e-9)
        # the true position at the last steps, for the vision check at the odometry's own time
        self._truth: deque[tuple[float, float, float, float]] = deque(maxlen=self._truth_steps(1e-3))

    def _truth_steps(self, dt_s: float) -> int:
        """History length (steps of ``dt_s``) covering the mocap latency, one capture period and a margin."""
        return max(64, math.ceil((self.mocap_latency_s + self.mocap_period_s + 0.25) / dt_s))

    def set_timing(self, physics_dt_s: float, sync_rate_hz: float | None = None) -> None:
        """The loop's step and, for a vehicle without mocap, its sync rate (``[sim] mocap_rate_hz``)."""
        if self.mocap is None and sync_rate_hz is not None:
            self.mocap_period_s = 1.0 / sync_rate_hz
            self.answer_lead_ms = math.ceil(1000.0 * self.mocap_period_s - 1e-9)
        self._truth = deque(self._truth, maxlen=self._truth_steps(physics_dt_s))

    # messages ---------------------------------------------------------------------

    def poll(self, t_s: float, wall_s: float) -> None:
        """Handle every message waiting on the links."""
        ap = self.autopilot
        for ls in self.links:
            for msg in ls.link.receive():
                kind = msg.get_type()
                if kind == "SET_ATTITUDE_TARGET":
                    # PX4 takes it for its system and component, or for 0 (handle_message_set_attitude_target)
                    if msg.target_system not in (0, ap.params.system_id) or msg.target_component not in (0, 1):
                        continue
                    sp = decode_attitude_target(msg)
                    ap.handle_attitude_target(t_s, sp)
                    # else dropped (no offboard signal, e.g. a NaN field): no answer; and one stamped further
                    # ahead than a mocap period answers no tick either (it still flies: see the contract)
                    now_ms = time_boot_ms(t_s)
                    if ap.last_setpoint is sp and sp.time_boot_ms <= now_ms + self.answer_lead_ms:
                        self.last_setpoint_wall_s = wall_s
                        # it answers ticks up to its stamp but none after its arrival (not yet captured then)
                        answers_ms = sp.time_boot_ms if sp.time_boot_ms < now_ms else now_ms
                        if answers_ms > self.last_setpoint_ms:
                            self.last_setpoint_ms = answers_ms
                    self.setpoints_received += 1
                elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                    if not self._command_for_us(msg):
                        continue
                    ap.handle_command(t_s, decode_command(msg))
                    self._dispatch(t_s, ls)
                elif kind == "ODOMETRY":
                    odom = decode_odometry(msg)
                    ap.handle_odometry(t_s, odom)
                    self._check_vision(t_s, odom)
                elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                    if msg.target_system not in (0, ap.params.system_id):
                        continue
                    self._param(ls, msg)
                elif kind == "MISSION_REQUEST_LIST":
                    # no mission support: an empty plan of the asked type, so GCSs stop asking
                    if msg.target_system in (0, ap.params.system_id):
                        ls.link.send(
                            ls.link.mav.mission_count_encode(
                                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
                            )
                        )
                elif kind == "TIMESYNC":
                    if msg.tc1 == 0:  # a request: answer with our (simulated) clock, as PX4 does with its own
                        ls.link.send(ls.link.mav.timesync_encode(int(round(t_s * 1e9)), msg.ts1))
                elif kind == "PING":
                    if msg.target_system == 0:
                        ls.link.send(
                            ls.link.mav.ping_encode(
                                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                            )
                        )
        self._dispatch(t_s, None)

    #: commands PX4 also takes broadcast (target_system 0, any component); REQUEST_PROTOCOL_VERSION
    #: and REQUEST_AUTOPILOT_CAPABILITIES (``MavlinkReceiver::evaluate_target_ok``)
    BROADCAST_COMMANDS = frozenset({519, 520})

    def _command_for_us(self, msg) -> bool:
        """PX4's addressing of a command: to our system id and to our component or all (0); a broadcast
        (target_system 0) only for :attr:`BROADCAST_COMMANDS`, so a broadcast arm arms no vehicle."""
        if int(msg.command) in self.BROADCAST_COMMANDS:
            return msg.target_system in (0, self.autopilot.params.system_id)
        return msg.target_system == self.autopilot.params.system_id and msg.target_component in (0, 1)

    VISION_MISMATCH_M = 0.3

    def _check_vision(self, t_s: float, odom) -> None:
        """Warn (STATUSTEXT, at most every 5 s) when the app's vision position is far from the vehicle:
        the usual cause is a frame mix-up (ENU sent as NED, or a different origin).

        The estimate is compared with the true position at its own time (``time_usec``, simulated time as
        all of the stub's clocks): an app estimating from mocap poses is behind by the mocap latency,
        which is no mismatch. A time stamp outside the recent history (another clock) is given the benefit
        of the doubt over the mocap latency and one capture period: the closest the truth came then."""
        p = odom.position_ned_m
        if not np.all(np.isfinite(p)):
            return
        err = self._vision_error(t_s, odom.time_usec * 1e-6, float(p[1]), float(p[0]), -float(p[2]))
        if err > self.VISION_MISMATCH_M and t_s >= self._vision_warn_next_s:
            self._vision_warn_next_s = t_s + 5.0
            text = StatusText(4, f"Vision position {err:.2f} m from the vehicle: check the frame (world NED)")
            self.statustexts.append(text)
            for ls in self.links:
                for m in statustext_messages(ls.link.mav, text.severity, text.text):
                    ls.link.send(m)

    def _vision_error(self, t_s: float, t_odom_s: float, x: float, y: float, z: float) -> float:
        """Distance (m) of the ENU position ``(x, y, z)`` stamped ``t_odom_s`` from the true position then."""
        c = self.quad.state_floats()
        now = (self.quad.t_s, c[0], c[1], c[2])
        hist = self._truth
        oldest = hist[0][0] if hist else now[0]
        eps = 1e-9
        if oldest - eps <= t_odom_s <= now[0] + eps:
            # the truth at the last step at or before the estimate's time
            for tt, px, py, pz in (now, *reversed(hist)):
                if tt <= t_odom_s + eps:
                    return math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
        t_lo = now[0] - self.mocap_latency_s - self.mocap_period_s
        best = math.inf
        for tt, px, py, pz in (now, *reversed(hist)):
            if tt < t_lo - eps:
                break
            best = min(best, math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2))
        return best

    def _param(self, ls: _LinkState, msg) -> None:
        """The parameter protocol for the autopilot's PX4 parameters (bytewise encoding, as PX4)."""
        ap = self.autopilot
        names = ap.PARAM_NAMES
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            todo = list(names)
        else:
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            pid = pid.rstrip("\x00")
            if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
                if msg.param_index >= len(names):
                    return
                pid = names[msg.param_index]
            if pid not in names:
                return  # PX4 stays silent for an unknown parameter
            if kind == "PARAM_SET":
                value = msg.param_value
                if pid in ap.PARAM_INT and msg.param_type == mavlink2.MAV_PARAM_TYPE_INT32:
                    value = struct.unpack("<i", struct.pack("<f", value))[0]
                ap.set_param(pid, float(value))
            todo = [pid]
        for pid in todo:
            v = ap.param_value(pid)
            if pid in ap.PARAM_INT:
                wire = struct.unpack("<f", struct.pack("<i", int(v)))[0]
                ptype = mavlink2.MAV_PARAM_TYPE_INT32
            else:
                wire, ptype = float(v), mavlink2.MAV_PARAM_TYPE_REAL32
            ls.link.send(ls.link.mav.param_value_encode(pid.encode(), wire, ptype, len(names), names.index(pid)))

    def _dispatch(self, t_s: float, origin: _LinkState | None) -> None:
        """Send what the autopilot produced: ACKs to the link of the command, texts to all."""
        for item in self.autopilot.drain():
            if isinstance(item, CommandAck):
                ls = origin or self.links[0]
                ls.link.send(
                    ls.link.mav.command_ack_encode(
                        item.command, int(item.result), 0, 0, item.target_system, item.target_component
                    )
                )
            elif isinstance(item, StatusText):
                self.statustexts.append(item)
                for ls in self.links:
                    for m in statustext_messages(ls.link.mav, item.severity, item.text):
                        ls.link.send(m)
            elif isinstance(item, MessageRequest):
                ls = origin or self.links[0]
                name = MESSAGE_NAMES_BY_ID.get(item.message_id)
                if name is not None:
                    m = encode_telemetry(ls.link.mav, name, self.snapshot(t_s))
                    if m is not None:
                        ls.link.send(m)
            elif isinstance(item, MessageInterval):
                ls = origin or self.links[0]
                name = MESSAGE_NAMES_BY_ID.get(item.message_id)
                if name is not None:
                    ls.scheduler.set_interval_us(name, item.interval_us, t_s)
            elif isinstance(item, GripperAction):
                # the physics closes the gripper by itself on contact (sitl_stub.physics);
                # the command is recorded for the telemetry and the log
                self.gripper_closed = item.grab

    # telemetry -------------------------------------------------------------------------

    def snapshot(self, t_s: float) -> TelemetrySnapshot:
        s: VehicleState = self.quad.state
        ap = self.autopilot
        bat = self.quad.battery
        sp = ap.last_setpoint
        target_q = self.inner.last_attitude_q_enu_flu
        target_rate = self.inner.last_body_rate_flu_rad_s
        thrust_norm = self.thrust_model.newtons_to_normalized(self.inner.last_thrust_n)
        mask = sp.type_mask if (sp is not None and ap.nav_state.name == "OFFBOARD") else 0
        return TelemetrySnapshot(
            t_s=t_s,
            position_enu_m=s.position_enu_m,
            velocity_enu_m_s=s.velocity_enu_m_s,
            attitude_q_enu_flu=s.attitude_q_enu_flu,
            omega_flu_rad_s=s.omega_flu_rad_s,
            home_enu_m=ap.home_enu_m,
            custom_mode=ap.custom_mode,
            base_mode=ap.base_mode,
            system_status=ap.system_status,
            landed_state=int(ap.landed_state),
            vision_ok=ap.vision_ok,
            vision_seen=ap.last_vision is not None,
            prearm_ok=ap.prearm_ok(t_s),
            battery_voltage_v=bat.voltage_v,
            battery_current_a=bat.current_a,
            battery_remaining=bat.remaining,
            target_q_enu_flu=target_q,
            target_body_rate_flu_rad_s=target_rate,
            target_thrust_normalized=thrust_norm,
            target_type_mask=mask,
            origin_lat_deg=ap.params.origin_lat_deg,
            origin_lon_deg=ap.params.origin_lon_deg,
            origin_alt_m=ap.params.origin_alt_m,
        )

    def send_telemetry(self, t_s: float) -> None:
        snap = None
        for ls in self.links:
            if t_s + 1e-6 < ls.scheduler.next_due_s:  # the common case: nothing due on this link
                continue
            for name in ls.scheduler.due(t_s):
                if snap is None:
                    snap = self.snapshot(t_s)
                fast = telemetry_payload(name, snap)  # the frequent ones packed without pymavlink's objects
                if fast is not None and ls.link.send_payload(*fast):
                    continue
                m = encode_telemetry(ls.link.mav, name, snap)
                if m is not None:
                    ls.link.send(m)

    # control and physics ----------------------------------------------------------------

    def publish_mocap(self, t_s: float) -> float | None:
        """Hand the true pose to the mocap publisher; the newest capture time it published, if any.

        A publisher with ``next_event_time_s`` (:class:`sitl_stub.mocap.MocapPublisher`) is called
        only from that time on, so the pose (and the state it comes from) is built only for the
        ticks that capture or publish; a sink without it gets every tick.
        """
        mocap = self.mocap
        if mocap is None:
            return None
        if t_s < self._mocap_next_event_s:  # the common case, ~4 steps in 5 at 200 Hz
            return None
        x = self.quad.state_floats()
        dropouts_before = self._mocap_dropouts()
        published = mocap.on_tick(t_s, Pose(t_s, np.array(x[0:3]), np.array(x[6:10])))
        # the publisher's next event changes only in on_tick: read once per call, not per step
        self._mocap_next_event_s = getattr(mocap, "next_event_time_s", -math.inf)
        if not published:
            return None
        if self._mocap_dropouts() != dropouts_before:
            return None  # a lost capture published as NaN: the app cannot answer it, so no sync point
        return max(published)

    def _mocap_dropouts(self) -> int:
        mocap = self.mocap
        d = getattr(mocap, "dropouts", None)
        if d is not None:
            return d
        stats = getattr(mocap, "stats", None)
        return stats().dropouts if stats is not None else 0

    def step(self, dt_s: float) -> None:
        """One physics step: autopilot demand -> inner-loop wrench -> physics."""
        quad = self.quad
        t_s = quad.t_s
        x = quad.state_floats()  # plain floats on the per-step path (a VehicleState costs ~5 us)
        self._truth.append((t_s, x[0], x[1], x[2]))
        yaw = frames.yaw_from_quat(x[6:10])
        demand = self.autopilot.update(t_s, x[0:3], x[3:6], yaw, quad.landed)
        self._demand = demand
        inner_input = self.inner.kernel_input(demand)  # offboard attitude + se3: eq. (59) and physics compiled
        if inner_input is not None and quad.step_attitude(dt_s, inner_input):
            return
        w = self.inner.wrench_floats(dt_s, t_s, x, demand)
        if w is None:
            quad.step(dt_s, _MOTORS_OFF)
        else:
            quad.step_wrench(dt_s, w[0], w[1])

    def answered(self, capture_ms: int) -> bool:
        return self.last_setpoint_ms >= capture_ms

    def streaming(self, wall_s: float, window_s: float) -> bool:
        return self.last_setpoint_wall_s is not None and wall_s - self.last_setpoint_wall_s < window_s

    def close(self) -> None:
        for ls in self.links:
            ls.link.close()
        close = getattr(self.mocap, "close", None)
        if callable(close):
            close()


# --- the loop ------------------------------------------------------------------------------------


class Simulation:
    """Run one or more :class:`VehicleSim` in real time or lockstep.

    Args:
        vehicles: the instances.
        sim: loop timing.
        lockstep: lockstep (True) or real time (False).
        speed: real-time factor target (real time), or pacing when no client streams (lockstep).
    """

    def __init__(self, vehicles: list[VehicleSim], sim: SimParams, lockstep: bool, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError("speed must be > 0")
        self.vehicles = vehicles
        self.sim = sim
        self.lockstep = lockstep
        self.speed = speed
        self.t_s = float(vehicles[0].quad.state.t_s) if vehicles else 0.0
        self.steps = 0
        self.stopped = False
        self._status_next = 0.0
        self._rtf_wall0 = time.monotonic()
        self._rtf_t0 = self.t_s
        self._pace: tuple[float, float] | None = None
        self.rtf = 0.0
        self.status_stream = sys.stderr if sys.stderr.isatty() else None
        self._sync_every = max(1, round(1.0 / (sim.mocap_rate_hz * sim.physics_dt_s)))
        for v in vehicles:
            v.set_timing(sim.physics_dt_s, sim.mocap_rate_hz)
        self._fds = [ls.link.fileno() for v in vehicles for ls in v.links]
        self._poll_next_wall_s = -math.inf
        self.resources: list = []  # closed by close() (e.g. the shared Zenoh session)

    @property
    def missed_deadlines(self) -> int:
        return sum(v.missed_deadlines for v in self.vehicles)

    def stop(self, *_args) -> None:
        self.stopped = True

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGINT, self.stop)
        signal.signal(signal.SIGTERM, self.stop)

    def _wait_io(self, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        try:
            select.select(self._fds, [], [], timeout_s)
        except (InterruptedError, ValueError):
            pass

    #: wall time between two reads of the MAVLink sockets outside sync points and waits, s
    POLL_INTERVAL_S = 1e-3

    def _poll_all(self, wall_s: float) -> None:
        self._poll_next_wall_s = wall_s + self.POLL_INTERVAL_S
        for v in self.vehicles:
            v.poll(self.t_s, wall_s)

    def step(self) -> None:
        """One physics step: mocap, messages, telemetry, wait or pace, physics."""
        t = self.t_s
        sync: list[tuple[VehicleSim, int]] = []
        clock_sync = self.steps % self._sync_every == 0
        for v in self.vehicles:
            c = v.publish_mocap(t)
            if c is None and v.mocap is None and clock_sync:
                c = t
            if c is not None:
                sync.append((v, time_boot_ms(c) - 1))
        now = time.monotonic()
        if sync or now >= self._poll_next_wall_s:
            # between sync points nothing waits for a message, so the sockets are read once per
            # POLL_INTERVAL_S of wall time rather than at every step (a recvfrom that finds nothing
            # costs microseconds per link); a sync point always reads them, before its wait
            self._poll_all(now)
        for v in self.vehicles:
            v.send_telemetry(t)
        if self.lockstep and sync:
            self._lockstep_wait(t, sync)
        elif not self.lockstep or not self._engaged(now):
            self._pace_to(t)
        dt = self.sim.physics_dt_s
        for v in self.vehicles:
            v.step(dt)
        self.steps += 1
        self.t_s = float(self.vehicles[0].quad.t_s)
        if self.steps % 16 == 0:
            self._status()

    def _engaged(self, wall_s: float) -> bool:
        window = self.sim.lockstep_stream_window_s
        for v in self.vehicles:  # a loop, not any(generator): this runs at every step between sync points
            if v.streaming(wall_s, window):
                return True
        return False

    def _pace_to(self, t: float) -> None:
        """Hold simulated time ``t`` until wall time ``wall0 + (t - t0) / speed``."""
        now = time.monotonic()
        if self._pace is None:
            self._pace = (now, t)
        wall0, t0 = self._pace
        target = wall0 + (t - t0) / self.speed
        if now - target > 0.5:  # fell far behind (overload, debugger): re-anchor, do not sprint
            self._pace = (now, t)
            return
        while not self.stopped and target - now > 2e-4:
            self._wait_io(target - now)
            now = time.monotonic()
            self._poll_all(now)

    #: after this many missed deadlines in a row a vehicle's setpoints evidently do not follow the
    #: contract (e.g. MAVSDK's own clock): the loop stops waiting for it until it answers again
    LOCKSTEP_GIVE_UP_MISSES = 20

    def _lockstep_wait(self, t: float, sync: list[tuple["VehicleSim", int]]) -> None:
        now = time.monotonic()
        window = self.sim.lockstep_stream_window_s
        pending = []
        for v, ms in sync:
            if v.answered(ms):
                v.consecutive_misses = 0
            elif v.streaming(now, window) and v.consecutive_misses < self.LOCKSTEP_GIVE_UP_MISSES:
                pending.append((v, ms))
        if not pending:
            if not any(
                v.streaming(now, window) and v.consecutive_misses < self.LOCKSTEP_GIVE_UP_MISSES for v in self.vehicles
            ):
                self._pace_to(t)
            return
        self._pace = None  # idle pacing restarts from here when the stream stops
        deadline = now + self.sim.lockstep_answer_timeout_s
        while not self.stopped:
            pending = [(v, ms) for v, ms in pending if not v.answered(ms)]
            for v, ms in sync:
                if v.answered(ms):
                    v.consecutive_misses = 0
            if not pending:
                return
            now = time.monotonic()
            if now >= deadline:
                for v, _ in pending:
                    v.missed_deadlines += 1
                    v.consecutive_misses += 1
                    if v.consecutive_misses == self.LOCKSTEP_GIVE_UP_MISSES:
                        print(
                            f"sitl_stub: vehicle {v.index}: {v.consecutive_misses} lockstep deadlines missed in a row; "
                            "not waiting for it until a setpoint answers a pose (time_boot_ms = pose time)",
                            file=sys.stderr,
                        )
                return
            self._wait_io(deadline - now)
            self._poll_all(time.monotonic())

    def run(self, duration_s: float | None = None) -> None:
        """Step until stopped (signal, :meth:`stop`) or ``duration_s`` of simulated time."""
        t_end = None if duration_s is None else self.t_s + duration_s
        self._rtf_wall0, self._rtf_t0 = time.monotonic(), self.t_s
        while not self.stopped and (t_end is None or self.t_s < t_end - 1e-9):
            self.step()
        self._status(force=True)
        if self.status_stream is not None:
            self.status_stream.write("\n")
            self.status_stream.flush()

    def _status(self, force: bool = False) -> None:
        now = time.monotonic()
        if now < self._status_next and not force:
            return
        self._status_next = now + self.sim.status_interval_s
        elapsed = now - self._rtf_wall0
        if elapsed > 0:
            self.rtf = (self.t_s - self._rtf_t0) / elapsed
        if self.status_stream is None:
            return
        parts = [f"t={self.t_s:8.2f}s RTF={self.rtf:5.2f}x"]
        if self.lockstep:
            parts.append(f"missed={self.missed_deadlines}")
        for v in self.vehicles[:4]:
            ap = v.autopilot
            p = v.quad.state.position_enu_m
            parts.append(
                f"v{v.index} {ap.nav_state.label:<12} {'ARMED' if ap.armed else 'disarmed'}"
                f" pos=({p[0]:+6.2f},{p[1]:+6.2f},{p[2]:+6.2f})"
            )
        if len(self.vehicles) > 4:
            parts.append(f"(+{len(self.vehicles) - 4} more)")
        self.status_stream.write("\r" + "  ".join(parts) + "\x1b[K")
        self.status_stream.flush()

    def stats(self) -> dict:
        """Run statistics: simulated and wall time, overall real-time factor, missed deadlines."""
        wall = time.monotonic() - self._rtf_wall0
        sim_time = self.t_s - self._rtf_t0
        return {
            "sim_time_s": sim_time,
            "wall_s": wall,
            "rtf": sim_time / wall if wall > 0 else None,
            "steps": self.steps,
            "physics_dt_s": self.sim.physics_dt_s,
            "lockstep": self.lockstep,
            "missed_deadlines": self.missed_deadlines,
            "setpoints_received": sum(v.setpoints_received for v in self.vehicles),
        }

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
        for r in self.resources:
            r.close()
        self.resources.clear()


def build_vehicle(
    index: int,
    vehicle: VehicleParams,
    config: SitlConfig,
    ports: PortPlan,
    quad,
    mocap: MocapSink | None = None,
    signing_key: bytes | None = None,
    system_id: int | None = None,
) -> VehicleSim:
    """Wire one :class:`VehicleSim`: thrust model, autopilot at the physics' start, links."""
    p = ports.for_instance(index)
    sysid = system_id if system_id is not None else config.autopilot.system_id + index
    ap_params = replace(config.autopilot, system_id=sysid)
    thrust_model = ThrustModel.from_config(vehicle)
    s0 = quad.state
    autopilot = Autopilot(
        ap_params,
        thrust_model.normalized_to_newtons,
        s0.position_enu_m,
        frames.yaw_from_quat(s0.attitude_q_enu_flu),
        frozenset(MESSAGE_NAMES_BY_ID),
    )
    inner = InnerLoop(vehicle, config.inner_loop, config.position_loop)
    links = [UdpLink("onboard", p.onboard_local, p.onboard_remote, sysid, 1, p.bind_host, p.remote_host, signing_key)]
    if ports.gcs_local >= 0:
        links.append(UdpLink("gcs", p.gcs_local, p.gcs_remote, sysid, 1, p.bind_host, p.remote_host, signing_key))
    return VehicleSim(index, vehicle, quad, autopilot, inner, thrust_model, links, config.rates_hz, mocap)


def mocap_factory(
    zenoh_config: str,
    key_prefix: str | None,
    mocap_config: str | None,
    vehicle_name: str,
    seed: int,
    listen_endpoints: list[str] | None = None,
):
    """``(factory, session)``: ``factory(i)`` makes instance i's :class:`sitl_stub.mocap.MocapPublisher`.

    One Zenoh session (``[sim]`` side of ``configs/zenoh/<zenoh_config>.toml``) serves every
    vehicle. Instance 0 publishes as ``vehicle_name``, instance i > 0 as ``<vehicle_name>_<i>``.
    The mocap options come from ``mocap_config`` (``configs/mocap/``) or the defaults; the
    seed of instance i is ``seed + i``.
    """
    from offboard.zenoh_config import load_zenoh_config  # noqa: PLC0415
    from sitl_stub import mocap as mocap_mod  # noqa: PLC0415
    from sitl_stub import zenoh_io  # noqa: PLC0415

    zc = load_zenoh_config(zenoh_config, role="sim")
    if listen_endpoints:
        zc = replace(zc, listen_endpoints=tuple(listen_endpoints))
    prefix = key_prefix or zc.key_prefix
    base = (
        mocap_mod.load_mocap_options(mocap_config, ros2=zc.ros2, seed=seed)
        if mocap_config
        else mocap_mod.MocapOptions(seed=seed, ros2=zc.ros2)
    )
    import zenoh  # noqa: PLC0415

    try:
        session = zenoh_io.open_session(zc)
    except zenoh.ZError as e:
        raise ConfigError(
            f"cannot open the Zenoh session (listen {list(zc.listen_endpoints)}): {e}; another simulator "
            "running? use --zenoh-listen ENDPOINT or --no-mocap"
        ) from None

    def make(i: int):
        name = vehicle_name if i == 0 else f"{vehicle_name}_{i}"
        return mocap_mod.MocapPublisher(session, name, replace(base, seed=base.seed + i), prefix)

    return make, session
