"""`offboard bench control`: microseconds per controller update, against RotorPy's SE3Control.

Every controller (``se3``, ``pid``, ``lqr``, ``lqr_full``) is timed on the same
inputs: a point of the paper's grasp maneuver (moving, tilted, with jerk and
snap in the reference) and a state 5 cm and 0.1 m/s off it, one call at a time
with the time stamp advancing 10 ms per call (so integrators and the
hover-thrust estimator do their work). The SE(3) attitude law
(``se3.attitude_moments``, the simulator's 1 kHz inner loop) is timed too.

The peer, RotorPy's ``SE3Control.update`` (position *and* attitude law, with its
Crazyflie parameters), is timed in the same run on the same numbers when
RotorPy is installed; otherwise the output says "not installed".

Targets (issue 3): SE(3) <= 15 us per update, PID and LQR <= 10 us. This is a
benchmark, not a test: it measures and reports, it asserts nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
from typing import Any

import numpy as np

from offboard.bench.harness import machine, measure, pin_to_one_core, update_docs_section
from offboard.config import load_vehicle
from offboard.control.base import CONTROLLER_NAMES, make_controller
from offboard.control.se3 import attitude_moments
from offboard.frames import quat_from_euler_zyx, quat_to_rotmat
from offboard.types import FlatOutput, VehicleState

TARGETS_US = {"se3": 15.0, "pid": 10.0, "lqr": 10.0, "lqr_full": 10.0}
ROTORPY_MEASURED_US = 162.0  # issue 3: RotorPy SE3Control.update as measured when the issue was written

# A sample of the grasp maneuver (mid first segment) and a state a little off it.
_REFERENCE = dict(
    position_m=[0.75, 0.0, 1.0],
    velocity_m_s=[0.9, 0.0, -0.6],
    acceleration_m_s2=[0.4, 0.0, -0.3],
    jerk_m_s3=[-1.2, 0.1, 0.8],
    snap_m_s4=[-3.0, 0.2, 2.5],
    yaw_rad=0.1,
    yaw_rate_rad_s=0.05,
    yaw_acceleration_rad_s2=0.0,
)
_STATE = dict(
    position_enu_m=[0.70, 0.03, 1.04],
    velocity_enu_m_s=[1.0, -0.05, -0.55],
    euler_rad=(0.02, 0.05, 0.08),
    omega_flu_rad_s=[0.1, -0.2, 0.05],
)


def _inputs() -> tuple[VehicleState, FlatOutput]:
    r = _REFERENCE
    ref = FlatOutput(
        0.0,
        np.array(r["position_m"]),
        np.array(r["velocity_m_s"]),
        np.array(r["acceleration_m_s2"]),
        np.array(r["jerk_m_s3"]),
        np.array(r["snap_m_s4"]),
        r["yaw_rad"],
        r["yaw_rate_rad_s"],
        r["yaw_acceleration_rad_s2"],
    )
    s = _STATE
    state = VehicleState(
        0.0,
        np.array(s["position_enu_m"]),
        np.array(s["velocity_enu_m_s"]),
        quat_from_euler_zyx(*s["euler_rad"]),
        np.array(s["omega_flu_rad_s"]),
    )
    return state, ref


def _timed_update(controller, state: VehicleState, reference: FlatOutput):
    clock = [0.0]

    def call():
        clock[0] += 0.01
        controller.update(clock[0], state, reference)

    return call


def _rotorpy_status() -> str:
    return "installed" if importlib.util.find_spec("rotorpy") is not None else "not installed"


def _rotorpy_call(state: VehicleState, reference: FlatOutput):
    """RotorPy's SE3Control.update on the same numbers (its quaternion order is [x, y, z, w])."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.crazyflie_params import quad_params

    ctrl = SE3Control(quad_params)
    w, x, y, z = state.attitude_q_enu_flu.tolist()
    rp_state = {"x": state.position_enu_m, "v": state.velocity_enu_m_s, "q": np.array([x, y, z, w]), "w": state.omega_flu_rad_s}
    flat = {
        "x": reference.position_m,
        "x_dot": reference.velocity_m_s,
        "x_ddot": reference.acceleration_m_s2,
        "x_dddot": reference.jerk_m_s3,
        "x_ddddot": reference.snap_m_s4,
        "yaw": float(reference.yaw_rad),
        "yaw_dot": float(reference.yaw_rate_rad_s),
        "yaw_ddot": float(reference.yaw_acceleration_rad_s2),
    }
    clock = [0.0]

    def call():
        clock[0] += 0.01
        ctrl.update(clock[0], rp_state, flat)

    return call


def run(repeats: int = 2000, vehicle: str = "hummingbird") -> dict[str, Any]:
    """Time every controller's ``update`` (and the attitude law, and RotorPy if installed).

    Returns:
        ``{"vehicle", "repeats", "controllers": {name: {median_us, min_us, max_us, repeats, target_us}},
        "attitude_moments": {...}, "rotorpy": {"status", ...timing}, "machine": {...}}``.
    """
    v = load_vehicle(vehicle)
    state, ref = _inputs()
    warmup = max(20, repeats // 20)
    out: dict[str, Any] = {"vehicle": vehicle, "repeats": repeats, "controllers": {}}
    for name in CONTROLLER_NAMES:
        c = make_controller(name, v)
        t = measure(_timed_update(c, state, ref), repeats=repeats, warmup=warmup)
        out["controllers"][name] = {**t.as_dict(), "target_us": TARGETS_US[name]}

    g = make_controller("se3", v).gains
    R = quat_to_rotmat(state.attitude_q_enu_flu)
    R_d = quat_to_rotmat(quat_from_euler_zyx(0.05, 0.1, 0.1))
    w = state.omega_flu_rad_s
    w_d, w_dd = np.array([0.05, 0.1, 0.02]), np.array([0.5, -0.3, 0.0])
    J, kR, kW = v.inertia_kg_m2, g.se3.k_attitude_n_m_per_rad, g.se3.k_omega_n_m_s_per_rad
    t = measure(lambda: attitude_moments(R, w, R_d, w_d, w_dd, J, kR, kW), repeats=repeats, warmup=warmup)
    out["attitude_moments"] = t.as_dict()

    status = _rotorpy_status()
    rotorpy: dict[str, Any] = {"status": status, "issue_measured_us": ROTORPY_MEASURED_US}
    if status == "installed":
        from importlib.metadata import version

        rotorpy["version"] = version("rotorpy")
        t = measure(_rotorpy_call(state, ref), repeats=repeats, warmup=warmup)
        rotorpy.update(t.as_dict())
    out["rotorpy"] = rotorpy
    return out


def _table(result: dict[str, Any]) -> str:
    lines = [
        f"Vehicle `{result['vehicle']}`, {result['repeats']} calls each, one call per sample, us per call.",
        "",
        "| controller | median us | min us | max us | target us |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, t in result["controllers"].items():
        lines.append(f"| `{name}` update | {t['median_us']:.2f} | {t['min_us']:.2f} | {t['max_us']:.1f} | <= {t['target_us']:g} |")
    t = result["attitude_moments"]
    lines.append(f"| `se3.attitude_moments` (1 kHz inner loop) | {t['median_us']:.2f} | {t['min_us']:.2f} | {t['max_us']:.1f} | |")
    rp = result["rotorpy"]
    if rp["status"] == "installed":
        lines.append(
            f"| RotorPy {rp['version']} `SE3Control.update` (peer, same run) | {rp['median_us']:.2f} | {rp['min_us']:.2f} "
            f"| {rp['max_us']:.1f} | |"
        )
    else:
        lines.append("| RotorPy `SE3Control.update` (peer) | not installed | | | |")
    lines.append("")
    lines.append(f"RotorPy as measured in the issue: {rp['issue_measured_us']:g} us per call.")
    return "\n".join(lines)


def _docs_body(result: dict[str, Any]) -> str:
    m = result["machine"]
    return "\n".join(
        [
            "Written by `offboard bench control` (`offboard/bench/control.py`): every controller's `update` on the same",
            "inputs (a point of the grasp maneuver, state 5 cm off), time stamp advancing 10 ms per call.",
            "",
            _table(result),
            "",
            f"Machine: {m['cpu']}, {m['cores']} cores ({result.get('pinning', '')}), {m['os']}, "
            f"Python {m['python']}, numpy {m['numpy']}; {m['date']}; 1-minute load average "
            f"{result.get('load_average_1min', 'n/a')} when the run started (other work on the machine inflates every row alike).",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    """``offboard bench control [--json] [--repeats N] [--vehicle NAME] [--no-docs]``."""
    parser = argparse.ArgumentParser(prog="offboard bench control", description="Time every controller's update.")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--repeats", type=int, default=2000, help="calls per controller (default 2000)")
    parser.add_argument("--vehicle", default="hummingbird", help="vehicle config name (default hummingbird)")
    parser.add_argument("--no-docs", action="store_true", help="do not rewrite the Control section of docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    pinning = pin_to_one_core()
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    result = run(args.repeats, args.vehicle)
    result["pinning"] = pinning
    result["load_average_1min"] = round(load_before, 2)
    result["machine"] = machine()
    if not args.no_docs:
        result["docs"] = str(update_docs_section("Control", _docs_body(result)))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(_table(result))
        print(f"\n{pinning}; " + ", ".join(f"{k} {v}" for k, v in result["machine"].items()))
        if "docs" in result:
            print(f"wrote the Control section of {result['docs']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
