"""Tests of offboard.planner.feasibility.check_feasibility.

Each limit is violated in isolation by a trajectory whose offending quantity has a
closed form (a thrust bump, a tilt ramp, a yaw-rate ramp, a yaw wobble whose yaw
moment has to come from the rotors), and the first violating sample is found here
from that closed form. A property test compares every extreme and first violation
with the readable flatness map ``flat_to_state`` on random trajectories.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.config import load_vehicle
from offboard.planner.feasibility import FeasibilityLimits, FeasibilityReport, Violation, check_feasibility
from offboard.planner.flatness import flat_to_state
from offboard.types import FlatOutput

VEHICLES = {name: load_vehicle(name) for name in ("hummingbird", "px4_250")}
HB = VEHICLES["hummingbird"]
G = HB.gravity_m_s2


def flat_from(t, acc=None, jerk=None, snap=None, yaw=None, yaw_rate=None, yaw_acc=None) -> FlatOutput:
    """A FlatOutput at times t (N,) with the given (N, 3) / (N,) columns, zeros elsewhere."""
    n = len(t)
    z3 = np.zeros((n, 3))
    z1 = np.zeros(n)
    pick = lambda x, z: z if x is None else np.asarray(x, dtype=float)  # noqa: E731
    return FlatOutput(
        np.asarray(t, dtype=float), z3, z3, pick(acc, z3), pick(jerk, z3), pick(snap, z3),
        pick(yaw, z1), pick(yaw_rate, z1), pick(yaw_acc, z1),
    )  # fmt: skip


def first_true(mask: np.ndarray) -> int:
    idx = np.flatnonzero(mask)
    assert idx.size, "the test trajectory was meant to violate"
    return int(idx[0])


# --- feasible cases ----------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("yaw", [0.0, 2.0, -math.pi])
def test_hover_is_feasible(name, yaw):
    """GIVEN hover at some heading WHEN checked THEN feasible, thrust m g, no tilt or rate, every
    rotor at sqrt(m g / (4 k_f))."""
    v = VEHICLES[name]
    t = np.linspace(0.0, 2.0, 21)
    report = check_feasibility(flat_from(t, yaw=np.full(21, yaw)), v)
    assert report.feasible
    assert report.violations == ()
    assert report.first is None
    assert str(report) == "feasible"
    assert report.max_thrust_n == pytest.approx(v.mass_kg * v.gravity_m_s2, rel=1e-14)
    assert report.min_thrust_n == pytest.approx(v.mass_kg * v.gravity_m_s2, rel=1e-14)
    assert report.max_tilt_rad == pytest.approx(0.0, abs=1e-7)
    assert report.max_body_rate_rad_s == pytest.approx(0.0, abs=1e-12)
    hover_speed = math.sqrt(v.mass_kg * v.gravity_m_s2 / (4 * v.k_f))
    assert report.max_rotor_speed_rad_s == pytest.approx(hover_speed, rel=1e-12)
    assert report.min_rotor_speed_rad_s == pytest.approx(hover_speed, rel=1e-12)
    assert report.limits == FeasibilityLimits.from_vehicle(v)


def test_scalar_yaw_terms_are_accepted():
    """GIVEN a FlatOutput with scalar yaw, yaw rate and yaw acceleration (the dataclass defaults)
    WHEN checked THEN it is treated as constant over the samples."""
    t = np.linspace(0.0, 1.0, 11)
    z = np.zeros((11, 3))
    report = check_feasibility(FlatOutput(t, z, z, z, z, z, 0.5), HB)
    assert report.feasible


def test_single_sample():
    """GIVEN one sample with (3,) vectors WHEN checked THEN it is checked as a batch of one."""
    report = check_feasibility(FlatOutput.hover(np.array([0.0, 0.0, 1.0]), yaw_rad=1.0, t_s=3.0), HB)
    assert report.feasible
    assert report.max_thrust_n == pytest.approx(HB.mass_kg * G)


# --- one limit at a time -----------------------------------------------------------------


def test_thrust_bump_violates_at_the_analytic_first_time():
    """GIVEN a vertical acceleration bump r''_z = P exp(-((t - t0)/s)^2), peak thrust m (g + P) = 14.4 N
    above thrust_max 14 N WHEN checked THEN the only violation is thrust, at the first sample where
    m (g + r''_z) > 14 N, with that value; the maximum is the analytic peak."""
    P, t0, s = 19.0, 1.0, 0.2
    t = np.linspace(0.0, 2.0, 201)  # contains t0
    e = np.exp(-(((t - t0) / s) ** 2))
    acc = np.zeros((201, 3))
    jerk = np.zeros((201, 3))
    snap = np.zeros((201, 3))
    acc[:, 2] = P * e
    jerk[:, 2] = P * e * (-2.0 * (t - t0) / s**2)
    snap[:, 2] = P * e * (4.0 * (t - t0) ** 2 / s**4 - 2.0 / s**2)
    report = check_feasibility(flat_from(t, acc, jerk, snap), HB)

    thrust = HB.mass_kg * (G + acc[:, 2])
    i = first_true(thrust > HB.thrust_max_n)
    assert not report.feasible
    assert [v.quantity for v in report.violations] == ["thrust"]
    (violation,) = report.violations
    assert violation.t_s == t[i]
    assert violation.value == pytest.approx(thrust[i], rel=1e-12)
    assert violation.limit == HB.thrust_max_n
    assert violation.unit == "N"
    # The crossing of the closed form lies within one sample before the reported time.
    t_cross = t0 - s * math.sqrt(math.log(P / (HB.thrust_max_n / HB.mass_kg - G)))
    assert t[i - 1] < t_cross <= t[i]
    assert report.max_thrust_n == pytest.approx(HB.mass_kg * (G + P), rel=1e-12)
    assert report.first is violation


def test_free_fall_is_a_thrust_violation_not_an_exception():
    """GIVEN hover, then free fall (r'' = -g a3, the singular point of eq. 9) from t = 1 s WHEN checked
    THEN no exception: thrust 0 N < eps is reported at t = 1 s and is the first violation."""
    t = np.linspace(0.0, 2.0, 21)
    acc = np.zeros((21, 3))
    acc[t >= 1.0 - 1e-12, 2] = -G
    report = check_feasibility(flat_from(t, acc), HB)
    assert not report.feasible
    thrust = report.violations[0]
    assert thrust.quantity == "thrust"
    assert thrust.t_s == pytest.approx(1.0)
    assert thrust.value == 0.0
    assert thrust.limit == HB.thrust_min_n
    assert report.min_thrust_n == 0.0
    assert report.first is thrust
    assert "thrust 0.0 N < 0.5 N at t = 1.000 s" in str(report)
    # No NaN leaks out of the singular samples.
    assert all(not math.isnan(v.value) for v in report.violations)
    assert not math.isnan(report.max_body_rate_rad_s)


def test_tilt_ramp_violates_at_the_analytic_first_time():
    """GIVEN a horizontal acceleration ramp r''_x = k t (tilt atan(k t / g)) WHEN checked THEN the only
    violation is tilt, at the first sample with atan(k t / g) > 60 deg, with that value."""
    k = 5.0
    t = np.linspace(0.0, 4.0, 401)
    acc = np.zeros((401, 3))
    jerk = np.zeros((401, 3))
    acc[:, 0] = k * t
    jerk[:, 0] = k
    report = check_feasibility(flat_from(t, acc, jerk), HB)
    tilt = np.arctan2(k * t, G)
    i = first_true(tilt > HB.max_tilt_rad)
    assert [v.quantity for v in report.violations] == ["tilt"]
    (violation,) = report.violations
    assert violation.t_s == t[i]
    assert violation.value == pytest.approx(tilt[i], rel=1e-12)
    assert violation.limit == pytest.approx(math.radians(60.0))
    assert violation.unit == "rad"
    assert t[i - 1] < G * math.tan(HB.max_tilt_rad) / k <= t[i]
    assert report.max_tilt_rad == pytest.approx(math.atan2(4.0 * k, G), rel=1e-12)


def test_yaw_rate_ramp_violates_body_rate_at_the_analytic_first_time():
    """GIVEN hover while yaw spins up, psi' = alpha t (then Omega = (0, 0, psi')) WHEN checked THEN
    the only violation is body rate, at the first sample with alpha t > 10 rad/s, with that value."""
    alpha = 4.0
    t = np.linspace(0.0, 4.0, 401)
    report = check_feasibility(flat_from(t, yaw=0.5 * alpha * t**2, yaw_rate=alpha * t, yaw_acc=np.full(401, alpha)), HB)
    i = first_true(alpha * t > HB.max_body_rate_rad_s)
    assert [v.quantity for v in report.violations] == ["body rate"]
    (violation,) = report.violations
    assert violation.t_s == t[i]
    assert violation.value == pytest.approx(alpha * t[i], rel=1e-12)
    assert violation.limit == HB.max_body_rate_rad_s
    assert violation.unit == "rad/s"
    assert report.max_body_rate_rad_s == pytest.approx(alpha * 4.0, rel=1e-12)


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_yaw_wobble_violates_rotor_speed_at_the_analytic_first_time(name):
    """GIVEN hover with a fast yaw wobble psi = A sin(w t) (rate <= 5 rad/s, but psi'' up to 100 rad/s^2)
    WHEN checked THEN the only violation is rotor speed: the yaw moment Jz psi'' must come from
    the drag moments, w_i^2 = m g / (4 k_f) + s_i Jz psi'' / (4 k_m) (eq. 2-3, 24; s_i the spin sign),
    which goes below w_min^2 (even below 0) at the first sample found from that formula."""
    v = VEHICLES[name]
    amplitude, freq = 0.25, 20.0
    t = np.linspace(0.0, 0.5, 501)
    yaw = amplitude * np.sin(freq * t)
    yaw_rate = amplitude * freq * np.cos(freq * t)
    yaw_acc = -amplitude * freq**2 * np.sin(freq * t)
    report = check_feasibility(flat_from(t, yaw=yaw, yaw_rate=yaw_rate, yaw_acc=yaw_acc), v)

    signs = np.array([r.yaw_moment_sign for r in v.rotors])
    jz = v.inertia_kg_m2[2, 2]
    w_sq = v.mass_kg * v.gravity_m_s2 / (4 * v.k_f) + signs[None, :] * jz * yaw_acc[:, None] / (4 * v.k_m)
    bad = (w_sq < v.rotor_speed_min_rad_s**2) | (w_sq > v.rotor_speed_max_rad_s**2)
    i = first_true(bad.any(axis=1))
    rotor = int(np.flatnonzero(bad[i])[0])
    assert [x.quantity for x in report.violations] == ["rotor speed"]
    (violation,) = report.violations
    assert violation.t_s == t[i]
    assert violation.rotor_index == rotor
    expected = math.copysign(math.sqrt(abs(w_sq[i, rotor])), w_sq[i, rotor])
    assert violation.value == pytest.approx(expected, rel=1e-9)
    below = w_sq[i, rotor] < v.rotor_speed_min_rad_s**2
    assert violation.limit == (v.rotor_speed_min_rad_s if below else v.rotor_speed_max_rad_s)
    assert w_sq.min() < 0.0, "the case is meant to ask for w^2 < 0 somewhere"
    assert report.min_rotor_speed_rad_s == pytest.approx(-math.sqrt(-w_sq.min()), rel=1e-9)
    assert report.max_body_rate_rad_s <= 5.0 + 1e-12


def test_rotor_speed_above_max():
    """GIVEN a vertical thrust ramp to 18.4 N (above the rotors' 14.87 N) and limits that allow that
    thrust WHEN checked THEN rotor speed > w_max at the first sample where sqrt(u1 / (4 k_f)) > w_max."""
    k = 3.0
    t = np.linspace(0.0, 3.0, 301)
    acc = np.zeros((301, 3))
    jerk = np.zeros((301, 3))
    snap = np.zeros((301, 3))
    acc[:, 2] = k * t**2
    jerk[:, 2] = 2 * k * t
    snap[:, 2] = 2 * k
    limits = dataclasses.replace(FeasibilityLimits.from_vehicle(HB), thrust_max_n=100.0)
    report = check_feasibility(flat_from(t, acc, jerk, snap), HB, limits=limits)
    speed = np.sqrt(HB.mass_kg * (G + k * t**2) / (4 * HB.k_f))
    i = first_true(speed > HB.rotor_speed_max_rad_s)
    assert [v.quantity for v in report.violations] == ["rotor speed"]
    (violation,) = report.violations
    assert violation.t_s == t[i]
    assert violation.value == pytest.approx(speed[i], rel=1e-12)
    assert violation.limit == HB.rotor_speed_max_rad_s
    assert violation.rotor_index == 0  # all four equal; the first is reported
    assert report.max_rotor_speed_rad_s == pytest.approx(speed[-1], rel=1e-12)


def test_several_violations_each_at_its_first_time_and_first_is_earliest():
    """GIVEN a tilt ramp (tilt violated from 3.4 s) while yaw spins up WHEN checked THEN one violation
    per quantity, tilt at its analytic first time, and ``first`` is the earliest of them."""
    k, alpha = 5.0, 4.0
    t = np.linspace(0.0, 4.0, 401)
    acc = np.zeros((401, 3))
    jerk = np.zeros((401, 3))
    acc[:, 0] = k * t
    jerk[:, 0] = k
    flat = flat_from(t, acc, jerk, yaw=0.5 * alpha * t**2, yaw_rate=alpha * t, yaw_acc=np.full(401, alpha))
    report = check_feasibility(flat, HB)
    by_quantity = {v.quantity: v for v in report.violations}
    assert set(by_quantity) >= {"tilt", "body rate"}
    assert len(by_quantity) == len(report.violations)
    tilt = np.arctan2(k * t, G)  # yaw does not change the tilt
    assert by_quantity["tilt"].t_s == t[first_true(tilt > HB.max_tilt_rad)]
    assert report.first is min(report.violations, key=lambda v: v.t_s)
    assert by_quantity["body rate"].t_s < by_quantity["tilt"].t_s


# --- limits, messages, bad input -----------------------------------------------------------


def test_custom_limits_override_the_vehicle():
    """GIVEN hover and limits with a 4 N thrust cap WHEN checked THEN thrust m g > 4 N is reported at t = 0."""
    limits = FeasibilityLimits(0.5, 4.0, 1.0, 10.0, 100.0, 900.0)
    report = check_feasibility(flat_from(np.linspace(0.0, 1.0, 5)), HB, limits=limits)
    assert [v.quantity for v in report.violations] == ["thrust"]
    assert report.violations[0].t_s == 0.0
    assert report.limits is limits


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(thrust_min_n=0.0),
        dict(thrust_min_n=-1.0),
        dict(thrust_max_n=0.4),
        dict(max_tilt_rad=0.0),
        dict(max_body_rate_rad_s=-1.0),
        dict(rotor_speed_min_rad_s=1000.0),
    ],
)
def test_limits_are_validated(kwargs):
    """GIVEN nonsensical limits (eps <= 0, max below min, ...) WHEN built THEN ValueError."""
    with pytest.raises(ValueError):
        dataclasses.replace(FeasibilityLimits.from_vehicle(HB), **kwargs)


def test_violation_message_names_quantity_value_limit_and_time():
    """GIVEN violations WHEN printed THEN the text names the quantity, the value, the bound and the time."""
    assert str(Violation(1.234, "thrust", 15.2, 14.0, "N")) == "thrust 15.2 N > 14.0 N at t = 1.234 s"
    assert str(Violation(0.5, "thrust", 0.25, 0.5, "N")) == "thrust 0.25 N < 0.5 N at t = 0.500 s"
    tilt = str(Violation(2.0, "tilt", 1.1, math.radians(60.0), "rad"))
    assert tilt == "tilt 1.1 rad > 1.047 rad (63.03 deg > 60.00 deg) at t = 2.000 s"
    rotor = str(Violation(0.25, "rotor speed", -300.0, 125.66, "rad/s", rotor_index=1))
    assert rotor == "rotor speed (rotor 2) -300.0 rad/s < 125.7 rad/s at t = 0.250 s"


def test_report_message_lists_every_violation():
    """GIVEN an infeasible plan WHEN the report is printed THEN each violation's message is in it."""
    t = np.linspace(0.0, 2.0, 21)
    acc = np.zeros((21, 3))
    acc[10:, 2] = -G
    report = check_feasibility(flat_from(t, acc), HB)
    text = str(report)
    assert text.startswith("infeasible: ")
    for violation in report.violations:
        assert str(violation) in text
        assert re.search(rf"{violation.quantity}.* at t = \d+\.\d{{3}} s", str(violation))


def test_non_finite_samples_are_violations_not_exceptions():
    """GIVEN a NaN in the acceleration at one sample WHEN checked THEN infeasible, reported at that
    sample, and no exception."""
    t = np.linspace(0.0, 1.0, 11)
    acc = np.zeros((11, 3))
    acc[4, 0] = math.nan
    report = check_feasibility(flat_from(t, acc), HB)
    assert not report.feasible
    assert report.violations
    assert all(v.t_s == t[4] for v in report.violations)


def test_a_nan_value_is_reported_against_the_upper_bound():
    """GIVEN a NaN in the acceleration at one sample WHEN checked THEN every violation that is NaN there names the
    upper bound of its quantity, so its message reads "nan ... > max" (as Violation.above says), never "> min"."""
    t = np.linspace(0.0, 1.0, 11)
    acc = np.zeros((11, 3))
    acc[4, 0] = math.nan
    report = check_feasibility(flat_from(t, acc), HB)
    upper = {"thrust": HB.thrust_max_n, "tilt": HB.max_tilt_rad, "body rate": HB.max_body_rate_rad_s,
             "rotor speed": HB.rotor_speed_max_rad_s}  # fmt: skip
    nan_violations = [v for v in report.violations if math.isnan(v.value)]
    assert {v.quantity for v in nan_violations} >= {"thrust", "rotor speed"}
    for v in nan_violations:
        assert v.above and v.limit == upper[v.quantity], v
        assert f"nan {v.unit} > " in str(v)


def test_thrust_along_c2_does_not_raise():
    """GIVEN yaw 0 and r'' + g a3 along +a2 (b3 parallel to c2, singular in eq. 11) WHEN checked
    THEN no exception; the 90 deg tilt is reported."""
    t = np.array([0.0, 0.1])
    acc = np.array([[0.0, 0.0, 0.0], [0.0, 5.0, -G]])
    report = check_feasibility(flat_from(t, acc), HB)
    assert not report.feasible
    tilt = next(v for v in report.violations if v.quantity == "tilt")
    assert tilt.t_s == 0.1
    assert tilt.value == pytest.approx(math.pi / 2)


# --- agreement with the readable flatness map ------------------------------------------------


def random_trajectory(seed: int, n: int = 120) -> FlatOutput:
    """Sums of sinusoids in x, y, z and yaw, with accelerations up to ~2.5 g and fast yaw."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, n)
    k = 3
    freq = rng.uniform(0.5, 6.0, k)
    amp = rng.uniform(-1.0, 1.0, (k, 3)) * rng.uniform(1.0, 25.0) / k / freq[:, None] ** 2
    phase = rng.uniform(-math.pi, math.pi, (k, 3))
    arg = freq[None, :, None] * t[:, None, None] + phase
    d = [(amp * freq[:, None] ** o * np.sin(arg + o * math.pi / 2)).sum(axis=1) for o in range(5)]
    yfreq = rng.uniform(0.5, 6.0, k)
    yamp = rng.uniform(-1.0, 1.0, k) * rng.uniform(0.1, 14.0) / k / yfreq
    yarg = yfreq * t[:, None] + rng.uniform(-math.pi, math.pi, k)
    y = [(yamp * yfreq**o * np.sin(yarg + o * math.pi / 2)).sum(axis=1) + (rng.uniform(-4, 4) if o == 0 else 0) for o in range(3)]
    return FlatOutput(t, *d, *y)


def tilted_inertia_vehicle():
    """The Hummingbird with a full (non-diagonal) inertia tensor, to exercise the general Omega x J Omega."""
    J = np.array([[2.4e-3, 1.0e-4, -5.0e-5], [1.0e-4, 2.2e-3, 8.0e-5], [-5.0e-5, 8.0e-5, 4.1e-3]])
    return dataclasses.replace(HB, name="tilted", inertia_kg_m2=J)


VEHICLE_CASES = [HB, VEHICLES["px4_250"], tilted_inertia_vehicle()]


def with_heading(flat: FlatOutput, mode: str) -> FlatOutput:
    """The same positions with a different heading: the kernel has a path for each of these."""
    n = len(flat.t_s)
    if mode == "varying":
        return flat
    if mode == "zero":
        return dataclasses.replace(flat, yaw_rad=np.zeros(n), yaw_rate_rad_s=np.zeros(n), yaw_acceleration_rad_s2=np.zeros(n))
    if mode == "constant":
        return dataclasses.replace(flat, yaw_rad=np.full(n, 2.1), yaw_rate_rad_s=np.zeros(n), yaw_acceleration_rad_s2=np.zeros(n))
    if mode == "scalar":
        return dataclasses.replace(flat, yaw_rad=-1.3, yaw_rate_rad_s=0.0, yaw_acceleration_rad_s2=0.0)
    if mode == "steps":  # inconsistent but possible input: yaw changes while its rate is zero
        return dataclasses.replace(flat, yaw_rate_rad_s=np.zeros(n), yaw_acceleration_rad_s2=np.zeros(n))
    raise ValueError(mode)


@settings(derandomize=True, max_examples=150, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(range(len(VEHICLE_CASES))),
    st.sampled_from(["varying", "zero", "constant", "scalar", "steps"]),
)
def test_agrees_with_flat_to_state(seed, vehicle_index, heading):
    """GIVEN random trajectories (feasible and not; with varying, zero, constant or stepping heading)
    WHEN checked THEN the verdict, every extreme and every first violation agree with limits
    applied by hand to flat_to_state's FlatState."""
    v = VEHICLE_CASES[vehicle_index]
    flat = with_heading(random_trajectory(seed), heading)
    report = check_feasibility(flat, v)
    state = flat_to_state(flat, v)
    lim = FeasibilityLimits.from_vehicle(v)

    thrust = state.thrust_n
    tilt = state.tilt_rad
    rate = np.linalg.norm(state.omega_flu_rad_s, axis=1)
    w_sq = state.rotor_speed_sq_rad2_s2
    signed_speed = np.sign(w_sq) * np.sqrt(np.abs(w_sq))
    assert report.max_thrust_n == pytest.approx(thrust.max(), rel=1e-12)
    assert report.min_thrust_n == pytest.approx(thrust.min(), rel=1e-12)
    assert report.max_tilt_rad == pytest.approx(tilt.max(), rel=1e-9, abs=1e-7)
    assert report.max_body_rate_rad_s == pytest.approx(rate.max(), rel=1e-9)
    assert report.max_rotor_speed_rad_s == pytest.approx(signed_speed.max(), rel=1e-9)
    assert report.min_rotor_speed_rad_s == pytest.approx(signed_speed.min(), rel=1e-9, abs=1e-6)

    bad = {
        "thrust": (thrust < lim.thrust_min_n) | (thrust > lim.thrust_max_n),
        "tilt": tilt > lim.max_tilt_rad,
        "body rate": rate > lim.max_body_rate_rad_s,
        "rotor speed": ((w_sq < lim.rotor_speed_min_rad_s**2) | (w_sq > lim.rotor_speed_max_rad_s**2)).any(axis=1),
    }
    expected = {q: flat.t_s[np.flatnonzero(m)[0]] for q, m in bad.items() if m.any()}
    got = {x.quantity: x.t_s for x in report.violations}
    assert got == expected
    assert report.feasible == (not expected)
    assert isinstance(report, FeasibilityReport)


@pytest.mark.parametrize(
    "field,value",
    [("yaw_rad", np.zeros(2)), ("yaw_rate_rad_s", np.zeros(7)), ("jerk_m_s3", np.zeros((5, 3))), ("snap_m_s4", np.zeros((6, 2)))],
)
def test_arrays_of_the_wrong_length_are_an_error_naming_the_field(field, value):
    """GIVEN 6 samples with one field of another length WHEN checked THEN ValueError naming that field
    (never a verdict computed past the end of an array)."""
    flat = dataclasses.replace(flat_from(np.linspace(0.0, 1.0, 6)), **{field: value})
    with pytest.raises(ValueError, match=field):
        check_feasibility(flat, HB)


def test_zero_dimensional_yaw_terms_are_scalars():
    """GIVEN yaw terms as 0-d arrays WHEN checked THEN the same report as with Python floats."""
    t = np.linspace(0.0, 1.0, 6)
    a = check_feasibility(dataclasses.replace(flat_from(t), yaw_rad=np.array(0.3), yaw_rate_rad_s=np.array(0.0)), HB)
    b = check_feasibility(dataclasses.replace(flat_from(t), yaw_rad=0.3, yaw_rate_rad_s=0.0), HB)
    assert a.feasible == b.feasible and a.max_thrust_n == b.max_thrust_n and a.max_rotor_speed_rad_s == b.max_rotor_speed_rad_s


def test_no_samples_is_an_error():
    """GIVEN a FlatOutput with zero samples WHEN checked THEN ValueError says so (not a numpy reduction error)."""
    z = np.zeros((0, 3))
    with pytest.raises(ValueError, match="no samples"):
        check_feasibility(FlatOutput(np.zeros(0), z, z, z, z, z, np.zeros(0)), HB)


@pytest.mark.parametrize("heading", ["varying", "zero", "constant"])
def test_inputs_are_not_modified(heading):
    """GIVEN a trajectory WHEN checked THEN its arrays are unchanged (the kernel works in place on its own temporaries only)."""
    flat = with_heading(random_trajectory(5), heading)
    before = {f.name: np.array(getattr(flat, f.name), copy=True) for f in dataclasses.fields(flat)}
    check_feasibility(flat, HB)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(flat, name), value, err_msg=name)
