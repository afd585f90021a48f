"""Real-time factor of the lockstep loop with a trivial hover client.

:func:`run` starts ``python -m sitl_stub --lockstep`` in a subprocess (its own
core: the client must not share the stub's interpreter lock), and plays the
app in this process: it arms and starts OFFBOARD with pymavlink, and answers every
mocap tick with one SET_ATTITUDE_TARGET (level attitude, thrust = hover thrust
+ a PD on altitude), stamped with the tick's capture time as the lockstep
contract asks (:mod:`sitl_stub.sim`). The client is kept lean, as the app's tick
would be: the pose is decoded with :mod:`offboard.wire` in the Zenoh callback,
the setpoint is packed by :class:`SetpointPacker` (pymavlink's layout and CRC, the
connection's sequence number: a real MAVLink 2 frame) and sent at once, and the
main thread parses no telemetry while the run is timed. Measured here: a Zenoh
callback answers faster than a FIFO channel drained by a blocked thread
(``zenoh_receive="fifo"``), and an express (unbatched) publisher gains nothing.

Two tick sources:

* ``"zenoh"``: the client subscribes to the stub's mocap poses on a loopback
  peer Zenoh session and answers each pose (the real app's path);
* ``"mavlink"``: no mocap; the client asks for ATTITUDE_QUATERNION at the sync
  rate and answers each one (``--no-mocap``).

The result dict: ``rtf`` (simulated s per wall s while the client streams),
``sim_time_s``, ``wall_s``, ``ticks_answered``, ``missed_deadlines`` (from the
stub's own count), the loop settings and the final altitude.

:func:`bench` adds the physics alone (:mod:`sitl_stub.bench_physics`) and takes medians;
:func:`main` is ``offboard bench sim [--json] [--seconds S]``, which prints the table, the
targets of issue 4 (physics >= 30x, lockstep >= 10x) and RotorPy's figure, and rewrites the
"Simulator" section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2_common  # noqa: E402

from offboard.config import load_vehicle  # noqa: E402
from offboard.control.thrust import ThrustModel  # noqa: E402

__all__ = ["run", "bench", "main"]

REPO = Path(__file__).resolve().parent.parent
_LEVEL = (1.0, 0.0, 0.0, 0.0)  # the hover client's attitude setpoint: level, NED/FRD


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class SetpointPacker:
    """SET_ATTITUDE_TARGET frames (MAVLink 2, unsigned) from a precomputed layout: the lean client's sender.

    The payload layout, CRC_EXTRA (49) and trailing-zero truncation are pymavlink's (the layout is
    taken from its message class, the CRC from its x25crc); the sequence number is that of the
    pymavlink connection ``mav`` (``mav.seq``, advanced here), so frames packed here and messages sent
    through pymavlink form one stream. About 3 us per frame instead of pymavlink's ~15 us (message
    object, header object, generic packing).
    """

    _MSG = mavlink2_common.MAVLink_set_attitude_target_message
    _PAYLOAD = _MSG.unpacker  # the wire order: time_boot_ms, q[4], 3 rates, thrust, target sys, comp, mask
    _HEADER = struct.Struct("<BBBBBBBHB")

    def __init__(self, mav) -> None:
        if mav.signing.sign_outgoing:
            raise ValueError("SetpointPacker packs unsigned frames only")
        self.mav = mav
        self._crc_extra = bytes([self._MSG.crc_extra])

    def pack(self, time_boot_ms: int, target_system: int, target_component: int, type_mask: int,
             q, roll_rate: float, pitch_rate: float, yaw_rate: float, thrust: float) -> bytes:  # fmt: skip
        """One frame (fields as ``set_attitude_target_encode``); takes the next sequence number."""
        payload = self._PAYLOAD.pack(time_boot_ms, q[0], q[1], q[2], q[3], roll_rate, pitch_rate, yaw_rate, thrust,
                                     target_system, target_component, type_mask)  # fmt: skip
        payload = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2: trailing zeros dropped, >= 1 byte kept
        mav = self.mav
        seq = mav.seq
        mav.seq = (seq + 1) % 256
        msg_id = self._MSG.id
        head = self._HEADER.pack(0xFD, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF,
                                 msg_id >> 16)  # fmt: skip
        crc = mavlink2_common.x25crc(head[1:] + payload + self._crc_extra).crc
        return head + payload + struct.pack("<H", crc)


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` (all its threads), s; ``None`` off Linux."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def run(
    duration_s: float = 10.0,
    transport: str = "zenoh",
    vehicle: str = "hummingbird",
    altitude_m: float = 1.0,
    timeout_s: float = 120.0,
    extra_args: tuple[str, ...] = (),
    zenoh_receive: str = "callback",
) -> dict:  # noqa: C901  (one linear script: start, connect, fly, stop)
    """Measure the lockstep real-time factor over ``duration_s`` of simulated flight.

    Args:
        duration_s: simulated time flown in OFFBOARD, s.
        transport: ``"zenoh"`` (answer mocap poses) or ``"mavlink"`` (answer ATTITUDE_QUATERNION).
        vehicle: vehicle config name.
        altitude_m: hover altitude of the client's PD, m above the start.
        timeout_s: wall-time bound of the whole run, s.
        extra_args: more ``python -m sitl_stub`` arguments.
        zenoh_receive: how the client takes the poses: ``"callback"`` (Zenoh calls it on its own
            thread) or ``"fifo"`` (a FIFO channel and a thread blocked on it).
    """
    if transport not in ("zenoh", "mavlink"):
        raise ValueError(f"transport must be 'zenoh' or 'mavlink', got {transport!r}")
    if zenoh_receive not in ("callback", "fifo"):
        raise ValueError(f"zenoh_receive must be 'callback' or 'fifo', got {zenoh_receive!r}")
    params = load_vehicle(vehicle)
    thrust_model = ThrustModel.from_config(params)
    hover = thrust_model.hover_normalized(params.hover_thrust_n)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="common")
    client_port = conn.port.getsockname()[1]
    args = [
        sys.executable, "-m", "sitl_stub", "--lockstep", "--vehicle", vehicle,
        "--onboard-port", "0", "--onboard-remote-port", str(client_port), "--gcs-port", "-1",
        "--print-ports", "--print-stats", "--speed", "4", *extra_args,
    ]  # fmt: skip
    endpoint = None
    prefix = f"bench{os.getpid()}"
    if transport == "zenoh":
        endpoint = f"tcp/127.0.0.1:{_free_tcp_port()}"
        args += ["--zenoh-listen", endpoint, "--key-prefix", prefix, "--vehicle-name", "bench"]
    else:
        args += ["--no-mocap"]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    session = None
    drain_thread: threading.Thread | None = None
    deadline = time.monotonic() + timeout_s
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        if not ready or not proc.stdout.readline():
            raise RuntimeError(f"sitl_stub did not start: {proc.stderr.read() if proc.poll() is not None else ''}")
        if conn.wait_heartbeat(timeout=10) is None:
            raise RuntimeError("no HEARTBEAT from sitl_stub")
        lock = threading.Lock()
        wake = threading.Event()  # the main thread sleeps on it; the answers set it at each milestone
        packer = SetpointPacker(conn.mav)
        sock, stub_addr = conn.port, next(iter(conn.clients))  # where the stub's HEARTBEAT came from
        state = {"z0": None, "z": None, "z_prev": None, "t_prev": None, "answered": 0, "t_first": None,
                 "wall_first": None, "t_last": None, "wall_last": None, "mark_cpu": False, "cpu_first": None,
                 "started": False}  # fmt: skip

        def answer(t_s: float, z: float) -> None:
            """One setpoint for the tick at ``t_s`` (s), altitude ``z`` (m, ENU): level attitude, hover
            thrust + PD on altitude, sent at once as a MAVLink 2 frame packed by :class:`SetpointPacker`."""
            with lock:
                if state["z0"] is None:
                    state["z0"] = z
                vz = 0.0
                if state["t_prev"] is not None and t_s > state["t_prev"]:
                    vz = (z - state["z_prev"]) / (t_s - state["t_prev"])
                state["z_prev"], state["t_prev"], state["z"] = z, t_s, z
                err = state["z0"] + altitude_m - z
                c = min(max(hover * (1.0 + 0.8 * err - 0.6 * vz), 0.05), 0.95)
                sock.sendto(packer.pack(int(round(t_s * 1000)), 1, 1, 7, _LEVEL, 0.0, 0.0, 0.0, c), stub_addr)
                now = time.monotonic()
                if state["t_first"] is None:
                    state["t_first"], state["wall_first"] = t_s, now
                state["t_last"], state["wall_last"] = t_s, now
                if state["cpu_first"] is None and state["mark_cpu"]:
                    state["cpu_first"] = (_cpu_s(proc.pid), time.process_time())
                    state["mark_cpu"] = False
                state["answered"] += 1
                n = state["answered"]
                done = state["started"] and t_s - state["t_first"] >= duration_s
            if n == 6 or n == 11 or done:
                wake.set()

        if transport == "zenoh":
            import zenoh  # noqa: PLC0415

            from offboard.wire import WireError, decode_pose  # noqa: PLC0415
            from offboard.zenoh_config import ZenohConfig, mocap_pose_key  # noqa: PLC0415
            from sitl_stub.zenoh_io import open_session  # noqa: PLC0415

            def on_pose(sample) -> None:
                try:
                    p = decode_pose(bytes(sample.payload))
                except WireError:
                    return  # a NaN pose (dropout) or a bad payload: no answer, as the app would not tick
                answer(p.t_s, p.position_enu_m[2])

            session = open_session(ZenohConfig(connect_endpoints=(endpoint,), multicast_scouting=False))
            key = mocap_pose_key(prefix, "bench")
            if zenoh_receive == "callback":
                session.declare_subscriber(key, on_pose)
            else:  # a FIFO channel drained by a thread blocked in recv()
                sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(64))

                def drain() -> None:
                    try:
                        while True:
                            on_pose(sub.recv())
                    except Exception:  # noqa: BLE001  (the channel closes with the session)
                        return

                drain_thread = threading.Thread(target=drain, daemon=True)
                drain_thread.start()
        else:
            conn.mav.command_long_send(1, 1, 511, 0, 31, 10000, 0, 0, 0, 0, 0)
        # arm and start offboard once setpoints flow
        armed = started = False
        while time.monotonic() < deadline:
            if transport == "mavlink":
                m = conn.recv_match(type=["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"], blocking=True, timeout=0.5)
                if m is not None and m.get_type() == "LOCAL_POSITION_NED":
                    with lock:
                        state["z"] = -m.z
                elif m is not None:
                    answer(m.time_boot_ms / 1000.0, state["z"] if state["z"] is not None else 0.0)
            else:
                # the app's side needs nothing from the telemetry here: no parsing in this thread, which
                # would compete with the Zenoh callback for the interpreter lock (the socket just fills up)
                wake.wait(0.1)
                wake.clear()
            with lock:
                n = state["answered"]
                t_last, t_first = state["t_last"], state["t_first"]
            # sends hold the lock: the Zenoh callback thread sends setpoints with the same sequence counter
            if n > 5 and not armed:
                with lock:
                    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                armed = True
            if n > 10 and not started:
                with lock:
                    conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
                    state["t_first"], state["wall_first"] = state["t_last"], state["wall_last"]
                    state["mark_cpu"] = True  # the next answer starts the CPU-time window
                    state["started"] = True
                started = True
            if started and t_last is not None and t_last - state["t_first"] >= duration_s:
                break
        else:
            raise RuntimeError("bench timed out")
        stub_cpu_end, client_cpu_end = _cpu_s(proc.pid), time.process_time()
        with lock:
            sim_time = state["t_last"] - state["t_first"]
            wall = state["wall_last"] - state["wall_first"]
            result = {
                "transport": transport,
                "vehicle": vehicle,
                "sim_time_s": sim_time,
                "wall_s": wall,
                "rtf": sim_time / wall if wall > 0 else float("inf"),
                "ticks_answered": state["answered"],
                "stub_cpu_s": None,
                "client_cpu_s": None,
                "final_altitude_m": None if state["z"] is None else state["z"] - (state["z0"] or 0.0),
            }
            if state["cpu_first"] is not None:
                stub_cpu0, client_cpu0 = state["cpu_first"]
                if stub_cpu0 is not None and stub_cpu_end is not None:
                    result["stub_cpu_s"] = stub_cpu_end - stub_cpu0
                result["client_cpu_s"] = client_cpu_end - client_cpu0
        # stop the stub while still answering, so its end is no missed deadline
        proc.send_signal(signal.SIGTERM)
        stop_by = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < stop_by:
            m = conn.recv_match(type="ATTITUDE_QUATERNION", blocking=True, timeout=0.05)
            if m is not None and transport == "mavlink" and proc.poll() is None:
                answer(m.time_boot_ms / 1000.0, state["z"] or 0.0)
    finally:
        try:  # the stub first: whatever fails below, it must not outlive the bench
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                out, _ = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
        finally:
            if session is not None:
                try:
                    session.close()
                except Exception as e:  # noqa: BLE001  (a slow close must not hide the run's result or error)
                    print(f"bench_sim: closing the Zenoh session: {e}", file=sys.stderr)
            if drain_thread is not None:
                drain_thread.join(timeout=5.0)  # its recv() ends with the session; joined before exit
            conn.close()
    stats = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    if stats:
        result["missed_deadlines"] = stats[-1].get("missed_deadlines")
        result["physics_dt_s"] = stats[-1].get("physics_dt_s")
        result["stub_rtf_overall"] = stats[-1].get("rtf")
    return result


#: RotorPy's simulator as measured by the issue author (issue 4): 700 us per 2 ms step
ROTORPY_US_PER_STEP = 700.0
ROTORPY_STEP_S = 0.002
TARGET_PHYSICS_RTF = 30.0
TARGET_LOCKSTEP_RTF = 10.0


def _cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) clock ticks of all CPUs since boot (``/proc/stat``), ``None`` off Linux. Steal is
    time the hypervisor ran something else while this machine wanted the CPU."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        return fields[7], sum(fields[:8])
    except (OSError, ValueError, IndexError):
        return None


def _median(values: list[float | None]) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def bench(seconds_sim: float = 5.0, runs: int = 3, transport: str = "zenoh") -> dict:
    """(a) the physics alone at 1 kHz (:func:`sitl_stub.bench_physics.run`, one repeat per run)
    and (b) the lockstep loop with the hover client (:func:`run`), each ``runs`` times; medians.

    Returns a dict with ``physics`` and ``lockstep`` rows (``us_per_step``, ``rtf``,
    ``cpu_us_per_step``, ``cpu_rtf``: wall clock and process CPU time) and the raw runs.
    """
    from sitl_stub import bench_physics  # noqa: PLC0415

    phys_runs = [bench_physics.run(seconds_sim, repeats=1) for _ in range(runs)]
    step_s = phys_runs[0]["step_s"]
    rows = {}
    for key, prefix in (("physics", ""), ("physics_ideal", "ideal_")):
        us = _median([r[f"{prefix}us_per_step"] for r in phys_runs])
        cpu_us = _median([r[f"cpu_{prefix}us_per_step"] for r in phys_runs])
        rows[key] = {
            "us_per_step": us, "rtf": step_s / (us * 1e-6),
            "cpu_us_per_step": cpu_us, "cpu_rtf": step_s / (cpu_us * 1e-6),
        }  # fmt: skip
    loop_runs = [run(seconds_sim, transport) for _ in range(runs)]
    dt = loop_runs[0].get("physics_dt_s") or 0.001
    steps = [r["sim_time_s"] / dt for r in loop_runs]
    rows["lockstep"] = {
        "us_per_step": _median([r["wall_s"] / n * 1e6 for r, n in zip(loop_runs, steps)]),
        "rtf": _median([r["rtf"] for r in loop_runs]),
        "cpu_us_per_step": _median(
            [r["stub_cpu_s"] / n * 1e6 if r.get("stub_cpu_s") else None for r, n in zip(loop_runs, steps)]
        ),
        "cpu_rtf": _median([r["sim_time_s"] / r["stub_cpu_s"] if r.get("stub_cpu_s") else None for r in loop_runs]),
        "client_cpu_us_per_step": _median(
            [r["client_cpu_s"] / n * 1e6 if r.get("client_cpu_s") else None for r, n in zip(loop_runs, steps)]
        ),
        "missed_deadlines": sum(r.get("missed_deadlines") or 0 for r in loop_runs),
    }
    return {
        "seconds_sim": seconds_sim,
        "runs": runs,
        "transport": transport,
        "physics_step_s": step_s,
        "lockstep_physics_dt_s": dt,
        "rows": rows,
        "targets": {"physics_rtf": TARGET_PHYSICS_RTF, "lockstep_rtf": TARGET_LOCKSTEP_RTF},
        "rotorpy": {"us_per_step": ROTORPY_US_PER_STEP, "step_s": ROTORPY_STEP_S,
                    "rtf": ROTORPY_STEP_S / (ROTORPY_US_PER_STEP * 1e-6)},  # fmt: skip
        "physics_runs": phys_runs,
        "lockstep_runs": loop_runs,
    }


def _fmt(x: float | None, digits: str = ".1f") -> str:
    return "n/a" if x is None else format(x, digits)


def _table(result: dict) -> str:
    r = result["rows"]
    rp = result["rotorpy"]
    dt_ms = result["lockstep_physics_dt_s"] * 1e3
    lines = [
        "| run | us per step (wall) | RTF (wall) | us per step (CPU) | RTF (CPU) | target RTF |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    names = {
        "physics": ("physics alone, 1 kHz, default options", f">= {result['targets']['physics_rtf']:g}x"),
        "physics_ideal": ("physics alone, 1 kHz, ideal model", ""),
        "lockstep": (f"lockstep loop, {dt_ms:g} ms steps, hover client ({result['transport']})",
                     f">= {result['targets']['lockstep_rtf']:g}x"),
    }  # fmt: skip
    for key, (label, target) in names.items():
        row = r[key]
        lines.append(
            f"| {label} | {_fmt(row['us_per_step'])} | {_fmt(row['rtf'])}x | {_fmt(row['cpu_us_per_step'])} "
            f"| {_fmt(row['cpu_rtf'])}x | {target} |"
        )
    lines.append(
        f"| RotorPy simulator (issue author's figure) | {rp['us_per_step']:g} per {rp['step_s'] * 1e3:g} ms step "
        f"| {rp['rtf']:.1f}x | | | |"
    )
    return "\n".join(lines)


def _docs_body(result: dict) -> str:
    lk = result["rows"]["lockstep"]
    m = result["machine"]
    return f"""Written by `offboard bench sim` (`sitl_stub/bench_sim.py`): the physics alone
(`sitl_stub/bench_physics.py`: the Hummingbird near 1.5 m, rotor commands changing every step) and the
lockstep loop (`python -m sitl_stub --lockstep` in a subprocess, answered by a trivial hover client in
the benchmark's process: level attitude, hover thrust plus a PD on altitude, one SET_ATTITUDE_TARGET
per mocap pose over Zenoh, sent from the Zenoh callback as a frame packed with pymavlink's layout).
Real-time factor = simulated s per s; wall clock, and process CPU time
(the physics: this process; the lockstep loop: the stub process, all its threads). Medians of
{result['runs']} runs of {result['seconds_sim']:g} simulated s.

{_table(result)}

The lockstep row's wall time includes the client's round trip at every sync point (mocap at 200 Hz);
the hover client used {_fmt(lk['client_cpu_us_per_step'])} us of CPU per physics step;
missed deadlines: {lk['missed_deadlines']}.

Machine: {m['cpu']}, {m['cores']} cores (not pinned: the stub and the client need a core each),
{m['os']}, Python {m['python']}, numpy {m['numpy']}; {m['date']}; 1-minute load average
{result['load_average_1min']} when the run started and {result['load_average_1min_end']} at its end, and
{_fmt(result.get('steal_percent'))} % of the CPU time stolen by the hypervisor during the runs
(other work on the machine or its host inflates every row, the wall-clock ones most)."""


def main(argv: list[str] | None = None) -> int:
    """``offboard bench sim [--json] [--seconds S] [--runs N] [--transport zenoh|mavlink] [--no-docs]``."""
    ap = argparse.ArgumentParser(prog="offboard bench sim", description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run, s (default 5)")
    ap.add_argument("--runs", type=int, default=3, help="runs of each benchmark; medians reported (default 3)")
    ap.add_argument("--transport", choices=("zenoh", "mavlink"), default="zenoh",
                    help="lockstep ticks: mocap poses over Zenoh (default) or ATTITUDE_QUATERNION (--no-mocap)")
    ap.add_argument("--no-docs", action="store_true", help="do not rewrite the Simulator section of docs/benchmarks.md")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        ap.error("--seconds must be > 0")
    if a.runs < 1:
        ap.error("--runs must be >= 1")
    from offboard.bench.harness import machine, update_docs_section  # noqa: PLC0415

    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    ticks_before = _cpu_ticks()
    result = bench(a.seconds, a.runs, a.transport)
    ticks_after = _cpu_ticks()
    result["steal_percent"] = None
    if ticks_before and ticks_after and ticks_after[1] > ticks_before[1]:
        result["steal_percent"] = round(
            100.0 * (ticks_after[0] - ticks_before[0]) / (ticks_after[1] - ticks_before[1]), 1
        )
    result["load_average_1min"] = round(load_before, 2)
    result["load_average_1min_end"] = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else float("nan")
    result["machine"] = machine()
    if not a.no_docs:
        result["docs"] = str(update_docs_section("Simulator", _docs_body(result)))
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        print(_table(result))
        print(f"\nload average {result['load_average_1min']} -> {result['load_average_1min_end']}, "
              f"steal {_fmt(result['steal_percent'])} %; "
              + ", ".join(f"{k} {v}" for k, v in result["machine"].items()))  # fmt: skip
        if "docs" in result:
            print(f"wrote the Simulator section of {result['docs']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
