"""What every benchmark shares: timing on one core, machine facts, the docs table.

Benchmarks are not tests: they measure and report, they never assert a speed.
Each ``offboard bench X`` prints a table (or ``--json``) and rewrites its own
section of ``docs/benchmarks.md``, stamped with the machine and the date, so
every figure in the docs comes from a command in the repo.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import re
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

__all__ = ["Timing", "measure", "pin_to_one_core", "machine", "update_docs_section", "DOCS_PATH"]

DOCS_PATH = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"


@dataclass(frozen=True)
class Timing:
    """Per-call wall time over ``repeats`` calls, microseconds."""

    median_us: float
    min_us: float
    max_us: float
    repeats: int

    def __str__(self) -> str:
        return f"{_fmt(self.median_us)} ({_fmt(self.min_us)} .. {_fmt(self.max_us)})"

    def as_dict(self) -> dict:
        return asdict(self)


def _fmt(us: float) -> str:
    if us >= 1e6:
        return f"{us / 1e6:.3g} s"
    if us >= 1e3:
        return f"{us / 1e3:.3g} ms"
    return f"{us:.3g} us"


def measure(fn: Callable[[], object], repeats: int = 200, warmup: int = 20, inner: int = 1) -> Timing:
    """Time ``fn()``: ``repeats`` samples, each the mean of ``inner`` back-to-back calls.

    ``inner > 1`` amortizes the timer's own overhead for calls of a microsecond
    or two; the min and max are then over those means.
    """
    for _ in range(warmup):
        fn()
    samples = []
    clock = time.perf_counter_ns
    for _ in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        samples.append((clock() - t0) / inner / 1e3)
    return Timing(statistics.median(samples), min(samples), max(samples), repeats)


def pin_to_one_core() -> str:
    """Run the rest of this process on one core (the targets are per core); returns a note."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return f"pinned to CPU {cpus[-1]} of {len(cpus)}"
    except (AttributeError, OSError) as e:  # not Linux
        return f"not pinned ({e})"


def machine() -> dict:
    """Facts that make a figure comparable: CPU, cores, Python, numpy, date."""
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "os": f"{platform.system()} {platform.release()}",
        "date": _dt.date.today().isoformat(),
    }


def update_docs_section(title: str, body: str, path: Path = DOCS_PATH) -> Path:
    """Replace (or append) the ``## title`` section of docs/benchmarks.md with ``body``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = path.read_text() if path.exists() else (
        "# Benchmarks\n\nEvery table here is written by the command named in its section; "
        "rerun it to regenerate. Medians over the stated repetitions, one core.\n"
    )
    section = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text).rstrip() + "\n"
    else:
        text = text.rstrip() + "\n\n" + section
    path.write_text(text)
    return path
