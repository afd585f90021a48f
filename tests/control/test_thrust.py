"""Thrust model (PX4 THR_MDL_FAC) and the hover-thrust estimator (§VIII-D)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.base import make_controller
from offboard.control.thrust import HoverThrustEstimator, ThrustModel
from tests.control.helpers import vehicle_and_gains
from tests.control.reference import hover_reference
from tests.control.rigid_body import RigidBody, simulate


def test_px4_model_values():
    """GIVEN THR_MDL_FAC = 0.3 and 20 N full thrust WHEN commands are mapped THEN thrust = ((1-a) c + a c^2) T_max."""
    m = ThrustModel(20.0, 0.3)
    for c in (0.0, 0.25, 0.5, 1.0):
        assert m.normalized_to_newtons(c) == pytest.approx((0.7 * c + 0.3 * c * c) * 20.0)
    assert m.newtons_to_normalized(m.normalized_to_newtons(0.5)) == pytest.approx(0.5)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(fac=st.floats(0.0, 1.0), cmd=st.floats(0.0, 1.0))
def test_round_trip_and_monotone(fac, cmd):
    """GIVEN any THR_MDL_FAC and command WHEN mapped to newtons and back THEN the command returns; the map is increasing."""
    m = ThrustModel(15.0, fac)
    assert m.newtons_to_normalized(m.normalized_to_newtons(cmd)) == pytest.approx(cmd, abs=1e-9)
    assert m.normalized_to_newtons(min(1.0, cmd + 1e-3)) >= m.normalized_to_newtons(cmd)


def test_out_of_range_is_clipped():
    """GIVEN thrust beyond the model's range WHEN normalized THEN the command is clipped to [0, 1]."""
    m = ThrustModel(10.0, 0.5)
    assert m.newtons_to_normalized(-1.0) == 0.0
    assert m.newtons_to_normalized(11.0) == 1.0
    assert m.normalized_to_newtons(1.5) == 10.0


def test_from_hover_puts_the_hover_command_at_mg():
    """GIVEN a hover command of 0.4 WHEN the model is built around it THEN that command gives m g."""
    m = ThrustModel.from_hover(4.9, 0.4, 0.3)
    assert m.normalized_to_newtons(0.4) == pytest.approx(4.9)
    assert m.hover_normalized(4.9) == pytest.approx(0.4)


def test_from_config_reads_the_vehicle_gains():
    """GIVEN the px4_250 vehicle WHEN the model comes from its config THEN it is the gains file's
    model: linear, since PX4 compensates THR_MDL_FAC in its output driver."""
    v, g = vehicle_and_gains("px4_250")
    m = ThrustModel.from_config(v)
    assert (m.thrust_max_n, m.thr_mdl_fac) == (g.thrust_model.thrust_max_n, 0.0) == (27.65, 0.0)
    assert ThrustModel.from_config(g) == m == ThrustModel.from_config(g.thrust_model)


def test_invalid_models_are_refused():
    with pytest.raises(ValueError):
        ThrustModel(0.0)
    with pytest.raises(ValueError):
        ThrustModel(10.0, 1.5)


def test_estimator_converges_on_exact_vertical_dynamics():
    """GIVEN noise-free samples of a vehicle 20 % heavier than nominal, with varying thrust and tilt
    WHEN the filter runs at 100 Hz THEN its mass is within 0.5 % after 2 s."""
    v, g = vehicle_and_gains("hummingbird")
    est = HoverThrustEstimator(g.hover_estimator, v.mass_kg, v.gravity_m_s2)
    m_true, grav = 1.2 * v.mass_kg, v.gravity_m_s2
    vz, b3z_prev, u_prev = 0.0, 1.0, 0.0
    rng = np.random.default_rng(0)
    for k in range(200):
        t = 0.01 * k
        b3z = math.cos(0.3 * math.sin(t))
        if k > 0:  # the thrust of the last tick acted over [t - dt, t]
            vz += 0.01 * (u_prev * 0.5 * (b3z + b3z_prev) / m_true - grav)
        u = m_true * grav * (1.0 + 0.1 * rng.normal())
        est.update(t, vz, b3z, u)
        b3z_prev, u_prev = b3z, u
    assert est.mass_kg == pytest.approx(m_true, rel=5e-3)
    assert est.hover_thrust_n == pytest.approx(m_true * grav, rel=5e-3)


def test_estimator_rejects_an_outlier():
    """GIVEN a hover sequence with one velocity spike WHEN filtered THEN the spike is gated out and the estimate stays."""
    v, g = vehicle_and_gains("hummingbird")
    est = HoverThrustEstimator(g.hover_estimator, v.mass_kg, v.gravity_m_s2)
    for k in range(100):
        est.update(0.01 * k, 5.0 if k == 50 else 0.0, 1.0, v.hover_thrust_n)
    assert est.rejected >= 1
    assert est.mass_kg == pytest.approx(v.mass_kg, rel=1e-3)


@pytest.mark.parametrize("name", ["se3", "pid", "lqr", "lqr_full"])
def test_controllers_do_not_sag_after_a_20_percent_mass_step(name):
    """GIVEN hover and the mass stepping up 20 % at 1 s (a grasped payload) WHEN the estimator is on THEN its estimate
    converges within 1 % by 3 s after the step and altitude returns within 5 mm; with it off, the P-only laws sag."""
    v, g = vehicle_and_gains("hummingbird")
    mass = lambda t: v.mass_kg * (1.2 if t >= 1.0 else 1.0)  # noqa: E731
    inner = "direct" if name == "lqr_full" else "se3"
    c = make_controller(name, v, g)
    log = simulate(v, g, c, hover_reference([0, 0, 1.5]), 4.0, RigidBody(v, [0, 0, 1.5]), inner=inner, mass_schedule=mass)
    assert c.hover_estimator.mass_kg == pytest.approx(1.2 * v.mass_kg, rel=0.01)
    assert abs(log.position_m[-1, 2] - 1.5) < 0.005
    assert (log.position_m[:, 2] - 1.5).min() > -0.02
    if name != "pid":  # no integrator: the sag is 0.2 m g / k_p
        off = dataclasses.replace(g, hover_estimator=dataclasses.replace(g.hover_estimator, enabled=False))
        c = make_controller(name, v, off)
        log = simulate(v, off, c, hover_reference([0, 0, 1.5]), 4.0, RigidBody(v, [0, 0, 1.5]), inner=inner, mass_schedule=mass)
        assert log.position_m[-1, 2] - 1.5 < -0.03
        if name == "se3":
            assert log.position_m[-1, 2] - 1.5 == pytest.approx(-0.2 * v.hover_thrust_n / g.se3.k_position_n_per_m[2], rel=0.02)
