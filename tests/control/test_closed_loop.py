"""Closed loop on the rigid-body integrator: the paper's grasp trajectory, and a 150 deg upset.

The cascade is the flight app's: the position-level controller at 100 Hz, its
AttitudeThrust through the thrust model (normalized, as the autopilot reads it)
into an attitude loop at 1 kHz; the full-state LQR's moments are applied
directly at 1 kHz. Rotor speeds saturate as eq. (3) dictates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.base import make_controller
from tests.control.helpers import VEHICLES, rotation_about, vehicle_and_gains
from tests.control.reference import END_M, PICKUP_M, PICKUP_T_S, GraspReference, hover_reference
from tests.control.rigid_body import RigidBody, simulate
from offboard.frames import rotmat_to_quat

# Tracking bounds (m) along the grasp trajectory: position-level laws with the reference's feed-forward.
GRASP_CASES = [
    ("se3", "se3", 0.01),
    ("pid", "se3", 0.06),
    ("pid", "pid", 0.06),
    ("lqr", "se3", 0.05),
    ("lqr", "lqr", 0.05),
    ("lqr_full", "direct", 0.01),
]


def test_reference_meets_the_grasp_boundary_conditions():
    """GIVEN the test reference WHEN sampled at 0, 2 and 4 s THEN it has the paper's boundary conditions, continuous to jerk at 2 s."""
    ref = GraspReference()
    d0, d2m, d2p, d4 = ref.derivatives(0.0), ref.derivatives(PICKUP_T_S - 1e-9), ref.derivatives(PICKUP_T_S), ref.derivatives(4.0)
    np.testing.assert_allclose(d0[0], [0.0, 0.0, 1.5])
    np.testing.assert_allclose(d0[1:4], 0.0, atol=1e-12)
    np.testing.assert_allclose(d2p[0], PICKUP_M, atol=1e-12)
    np.testing.assert_allclose(d2p[1], [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d2p[2:4], 0.0, atol=1e-9)
    np.testing.assert_allclose(d2m[:4], d2p[:4], atol=1e-6)
    np.testing.assert_allclose(d4[0], END_M, atol=1e-12)
    np.testing.assert_allclose(d4[1:4], 0.0, atol=1e-9)


@pytest.mark.parametrize("vehicle_name", VEHICLES)
@pytest.mark.parametrize("name,inner,bound_m", GRASP_CASES)
def test_all_controllers_track_the_grasp_trajectory(vehicle_name, name, inner, bound_m):
    """GIVEN the grasp trajectory and the vehicle at its start WHEN flown for 5 s THEN the position error stays within the
    bound, the pickup point is passed within it at 2 s, and the vehicle ends at rest at (3, 0, 1.5)."""
    v, g = vehicle_and_gains(vehicle_name)
    c = make_controller(name, v, g)
    log = simulate(v, g, c, GraspReference(), 5.0, RigidBody(v, [0.0, 0.0, 1.5]), inner=inner)
    err = log.position_error_m
    assert np.all(np.isfinite(err))
    assert err.max() < bound_m
    k = int(np.argmin(np.abs(log.t_s - PICKUP_T_S)))
    assert np.linalg.norm(log.position_m[k] - PICKUP_M) < bound_m
    assert np.linalg.norm(log.position_m[-1] - END_M) < 0.2 * bound_m


def test_yaw_reference_across_pi_is_tracked_the_short_way():
    """GIVEN hovering at yaw 170 deg and a reference at -170 deg WHEN the PID cascade flies THEN the vehicle turns 20 deg, not 340."""
    v, g = vehicle_and_gains("hummingbird")
    start = rotmat_to_quat(rotation_about((0, 0, 1), math.radians(170)))
    c = make_controller("pid", v, g)
    log = simulate(v, g, c, hover_reference([0, 0, 1.5], math.radians(-170)), 3.0,
                   RigidBody(v, [0, 0, 1.5], q=start), inner="pid")  # fmt: skip
    q = log.q
    yaw = np.unwrap(np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2)))
    assert math.degrees(yaw.max() - yaw.min()) < 25.0
    assert math.degrees(yaw[-1]) == pytest.approx(190.0, abs=1.0)


UPSET_CASES = [
    ("se3", "se3"),  # SE(3) position law + SE(3) attitude law
    ("pid", "pid"),  # the paper's PID cascade, eq. (39-46)
    ("pid", "se3"),  # PID offboard, SE(3) autopilot
    ("lqr", "se3"),  # cascade LQR offboard, SE(3) autopilot
    ("lqr", "lqr"),  # cascade LQR offboard, LQR attitude loop
    ("lqr_full", "direct"),  # full-state LQR, eq. (48)
]


def _upset_run(vehicle_name, name, inner, angle_deg=150.0, airmode=True):
    v, g = vehicle_and_gains(vehicle_name)
    q0 = rotmat_to_quat(rotation_about((1.0, 0.4, 0.0), math.radians(angle_deg)))
    c = make_controller(name, v, g)
    body = RigidBody(v, [0.0, 0.0, 3.0], q=q0, airmode=airmode)
    log = simulate(v, g, c, hover_reference([0, 0, 3.0]), 6.0, body, inner=inner)
    tilt = np.degrees(log.tilt_rad)
    recovered = bool(tilt[-1] < 2.0 and log.position_error_m[-1] < 0.05)
    return log, {
        "initial_tilt_deg": round(float(tilt[0]), 1),
        "final_tilt_deg": round(float(tilt[-1]), 1),
        "max_position_error_m": round(float(log.position_error_m.max()), 3),
        "final_position_error_m": round(float(log.position_error_m[-1]), 3),
        "altitude_lost_m": round(float(3.0 - log.position_m[:, 2].min()), 3),
        "recovered": recovered,
    }


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_se3_recovers_from_a_150_degree_attitude_error(vehicle_name):
    """GIVEN hover but the body turned 150 deg (b3 pointing down-ish), at rest WHEN SE(3) flies THEN it turns upright,
    loses less than 1 m of height, and is back on the hover point (the near-global attraction of §IV-D)."""
    log, rec = _upset_run(vehicle_name, "se3", "se3")
    assert rec["initial_tilt_deg"] > 140.0
    assert rec["recovered"], rec
    assert rec["altitude_lost_m"] < 1.0, rec
    assert log.psi[-1] < 1e-4


@pytest.mark.parametrize("vehicle_name", VEHICLES)
@pytest.mark.parametrize("name,inner", UPSET_CASES[1:])
def test_record_what_pid_and_lqr_do_after_a_150_degree_error(vehicle_name, name, inner, record_property, capsys):
    """GIVEN the same 150 deg upset WHEN the PID and LQR variants fly THEN the outcome is recorded (no claim is asserted:
    the paper only claims near-global attraction for SE(3)); the simulation itself must stay finite."""
    log, rec = _upset_run(vehicle_name, name, inner)
    for k, val in rec.items():
        record_property(k, val)
    with capsys.disabled():
        print(f"\n150 deg upset, {vehicle_name}, {name} + {inner} inner loop: {rec}")
    assert np.all(np.isfinite(log.position_m))


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_record_se3_upset_without_airmode(vehicle_name, record_property, capsys):
    """GIVEN the 150 deg upset and a mixer that may not raise thrust (PX4 airmode off) WHEN SE(3) flies THEN the outcome
    is recorded: eq. (53) commands eps while inverted, which leaves the rotors little differential to turn with."""
    log, rec = _upset_run(vehicle_name, "se3", "se3", airmode=False)
    for k, val in rec.items():
        record_property(k, val)
    with capsys.disabled():
        print(f"\n150 deg upset, {vehicle_name}, se3 + se3, airmode off: {rec}")
    assert np.all(np.isfinite(log.position_m))
