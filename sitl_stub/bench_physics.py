"""Benchmark: real-time factor of :class:`sitl_stub.physics.Quadrotor` alone at 1 kHz.

Flies the Hummingbird at about 1.5 m (inside the ground-effect range, so that term
is computed) with rotor commands that change every step, for ``seconds_sim`` of
simulated time, with the realistic default options and with the ideal model. For
comparison it also times the same RK4 step of eq. (1)-(5) written with numpy
3-vectors, to show why the physics uses plain floats.

Run: ``python -m sitl_stub.bench_physics [seconds]``. The figures are wall-clock
(``time.perf_counter``), best of a few repeats, on whatever else the machine runs.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from offboard.config import load_vehicle
from offboard.types import VehicleState
from sitl_stub.physics import PhysicsOptions, Quadrotor
from sitl_stub.world import World

__all__ = ["run"]

_DT_S = 1e-3


def _fly(options: PhysicsOptions, seconds_sim: float, repeats: int) -> tuple[float, float]:
    """Best wall time and best CPU time of this process per 1 ms step, s."""
    vehicle = load_vehicle("hummingbird")
    w_h = math.sqrt(vehicle.mass_kg * vehicle.gravity_m_s2 / (4.0 * vehicle.k_f))
    n = int(round(seconds_sim / _DT_S))
    # commands precomputed: a gentle differential wobble about hover
    t = np.arange(n) * _DT_S
    wobble = 2.0 * np.sin(2 * math.pi * 0.5 * t)
    cmds = np.stack([w_h + wobble, w_h - wobble, w_h + wobble, w_h - wobble], axis=1)
    best, best_cpu = math.inf, math.inf
    for _ in range(repeats):
        start = VehicleState(0.0, np.array([0.0, 0.0, 1.5]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
        quad = Quadrotor(vehicle, World(), options, start)
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(n):
            quad.step(_DT_S, cmds[i])
        best = min(best, (time.perf_counter() - t0) / n)
        best_cpu = min(best_cpu, (time.process_time() - c0) / n)
    return best, best_cpu


def _numpy_reference(seconds_sim: float, repeats: int) -> float:
    """Best wall time per RK4 step of the ideal eq. (1)-(5) written with numpy arrays, s."""
    vehicle = load_vehicle("hummingbird")
    m, g = vehicle.mass_kg, vehicle.gravity_m_s2
    J = vehicle.inertia_kg_m2
    Ji = np.linalg.inv(J)
    mixer = vehicle.mixer
    w_h = math.sqrt(m * g / (4.0 * vehicle.k_f))
    e3 = np.array([0.0, 0.0, 1.0])

    def deriv(x, u):
        q = x[6:10]
        w = x[10:13]
        qw, qx, qy, qz = q
        b3 = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
        acc = u[0] / m * b3 - g * e3
        qdot = 0.5 * np.array(
            [
                -qx * w[0] - qy * w[1] - qz * w[2],
                qw * w[0] + qy * w[2] - qz * w[1],
                qw * w[1] - qx * w[2] + qz * w[0],
                qw * w[2] + qx * w[1] - qy * w[0],
            ]
        )
        wdot = Ji @ (u[1:] - np.cross(w, J @ w))
        return np.concatenate([x[3:6], acc, qdot, wdot])

    n = int(round(seconds_sim / _DT_S))
    best = math.inf
    for _ in range(repeats):
        x = np.array([0, 0, 1.5, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0])
        t0 = time.perf_counter()
        for _ in range(n):
            u = mixer @ (np.full(4, w_h) ** 2)
            k1 = deriv(x, u)
            k2 = deriv(x + 0.5 * _DT_S * k1, u)
            k3 = deriv(x + 0.5 * _DT_S * k2, u)
            k4 = deriv(x + _DT_S * k3, u)
            x = x + _DT_S / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[6:10] /= np.linalg.norm(x[6:10])
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def run(seconds_sim: float = 5.0, repeats: int = 3) -> dict:
    """Time the physics at 1 kHz.

    Args:
        seconds_sim: simulated time per repeat, s.
        repeats: the best of this many runs is reported.

    Returns:
        ``us_per_step`` and ``real_time_factor`` (simulated s per wall s) for the default
        options, the same for the ideal model (``ideal_...``), the CPU-time figures
        (``cpu_...``, this process only: steadier on a shared machine), and
        ``numpy_reference_us_per_step`` for the numpy version of the ideal RK4 step.
    """
    default, default_cpu = _fly(PhysicsOptions(), seconds_sim, repeats)
    ideal, ideal_cpu = _fly(PhysicsOptions.ideal(), seconds_sim, repeats)
    ref = _numpy_reference(min(seconds_sim, 2.0), repeats)
    return {
        "step_s": _DT_S,
        "seconds_sim": seconds_sim,
        "us_per_step": default * 1e6,
        "real_time_factor": _DT_S / default,
        "ideal_us_per_step": ideal * 1e6,
        "ideal_real_time_factor": _DT_S / ideal,
        "cpu_us_per_step": default_cpu * 1e6,
        "cpu_real_time_factor": _DT_S / default_cpu,
        "cpu_ideal_us_per_step": ideal_cpu * 1e6,
        "numpy_reference_us_per_step": ref * 1e6,
        "numpy_reference_real_time_factor": _DT_S / ref,
    }


if __name__ == "__main__":
    print(json.dumps(run(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0), indent=2))
