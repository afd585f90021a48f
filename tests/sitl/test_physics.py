"""Tests of sitl_stub.physics against independent truths (closed forms, conservation laws).

Every expected value below is computed here from first principles (kinematics,
Euler's equations, the Cheeseman-Bennett formula, the two-body reduced mass), not
by calling the code under test a second way.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.config import load_vehicle
from offboard.frames import quat_to_rotmat
from offboard.planner.flatness import flat_to_state
from offboard.types import FlatOutput, VehicleState
from sitl_stub.physics import Allocator, PhysicsOptions, Quadrotor
from sitl_stub.world import GraspTarget, PerchSurface, World

VEHICLE = load_vehicle("hummingbird")
G = VEHICLE.gravity_m_s2
M = VEHICLE.mass_kg
W_HOVER = math.sqrt(M * G / (4.0 * VEHICLE.k_f))


def state(position, velocity=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), t_s=0.0):
    return VehicleState(
        t_s, np.array(position, float), np.array(velocity, float), np.array(q, float), np.array(omega, float)
    )


def rotor_speeds_for(u1: float, moments) -> np.ndarray:
    """Invert eq. (3) directly (no saturation) for a test command."""
    w_sq = np.linalg.solve(VEHICLE.mixer, np.array([u1, *moments]))
    assert np.all(w_sq > 0)
    return np.sqrt(w_sq)


# ------------------------------------------------------------------ rigid body


def test_hover_at_the_flatness_rotor_speed_stays_put():
    """GIVEN the ideal model at 1 m, level, at rest
    WHEN the rotors spin at the speed the flatness map gives for hover, sqrt(m g / 4 k_f)
    THEN after 5 s the vehicle has not moved and not rotated."""
    flat = flat_to_state(FlatOutput.hover(np.array([0.0, 0.0, 1.0])), VEHICLE)
    w = flat.rotor_speed_rad_s[0]
    np.testing.assert_allclose(w, W_HOVER, rtol=1e-12)
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 1.0]))
    quad.step(5.0, w)
    s = quad.state
    assert s.t_s == pytest.approx(5.0)
    np.testing.assert_allclose(s.position_enu_m, [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(s.velocity_enu_m_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.attitude_q_enu_flu, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    assert not quad.landed


def test_free_fall_follows_the_parabola():
    """GIVEN the ideal model at rest 20 m up, moving sideways at 1 m/s
    WHEN the rotors are stopped
    THEN z(t) = z0 - g t^2 / 2 and x(t) = t, to rounding, until it hits the floor."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 20.0], [1.0, 0.0, 0.0]))
    for t in (0.1, 0.5, 1.0, 1.5, 2.0):
        quad.step(t - quad.state.t_s, np.zeros(4))
        p = quad.state.position_enu_m
        assert p[2] == pytest.approx(20.0 - 0.5 * G * t * t, abs=1e-9)
        assert p[0] == pytest.approx(t, abs=1e-9)
    assert not quad.landed


def test_pure_yaw_torque_gives_u4_over_jzz():
    """GIVEN the ideal model hovering level
    WHEN the rotors make u1 = m g, u2 = u3 = 0 and u4 = 2e-3 N m
    THEN the yaw rate grows as u4 / Jzz t, yaw as u4 / (2 Jzz) t^2, and it stays in place."""
    u4 = 2e-3
    jzz = VEHICLE.inertia_kg_m2[2, 2]
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 1.0]))
    t = 0.8
    quad.step(t, rotor_speeds_for(M * G, [0.0, 0.0, u4]))
    s = quad.state
    np.testing.assert_allclose(s.omega_flu_rad_s, [0.0, 0.0, u4 / jzz * t], atol=1e-9)
    yaw = 2.0 * math.atan2(s.attitude_q_enu_flu[3], s.attitude_q_enu_flu[0])
    assert yaw == pytest.approx(0.5 * u4 / jzz * t * t, abs=1e-9)
    np.testing.assert_allclose(s.position_enu_m, [0.0, 0.0, 1.0], atol=1e-9)


@pytest.mark.parametrize("principal_axes", ["body", "rotated"])
def test_torque_free_rotation_conserves_energy_and_world_angular_momentum(principal_axes):
    """GIVEN a body with three distinct principal inertias tumbling (rotors stopped, high up), its
    principal axes along the body axes (diagonal J) or turned away from them (full J)
    WHEN it falls freely for 4 s at 1 kHz
    THEN its rotational energy and its angular momentum in the world frame are conserved
    and its quaternion stays unit."""
    J = np.diag([2.0e-3, 3.0e-3, 4.5e-3])
    if principal_axes == "rotated":
        Q = quat_to_rotmat(np.array([0.9, 0.3, -0.2, 0.25]) / np.linalg.norm([0.9, 0.3, -0.2, 0.25]))
        J = Q @ J @ Q.T
    vehicle = dataclasses.replace(VEHICLE, inertia_kg_m2=J)
    omega0 = np.array([4.0, 0.3, 2.5])  # near the unstable middle axis is avoided; a real tumble
    quad = Quadrotor(vehicle, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 500.0], omega=omega0))

    def invariants(s: VehicleState) -> tuple[float, np.ndarray]:
        w = s.omega_flu_rad_s
        R = quat_to_rotmat(s.attitude_q_enu_flu)
        return 0.5 * float(w @ J @ w), R @ (J @ w)

    e0, l0 = invariants(quad.state)
    for _ in range(4):
        quad.step(1.0, np.zeros(4))
        e, l = invariants(quad.state)
        assert e == pytest.approx(e0, rel=1e-9)
        np.testing.assert_allclose(l, l0, rtol=0, atol=1e-9 * np.linalg.norm(l0))
        assert np.linalg.norm(quad.state.attitude_q_enu_flu) == pytest.approx(1.0, abs=1e-12)
    assert not np.allclose(quad.state.omega_flu_rad_s, omega0)  # it did tumble


# ------------------------------------------------------------------ actuators


def test_motor_lag_is_first_order_with_the_vehicle_time_constant():
    """GIVEN rotors at hover speed, motor lag on, everything else off
    WHEN the command steps to 600 rad/s
    THEN w(t) = 600 + (w_h - 600) exp(-t / tau)."""
    tau = VEHICLE.motor_time_constant_s
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(motor_lag=True), state([0.0, 0.0, 50.0]))
    np.testing.assert_allclose(quad.rotor_speed_rad_s, W_HOVER)
    for t in (0.01, 0.05, 0.2):
        quad.step(t - quad.state.t_s, np.full(4, 600.0))
        expected = 600.0 + (W_HOVER - 600.0) * math.exp(-t / tau)
        np.testing.assert_allclose(quad.rotor_speed_rad_s, expected, rtol=1e-9)


def test_rotor_commands_are_clipped_to_the_limits_and_zero_stops():
    """GIVEN the ideal model
    WHEN commands below w_min, above w_max and exactly 0 are sent
    THEN the rotors run at w_min, w_max and 0."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 50.0]))
    quad.step(1e-3, np.array([1.0, 5000.0, 0.0, -3.0]))
    np.testing.assert_allclose(
        quad.rotor_speed_rad_s, [VEHICLE.rotor_speed_min_rad_s, VEHICLE.rotor_speed_max_rad_s, 0.0, 0.0]
    )


def test_bad_commands_are_refused_not_integrated():
    """GIVEN a flying vehicle
    WHEN a command holds NaN, has 3 entries, or dt is not positive
    THEN step raises ValueError and the state is unchanged."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 5.0]))
    before = quad.state
    for args in [(1e-3, np.array([1.0, np.nan, 1.0, 1.0])), (1e-3, np.ones(3)), (0.0, np.ones(4)),
                 (1e-3, lambda t: np.array([np.inf, 0.0, 0.0, 0.0]))]:
        with pytest.raises(ValueError):
            quad.step(*args)
    np.testing.assert_array_equal(quad.state.position_enu_m, before.position_enu_m)
    assert quad.state.t_s == before.t_s


def test_refused_commands_do_not_move_the_clock():
    """GIVEN a flying vehicle whose last 0.5 s step commands were refused (NaN), and one whose
    command function turns bad half way through a step
    WHEN each then takes a good 10 ms step
    THEN the first is at 0.01 s (the refused steps took no time), and the second stays at the
    last good sub-step when refused and goes on from there."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 5.0]))
    for _ in range(3):
        with pytest.raises(ValueError):
            quad.step(0.5, np.array([np.nan, 1.0, 1.0, 1.0]))
    quad.step(0.01, np.full(4, W_HOVER))
    assert quad.t_s == pytest.approx(0.01, abs=1e-15)

    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 5.0]))
    with pytest.raises(ValueError):
        quad.step(0.01, lambda t: np.full(4, W_HOVER if t < 0.005 else np.nan))
    assert quad.t_s == pytest.approx(0.004, abs=1e-12)  # sub-steps of 1 ms up to the bad one
    quad.step(0.01, np.full(4, W_HOVER))
    assert quad.t_s == pytest.approx(0.014, abs=1e-12)


@pytest.mark.parametrize("name", ["rotor_radius_m", "max_step_s", "battery_capacity_mah", "pendulum_damping_n_s_m"])
def test_infinite_options_are_refused_by_name(name):
    """GIVEN an option set to inf (which passes a '> 0' bound)
    WHEN PhysicsOptions is built
    THEN it raises naming the option, instead of NaN thrust or a stuck battery later."""
    with pytest.raises(ValueError, match=f"PhysicsOptions.{name}"):
        PhysicsOptions(**{name: math.inf})


def mixer_output(w: np.ndarray) -> np.ndarray:
    return VEHICLE.mixer @ (w * w)


def test_allocation_without_saturation_inverts_the_mixer():
    """GIVEN a wrench well inside the rotors' range
    WHEN allocated
    THEN the mixer of eq. (3) gives it back exactly."""
    u = np.array([M * G, 0.02, -0.03, 1e-3])
    w = Allocator(VEHICLE).allocate(u[0], u[1:])
    np.testing.assert_allclose(mixer_output(w), u, rtol=1e-9, atol=1e-12)


def test_allocation_at_full_thrust_keeps_roll_and_gives_up_thrust():
    """GIVEN a thrust at the top of the range and a large roll moment
    WHEN allocated
    THEN the roll moment is delivered exactly, the thrust is lowered, and the rotors are in range."""
    wmin, wmax = VEHICLE.rotor_speed_min_rad_s, VEHICLE.rotor_speed_max_rad_s
    u1 = 4 * VEHICLE.k_f * wmax**2 * 0.98
    roll = 0.4  # N m: needs a thrust difference of 2.3 N between rotors 2 and 4
    w = Allocator(VEHICLE).allocate(u1, [roll, 0.0, 0.0])
    out = mixer_output(w)
    assert out[1] == pytest.approx(roll, rel=1e-9)
    assert out[2] == pytest.approx(0.0, abs=1e-9)
    assert out[0] < u1
    assert np.all(w <= wmax + 1e-9) and np.all(w >= wmin - 1e-9)


def test_allocation_at_low_thrust_raises_thrust_to_keep_pitch():
    """GIVEN a thrust below what a large pitch moment needs (rotors would go under w_min)
    WHEN allocated
    THEN the pitch moment is delivered exactly and the thrust is raised."""
    u1 = 4 * VEHICLE.k_f * VEHICLE.rotor_speed_min_rad_s**2 * 1.2
    pitch = -0.2
    w = Allocator(VEHICLE).allocate(u1, [0.0, pitch, 0.0])
    out = mixer_output(w)
    assert out[2] == pytest.approx(pitch, rel=1e-9)
    assert out[0] > u1


def test_allocation_sacrifices_yaw_before_roll_and_thrust():
    """GIVEN no yaw headroom, a high thrust with a roll demand that just fits, and a large yaw demand
    WHEN allocated
    THEN roll is exact, thrust is that of the roll-only allocation, and yaw is cut but keeps its sign."""
    wmax = VEHICLE.rotor_speed_max_rad_s
    u1 = 4 * VEHICLE.k_f * wmax**2 * 0.8
    alloc = Allocator(VEHICLE, yaw_headroom=0.0)
    base = mixer_output(alloc.allocate(u1, [0.4, 0.0, 0.0]))
    out = mixer_output(alloc.allocate(u1, [0.4, 0.0, 0.5]))
    assert out[1] == pytest.approx(0.4, rel=1e-9)
    assert out[2] == pytest.approx(0.0, abs=1e-9)
    assert out[0] == pytest.approx(base[0], rel=1e-9)
    assert 0.0 < out[3] < 0.5


def test_allocation_yaw_headroom_trades_some_thrust_for_yaw_as_px4():
    """GIVEN PX4's 15 % yaw headroom, a high thrust with a roll demand, and a moderate yaw demand
    WHEN allocated
    THEN roll and yaw are exact and the thrust is lowered to make room (PX4 mixYaw)."""
    wmax = VEHICLE.rotor_speed_max_rad_s
    u1 = 4 * VEHICLE.k_f * wmax**2 * 0.8
    alloc = Allocator(VEHICLE, yaw_headroom=0.15)
    base = mixer_output(alloc.allocate(u1, [0.3, 0.0, 0.0]))
    out = mixer_output(alloc.allocate(u1, [0.3, 0.0, 0.1]))
    np.testing.assert_allclose(out[1:], [0.3, 0.0, 0.1], rtol=1e-9, atol=1e-12)
    assert out[0] < base[0] - 0.1


# ------------------------------------------------------------------ aerodynamics, battery


@pytest.mark.parametrize("height_m", [0.02, 0.05, 0.1, 0.2, 0.4, 1.0])
def test_ground_effect_thrust_ratio_matches_cheeseman_bennett(height_m):
    """GIVEN a level vehicle at rest with its rotor hubs height_m above the floor, ground effect on
    WHEN the rotors spin at a fixed speed for one short step
    THEN the thrust inferred from the acceleration over k_f sum w^2 is 1 / (1 - (R / 4 z)^2),
    with z clipped at R / 2."""
    R = 0.1
    opts = PhysicsOptions.ideal(ground_effect=True, rotor_radius_m=R, ground_effect_min_height_ratio=0.5)
    quad = Quadrotor(VEHICLE, World(), opts, state([0.0, 0.0, height_m], [0.0, 0.0, 1e-9]))
    w = 500.0
    dt = 1e-4
    quad.step(dt, np.full(4, w))
    thrust = M * (quad.state.velocity_enu_m_s[2] - 1e-9) / dt + M * G
    z = max(height_m, 0.5 * R)
    expected = 1.0 / (1.0 - (R / (4.0 * z)) ** 2)
    assert thrust / (4 * VEHICLE.k_f * w * w) == pytest.approx(expected, rel=1e-6)


def test_ground_effect_also_acts_over_a_perch_platform():
    """GIVEN a platform 1 m up and a vehicle hovering 0.1 m above it (1.1 m over the floor)
    WHEN the rotors spin at a fixed speed
    THEN the thrust ratio is that of 0.1 m, not 1.1 m."""
    R = 0.1
    world = World(surfaces=(PerchSurface("platform", np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0])),))
    quad = Quadrotor(VEHICLE, world, PhysicsOptions.ideal(ground_effect=True, rotor_radius_m=R), state([0, 0, 1.1]))
    w, dt = 500.0, 1e-4
    quad.step(dt, np.full(4, w))
    ratio = (M * quad.state.velocity_enu_m_s[2] / dt + M * G) / (4 * VEHICLE.k_f * w * w)
    assert ratio == pytest.approx(1.0 / (1.0 - (R / 0.4) ** 2), rel=1e-6)


def test_rotor_and_body_drag_oppose_the_air_velocity():
    """GIVEN a level vehicle moving east at 5 m/s with hover rotor speeds, drag on
    WHEN it flies for 0.1 s
    THEN it has slowed down, and the initial deceleration matches the rotor plus body drag laws."""
    opts = PhysicsOptions.ideal(rotor_drag=True, body_drag=True)
    quad = Quadrotor(VEHICLE, World(), opts, state([0.0, 0.0, 10.0], [5.0, 0.0, 0.0]))
    dt = 1e-4
    quad.step(dt, np.full(4, W_HOVER))
    a = quad.state.velocity_enu_m_s[0] / 1.0 - 5.0
    drag_n = 4 * opts.rotor_drag_xy_kg_rad * W_HOVER * 5.0 + opts.body_drag_n_s2_m2[0] * 25.0
    assert a / dt == pytest.approx(-drag_n / M, rel=1e-3)


def test_rotor_drag_wrench_is_the_sum_over_the_rotors():
    """GIVEN the quad-x px4_250, tilted, moving and turning, rotors at unequal speeds, rotor drag on
    WHEN one very short step is taken
    THEN the linear and angular accelerations are those of eq. (4)-(5) with the per-rotor drag
    H_i = -w_i diag(k_d, k_d, k_z) (v_body + W x r_i) added at each hub, summed here in numpy."""
    veh = load_vehicle("px4_250")
    opts = PhysicsOptions.ideal(rotor_drag=True, rotor_drag_xy_kg_rad=2e-4, rotor_drag_z_kg_rad=5e-4)
    from offboard.frames import quat_from_euler_zyx

    q = quat_from_euler_zyx(0.2, -0.1, 0.7)
    v = np.array([3.0, -1.0, 0.5])
    omega = np.array([0.5, -0.3, 0.8])
    w = np.array([1200.0, 1300.0, 1250.0, 1150.0])
    quad = Quadrotor(veh, World(), opts, state([0.0, 0.0, 20.0], v, q, omega))
    dt = 1e-7
    quad.step(dt, w)
    R = quat_to_rotmat(q)
    vb = R.T @ v
    K = np.diag([opts.rotor_drag_xy_kg_rad, opts.rotor_drag_xy_kg_rad, opts.rotor_drag_z_kg_rad])
    force_b = np.zeros(3)
    torque_b = np.zeros(3)
    for wi, rotor in zip(w, veh.rotors):
        r = rotor.position_flu_m
        H = -wi * K @ (vb + np.cross(omega, r))
        thrust = np.array([0.0, 0.0, veh.k_f * wi * wi])
        force_b += thrust + H
        torque_b += np.cross(r, thrust + H) + np.array([0.0, 0.0, rotor.yaw_moment_sign * veh.k_m * wi * wi])
    J = veh.inertia_kg_m2
    acc = R @ force_b / veh.mass_kg - np.array([0.0, 0.0, veh.gravity_m_s2])
    omega_dot = np.linalg.solve(J, torque_b - np.cross(omega, J @ omega))
    s = quad.state
    np.testing.assert_allclose((s.velocity_enu_m_s - v) / dt, acc, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose((s.omega_flu_rad_s - omega) / dt, omega_dot, rtol=1e-5, atol=1e-4)


def test_rotor_drag_acts_at_hubs_above_the_centre_of_mass():
    """GIVEN a plus-layout vehicle whose rotor plane is 4 cm above its centre of mass,
    moving sideways and turning, rotor drag on
    WHEN one very short step is taken
    THEN the drag moment is that of H_i = -w_i K (v_body + W x r_i) applied at each hub
    r_i (with its height), summed here in numpy: sideways drag above the CoM rolls and pitches it."""
    from offboard.config import Rotor

    hub_z = 0.04
    veh = dataclasses.replace(
        VEHICLE, rotors=tuple(Rotor(r.position_flu_m + [0.0, 0.0, hub_z], r.yaw_moment_sign) for r in VEHICLE.rotors)
    )
    opts = PhysicsOptions.ideal(rotor_drag=True)
    v = np.array([2.0, -1.0, 0.3])
    omega = np.array([0.4, -0.2, 0.6])
    w = np.array([600.0, 650.0, 620.0, 580.0])
    quad = Quadrotor(veh, World(), opts, state([0.0, 0.0, 20.0], v, omega=omega))
    dt = 1e-7
    quad.step(dt, w)
    K = np.diag([opts.rotor_drag_xy_kg_rad, opts.rotor_drag_xy_kg_rad, opts.rotor_drag_z_kg_rad])
    torque_b = np.zeros(3)
    for wi, rotor in zip(w, veh.rotors):
        r = rotor.position_flu_m
        H = -wi * K @ (v + np.cross(omega, r))  # level: body axes are world axes
        thrust = np.array([0.0, 0.0, veh.k_f * wi * wi])
        torque_b += np.cross(r, thrust + H) + np.array([0.0, 0.0, rotor.yaw_moment_sign * veh.k_m * wi * wi])
    J = veh.inertia_kg_m2
    omega_dot = np.linalg.solve(J, torque_b - np.cross(omega, J @ omega))
    np.testing.assert_allclose((quad.state.omega_flu_rad_s - omega) / dt, omega_dot, rtol=1e-5, atol=1e-4)

    # one hub 1 cm off the plane of the others: refused, not silently mis-modelled
    raised = (Rotor(veh.rotors[0].position_flu_m + [0.0, 0.0, 0.01], veh.rotors[0].yaw_moment_sign),)
    with pytest.raises(ValueError, match="coplanar"):
        Quadrotor(dataclasses.replace(veh, rotors=raised + veh.rotors[1:]), World(), opts)


def test_drag_held_over_a_step_converges_with_the_step():
    """GIVEN rotor and body drag, which the physics evaluates once per step
    WHEN a fast, turning flight of 2 s is integrated at 1 kHz and at 10 kHz
    THEN the two end positions agree to 10 um (the extrapolated drag is second order)."""
    opts = PhysicsOptions.ideal(rotor_drag=True, body_drag=True)
    ends = []
    for h in (1e-3, 1e-4):
        quad = Quadrotor(
            VEHICLE, World(), dataclasses.replace(opts, max_step_s=h), state([0, 0, 20], [5.0, -2.0, 1.0], omega=[0.3, 0.2, 1.0])
        )
        quad.step(2.0, np.full(4, W_HOVER))
        ends.append(quad.state.position_enu_m)
    assert np.linalg.norm(ends[0] - ends[1]) < 1e-5


def test_battery_sag_lowers_the_top_rotor_speed_as_charge_runs_down():
    """GIVEN two vehicles with the battery model, one full and one at 10 % charge
    WHEN both run their rotors flat out
    THEN the nearly empty one has the lower voltage and the lower top speed, and V = V_oc - I R."""
    tops, volts = [], []
    for soc in (1.0, 0.1):
        opts = PhysicsOptions.ideal(battery=True, battery_initial_remaining=soc)
        quad = Quadrotor(VEHICLE, World(), opts, state([0.0, 0.0, 50.0]))
        quad.step(0.01, np.full(4, 10_000.0))
        b = quad.battery
        tops.append(quad.rotor_speed_max_rad_s)
        volts.append(b.voltage_v)
        # electrical power = shaft power / efficiency + avionics = V I
        w = quad.rotor_speed_rad_s
        p = VEHICLE.k_m * float(np.sum(w**3)) / opts.propulsion_efficiency + opts.avionics_power_w
        assert b.voltage_v * b.current_a == pytest.approx(p, rel=1e-9)
        assert 0.0 <= b.remaining < soc
        # V = V_oc - I R, V_oc of a 3S LiPo at that charge (4.20 V/cell full, 3.69 V/cell at 10 %)
        v_oc = opts.battery_cells * {1.0: 4.20, 0.1: 3.69}[soc]
        r_int = opts.battery_internal_resistance_ohm
        assert b.voltage_v + b.current_a * r_int == pytest.approx(v_oc, abs=0.01)
    assert volts[1] < volts[0] and tops[1] < tops[0]
    assert tops[1] < VEHICLE.rotor_speed_max_rad_s


# ------------------------------------------------------------------ contact


@pytest.mark.parametrize("max_step_s", [1e-3, 0.25])
def test_no_tunnelling_at_ten_metres_per_second(max_step_s):
    """GIVEN a vehicle 0.5 m up diving at 10 m/s with stopped rotors
    WHEN one long step of 0.25 s is taken (as one integration step or 250)
    THEN it ends on the floor, not under it, landed, with the touchdown time and velocity of the
    ballistic solution (the crossing is found on the step's cubic interpolant, exact here)."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(max_step_s=max_step_s), state([0, 0, 0.5], [0, 0, -10.0]))
    quad.step(0.25, np.zeros(4))
    s = quad.state
    assert s.position_enu_m[2] == 0.0
    np.testing.assert_allclose(s.velocity_enu_m_s, 0.0)
    assert quad.landed
    td = quad.touchdown
    assert td is not None and td.surface == "floor"
    # truth: 0.5 - 10 t - g t^2 / 2 = 0
    t_hit = (-10.0 + math.sqrt(100.0 + 2 * G * 0.5)) / G
    assert td.t_s == pytest.approx(t_hit, abs=1e-9)
    assert td.velocity_enu_m_s[2] == pytest.approx(-10.0 - G * t_hit, abs=1e-8)


def test_landing_records_touchdown_velocity_and_position():
    """GIVEN a vehicle 0.3 m up sinking at 0.5 m/s and drifting east at 0.2 m/s, rotors a bit under hover
    WHEN it comes down
    THEN touchdown time, position and velocity are those of the constant-acceleration solution,
    and it stays landed where it touched (friction stops the drift)."""
    k = 0.99
    a = G * (1 - k * k)  # net downward acceleration
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state([0.0, 0.0, 0.3], [0.2, 0.0, -0.5]))
    quad.step(1.0, np.full(4, k * W_HOVER))
    t_hit = (-0.5 + math.sqrt(0.25 + 2 * a * 0.3)) / a
    td = quad.touchdown
    assert td is not None
    assert td.t_s == pytest.approx(t_hit, abs=1e-6)
    np.testing.assert_allclose(td.velocity_enu_m_s, [0.2, 0.0, -0.5 - a * t_hit], atol=1e-6)
    np.testing.assert_allclose(td.position_enu_m, [0.2 * t_hit, 0.0, 0.0], atol=1e-6)
    assert quad.landed
    np.testing.assert_allclose(quad.state.position_enu_m, td.position_enu_m, atol=1e-9)
    np.testing.assert_allclose(quad.state.velocity_enu_m_s, 0.0)


def test_landed_vehicle_takes_off_when_thrust_exceeds_weight():
    """GIVEN a vehicle landed on the floor
    WHEN the rotors spin at hover speed and then 10 % above it
    THEN it stays at hover speed and climbs above it."""
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal())
    assert quad.landed and quad.state.position_enu_m[2] == 0.0
    quad.step(0.5, np.full(4, W_HOVER))
    assert quad.landed and quad.state.position_enu_m[2] == 0.0
    quad.step(0.5, np.full(4, 1.1 * W_HOVER))
    assert not quad.landed
    climb = G * (1.1**2 - 1.0)
    assert quad.state.position_enu_m[2] == pytest.approx(0.5 * climb * 0.25, rel=1e-3)


def test_perch_surface_contact():
    """GIVEN a 0.6 m platform 1 m up at x = 2, and two vehicles descending from 1.5 m at 1 m/s
    WHEN one is above the platform and the other 1 m beside it
    THEN the first lands on the platform at z = 1, the second goes past it to the floor."""
    world = World(surfaces=(PerchSurface("platform", np.array([2.0, 0.0, 1.0]), np.array([0.6, 0.6])),))
    on = Quadrotor(VEHICLE, world, PhysicsOptions.ideal(), state([2.1, 0.1, 1.5], [0.0, 0.0, -1.0]))
    off = Quadrotor(VEHICLE, world, PhysicsOptions.ideal(), state([3.0, 0.0, 1.5], [0.0, 0.0, -1.0]))
    for quad in (on, off):
        quad.step(2.0, np.full(4, W_HOVER))
    assert on.landed and on.touchdown.surface == "platform"
    assert on.state.position_enu_m[2] == pytest.approx(1.0, abs=1e-12)
    assert on.touchdown.t_s == pytest.approx(0.5, abs=1e-6)
    assert off.landed and off.touchdown.surface == "floor"
    assert off.state.position_enu_m[2] == 0.0


def test_tilted_touchdown_settles_level_keeping_heading():
    """GIVEN a vehicle yawed 30 deg and rolled 10 deg, falling onto the floor
    WHEN it lands
    THEN it rests level with the same heading and no rotation."""
    yaw, roll = math.radians(30), math.radians(10)
    from offboard.frames import quat_from_euler_zyx, yaw_from_quat

    quad = Quadrotor(
        VEHICLE, World(), PhysicsOptions.ideal(), state([0, 0, 0.2], q=quat_from_euler_zyx(roll, 0.0, yaw))
    )
    quad.step(1.0, np.zeros(4))
    s = quad.state
    assert quad.landed
    assert yaw_from_quat(s.attitude_q_enu_flu) == pytest.approx(yaw, abs=1e-9)
    R = quat_to_rotmat(s.attitude_q_enu_flu)
    assert R[2, 2] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(s.omega_flu_rad_s, 0.0)


# ------------------------------------------------------------------ grasp


TARGET = GraspTarget(center_enu_m=np.array([1.5, 0.0, 0.5]), mass_kg=0.05, sphere_radius_m=0.03)


def fly_through_target(velocity, pendulum=False, target=TARGET):
    """Start so that the gripper point (0.1 m below the origin) heads straight at the sphere."""
    v = np.array(velocity, float)
    lead_m = 0.08  # start outside the 0.05 m capture radius, fly as far past the centre
    start_gripper = TARGET.center_enu_m - v / np.linalg.norm(v) * lead_m
    origin = start_gripper + np.array([0.0, 0.0, 0.1])
    opts = PhysicsOptions.ideal(pendulum=pendulum, gripper_offset_flu_m=(0.0, 0.0, -0.1))
    quad = Quadrotor(VEHICLE, World(grasp_target=target), opts, state(origin, v))
    # hover thrust of the current mass: straight, unaccelerated flight through the target
    for _ in range(int(2 * lead_m / np.linalg.norm(v) / 1e-2)):
        quad.step(1e-2, rotor_speeds_for(quad.mass_kg * G, [0.0, 0.0, 0.0]))
    return quad


def test_grasp_inside_the_window_captures_and_adds_the_payload():
    """GIVEN the target sphere (50 g) and a gripper 0.1 m below the body origin
    WHEN the gripper passes through the sphere centre at 0.3 m/s along +a1
    THEN the payload is attached, the mass is m + 50 g, the velocity drops by m / (m + m_p)
    (inelastic pick-up) and the roll inertia grows by 2/5 m_p r^2 + mu d^2 (two-body reduced mass)."""
    quad = fly_through_target([0.3, 0.0, 0.0])
    assert quad.payload_attached
    (event,) = quad.grasp_events
    assert event.captured and event.speed_m_s == pytest.approx(0.3, rel=1e-6)
    mp = TARGET.mass_kg
    assert quad.mass_kg == pytest.approx(M + mp)
    assert quad.state.velocity_enu_m_s[0] == pytest.approx(0.3 * M / (M + mp), rel=1e-6)
    mu = M * mp / (M + mp)
    jxx = VEHICLE.inertia_kg_m2[0, 0] + 0.4 * mp * TARGET.sphere_radius_m**2 + mu * 0.1**2
    assert quad.inertia_kg_m2[0, 0] == pytest.approx(jxx, rel=1e-12)
    np.testing.assert_allclose(quad.payload_position_enu_m[2], quad.state.position_enu_m[2] - 0.1, atol=1e-9)


def test_grasped_payload_changes_the_dynamics():
    """GIVEN a vehicle that has picked up the payload
    WHEN the rotors make the thrust that hovered the vehicle alone
    THEN it sinks with acceleration g m_p / (m + m_p)."""
    quad = fly_through_target([0.3, 0.0, 0.0])
    v0 = quad.state.velocity_enu_m_s[2]
    quad.step(0.2, rotor_speeds_for(M * G, [0.0, 0.0, 0.0]))
    a = (quad.state.velocity_enu_m_s[2] - v0) / 0.2
    assert a == pytest.approx(-G * TARGET.mass_kg / (M + TARGET.mass_kg), rel=1e-6)


@pytest.mark.parametrize(
    "velocity, reason",
    [
        ([2.0, 0.0, 0.0], "too fast"),
        ([0.02, 0.0, 0.0], "too slow"),
        ([-0.3, 0.0, 0.0], "wrong direction"),
        ([0.0, 0.3, 0.0], "wrong direction"),
    ],
)
def test_grasp_outside_the_window_misses(velocity, reason):
    """GIVEN the target with a speed window [0.05, 1] m/s within 45 deg of +a1
    WHEN the gripper passes through it too fast, too slowly or from the wrong side
    THEN nothing is captured, the mass is unchanged and the miss says why."""
    quad = fly_through_target(velocity)
    assert not quad.payload_attached
    assert quad.mass_kg == M
    assert [e.reason for e in quad.grasp_events] == [reason]


def level_hold_moments(quad: Quadrotor) -> np.ndarray:
    """A stiff test-side attitude PD that holds the body level (small-angle, about the current yaw)."""
    s = quad.state
    q = s.attitude_q_enu_flu
    R = quat_to_rotmat(q)
    # tilt error: b3 x a3 expressed in the body frame
    err = R.T @ np.cross(R[:, 2], np.array([0.0, 0.0, 1.0]))
    J = quad.inertia_kg_m2
    return J @ (400.0 * np.array([err[0], err[1], 0.0]) - 40.0 * s.omega_flu_rad_s)


def test_swinging_payload_keeps_its_link_and_damps_out():
    """GIVEN a pick-up at 0.5 m/s with the pendulum model (link 0.1 m, damping on), the body held level
    WHEN the vehicle then holds the combined hover thrust for 6 s
    THEN the payload stays 0.1 m from the gripper point, swings, and the swing decays."""
    quad = fly_through_target([0.5, 0.0, 0.0], pendulum=True)
    assert quad.payload_attached and quad.mass_kg == pytest.approx(M + TARGET.mass_kg)
    lateral = []
    for _ in range(1200):
        quad.step_wrench(0.005, quad.mass_kg * G, level_hold_moments(quad))
        s = quad.state
        g = s.position_enu_m + quat_to_rotmat(s.attitude_q_enu_flu) @ np.array([0.0, 0.0, -0.1])
        r = quad.payload_position_enu_m - g
        assert np.linalg.norm(r) == pytest.approx(TARGET.pendulum_length_m, abs=1e-9)
        lateral.append(abs(r[0]))
    early, late = max(lateral[:200]), max(lateral[-200:])
    assert early > 0.01  # it swung (the payload was at rest when picked up)
    assert late < 0.5 * early  # and the swing decays


def test_swinging_payload_conserves_momentum_and_energy_in_free_fall():
    """GIVEN a vehicle that has just picked up a swinging payload (no swing damping), rotors then stopped
    WHEN vehicle and payload fall together for 1 s
    THEN the total linear momentum changes by -(m + m_p) g t, the angular momentum about the
    system's centre of mass is conserved, and so is the total energy (the link does no work)."""
    target = dataclasses.replace(TARGET, pendulum_length_m=0.15, center_enu_m=np.array([1.5, 0.0, 10.0]))
    v0 = np.array([0.5, 0.0, 0.0])
    start_gripper = target.center_enu_m - v0 / 0.5 * 0.3
    opts = PhysicsOptions.ideal(pendulum=True, pendulum_damping_n_s_m=0.0)
    quad = Quadrotor(VEHICLE, World(grasp_target=target), opts, state(start_gripper + [0, 0, 0.1], v0))
    while not quad.payload_attached:
        quad.step(1e-3, rotor_speeds_for(M * G, [0.0, 0.0, 0.0]))
    mp = target.mass_kg
    J = VEHICLE.inertia_kg_m2

    def invariants():
        s = quad.state
        R = quat_to_rotmat(s.attitude_q_enu_flu)
        # the body origin is the vehicle's centre of mass (no rigid payload here)
        r_v, v_v = s.position_enu_m, s.velocity_enu_m_s
        r_p, v_p = quad.payload_position_enu_m, quad.payload_velocity_enu_m_s
        p_tot = M * v_v + mp * v_p
        r_c = (M * r_v + mp * r_p) / (M + mp)
        v_c = p_tot / (M + mp)
        L = R @ J @ s.omega_flu_rad_s + M * np.cross(r_v - r_c, v_v - v_c) + mp * np.cross(r_p - r_c, v_p - v_c)
        w = s.omega_flu_rad_s
        E = 0.5 * M * v_v @ v_v + 0.5 * mp * v_p @ v_p + 0.5 * w @ J @ w + G * (M * r_v[2] + mp * r_p[2])
        return s.t_s, p_tot, L, E

    t0, p0, L0, E0 = invariants()
    for _ in range(10):
        quad.step(0.1, np.zeros(4))
        t, p, L, E = invariants()
        np.testing.assert_allclose(p, p0 - (M + mp) * G * (t - t0) * np.array([0.0, 0.0, 1.0]), atol=1e-9)
        np.testing.assert_allclose(L, L0, atol=1e-9)
        assert E == pytest.approx(E0, abs=1e-7)
    assert quad.state.omega_flu_rad_s @ quad.state.omega_flu_rad_s > 1e-6  # the swing did turn the body


# ------------------------------------------------------------------ determinism


def test_disturbances_are_seeded():
    """GIVEN random force disturbances
    WHEN two runs use the same seed and a third another seed
    THEN the first two agree bit for bit and the third differs."""

    def run(seed):
        opts = PhysicsOptions(disturbance_force_std_n=0.1, disturbance_torque_std_n_m=1e-3, seed=seed)
        quad = Quadrotor(VEHICLE, World(), opts, state([0.0, 0.0, 2.0]))
        quad.step(0.5, np.full(4, W_HOVER))
        return quad.state.position_enu_m

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_simulated_time_does_not_drift_and_reset_replays():
    """GIVEN a vehicle stepped 20000 times by 1 ms, with seeded disturbances
    WHEN its time is read, and it is reset and run again
    THEN the time is exactly 20 s, and the second run repeats the first bit for bit."""
    opts = PhysicsOptions(disturbance_force_std_n=0.05, seed=3)
    quad = Quadrotor(VEHICLE, World(), opts, state([0.0, 0.0, 0.0]))
    for _ in range(20000):
        quad.step(1e-3, np.zeros(4))
    assert quad.state.t_s == 20.0
    start = state([0.0, 0.0, 3.0])
    runs = []
    for _ in range(2):
        quad.reset(start)
        quad.step(0.3, np.full(4, W_HOVER))
        runs.append(quad.state.position_enu_m)
    assert np.array_equal(runs[0], runs[1])


# ------------------------------------------------------------------ open loop


def rest_to_rest_poly7(p0: float, p1: float, T: float) -> np.ndarray:
    """Coefficients (ascending) of the 7th-order polynomial with position p0 -> p1 and zero
    velocity, acceleration and jerk at both ends (the paper's eq. 33)."""
    A = np.zeros((8, 8))
    b = np.zeros(8)
    for k in range(4):  # derivative order
        for i in range(k, 8):
            coeff = math.factorial(i) / math.factorial(i - k)
            A[k, i] = coeff * (0.0 ** (i - k) if i > k else 1.0)
            A[4 + k, i] = coeff * T ** (i - k)
    b[0], b[4] = p0, p1
    return np.linalg.solve(A, b)


def poly_eval(c: np.ndarray, t: np.ndarray, order: int) -> np.ndarray:
    d = np.polynomial.polynomial.polyder(c, order) if order else c
    return np.polynomial.polynomial.polyval(t, d)


OPEN_LOOP_SPEC = {
    "waypoints": [
        {"t": 0, "position": [0, 0, 1], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0], "yaw": 0},
        {"t": 3, "position": [2, 1, 1.5], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "jerk": [0, 0, 0], "yaw": 0.5},
    ],
    "order": 7,
}


def flat_outputs_poly7(ts: np.ndarray) -> FlatOutput:
    """The rest-to-rest trajectory of OPEN_LOOP_SPEC solved here with numpy (eq. 33)."""
    T = 3.0
    coeffs = [rest_to_rest_poly7(a, b, T) for a, b in zip([0.0, 0.0, 1.0], [2.0, 1.0, 1.5])]
    yaw_c = rest_to_rest_poly7(0.0, 0.5, T)
    d = [np.stack([poly_eval(c, ts, k) for c in coeffs], axis=1) for k in range(5)]
    return FlatOutput(ts, *d, poly_eval(yaw_c, ts, 0), poly_eval(yaw_c, ts, 1), poly_eval(yaw_c, ts, 2))


def flat_outputs_planner(ts: np.ndarray) -> FlatOutput:
    """The same trajectory from the project's planner."""
    from offboard.planner import plan

    return plan(OPEN_LOOP_SPEC).sample(ts)


@pytest.mark.parametrize("source", [flat_outputs_planner, flat_outputs_poly7], ids=["planner", "poly7"])
def test_open_loop_flatness_rotor_speeds_track_a_smooth_trajectory_within_1_mm(source):
    """GIVEN a rest-to-rest minimum-snap trajectory (0, 0, 1) -> (2, 1, 1.5) m, yaw 0 -> 0.5 rad, in 3 s
    (from offboard.planner.plan, and independently from a numpy 7th-order solve)
    WHEN the rotor speeds of the flatness map (eq. 9-24, 3) drive the ideal model open loop at 1 kHz,
    sampled at the RK4 stage times, from the exact initial state
    THEN the simulated position stays within 1 mm of the trajectory for the whole 3 s."""
    T, dt = 3.0, 1e-3
    half = 0.5 * dt
    ts = np.arange(int(round(T / half)) + 1) * half
    flat = source(ts)
    ref = np.asarray(flat.position_m)
    rotor = flat_to_state(flat, VEHICLE).rotor_speed_rad_s
    assert np.all(np.isfinite(rotor))
    assert rotor.min() > VEHICLE.rotor_speed_min_rad_s and rotor.max() < VEHICLE.rotor_speed_max_rad_s

    def command(t_s: float) -> np.ndarray:
        return rotor[int(round(t_s / half))]

    quad = Quadrotor(VEHICLE, World(), PhysicsOptions.ideal(), state(ref[0]))
    worst = 0.0
    for i in range(int(round(T / dt))):
        quad.step(dt, command)
        worst = max(worst, float(np.linalg.norm(quad.state.position_enu_m - ref[2 * (i + 1)])))
    assert worst < 1e-3
    np.testing.assert_allclose(quad.state.position_enu_m, [2.0, 1.0, 1.5], atol=1e-3)


# ------------------------------------------------------------------ fast paths against their references


def test_allocate_list_inverts_the_mixer_in_range_and_stays_in_the_limits():
    """GIVEN random wrenches, inside and far outside the rotors' range, and random battery limits
    WHEN allocated as a list (the simulator's per-step path)
    THEN every speed is within [w_min, w_max], and a wrench that needed no desaturation comes back
    exactly through the mixer of eq. (3)."""
    alloc = Allocator(VEHICLE)
    rng = np.random.default_rng(3)
    w_min = VEHICLE.rotor_speed_min_rad_s
    inside = 0
    for _ in range(500):
        u = np.array([rng.uniform(0.0, 16.0), *(rng.uniform(-0.6, 0.6, 3) * rng.choice([0.01, 0.1, 1.0]))])
        w_max = float(rng.uniform(600.0, VEHICLE.rotor_speed_max_rad_s))
        w = alloc.allocate_list(u[0], u[1:], w_max)
        assert type(w) is list and len(w) == 4
        assert all(w_min - 1e-9 <= x <= w_max + 1e-9 for x in w)
        a = np.linalg.solve(VEHICLE.mixer, u)
        if np.all(a >= w_min**2) and np.all(a <= w_max**2):
            inside += 1
            np.testing.assert_allclose(mixer_output(np.array(w)), u, rtol=1e-9, atol=1e-12)
    assert inside > 50


def test_compiled_rigid_step_is_the_python_step_to_the_last_bit():
    """GIVEN random states, rotor speeds, ground-effect coefficients, external wrenches, diagonal inertias
    WHEN one step is taken by the compiled kernel and by the Python functions it stands for (rotor terms
    at the three stage times, generic RK4, quaternion renormalized), and the drag is computed compiled
    and in Python
    THEN state, end-of-step rotor terms and drag are identical, bit for bit."""
    import math as m

    from sitl_stub.physics import _drag, _drag_compiled, _rigid_step, _rk4, _rotor_terms

    rng = np.random.default_rng(12)
    quad = Quadrotor(VEHICLE, World(), PhysicsOptions())
    Pr = quad._Pr
    for _ in range(300):
        s = rng.uniform(-3.0, 3.0, 13)
        s[6:10] /= np.linalg.norm(s[6:10])
        s = s.tolist()
        h = float(rng.choice([1e-4, 1e-3, 2e-3]))
        wa, wb, wc = (tuple(rng.uniform(100.0, 800.0, 4).tolist()) for _ in range(3))
        kfs = tuple((VEHICLE.k_f * rng.uniform(1.0, 1.3, 4)).tolist())
        ext = tuple(rng.uniform(-0.2, 0.2, 6).tolist())
        J = np.diag(rng.uniform(2e-3, 5e-3, 3))
        P = (1.0 / rng.uniform(0.3, 1.5), G, *J.reshape(-1).tolist(), *np.linalg.inv(J).reshape(-1).tolist())
        ua, ub, uc = (_rotor_terms(w, kfs, Pr) for w in (wa, wb, wc))
        ref = _rk4(s, h, ua, ub, uc, ext, P, None)
        n = m.sqrt(ref[6] * ref[6] + ref[7] * ref[7] + ref[8] * ref[8] + ref[9] * ref[9])
        ref[6:10] = [ref[6] / n, ref[7] / n, ref[8] / n, ref[9] / n]
        got, got_uc = _rigid_step(tuple(s), h, wa, wb, wc, kfs, Pr, ext, P)
        assert list(got) == ref
        assert got_uc == uc
        assert _drag_compiled(tuple(s), wa, quad._Pd) == _drag(s, wa, quad._Pd)


def _python_only(quad: Quadrotor) -> Quadrotor:
    """The same vehicle with the compiled step turned off (every step through the Python methods)."""
    quad._fast_ok = lambda dt_s: False
    return quad


def _physics_record(quad: Quadrotor) -> tuple:
    b = quad.battery
    return (
        quad.t_s, quad.state_floats(), tuple(quad.rotor_speed_rad_s.tolist()), quad.rotor_speed_max_rad_s,
        (b.voltage_v, b.current_a, b.remaining), quad.landed, quad.in_contact, quad.payload_attached,
        len(quad.touchdowns), len(quad.grasp_events),
    )


@pytest.mark.parametrize(
    "case",
    ["default", "ideal", "noise_low_battery", "perch", "grasp_rigid", "grasp_pendulum", "no_lag_drag"],
)
def test_compiled_vehicle_step_is_the_python_step_to_the_last_bit(case):
    """GIVEN a vehicle with the compiled per-step update and the same vehicle with it turned off
    WHEN both fly the same random wrenches (some far beyond the rotors' range, so the allocator desaturates)
    and rotor commands, climbing, descending to touchdown, taking off again, over a platform or through
    the grasp target, with disturbances and a battery that runs through several voltage segments
    THEN after every step the time, the state, rotor speeds, battery, contact and grasp records are
    identical, bit for bit."""
    world, opts, start = World(), PhysicsOptions(contact_offset_m=0.08), state([0.0, 0.0, 0.6])
    if case == "ideal":
        opts = PhysicsOptions.ideal()
    elif case == "noise_low_battery":
        opts = PhysicsOptions(disturbance_force_std_n=0.05, disturbance_torque_std_n_m=0.002, seed=4,
                              battery_initial_remaining=0.205, battery_capacity_mah=5.0)  # fmt: skip
    elif case == "perch":
        world = World(surfaces=(PerchSurface("platform", np.array([0.0, 0.0, 0.3]), np.array([1.0, 1.0])),))
    elif case.startswith("grasp"):
        world = World(grasp_target=TARGET)
        opts = PhysicsOptions(pendulum=case == "grasp_pendulum")
        start = state(TARGET.center_enu_m + np.array([-0.15, 0.0, 0.1]), [0.3, 0.0, 0.0])
    elif case == "no_lag_drag":
        opts = PhysicsOptions(motor_lag=False, rotor_drag=False, body_drag=False)
    fast = Quadrotor(VEHICLE, world, opts, start)
    ref = _python_only(Quadrotor(VEHICLE, world, opts, start))
    rng = np.random.default_rng(sum(map(ord, case)))
    compiled_steps = 0
    for i in range(1500):
        grasp_run = case.startswith("grasp") and i < 900
        if grasp_run:
            u = (fast.mass_kg * G, 0.0, 0.0, 0.0)  # straight through the target
        elif i % 300 < 120:
            u = (rng.uniform(0.0, 1.0) * M * G, *rng.normal(0.0, 0.01, 3))  # sink, touch down
        else:
            u = (rng.uniform(0.8, 1.6) * M * G, *(rng.normal(0.0, 0.05, 3) * rng.choice([0.1, 1.0, 30.0])))
        if i % 7 == 3 and not grasp_run:
            cmd = np.array(fast.allocate(u[0], u[1:])) * rng.uniform(0.9, 1.1, 4)
            cmd[rng.integers(4)] *= rng.choice([1.0, 0.0, 3.0])  # a stopped or clipped rotor now and then
            fast.step(1e-3, cmd)
            ref.step(1e-3, cmd)
        else:
            compiled_steps += fast._fast_ok(1e-3)
            fast.step_wrench(1e-3, u[0], u[1:])
            ref.step_wrench(1e-3, u[0], u[1:])
        assert _physics_record(fast) == _physics_record(ref), f"step {i}"
    assert compiled_steps > 300  # the compiled path was taken
    if case == "default":
        assert len(fast.touchdowns) >= 2  # down and up again, through the contact checks
    if case.startswith("grasp"):
        assert fast.payload_attached


def test_compiled_allocator_is_allocate_list_to_the_last_bit():
    """GIVEN random wrenches inside and far outside the rotors' range and random battery limits
    WHEN allocated by the compiled allocator and by Allocator.allocate_list
    THEN the rotor speeds are identical, bit for bit."""
    from sitl_stub.physics import _allocate_compiled

    quad = Quadrotor(VEHICLE, World(), PhysicsOptions())
    rng = np.random.default_rng(5)
    for _ in range(2000):
        u = [rng.uniform(-2.0, 20.0), *(rng.uniform(-0.6, 0.6, 3) * rng.choice([0.001, 0.1, 1.0, 5.0]))]
        w_max = float(rng.uniform(300.0, VEHICLE.rotor_speed_max_rad_s))
        expect = quad.allocator.allocate_list(u[0], u[1:], w_max)
        assert list(_allocate_compiled(quad._k, *[float(x) for x in u], w_max)) == expect


def test_compiled_attitude_step_is_the_inner_loop_and_python_step_to_the_last_bit():
    """GIVEN the se3 inner loop and two vehicles, one with the compiled step turned off
    WHEN a sequence of offboard attitude demands (new ones every few steps: tilts, feed-forward rates,
    thrusts from none to far beyond the rotors) is flown by InnerLoop.wrench_floats + step_wrench on one
    and by InnerLoop.kernel_input + step_attitude (eq. 59 in the compiled step) on the other
    THEN states, rotor speeds, battery and the inner loop's targets are identical, bit for bit, after every step."""
    from offboard import frames
    from sitl_stub.attitude_loop import InnerLoop, InnerLoopParams, PositionLoopParams
    from sitl_stub.autopilot import AttitudeDemand

    opts = PhysicsOptions(contact_offset_m=0.08)
    start = state([0.0, 0.0, 1.0])
    fast, ref = Quadrotor(VEHICLE, World(), opts, start), _python_only(Quadrotor(VEHICLE, World(), opts, start))
    inner_f = InnerLoop(VEHICLE, InnerLoopParams(), PositionLoopParams())
    inner_r = InnerLoop(VEHICLE, InnerLoopParams(), PositionLoopParams())
    rng = np.random.default_rng(21)
    demand = None
    taken = 0
    for i in range(2000):
        if i % 5 == 0:
            axis = rng.normal(size=3)
            q = frames.quat_normalize(np.array([1.0, *(0.15 * axis * rng.choice([0.1, 1.0, 3.0]))]))
            thrust = float(M * G * rng.choice([0.0, 0.9, 1.0, 1.1, 5.0]))
            demand = AttitudeDemand(q, rng.normal(0.0, 0.3, 3) * rng.choice([0.0, 1.0]), thrust)
        x = ref.state_floats()
        w = inner_r.wrench_floats(1e-3, ref.t_s, x, demand)
        ref.step_wrench(1e-3, w[0], w[1])
        L = inner_f.kernel_input(demand)
        done = fast.step_attitude(1e-3, L)
        taken += done
        if not done:
            w = inner_f.wrench_floats(1e-3, fast.t_s, fast.state_floats(), demand)
            fast.step_wrench(1e-3, w[0], w[1])
        assert _physics_record(fast) == _physics_record(ref), f"step {i}"
        assert inner_f.last_thrust_n == inner_r.last_thrust_n
        assert np.array_equal(inner_f.last_attitude_q_enu_flu, inner_r.last_attitude_q_enu_flu)
        assert np.array_equal(inner_f.last_body_rate_flu_rad_s, inner_r.last_body_rate_flu_rad_s)
    assert taken > 1000
