"""``python -m sitl_stub``: the PX4-like SITL stub (autopilot + physics + mocap) on UDP and Zenoh.

Examples::

    python -m sitl_stub                                  # hummingbird, real time, PX4 SITL ports
    python -m sitl_stub --lockstep --seed 3              # lockstep with the app
    python -m sitl_stub --vehicles 3 --speed 2           # three vehicles, twice real time
    python -m sitl_stub --onboard-port 0 --print-ports   # free ports, printed on stdout as JSON

See :mod:`sitl_stub.sim` for the lockstep contract.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace

import numpy as np

from offboard.config import ConfigError, load_vehicle

__all__ = ["main", "build_parser", "build_simulation"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sitl_stub",
        description="PX4-like SITL stub: MAVLink autopilot, quadrotor physics and Zenoh mocap.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        epilog=(
            "Lockstep contract: a mocap pose with capture time c is answered by a SET_ATTITUDE_TARGET whose "
            "time_boot_ms >= round(1000 c) - 1 (stamped at most one mocap period ahead of its arrival); the stub steps on only once every streaming vehicle answered "
            "(or after [sim] lockstep_answer_timeout_s wall, a missed deadline), and paces at --speed while no "
            "client streams. time_boot_ms of all telemetry is simulated time. See sitl_stub/sim.py."
        ),
    )
    ap.add_argument("--vehicle", default="hummingbird", help="vehicle config (name in configs/vehicles/ or path)")
    ap.add_argument("--config", default="default", help="stub config (name in configs/sitl/ or path)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="advance a mocap tick only once the app answered it")
    mode.add_argument("--realtime", action="store_true", help="follow the wall clock times --speed (the default)")
    ap.add_argument("--speed", type=float, default=1.0, help="real-time factor (lockstep: pace while no client streams)")
    ap.add_argument("--duration", type=float, default=None, help="stop after this much simulated time, s")
    ap.add_argument("--scenario", default="default", help="scenario: name in configs/scenarios/ or path: world, physics options, initial state")
    ap.add_argument("--vehicles", type=int, default=1, help="number of vehicle instances (instance i adds i to ports)")
    ap.add_argument("--seed", type=int, default=0, help="seed of physics disturbances and mocap noise")
    ap.add_argument("--spacing", type=float, default=1.5, help="distance between vehicles along east, m")
    ports = ap.add_argument_group("MAVLink ports (PX4 SITL defaults; instance i adds i)")
    ports.add_argument("--onboard-port", type=int, default=14580, help="onboard link: local UDP port (0 = free port)")
    ports.add_argument("--onboard-remote-port", type=int, default=14540, help="onboard link: port it sends to")
    ports.add_argument("--gcs-port", type=int, default=18570, help="GCS link: local UDP port (-1 = no GCS link)")
    ports.add_argument("--gcs-remote-port", type=int, default=14550, help="GCS link: port it sends to")
    ports.add_argument("--bind-host", default="127.0.0.1", help="interface the links bind")
    ports.add_argument("--remote-host", default="127.0.0.1", help="host the links send to")
    ports.add_argument("--system-id", type=int, default=None, help="MAVLink system id of instance 0 (default from config)")
    ports.add_argument("--signing-key-file", default=None, help="MAVLink 2 signing key (64 hex digits); default: none")
    ports.add_argument("--print-ports", action="store_true", help="print the bound ports as one JSON line on stdout")
    ports.add_argument("--print-stats", action="store_true", help="at exit, print run statistics as one JSON line on stdout")
    z = ap.add_argument_group("Zenoh mocap")
    z.add_argument("--no-mocap", action="store_true", help="do not publish mocap poses on Zenoh")
    z.add_argument("--zenoh-config", default="default", help="Zenoh config (name in configs/zenoh/ or path)")
    z.add_argument("--key-prefix", default=None, help="Zenoh key prefix (default from the Zenoh config)")
    z.add_argument("--zenoh-listen", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; default from the Zenoh config)")
    z.add_argument("--mocap-config", default=None, help="mocap options (rate, latency, noise...): name in configs/mocap/ or path")
    z.add_argument("--vehicle-name", default=None, help="name in the Zenoh keys (default: the vehicle config's name; instance i > 0 gets _i)")
    return ap


def build_simulation(args: argparse.Namespace):
    """Everything :func:`main` runs, from parsed arguments: ``(Simulation, info dict)``."""
    from sitl_stub import sim as simmod  # noqa: PLC0415  (keeps --help fast)
    from sitl_stub.mavlink_io import load_signing_key  # noqa: PLC0415
    from sitl_stub.physics import Quadrotor  # noqa: PLC0415

    if args.vehicles < 1:
        raise ConfigError("--vehicles must be >= 1")
    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise ConfigError("--speed must be a finite number > 0")
    config = simmod.load_sitl_config(args.config)
    first_id = config.autopilot.system_id if args.system_id is None else args.system_id
    if not 1 <= first_id <= first_id + args.vehicles - 1 <= 250:
        raise ConfigError(
            f"MAVLink system ids {first_id}..{first_id + args.vehicles - 1} (--system-id or [autopilot] system_id, "
            "plus one per vehicle) must lie in 1..250 (PX4's MAV_SYS_ID range)"
        )
    vehicle = load_vehicle(args.vehicle)
    key_file = args.signing_key_file or config.signing_key_file
    key = load_signing_key(key_file) if key_file else None
    ports = simmod.PortPlan(
        args.onboard_port,
        args.onboard_remote_port,
        args.gcs_port,
        args.gcs_remote_port,
        args.bind_host,
        args.remote_host,
    )
    world, physics, start = _world_and_start(args)
    vehicles = []
    session = None
    try:
        make_mocap = None
        if not args.no_mocap:
            make_mocap, session = simmod.mocap_factory(
                args.zenoh_config,
                args.key_prefix,
                args.mocap_config,
                args.vehicle_name or vehicle.name,
                args.seed,
                args.zenoh_listen,
            )
        for i in range(args.vehicles):
            options = replace(physics, seed=physics.seed + args.seed + 1000 * i)
            quad = Quadrotor(vehicle, world, options)
            x, y, z, yaw = start
            s0 = quad.rest_state(x + args.spacing * i, y, yaw)
            if z is not None and z > s0.position_enu_m[2] + 1e-9:
                s0 = replace(s0, position_enu_m=np.array([s0.position_enu_m[0], s0.position_enu_m[1], z]))
            quad.reset(s0)
            mocap = None if make_mocap is None else make_mocap(i)
            sysid = None if args.system_id is None else args.system_id + i
            vehicles.append(simmod.build_vehicle(i, vehicle, config, ports, quad, mocap, key, sysid))
    except OSError as e:
        for v in vehicles:
            v.close()
        if session is not None:
            session.close()
        raise ConfigError(f"cannot bind the MAVLink ports: {e}") from None
    simulation = simmod.Simulation(vehicles, config.sim, lockstep=args.lockstep, speed=args.speed)
    if session is not None:
        simulation.resources.append(session)
    info = {
        "vehicles": [
            {
                "index": v.index,
                "system_id": v.autopilot.params.system_id,
                "onboard_port": v.links[0].link.local_port,
                "onboard_remote_port": v.links[0].link.remote[1],
                "gcs_port": v.links[1].link.local_port if len(v.links) > 1 else None,
                "gcs_remote_port": v.links[1].link.remote[1] if len(v.links) > 1 else None,
            }
            for v in vehicles
        ],
        "lockstep": bool(args.lockstep),
        "signing": key is not None,
    }
    return simulation, info


def _world_and_start(args):
    """World, physics options and start ``(x, y, z or None, yaw)`` of instance 0 (scenario or defaults)."""
    from sitl_stub.physics import PhysicsOptions  # noqa: PLC0415
    from sitl_stub.world import World  # noqa: PLC0415

    if args.scenario is None:
        return World(), PhysicsOptions(), (0.0, 0.0, None, 0.0)
    from sitl_stub.scenario import load_scenario  # noqa: PLC0415

    sc = load_scenario(args.scenario)
    p = sc.initial_position_enu_m
    return sc.world, sc.physics, (float(p[0]), float(p[1]), float(p[2]), float(sc.initial_yaw_rad))


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (0 on a clean stop, 2 on a bad configuration)."""
    args = build_parser().parse_args(argv)
    try:
        simulation, info = build_simulation(args)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        print(f"sitl_stub: {e}", file=sys.stderr)
        return 2
    if args.print_ports:
        print(json.dumps(info), flush=True)
    simulation.install_signal_handlers()
    try:
        simulation.run(args.duration)
    finally:
        simulation.close()
    if args.print_stats:
        print(json.dumps(simulation.stats()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
