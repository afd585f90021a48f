"""SE(3) attitude law (eq. 54-60) and the position law's feed-forward (§II-B)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.se3 import SE3Controller, attitude_errors, attitude_moments, desired_rotation
from offboard.frames import hat, quat_to_rotmat, rotmat_to_quat, vee
from offboard.planner.flatness import flat_to_state
from offboard.types import FlatOutput, VehicleState
from tests.control.helpers import random_reference, rotation_about, vehicle_and_gains
from tests.control.rigid_body import RigidBody


# --- eq. (54-58) on known rotations -----------------------------------------


@pytest.mark.parametrize("angle_deg", [0.0, 10.0, 45.0, 90.0, 135.0, 179.0, 180.0])
@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -2, 0.5)])
def test_error_function_is_one_minus_cos_of_the_angle(angle_deg, axis):
    """GIVEN R = R_d Rot(n, zeta) WHEN Psi and e_R are computed THEN Psi = 1 - cos(zeta) and e_R = sin(zeta) n (eq. 54, 57)."""
    zeta = math.radians(angle_deg)
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    R_d = rotation_about((0.3, 0.2, 1.0), 0.7)
    R = R_d @ rotation_about(n, zeta)
    psi, e_R, e_W = attitude_errors(R, R_d, np.zeros(3), np.zeros(3))
    assert psi == pytest.approx(1.0 - math.cos(zeta), abs=1e-12)
    np.testing.assert_allclose(e_R, math.sin(zeta) * n, atol=1e-12)
    np.testing.assert_allclose(e_W, 0.0, atol=1e-15)


def test_error_function_is_maximal_at_pi():
    """GIVEN any half-turn error WHEN Psi is computed THEN it is 2, its maximum, and e_R vanishes (the antipodal equilibrium)."""
    for axis in [(1, 0, 0), (0, 1, 1), (-1, 2, 3)]:
        psi, e_R, _ = attitude_errors(rotation_about(axis, math.pi), np.eye(3), np.zeros(3), np.zeros(3))
        assert psi == pytest.approx(2.0, abs=1e-12)
        np.testing.assert_allclose(e_R, 0.0, atol=1e-12)


def test_rate_error_maps_desired_rate_into_the_body_frame():
    """GIVEN R = I, R_d = 90 deg about z, ^D Omega^D = (1, 0, 0) WHEN e_Omega is computed THEN it is Omega - (0, 1, 0) (eq. 58)."""
    R_d = rotation_about((0, 0, 1), math.pi / 2)
    omega = np.array([0.2, -0.1, 0.3])
    _, _, e_W = attitude_errors(np.eye(3), R_d, omega, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(e_W, omega - np.array([0.0, 1.0, 0.0]), atol=1e-12)


def test_derivative_of_psi_is_e_R_dot_eta():
    """GIVEN R(t) = R0 exp(t eta^) and fixed R_d WHEN dPsi/dt is differenced THEN it equals e_R . eta (eq. 56-57)."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        R_d = rotation_about(rng.normal(size=3), rng.uniform(0, math.pi))
        R0 = rotation_about(rng.normal(size=3), rng.uniform(0, math.pi))
        eta = rng.normal(size=3)
        h = 1e-6
        psi_p = attitude_errors(R0 @ rotation_about(eta, h * np.linalg.norm(eta)), R_d, eta, eta)[0]
        psi_m = attitude_errors(R0 @ rotation_about(eta, -h * np.linalg.norm(eta)), R_d, eta, eta)[0]
        _, e_R, _ = attitude_errors(R0, R_d, eta, eta)
        assert (psi_p - psi_m) / (2 * h) == pytest.approx(float(e_R @ eta), abs=1e-7)


# --- eq. (59) ----------------------------------------------------------------


def _eq59_reference(R, w, R_d, w_d, w_d_dot, J, kR, kW):
    """Eq. (59) written with matrices, as printed (with Omega_d' in the last term)."""
    e_R = 0.5 * vee(R_d.T @ R - R.T @ R_d)
    e_W = w - R.T @ R_d @ w_d
    return -kR * e_R - kW * e_W + np.cross(w, J @ w) - J @ (hat(w) @ R.T @ R_d @ w_d - R.T @ R_d @ w_d_dot)


def test_fast_moments_match_the_matrix_form_of_eq59():
    """GIVEN random attitudes, rates, a full inertia and per-axis gains WHEN moments are computed THEN they match eq. (59) in matrix form."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        R = rotation_about(rng.normal(size=3), rng.uniform(0, math.pi))
        R_d = rotation_about(rng.normal(size=3), rng.uniform(0, math.pi))
        w, w_d, w_dd = rng.normal(size=(3, 3))
        A = rng.normal(size=(3, 3)) * 1e-3
        J = A @ A.T + np.diag([2e-3, 2e-3, 4e-3])
        kR, kW = rng.uniform(0.1, 2.0, 3), rng.uniform(0.01, 0.2, 3)
        np.testing.assert_allclose(
            attitude_moments(R, w, R_d, w_d, w_dd, J, kR, kW), _eq59_reference(R, w, R_d, w_d, w_dd, J, kR, kW), atol=1e-12
        )
        np.testing.assert_allclose(
            attitude_moments(R, w, R_d, w_d, w_dd, J, 0.7, 0.05), _eq59_reference(R, w, R_d, w_d, w_dd, J, 0.7, 0.05), atol=1e-12
        )


def test_gains_may_be_floats_0d_arrays_or_per_axis():
    """GIVEN the same gain as a float, a 0-d array and a 3-vector WHEN moments are computed THEN they agree."""
    R, R_d = rotation_about((1, 0, 0), 0.3), np.eye(3)
    w = np.array([0.1, 0.2, 0.3])
    J = np.diag([2e-3, 2e-3, 4e-3])
    a = attitude_moments(R, w, R_d, w, w, J, 0.9, 0.08)
    b = attitude_moments(R, w, R_d, w, w, J, np.array(0.9), np.array(0.08))
    c = attitude_moments(R, list(w), R_d, list(w), list(w), J, np.full(3, 0.9), [0.08, 0.08, 0.08])
    np.testing.assert_allclose(a, b, atol=0)
    np.testing.assert_allclose(a, c, atol=1e-15)


def test_moments_at_zero_error_are_the_feedforward_of_eq24():
    """GIVEN R = R_d and Omega = ^D Omega^D WHEN moments are computed THEN they are J Omega' + Omega x J Omega (no feedback)."""
    v, _ = vehicle_and_gains("hummingbird")
    J = v.inertia_kg_m2
    R = rotation_about((1, 2, 3), 1.0)
    w, w_dot = np.array([0.5, -1.0, 2.0]), np.array([3.0, 1.0, -2.0])
    np.testing.assert_allclose(attitude_moments(R, w, R, w, w_dot, J, 1.0, 0.1), J @ w_dot + np.cross(w, J @ w), atol=1e-15)


def _attitude_run(v, R0, omega0, R_d_fn, kR, kW, t_end, dt=1e-3):
    """Attitude-only closed loop: rigid body (RK4) with eq. (59) and unlimited rotors; returns t, Psi, |e_R|+|e_Omega|."""
    body = RigidBody(v, [0, 0, 0], q=rotmat_to_quat(R0), omega=omega0, rotor_limits=False)
    J = v.inertia_kg_m2
    ts, psis, errs = [], [], []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        R_d, w_d, w_dd = R_d_fn(t)
        R = quat_to_rotmat(body.quaternion)
        w = body.omega
        psi, e_R, e_W = attitude_errors(R, R_d, w, w_d)
        ts.append(t)
        psis.append(psi)
        errs.append(float(np.linalg.norm(e_R) + np.linalg.norm(e_W)))
        body.step(dt, v.hover_thrust_n, attitude_moments(R, w, R_d, w_d, w_dd, J, kR, kW))
    return np.array(ts), np.array(psis), np.array(errs)


def _spinning_desired(axis, rate_rad_s):
    """R_d(t) = R_d0 exp(t w^) with constant ^D Omega^D = w: the desired rate is exact, its derivative zero."""
    w = np.asarray(axis, float) / np.linalg.norm(axis) * rate_rad_s
    R0 = rotation_about((0.2, 1.0, -0.4), 0.5)
    return lambda t: (R0 @ rotation_about(w, rate_rad_s * t) if rate_rad_s else R0, w, np.zeros(3))


@pytest.mark.parametrize("vehicle_name", ["hummingbird", "px4_250"])
def test_exponential_convergence_inside_the_bounds_of_eq60(vehicle_name):
    """GIVEN initial errors with Psi0 < 2 and |e_Omega(0)|^2 < 2 k_R (2 - Psi0) / lambda_max(J) (eq. 60)
    WHEN the attitude law runs on the rigid body THEN |e_R| + |e_Omega| decays at least geometrically, second by second."""
    v, g = vehicle_and_gains(vehicle_name)
    kR = float(g.se3.k_attitude_n_m_per_rad[0])
    kW = float(g.se3.k_omega_n_m_s_per_rad[0])
    lam = float(np.linalg.eigvalsh(v.inertia_kg_m2).max())
    rng = np.random.default_rng(2024)
    R_d_fn = _spinning_desired((0.3, -0.5, 1.0), 1.0)
    for _ in range(4):
        zeta = rng.uniform(0.2, 0.95) * math.pi  # Psi0 = 1 - cos(zeta) < 2
        psi0 = 1.0 - math.cos(zeta)
        R_d0, w_d0, _ = R_d_fn(0.0)
        R0 = R_d0 @ rotation_about(rng.normal(size=3), zeta)
        bound = math.sqrt(2.0 * kR * (2.0 - psi0) / lam)
        d = rng.normal(size=3)
        e_W0 = 0.9 * bound * rng.uniform(0.0, 1.0) * d / np.linalg.norm(d)
        omega0 = e_W0 + R0.T @ R_d0 @ w_d0
        assert np.linalg.norm(omega0 - R0.T @ R_d0 @ w_d0) ** 2 < 2.0 * kR * (2.0 - psi0) / lam
        t, psi, err = _attitude_run(v, R0, omega0, R_d_fn, kR, kW, 4.0)
        per_second = [err[(t >= s) & (t < s + 1.0)].max() for s in (0.0, 1.0, 2.0, 3.0)]
        for a, b in zip(per_second, per_second[1:]):
            assert b < 0.5 * a, per_second
        assert err[-1] < 1e-3 * err[0]
        assert psi[-1] < 1e-6


@pytest.mark.parametrize("angle_deg", [175.0, 179.0, 179.9])
def test_from_an_error_near_pi_psi_still_decreases(angle_deg):
    """GIVEN an attitude error near pi at rest WHEN the attitude law runs THEN Psi never exceeds Psi0 and reaches zero."""
    v, g = vehicle_and_gains("hummingbird")
    kR = float(g.se3.k_attitude_n_m_per_rad[0])
    kW = float(g.se3.k_omega_n_m_s_per_rad[0])
    R_d = rotation_about((0.0, 0.3, 1.0), 0.4)
    R0 = R_d @ rotation_about((1.0, 0.2, 0.0), math.radians(angle_deg))
    t, psi, _ = _attitude_run(v, R0, np.zeros(3), lambda t: (R_d, np.zeros(3), np.zeros(3)), kR, kW, 3.0)
    assert psi[0] > 1.99
    # V = k_R Psi + 1/2 e_W' J e_W is non-increasing and e_W(0) = 0, so Psi <= Psi0 throughout.
    assert psi.max() <= psi[0] + 1e-9
    assert psi[-1] < 1e-6


def test_desired_rotation_follows_eq_11_to_13():
    """GIVEN a thrust direction and a yaw WHEN R_d is built THEN b3 is that direction, b1 is orthogonal to c2, R_d is a rotation."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        b3 = rng.normal(size=3)
        b3[2] = abs(b3[2]) + 0.1
        yaw = rng.uniform(-math.pi, math.pi)
        R = desired_rotation(b3, yaw)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], b3 / np.linalg.norm(b3), atol=1e-12)
        assert R[:, 0] @ np.array([-math.sin(yaw), math.cos(yaw), 0.0]) == pytest.approx(0.0, abs=1e-12)


# --- the position law --------------------------------------------------------


@pytest.mark.parametrize("vehicle_name", ["hummingbird", "px4_250"])
def test_feedforward_at_zero_error_equals_the_flatness_map(vehicle_name):
    """GIVEN the state the flat outputs imply (flat_to_state) WHEN the SE(3) law runs THEN R_d, ^D Omega^D, its derivative and u1 are the flatness map's."""
    v, g = vehicle_and_gains(vehicle_name)
    rng = np.random.default_rng(99)
    for _ in range(30):
        ref = random_reference(rng)
        ref = FlatOutput(0.0, ref.position_m, ref.velocity_m_s, 0.3 * ref.acceleration_m_s2, ref.jerk_m_s3, ref.snap_m_s4,
                         ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acceleration_rad_s2)  # fmt: skip
        fs = flat_to_state(ref, v)
        state = VehicleState(0.0, ref.position_m, ref.velocity_m_s, rotmat_to_quat(fs.rotation[0]), fs.omega_flu_rad_s[0])
        out = SE3Controller(v, g).update(0.0, state, ref)
        np.testing.assert_allclose(quat_to_rotmat(out.attitude_q_enu_flu), fs.rotation[0], atol=1e-12)
        np.testing.assert_allclose(out.body_rate_flu_rad_s, fs.omega_flu_rad_s[0], atol=1e-9)
        np.testing.assert_allclose(out.angular_acceleration_flu_rad_s2, fs.omega_dot_flu_rad_s2[0], atol=1e-8)
        assert out.thrust_n == pytest.approx(float(fs.thrust_n[0]), rel=1e-12)


def test_thrust_drops_with_the_attitude_error():
    """GIVEN the vehicle tilted away from b3_des WHEN the law runs THEN u1 = f . b3 shrinks with the tilt and is eps when upside down (eq. 53)."""
    v, g = vehicle_and_gains("hummingbird")
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.0]))
    thrusts = []
    for deg in (0.0, 30.0, 60.0, 89.0, 150.0):
        q = rotmat_to_quat(rotation_about((1, 0, 0), math.radians(deg)))
        s = VehicleState(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), q, np.zeros(3))
        thrusts.append(SE3Controller(v, g).update(0.0, s, ref).thrust_n)
    mg = v.hover_thrust_n
    expected = [max(g.limits.thrust_min_n, mg * math.cos(math.radians(d))) for d in (0.0, 30.0, 60.0, 89.0)]
    np.testing.assert_allclose(thrusts[:4], expected, rtol=1e-9)
    assert thrusts[4] == g.limits.thrust_min_n


def test_position_error_tilts_toward_the_target():
    """GIVEN the vehicle 1 m west of its hover point WHEN the law runs THEN b3_des leans east and the nose keeps the reference yaw."""
    v, g = vehicle_and_gains("hummingbird")
    ref = FlatOutput.hover(np.array([0.0, 0.0, 1.0]), yaw_rad=0.5)
    s = VehicleState(0.0, np.array([-1.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    R_d = quat_to_rotmat(SE3Controller(v, g).update(0.0, s, ref).attitude_q_enu_flu)
    assert R_d[0, 2] > 0.1 and abs(R_d[1, 2]) < 1e-12
    assert math.atan2(R_d[1, 0], R_d[0, 0]) == pytest.approx(0.5, abs=0.05)


def test_feedforward_rates_never_exceed_the_body_rate_limit():
    """GIVEN a reference close to free fall with a large jerk (rates far beyond the vehicle's
    limit if fed forward as the flatness map asks) WHEN SE(3) runs THEN the feed-forward body
    rate is at most max_body_rate_rad_s and finite."""
    import numpy as np

    from offboard.control.base import make_controller
    from offboard.types import FlatOutput, VehicleState
    from tests.control.helpers import vehicle_and_gains

    v, g = vehicle_and_gains("hummingbird")
    c = make_controller("se3", v, g)
    ref = FlatOutput(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 0.0, -9.7]),
                     np.array([30.0, 0.0, 0.0]), np.zeros(3), 0.0)  # fmt: skip
    state = VehicleState(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    out = c.update(0.0, state, ref)
    rate = float(np.linalg.norm(out.body_rate_flu_rad_s))
    assert np.isfinite(rate) and rate <= v.max_body_rate_rad_s + 1e-9
    assert rate > 0.5 * v.max_body_rate_rad_s  # the limit acts; the rate is not simply dropped
