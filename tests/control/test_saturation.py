"""Thrust-vector and tilt limits with altitude priority (PX4 limitTilt / thrust limiting)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.saturation import clamp, limit_thrust_vector, limit_tilt_roll_pitch

TILT = math.radians(45.0)
C, T = math.cos(TILT), math.tan(TILT)


def test_inside_limits_nothing_changes():
    """GIVEN a force inside every limit WHEN limited THEN it is returned unchanged and not flagged."""
    assert limit_thrust_vector(1.0, -0.5, 5.0, C, T, 0.5, 14.0) == (1.0, -0.5, 5.0, False)


def test_tilt_limit_keeps_the_vertical_component():
    """GIVEN a force tilted 70 deg WHEN limited to 45 deg THEN fz is kept and the horizontal part shrinks to fz tan(45)."""
    fx, fy, fz, sat = limit_thrust_vector(5.0 * math.tan(math.radians(70)), 0.0, 5.0, C, T, 0.5, 100.0)
    assert sat and fz == 5.0 and fx == pytest.approx(5.0) and fy == 0.0


def test_max_thrust_gives_priority_to_altitude():
    """GIVEN more force than the maximum, half of it horizontal WHEN limited THEN vertical is served first (up to the
    horizontal margin) and the horizontal part gets the rest."""
    fx, fy, fz, sat = limit_thrust_vector(8.0, 0.0, 12.0, C, T, 0.5, 10.0, horizontal_margin_n=2.0)
    assert sat
    assert fz == pytest.approx(math.sqrt(100.0 - 4.0))
    assert math.hypot(fx, fz) == pytest.approx(10.0)
    assert fx == pytest.approx(2.0)


def test_a_downward_demand_gives_the_least_upward_thrust():
    """GIVEN a force pointing down WHEN limited THEN it points up with magnitude >= eps (u1 > eps > 0, §VI)."""
    fx, fy, fz, sat = limit_thrust_vector(0.0, 0.0, -20.0, C, T, 0.5, 10.0)
    assert sat and fz > 0.0 and math.hypot(fx, fy, fz) == pytest.approx(0.5)


@settings(derandomize=True, max_examples=300, deadline=None)
@given(
    fx=st.floats(-100, 100), fy=st.floats(-100, 100), fz=st.floats(-100, 100),
    tilt_deg=st.floats(5.0, 85.0), tmin=st.floats(0.1, 2.0), tmax=st.floats(5.0, 50.0), margin=st.floats(0.0, 4.0),
)  # fmt: skip
def test_limits_always_hold(fx, fy, fz, tilt_deg, tmin, tmax, margin):
    """GIVEN any force and limits WHEN limited THEN tilt <= max, eps <= |f| <= max, and the horizontal direction is kept."""
    tilt = math.radians(tilt_deg)
    gx, gy, gz, _ = limit_thrust_vector(fx, fy, fz, math.cos(tilt), math.tan(tilt), tmin, tmax, margin)
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    assert tmin * (1 - 1e-9) <= n <= tmax * (1 + 1e-9)
    assert math.acos(min(1.0, gz / n)) <= tilt + 1e-9
    if math.hypot(gx, gy) > 1e-9 and math.hypot(fx, fy) > 1e-9:
        assert gx * fy - gy * fx == pytest.approx(0.0, abs=1e-6 * math.hypot(fx, fy) * math.hypot(gx, gy))
        assert gx * fx + gy * fy > 0.0


@settings(derandomize=True, max_examples=300, deadline=None)
@given(roll=st.floats(-50, 50), pitch=st.floats(-50, 50), tilt_deg=st.floats(5.0, 85.0))
def test_roll_pitch_tilt_limit_holds_for_any_linear_setpoint(roll, pitch, tilt_deg):
    """GIVEN any (unbounded) roll/pitch from a linear law WHEN limited THEN the true tilt acos(cos r cos p) <= max."""
    tilt = math.radians(tilt_deg)
    r, p, limited = limit_tilt_roll_pitch(roll, pitch, tilt)
    assert math.acos(math.cos(r) * math.cos(p)) <= tilt + 1e-9
    assert limited == (math.hypot(roll, pitch) > tilt)
    if limited:
        assert r * pitch - p * roll == pytest.approx(0.0, abs=1e-9 * (1 + abs(roll) + abs(pitch)))


def test_single_axis_tilt_is_limited_exactly():
    """GIVEN a pure roll of 80 deg WHEN limited to 45 deg THEN the roll is 45 deg."""
    r, p, limited = limit_tilt_roll_pitch(math.radians(80), 0.0, TILT)
    assert limited and r == pytest.approx(TILT) and p == 0.0


def test_clamp():
    assert clamp(5.0, 0.0, 1.0) == 1.0 and clamp(-5.0, 0.0, 1.0) == 0.0 and clamp(0.5, 0.0, 1.0) == 0.5
