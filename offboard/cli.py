"""offboard: fly minimum-snap perch and grasp maneuvers on a quadrotor.

Commands:
  plan     plan a trajectory from a mission spec (TOML or JSON), check it against
           the vehicle's limits, print it or write JSON and a plot
  demo     the Quickstart demo: plan the bundled grasp mission with all three
           methods, print a summary and write out/grasp.png
  bench    benchmarks: planner, control, sim (medians, written to docs/benchmarks.md)
  sim      run the bundled SITL stub (autopilot + vehicle + mocap simulator)

Positions are metres in the world ENU frame (x east, y north, z up); yaw is
radians about +z, 0 = facing east. Run `offboard COMMAND --help` for details.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

EXIT_BAD_INPUT = 2


def _load_spec(path: str) -> dict[str, Any]:
    """Read a spec file (TOML or JSON, by extension; JSON also from '-')."""
    from offboard.planner import PlanError

    if path == "-":
        text, suffix = sys.stdin.read(), ".json"
    else:
        p = Path(path)
        if not p.exists():
            raise PlanError(f"{path}: no such file")
        text, suffix = p.read_text(), p.suffix.lower()
    try:
        if suffix == ".toml":
            import tomllib

            return tomllib.loads(text)
        return json.loads(text)
    except Exception as e:  # tomllib.TOMLDecodeError, json.JSONDecodeError
        raise PlanError(f"{path}: not valid {'TOML' if suffix == '.toml' else 'JSON'}: {e}") from None


def _violation_dict(v) -> dict[str, Any]:
    return {"t_s": v.t_s, "quantity": v.quantity, "value": v.value, "limit": v.limit, "unit": v.unit, "message": str(v)}


def _plan_report(spec: dict[str, Any], method: str, samples: int) -> tuple[Any, dict[str, Any]]:
    """Plan, time the solve, check feasibility; return the trajectory and the JSON report."""
    import numpy as np

    from offboard.planner import parse_spec, plan
    from offboard.planner.feasibility import check_feasibility
    from offboard.planner.osqp_qp import vehicle_of

    problem = parse_spec(spec)
    vehicle = vehicle_of(problem)
    start = time.perf_counter()
    traj = plan(problem, method)
    solve_time_s = time.perf_counter() - start
    t = np.linspace(traj.start_time_s, traj.end_time_s, max(samples, 2))
    flat = traj.sample(t)
    dense = traj.sample(np.linspace(traj.start_time_s, traj.end_time_s, 50 * traj.n_segments + 1))
    report = check_feasibility(dense, vehicle)
    violations = [_violation_dict(v) for v in report.violations]
    violations += [
        {"t_s": v[0], "quantity": v[1], "value": v[2], "limit": v[3], "unit": "", "message": str(v)}
        for v in traj.limit_violations
    ]
    out = {
        "method": method,
        "vehicle": vehicle.name,
        "degree": traj.degree,
        "yaw_degree": traj.yaw_degree,
        **traj.to_dict(),
        "samples": [
            {
                "t": float(flat.t_s[i]),
                "position": flat.position_m[i].tolist(),
                "velocity": flat.velocity_m_s[i].tolist(),
                "acceleration": flat.acceleration_m_s2[i].tolist(),
                "jerk": flat.jerk_m_s3[i].tolist(),
                "snap": flat.snap_m_s4[i].tolist(),
                "yaw": float(flat.yaw_rad[i]),
            }
            for i in range(t.size)
        ],
        "cost": traj.cost,
        "yaw_cost": traj.yaw_cost,
        "feasible": report.feasible and not traj.limit_violations,
        "violations": violations,
        "solve_time_s": solve_time_s,
    }
    return traj, out


def cmd_plan(args: argparse.Namespace) -> int:
    from offboard.config import load_vehicle
    from offboard.planner import parse_spec

    spec = _load_spec(args.spec)
    traj, out = _plan_report(spec, args.method, args.samples)
    if args.plot:
        from offboard.plots import plot_trajectory

        plot_trajectory(traj, args.plot, title=f"{Path(args.spec).stem}: {args.method}", vehicle=load_vehicle(parse_spec(spec).vehicle))
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print_summary(out, traj)
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0 if out["feasible"] else 1


def _print_summary(out: dict[str, Any], traj) -> None:
    print(f"method {out['method']}: {len(out['segments'])} segment(s), degree {out['degree']}, "
          f"duration {traj.duration_s:.3f} s, solved in {out['solve_time_s'] * 1e3:.3f} ms")
    print(f"snap cost (eq. 29) {out['cost']:.6g} m^2/s^7, yaw cost (eq. 30) {out['yaw_cost']:.6g} rad^2/s^3")
    print("   t [s]      x [m]      y [m]      z [m]   |v| [m/s]  |snap| [m/s^4]  yaw [rad]")
    n = len(out["samples"])
    step = max(1, n // 12)
    for s in out["samples"][::step] + ([out["samples"][-1]] if (n - 1) % step else []):
        p, v, sn = s["position"], s["velocity"], s["snap"]
        print(f"{s['t']:8.3f} {p[0]:10.4f} {p[1]:10.4f} {p[2]:10.4f} {math.hypot(*v):10.4f} {math.hypot(*sn):14.4f} {s['yaw']:10.4f}")
    if out["feasible"]:
        print(f"feasible for vehicle {out['vehicle']}")
    else:
        print(f"NOT feasible for vehicle {out['vehicle']}:")
        for v in out["violations"]:
            print(f"  {v['message']}")


def cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from offboard.config import CONFIG_DIR, load_vehicle
    from offboard.planner import METHODS, parse_spec, plan
    from offboard.plots import plot_trajectory

    spec_path = CONFIG_DIR / "missions" / "grasp.toml"
    spec = _load_spec(str(spec_path))
    print(f"Planning the paper's grasp mission ({spec_path.relative_to(CONFIG_DIR.parent)}) with all three methods")
    trajs = {}
    for method in METHODS:
        traj, out = _plan_report(spec, method, 9)
        trajs[method] = traj
        print()
        _print_summary(out, traj)
    t = np.linspace(0.0, trajs["qp"].end_time_s, 2001)
    ref = trajs["euler-lagrange"].sample(t).position_m
    for m in ("qp", "osqp"):
        diff = float(np.abs(trajs[m].sample(t).position_m - ref).max())
        print(f"max |{m} - euler-lagrange| over the trajectory: {diff:.2e} m (paper Fig. 5: identical)")
    out_png = Path(args.out)
    plot_trajectory(
        trajs["qp"], out_png, title="grasp: the three generators (paper Fig. 5)",
        vehicle=load_vehicle(parse_spec(spec).vehicle), others={k: v for k, v in trajs.items() if k != "qp"},
    )
    print(f"\nplot written to {out_png}")
    return 0


BENCHMARKS = {"planner": "offboard.bench.planner", "control": "offboard.bench.control", "sim": "sitl_stub.bench_sim"}


def cmd_bench(args: argparse.Namespace) -> int:
    import importlib

    return int(importlib.import_module(BENCHMARKS[args.what]).main(args.rest) or 0)


def cmd_sim(args: argparse.Namespace) -> int:
    from sitl_stub.__main__ import main as sim_main

    return int(sim_main(args.rest) or 0)


def _passthrough(argv: list[str]) -> argparse.Namespace | None:
    """`offboard sim ARGS` and `offboard bench NAME ARGS` hand ARGS on untouched
    (argparse would take their leading options, --help included, for its own)."""
    if argv and argv[0] == "sim":
        return argparse.Namespace(command="sim", rest=argv[1:], func=cmd_sim)
    if len(argv) >= 2 and argv[0] == "bench" and argv[1] in BENCHMARKS:
        # The targets are per core: single-threaded BLAS, set before numpy is imported
        # (two BLAS threads squeezed onto the one pinned core slow every small product).
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        return argparse.Namespace(command="bench", what=argv[1], rest=argv[2:], func=cmd_bench)
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="offboard", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "plan",
        help="plan a trajectory from a mission spec",
        description="Plan a minimum-snap trajectory (paper §III) from SPEC, a TOML or JSON file "
        "('-' reads JSON from stdin), check it against the vehicle's limits and print it. "
        "Exit status: 0 feasible, 1 planned but not feasible, 2 bad input.",
        epilog="Example: offboard plan configs/missions/grasp.toml --method qp --plot out/grasp.png",
    )
    p.add_argument("spec", metavar="SPEC", help="mission spec file (see configs/missions/ and the README)")
    p.add_argument("--method", choices=("euler-lagrange", "qp", "osqp"), default="qp",
                   help="closed form (eq. 31-33), equality QP (eq. 34-37), or OSQP with the spec's limits (default: qp)")
    p.add_argument("--json", action="store_true", help="print the result as JSON (segments, samples, cost, feasibility)")
    p.add_argument("--samples", type=int, default=21, metavar="N", help="samples, uniform in time, in the output (default 21)")
    p.add_argument("--plot", metavar="FILE.png", help="write position, velocity and snap per axis (like the paper's Fig. 5)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("demo", help="Quickstart demo: the paper's grasp, three methods, a plot",
                       description="Plan the bundled grasp mission with the three generators, compare them and plot.")
    p.add_argument("--out", default="out/grasp.png", help="where to write the plot (default out/grasp.png)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="benchmarks (planner, control, sim)", add_help=False,
                       description="Run a benchmark; `offboard bench planner --help` for its options.")
    p.add_argument("what", choices=("planner", "control", "sim"))
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sim", help="run the SITL stub (same as python -m sitl_stub)", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _passthrough(argv) or build_parser().parse_args(argv)  # before numpy is imported
    from offboard.config import ConfigError
    from offboard.planner import PlanError

    try:
        return args.func(args)
    except (PlanError, ConfigError) as e:
        print(f"offboard {args.command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `offboard plan ... | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
