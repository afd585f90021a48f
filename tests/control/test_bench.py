"""`offboard bench control` runs and reports (no timing is asserted: a benchmark is not a test)."""

from __future__ import annotations

import importlib.util
import json

from offboard.bench import control as bench
from offboard.control.base import CONTROLLER_NAMES


def test_run_reports_every_controller():
    """GIVEN a short run WHEN timed THEN every controller has median/min/max in microseconds and its target."""
    result = bench.run(repeats=20)
    assert set(result["controllers"]) == set(CONTROLLER_NAMES)
    for t in result["controllers"].values():
        assert 0.0 < t["min_us"] <= t["median_us"] <= t["max_us"]
        assert t["target_us"] > 0.0
    assert result["attitude_moments"]["median_us"] > 0.0
    assert result["rotorpy"]["status"] in ("installed", "not installed")


def test_main_json_without_rotorpy(monkeypatch, capsys):
    """GIVEN RotorPy absent WHEN `bench control --json --no-docs` runs THEN it exits 0 and says "not installed"."""
    monkeypatch.setattr(bench, "pin_to_one_core", lambda: "not pinned (test)")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rotorpy" else real(name, *a))
    assert bench.main(["--json", "--no-docs", "--repeats", "10"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rotorpy"]["status"] == "not installed"
    assert "docs" not in out


def test_main_table_writes_the_docs_section(monkeypatch, tmp_path, capsys):
    """GIVEN a docs file WHEN `bench control` runs THEN it prints a table and (re)writes only the Control section."""
    docs = tmp_path / "benchmarks.md"
    docs.write_text("# Benchmarks\n\n## Planner\n\nplanner table\n")
    monkeypatch.setattr(bench, "pin_to_one_core", lambda: "not pinned (test)")
    real = bench.update_docs_section
    monkeypatch.setattr(bench, "update_docs_section", lambda title, body: real(title, body, docs))
    assert bench.main(["--repeats", "10"]) == 0
    assert bench.main(["--repeats", "10"]) == 0
    text = docs.read_text()
    assert text.count("## Control") == 1 and "planner table" in text
    assert "| `se3` update |" in text and "Python" in text and "numpy" in text
    assert "| `lqr` update |" in capsys.readouterr().out
