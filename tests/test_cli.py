"""The operator's command line: `offboard plan` and `offboard demo`, run in-process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from offboard.cli import main
from offboard.config import CONFIG_DIR

GRASP_JSON = {
    "waypoints": [
        {"t": 0, "position": [0, 0, 1.5], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0], "yaw": 0},
        {"t": 2, "position": [1.5, 0, 0.5], "velocity": [0.5, 0, 0], "acceleration": [0, 0, 0]},
        {"t": 4, "position": [3, 0, 1.5], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0]},
    ],
    "order": 11,
    "limits": {},
}


def _write(tmp_path, spec, name="spec.json"):
    p = tmp_path / name
    p.write_text(json.dumps(spec) if isinstance(spec, dict) else spec)
    return str(p)


@pytest.mark.parametrize("method", ["euler-lagrange", "qp", "osqp"])
def test_plan_json_has_the_documented_fields_and_meets_the_waypoints(tmp_path, capsys, method):
    """GIVEN the issue's grasp spec WHEN planned with --json THEN every documented field is
    there, the samples are uniform in time, and the pickup waypoint's pins hold in them."""
    rc = main(["plan", _write(tmp_path, GRASP_JSON), "--method", method, "--json", "--samples", "5"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("method", "segments", "samples", "cost", "feasible", "violations", "solve_time_s", "basis"):
        assert key in out
    assert out["method"] == method and out["feasible"] is True and out["violations"] == []
    assert [s["t"] for s in out["samples"]] == pytest.approx([0, 1, 2, 3, 4])
    mid = out["samples"][2]
    assert mid["position"] == pytest.approx([1.5, 0, 0.5], abs=1e-9)
    assert mid["velocity"] == pytest.approx([0.5, 0, 0], abs=1e-9)
    assert mid["acceleration"] == pytest.approx([0, 0, 0], abs=1e-9)
    assert len(out["segments"]) == 2 and out["segments"][1]["start_time_s"] == pytest.approx(2.0)
    # The coefficients in the stated basis reproduce the end point.
    seg = out["segments"][1]
    assert sum(seg["x"]) == pytest.approx(3.0, abs=1e-9)  # tau = 1: the sum of the coefficients


def test_plan_writes_a_png_plot(tmp_path, capsys):
    """GIVEN a bundled mission WHEN planned with --plot THEN a PNG file is written."""
    png = tmp_path / "grasp.png"
    rc = main(["plan", str(CONFIG_DIR / "missions" / "grasp.toml"), "--plot", str(png)])
    assert rc == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "feasible" in capsys.readouterr().out


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda s: s["waypoints"][1].update(t=5), "waypoints[2].t"),
        (lambda s: s["waypoints"][1].update(velocity=[0.5, 0]), "waypoints[1].velocity"),
        (lambda s: s["waypoints"][0].update(position=[0, "x", 1]), "waypoints[0].position[1]"),
        (lambda s: s.update(order=5), "order"),
        (lambda s: s.update(colour="red"), "colour"),
        (lambda s: s["limits"].update(velocity_m_s=0.1), "limits.velocity_m_s"),
    ],
)
def test_plan_bad_input_exits_2_with_one_line_naming_the_field(tmp_path, capsys, mutate, field):
    """GIVEN a spec with one thing wrong WHEN planned THEN exit status 2 and one stderr line
    that names the offending field."""
    spec = json.loads(json.dumps(GRASP_JSON))
    mutate(spec)
    rc = main(["plan", _write(tmp_path, spec), "--method", "osqp"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert field in err


def test_plan_rejects_nan_and_broken_files(tmp_path, capsys):
    """GIVEN a JSON spec with NaN, a file that is not JSON, and a missing file THEN each exits 2
    with a message naming the problem."""
    nan_spec = json.dumps(GRASP_JSON).replace('"position": [3, 0, 1.5]', '"position": [3, NaN, 1.5]')
    assert main(["plan", _write(tmp_path, nan_spec, "nan.json")]) == 2
    assert "waypoints[2].position[1]" in capsys.readouterr().err
    assert main(["plan", _write(tmp_path, "{not json", "bad.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main(["plan", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_plan_reports_an_infeasible_trajectory_with_exit_1(tmp_path, capsys):
    """GIVEN a 1 m hop in 0.3 s (far beyond the Hummingbird's thrust) WHEN planned THEN exit 1
    and the violations name the quantity and the time."""
    rest = {"velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0]}
    spec = {"waypoints": [{"t": 0, "position": [0, 0, 1], **rest}, {"t": 0.3, "position": [1, 0, 1], **rest}]}
    rc = main(["plan", _write(tmp_path, spec), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["feasible"] is False
    assert any("thrust" in v["quantity"] for v in out["violations"])
    assert all(0.0 <= v["t_s"] <= 0.3 for v in out["violations"])


def test_demo_compares_the_three_methods_and_writes_the_plot(tmp_path, capsys):
    """GIVEN the Quickstart demo WHEN run THEN it reports the methods agree (Fig. 5) and plots."""
    png = tmp_path / "demo.png"
    assert main(["demo", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    diffs = [float(line.split(":")[1].split()[0]) for line in out.splitlines() if line.startswith("max |")]
    assert len(diffs) == 2 and max(diffs) < 1e-9
    assert png.exists()


def test_docs_section_is_replaced_not_duplicated(tmp_path):
    """GIVEN a benchmarks file with two sections WHEN one is rewritten twice THEN it appears once,
    with the new text, and the other section is untouched."""
    from offboard.bench.harness import update_docs_section

    path = tmp_path / "benchmarks.md"
    update_docs_section("Planner", "old planner table", path)
    update_docs_section("Control", "control table", path)
    update_docs_section("Planner", "new planner table", path)
    text = path.read_text()
    assert text.count("## Planner") == 1 and "new planner table" in text and "old planner" not in text
    assert "control table" in text


def test_measure_reports_order_statistics():
    """GIVEN a function of known cost WHEN measured THEN min <= median <= max and all positive."""
    from offboard.bench.harness import measure

    t = measure(lambda: np.linalg.inv(np.eye(8)), repeats=30, warmup=2)
    assert 0 < t.min_us <= t.median_us <= t.max_us


@pytest.mark.parametrize("argv, expect", [(["sim", "--help"], "--lockstep"), (["bench", "planner", "--help"], "--repeats")])
def test_sim_and_bench_pass_their_options_through(capsys, argv, expect):
    """GIVEN `offboard sim --help` or `offboard bench planner --help` THEN the simulator's or
    the benchmark's own help is printed (argparse must not swallow their options)."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    assert expect in capsys.readouterr().out
