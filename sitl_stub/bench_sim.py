"""Real-time factor of the lockstep loop with a trivial hover client.

:func:`run` starts ``python -m sitl_stub --lockstep`` in a subprocess (its own
core: the client must not share the stub's interpreter lock), and plays the
app in this process with pymavlink: it arms, starts OFFBOARD and answers every
mocap tick with one SET_ATTITUDE_TARGET (level attitude, thrust = hover thrust
+ a PD on altitude), stamped with the tick's capture time as the lockstep
contract asks (:mod:`sitl_stub.sim`).

Two tick sources:

* ``"zenoh"``: the client subscribes to the stub's mocap poses on a loopback
  peer Zenoh session and answers each pose (the real app's path);
* ``"mavlink"``: no mocap; the client asks for ATTITUDE_QUATERNION at the sync
  rate and answers each one (``--no-mocap``).

The result dict: ``rtf`` (simulated s per wall s while the client streams),
``sim_time_s``, ``wall_s``, ``ticks_answered``, ``missed_deadlines`` (from the
stub's own count), the loop settings and the final altitude.

Run: ``python -m sitl_stub.bench_sim [--transport zenoh|mavlink] [--duration 10]``.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from offboard.config import load_vehicle  # noqa: E402
from offboard.control.thrust import ThrustModel  # noqa: E402

__all__ = ["run", "main"]

REPO = Path(__file__).resolve().parent.parent


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def run(
    duration_s: float = 10.0,
    transport: str = "zenoh",
    vehicle: str = "hummingbird",
    altitude_m: float = 1.0,
    timeout_s: float = 120.0,
    extra_args: tuple[str, ...] = (),
) -> dict:  # noqa: C901  (one linear script: start, connect, fly, stop)
    """Measure the lockstep real-time factor over ``duration_s`` of simulated flight.

    Args:
        duration_s: simulated time flown in OFFBOARD, s.
        transport: ``"zenoh"`` (answer mocap poses) or ``"mavlink"`` (answer ATTITUDE_QUATERNION).
        vehicle: vehicle config name.
        altitude_m: hover altitude of the client's PD, m above the start.
        timeout_s: wall-time bound of the whole run, s.
        extra_args: more ``python -m sitl_stub`` arguments.
    """
    if transport not in ("zenoh", "mavlink"):
        raise ValueError(f"transport must be 'zenoh' or 'mavlink', got {transport!r}")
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
    deadline = time.monotonic() + timeout_s
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        if not ready or not proc.stdout.readline():
            raise RuntimeError(f"sitl_stub did not start: {proc.stderr.read() if proc.poll() is not None else ''}")
        if conn.wait_heartbeat(timeout=10) is None:
            raise RuntimeError("no HEARTBEAT from sitl_stub")
        lock = threading.Lock()
        state = {"z0": None, "z": None, "z_prev": None, "t_prev": None, "answered": 0, "t_first": None,
                 "wall_first": None, "t_last": None, "wall_last": None}  # fmt: skip

        def answer(t_s: float, z: float) -> None:
            with lock:
                if state["z0"] is None:
                    state["z0"] = z
                vz = 0.0
                if state["t_prev"] is not None and t_s > state["t_prev"]:
                    vz = (z - state["z_prev"]) / (t_s - state["t_prev"])
                state["z_prev"], state["t_prev"], state["z"] = z, t_s, z
                err = state["z0"] + altitude_m - z
                c = min(max(hover * (1.0 + 0.8 * err - 0.6 * vz), 0.05), 0.95)
                now = time.monotonic()
                if state["t_first"] is None:
                    state["t_first"], state["wall_first"] = t_s, now
                state["t_last"], state["wall_last"] = t_s, now
                state["answered"] += 1
                conn.mav.set_attitude_target_send(
                    int(round(t_s * 1000)), 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, c
                )

        if transport == "zenoh":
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
            session.declare_subscriber(mocap_pose_key(prefix, "bench"), on_pose)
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
                conn.recv_match(blocking=True, timeout=0.1)
            with lock:
                n = state["answered"]
                t_last, t_first = state["t_last"], state["t_first"]
            if n > 5 and not armed:
                conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                armed = True
            if n > 10 and not started:
                conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
                started = True
                with lock:
                    state["t_first"], state["wall_first"] = state["t_last"], state["wall_last"]
            if started and t_last is not None and t_last - state["t_first"] >= duration_s:
                break
        else:
            raise RuntimeError("bench timed out")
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
                "final_altitude_m": None if state["z"] is None else state["z"] - (state["z0"] or 0.0),
            }
        # stop the stub while still answering, so its end is no missed deadline
        proc.send_signal(signal.SIGTERM)
        stop_by = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < stop_by:
            m = conn.recv_match(type="ATTITUDE_QUATERNION", blocking=True, timeout=0.05)
            if m is not None and transport == "mavlink" and proc.poll() is None:
                answer(m.time_boot_ms / 1000.0, state["z"] or 0.0)
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        conn.close()
    stats = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    if stats:
        result["missed_deadlines"] = stats[-1].get("missed_deadlines")
        result["physics_dt_s"] = stats[-1].get("physics_dt_s")
        result["stub_rtf_overall"] = stats[-1].get("rtf")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_stub.bench_sim", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds of hover, s")
    ap.add_argument("--transport", choices=("zenoh", "mavlink"), default="zenoh")
    ap.add_argument("--vehicle", default="hummingbird")
    a = ap.parse_args(argv)
    print(json.dumps(run(a.duration, a.transport, a.vehicle), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
