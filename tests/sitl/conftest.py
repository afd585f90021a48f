"""Fixtures for the SITL tests: start ``sitl_stub`` on free ports and stop it cleanly.

* ``stub_process``: a factory running ``python -m sitl_stub`` as a subprocess
  (``--print-ports`` tells the bound ports); stopped with SIGTERM, killed if it
  does not exit in time.
* ``stub_inprocess``: a factory running the same simulation in a thread of the
  test process, so a test can look at the autopilot and physics directly.
* ``mav_client``: a pymavlink connection bound to a free port *before* the stub
  starts, so the stub's first messages already reach it.

Every wait is a bounded loop on a message or a condition, never a sleep.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    """A UDP port free now on 127.0.0.1 (for clients such as MAVSDK that take a number)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def open_client(source_system: int = 255, source_component: int = 190):
    """A pymavlink UDP connection bound to a free loopback port; returns (connection, port)."""
    conn = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=source_system, source_component=source_component, dialect="common"
    )
    return conn, conn.port.getsockname()[1]


def recv(conn, types, timeout_s: float = 5.0, condition=None):
    """The first message of ``types`` (str or list) satisfying ``condition`` within ``timeout_s``, else None."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
        if m is not None and (condition is None or condition(m)):
            return m


def wait_until(predicate, timeout_s: float = 5.0, poll=None) -> bool:
    """Loop until ``predicate()`` is true (bounded). ``poll()`` is called between tries (e.g. to drain a socket)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if poll is not None:
            poll()
        else:
            select.select([], [], [], 0.01)  # yield the CPU to the simulation thread
    return predicate()


def command(conn, cmd: int, *params: float, target_system: int = 1, timeout_s: float = 5.0):
    """Send COMMAND_LONG and return its COMMAND_ACK (or None)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target_system, 1, cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout_s, condition=lambda m: m.command == cmd)


class StubProcess:
    """``python -m sitl_stub`` in a subprocess."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_stub", "--print-ports", *args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ready, _, _ = select.select([self.proc.stdout], [], [], 30.0)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise RuntimeError(f"sitl_stub did not start: {self.proc.stderr.read()}")
        self.info = json.loads(line)

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        return self.proc.returncode


class StubInProcess:
    """The same simulation in a background thread of the test process."""

    def __init__(self, args: list[str]) -> None:
        from sitl_stub.__main__ import build_parser, build_simulation

        self.sim, self.info = build_simulation(build_parser().parse_args(["--no-mocap", *args]))
        self.sim.status_stream = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.sim.run()
        except BaseException as e:  # reported by stop()
            self.error = e

    @property
    def vehicle(self):
        return self.sim.vehicles[0]

    def stop(self) -> None:
        self.sim.stop()
        self.thread.join(10.0)
        self.sim.close()
        if self.error is not None:
            raise self.error


def _base_args(client_port: int, extra: list[str]) -> list[str]:
    return ["--onboard-port", "0", "--onboard-remote-port", str(client_port), "--gcs-port", "-1", *extra]


@pytest.fixture
def stub_process():
    started: list[StubProcess] = []

    def start(client_port: int, *extra: str, mocap: bool = False) -> StubProcess:
        s = StubProcess([*([] if mocap else ["--no-mocap"]), *_base_args(client_port, list(extra))])
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


@pytest.fixture
def stub_inprocess():
    started: list[StubInProcess] = []

    def start(client_port: int, *extra: str) -> StubInProcess:
        s = StubInProcess(_base_args(client_port, list(extra)))
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


@pytest.fixture
def mav_client():
    opened = []

    def make(source_system: int = 255, source_component: int = 190):
        conn, port = open_client(source_system, source_component)
        opened.append(conn)
        return conn, port

    yield make
    for c in opened:
        c.close()


@pytest.fixture
def mav():
    """The helpers above, for test modules (``--import-mode=importlib`` forbids importing conftest)."""
    from types import SimpleNamespace

    return SimpleNamespace(
        recv=recv, command=command, wait_until=wait_until, free_udp_port=free_udp_port, mavutil=mavutil
    )
