"""Compile the numba kernels once: ``python -m offboard.warmup``.

The planner's and the simulator's inner loops are compiled with numba on their
first call, and the machine code is cached in ``__pycache__`` next to the
source. On a fresh checkout that first call pauses (about half a minute for all
of them on a 2-core VM); after it, loading them costs milliseconds. ``./dev``
runs this module once, when it sets up ``.venv``, so that the Quickstart, the
tests and the first flight do not pause unannounced. Running it again only
loads the caches.

It exercises the real code paths with the argument types they use, so each
kernel compiles the one specialization the program needs: every bundled
mission with every planning method (time allocation included), the OSQP
method at order 7 with velocity limits, the feasibility check and trajectory
sampling, and a second of simulated flight.
"""

from __future__ import annotations

import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

MISSIONS = Path(__file__).resolve().parent.parent / "configs" / "missions"


def warm_up() -> float:
    """Call every compiled kernel once; returns the wall time taken, s."""
    from offboard.config import load_vehicle
    from offboard.planner import METHODS, plan
    from offboard.planner.feasibility import check_feasibility
    from offboard.types import VehicleState
    from sitl_stub.physics import PhysicsOptions, Quadrotor
    from sitl_stub.world import World

    t0 = time.perf_counter()
    vehicle = load_vehicle("hummingbird")
    for path in sorted(MISSIONS.glob("*.toml")):
        spec = tomllib.loads(path.read_text())
        for method in METHODS:
            traj = plan(spec, method)
            check_feasibility(traj.sample(np.linspace(traj.start_time_s, traj.end_time_s, 50)), vehicle)
            traj.sample(0.5 * (traj.start_time_s + traj.end_time_s))
    tour = tomllib.loads((MISSIONS / "tour.toml").read_text())  # order 7, times allocated
    plan({**tour, "limits": {"velocity_m_s": 1.0}}, "osqp")  # 1.0 m/s is active (peak 1.16 m/s)
    w_hover = math.sqrt(vehicle.mass_kg * vehicle.gravity_m_s2 / (4.0 * vehicle.k_f))
    start = VehicleState(0.0, np.array([0.0, 0.0, 1.5]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    quad = Quadrotor(vehicle, World(), PhysicsOptions(), start)
    for _ in range(1000):
        quad.step(1e-3, np.full(4, w_hover))
    return time.perf_counter() - t0


def main() -> int:
    print("compiling the numba kernels (once per checkout) ...", file=sys.stderr, flush=True)
    print(f"compiled in {warm_up():.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
