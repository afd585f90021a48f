"""One conformance suite run over every controller (RotorPy's signature test, PX4's validity checks)."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from offboard.control.base import CONTROLLER_NAMES, Controller, make_controller
from offboard.frames import quat_to_rotmat
from offboard.types import AttitudeThrust, FlatOutput, VehicleState
from tests.control.helpers import CONTROLLERS, VEHICLES, hover_state, random_reference, random_state, vehicle_and_gains

CASES = [(c, v) for c in CONTROLLERS for v in VEHICLES]


def test_every_controller_is_listed():
    """GIVEN the factory WHEN asked for its names THEN they are exactly the controllers under test."""
    assert tuple(CONTROLLER_NAMES) == CONTROLLERS


@pytest.mark.parametrize("name,vehicle_name", CASES)
def test_same_interface(name, vehicle_name):
    """GIVEN any controller WHEN inspected THEN it has update(t_s, state, reference) -> AttitudeThrust and reset()."""
    v, g = vehicle_and_gains(vehicle_name)
    c = make_controller(name, v, g)
    assert isinstance(c, Controller)
    assert c.name == name
    sig = inspect.signature(c.update)
    assert list(sig.parameters) == ["t_s", "state", "reference"]
    hints = inspect.get_annotations(type(c).update, eval_str=True)
    assert hints["state"] is VehicleState and hints["reference"] is FlatOutput and hints["return"] is AttitudeThrust
    assert list(inspect.signature(c.reset).parameters) == []


@pytest.mark.parametrize("name,vehicle_name", CASES)
def test_finite_outputs_for_random_states(name, vehicle_name):
    """GIVEN random states and references (seeded) WHEN updated in sequence THEN every output is finite and within limits."""
    v, g = vehicle_and_gains(vehicle_name)
    c = make_controller(name, v, g)
    rng = np.random.default_rng(1234)
    for k in range(300):
        t = 0.01 * k
        out = c.update(t, random_state(rng, t), random_reference(rng, t))
        assert isinstance(out, AttitudeThrust)
        assert out.attitude_q_enu_flu.shape == (4,) and out.body_rate_flu_rad_s.shape == (3,)
        assert out.angular_acceleration_flu_rad_s2.shape == (3,)
        assert np.all(np.isfinite(out.attitude_q_enu_flu))
        assert abs(np.linalg.norm(out.attitude_q_enu_flu) - 1.0) < 1e-12
        assert np.all(np.isfinite(out.body_rate_flu_rad_s)) and np.all(np.isfinite(out.angular_acceleration_flu_rad_s2))
        assert g.limits.thrust_min_n - 1e-12 <= out.thrust_n <= g.limits.thrust_max_n + 1e-12
        assert 0.0 <= out.thrust_normalized <= 1.0
        if name == "lqr_full":
            assert out.moments_flu_n_m.shape == (3,) and np.all(np.isfinite(out.moments_flu_n_m))
        else:
            assert out.moments_flu_n_m is None
        if name != "lqr_full":  # the full-state law does not command a tilt: it tracks the reference's
            b3 = quat_to_rotmat(out.attitude_q_enu_flu)[:, 2]
            assert math.acos(min(1.0, b3[2])) <= g.limits.max_tilt_rad + 1e-9


@pytest.mark.parametrize("name,vehicle_name", CASES)
@pytest.mark.parametrize("yaw_rad", [0.0, 1.0, math.pi - 1e-3, -2.5])
def test_hover_equilibrium_is_exactly_mg_and_level(name, vehicle_name, yaw_rad):
    """GIVEN the vehicle at rest on a hover reference WHEN updated THEN thrust is m g exactly, attitude level at the reference yaw, no rates, zero moments."""
    v, g = vehicle_and_gains(vehicle_name)
    c = make_controller(name, v, g)
    p = np.array([0.3, -1.0, 1.5])
    for k in range(3):  # also after integrating (PID) and estimating (hover thrust) on equilibrium samples
        out = c.update(0.01 * k, hover_state(p, yaw_rad, 0.01 * k), FlatOutput.hover(p, yaw_rad, 0.01 * k))
        assert out.thrust_n == pytest.approx(v.mass_kg * v.gravity_m_s2, rel=1e-12)
        R_d = quat_to_rotmat(out.attitude_q_enu_flu)
        expected = np.array([[math.cos(yaw_rad), -math.sin(yaw_rad), 0], [math.sin(yaw_rad), math.cos(yaw_rad), 0], [0, 0, 1]])
        np.testing.assert_allclose(R_d, expected, atol=1e-12)
        np.testing.assert_allclose(out.body_rate_flu_rad_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(out.angular_acceleration_flu_rad_s2, 0.0, atol=1e-12)
        model_n = c.thrust_model.normalized_to_newtons(out.thrust_normalized)
        assert model_n == pytest.approx(out.thrust_n, rel=1e-12)
        if out.moments_flu_n_m is not None:
            np.testing.assert_allclose(out.moments_flu_n_m, 0.0, atol=1e-12)


@pytest.mark.parametrize("name,vehicle_name", CASES)
def test_quaternion_and_its_negative_give_the_same_command(name, vehicle_name):
    """GIVEN a state and the same state with -q WHEN updated from a fresh controller THEN the outputs are identical."""
    v, g = vehicle_and_gains(vehicle_name)
    rng = np.random.default_rng(7)
    ca, cb = make_controller(name, v, g), make_controller(name, v, g)
    for _ in range(20):
        s = random_state(rng)
        r = random_reference(rng)
        neg = VehicleState(s.t_s, s.position_enu_m, s.velocity_enu_m_s, -s.attitude_q_enu_flu, s.omega_flu_rad_s)
        ca.reset()
        cb.reset()
        a = ca.update(0.0, s, r)
        b = cb.update(0.0, neg, r)
        np.testing.assert_allclose(quat_to_rotmat(a.attitude_q_enu_flu), quat_to_rotmat(b.attitude_q_enu_flu), atol=1e-12)
        assert a.thrust_n == pytest.approx(b.thrust_n, abs=1e-12)
        np.testing.assert_allclose(a.body_rate_flu_rad_s, b.body_rate_flu_rad_s, atol=1e-12)
        if a.moments_flu_n_m is not None:
            np.testing.assert_allclose(a.moments_flu_n_m, b.moments_flu_n_m, atol=1e-9)


@pytest.mark.parametrize("name,vehicle_name", CASES)
def test_reset_forgets_memory(name, vehicle_name):
    """GIVEN a controller that ran on offset states WHEN reset THEN its next output equals a fresh controller's."""
    v, g = vehicle_and_gains(vehicle_name)
    c = make_controller(name, v, g)
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.5]))
    for k in range(50):
        c.update(0.01 * k, hover_state([0.2, -0.1, 1.2], 0.0, 0.01 * k), ref)
    c.reset()
    s = hover_state([0.1, 0.1, 1.4], 0.0, 5.0)
    a, b = c.update(5.0, s, ref), make_controller(name, v, g).update(5.0, s, ref)
    assert a.thrust_n == b.thrust_n
    np.testing.assert_array_equal(a.attitude_q_enu_flu, b.attitude_q_enu_flu)


def test_unknown_controller_name_is_refused():
    """GIVEN a name no controller has WHEN built THEN ValueError lists the known ones."""
    v, g = vehicle_and_gains("hummingbird")
    with pytest.raises(ValueError, match="se3"):
        make_controller("mpc", v, g)


def test_gains_default_to_the_vehicle_file():
    """GIVEN no gains WHEN a controller is built THEN configs/gains/<vehicle>.toml is used."""
    v, g = vehicle_and_gains("px4_250")
    c = make_controller("se3", v)
    assert c.gains.source == g.source
    np.testing.assert_array_equal(c.gains.se3.k_position_n_per_m, g.se3.k_position_n_per_m)


@pytest.mark.parametrize("name,vehicle_name", CASES)
def test_free_fall_reference_gives_a_finite_command(name, vehicle_name):
    """GIVEN a reference in free fall (r'' = -g a3: no thrust direction, eq. 9) WHEN updated THEN outputs are finite and thrust >= eps."""
    v, g = vehicle_and_gains(vehicle_name)
    z = np.zeros(3)
    ref = FlatOutput(0.0, np.array([0.0, 0.0, 2.0]), z, np.array([0.0, 0.0, -v.gravity_m_s2]), np.ones(3), np.ones(3), 0.3)
    out = make_controller(name, v, g).update(0.0, hover_state([0.0, 0.0, 2.0]), ref)
    assert np.all(np.isfinite(out.attitude_q_enu_flu)) and np.all(np.isfinite(out.body_rate_flu_rad_s))
    assert out.thrust_n >= g.limits.thrust_min_n


@pytest.mark.parametrize("name,vehicle_name", CASES)
@pytest.mark.parametrize("yaw_rad", [0.0, 1.0])
def test_thrust_along_c2_reference_gives_a_finite_command(name, vehicle_name, yaw_rad):
    """GIVEN a reference whose thrust r'' + g a3 is horizontal along c2 (b3 = c2: no heading, eq. 11) WHEN updated
    THEN no exception, the outputs are finite, the quaternion is a unit one and thrust is within its limits."""
    v, g = vehicle_and_gains(vehicle_name)
    c2 = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    acc = 5.0 * c2 - np.array([0.0, 0.0, v.gravity_m_s2])
    ref = FlatOutput(0.0, np.array([0.0, 0.0, 2.0]), np.zeros(3), acc, np.ones(3), np.ones(3), yaw_rad, 0.2, 0.1)
    out = make_controller(name, v, g).update(0.0, hover_state([0.0, 0.0, 2.0]), ref)
    assert np.all(np.isfinite(out.attitude_q_enu_flu)) and abs(np.linalg.norm(out.attitude_q_enu_flu) - 1.0) < 1e-12
    assert np.all(np.isfinite(out.body_rate_flu_rad_s)) and np.all(np.isfinite(out.angular_acceleration_flu_rad_s2))
    assert g.limits.thrust_min_n <= out.thrust_n <= g.limits.thrust_max_n
    if out.moments_flu_n_m is not None:
        assert np.all(np.isfinite(out.moments_flu_n_m))
