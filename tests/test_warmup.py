"""`python -m offboard.warmup`, which ./dev runs once at set-up, leaves nothing to compile.

numba compiles a kernel on its first call for the argument types it sees and caches
the machine code on disk. After one warm-up, a new process planning and simulating
must load every kernel from that cache: a compile there would be a pause of seconds
in the middle of a plan or a flight (a kernel the warm-up misses, or a second
specialization because a caller passes other array types). The truth is numba's own
compile events, recorded in a fresh process.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from offboard.warmup import warm_up

REPO = Path(__file__).resolve().parent.parent

_PROBE = """
import contextlib, io
import numba.core.event as ev
from offboard.cli import main
from offboard.warmup import warm_up
with ev.install_recorder("numba:compile") as rec, contextlib.redirect_stdout(io.StringIO()):
    warm_up()
    for mission in ("perch", "grasp", "tour"):
        for method in ("euler-lagrange", "qp", "osqp"):
            main(["plan", f"configs/missions/{mission}.toml", "--method", method, "--json", "--samples", "20"])
names = sorted({e.data["dispatcher"].py_func.__qualname__ for _, e in rec.buffer})
print(len(rec.buffer), names)
"""


def test_after_one_warm_up_a_new_process_compiles_nothing():
    """GIVEN one warm-up (this process)
    WHEN a new process warms up again and plans every bundled mission with every method
    through the command line
    THEN numba reports no compilation there: every kernel came from the cache."""
    assert warm_up() > 0.0
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], cwd=REPO, capture_output=True, text=True, timeout=240, check=True
    ).stdout.strip()
    assert out == "0 []", f"compiled in the second process (events, kernels): {out}"
