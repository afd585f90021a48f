"""PID cascade: yaw across +-pi (§IV-D), integrators, anti-windup, dt from successive t_s."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.control.pid import PIDAttitudeController, PIDController
from offboard.frames import quat_from_euler_zyx
from offboard.types import AttitudeThrust, FlatOutput
from tests.control.helpers import hover_state, vehicle_and_gains


def _setpoint(roll, pitch, yaw):
    z = np.zeros(3)
    return AttitudeThrust(quat_from_euler_zyx(roll, pitch, yaw), z, z, 5.0, 0.3)


@pytest.mark.parametrize("ref_deg,actual_deg,expected_err_deg", [(179.0, -179.0, -2.0), (-179.0, 179.0, 2.0), (170.0, -100.0, -90.0)])
def test_yaw_error_takes_the_short_way_across_pi(ref_deg, actual_deg, expected_err_deg):
    """GIVEN reference and vehicle yaw on either side of the +-pi cut WHEN the attitude PID runs THEN the yaw moment is k_p times the short-way error."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDAttitudeController(v, g)
    q = quat_from_euler_zyx(0.0, 0.0, math.radians(actual_deg))
    m = c.update(0.0, q, np.zeros(3), _setpoint(0.0, 0.0, math.radians(ref_deg)))
    assert m[2] == pytest.approx(g.pid.attitude_p_n_m_per_rad[2] * math.radians(expected_err_deg), rel=1e-9)
    np.testing.assert_allclose(m[:2], 0.0, atol=1e-12)


def test_roll_error_takes_the_short_way_too():
    """GIVEN roll 179 deg desired and -179 deg actual WHEN the attitude PID runs THEN the roll moment is for +2 deg."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDAttitudeController(v, g)
    m = c.update(0.0, quat_from_euler_zyx(math.radians(-179), 0, 0), np.zeros(3), _setpoint(math.radians(179), 0, 0))
    assert m[0] == pytest.approx(g.pid.attitude_p_n_m_per_rad[0] * math.radians(-2.0), rel=1e-6)


def test_position_setpoint_uses_reference_yaw_across_pi():
    """GIVEN a reference yaw of 179 deg and a vehicle at -179 deg WHEN the position PID runs THEN the setpoint yaw is the reference's (no 358 deg turn)."""
    v, g = vehicle_and_gains("hummingbird")
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.0]), yaw_rad=math.radians(179))
    out = PIDController(v, g).update(0.0, hover_state([0, 0, 1.0], math.radians(-179)), ref)
    w, x, y, z = out.attitude_q_enu_flu
    assert math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))) == pytest.approx(179.0)


def test_first_call_does_not_integrate_and_dt_comes_from_t_s():
    """GIVEN a constant position error WHEN updated at t = 10.0, 10.0, 10.5 THEN the integral is 0, 0, 0.5 s times the error."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDController(v, g)
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.0]))
    s = hover_state([0.0, 0.0, 0.9])
    c.update(10.0, s, ref)
    assert c.integral_m_s == (0.0, 0.0, 0.0)
    c.update(10.0, s, ref)
    assert c.integral_m_s == (0.0, 0.0, 0.0)
    c.update(10.5, s, ref)
    assert c.integral_m_s[2] == pytest.approx(0.05)


def test_integral_removes_the_sag_without_the_estimator():
    """GIVEN the estimator disabled and the vehicle 20 % heavier than modelled WHEN hovering THEN the integral holds altitude."""
    from tests.control.reference import hover_reference
    from tests.control.rigid_body import RigidBody, simulate

    v, g = vehicle_and_gains("hummingbird")
    g = dataclasses.replace(g, hover_estimator=dataclasses.replace(g.hover_estimator, enabled=False))
    c = PIDController(v, g)
    body = RigidBody(v, [0, 0, 1.5])
    log = simulate(v, g, c, hover_reference([0, 0, 1.5]), 12.0, body, mass_schedule=lambda t: 1.2 * v.mass_kg)
    assert abs(log.position_m[-1, 2] - 1.5) < 0.01


def test_anti_windup_freezes_the_integral_while_tilt_saturates():
    """GIVEN a 50 m horizontal error (tilt limited) WHEN updated for 5 s THEN the x integral stays 0."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDController(v, g)
    ref = FlatOutput.hover(np.array([50.0, 0.0, 1.0]))
    for k in range(500):
        c.update(0.01 * k, hover_state([0.0, 0.0, 1.0]), ref)
    assert c.integral_m_s[0] == 0.0


def test_both_horizontal_integrals_freeze_while_tilt_limited_and_resume_after():
    """GIVEN a diagonal 50 m error (tilt limited) WHEN updated for 1 s THEN the x and y integrals stay 0; GIVEN then a
    5 cm error (no tilt limit) WHEN updated 51 times, 10 ms apart THEN each integral is 0.51 s times its error (each
    update integrates the error it sees over the interval since the previous time stamp)."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDController(v, g)
    far = FlatOutput.hover(np.array([50.0, -30.0, 1.0]))
    for k in range(101):
        c.update(0.01 * k, hover_state([0.0, 0.0, 1.0]), far)
    assert c.integral_m_s[:2] == (0.0, 0.0)
    near = FlatOutput.hover(np.array([0.05, -0.03, 1.0]))
    for k in range(101, 152):
        c.update(0.01 * k, hover_state([0.0, 0.0, 1.0]), near)
    np.testing.assert_allclose(c.integral_m_s[:2], (0.05 * 0.51, -0.03 * 0.51), rtol=1e-9)


def test_integral_is_bounded_by_its_limit():
    """GIVEN a persistent small error WHEN integrated for a long time THEN |k_i * integral| stops at the configured limit."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDController(v, g)
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.0]))
    for k in range(3000):
        c.update(0.01 * k, hover_state([0.0, 0.0, 0.95]), ref)
    assert g.pid.position_i_1_s3[2] * c.integral_m_s[2] == pytest.approx(g.pid.position_integral_limit_m_s2[2])


def test_thrust_saturation_stops_the_vertical_integral():
    """GIVEN a 100 m climb demand (thrust at max) WHEN updated THEN the z integral does not grow."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDController(v, g)
    ref = FlatOutput.hover(np.array([0.0, 0.0, 100.0]))
    for k in range(100):
        out = c.update(0.01 * k, hover_state([0.0, 0.0, 1.0]), ref)
    assert out.thrust_n == g.limits.thrust_max_n
    assert c.integral_m_s[2] == 0.0


def test_tilt_compensation_keeps_altitude_priority():
    """GIVEN a lateral error that tilts the setpoint by theta WHEN thrust is computed THEN u1 = m g / cos(theta) (vertical part kept)."""
    v, g = vehicle_and_gains("hummingbird")
    g = dataclasses.replace(g, hover_estimator=dataclasses.replace(g.hover_estimator, enabled=False))
    ref = FlatOutput.hover(np.array([0.05, 0.0, 1.0]))
    out = PIDController(v, g).update(0.0, hover_state([0.0, 0.0, 1.0]), ref)
    w, x, y, z = out.attitude_q_enu_flu
    b3z = 1 - 2 * (x * x + y * y)
    assert b3z < 0.999
    assert out.thrust_n * b3z == pytest.approx(v.hover_thrust_n, rel=1e-12)


def test_attitude_integral_state():
    """GIVEN a constant roll error WHEN the attitude PID integrates 1 s in 10 steps THEN its output grows by k_i * error * 0.9 s."""
    v, g = vehicle_and_gains("hummingbird")
    c = PIDAttitudeController(v, g)
    q = quat_from_euler_zyx(0.0, 0.0, 0.0)
    sp = _setpoint(0.01, 0.0, 0.0)
    m0 = c.update(0.0, q, np.zeros(3), sp)[0]
    for k in range(1, 10):
        m = c.update(0.1 * k, q, np.zeros(3), sp)[0]
    assert m - m0 == pytest.approx(g.pid.attitude_i_n_m_per_rad_s[0] * 0.01 * 0.9, rel=1e-9)
