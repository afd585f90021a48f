"""Tests of the flatness map (paper §II-B, eq. 7-24) in offboard.planner.flatness.

Truth is independent of the code under test:

* analytic smooth trajectories (sums of sinusoids) give r and psi and all their
  derivatives exactly;
* the attitude is rebuilt here from eq. (9-13) literally, and the body rate and its
  derivative come from finite differences of that R(t) (Omega = vee(R^T R'));
* thrust derivatives come from finite differences of u1 = m |r'' + g a3|;
* the moments are checked by integrating the rigid-body equations (4) and (5) with
  scipy and landing on the planned state;
* eq. (20)-(21) are evaluated in their Euler-angle form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from offboard.config import load_vehicle
from offboard.frames import wrap_angle
from offboard.planner.flatness import FlatState, SingularFlatnessError, flat_to_state, state_to_flat
from offboard.types import FlatOutput

VEHICLES = {name: load_vehicle(name) for name in ("hummingbird", "px4_250")}
HUMMINGBIRD = VEHICLES["hummingbird"]
E3 = np.array([0.0, 0.0, 1.0])
seeds = st.integers(0, 2**32 - 1)


@dataclass(frozen=True)
class SmoothTrajectory:
    """r(t) = r0 + sum_k A_k sin(w_k t + phi_k), psi(t) = psi0 + sum_k B_k sin(v_k t + chi_k).

    Every derivative is exact: d^n/dt^n sin(w t + phi) = w^n sin(w t + phi + n pi/2).
    """

    r0: np.ndarray  # (3,)
    amp: np.ndarray  # (K, 3), m
    freq: np.ndarray  # (K,), rad/s
    phase: np.ndarray  # (K, 3)
    yaw0: float
    yaw_amp: np.ndarray  # (K,), rad
    yaw_freq: np.ndarray
    yaw_phase: np.ndarray

    @staticmethod
    def random(seed: int, max_acc: float = 4.0, yaw0: float | None = None, yaw_rate: float = 1.5) -> "SmoothTrajectory":
        """Random trajectory with |r''| <= max_acc per axis (so r'' + g a3 never vanishes)."""
        rng = np.random.default_rng(seed)
        k = 3
        freq = rng.uniform(0.5, 3.0, k)
        amp = rng.uniform(-1.0, 1.0, (k, 3)) * (max_acc / k) / freq[:, None] ** 2
        yaw_freq = rng.uniform(0.5, 3.0, k)
        yaw_amp = rng.uniform(-1.0, 1.0, k) * (yaw_rate / k) / yaw_freq
        return SmoothTrajectory(
            r0=rng.uniform(-2.0, 2.0, 3),
            amp=amp,
            freq=freq,
            phase=rng.uniform(-math.pi, math.pi, (k, 3)),
            yaw0=float(rng.uniform(-math.pi, math.pi)) if yaw0 is None else yaw0,
            yaw_amp=yaw_amp,
            yaw_freq=yaw_freq,
            yaw_phase=rng.uniform(-math.pi, math.pi, k),
        )

    def position_derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        """d^order r / dt^order at times t (N,), (N, 3)."""
        t = np.atleast_1d(t)[:, None, None]
        terms = self.amp * self.freq[:, None] ** order * np.sin(self.freq[:, None] * t + self.phase + order * math.pi / 2)
        out = terms.sum(axis=1)
        return out + self.r0 if order == 0 else out

    def yaw_derivative(self, t: np.ndarray, order: int) -> np.ndarray:
        t = np.atleast_1d(t)[:, None]
        terms = self.yaw_amp * self.yaw_freq**order * np.sin(self.yaw_freq * t + self.yaw_phase + order * math.pi / 2)
        out = terms.sum(axis=1)
        return out + self.yaw0 if order == 0 else out

    def flat(self, t: np.ndarray) -> FlatOutput:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p = [self.position_derivative(t, k) for k in range(5)]
        y = [self.yaw_derivative(t, k) for k in range(3)]
        return FlatOutput(t, *p, *y)


def rotation_eq9_to_13(acc: np.ndarray, yaw: float, g: float) -> np.ndarray:
    """R = [b1 b2 b3] built literally from eq. (9), (11), (12), (13) for one sample."""
    t = acc + g * E3
    b3 = t / np.linalg.norm(t)
    c2 = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    b1 = np.cross(c2, b3)
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(b3, b1)
    return np.column_stack([b1, b2, b3])


def vee_of_skew(S: np.ndarray) -> np.ndarray:
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def test_rotation_is_eq9_to_13():
    """GIVEN a smooth trajectory WHEN mapped THEN R equals eq. (9-13) built by hand, is a rotation,
    b3 is along the thrust and b1 is perpendicular to c2."""
    traj = SmoothTrajectory.random(1)
    t = np.linspace(0.0, 5.0, 41)
    flat = traj.flat(t)
    state = flat_to_state(flat, HUMMINGBIRD)
    g = HUMMINGBIRD.gravity_m_s2
    for i, ti in enumerate(t):
        R = rotation_eq9_to_13(flat.acceleration_m_s2[i], flat.yaw_rad[i], g)
        np.testing.assert_allclose(state.rotation[i], R, atol=1e-14)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", state.rotation, state.rotation), np.broadcast_to(np.eye(3), (41, 3, 3)), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(state.rotation), 1.0, atol=1e-14)
    c2 = np.stack([-np.sin(flat.yaw_rad), np.cos(flat.yaw_rad), 0 * t], axis=1)
    np.testing.assert_allclose(np.einsum("ni,ni->n", state.rotation[:, :, 0], c2), 0.0, atol=1e-14)
    np.testing.assert_allclose(state.thrust_n, HUMMINGBIRD.mass_kg * np.linalg.norm(flat.acceleration_m_s2 + g * E3, axis=1), rtol=1e-14)
    np.testing.assert_array_equal(state.t_s, t)
    np.testing.assert_array_equal(state.position_m, flat.position_m)
    np.testing.assert_array_equal(state.velocity_m_s, flat.velocity_m_s)


@settings(derandomize=True, max_examples=15, deadline=None)
@given(seeds)
def test_body_rate_and_acceleration_match_finite_differences_of_R(seed):
    """GIVEN a random smooth trajectory WHEN mapped THEN Omega = vee(R^T R') and
    Omega' = vee(skew(R^T R'')) with R' and R'' from central differences of eq. (9-13)."""
    traj = SmoothTrajectory.random(seed)
    g = HUMMINGBIRD.gravity_m_s2
    times = np.linspace(0.0, 4.0, 9)
    state = flat_to_state(traj.flat(times), HUMMINGBIRD)

    def R_at(t):
        f = traj.flat(t)
        return rotation_eq9_to_13(f.acceleration_m_s2[0], f.yaw_rad[0], g)

    for i, t in enumerate(times):
        h1 = 1e-5
        R = R_at(t)
        R_dot = (R_at(t + h1) - R_at(t - h1)) / (2 * h1)
        np.testing.assert_allclose(state.omega_flu_rad_s[i], vee_of_skew(R.T @ R_dot), atol=1e-7)
        h2 = 1e-4
        R_ddot = (R_at(t + h2) - 2 * R + R_at(t - h2)) / h2**2
        np.testing.assert_allclose(state.omega_dot_flu_rad_s2[i], vee_of_skew(R.T @ R_ddot), atol=2e-5)


@settings(derandomize=True, max_examples=15, deadline=None)
@given(seeds)
def test_thrust_derivatives_match_finite_differences(seed):
    """GIVEN a random smooth trajectory WHEN mapped THEN u1' (eq. 16) and u1'' (eq. 23) are
    the central differences of u1(t) = m |r''(t) + g a3| (eq. 10)."""
    traj = SmoothTrajectory.random(seed)
    m, g = HUMMINGBIRD.mass_kg, HUMMINGBIRD.gravity_m_s2
    times = np.linspace(0.0, 4.0, 9)
    state = flat_to_state(traj.flat(times), HUMMINGBIRD)

    def u1(t):
        return m * np.linalg.norm(traj.position_derivative(t, 2) + g * E3, axis=1)

    h1, h2 = 1e-5, 1e-4
    np.testing.assert_allclose(state.thrust_rate_n_s, (u1(times + h1) - u1(times - h1)) / (2 * h1), atol=1e-7)
    np.testing.assert_allclose(state.thrust_accel_n_s2, (u1(times + h2) - 2 * u1(times) + u1(times - h2)) / h2**2, atol=2e-5)


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi, -math.pi, math.pi - 1e-12])
def test_hover(name, yaw):
    """GIVEN hover (r'' = r''' = r'''' = 0) at some heading WHEN mapped THEN R = Rz(psi), no body
    rates, u1 = m g, no moments and every rotor at sqrt(m g / (4 k_f))."""
    v = VEHICLES[name]
    state = flat_to_state(FlatOutput.hover(np.array([1.0, 2.0, 3.0]), yaw_rad=yaw), v)
    np.testing.assert_allclose(state.rotation[0], Rotation.from_euler("z", yaw).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(state.omega_flu_rad_s, 0.0, atol=1e-15)
    np.testing.assert_allclose(state.omega_dot_flu_rad_s2, 0.0, atol=1e-15)
    np.testing.assert_allclose(state.thrust_n, v.mass_kg * v.gravity_m_s2, rtol=1e-15)
    np.testing.assert_allclose(state.thrust_rate_n_s, 0.0, atol=1e-15)
    np.testing.assert_allclose(state.moments_flu_n_m, 0.0, atol=1e-15)
    hover_speed = math.sqrt(v.mass_kg * v.gravity_m_s2 / (4 * v.k_f))
    np.testing.assert_allclose(state.rotor_speed_rad_s, hover_speed, rtol=1e-12)
    assert state.tilt_rad == pytest.approx(0.0, abs=1e-7)


@settings(derandomize=True, max_examples=25, deadline=None)
@given(seeds)
def test_eq20_and_eq21_euler_form_equal_the_vector_form(seed):
    """GIVEN a random smooth trajectory WHEN mapped THEN the third body rate equals eq. (21),
    Omega3 = psi' cos(theta) sec(phi) - Omega2 tan(phi), and the whole Omega equals eq. (20)
    with the Euler-angle rates from finite differences of the Euler angles."""
    traj = SmoothTrajectory.random(seed)
    times = np.linspace(0.0, 4.0, 17)
    flat = traj.flat(times)
    state = flat_to_state(flat, HUMMINGBIRD)
    phi, theta, psi = state.euler_zyx_rad.T
    np.testing.assert_allclose(wrap_angle(psi - flat.yaw_rad), 0.0, atol=1e-12)  # b3 is up here
    w2 = state.omega_flu_rad_s[:, 1]
    eq21 = flat.yaw_rate_rad_s * np.cos(theta) / np.cos(phi) - w2 * np.tan(phi)
    np.testing.assert_allclose(state.omega_flu_rad_s[:, 2], eq21, atol=1e-12)

    h = 1e-6
    plus = flat_to_state(traj.flat(times + h), HUMMINGBIRD).euler_zyx_rad
    minus = flat_to_state(traj.flat(times - h), HUMMINGBIRD).euler_zyx_rad
    rates = wrap_angle(plus - minus) / (2 * h)
    for i in range(len(times)):
        sp, cp, st_, ct = math.sin(phi[i]), math.cos(phi[i]), math.sin(theta[i]), math.cos(theta[i])
        W = np.array([[1.0, 0.0, -st_], [0.0, cp, ct * sp], [0.0, -sp, ct * cp]])  # eq. (20)
        np.testing.assert_allclose(state.omega_flu_rad_s[i], W @ rates[i], atol=1e-6)


def test_euler_property_matches_rotation():
    """GIVEN a mapped trajectory WHEN its Euler angles are read THEN R = Rz(psi) Ry(theta) Rx(phi) (eq. 14)."""
    flat = SmoothTrajectory.random(7).flat(np.linspace(0.0, 3.0, 13))
    state = flat_to_state(flat, HUMMINGBIRD)
    for R, (phi, theta, psi) in zip(state.rotation, state.euler_zyx_rad):
        np.testing.assert_allclose(Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix(), R, atol=1e-13)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0])
def test_euler_property_at_gimbal_lock(yaw):
    """GIVEN horizontal thrust along c1 (b3 = c1, so b1 = c2 x b3 = -a3: pitch +90 deg, gimbal lock,
    with rounding noise in the entries that atan2(R21, R22) would amplify) WHEN the Euler angles
    are read THEN pitch is pi/2 and the angles still rebuild R (eq. 14)."""
    g = HUMMINGBIRD.gravity_m_s2
    acc = np.array([5.0 * math.cos(yaw), 5.0 * math.sin(yaw), -g])
    flat = FlatOutput(0.0, np.zeros(3), np.zeros(3), acc, np.zeros(3), np.zeros(3), yaw)
    state = flat_to_state(flat, HUMMINGBIRD)
    phi, theta, psi = state.euler_zyx_rad[0]
    assert theta == pytest.approx(math.pi / 2, abs=1e-12)
    np.testing.assert_allclose(Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix(), state.rotation[0], atol=1e-12)


@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("seed", [3, 11])
def test_inputs_reproduce_the_trajectory_through_eq4_and_eq5(name, seed):
    """GIVEN the thrust and moments the map gives along a trajectory WHEN the rigid-body
    equations (4) m r'' = u1 R e3 - m g a3, R' = R hat(Omega) and (5) J Omega' = M - Omega x J Omega
    are integrated from the planned initial state THEN the body lands on the planned state."""
    v = VEHICLES[name]
    traj = SmoothTrajectory.random(seed, max_acc=3.0)
    J, J_inv = v.inertia_kg_m2, np.linalg.inv(v.inertia_kg_m2)
    m, g = v.mass_kg, v.gravity_m_s2

    def inputs(t):
        s = flat_to_state(traj.flat(t), v)
        return s.thrust_n[0], s.moments_flu_n_m[0], s

    def rhs(t, x):
        u1, moments, _ = inputs(t)
        R = x[6:15].reshape(3, 3)
        omega = x[15:18]
        acc = u1 * R[:, 2] / m - g * E3
        R_dot = R @ np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]])
        omega_dot = J_inv @ (moments - np.cross(omega, J @ omega))
        return np.concatenate([x[3:6], acc, R_dot.ravel(), omega_dot])

    t0, t1 = 0.0, 1.5
    _, _, s0 = inputs(t0)
    x0 = np.concatenate([s0.position_m[0], s0.velocity_m_s[0], s0.rotation[0].ravel(), s0.omega_flu_rad_s[0]])
    sol = solve_ivp(rhs, (t0, t1), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    _, _, s1 = inputs(t1)
    x1 = sol.y[:, -1]
    np.testing.assert_allclose(x1[0:3], s1.position_m[0], atol=1e-6)
    np.testing.assert_allclose(x1[3:6], s1.velocity_m_s[0], atol=1e-6)
    np.testing.assert_allclose(x1[6:15].reshape(3, 3), s1.rotation[0], atol=1e-6)
    np.testing.assert_allclose(x1[15:18], s1.omega_flu_rad_s[0], atol=1e-6)


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_rotor_speeds_give_the_inputs_through_eq3(name):
    """GIVEN a mapped trajectory WHEN the rotor speeds are put through eq. (1-3) rotor by rotor
    THEN they give back u1 and the moments."""
    v = VEHICLES[name]
    state = flat_to_state(SmoothTrajectory.random(5).flat(np.linspace(0.0, 3.0, 7)), v)
    w_sq = state.rotor_speed_rad_s**2
    thrusts = v.k_f * w_sq  # eq. (1), per rotor
    np.testing.assert_allclose(thrusts.sum(axis=1), state.thrust_n, rtol=1e-12)
    roll = sum(r.position_flu_m[1] * thrusts[:, i] for i, r in enumerate(v.rotors))
    pitch = sum(-r.position_flu_m[0] * thrusts[:, i] for i, r in enumerate(v.rotors))
    yaw = sum(r.yaw_moment_sign * v.k_m * w_sq[:, i] for i, r in enumerate(v.rotors))  # eq. (2)
    np.testing.assert_allclose(np.stack([roll, pitch, yaw], axis=1), state.moments_flu_n_m, atol=1e-12)


# --- inverse map ------------------------------------------------------------


@settings(derandomize=True, max_examples=60, deadline=None)
@given(seeds, st.sampled_from([None, math.pi, -math.pi, math.pi - 0.05, -math.pi + 0.05]))
def test_round_trip_flat_state_flat(seed, yaw0):
    """GIVEN a random smooth trajectory (some with yaw swinging across +-pi) WHEN mapped to the
    state and back THEN r'' .. r'''' and psi, psi', psi'' come back to 1e-9, psi modulo 2 pi."""
    traj = SmoothTrajectory.random(seed, yaw0=yaw0)
    flat = traj.flat(np.linspace(0.0, 6.0, 61))
    back = state_to_flat(flat_to_state(flat, HUMMINGBIRD), HUMMINGBIRD)
    for field in ("acceleration_m_s2", "jerk_m_s3", "snap_m_s4", "yaw_rate_rad_s", "yaw_acceleration_rad_s2"):
        np.testing.assert_allclose(getattr(back, field), getattr(flat, field), atol=1e-9, err_msg=field)
    np.testing.assert_array_equal(back.position_m, flat.position_m)
    np.testing.assert_array_equal(back.velocity_m_s, flat.velocity_m_s)
    np.testing.assert_array_equal(back.t_s, flat.t_s)
    np.testing.assert_allclose(wrap_angle(back.yaw_rad - flat.yaw_rad), 0.0, atol=1e-9)
    assert np.all(back.yaw_rad >= -math.pi) and np.all(back.yaw_rad < math.pi)


def test_inverse_yaw_unwraps_near_a_hint():
    """GIVEN yaw crossing +pi (from 3.0 to 3.3 rad) WHEN inverted with yaw_near_rad = the planned yaw
    THEN the yaw comes back unwrapped (3.3, not 3.3 - 2 pi); without the hint it is wrapped."""
    t = np.linspace(0.0, 1.0, 11)
    yaw = 3.0 + 0.3 * t
    zeros = np.zeros((11, 3))
    flat = FlatOutput(t, zeros, zeros, zeros, zeros, zeros, yaw, np.full(11, 0.3), np.zeros(11))
    state = flat_to_state(flat, HUMMINGBIRD)
    np.testing.assert_allclose(state_to_flat(state, HUMMINGBIRD, yaw_near_rad=yaw).yaw_rad, yaw, atol=1e-12)
    np.testing.assert_allclose(state_to_flat(state, HUMMINGBIRD, yaw_near_rad=3.0).yaw_rad, yaw, atol=1e-12)
    wrapped = state_to_flat(state, HUMMINGBIRD).yaw_rad
    np.testing.assert_allclose(wrapped, np.where(yaw >= math.pi, yaw - 2 * math.pi, yaw), atol=1e-12)
    np.testing.assert_allclose(state_to_flat(state, HUMMINGBIRD).yaw_rate_rad_s, 0.3, atol=1e-12)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(seeds)
def test_round_trip_state_flat_state(seed):
    """GIVEN an arbitrary state (random attitude with b3 up, rates, angular acceleration, thrust
    and its derivatives) WHEN mapped to flat outputs and back THEN the same state comes back."""
    rng = np.random.default_rng(seed)
    n = 20
    euler = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n), rng.uniform(-math.pi, math.pi, n)])
    R = Rotation.from_euler("ZYX", euler[:, ::-1]).as_matrix()
    state = FlatState(
        position_m=rng.normal(size=(n, 3)),
        velocity_m_s=rng.normal(size=(n, 3)),
        rotation=R,
        omega_flu_rad_s=rng.normal(size=(n, 3)),
        omega_dot_flu_rad_s2=rng.normal(size=(n, 3)) * 5,
        thrust_n=rng.uniform(1.0, 10.0, n),
        thrust_rate_n_s=rng.normal(size=n) * 5,
        thrust_accel_n_s2=rng.normal(size=n) * 20,
        moments_flu_n_m=np.zeros((n, 3)),
        rotor_speed_sq_rad2_s2=np.zeros((n, 4)),
        t_s=np.arange(n) * 0.01,
    )
    back = flat_to_state(state_to_flat(state, HUMMINGBIRD), HUMMINGBIRD)
    np.testing.assert_allclose(back.rotation, state.rotation, atol=1e-9)
    np.testing.assert_allclose(back.omega_flu_rad_s, state.omega_flu_rad_s, atol=1e-9)
    np.testing.assert_allclose(back.omega_dot_flu_rad_s2, state.omega_dot_flu_rad_s2, atol=1e-8)
    np.testing.assert_allclose(back.thrust_n, state.thrust_n, rtol=1e-12)
    np.testing.assert_allclose(back.thrust_rate_n_s, state.thrust_rate_n_s, atol=1e-9)
    np.testing.assert_allclose(back.thrust_accel_n_s2, state.thrust_accel_n_s2, atol=1e-8)
    np.testing.assert_array_equal(back.t_s, state.t_s)


def test_inverse_of_upside_down_attitude():
    """GIVEN a commanded downward acceleration beyond g (b3 points down, |tilt| > 90 deg) WHEN mapped
    and inverted THEN the flat outputs still come back (psi is the heading of -b1 there)."""
    t = np.array([0.0])
    flat = FlatOutput(t, np.zeros((1, 3)), np.zeros((1, 3)), np.array([[1.0, -2.0, -15.0]]), np.array([[0.3, 0.1, -0.2]]),
                      np.array([[1.0, 0.5, 0.2]]), np.array([2.0]), np.array([0.4]), np.array([-0.3]))  # fmt: skip
    state = flat_to_state(flat, HUMMINGBIRD)
    assert state.rotation[0, 2, 2] < 0.0
    back = state_to_flat(state, HUMMINGBIRD)
    for field in ("acceleration_m_s2", "jerk_m_s3", "snap_m_s4", "yaw_rad", "yaw_rate_rad_s", "yaw_acceleration_rad_s2"):
        np.testing.assert_allclose(getattr(back, field), getattr(flat, field), atol=1e-12, err_msg=field)


# --- singular cases and shapes ----------------------------------------------------------


def test_free_fall_is_singular():
    """GIVEN r'' = -g a3 at one sample WHEN mapped THEN SingularFlatnessError names that sample."""
    g = HUMMINGBIRD.gravity_m_s2
    acc = np.zeros((3, 3))
    acc[1] = (0.0, 0.0, -g)
    z = np.zeros((3, 3))
    with pytest.raises(SingularFlatnessError, match="sample 1"):
        flat_to_state(FlatOutput(np.arange(3.0), z, z, acc, z, z, np.zeros(3)), HUMMINGBIRD)


def test_thrust_along_c2_is_singular():
    """GIVEN yaw 0 (c2 = a2) and r'' + g a3 along a2 WHEN mapped THEN SingularFlatnessError (eq. 11)."""
    g = HUMMINGBIRD.gravity_m_s2
    flat = FlatOutput(0.0, np.zeros(3), np.zeros(3), np.array([0.0, 5.0, -g]), np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(SingularFlatnessError, match="c2"):
        flat_to_state(flat, HUMMINGBIRD)


def test_inverse_with_horizontal_b3_is_singular():
    """GIVEN an attitude with b3 horizontal (pitched 90 deg) WHEN inverted THEN SingularFlatnessError:
    b1 is vertical and eq. (21) cannot give psi'."""
    R = Rotation.from_euler("ZYX", [0.3, math.pi / 2, 0.0]).as_matrix()[None]
    z3, z1 = np.zeros((1, 3)), np.zeros(1)
    state = FlatState(z3, z3, R, z3, z3, np.array([5.0]), z1, z1, z3, np.zeros((1, 4)))
    with pytest.raises(SingularFlatnessError, match="horizontal"):
        state_to_flat(state, HUMMINGBIRD)


def test_single_sample_equals_row_of_batch():
    """GIVEN one sample as (3,) vectors and the same sample inside a batch WHEN mapped THEN the results agree."""
    flat = SmoothTrajectory.random(2).flat(np.linspace(0.0, 1.0, 5))
    batch = flat_to_state(flat, HUMMINGBIRD)
    one = FlatOutput(
        float(flat.t_s[3]), flat.position_m[3], flat.velocity_m_s[3], flat.acceleration_m_s2[3], flat.jerk_m_s3[3],
        flat.snap_m_s4[3], float(flat.yaw_rad[3]), float(flat.yaw_rate_rad_s[3]), float(flat.yaw_acceleration_rad_s2[3]),
    )  # fmt: skip
    single = flat_to_state(one, HUMMINGBIRD)
    np.testing.assert_allclose(single.rotation[0], batch.rotation[3], atol=1e-15)
    np.testing.assert_allclose(single.rotor_speed_sq_rad2_s2[0], batch.rotor_speed_sq_rad2_s2[3], rtol=1e-13)
    np.testing.assert_array_equal(single.t_s, [flat.t_s[3]])
