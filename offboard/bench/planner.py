"""`offboard bench planner`: the planner's speed against its peer and the paper.

Problems (issue 2):

* (a) one segment, rest at (0, 0, 1) -> rest at (2, 1, 1.5), T = 3 s;
* (b) grasp: rest at (0, 0, 1.5) at 0 s -> (1.5, 0, 0.5) at 2 s with velocity
  (0.5, 0, 0) and zero acceleration -> rest at (3, 0, 1.5) at 4 s;
* (c) 10 waypoints: start (0, 0, 1), then 9 cumulative steps uniform in
  [-1.5, 1.5]^3 from ``numpy.random.default_rng(12345)``, times by distance at
  1 m/s, rest at both ends;
* (d) (c) with per-axis |v| <= 80 % of its unconstrained peak, by OSQP;
* the feasibility verdict for (c) (200 samples, the planner's own check).

What is timed is the solve of a parsed problem (``offboard.planner.solve``),
as the peer's ``generate_trajectory`` is timed on its ``Waypoint`` list; the
end-to-end ``plan(dict)`` (parsing included) is reported beside it. The peer,
minsnap-trajectories (closed form of Bry and Roy), is run on the same problems
at degree 7 with continuity up to jerk, and its trajectory is compared with ours.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from offboard.bench.harness import Timing, machine, measure, pin_to_one_core, update_docs_section
from offboard.config import load_vehicle
from offboard.planner import parse_spec, plan, solve
from offboard.planner.euler_lagrange import solve_segments_batch
from offboard.planner.feasibility import check_feasibility

PAPER_TABLE_I_MS = {"euler-lagrange": 127.0, "qp": 115.0, "osqp": 1549.0}
REST = {"velocity": [0.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0], "jerk": [0.0, 0.0, 0.0]}
TARGETS_US = {"a": 5.0, "b": 15.0, "c": 40.0, "d": 1000.0, "feasibility": 50.0}


def problem_specs() -> dict[str, dict[str, Any]]:
    """The benchmark problems as spec dicts (see the module docstring)."""
    a = {"waypoints": [{"t": 0.0, "position": [0, 0, 1], **REST}, {"t": 3.0, "position": [2, 1, 1.5], **REST}], "order": 7}
    b = {
        "waypoints": [
            {"t": 0.0, "position": [0, 0, 1.5], **REST},
            {"t": 2.0, "position": [1.5, 0, 0.5], "velocity": [0.5, 0, 0], "acceleration": [0, 0, 0]},
            {"t": 4.0, "position": [3, 0, 1.5], **REST},
        ],
        "order": 7,
    }
    rng = np.random.default_rng(12345)
    pts = [np.array([0.0, 0.0, 1.0])]
    for _ in range(9):
        pts.append(pts[-1] + rng.uniform(-1.5, 1.5, 3))
    times = [0.0]
    for p, q in zip(pts[:-1], pts[1:]):
        times.append(times[-1] + float(np.linalg.norm(q - p)) / 1.0)
    wps = [{"t": t, "position": p.tolist()} for t, p in zip(times, pts)]
    wps[0].update(REST)
    wps[-1].update(REST)
    c = {"waypoints": wps, "order": 7}
    traj = plan(c, "euler-lagrange")
    t = np.linspace(traj.start_time_s, traj.end_time_s, 20001)
    peak = np.abs(traj.position_derivative(t, 1)).max(axis=0)
    d = {**c, "limits": {"velocity_m_s": (0.8 * peak).tolist()}}
    return {"a": a, "b": b, "c": c, "d": d}


def _peer(spec: dict[str, Any]):
    """The same problem for minsnap-trajectories, or None if it is not installed."""
    try:
        import minsnap_trajectories as ms
    except ImportError:
        return None
    refs = []
    for w in spec["waypoints"]:
        kw = {k: np.asarray(w[k], float) for k in ("velocity", "acceleration", "jerk") if k in w}
        refs.append(ms.Waypoint(time=float(w["t"]), position=np.asarray(w["position"], float), **kw))

    def run():
        return ms.generate_trajectory(refs, degree=7, idx_minimized_orders=4, num_continuous_orders=4, algorithm="closed-form")

    return run


def _peer_deviation(peer_run, traj) -> float:
    """Max |peer - ours| in position over a dense grid, m."""
    import minsnap_trajectories as ms

    pw = peer_run()
    t = np.linspace(traj.start_time_s, traj.end_time_s, 2001)
    ref = ms.compute_trajectory_derivatives(pw, t, 1)[0]
    return float(np.abs(ref - traj.position_derivative(t, 0)).max())


def run(repeats: int = 200) -> dict[str, Any]:
    """Run every measurement; return a JSON-ready dict."""
    note = pin_to_one_core()
    specs = problem_specs()
    problems = {k: parse_spec(v) for k, v in specs.items()}
    x = np.ones(8)
    # The VM's speed phase, for reading the figures: one tiny numpy call (about 0.45 us in its
    # fast phase, 0.9 us in its slow one, when every row here is about twice as slow too).
    reference = measure(lambda: x * x, 2000, inner=20).median_us
    results: dict[str, Any] = {
        "machine": {**machine(), "affinity": note, "reference_numpy_call_us": reference},
        "repeats": repeats,
        "problems": {},
    }
    for key in ("a", "b", "c"):
        entry: dict[str, Any] = {}
        for method in ("euler-lagrange", "qp"):
            pr = problems[key] if method == "euler-lagrange" else parse_spec({**specs[key], "order": 11})
            entry[method] = measure(lambda pr=pr, m=method: solve(pr, m), repeats, inner=10 if key == "a" else 1).as_dict()
        entry["plan(dict), euler-lagrange"] = measure(lambda s=specs[key]: plan(s, "euler-lagrange"), repeats).as_dict()
        peer = _peer(specs[key])
        if peer is not None:
            entry["minsnap-trajectories"] = measure(peer, repeats).as_dict()
            entry["peer_max_deviation_m"] = _peer_deviation(peer, solve(problems[key], "euler-lagrange"))
        results["problems"][key] = entry
    # (d): OSQP with active velocity bounds.
    pd = problems["d"]
    traj_d = solve(pd, "osqp")
    results["problems"]["d"] = {
        "osqp": measure(lambda: solve(pd, "osqp"), max(repeats // 4, 20), warmup=3).as_dict(),
        "osqp_iterations": traj_d.osqp_iterations,
        "violations_between_samples": [str(v) for v in traj_d.limit_violations],
        "cost_ratio_to_unconstrained": traj_d.cost / solve(problems["c"], "euler-lagrange").cost,
    }
    # Batched Euler-Lagrange: many independent segments in one call.
    n = 100_000
    rng = np.random.default_rng(1)
    T = rng.uniform(0.5, 3.0, n)
    start, end = rng.normal(size=(n, 4, 3)), rng.normal(size=(n, 4, 3))
    tb = measure(lambda: solve_segments_batch(T, start, end), 20, warmup=2)
    results["batched_euler_lagrange"] = {"segments": n, **tb.as_dict(), "segments_per_s": n / (tb.median_us * 1e-6)}
    # Feasibility verdict of (c).
    vehicle = load_vehicle("hummingbird")
    traj_c = solve(problems["c"], "euler-lagrange")
    flat = traj_c.sample(np.linspace(traj_c.start_time_s, traj_c.end_time_s, 200))
    rep = check_feasibility(flat, vehicle)
    results["feasibility_c"] = {
        "check": measure(lambda: check_feasibility(flat, vehicle), repeats).as_dict(),
        "sample_and_check": measure(lambda: check_feasibility(traj_c.sample(np.linspace(traj_c.start_time_s, traj_c.end_time_s, 200)), vehicle), repeats).as_dict(),
        "samples": 200,
        "feasible": rep.feasible,
        "verdict": str(rep),
    }
    return results


def _table(r: dict[str, Any]) -> str:
    m = r["machine"]
    lines = [
        f"`offboard bench planner` on {m['cpu']} ({m['cores']} cores, {m['affinity']}), Python {m['python']}, "
        f"numpy {m['numpy']}, {m['date']}. Median (min .. max) per solve over {r['repeats']} repetitions, "
        "single-threaded BLAS. On the shared 2-core VM where this was run, the same measurement "
        "varies by up to 2x from run to run (the VM alternates between two speeds): compare rows "
        f"within one run. Speed reference of this run: one numpy multiply of 8 numbers took "
        f"{m['reference_numpy_call_us']:.2f} us (about 0.45 us in the VM's fast phase, 0.9 us in its slow one).",
        "",
        "| problem | method | time | target | vs peer | vs paper Table I |",
        "|---|---|---|---|---|---|",
    ]

    def t(d: dict) -> Timing:
        return Timing(**d)

    for key in ("a", "b", "c"):
        e = r["problems"][key]
        peer = e.get("minsnap-trajectories")
        for method in ("euler-lagrange", "qp", "plan(dict), euler-lagrange", "minsnap-trajectories"):
            if method not in e:
                continue
            tm = t(e[method])
            vs_peer = f"{peer['median_us'] / tm.median_us:.0f}x faster" if peer and method != "minsnap-trajectories" else ""
            paper = PAPER_TABLE_I_MS.get(method)
            vs_paper = f"{paper * 1e3 / tm.median_us:.0f}x faster" if paper else ""
            target = f"<= {TARGETS_US[key]:.0f} us" if method == "euler-lagrange" else ""
            label = method + (" (order 11)" if method == "qp" else "")
            lines.append(f"| ({key}) | {label} | {tm} | {target} | {vs_peer} | {vs_paper} |")
        if "peer_max_deviation_m" in e:
            lines.append(f"| ({key}) | max deviation from the peer's trajectory | {e['peer_max_deviation_m']:.1e} m | | | |")
    d = r["problems"]["d"]
    td = t(d["osqp"])
    lines.append(
        f"| (d) | osqp (order 7), {d['osqp_iterations']} iterations | {td} | <= 1 ms | | "
        f"{PAPER_TABLE_I_MS['osqp'] * 1e3 / td.median_us:.0f}x faster |"
    )
    b = r["batched_euler_lagrange"]
    lines.append(f"| batch | euler-lagrange, {b['segments']} segments per call | {Timing(b['median_us'], b['min_us'], b['max_us'], b['repeats'])} | >= 2e6 segments/s | {b['segments_per_s']:.3g} segments/s | |")
    f = r["feasibility_c"]
    lines.append(f"| (c) | feasibility, {f['samples']} samples | {t(f['check'])} | <= 50 us | | |")
    lines.append(f"| (c) | sample + feasibility | {t(f['sample_and_check'])} | | | |")
    lines += [
        "",
        "For comparison, figures the issue's author measured on this machine class (not rerun here): "
        "minsnap-trajectories 0.69 / 0.86 / 2.2 ms on (a)/(b)/(c), RotorPy 1.9 / 2.2 / 7.0 ms, and the C++ "
        "library mav_trajectory_generation 9.9 / 18.3 / 91 us.",
        "",
        f"(d) costs {d['cost_ratio_to_unconstrained']:.3f}x the unconstrained snap; limits exceeded between its "
        f"sample points: {', '.join(d['violations_between_samples']) or 'none'}.",
        f"Feasibility verdict of (c) for the Hummingbird: {f['verdict']}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="offboard bench planner",
        description="Time the planner's methods and the peer minsnap-trajectories on problems (a)-(d) "
        "of issue 2; print a table and write it to docs/benchmarks.md.",
    )
    parser.add_argument("--json", action="store_true", help="print the raw results as JSON")
    parser.add_argument("--repeats", type=int, default=200, help="repetitions per measurement (default 200)")
    parser.add_argument("--no-docs", action="store_true", help="do not rewrite docs/benchmarks.md")
    args = parser.parse_args(argv)
    print("benchmarking the planner (about a minute) ...", file=sys.stderr)
    r = run(args.repeats)
    table = _table(r)
    if not args.no_docs:
        update_docs_section("Planner", table)
    if args.json:
        json.dump(r, sys.stdout, indent=1)
        print()
    else:
        print(table)
    return 0
