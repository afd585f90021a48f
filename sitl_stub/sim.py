"""The simulation loop: physics + PX4-like autopilot + MAVLink links + mocap, for N vehicles.

Time base: simulated time ``t_s`` advances by fixed physics steps ``physics_dt_s``,
grouped into **ticks** of ``1 / mocap_rate_hz`` (one mocap pose per vehicle per
tick). At every tick the loop (1) publishes each vehicle's mocap pose captured
at the tick time, (2) handles the MAVLink messages that arrived and sends the
telemetry that is due (``time_boot_ms`` = simulated time), (3) waits or paces as
the mode says, (4) runs the physics steps up to the next tick, each with the
autopilot's demand and the inner loop's wrench.

Real-time mode (``--realtime``, default): simulated time follows the wall
clock times ``speed``.

Lockstep mode (``--lockstep``), the contract with the app:

* The tick with time ``t_k`` is **answered** by a vehicle when a
  SET_ATTITUDE_TARGET has arrived for it (on any of its links) whose
  ``time_boot_ms >= round(1000 * c_k) - 1`` (1 ms of slack for the sender's
  rounding), where ``c_k`` is the capture time of the
  pose published at that tick (``t_k`` minus the mocap publisher's nominal
  latency). An app that stamps each setpoint with the timestamp of the pose it
  answers, as DESIGN.md's tick does, satisfies it. A MAVLink-only client can
  instead echo the ``time_boot_ms`` of the ATTITUDE_QUATERNION sent at the tick
  (telemetry is sent right after the pose is published, stamped ``t_k``).
* The loop advances past a tick only when every **streaming** vehicle has
  answered it, or when ``lockstep_answer_timeout_s`` of wall time has passed,
  which is counted as a *missed deadline* for each vehicle still silent.
* A vehicle is streaming while it received a SET_ATTITUDE_TARGET within the last
  ``lockstep_stream_window_s`` of wall time. When no vehicle streams (before
  offboard starts, after the app stops) the loop does not wait for answers and
  advances at ``speed`` times real time, so it never hangs.
* Everything simulated is seeded (``--seed``: physics disturbances and mocap
  noise); given the same messages at the same ticks, a run is repeated exactly.
"""

from __future__ import annotations

import math
import select
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from offboard import frames
from offboard.config import CONFIG_DIR, ConfigError, Table, VehicleParams, load_toml, load_vehicle, resolve_config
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
    AttitudeDemand,
    Autopilot,
    AutopilotParams,
    CommandAck,
    GripperAction,
    MessageInterval,
    MessageRequest,
    PositionDemand,
    RateDemand,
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
    load_signing_key,
    mavlink2,
    time_boot_ms,
)

__all__ = ["SimParams", "PortPlan", "SitlConfig", "load_sitl_config", "VehicleSim", "Simulation", "MocapSink"]


# --- configuration ---------------------------------------------------------------------


@dataclass(frozen=True)
class SimParams:
    """Loop timing (``[sim]`` table).

    Attributes:
        physics_dt_s: physics and inner-loop step, s.
        mocap_rate_hz: ticks per simulated second (one mocap pose per tick), Hz.
        lockstep_answer_timeout_s: wall time to wait for a tick's answer, s.
        lockstep_stream_window_s: a vehicle streams while its last setpoint is younger (wall), s.
        status_interval_s: period of the live status line (wall), s.
    """

    physics_dt_s: float = 0.002
    mocap_rate_hz: float = 100.0
    lockstep_answer_timeout_s: float = 0.05
    lockstep_stream_window_s: float = 0.5
    status_interval_s: float = 0.25

    @property
    def steps_per_tick(self) -> int:
        return max(1, round(1.0 / (self.mocap_rate_hz * self.physics_dt_s)))

    @property
    def tick_s(self) -> float:
        return self.steps_per_tick * self.physics_dt_s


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

    def on_tick(self, t_s: float, true_pose: Pose) -> None: ...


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
        mocap_latency_s: the publisher's nominal latency (for the lockstep contract), s.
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
        mocap_latency_s: float = 0.0,
    ) -> None:
        self.index = index
        self.vehicle = vehicle
        self.quad = quad
        self.autopilot = autopilot
        self.inner = inner
        self.thrust_model = thrust_model
        self.links = [_LinkState(link, MessageScheduler(rates_hz)) for link in links]
        self.mocap = mocap
        self.mocap_latency_s = mocap_latency_s
        self.last_setpoint_wall_s: float | None = None
        self.last_setpoint_ms: int = -1
        self.missed_deadlines = 0
        self.setpoints_received = 0
        self.gripper_closed = True
        self.statustexts: list[StatusText] = []
        self._demand = None

    # messages ---------------------------------------------------------------------

    def poll(self, t_s: float, wall_s: float) -> None:
        """Handle every message waiting on the links."""
        ap = self.autopilot
        for ls in self.links:
            for msg in ls.link.receive():
                kind = msg.get_type()
                if kind == "SET_ATTITUDE_TARGET":
                    if msg.target_system not in (0, ap.params.system_id):
                        continue
                    ap.handle_attitude_target(t_s, decode_attitude_target(msg))
                    self.last_setpoint_wall_s = wall_s
                    self.last_setpoint_ms = max(self.last_setpoint_ms, int(msg.time_boot_ms))
                    self.setpoints_received += 1
                elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                    if msg.target_system not in (0, ap.params.system_id):
                        continue
                    if msg.target_component not in (0, 1):
                        continue
                    ap.handle_command(t_s, decode_command(msg))
                    self._dispatch(t_s, ls)
                elif kind == "ODOMETRY":
                    ap.handle_odometry(t_s, decode_odometry(msg))
                elif kind == "PING":
                    if msg.target_system == 0:
                        ls.link.send(
                            ls.link.mav.ping_encode(
                                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                            )
                        )
        self._dispatch(t_s, None)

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
                    ls.link.send(ls.link.mav.statustext_encode(item.severity, item.text.encode()[:50], 0, 0))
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
            battery_voltage_v=bat.voltage_v,
            battery_current_a=bat.current_a,
            battery_remaining=bat.remaining,
            target_q_enu_flu=target_q,
            target_body_rate_flu_rad_s=target_rate,
            target_thrust_normalized=thrust_norm,
            target_type_mask=mask,
            home_lat_deg=ap.params.home_lat_deg,
            home_lon_deg=ap.params.home_lon_deg,
            home_alt_m=ap.params.home_alt_m,
        )

    def send_telemetry(self, t_s: float) -> None:
        snap = None
        for ls in self.links:
            for name in ls.scheduler.due(t_s):
                if snap is None:
                    snap = self.snapshot(t_s)
                m = encode_telemetry(ls.link.mav, name, snap)
                if m is not None:
                    ls.link.send(m)

    # control and physics ----------------------------------------------------------------

    def publish_mocap(self, t_s: float) -> None:
        if self.mocap is None:
            return
        s = self.quad.state
        self.mocap.on_tick(t_s, Pose(t_s, s.position_enu_m.copy(), s.attitude_q_enu_flu.copy()))

    def step(self, dt_s: float) -> None:
        """One physics step: autopilot demand -> inner-loop wrench -> physics."""
        s = self.quad.state
        yaw = frames.yaw_from_quat(s.attitude_q_enu_flu)
        demand = self.autopilot.update(s.t_s, s.position_enu_m, s.velocity_enu_m_s, yaw, self.quad.landed)
        self._demand = demand
        w = self.inner.wrench(dt_s, s, demand)
        if w is None:
            self.quad.step(dt_s, np.zeros(4))
        else:
            self.quad.step_wrench(dt_s, w[0], w[1])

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
        self.ticks = 0
        self.stopped = False
        self._status_next = 0.0
        self._rtf_wall0 = time.monotonic()
        self._rtf_t0 = self.t_s
        self.rtf = 0.0
        self.status_stream = sys.stderr if sys.stderr.isatty() else None

    def stop(self, *_args) -> None:
        self.stopped = True

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGINT, self.stop)
        signal.signal(signal.SIGTERM, self.stop)

    def _fds(self) -> list[int]:
        return [ls.link.fileno() for v in self.vehicles for ls in v.links]

    def _wait_io(self, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        try:
            select.select(self._fds(), [], [], timeout_s)
        except (InterruptedError, ValueError):
            pass

    def _poll_all(self, wall_s: float) -> None:
        for v in self.vehicles:
            v.poll(self.t_s, wall_s)

    def tick(self) -> None:
        """One tick: mocap, messages, telemetry, wait/pace, physics up to the next tick."""
        t = self.t_s
        for v in self.vehicles:
            v.publish_mocap(t)
        now = time.monotonic()
        self._poll_all(now)
        for v in self.vehicles:
            v.send_telemetry(t)
        if self.lockstep:
            self._lockstep_wait(t)
        else:
            self._realtime_wait(t)
        dt = self.sim.physics_dt_s
        for _ in range(self.sim.steps_per_tick):
            for v in self.vehicles:
                v.step(dt)
        self.ticks += 1
        self.t_s = float(self.vehicles[0].quad.state.t_s) if self.vehicles else t + self.sim.tick_s
        self._status()

    def _realtime_wait(self, t: float) -> None:
        # simulated time t is due at wall time wall0 + (t - t0) / speed
        if not hasattr(self, "_pace_wall0"):
            self._pace_wall0, self._pace_t0 = time.monotonic(), t
        target = self._pace_wall0 + (t - self._pace_t0) / self.speed
        while not self.stopped:
            now = time.monotonic()
            if now >= target:
                if now - target > 0.5:  # fell far behind (debugger, overload): re-anchor
                    self._pace_wall0, self._pace_t0 = now, t
                break
            self._wait_io(target - now)
            self._poll_all(time.monotonic())

    def _lockstep_wait(self, t: float) -> None:
        window = self.sim.lockstep_stream_window_s
        now = time.monotonic()
        streaming = [v for v in self.vehicles if v.streaming(now, window)]
        if not streaming:
            self._realtime_wait(t)
            return
        # engaged: forget the pacing anchor so idle pacing restarts from here later
        if hasattr(self, "_pace_wall0"):
            del self._pace_wall0
        deadline = now + self.sim.lockstep_answer_timeout_s
        while not self.stopped:
            waiting = [v for v in streaming if not v.answered(time_boot_ms(t - v.mocap_latency_s) - 1)]
            if not waiting:
                return
            now = time.monotonic()
            if now >= deadline:
                for v in waiting:
                    v.missed_deadlines += 1
                return
            self._wait_io(deadline - now)
            self._poll_all(time.monotonic())

    def run(self, duration_s: float | None = None) -> None:
        """Tick until stopped (signal, :meth:`stop`) or ``duration_s`` of simulated time."""
        t_end = None if duration_s is None else self.t_s + duration_s
        self._rtf_wall0, self._rtf_t0 = time.monotonic(), self.t_s
        while not self.stopped and (t_end is None or self.t_s < t_end - 1e-9):
            self.tick()
        if self.status_stream is not None:
            self.status_stream.write("\n")
            self.status_stream.flush()

    def _status(self) -> None:
        now = time.monotonic()
        if now < self._status_next:
            return
        self._status_next = now + self.sim.status_interval_s
        elapsed = now - self._rtf_wall0
        if elapsed > 0:
            self.rtf = (self.t_s - self._rtf_t0) / elapsed
        if self.status_stream is None:
            return
        parts = [f"t={self.t_s:8.2f}s RTF={self.rtf:5.2f}x"]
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

    def close(self) -> None:
        for v in self.vehicles:
            v.close()


def build_vehicle(
    index: int,
    vehicle: VehicleParams,
    config: SitlConfig,
    ports: PortPlan,
    quad,
    mocap: MocapSink | None = None,
    mocap_latency_s: float = 0.0,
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
        ap_params, thrust_model.normalized_to_newtons, s0.position_enu_m, frames.yaw_from_quat(s0.attitude_q_enu_flu)
    )
    inner = InnerLoop(vehicle, config.inner_loop, config.position_loop)
    links = [UdpLink("onboard", p.onboard_local, p.onboard_remote, sysid, 1, p.bind_host, p.remote_host, signing_key)]
    if ports.gcs_local >= 0:
        links.append(UdpLink("gcs", p.gcs_local, p.gcs_remote, sysid, 1, p.bind_host, p.remote_host, signing_key))
    return VehicleSim(index, vehicle, quad, autopilot, inner, thrust_model, links, config.rates_hz, mocap, mocap_latency_s)


def mocap_factory(zenoh_config: str, key_prefix: str | None, mocap_config: str | None, vehicle: VehicleParams, seed: int):
    """A function ``i -> (publisher, nominal latency s)`` opening one Zenoh session for all vehicles."""
    import importlib.util  # noqa: PLC0415

    if importlib.util.find_spec("sitl_stub.mocap") is None:
        raise ConfigError("sitl_stub.mocap is not available: run with --no-mocap")
    raise ConfigError("mocap wiring pending")
