"""The hover linearization (eq. 38, 47) against finite differences, and the LQR gains (eq. 48-51)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from offboard.control.base import make_controller
from offboard.control.lqr import (
    full_state_weights,
    hover_linearization,
    input_limits,
    lqr_gain,
    translational_model,
    translational_weights,
)
from offboard.control.pid import position_linearization
from offboard.frames import quat_from_euler_zyx, quat_to_rotmat
from tests.control.helpers import VEHICLES, vehicle_and_gains


def nonlinear_dynamics(q: np.ndarray, u: np.ndarray, vehicle) -> np.ndarray:
    """q' for q = [r, r', roll, pitch, yaw, Omega] (eq. 6) under eq. (4-5) and the Euler-rate map of §IV-B."""
    m, g, J = vehicle.mass_kg, vehicle.gravity_m_s2, vehicle.inertia_kg_m2
    roll, pitch, yaw = q[6:9]
    omega = q[9:12]
    R = quat_to_rotmat(quat_from_euler_zyx(roll, pitch, yaw))
    acc = u[0] / m * R[:, 2] - np.array([0.0, 0.0, g])
    sr, cr, tp, cp = math.sin(roll), math.cos(roll), math.tan(pitch), math.cos(pitch)
    W = np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])
    omega_dot = np.linalg.solve(J, u[1:4] - np.cross(omega, J @ omega))
    return np.concatenate([q[3:6], acc, W @ omega, omega_dot])


def fd_jacobians(vehicle, q0, u0, h=1e-6):
    f0 = nonlinear_dynamics(q0, u0, vehicle)
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    for i in range(12):
        d = np.zeros(12)
        d[i] = h
        A[:, i] = (nonlinear_dynamics(q0 + d, u0, vehicle) - nonlinear_dynamics(q0 - d, u0, vehicle)) / (2 * h)
    for i in range(4):
        d = np.zeros(4)
        d[i] = h * max(1.0, abs(u0[i]))
        B[:, i] = (nonlinear_dynamics(q0, u0 + d, vehicle) - nonlinear_dynamics(q0, u0 - d, vehicle)) / (2 * d[i])
    return f0, A, B


@pytest.mark.parametrize("vehicle_name", VEHICLES)
@pytest.mark.parametrize("yaw_rad", [0.0, 0.7, -2.0, math.pi - 0.01])
def test_eq47_matches_finite_difference_jacobian_at_hover(vehicle_name, yaw_rad):
    """GIVEN hover at heading psi (u = [m g, 0, 0, 0]) WHEN the nonlinear dynamics are differenced THEN A and B are eq. (47)'s and q' = 0."""
    v, _ = vehicle_and_gains(vehicle_name)
    q0 = np.zeros(12)
    q0[0:3] = [1.0, -2.0, 1.5]
    q0[8] = yaw_rad
    u0 = np.array([v.hover_thrust_n, 0.0, 0.0, 0.0])
    f0, A_fd, B_fd = fd_jacobians(v, q0, u0)
    A, B = hover_linearization(v, yaw_rad)
    np.testing.assert_allclose(f0, 0.0, atol=1e-12)
    np.testing.assert_allclose(A, A_fd, atol=1e-6)
    np.testing.assert_allclose(B, B_fd, atol=1e-6)


@pytest.mark.parametrize("yaw_rad", [0.0, 1.2, -2.8])
def test_eq38_matches_finite_difference_of_the_translational_dynamics(yaw_rad):
    """GIVEN hover at heading psi WHEN r'' is differenced in (roll, pitch, u1) THEN the matrix is eq. (38)'s G(psi)."""
    v, _ = vehicle_and_gains("hummingbird")
    q0 = np.zeros(12)
    q0[8] = yaw_rad
    u0 = np.array([v.hover_thrust_n, 0.0, 0.0, 0.0])
    _, A_fd, B_fd = fd_jacobians(v, q0, u0)
    G_fd = np.column_stack([A_fd[3:6, 6], A_fd[3:6, 7], B_fd[3:6, 0]])
    np.testing.assert_allclose(position_linearization(v.gravity_m_s2, yaw_rad, v.mass_kg), G_fd, atol=1e-6)


def test_eq47_is_controllable():
    """GIVEN eq. (47) WHEN the controllability matrix is formed THEN it has full rank 12 (as the paper states)."""
    v, _ = vehicle_and_gains("hummingbird")
    A, B = hover_linearization(v, 0.3)
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(12)])
    assert np.linalg.matrix_rank(C) == 12


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_lqr_gains_solve_the_riccati_equation_and_stabilize(vehicle_name):
    """GIVEN Bryson weights WHEN K = R^-1 B' P THEN P solves the ARE and A - B K is Hurwitz, full-state and cascade."""
    v, g = vehicle_and_gains(vehicle_name)
    for (A, B), (Q, R), K in (
        (hover_linearization(v, 0.0), full_state_weights(v, g), make_controller("lqr_full", v, g).K),
        (translational_model(v), translational_weights(v, g), make_controller("lqr", v, g).K),
    ):
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        np.testing.assert_allclose(P @ A + A.T @ P + Q - P @ B @ np.linalg.solve(R, B.T @ P), 0.0, atol=1e-6 * np.abs(P).max())
        np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ P), rtol=1e-9, atol=1e-12)
        eig = np.linalg.eigvals(A - B @ K)
        assert eig.real.max() < -1.0, eig


@pytest.mark.parametrize("yaw_rad", [0.5, -1.7, 3.0])
def test_one_gain_serves_every_heading(yaw_rad):
    """GIVEN K(0) and the heading rotation T(psi) WHEN applied to A(psi) THEN it stabilizes with the eigenvalues of psi = 0,
    and with isotropic horizontal weights equals the LQR gain solved at psi."""
    v, g = vehicle_and_gains("hummingbird")
    A0, B = hover_linearization(v, 0.0)
    A, _ = hover_linearization(v, yaw_rad)
    Q, R = full_state_weights(v, g)
    assert Q[0, 0] == Q[1, 1] and Q[3, 3] == Q[4, 4]  # the configs use the same x and y bounds
    K0 = lqr_gain(A0, B, Q, R)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(12)
    T[0:2, 0:2] = T[3:5, 3:5] = [[c, s], [-s, c]]
    np.testing.assert_allclose(T @ A @ np.linalg.inv(T), A0, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A - B @ K0 @ T)),
                               np.sort_complex(np.linalg.eigvals(A0 - B @ K0)), atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(lqr_gain(A, B, Q, R), K0 @ T, atol=1e-8)


def test_one_knob_scales_the_bandwidth():
    """GIVEN q_r_scale multiplied by 16 WHEN gains are recomputed THEN the closed loop gets faster (the one tuning knob of §VIII-B)."""
    v, g = vehicle_and_gains("hummingbird")
    A, B = hover_linearization(v, 0.0)
    Q, R = full_state_weights(v, g)
    slow = np.linalg.eigvals(A - B @ lqr_gain(A, B, Q, R)).real.max()
    fast = np.linalg.eigvals(A - B @ lqr_gain(A, B, 16.0 * Q, R)).real.max()
    assert fast < slow < 0.0


def test_bryson_input_bounds_come_from_the_vehicle():
    """GIVEN the plus-layout Hummingbird WHEN Bryson bounds are formed THEN u1 room is min(T_max - mg, mg - eps) and the
    roll moment bound is l k_f (w_max^2 - w_min^2) (eq. 3 with one rotor at top speed and its opposite at idle)."""
    v, g = vehicle_and_gains("hummingbird")
    u = input_limits(v, g)
    mg = v.hover_thrust_n
    assert u[0] == pytest.approx(min(g.limits.thrust_max_n - mg, mg - g.limits.thrust_min_n))
    l, kf = v.arm_length_m, v.k_f
    assert u[1] == pytest.approx(l * kf * (v.rotor_speed_max_rad_s**2 - v.rotor_speed_min_rad_s**2))
    assert u[3] == pytest.approx(2 * v.k_m * (v.rotor_speed_max_rad_s**2 - v.rotor_speed_min_rad_s**2))


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_pid_cascade_is_stable_on_the_linear_model(vehicle_name):
    """GIVEN eq. (47) closed with the position PID (eq. 39-44) and attitude PID (eq. 46) WHEN linearized THEN all eigenvalues are stable."""
    v, g = vehicle_and_gains(vehicle_name)
    p = g.pid
    A, B = hover_linearization(v, 0.0)
    grav, m = v.gravity_m_s2, v.mass_kg
    # Extended state: [q (12), integral of position error (3), integral of angle error (3)]; reference at 0.
    n = 18
    Acl = np.zeros((n, n))
    Acl[:12, :12] = A
    Acl[12:15, 0:3] = -np.eye(3)
    Acl[15:18, 6:9] = -np.eye(3)
    # Position PID -> desired acceleration -> roll/pitch/u1 (eq. 41-44 at psi = 0).
    acc = np.zeros((3, n))
    for i in range(3):
        acc[i, i] = -p.position_p_1_s2[i]
        acc[i, 3 + i] = -p.position_d_1_s[i]
        acc[i, 12 + i] = p.position_i_1_s3[i]
    roll_d = -acc[1] / grav
    pitch_d = acc[0] / grav
    du1 = m * acc[2]
    ang_d = [roll_d, pitch_d, np.zeros(n)]
    Bu = np.zeros((4, n))
    Bu[0] = du1
    for i in range(3):
        e = ang_d[i].copy()
        e[6 + i] -= 1.0
        Bu[1 + i] = p.attitude_p_n_m_per_rad[i] * e
        Bu[1 + i, 9 + i] -= p.attitude_d_n_m_s_per_rad[i]
        Bu[1 + i, 15 + i] += p.attitude_i_n_m_per_rad_s[i]
    # The attitude integral integrates the angle error (desired - actual), not just -actual.
    Acl[15:18] = 0.0
    for i in range(3):
        Acl[15 + i] = ang_d[i]
        Acl[15 + i, 6 + i] -= 1.0
    Acl[:12] += B @ Bu
    eig = np.linalg.eigvals(Acl)
    assert eig.real.max() < 0.0, eig


@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_attitude_lqr_is_the_rotational_block_and_faster_than_the_position_loop(vehicle_name):
    """GIVEN the rotational block of eq. (47) WHEN its LQR gain is formed THEN it is Hurwitz and its slowest roll/pitch
    pole is at least twice as fast as the slowest pole of the cascade position LQR it serves."""
    from offboard.control.lqr import LQRAttitudeController, attitude_model

    v, g = vehicle_and_gains(vehicle_name)
    A_full, B_full = hover_linearization(v, 0.0)
    A, B = attitude_model(v)
    np.testing.assert_array_equal(A, A_full[6:12, 6:12])
    np.testing.assert_array_equal(B, B_full[6:12, 1:4])
    K = LQRAttitudeController(v, g).K
    eig_rp = np.linalg.eigvals((A - B @ K)[np.ix_([0, 1, 3, 4], [0, 1, 3, 4])])
    At, Bt = translational_model(v)
    eig_pos = np.linalg.eigvals(At - Bt @ make_controller("lqr", v, g).K)
    assert np.linalg.eigvals(A - B @ K).real.max() < 0.0
    # Bryson's rule puts the slow roll/pitch pole near max_body_rate / max_tilt (10/1.05 rad/s for the
    # Hummingbird): about twice the position loop's, enough for the closed loops of test_closed_loop.py.
    assert -eig_rp.real.max() > 2.0 * -eig_pos.real.max()
    assert -eig_rp.real.max() == pytest.approx(v.max_body_rate_rad_s / v.max_tilt_rad, rel=0.05)


def test_attitude_lqr_wraps_yaw_across_pi():
    """GIVEN yaw 179 deg desired and -179 deg measured WHEN the attitude LQR runs THEN the yaw moment is that of the short-way error, -2 deg."""
    from offboard.control.lqr import LQRAttitudeController
    from offboard.types import AttitudeThrust

    v, g = vehicle_and_gains("hummingbird")
    c = LQRAttitudeController(v, g)
    z = np.zeros(3)
    sp = AttitudeThrust(quat_from_euler_zyx(0.0, 0.0, math.radians(179)), z, z, 5.0, 0.3)
    m = c.update(0.0, quat_from_euler_zyx(0.0, 0.0, math.radians(-179)), z, sp)
    assert m[2] == pytest.approx(c.K[2, 2] * math.radians(-2.0), rel=1e-6)


def test_full_state_lqr_block_form_equals_the_dense_gain():
    """GIVEN the full-state LQR (diagonal J: the fast block path) WHEN compared with K @ e on random errors THEN equal."""
    from offboard.control.lqr import LQRFullStateController
    from tests.control.helpers import random_reference, random_state

    v, g = vehicle_and_gains("px4_250")
    c = LQRFullStateController(v, g)
    assert c.block_gains is not None
    dense = LQRFullStateController(v, g)
    dense.block_gains = None
    rng = np.random.default_rng(8)
    for _ in range(50):
        s, r = random_state(rng), random_reference(rng)
        np.testing.assert_allclose(c.update(0.0, s, r).moments_flu_n_m, dense.update(0.0, s, r).moments_flu_n_m, atol=1e-9)
