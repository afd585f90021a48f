"""Tests of offboard.frames: every conversion pair, rotations and the quaternion convention.

Truth comes from hand-worked cases (what "east" or "nose up" is in each frame),
from the paper's eq. (14) typed in literally, and from scipy's Rotation (which
stores quaternions scalar-LAST, [x, y, z, w]).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from offboard import frames

DEG = math.pi / 180.0
# Fixed, written-out maps (not taken from frames.py).
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
vectors = st.tuples(finite, finite, finite).map(np.array)
angles = st.floats(-math.pi, math.pi, allow_nan=False)
unit_quaternions = (
    st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4)
    .filter(lambda q: sum(x * x for x in q) > 1e-3)
    .map(lambda q: np.array(q) / math.sqrt(sum(x * x for x in q)))
)


def scipy_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a [w, x, y, z] quaternion, computed by scipy (scalar last)."""
    w, x, y, z = q_wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def eq14(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The paper's eq. (14), typed in element by element."""
    cph, sph = math.cos(roll), math.sin(roll)
    cth, sth = math.cos(pitch), math.sin(pitch)
    cps, sps = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cth * cps, cps * sth * sph - cph * sps, cph * cps * sth + sph * sps],
            [cth * sps, cph * cps + sth * sph * sps, -cps * sph + cph * sth * sps],
            [-sth, cth * sph, cth * cph],
        ]
    )


def same_rotation(q1: np.ndarray, q2: np.ndarray, tol: float = 1e-12) -> bool:
    """q1 and q2 are the same rotation (equal up to the antipodal sign)."""
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) < tol


# --- world vectors: ENU <-> NED ---------------------------------------------


@pytest.mark.parametrize(
    "enu, ned",
    [
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # east
        ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),  # north
        ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),  # up is minus down
        ((3.0, -2.0, 5.0), (-2.0, 3.0, -5.0)),
    ],
)
def test_enu_ned_hand_cases(enu, ned):
    """GIVEN a world vector in ENU WHEN converted THEN it is the hand-worked NED vector, and back."""
    np.testing.assert_array_equal(frames.enu_to_ned(np.array(enu)), ned)
    np.testing.assert_array_equal(frames.ned_to_enu(np.array(ned)), enu)


@settings(derandomize=True, max_examples=50)
@given(vectors)
def test_enu_ned_round_trip_and_matrix(v):
    """GIVEN any vector WHEN converted ENU -> NED -> ENU THEN it is unchanged; the map is the fixed matrix."""
    np.testing.assert_array_equal(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    np.testing.assert_allclose(frames.enu_to_ned(v), ENU_TO_NED @ v, rtol=0, atol=0)


# --- body vectors: FLU <-> FRD -----------------------------------------------


@pytest.mark.parametrize(
    "flu, frd",
    [
        ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),  # forward stays forward
        ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),  # left is minus right
        ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),  # up is minus down
        ((0.1, 0.2, -0.3), (0.1, -0.2, 0.3)),  # a roll/pitch/yaw rate vector
    ],
)
def test_flu_frd_hand_cases(flu, frd):
    """GIVEN a body vector in FLU WHEN converted THEN it is the hand-worked FRD vector, and back."""
    np.testing.assert_array_equal(frames.flu_to_frd(np.array(flu)), frd)
    np.testing.assert_array_equal(frames.frd_to_flu(np.array(frd)), flu)


@settings(derandomize=True, max_examples=50)
@given(vectors)
def test_flu_frd_round_trip(v):
    """GIVEN any body vector WHEN converted FLU -> FRD -> FLU THEN it is unchanged."""
    np.testing.assert_array_equal(frames.frd_to_flu(frames.flu_to_frd(v)), v)
    np.testing.assert_array_equal(frames.flu_to_frd(v), FLU_TO_FRD @ v)


# --- attitudes: ENU/FLU <-> NED/FRD -------------------------------------------


def test_level_heading_east_is_ned_yaw_90():
    """GIVEN level flight heading east (identity in ENU/FLU) WHEN converted THEN NED/FRD yaw is +90 deg."""
    q_ned = frames.quat_enu_flu_to_ned_frd(np.array([1.0, 0.0, 0.0, 0.0]))
    assert same_rotation(q_ned, np.array([math.cos(45 * DEG), 0.0, 0.0, math.sin(45 * DEG)]))
    roll, pitch, yaw = frames.euler_zyx_from_rotmat(frames.quat_to_rotmat(q_ned))
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(90 * DEG, abs=1e-12)


def test_level_heading_north_is_ned_identity():
    """GIVEN level flight heading north (ENU yaw 90 deg) WHEN converted THEN NED/FRD is the identity."""
    q_ned = frames.quat_enu_flu_to_ned_frd(frames.quat_from_yaw(90 * DEG))
    assert same_rotation(q_ned, np.array([1.0, 0.0, 0.0, 0.0]))


@pytest.mark.parametrize("yaw_enu_deg", [0.0, 30.0, 90.0, 135.0, -45.0, -170.0])
def test_nose_up_and_right_wing_down_keep_their_meaning(yaw_enu_deg):
    """GIVEN nose 10 deg up and right wing 20 deg down at some heading, written in ENU/FLU
    WHEN converted to NED/FRD THEN the NED Euler angles read pitch +10 deg, roll +20 deg
    and the heading converted by yaw_enu_to_ned.

    In FLU a nose-up pitch is a negative rotation about +y (left) and right-wing-down a
    positive rotation about +x; in FRD both are positive.
    """
    q_enu = frames.quat_from_euler_zyx(20 * DEG, -10 * DEG, yaw_enu_deg * DEG)
    q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
    roll, pitch, yaw = frames.euler_zyx_from_rotmat(frames.quat_to_rotmat(q_ned))
    assert roll == pytest.approx(20 * DEG, abs=1e-12)
    assert pitch == pytest.approx(10 * DEG, abs=1e-12)
    expected_yaw = math.radians(90.0 - yaw_enu_deg)
    assert frames.wrap_angle(yaw - expected_yaw) == pytest.approx(0.0, abs=1e-12)


@settings(derandomize=True, max_examples=100)
@given(unit_quaternions)
def test_attitude_conversion_matches_frame_matrices(q_enu):
    """GIVEN any attitude FLU -> ENU WHEN converted THEN R_ned_frd = T_enu->ned R_enu_flu T_frd->flu,
    and every body axis lands on the converted world vector."""
    q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
    R_enu = scipy_matrix(q_enu)
    R_ned = scipy_matrix(q_ned)
    np.testing.assert_allclose(R_ned, ENU_TO_NED @ R_enu @ FLU_TO_FRD, atol=1e-12)
    forward_enu = R_enu @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(R_ned @ np.array([1.0, 0.0, 0.0]), frames.enu_to_ned(forward_enu), atol=1e-12)
    left_enu = R_enu @ np.array([0.0, 1.0, 0.0])
    right_ned = R_ned @ np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(right_ned, -frames.enu_to_ned(left_enu), atol=1e-12)


@settings(derandomize=True, max_examples=100)
@given(unit_quaternions)
def test_attitude_round_trip(q_enu):
    """GIVEN any attitude WHEN converted ENU/FLU -> NED/FRD -> ENU/FLU THEN it is the same rotation."""
    back = frames.quat_ned_frd_to_enu_flu(frames.quat_enu_flu_to_ned_frd(q_enu))
    assert same_rotation(back, q_enu, tol=1e-12)
    assert back[0] >= 0.0


@pytest.mark.parametrize(
    "yaw_enu_deg, yaw_ned_deg",
    [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (-90.0, 180.0), (45.0, 45.0), (-135.0, -135.0)],
)
def test_yaw_enu_ned_hand_cases(yaw_enu_deg, yaw_ned_deg):
    """GIVEN a heading (ENU: 0 = east, CCW) WHEN converted THEN NED yaw (0 = north, CW) is as worked by hand."""
    yaw_ned = frames.yaw_enu_to_ned(math.radians(yaw_enu_deg))
    assert frames.wrap_angle(yaw_ned - math.radians(yaw_ned_deg)) == pytest.approx(0.0, abs=1e-12)
    assert -math.pi <= yaw_ned < math.pi
    yaw_enu = frames.yaw_ned_to_enu(math.radians(yaw_ned_deg))
    assert frames.wrap_angle(yaw_enu - math.radians(yaw_enu_deg)) == pytest.approx(0.0, abs=1e-12)


@settings(derandomize=True, max_examples=50)
@given(angles)
def test_yaw_conversion_agrees_with_quaternion_conversion(yaw_enu):
    """GIVEN a level attitude with some ENU heading WHEN converted as a quaternion
    THEN its NED yaw equals yaw_enu_to_ned of the heading; and the scalar map round-trips."""
    q_ned = frames.quat_enu_flu_to_ned_frd(frames.quat_from_yaw(yaw_enu))
    yaw_ned = frames.yaw_from_quat(q_ned)
    assert frames.wrap_angle(yaw_ned - frames.yaw_enu_to_ned(yaw_enu)) == pytest.approx(0.0, abs=1e-12)
    back = frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw_enu))
    assert frames.wrap_angle(back - yaw_enu) == pytest.approx(0.0, abs=1e-12)


# --- quaternion <-> rotation matrix -------------------------------------------


@settings(derandomize=True, max_examples=200)
@given(unit_quaternions)
def test_quat_to_rotmat_matches_scipy(q):
    """GIVEN a unit quaternion [w, x, y, z] WHEN turned into a matrix THEN it equals scipy's (scalar-last input)."""
    R = frames.quat_to_rotmat(q)
    np.testing.assert_allclose(R, scipy_matrix(q), atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@settings(derandomize=True, max_examples=200)
@given(unit_quaternions)
def test_rotmat_to_quat_matches_scipy(q):
    """GIVEN a rotation matrix (made by scipy) WHEN turned into a quaternion
    THEN it is scipy's quaternion reordered to [w, x, y, z], canonical w >= 0."""
    x, y, z, w = q[1], q[2], q[3], q[0]
    R = Rotation.from_quat([x, y, z, w]).as_matrix()
    q_out = frames.rotmat_to_quat(R)
    sx, sy, sz, sw = Rotation.from_matrix(R).as_quat()
    assert same_rotation(q_out, np.array([sw, sx, sy, sz]), tol=1e-9)
    assert same_rotation(q_out, q, tol=1e-9)
    assert q_out[0] >= 0.0
    assert np.linalg.norm(q_out) == pytest.approx(1.0, abs=1e-12)


@settings(derandomize=True, max_examples=100)
@given(unit_quaternions)
def test_antipodal_quaternions_are_one_rotation(q):
    """GIVEN q and -q WHEN turned into matrices THEN both give the same R; normalize picks w >= 0."""
    np.testing.assert_allclose(frames.quat_to_rotmat(q), frames.quat_to_rotmat(-q), atol=1e-15)
    canonical = frames.quat_normalize(-q)
    assert canonical[0] >= 0.0
    assert same_rotation(canonical, q)
    if q[0] != 0.0:
        np.testing.assert_allclose(frames.quat_normalize(q), frames.quat_normalize(-q), atol=1e-15)


@pytest.mark.parametrize(
    "axis",
    [
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
        (1.0, 1.0, 0.0),
        (1.0, -1.0, 1.0),
        (-0.3, 0.2, 0.9),
    ],
)
@pytest.mark.parametrize("angle", [math.pi, math.pi - 1e-9, math.pi - 1e-4])
def test_shepperd_at_and_near_180_degrees(axis, angle):
    """GIVEN a rotation by (nearly) 180 deg about some axis (trace near -1, where the naive
    formula divides by ~0) WHEN converted to a quaternion THEN it is [cos(a/2), sin(a/2) axis]
    up to sign, to full precision, and reproduces R."""
    n = np.array(axis) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(angle * n).as_matrix()
    q = frames.rotmat_to_quat(R)
    expected = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * n])
    assert same_rotation(q, expected, tol=1e-12)
    np.testing.assert_allclose(frames.quat_to_rotmat(q), R, atol=1e-12)


def test_quat_normalize_rejects_zero_and_nan():
    """GIVEN a zero or NaN quaternion WHEN normalized THEN ValueError (no silent garbage)."""
    with pytest.raises(ValueError):
        frames.quat_normalize(np.zeros(4))
    with pytest.raises(ValueError):
        frames.quat_normalize(np.array([math.nan, 0.0, 0.0, 0.0]))


@settings(derandomize=True, max_examples=100)
@given(unit_quaternions, unit_quaternions)
def test_quat_multiply_composes_like_matrices_and_scipy(a, b):
    """GIVEN two attitudes WHEN multiplied (Hamilton) THEN R(a b) = R(a) R(b), as scipy's a * b;
    the conjugate is the inverse."""
    ab = frames.quat_multiply(a, b)
    np.testing.assert_allclose(frames.quat_to_rotmat(ab), frames.quat_to_rotmat(a) @ frames.quat_to_rotmat(b), atol=1e-12)
    scipy_ab = (Rotation.from_quat([*a[1:], a[0]]) * Rotation.from_quat([*b[1:], b[0]])).as_matrix()
    np.testing.assert_allclose(frames.quat_to_rotmat(ab), scipy_ab, atol=1e-12)
    np.testing.assert_allclose(frames.quat_to_rotmat(frames.quat_conjugate(a)), frames.quat_to_rotmat(a).T, atol=1e-12)
    assert same_rotation(frames.quat_multiply(a, frames.quat_conjugate(a)), np.array([1.0, 0, 0, 0]))


def test_quat_from_yaw_is_rotation_about_world_z():
    """GIVEN yaw 90 deg WHEN converted THEN body x points to world y (ENU: east -> north)."""
    R = frames.quat_to_rotmat(frames.quat_from_yaw(90 * DEG))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-15)


# --- Euler Z-Y-X (eq. 14) -------------------------------------------------------


@settings(derandomize=True, max_examples=200)
@given(angles, st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3), angles)
def test_euler_zyx_matches_eq14_and_scipy(roll, pitch, yaw):
    """GIVEN roll, pitch, yaw WHEN made into a quaternion THEN its matrix is eq. (14) and
    scipy's intrinsic 'ZYX'; euler_zyx_from_rotmat and yaw_from_quat recover the angles."""
    q = frames.quat_from_euler_zyx(roll, pitch, yaw)
    R = frames.quat_to_rotmat(q)
    np.testing.assert_allclose(R, eq14(roll, pitch, yaw), atol=1e-12)
    np.testing.assert_allclose(R, Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), atol=1e-12)
    r, p, y = frames.euler_zyx_from_rotmat(eq14(roll, pitch, yaw))
    assert frames.wrap_angle(r - roll) == pytest.approx(0.0, abs=1e-9)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert frames.wrap_angle(y - yaw) == pytest.approx(0.0, abs=1e-9)
    assert frames.wrap_angle(frames.yaw_from_quat(q) - yaw) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "roll, pitch, yaw",
    [(0.0, 0.0, 0.0), (30 * DEG, 0.0, 0.0), (0.0, 30 * DEG, 0.0), (0.0, 0.0, 30 * DEG), (10 * DEG, -20 * DEG, 170 * DEG)],
)
def test_euler_zyx_hand_cases(roll, pitch, yaw):
    """GIVEN single-axis and mixed rotations WHEN built from Euler angles THEN the body axes are
    where eq. (14) puts them (e.g. pitch 30 deg tips the nose down in FLU: x -> (cos, 0, -sin))."""
    R = frames.quat_to_rotmat(frames.quat_from_euler_zyx(roll, pitch, yaw))
    np.testing.assert_allclose(R, eq14(roll, pitch, yaw), atol=1e-12)
    if roll == yaw == 0.0:
        np.testing.assert_allclose(R[:, 0], [math.cos(pitch), 0.0, -math.sin(pitch)], atol=1e-12)


# --- hat / vee, wrap_angle -------------------------------------------------------


@settings(derandomize=True, max_examples=100)
@given(vectors, vectors)
def test_hat_is_cross_product_and_vee_inverts_it(a, b):
    """GIVEN vectors a, b WHEN hat(a) is formed THEN hat(a) b = a x b, hat(a) is skew and vee(hat(a)) = a."""
    A = frames.hat(a)
    np.testing.assert_allclose(A @ b, np.cross(a, b), atol=1e-9 * (1 + np.abs(a).max() * np.abs(b).max()))
    np.testing.assert_array_equal(A, -A.T)
    np.testing.assert_array_equal(frames.vee(A), a)


def test_vee_of_rotation_generator_gives_body_rate():
    """GIVEN R(t) = Rz(w t) WHEN vee(R^T R') is formed THEN it is (0, 0, w) (the paper's Omega map)."""
    w, t = 0.7, 0.3
    R = Rotation.from_euler("z", w * t).as_matrix()
    R_dot = w * R @ frames.hat(np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(frames.vee(R.T @ R_dot), [0.0, 0.0, w], atol=1e-15)


@pytest.mark.parametrize(
    "angle, wrapped",
    [
        (0.0, 0.0),
        (0.5, 0.5),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (3 * math.pi, -math.pi),
        (2 * math.pi + 0.1, 0.1),
        (-2 * math.pi - 0.1, -0.1),
        (math.pi - 1e-9, math.pi - 1e-9),
        (7.0, 7.0 - 2 * math.pi),
    ],
)
def test_wrap_angle_cases(angle, wrapped):
    """GIVEN an angle WHEN wrapped THEN it is the equivalent angle in [-pi, pi)."""
    assert frames.wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)


def test_wrap_angle_arrays():
    """GIVEN an array of angles WHEN wrapped THEN each lies in [-pi, pi) and differs by a multiple of 2 pi."""
    a = np.linspace(-20.0, 20.0, 1001)
    w = frames.wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    k = (a - w) / (2 * math.pi)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


@pytest.mark.parametrize("roll, pitch_sign, yaw", [(0.3, 1.0, 0.5), (1.0, -1.0, -2.0)])
def test_euler_angles_rebuild_the_rotation_at_gimbal_lock(roll, pitch_sign, yaw):
    """GIVEN a rotation with pitch at +-90 deg WHEN split into Z-Y-X angles THEN the angles
    rebuild the same rotation (only yaw -+ roll is defined there), and yaw_from_quat agrees."""
    from offboard.frames import euler_zyx_from_rotmat, quat_from_euler_zyx, quat_to_rotmat, yaw_from_quat

    q = quat_from_euler_zyx(roll, pitch_sign * np.pi / 2, yaw)
    R = quat_to_rotmat(q)
    r, p, y = euler_zyx_from_rotmat(R)
    np.testing.assert_allclose(quat_to_rotmat(quat_from_euler_zyx(r, p, y)), R, atol=1e-12)
    assert abs(p - pitch_sign * np.pi / 2) < 1e-12
    np.testing.assert_allclose(quat_to_rotmat(quat_from_euler_zyx(r, p, yaw_from_quat(q))), R, atol=1e-7)


def test_hover_reference_has_independent_zero_vectors():
    """GIVEN a hover reference WHEN one derivative is changed in place THEN the others stay zero."""
    from offboard.types import FlatOutput

    h = FlatOutput.hover([1.0, 2.0, 3.0])
    h.velocity_m_s[0] = 5.0
    assert h.acceleration_m_s2[0] == 0.0 and h.jerk_m_s3[0] == 0.0 and h.snap_m_s4[0] == 0.0
