"""Tests of sitl_stub.sim's per-vehicle rules, on a VehicleSim built in process (real UDP links on free
ports, no stub loop): which setpoints answer a lockstep tick, and the vision-mismatch warning."""

from __future__ import annotations

import math
import os
import socket
import time
from types import SimpleNamespace

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from offboard.config import load_vehicle  # noqa: E402
from sitl_stub.autopilot import VisionOdometry  # noqa: E402
from sitl_stub.mavlink_io import time_boot_ms  # noqa: E402
from sitl_stub.physics import PhysicsOptions, Quadrotor  # noqa: E402
from sitl_stub.sim import PortPlan, SimParams, Simulation, build_vehicle, load_sitl_config  # noqa: E402
from sitl_stub.world import World  # noqa: E402

VEHICLE = load_vehicle("hummingbird")


class FakeMocap:
    """A mocap sink with the options the loop reads (rate, latency); publishes nothing."""

    def __init__(self, rate_hz: float = 200.0, latency_s: float = 0.0) -> None:
        self.options = SimpleNamespace(rate_hz=rate_hz, latency_s=latency_s)
        self.dropouts = 0

    def on_tick(self, t_s, true_pose):
        return []


@pytest.fixture
def vehicle_sim():
    made = []

    def make(mocap=None, start_velocity=(0.0, 0.0, 0.0)):
        quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal())
        s0 = quad.rest_state(0.0, 0.0)
        quad.reset(type(s0)(0.0, np.array([0.0, 0.0, 2.0]), np.array(start_velocity, float), s0.attitude_q_enu_flu,
                            np.zeros(3)))  # fmt: skip
        ports = PortPlan(onboard_local=0, onboard_remote=9, gcs_local=-1)
        v = build_vehicle(0, VEHICLE, load_sitl_config(), ports, quad, mocap)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


def send_setpoint(v, stamp_ms: int) -> None:
    """One valid SET_ATTITUDE_TARGET (level, some thrust) stamped ``stamp_ms``, to the vehicle's onboard link."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    buf = mav.set_attitude_target_encode(stamp_ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.3).pack(mav)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.sendto(buf, ("127.0.0.1", v.links[0].link.local_port))
    finally:
        s.close()


def poll_until_received(v, t_s: float, count: int) -> None:
    deadline = time.monotonic() + 5.0
    while v.setpoints_received < count:
        assert time.monotonic() < deadline, "setpoint not received"
        v.poll(t_s, time.monotonic())


def test_setpoint_stamped_far_ahead_answers_no_tick_but_is_flown(vehicle_sim):
    """GIVEN a vehicle with 200 Hz mocap at simulated t = 1.000 s
    WHEN a valid setpoint stamped 1000 ms arrives THEN it answers the tick captured at 1.000 s;
    WHEN one stamped 60 s ahead arrives THEN it is the setpoint in force (flown) but answers neither the
    next tick (1.005 s) nor any later one, and does not count as streaming;
    WHEN one stamped within a mocap period ahead (1.009 s at t = 1.005 s) arrives THEN it answers 1.005 s,
    but not the tick of 1.010 s, not yet captured when it came."""
    v = vehicle_sim(FakeMocap(rate_hz=200.0))
    assert v.answer_lead_ms == 5
    poll_until_received(v, 1.0, 0)
    send_setpoint(v, 1000)
    poll_until_received(v, 1.0, 1)
    assert v.answered(time_boot_ms(1.0) - 1)
    wall_before = v.last_setpoint_wall_s
    send_setpoint(v, 61_000)
    poll_until_received(v, 1.0, 2)
    assert v.autopilot.last_setpoint.time_boot_ms == 61_000  # applied as a setpoint
    for c in (1.005, 1.010, 2.0, 60.0, 61.0):
        assert not v.answered(time_boot_ms(c) - 1), c
    assert v.last_setpoint_wall_s == wall_before  # no evidence that it follows the stub's clock
    send_setpoint(v, 1009)
    poll_until_received(v, 1.005, 3)
    assert v.answered(time_boot_ms(1.005) - 1)
    assert not v.answered(time_boot_ms(1.010) - 1)


def test_setpoint_ahead_bound_follows_the_sync_rate_without_mocap(vehicle_sim):
    """GIVEN a vehicle without mocap in a loop syncing at [sim] mocap_rate_hz = 50 Hz
    THEN a setpoint may be stamped up to 20 ms ahead of its arrival tick (it answers that tick), not 21."""
    v = vehicle_sim(None)
    sim = Simulation([v], SimParams(mocap_rate_hz=50.0), lockstep=True)
    assert v.answer_lead_ms == 20
    send_setpoint(v, 520)
    poll_until_received(v, 0.5, 1)
    assert v.answered(time_boot_ms(0.5) - 1)
    assert not v.answered(time_boot_ms(0.52) - 1)
    send_setpoint(v, 541)
    poll_until_received(v, 0.52, 2)
    assert not v.answered(time_boot_ms(0.52) - 1)
    send_setpoint(v, 540)
    poll_until_received(v, 0.52, 3)
    assert v.answered(time_boot_ms(0.52) - 1)
    del sim


def fly_and_record(v, steps: int) -> dict[int, tuple[float, float, float]]:
    """Step the vehicle (motors off: ballistic), recording its true position per step (key: ms)."""
    truth = {}
    for _ in range(steps):
        x = v.quad.state_floats()
        truth[time_boot_ms(v.quad.t_s)] = (x[0], x[1], x[2])
        v.step(1e-3)
    x = v.quad.state_floats()
    truth[time_boot_ms(v.quad.t_s)] = (x[0], x[1], x[2])
    return truth


def odometry(t_s: float, enu, offset_north_m: float = 0.0) -> VisionOdometry:
    e, n, u = enu
    return VisionOdometry(int(round(t_s * 1e6)), np.array([n + offset_north_m, e, -u]), np.array([1.0, 0, 0, 0]), 2, 1)


def vision_warnings(v) -> list[str]:
    return [s.text for s in v.statustexts if "Vision position" in s.text]


@pytest.mark.parametrize("latency_s", [0.02, 0.1])
def test_vision_check_allows_for_mocap_latency_at_the_odometry_time(vehicle_sim, latency_s):
    """GIVEN a vehicle moving at 8 m/s east with mocap latency L (20 or 100 ms: 0.16 or 0.8 m of travel)
    WHEN the app's ODOMETRY is the correct position of L ago, stamped with its own time
    THEN no mismatch is warned;
    WHEN it is stamped so but 1 m off THEN the warning comes, with the 1 m."""
    v = vehicle_sim(FakeMocap(rate_hz=200.0, latency_s=latency_s), start_velocity=(8.0, 0.0, 0.0))
    truth = fly_and_record(v, 300)
    t = v.quad.t_s
    t_est = round(t - latency_s, 3)
    v._check_vision(t, odometry(t_est, truth[time_boot_ms(t_est)]))
    assert vision_warnings(v) == []
    v._check_vision(t, odometry(t_est, truth[time_boot_ms(t_est)], offset_north_m=1.0))
    (text,) = vision_warnings(v)
    assert "1.00 m" in text


def test_vision_check_with_a_foreign_time_stamp_allows_only_the_latency(vehicle_sim):
    """GIVEN a vehicle moving at 8 m/s east with 50 ms mocap latency (5 ms capture period)
    WHEN the ODOMETRY carries a time stamp of another clock (0 us, far outside the history)
    THEN a correct position of up to latency + one period ago passes, one of 150 ms ago (1.2 m behind) is
    warned, with its distance to the nearest truth of the allowed window (about 0.8 m)."""
    v = vehicle_sim(FakeMocap(rate_hz=200.0, latency_s=0.05), start_velocity=(8.0, 0.0, 0.0))
    truth = fly_and_record(v, 400)
    t = v.quad.t_s
    v._check_vision(t, odometry(0.0, truth[time_boot_ms(t - 0.05)]))
    v._check_vision(t, odometry(0.0, truth[time_boot_ms(t - 0.055)]))
    assert vision_warnings(v) == []
    old = truth[time_boot_ms(t - 0.15)]
    v._check_vision(t, odometry(0.0, old))
    (text,) = vision_warnings(v)
    t_ms = time_boot_ms(t)
    nearest = min(math.dist(old, truth[ms]) for ms in range(t_ms - 55, t_ms + 1))
    assert nearest > 0.7 and f"{nearest:.2f} m" in text


def test_vision_check_without_latency_still_flags_a_stale_estimate(vehicle_sim):
    """GIVEN no mocap latency and a vehicle moving at 8 m/s WHEN the ODOMETRY is the position of 100 ms ago
    (0.8 m behind) but stamped now THEN it is warned: only the estimate's own time excuses an offset."""
    v = vehicle_sim(FakeMocap(rate_hz=200.0, latency_s=0.0), start_velocity=(8.0, 0.0, 0.0))
    truth = fly_and_record(v, 300)
    t = v.quad.t_s
    v._check_vision(t, odometry(t, truth[time_boot_ms(t - 0.1)]))
    assert len(vision_warnings(v)) == 1
    assert math.isfinite(t)
