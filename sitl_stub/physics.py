"""Quadrotor physics for the SITL stub: rigid body, rotors, aerodynamics, battery, contact, grasp.

The model, with the paper's equation numbers (``paper/`` of the project):

* Rotor i makes thrust ``F_i = k_f w_i^2`` along b3 (eq. 1) and the reaction moment
  ``M_i = +-k_m w_i^2`` about b3 (eq. 2); together they give ``u = mixer @ w^2``
  (eq. 3, :attr:`offboard.config.VehicleParams.mixer`).
* Translation ``m r'' = R F_body - m g a3`` (eq. 4) and rotation
  ``J W' = M - W x J W`` (eq. 5), with W the body angular velocity in FLU and R
  the attitude as a unit quaternion ``[w, x, y, z]`` (body FLU -> world ENU),
  ``q' = q (x) (0, W) / 2``. Integrated with classical RK4 at ``max_step_s``
  (1 kHz by default); the quaternion is renormalized after every step.
* Rotor speeds follow a first-order lag ``w' = (w_cmd - w) / tau``
  (``motor_time_constant_s``), integrated exactly (exponential) over a step, and are
  limited to ``[w_min, w_max(battery)]``; a command of 0 (or less) stops the rotor
  (disarmed), any positive command is clipped into the limits.
* §V aerodynamics. Rotor drag: each rotor feels ``H_i = -w_i K v_hub,i`` with
  ``K = diag(k_d, k_d, k_z)`` and ``v_hub,i`` the body-frame air velocity of its hub
  (``v_body + W x r_i``), the linear-in-velocity blade-flapping/induced-drag model
  of Faessler, Franchi, Scaramuzza (RA-L 2018) in the per-rotor form of RotorPy
  (Folk et al. 2023), whose AscTec Hummingbird coefficients are the defaults. Body
  (parasitic) drag: ``-c_D |v_body| v_body`` per body axis (quadratic; RotorPy).
  Both are evaluated once per step, at its start, extrapolated to its middle from the
  previous step's value (Adams-Bashforth, second order) and held over the RK4 stages
  (force in the world frame, torque in the body frame): a fourfold saving in their
  cost for these small, slowly varying terms (checked against 10 kHz in the tests).
* Ground effect (§VIII-C, refs [22, 23]): Cheeseman and Bennett (1955),
  ``T_IGE / T_OGE = 1 / (1 - (R_rotor / (4 z))^2)``, per rotor, with z the height of
  its hub over the surface below it (floor or a perch platform), clipped at
  ``z >= ground_effect_min_height_ratio * R_rotor`` (the formula diverges at z = R/4
  and is not trusted below about z = R/2). Evaluated once per step from the state at
  its start; skipped above 25 rotor radii, where it is below 1e-4.
* Battery: open-circuit voltage from the state of charge (a typical LiPo curve),
  terminal voltage ``V = V_oc - I R_int`` with ``I = P / V`` and ``P`` the electrical
  power (shaft power ``k_m w^3`` per rotor over a propulsion efficiency, plus
  avionics). The top rotor speed scales with ``V / V_ref``, so a sagging pack lowers
  the available thrust.
* Contact: the floor (z = floor height, ENU) and horizontal perch platforms of the
  :class:`~sitl_stub.world.World`. A step whose contact point crosses a surface is cut
  at the crossing (no tunnelling at any speed or step size): position clamped to the
  surface, normal velocity zeroed, touchdown time, position and velocity recorded.
  If the rotors cannot lift the vehicle there it is *landed*: static friction is taken
  as large enough to stop all sliding, the legs level it (yaw kept) and it stays put
  until the net vertical force turns positive.
* Grasp (§VII): the gripper point (``gripper_offset_flu_m`` in the body) closes on the
  target sphere when it passes within the capture radius with an approach velocity
  inside the target's window. The payload then either becomes rigid (mass added,
  centre of mass shifted, inertia by the parallel-axis theorem, linear momentum
  conserved in the inelastic pick-up) or, with ``pendulum`` on, hangs from the gripper
  point on a rigid massless link with viscous swing damping (picked up at rest, so it
  lags and swings). The link tension is solved from the constraint at every stage
  and, with the damping force, acts back on the body at the gripper point (the
  swinging of §VIII-D); after each step the payload is projected back onto its link.

Not modelled: collisions with the sides or undersides of platforms (solid from above
only), with the rod or the sphere of the target, and of a hanging payload with
surfaces; wind; blade flapping moments; motor saturation dynamics beyond the limits.

Everything here is pure and deterministic: no clock, no I/O; randomness (optional
force/torque disturbances) comes from a generator seeded by ``PhysicsOptions.seed``.

The Python reference uses plain Python floats: for 3-vectors and quaternions that is about
ten times faster than numpy in CPython (measured in :mod:`sitl_stub.bench_physics`). The
common step is one compiled call (numba, :func:`_vehicle_step` on the flat float64 array
``Quadrotor._x``): allocator, rotor clip and lag, ground effect over a floor, drag and its
extrapolation, the rigid-body step (:func:`_rigid_step`), battery, and for the simulator's
offboard flight the se3 attitude law of the inner loop (:meth:`Quadrotor.step_attitude`),
bit-identical to the Python methods it stands for (tested step by step). The rare cases
stay in Python: landed, contact events (the kernel flags the steps that come near a
surface), the grasp check near the target, ground effect over platforms (coefficients
passed in), the pendulum payload and a full inertia matrix. Python code that reads the
state fields brings them back from the array first (:func:`_synced`). The first run after a
change compiles the kernels (a few seconds, cached in ``__pycache__``).

Commands that vary within a step: :meth:`Quadrotor.step` also takes a function of
time, sampled at the RK4 stage times, so a smooth open-loop input (e.g. the flatness
map's rotor speeds) is integrated to RK4 accuracy; an array is held (zero-order hold).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass, replace
from typing import Callable

import numba
import numpy as np
from numba.extending import register_jitable

from offboard.config import VehicleParams
from offboard.types import VehicleState
from sitl_stub.world import World

__all__ = [
    "PhysicsOptions",
    "BatteryState",
    "Touchdown",
    "GraspEvent",
    "Allocator",
    "Quadrotor",
    "RotorCommand",
]

#: A rotor speed command: four speeds (rad/s, mixer order) held over the step, or a
#: function of simulated time ``t_s`` returning them (sampled at the RK4 stage times).
RotorCommand = np.ndarray | Callable[[float], np.ndarray]

# Typical LiPo open-circuit voltage per cell (V) against remaining charge (0..1).
_LIPO_SOC = (0.0, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.00)
_LIPO_V = (3.27, 3.61, 3.69, 3.73, 3.79, 3.85, 3.97, 4.06, 4.20)


def _tuple3(v, name: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"PhysicsOptions.{name}: expected 3 finite numbers, got {v!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class PhysicsOptions:
    """Switches and coefficients of the physics; defaults model a Hummingbird-class vehicle.

    Attributes:
        max_step_s: integration step, s; :meth:`Quadrotor.step` splits longer steps (1 kHz).
        motor_lag: first-order rotor speed lag (``VehicleParams.motor_time_constant_s``) on/off.
        rotor_drag: rotor drag on/off.
        rotor_drag_xy_kg_rad: k_d, in-plane rotor drag per rotor, N/(m/s)/(rad/s).
        rotor_drag_z_kg_rad: k_z, axial (induced inflow) drag per rotor, N/(m/s)/(rad/s).
        body_drag: parasitic body drag on/off.
        body_drag_n_s2_m2: c_D per body axis (FLU x, y, z), N/(m/s)^2.
        ground_effect: Cheeseman-Bennett thrust increase near surfaces on/off.
        rotor_radius_m: rotor (propeller) radius, m.
        ground_effect_min_height_ratio: the hub height used in the formula is at least
            this many rotor radii (caps the ratio; 0.5 gives at most 4/3).
        battery: battery sag on/off (off: constant nominal voltage, full top speed).
        battery_cells: LiPo cells in series.
        battery_capacity_mah: capacity, mAh.
        battery_internal_resistance_ohm: pack internal resistance, ohm.
        battery_initial_remaining: state of charge at start, 0..1.
        battery_reference_voltage_v: terminal voltage at which the rotors reach
            ``rotor_speed_max_rad_s``, V; above it the top speed is not raised.
        propulsion_efficiency: shaft power / electrical power of motor + ESC, 0..1.
        avionics_power_w: constant electrical load besides the motors, W.
        pendulum: swinging payload after a grasp (on) or rigidly attached (off).
        pendulum_damping_n_s_m: viscous damping of the payload's swing, N/(m/s).
        gripper_offset_flu_m: gripper point in the body frame (FLU), m.
        contact_offset_m: height of the body origin above its landing-gear contact
            point when level, m (0: the origin itself touches the floor).
        disturbance_force_std_n: std of a white random force on the body per step, N (world).
        disturbance_torque_std_n_m: std of a white random torque per step, N m (body).
        seed: seed of the disturbance generator.
        yaw_headroom: fraction of the rotor range yaw may borrow above the top before
            thrust is reduced in :class:`Allocator` (PX4's sequential desaturation: 0.15).
    """

    max_step_s: float = 1e-3
    motor_lag: bool = True
    rotor_drag: bool = True
    rotor_drag_xy_kg_rad: float = 1.19e-4
    rotor_drag_z_kg_rad: float = 2.32e-4
    body_drag: bool = True
    body_drag_n_s2_m2: tuple[float, float, float] = (0.5e-2, 0.5e-2, 1.0e-2)
    ground_effect: bool = True
    rotor_radius_m: float = 0.1
    ground_effect_min_height_ratio: float = 0.5
    battery: bool = True
    battery_cells: int = 3
    battery_capacity_mah: float = 2100.0
    battery_internal_resistance_ohm: float = 0.05
    battery_initial_remaining: float = 1.0
    battery_reference_voltage_v: float = 11.1
    propulsion_efficiency: float = 0.7
    avionics_power_w: float = 5.0
    pendulum: bool = True
    pendulum_damping_n_s_m: float = 0.1
    gripper_offset_flu_m: tuple[float, float, float] = (0.0, 0.0, -0.1)
    contact_offset_m: float = 0.0
    disturbance_force_std_n: float = 0.0
    disturbance_torque_std_n_m: float = 0.0
    seed: int = 0
    yaw_headroom: float = 0.15

    def __post_init__(self) -> None:
        object.__setattr__(self, "body_drag_n_s2_m2", _tuple3(self.body_drag_n_s2_m2, "body_drag_n_s2_m2"))
        object.__setattr__(self, "gripper_offset_flu_m", _tuple3(self.gripper_offset_flu_m, "gripper_offset_flu_m"))
        checks = [
            ("max_step_s", self.max_step_s > 0.0),
            ("rotor_drag_xy_kg_rad", self.rotor_drag_xy_kg_rad >= 0.0),
            ("rotor_drag_z_kg_rad", self.rotor_drag_z_kg_rad >= 0.0),
            ("body_drag_n_s2_m2", min(self.body_drag_n_s2_m2) >= 0.0),
            ("rotor_radius_m", self.rotor_radius_m > 0.0),
            ("ground_effect_min_height_ratio", self.ground_effect_min_height_ratio > 0.25),
            ("battery_cells", self.battery_cells >= 1),
            ("battery_capacity_mah", self.battery_capacity_mah > 0.0),
            ("battery_internal_resistance_ohm", self.battery_internal_resistance_ohm >= 0.0),
            ("battery_initial_remaining", 0.0 <= self.battery_initial_remaining <= 1.0),
            ("battery_reference_voltage_v", self.battery_reference_voltage_v > 0.0),
            ("propulsion_efficiency", 0.0 < self.propulsion_efficiency <= 1.0),
            ("avionics_power_w", self.avionics_power_w >= 0.0),
            ("pendulum_damping_n_s_m", self.pendulum_damping_n_s_m >= 0.0),
            ("contact_offset_m", self.contact_offset_m >= 0.0),
            ("disturbance_force_std_n", self.disturbance_force_std_n >= 0.0),
            ("disturbance_torque_std_n_m", self.disturbance_torque_std_n_m >= 0.0),
            ("yaw_headroom", self.yaw_headroom >= 0.0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"PhysicsOptions.{name} = {getattr(self, name)!r} is out of range")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):  # inf passes the bounds above
                raise ValueError(f"PhysicsOptions.{f.name} = {v!r} is not finite")

    @classmethod
    def ideal(cls, **overrides) -> "PhysicsOptions":
        """The bare eq. (1)-(5) model: no motor lag, drag, ground effect, battery sag,
        pendulum or disturbances (rotor speed limits still apply)."""
        base = cls(
            motor_lag=False,
            rotor_drag=False,
            body_drag=False,
            ground_effect=False,
            battery=False,
            pendulum=False,
            disturbance_force_std_n=0.0,
            disturbance_torque_std_n_m=0.0,
        )
        return replace(base, **overrides)


@dataclass(frozen=True)
class BatteryState:
    """Battery as the autopilot would report it.

    Attributes:
        voltage_v: terminal voltage under the present load, V.
        current_a: current drawn, A.
        remaining: state of charge, 0..1.
    """

    voltage_v: float
    current_a: float
    remaining: float


@dataclass(frozen=True)
class Touchdown:
    """The moment the vehicle's contact point met a surface.

    Attributes:
        t_s: simulated time of contact, s.
        position_enu_m: body origin at contact, ENU, m.
        velocity_enu_m_s: velocity just before contact, ENU, m/s.
        surface: ``"floor"`` or the perch surface's name.
    """

    t_s: float
    position_enu_m: np.ndarray
    velocity_enu_m_s: np.ndarray
    surface: str


@dataclass(frozen=True)
class GraspEvent:
    """One pass of the gripper point into the target's capture radius.

    The pass is found on the gripper point's path over the whole step (so a fast pass
    is not missed) and judged with its velocity at the end of that step.

    Attributes:
        t_s: simulated time at the end of the step of the pass, s.
        captured: whether the gripper closed on the target.
        speed_m_s: approach speed of the gripper point, m/s.
        angle_rad: angle between the approach velocity and the preferred direction, rad.
        reason: ``""`` if captured, else why not (``"too slow"``, ``"too fast"``,
            ``"wrong direction"``).
    """

    t_s: float
    captured: bool
    speed_m_s: float
    angle_rad: float
    reason: str


# --------------------------------------------------------------------------------------
# Control allocation


class Allocator:
    """Wrench -> rotor speeds: inverse of eq. (3) with PX4-style sequential desaturation.

    Works in the force-linear actuator space ``a_i = w_i^2`` with limits
    ``[w_min^2, w_max^2]``. Priorities (PX4's ``ControlAllocationSequentialDesaturation``
    steps, combined):

    1. mix thrust, roll and pitch; shift the collective thrust (up or down) to bring
       saturated rotors back into range (PX4's roll/pitch airmode, ``MC_AIRMODE = 1``);
    2. if that is not enough, scale back roll, then pitch (what PX4 does without
       airmode, where it also never raises the thrust);
    3. add yaw, reduce yaw to fit (allowing ``yaw_headroom`` of the range above the
       top), then lower thrust only to remove what remains above the top;
    4. clip to the limits.

    So roll/pitch authority is kept first, then thrust, then yaw. A wrench that the
    rotors can make exactly is returned exactly (PX4, mixing yaw last, may lower the
    thrust in some such cases; here nothing gives unless it must).
    """

    def __init__(self, vehicle: VehicleParams, yaw_headroom: float = 0.15) -> None:
        inv = np.linalg.inv(vehicle.mixer)
        self._cols = tuple(tuple(float(x) for x in inv[:, j]) for j in range(4))
        self._w_min = float(vehicle.rotor_speed_min_rad_s)
        self._w_max = float(vehicle.rotor_speed_max_rad_s)
        self._headroom = float(yaw_headroom)
        # The allocator's constants where the compiled allocator reads them (the layout of
        # the simulator's constants array, :func:`_vehicle_step`).
        k = np.zeros(_K_HEADROOM + 1)
        k[_K_COLS : _K_COLS + 16] = [x for col in self._cols for x in col]
        k[_K_W_MIN] = self._w_min
        k[_K_HEADROOM] = self._headroom
        self._k = k

    def allocate(
        self,
        thrust_n: float,
        moments_flu_n_m,
        rotor_speed_max_rad_s: float | None = None,
    ) -> np.ndarray:
        """Rotor speed commands (rad/s, (4,), mixer order) for thrust u1 (N) and moments
        [u2, u3, u4] (N m, FLU), within ``[w_min, w_max]`` (``rotor_speed_max_rad_s``
        overrides w_max, e.g. with a sagging battery)."""
        return np.array(self.allocate_list(thrust_n, moments_flu_n_m, rotor_speed_max_rad_s))

    def allocate_list(
        self,
        thrust_n: float,
        moments_flu_n_m,
        rotor_speed_max_rad_s: float | None = None,
    ) -> list[float]:
        """:meth:`allocate` as a list of 4 floats (the simulator's per-step path: no array);
        the algorithm is :func:`_allocate_compiled`'s, the one the compiled step uses too."""
        u2, u3, u4 = moments_flu_n_m
        w_max = self._w_max if rotor_speed_max_rad_s is None else float(rotor_speed_max_rad_s)
        return list(_allocate_compiled(self._k, float(thrust_n), float(u2), float(u3), float(u4), w_max))


# --------------------------------------------------------------------------------------
# The equations of motion in plain floats (the hot loop).


def _rotor_terms(w, kfs, Pr):
    """Thrust and moments of the rotors at speeds ``w`` (rad/s): eq. (1)-(3).

    ``kfs``: per-rotor thrust coefficients (k_f times the ground-effect ratio).
    Returns ``(u1, tx, ty, tz)``: thrust along b3 (N) and the moments about the CoM
    (N m, FLU). Depends on the rotor speeds only, so RK4 evaluates it once per
    distinct stage time.
    """
    w1, w2, w3, w4 = w
    k1, k2, k3, k4 = kfs
    ax1, ax2, ax3, ax4, ay1, ay2, ay3, ay4, km1, km2, km3, km4 = Pr
    s1 = w1 * w1
    s2 = w2 * w2
    s3 = w3 * w3
    s4 = w4 * w4
    f1 = k1 * s1
    f2 = k2 * s2
    f3 = k3 * s3
    f4 = k4 * s4
    return (
        f1 + f2 + f3 + f4,
        ay1 * f1 + ay2 * f2 + ay3 * f3 + ay4 * f4,
        -(ax1 * f1 + ax2 * f2 + ax3 * f3 + ax4 * f4),
        km1 * s1 + km2 * s2 + km3 * s3 + km4 * s4,
    )


def _drag(s, w, Pd):
    """§V drag at state ``s`` and rotor speeds ``w``: (force ENU (3), torque FLU about the CoM (3)).

    Rotor drag ``H_i = -w_i K (v_b + W x a_i)``, ``K = diag(k_d, k_d, k_z)``, with
    ``a_i`` the hub relative to the CoM, summed over the rotors in closed form (the hubs
    share one height ``az`` above the CoM: coplanar rotors, checked by :class:`Quadrotor`); body
    drag ``-c_D |v_b| v_b`` per body axis. Zero wind.
    """
    (
        ax1, ax2, ax3, ax4, ay1, ay2, ay3, ay4, az,
        axx1, axx2, axx3, axx4, ayy1, ayy2, ayy3, ayy4, axy1, axy2, axy3, axy4,
        kd, kz, cdx, cdy, cdz, rotor_drag, body_drag,
    ) = Pd
    vx = s[3]
    vy = s[4]
    vz = s[5]
    qw = s[6]
    qx = s[7]
    qy = s[8]
    qz = s[9]
    wx = s[10]
    wy = s[11]
    wz = s[12]
    xx = qx * qx
    yy = qy * qy
    zz = qz * qz
    xy = qx * qy
    xz = qx * qz
    yz = qy * qz
    qwx = qw * qx
    qwy = qw * qy
    qwz = qw * qz
    r00 = 1.0 - 2.0 * (yy + zz)
    r01 = 2.0 * (xy - qwz)
    r02 = 2.0 * (xz + qwy)
    r10 = 2.0 * (xy + qwz)
    r11 = 1.0 - 2.0 * (xx + zz)
    r12 = 2.0 * (yz - qwx)
    r20 = 2.0 * (xz - qwy)
    r21 = 2.0 * (yz + qwx)
    r22 = 1.0 - 2.0 * (xx + yy)
    vbx = r00 * vx + r10 * vy + r20 * vz
    vby = r01 * vx + r11 * vy + r21 * vz
    vbz = r02 * vx + r12 * vy + r22 * vz
    bfx = bfy = bfz = tx = ty = tz = 0.0
    if rotor_drag:
        w1, w2, w3, w4 = w
        sw = w1 + w2 + w3 + w4
        sx = w1 * ax1 + w2 * ax2 + w3 * ax3 + w4 * ax4
        sy = w1 * ay1 + w2 * ay2 + w3 * ay3 + w4 * ay4
        sxx = w1 * axx1 + w2 * axx2 + w3 * axx3 + w4 * axx4
        syy = w1 * ayy1 + w2 * ayy2 + w3 * ayy3 + w4 * ayy4
        sxy = w1 * axy1 + w2 * axy2 + w3 * axy3 + w4 * axy4
        hx = vbx + wy * az
        hy = vby - wx * az
        bfx = -kd * (sw * hx - wz * sy)
        bfy = -kd * (sw * hy + wz * sx)
        bfz = -kz * (sw * vbz + wx * sy - wy * sx)
        tx = -kz * (vbz * sy + wx * syy - wy * sxy) - az * bfy
        ty = az * bfx + kz * (vbz * sx + wx * sxy - wy * sxx)
        tz = -kd * (hy * sx + wz * sxx - hx * sy + wz * syy)
    if body_drag:
        sp = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)
        bfx -= cdx * sp * vbx
        bfy -= cdy * sp * vby
        bfz -= cdz * sp * vbz
    return (
        r00 * bfx + r01 * bfy + r02 * bfz,
        r10 * bfx + r11 * bfy + r12 * bfz,
        r20 * bfx + r21 * bfy + r22 * bfz,
        tx, ty, tz,
    )


@register_jitable
def _deriv(s, k, c, u, ext, P, pend):
    """Time derivative at the state ``s + c k`` (13 floats, or 19 with a pendulum payload).

    ``s = [r (3, CoM, ENU), r' (3), q (4, [w,x,y,z] FLU->ENU), W (3, FLU)]`` followed by
    the payload's position and velocity (ENU) when ``pend`` is given; ``k`` and ``c``
    are the RK4 increment direction and step (``c = 0``: ``s`` itself). ``u``: rotor
    thrust and moments from :func:`_rotor_terms`; ``ext``: force (world) and torque
    (body) held over the step (drag, disturbances); ``P``: mass, gravity, inertia and
    its inverse; ``pend``: payload constants or None.
    """
    if pend is not None:
        s = [a + c * b for a, b in zip(s, k)]
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s[:13]
    elif c:
        px = s[0] + c * k[0]
        py = s[1] + c * k[1]
        pz = s[2] + c * k[2]
        vx = s[3] + c * k[3]
        vy = s[4] + c * k[4]
        vz = s[5] + c * k[5]
        qw = s[6] + c * k[6]
        qx = s[7] + c * k[7]
        qy = s[8] + c * k[8]
        qz = s[9] + c * k[9]
        wx = s[10] + c * k[10]
        wy = s[11] + c * k[11]
        wz = s[12] + c * k[12]
    else:
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
    bfz, tx, ty, tz = u
    (
        inv_m, g,
        j00, j01, j02, j10, j11, j12, j20, j21, j22,
        i00, i01, i02, i10, i11, i12, i20, i21, i22,
    ) = P
    # b3 = R(q) e3, body -> world (q is unit at the step start; not renormalized inside)
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    efx, efy, efz, etx, ety, etz = ext
    fx = r02 * bfz + efx
    fy = r12 * bfz + efy
    fz = r22 * bfz + efz
    tx += etx
    ty += ety
    tz += etz
    if pend is not None:
        # Payload on a rigid link from the gripper point d (body, relative to the CoM).
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotmat(qw, qx, qy, qz)
        ppx, ppy, ppz, pvx, pvy, pvz = s[13:19]
        inv_mp, dx, dy, dz, c_sw = pend
        oxdx = wy * dz - wz * dy
        oxdy = wz * dx - wx * dz
        oxdz = wx * dy - wy * dx
        gx = px + r00 * dx + r01 * dy + r02 * dz
        gy = py + r10 * dx + r11 * dy + r12 * dz
        gz = pz + r20 * dx + r21 * dy + r22 * dz
        ux = pvx - (vx + r00 * oxdx + r01 * oxdy + r02 * oxdz)
        uy = pvy - (vy + r10 * oxdx + r11 * oxdy + r12 * oxdz)
        uz = pvz - (vz + r20 * oxdx + r21 * oxdy + r22 * oxdz)
        rx = ppx - gx
        ry = ppy - gy
        rz = ppz - gz
        rn2 = rx * rx + ry * ry + rz * rz
        rn = math.sqrt(rn2)
        ur = (ux * rx + uy * ry + uz * rz) / rn2
        # swing damping on the payload (tangential relative velocity), reaction on the body
        dfx = -c_sw * (ux - ur * rx)
        dfy = -c_sw * (uy - ur * ry)
        dfz = -c_sw * (uz - ur * rz)
        fx -= dfx
        fy -= dfy
        fz -= dfz
        # torque of -F_d at d: d x (R^T (-F_d))
        nbx = -(r00 * dfx + r10 * dfy + r20 * dfz)
        nby = -(r01 * dfx + r11 * dfy + r21 * dfz)
        nbz = -(r02 * dfx + r12 * dfy + r22 * dfz)
        tx += dy * nbz - dz * nby
        ty += dz * nbx - dx * nbz
        tz += dx * nby - dy * nbx
    ax = fx * inv_m
    ay = fy * inv_m
    az_ = fz * inv_m - g
    # eq. (5): J W' = M - W x J W
    jwx = j00 * wx + j01 * wy + j02 * wz
    jwy = j10 * wx + j11 * wy + j12 * wz
    jwz = j20 * wx + j21 * wy + j22 * wz
    mx = tx - (wy * jwz - wz * jwy)
    my = ty - (wz * jwx - wx * jwz)
    mz = tz - (wx * jwy - wy * jwx)
    dwx = i00 * mx + i01 * my + i02 * mz
    dwy = i10 * mx + i11 * my + i12 * mz
    dwz = i20 * mx + i21 * my + i22 * mz
    if pend is not None:
        ex = rx / rn
        ey = ry / rn
        ez = rz / rn
        # accelerations without tension: gripper point and payload
        adx = dwy * dz - dwz * dy + (wy * oxdz - wz * oxdy)
        ady = dwz * dx - dwx * dz + (wz * oxdx - wx * oxdz)
        adz = dwx * dy - dwy * dx + (wx * oxdy - wy * oxdx)
        ag0x = ax + r00 * adx + r01 * ady + r02 * adz
        ag0y = ay + r10 * adx + r11 * ady + r12 * adz
        ag0z = az_ + r20 * adx + r21 * ady + r22 * adz
        ap0x = dfx * inv_mp
        ap0y = dfy * inv_mp
        ap0z = dfz * inv_mp - g
        # per unit tension T (pulling the body towards the payload along e)
        ebx = r00 * ex + r10 * ey + r20 * ez
        eby = r01 * ex + r11 * ey + r21 * ez
        ebz = r02 * ex + r12 * ey + r22 * ez
        cx_ = dy * ebz - dz * eby
        cy_ = dz * ebx - dx * ebz
        cz_ = dx * eby - dy * ebx
        a1x = i00 * cx_ + i01 * cy_ + i02 * cz_
        a1y = i10 * cx_ + i11 * cy_ + i12 * cz_
        a1z = i20 * cx_ + i21 * cy_ + i22 * cz_
        bx = a1y * dz - a1z * dy
        by = a1z * dx - a1x * dz
        bz = a1x * dy - a1y * dx
        ag1x = ex * inv_m + r00 * bx + r01 * by + r02 * bz
        ag1y = ey * inv_m + r10 * bx + r11 * by + r12 * bz
        ag1z = ez * inv_m + r20 * bx + r21 * by + r22 * bz
        num = rx * (ap0x - ag0x) + ry * (ap0y - ag0y) + rz * (ap0z - ag0z) + ux * ux + uy * uy + uz * uz
        den = rx * (ex * inv_mp + ag1x) + ry * (ey * inv_mp + ag1y) + rz * (ez * inv_mp + ag1z)
        ten = num / den
        ax += ten * ex * inv_m
        ay += ten * ey * inv_m
        az_ += ten * ez * inv_m
        dwx += ten * a1x
        dwy += ten * a1y
        dwz += ten * a1z
        return (
            vx, vy, vz, ax, ay, az_,
            -0.5 * (qx * wx + qy * wy + qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            dwx, dwy, dwz,
            pvx, pvy, pvz,
            ap0x - ten * ex * inv_mp, ap0y - ten * ey * inv_mp, ap0z - ten * ez * inv_mp,
        )
    return (
        vx, vy, vz, ax, ay, az_,
        -0.5 * (qx * wx + qy * wy + qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        dwx, dwy, dwz,
    )


@register_jitable
def _rk4(s, h, ua, ub, uc, ext, P, pend):
    """One classical Runge-Kutta step; rotor terms ``ua, ub, uc`` at t, t + h/2, t + h.

    Plain Python here (the pendulum payload, a full inertia); compiled inside :func:`_rigid_step`
    (``pend=None``), the same arithmetic in the same order. Returns the new state as a list.
    """
    h2 = 0.5 * h
    k1 = _deriv(s, s, 0.0, ua, ext, P, pend)
    k2 = _deriv(s, k1, h2, ub, ext, P, pend)
    k3 = _deriv(s, k2, h2, ub, ext, P, pend)
    k4 = _deriv(s, k3, h, uc, ext, P, pend)
    h6 = h / 6.0
    x = [0.0] * len(s)
    for i in range(len(s)):
        x[i] = s[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return x


_rotor_terms_compiled = numba.njit(cache=True, nogil=True)(_rotor_terms)
#: :func:`_drag` compiled (tuples in): ~1 us per step against ~3.5 us
_drag_compiled = numba.njit(cache=True, nogil=True)(_drag)


@numba.njit(cache=True, nogil=True)
def _rigid_step(s, h, wa, wb, wc, kfs, Pr, ext, P):
    """One step of the rigid body with a diagonal inertia, compiled: the rotor terms
    (:func:`_rotor_terms`) at t, t + h/2 and t + h, :func:`_rk4` (pendulum off), and the quaternion
    renormalized, as :meth:`Quadrotor._substep` does them in Python for the other cases (same
    arithmetic, same order). Tuples in; returns ``(state, rotor terms at t + h)``, both tuples.
    One crossing into compiled code instead of four calls."""
    ua = _rotor_terms_compiled(wa, kfs, Pr)
    ub = _rotor_terms_compiled(wb, kfs, Pr)
    uc = _rotor_terms_compiled(wc, kfs, Pr)
    x = _rk4(s, h, ua, ub, uc, ext, P, None)
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6] / n, x[7] / n, x[8] / n, x[9] / n, x[10], x[11], x[12]), uc


def _rotmat(qw, qx, qy, qz):
    """R(q) as 9 floats, row-major."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )


def _hermite(p0, v0, p1, v1, h, f):
    """Cubic Hermite interpolation over a step of ``h`` s at fraction ``f``: (position, velocity)."""
    f2 = f * f
    f3 = f2 * f
    p = (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * h * v0 + (3 * f2 - 2 * f3) * p1 + (f3 - f2) * h * v1
    v = ((6 * f2 - 6 * f) * (p0 - p1)) / h + (3 * f2 - 4 * f + 1) * v0 + (3 * f2 - 2 * f) * v1
    return p, v


_NO_EXT = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
# Cheeseman-Bennett at 25 rotor radii: 1 / (1 - 1/100^2) - 1 = 1e-4, neglected beyond.
_GE_CUTOFF_RADII = 25.0


# --------------------------------------------------------------------------------------
# The whole per-step vehicle update, compiled (the common case of Quadrotor.step_wrench / step)
#
# Layout of the flat state array ``Quadrotor._x`` (float64) that the kernel updates in place:
_X_S = 0  # 13: the rigid-body state (CoM), as Quadrotor._s
_X_W = 13  # 4: rotor speeds, rad/s
_X_D = 17  # 6: drag of the previous step (force ENU, torque FLU), and at _X_DH its step, s (0: none)
_X_DH = 23
_X_SOC = 24  # state of charge; then terminal voltage, current, top rotor speed
_X_V = 25
_X_I = 26
_X_WMAX = 27
_X_OCV = 28  # 4: the open-circuit-voltage segment (soc_lo, soc_hi, v0, slope)
_X_S0 = 32  # 13: the state at the step's start, 4 thrust coefficients, 6 external terms: for the
_X_KFS = 45  # contact and grasp checks, which stay in Python
_X_EXT = 49
_X_SIZE = 55
# Layout of the constants ``Quadrotor._k`` (float64), packed by Quadrotor._rebuild:
_K_PR = 0  # 12: _Pr
_K_PD = 12  # 28: _Pd (the two switches as 1.0 / 0.0)
_K_P = 40  # 20: _P
_K_KF = 60
_K_GE_ON = 61
_K_H_MIN = 62
_K_Q4 = 63
_K_HUBS = 64  # 12: hub positions relative to the CoM, FLU
_K_FLOOR = 76
_K_GE_TOP = 77
_K_GE_FAR = 78
_K_DRAG_ON = 79
_K_LAG_ON = 80
_K_TAU = 81
_K_W_MIN = 82
_K_W_MAX = 83
_K_COLS = 84  # 16: the allocator's inverse-mixer columns (thrust, roll, pitch, yaw; 4 rotors each)
_K_HEADROOM = 100
_K_BAT_ON = 101
_K_P_COEF = 102
_K_AVIONICS = 103
_K_R_INT = 104
_K_CELLS = 105
_K_CAP = 106
_K_V_REF = 107
_K_LIPO_SOC = 108  # 9
_K_LIPO_V = 117  # 9
_K_CONTACT_FAR_Z = 126
_K_GRASP_ON = 127  # a grasp target to check: its centre (3) and the reach of the cheap reject
_K_GRASP_C = 128
_K_GRASP_REACH = 131
_K_SIZE = 132
# Layout of the per-step inputs from Python ``Quadrotor._u`` (float64), besides the command and the step:
_U_EXT = 0  # 6: the random disturbance (force ENU, torque FLU) when _U_NOISE is 1
_U_NOISE = 6
_U_KFS = 7  # 4: thrust coefficients computed in Python (platforms in the world), when _U_KFS_GIVEN is 1
_U_KFS_GIVEN = 11
_U_SIZE = 12
# Layout of the inner loop's input (``InnerLoop.kernel_input``): R_d (9, row-major), Omega_d (3, FLU), thrust (N),
# J (9), k_R (3), k_Omega (3)
_L_RD = 0
_L_OD = 9
_L_THRUST = 12
_L_J = 13
_L_KR = 22
_L_KW = 25
_L_SIZE = 28


@numba.njit(cache=True, nogil=True, inline="always")
def _alloc_gain(v1, v2, v3, v4, a1, a2, a3, a4, lo, hi):
    """PX4's desaturation gain: the shift along ``v`` that brings the outputs ``a`` out of
    ``[lo, hi]`` back in, the most negative and the most positive need summed."""
    k_min = 0.0
    k_max = 0.0
    for v, a in ((v1, a1), (v2, a2), (v3, a3), (v4, a4)):
        if abs(v) < 1e-30:
            continue
        if a < lo:
            k = (lo - a) / v
            if k < k_min:  # min(k_min, k)
                k_min = k
            if k > k_max:  # max(k_max, k)
                k_max = k
        if a > hi:
            k = (hi - a) / v
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
    return k_min + k_max


@numba.njit(cache=True, nogil=True, inline="always")
def _alloc_desaturate(a1, a2, a3, a4, v1, v2, v3, v4, lo, hi, reduce_only):
    """Apply the gain along ``v``, then half of a second gain that balances the residual when
    the spread of the outputs exceeds the range (PX4); ``reduce_only``: never a positive gain."""
    k = _alloc_gain(v1, v2, v3, v4, a1, a2, a3, a4, lo, hi)
    if reduce_only and k > 0.0:
        k = 0.0
    a1, a2, a3, a4 = a1 + k * v1, a2 + k * v2, a3 + k * v3, a4 + k * v4
    k = _alloc_gain(v1, v2, v3, v4, a1, a2, a3, a4, lo, hi)
    if reduce_only and k > 0.0:
        k = 0.0
    return a1 + 0.5 * k * v1, a2 + 0.5 * k * v2, a3 + 0.5 * k * v3, a4 + 0.5 * k * v4


@numba.njit(cache=True, nogil=True)
def _allocate_compiled(K, u1, u2, u3, u4, w_max):
    """:class:`Allocator`'s algorithm (its docstring) on the constants of ``K``: rotor speeds for the
    wrench ``u1`` (N), ``u2..u4`` (N m, FLU) within ``[w_min, w_max]``. Fast path when the whole wrench
    is reachable; else mix, desaturate thrust, roll, pitch, add and desaturate yaw (with headroom),
    lower thrust only to remove what remains above the top, clip."""
    c = _K_COLS
    t1, t2, t3, t4 = K[c], K[c + 1], K[c + 2], K[c + 3]
    r1, r2, r3, r4 = K[c + 4], K[c + 5], K[c + 6], K[c + 7]
    p1, p2, p3, p4 = K[c + 8], K[c + 9], K[c + 10], K[c + 11]
    y1, y2, y3, y4 = K[c + 12], K[c + 13], K[c + 14], K[c + 15]
    w_min = K[_K_W_MIN]
    lo = w_min * w_min
    hi = w_max * w_max
    a1 = u1 * t1 + u2 * r1 + u3 * p1 + u4 * y1
    a2 = u1 * t2 + u2 * r2 + u3 * p2 + u4 * y2
    a3 = u1 * t3 + u2 * r3 + u3 * p3 + u4 * y3
    a4 = u1 * t4 + u2 * r4 + u3 * p4 + u4 * y4
    if lo <= a1 <= hi and lo <= a2 <= hi and lo <= a3 <= hi and lo <= a4 <= hi:
        return math.sqrt(a1), math.sqrt(a2), math.sqrt(a3), math.sqrt(a4)
    a1 = u1 * t1 + u2 * r1 + u3 * p1
    a2 = u1 * t2 + u2 * r2 + u3 * p2
    a3 = u1 * t3 + u2 * r3 + u3 * p3
    a4 = u1 * t4 + u2 * r4 + u3 * p4
    a1, a2, a3, a4 = _alloc_desaturate(a1, a2, a3, a4, t1, t2, t3, t4, lo, hi, False)
    a1, a2, a3, a4 = _alloc_desaturate(a1, a2, a3, a4, r1, r2, r3, r4, lo, hi, False)
    a1, a2, a3, a4 = _alloc_desaturate(a1, a2, a3, a4, p1, p2, p3, p4, lo, hi, False)
    a1, a2, a3, a4 = a1 + u4 * y1, a2 + u4 * y2, a3 + u4 * y3, a4 + u4 * y4
    a1, a2, a3, a4 = _alloc_desaturate(a1, a2, a3, a4, y1, y2, y3, y4, lo, hi + (hi - lo) * K[_K_HEADROOM], False)
    a1, a2, a3, a4 = _alloc_desaturate(a1, a2, a3, a4, t1, t2, t3, t4, lo, hi, True)
    return (
        math.sqrt(lo if a1 < lo else (hi if a1 > hi else a1)),
        math.sqrt(lo if a2 < lo else (hi if a2 > hi else a2)),
        math.sqrt(lo if a3 < lo else (hi if a3 > hi else a3)),
        math.sqrt(lo if a4 < lo else (hi if a4 > hi else a4)),
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _se3_moments(X, L):
    """:meth:`sitl_stub.attitude_loop.InnerLoop.wrench_floats`' eq. (59) on the state in ``X`` and the
    demand and gains in ``L`` (the same arithmetic in the same order)."""
    qw, qx, qy, qz = X[6], X[7], X[8], X[9]
    w1, w2, w3 = X[10], X[11], X[12]
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    a00, a01, a02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    a10, a11, a12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    a20, a21, a22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = L[0], L[1], L[2], L[3], L[4], L[5], L[6], L[7], L[8]
    o1, o2, o3 = L[_L_OD], L[_L_OD + 1], L[_L_OD + 2]
    j = _L_J
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = L[j], L[j + 1], L[j + 2], L[j + 3], L[j + 4], L[j + 5], L[j + 6], L[j + 7], L[j + 8]
    kr1, kr2, kr3 = L[_L_KR], L[_L_KR + 1], L[_L_KR + 2]
    kw1, kw2, kw3 = L[_L_KW], L[_L_KW + 1], L[_L_KW + 2]
    e00 = d00 * a00 + d10 * a10 + d20 * a20
    e01 = d00 * a01 + d10 * a11 + d20 * a21
    e02 = d00 * a02 + d10 * a12 + d20 * a22
    e10 = d01 * a00 + d11 * a10 + d21 * a20
    e11 = d01 * a01 + d11 * a11 + d21 * a21
    e12 = d01 * a02 + d11 * a12 + d21 * a22
    e20 = d02 * a00 + d12 * a10 + d22 * a20
    e21 = d02 * a01 + d12 * a11 + d22 * a21
    e22 = d02 * a02 + d12 * a12 + d22 * a22
    er1 = 0.5 * (e21 - e12)
    er2 = 0.5 * (e02 - e20)
    er3 = 0.5 * (e10 - e01)
    v1 = e00 * o1 + e10 * o2 + e20 * o3
    v2 = e01 * o1 + e11 * o2 + e21 * o3
    v3 = e02 * o1 + e12 * o2 + e22 * o3
    ew1, ew2, ew3 = w1 - v1, w2 - v2, w3 - v3
    jw1 = j00 * w1 + j01 * w2 + j02 * w3
    jw2 = j10 * w1 + j11 * w2 + j12 * w3
    jw3 = j20 * w1 + j21 * w2 + j22 * w3
    g1 = w2 * jw3 - w3 * jw2
    g2 = w3 * jw1 - w1 * jw3
    g3 = w1 * jw2 - w2 * jw1
    h1 = w2 * v3 - w3 * v2
    h2 = w3 * v1 - w1 * v3
    h3 = w1 * v2 - w2 * v1
    return (
        -kr1 * er1 - kw1 * ew1 + g1 - (j00 * h1 + j01 * h2 + j02 * h3),
        -kr2 * er2 - kw2 * ew2 + g2 - (j10 * h1 + j11 * h2 + j12 * h3),
        -kr3 * er3 - kw3 * ew3 + g3 - (j20 * h1 + j21 * h2 + j22 * h3),
    )


@numba.njit(cache=True, nogil=True)
def _vehicle_step(X, K, U, L, mode, a, b, c, d, h):
    """One physics step of :meth:`Quadrotor._substep`'s common case on the flat arrays, compiled.

    The case: no pendulum, a diagonal inertia, not landed, not in contact at the start, an array command
    (``mode`` 0: rotor speeds ``a, b, c, d``), a wrench to allocate (1: thrust ``a``, moments ``b, c, d``;
    :meth:`Allocator.allocate_list`) or the se3 attitude law
    of the inner loop (2, eq. 59 on ``L``, :meth:`~sitl_stub.attitude_loop.InnerLoop.wrench_floats`),
    then the rotor clip and lag, the ground effect over a floor (or coefficients given in ``U``), the drag
    and its extrapolation, :func:`_rigid_step` and the battery, the arithmetic of the Python methods in
    their order (bit-identical, ``tests/sitl/test_physics.py``). ``X`` is updated in place.

    Returns 0, or -1 when the rotor command is not finite (nothing changed: the Python path raises),
    else flags for the Python checks that follow: 1 the contact check (the CoM came down to the height
    where a surface may be near), 2 the grasp check (near the target), 4 the grasp's cheap reject held
    (``_inside_capture`` goes False).
    """
    w_max = X[_X_WMAX]
    if mode == 0:
        c1, c2, c3, c4 = a, b, c, d
    else:
        if mode == 2:
            m1, m2, m3 = _se3_moments(X, L)
            u1 = L[_L_THRUST]
        else:
            u1, m1, m2, m3 = a, b, c, d
        c1, c2, c3, c4 = _allocate_compiled(K, u1, m1, m2, m3, w_max)
    if not math.isfinite(c1 + c2 + c3 + c4):
        return -1
    lo = K[_K_W_MIN]
    hi = w_max
    m1 = 0.0 if c1 <= 0.0 else (lo if c1 < lo else (hi if c1 > hi else c1))
    m2 = 0.0 if c2 <= 0.0 else (lo if c2 < lo else (hi if c2 > hi else c2))
    m3 = 0.0 if c3 <= 0.0 else (lo if c3 < lo else (hi if c3 > hi else c3))
    m4 = 0.0 if c4 <= 0.0 else (lo if c4 < lo else (hi if c4 > hi else c4))
    if K[_K_LAG_ON] != 0.0:
        e1 = math.exp(-0.5 * h / K[_K_TAU])
        e2 = e1 * e1
        w1, w2, w3, w4 = X[_X_W], X[_X_W + 1], X[_X_W + 2], X[_X_W + 3]
        wa = (w1, w2, w3, w4)
        wb = (m1 + (w1 - m1) * e1, m2 + (w2 - m2) * e1, m3 + (w3 - m3) * e1, m4 + (w4 - m4) * e1)
        wc = (m1 + (w1 - m1) * e2, m2 + (w2 - m2) * e2, m3 + (w3 - m3) * e2, m4 + (w4 - m4) * e2)
    else:
        wa = wb = wc = (m1, m2, m3, m4)
    s0 = (X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7], X[8], X[9], X[10], X[11], X[12])
    # thrust coefficients (Quadrotor._thrust_coefficients)
    kf = K[_K_KF]
    kfs = (kf, kf, kf, kf)
    if U[_U_KFS_GIVEN] != 0.0:
        kfs = (U[_U_KFS], U[_U_KFS + 1], U[_U_KFS + 2], U[_U_KFS + 3])
    elif K[_K_GE_ON] != 0.0 and not s0[2] - K[_K_GE_TOP] > K[_K_GE_FAR]:
        qw, qx, qy, qz = s0[6], s0[7], s0[8], s0[9]
        h_min = K[_K_H_MIN]
        q4 = K[_K_Q4]
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        floor = K[_K_FLOOR]
        pz = s0[2]
        b = _K_HUBS
        h1 = pz + r20 * K[b] + r21 * K[b + 1] + r22 * K[b + 2] - floor
        h2 = pz + r20 * K[b + 3] + r21 * K[b + 4] + r22 * K[b + 5] - floor
        h3 = pz + r20 * K[b + 6] + r21 * K[b + 7] + r22 * K[b + 8] - floor
        h4 = pz + r20 * K[b + 9] + r21 * K[b + 10] + r22 * K[b + 11] - floor
        a1 = q4 / (h1 if h1 > h_min else h_min)
        a2 = q4 / (h2 if h2 > h_min else h_min)
        a3 = q4 / (h3 if h3 > h_min else h_min)
        a4 = q4 / (h4 if h4 > h_min else h_min)
        kfs = (kf / (1.0 - a1 * a1), kf / (1.0 - a2 * a2), kf / (1.0 - a3 * a3), kf / (1.0 - a4 * a4))
    # external force and torque: disturbance, drag (extrapolated to the step's middle)
    noise = U[_U_NOISE] != 0.0
    ext = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if noise:
        ext = (U[_U_EXT], U[_U_EXT + 1], U[_U_EXT + 2], U[_U_EXT + 3], U[_U_EXT + 4], U[_U_EXT + 5])
    if K[_K_DRAG_ON] != 0.0:
        p = _K_PD
        Pd = (
            K[p], K[p + 1], K[p + 2], K[p + 3], K[p + 4], K[p + 5], K[p + 6], K[p + 7], K[p + 8],
            K[p + 9], K[p + 10], K[p + 11], K[p + 12], K[p + 13], K[p + 14], K[p + 15], K[p + 16],
            K[p + 17], K[p + 18], K[p + 19], K[p + 20], K[p + 21], K[p + 22], K[p + 23], K[p + 24],
            K[p + 25], K[p + 26] != 0.0, K[p + 27] != 0.0,
        )  # fmt: skip
        d0, d1, d2, d3, d4, d5 = _drag_compiled(s0, wa, Pd)
        prev_h = X[_X_DH]
        if prev_h > 0.0:
            c = 0.5 * h / prev_h
            q = _X_D
            e0 = d0 + c * (d0 - X[q])
            e1_ = d1 + c * (d1 - X[q + 1])
            e2_ = d2 + c * (d2 - X[q + 2])
            e3 = d3 + c * (d3 - X[q + 3])
            e4 = d4 + c * (d4 - X[q + 4])
            e5 = d5 + c * (d5 - X[q + 5])
        else:
            e0, e1_, e2_, e3, e4, e5 = d0, d1, d2, d3, d4, d5
        X[_X_D], X[_X_D + 1], X[_X_D + 2], X[_X_D + 3], X[_X_D + 4], X[_X_D + 5] = d0, d1, d2, d3, d4, d5
        X[_X_DH] = h
        if noise:
            ext = (ext[0] + e0, ext[1] + e1_, ext[2] + e2_, ext[3] + e3, ext[4] + e4, ext[5] + e5)
        else:
            ext = (e0, e1_, e2_, e3, e4, e5)
    Pr = (K[0], K[1], K[2], K[3], K[4], K[5], K[6], K[7], K[8], K[9], K[10], K[11])
    p = _K_P
    P = (
        K[p], K[p + 1], K[p + 2], K[p + 3], K[p + 4], K[p + 5], K[p + 6], K[p + 7], K[p + 8], K[p + 9],
        K[p + 10], K[p + 11], K[p + 12], K[p + 13], K[p + 14], K[p + 15], K[p + 16], K[p + 17], K[p + 18], K[p + 19],
    )  # fmt: skip
    s1, _ = _rigid_step(s0, h, wa, wb, wc, kfs, Pr, ext, P)
    for i in range(13):
        X[_X_S0 + i] = s0[i]
        X[i] = s1[i]
    for i in range(4):
        X[_X_W + i] = wc[i]
        X[_X_KFS + i] = kfs[i]
    for i in range(6):
        X[_X_EXT + i] = ext[i]
    flags = 0
    if s1[2] <= K[_K_CONTACT_FAR_Z]:
        flags |= 1
    if K[_K_GRASP_ON] != 0.0:
        # the cheap reject of Quadrotor._check_grasp, taken only where it surely holds (math.dist there is
        # computed more carefully than here): anything closer goes to the Python check
        g = _K_GRASP_C
        step_len = math.sqrt((s1[0] - s0[0]) ** 2 + (s1[1] - s0[1]) ** 2 + (s1[2] - s0[2]) ** 2)
        dist = math.sqrt((s1[0] - K[g]) ** 2 + (s1[1] - K[g + 1]) ** 2 + (s1[2] - K[g + 2]) ** 2)
        if dist > (K[_K_GRASP_REACH] + step_len + 0.1) * (1.0 + 1e-9) + 1e-9:
            flags |= 4
        else:
            flags |= 2
    _battery_compiled(X, K, wc, h)
    return flags


@numba.njit(cache=True, nogil=True, inline="always")
def _battery_compiled(X, K, w, h):
    """:meth:`Quadrotor._update_battery` on ``X`` (the same arithmetic)."""
    if K[_K_BAT_ON] == 0.0:
        X[_X_V] = K[_K_V_REF]
        X[_X_I] = 0.0
        X[_X_WMAX] = K[_K_W_MAX]
        return
    w1, w2, w3, w4 = w
    p = K[_K_P_COEF] * (w1 * w1 * w1 + w2 * w2 * w2 + w3 * w3 * w3 + w4 * w4 * w4) + K[_K_AVIONICS]
    soc = X[_X_SOC]
    o = _X_OCV
    seg_lo, seg_hi, v0, slope = X[o], X[o + 1], X[o + 2], X[o + 3]
    if not seg_lo <= soc <= seg_hi:
        i = -1  # bisect_right(_LIPO_SOC, soc) - 1
        for j in range(9):
            if K[_K_LIPO_SOC + j] <= soc:
                i = j
        i = min(max(i, 0), 9 - 2)
        a, b = K[_K_LIPO_SOC + i], K[_K_LIPO_SOC + i + 1]
        cells = K[_K_CELLS]
        slope = cells * (K[_K_LIPO_V + i + 1] - K[_K_LIPO_V + i]) / (b - a)
        v0 = cells * K[_K_LIPO_V + i] - slope * a
        X[o], X[o + 1], X[o + 2], X[o + 3] = a, b, v0, slope
    v_oc = v0 + slope * soc
    disc = v_oc * v_oc - 4.0 * p * K[_K_R_INT]
    v = 0.5 * (v_oc + math.sqrt(disc)) if disc > 0.0 else 0.5 * v_oc
    cur = p / v
    X[_X_V] = v
    X[_X_I] = cur
    if h > 0.0:
        soc -= cur * h / (3.6 * K[_K_CAP])
        X[_X_SOC] = soc if soc > 0.0 else 0.0
    ratio = v / K[_K_V_REF]
    X[_X_WMAX] = K[_K_W_MAX] * (ratio if ratio < 1.0 else 1.0)


# --------------------------------------------------------------------------------------


def _synced(name: str) -> property:
    """A field that the compiled step (:func:`_vehicle_step`) keeps in ``Quadrotor._x``: read or written
    from Python, it is first brought back from the array (which then stops being authoritative)."""
    key = "_py" + name

    def get(self):
        if self._xa:
            self._to_py()
        return self.__dict__[key]

    def set(self, value):
        if self._xa:
            self._to_py()
        self.__dict__[key] = value

    return property(get, set)


#: the inner loop's input for the kernel's modes without the attitude law
_L_NONE = np.zeros(_L_SIZE)


class Quadrotor:
    """The simulated vehicle: eq. (1)-(5) plus §V aerodynamics, battery, contact and grasp.

    Args:
        vehicle: mass, inertia, rotor geometry, k_f, k_m, limits, motor time constant.
        world: floor, perch surfaces and grasp target.
        options: model switches and coefficients.
        initial_state: where to start; ``None``: at rest on the floor at the origin,
            level, heading east (landed).
    """

    # the fields the compiled step updates in self._x (see _vehicle_step; self._xa: the array is authoritative)
    _s = _synced("_s")
    _w = _synced("_w")
    _drag_prev = _synced("_drag_prev")
    _soc = _synced("_soc")
    _voltage = _synced("_voltage")
    _current = _synced("_current")
    _w_max_eff = _synced("_w_max_eff")
    _ocv_segment = _synced("_ocv_segment")

    def __init__(
        self,
        vehicle: VehicleParams,
        world: World,
        options: PhysicsOptions | None = None,
        initial_state: VehicleState | None = None,
    ) -> None:
        self._xa = False
        self._x = np.zeros(_X_SIZE)
        self._u = np.zeros(_U_SIZE)
        if len(vehicle.rotors) != 4:
            raise ValueError("Quadrotor: the model has exactly 4 rotors")
        self.vehicle = vehicle
        self.world = world
        self.options = options if options is not None else PhysicsOptions()
        hub_z = [float(r.position_flu_m[2]) for r in vehicle.rotors]
        if self.options.rotor_drag and max(hub_z) - min(hub_z) > 1e-9:
            raise ValueError(
                f"Quadrotor: rotor drag needs coplanar rotors (the paper's §II-A); hub heights "
                f"(FLU z) of {vehicle.name!r} are {hub_z} m"
            )
        self.allocator = Allocator(vehicle, self.options.yaw_headroom)
        if initial_state is None:
            initial_state = self.rest_state(0.0, 0.0)
        self.reset(initial_state)

    # ---------------------------------------------------------------- public API

    def rest_state(self, x_m: float, y_m: float, yaw_rad: float = 0.0, t_s: float = 0.0) -> VehicleState:
        """A level state at rest on the surface under ``(x, y)`` (ENU, m)."""
        z = self.world.support_height(x_m, y_m, math.inf) + self.options.contact_offset_m
        return VehicleState(
            t_s,
            np.array([x_m, y_m, z]),
            np.zeros(3),
            np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)]),
            np.zeros(3),
        )

    def reset(self, state: VehicleState) -> None:
        """Start over from ``state`` (body origin, ENU/FLU): payload detached, target back,
        battery at its initial charge, contact records cleared. Rotor speeds start at
        the hover speed if airborne, 0 (stopped) if resting on a surface."""
        o = self.options
        q = np.asarray(state.attitude_q_enu_flu, dtype=float)
        n = float(np.linalg.norm(q))
        if not n > 1e-9:
            raise ValueError("reset: attitude quaternion has zero norm")
        q = q / n
        p = [float(x) for x in state.position_enu_m]
        v = [float(x) for x in state.velocity_enu_m_s]
        if self._xa:
            self._to_py()
        self._t = float(state.t_s)
        self._t_sum = self._t
        self._t_carry = 0.0
        self._s = p + v + [float(x) for x in q] + [float(x) for x in state.omega_flu_rad_s]
        self._pend_state: list[float] | None = None
        self._mass_rigid = self.vehicle.mass_kg
        self._com_flu = (0.0, 0.0, 0.0)
        self._inertia = np.array(self.vehicle.inertia_kg_m2, dtype=float)
        self._payload = False
        self._payload_mass = 0.0
        self._grasp_events: list[GraspEvent] = []
        self._inside_capture = False
        self._touchdowns: list[Touchdown] = []
        self._soc = o.battery_initial_remaining
        self._w_max_eff = self.vehicle.rotor_speed_max_rad_s
        self._lag_cache = (None, 0.0, 0.0)
        self._u_last: tuple = (None, None, None)  # (rotor speeds, kfs, rotor terms) at the last step end
        self._ocv_segment = (1.0, 0.0, 0.0, 0.0)  # empty: recomputed on first use
        self._rng = np.random.default_rng(o.seed)  # a reset replays the same disturbances
        self._noise: np.ndarray | None = None
        self._noise_i = 0
        self._rebuild()
        support = self.world.support(p[0], p[1], p[2] - o.contact_offset_m)
        on_surface = p[2] - o.contact_offset_m <= support.height_m + 1e-9
        self._in_contact = on_surface
        self._landed = on_surface and v[2] <= 1e-12
        if on_surface:
            self._s[2] = support.height_m + o.contact_offset_m
            if self._landed:
                self._settle()
        w0 = 0.0 if self._landed else math.sqrt(self.mass_kg * self.vehicle.gravity_m_s2 / (4.0 * self.vehicle.k_f))
        w0 = min(w0, self.vehicle.rotor_speed_max_rad_s)
        self._w = [w0, w0, w0, w0]
        self._update_battery(self._w, 0.0)

    def step(self, dt_s: float, rotor_speed_cmd_rad_s: RotorCommand) -> None:
        """Advance the simulation by ``dt_s`` seconds.

        Args:
            dt_s: duration, s (> 0); split into steps of at most ``options.max_step_s``.
            rotor_speed_cmd_rad_s: commanded rotor speeds (rad/s, (4,), mixer order)
                held over ``dt_s``, or a function ``cmd(t_s) -> (4,)`` of simulated time.
                A function is sampled at the RK4 stage times t, t + h/2, t + h; with
                motor lag on, its midpoint value drives the (exactly integrated) lag.
                Commands <= 0 stop a rotor; others are clipped to the speed limits.

        Raises:
            ValueError: ``dt_s`` not finite and > 0, or a command that is not 4 finite
                numbers. An array command is refused before anything moves; a function
                is checked at each sub-step, and the state and ``t_s`` stay at the last
                sub-step it was good for.
        """
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"step: dt_s = {dt_s} must be finite and > 0")
        n = max(1, math.ceil(dt_s / self.options.max_step_s - 1e-9))
        h = dt_s / n
        if callable(rotor_speed_cmd_rad_s):
            fn, c = rotor_speed_cmd_rad_s, None
        else:
            cmd = rotor_speed_cmd_rad_s
            fn = None
            if type(cmd) is list and len(cmd) == 4:  # the allocator's own output (step_wrench): no numpy round trip
                c = [float(x) for x in cmd]
            elif type(cmd) is np.ndarray and cmd.ndim == 1:
                c = cmd.tolist()
            else:
                c = np.asarray(cmd, dtype=float).reshape(-1).tolist()
            if len(c) != 4:
                raise ValueError(f"step: expected 4 rotor speeds, got {len(c)}")
            if not math.isfinite(c[0] + c[1] + c[2] + c[3]):
                raise ValueError(f"step: rotor speed command {c} is not finite")
            if n == 1 and self._fast_ok(dt_s) and self._fast_step(dt_s, 0, c[0], c[1], c[2], c[3], _L_NONE):
                self._advance_clock(dt_s)
                return
        try:
            for _ in range(n):
                self._substep(h, fn, c)
        except Exception:
            # A command function failed or gave a bad value at a sub-step: the state stays at the
            # last good sub-step, and so does the clock.
            self._t_sum, self._t_carry = self._t, 0.0
            raise
        self._advance_clock(dt_s)

    def _advance_clock(self, dt_s: float) -> None:
        # Simulated time by compensated (Kahan) summation: no drift over millions of steps.
        # Committed only once the step is taken, so a refused command does not move the clock.
        y = dt_s - self._t_carry
        t_end = self._t_sum + y
        self._t_carry = (t_end - self._t_sum) - y
        self._t_sum = t_end
        self._t = t_end

    def step_wrench(self, dt_s: float, thrust_n: float, moments_flu_n_m) -> None:
        """Allocate thrust u1 (N) and moments [u2, u3, u4] (N m, FLU) to rotor speeds
        with :class:`Allocator` (present battery limit) and :meth:`step`."""
        if self._fast_ok(dt_s):
            m1, m2, m3 = moments_flu_n_m
            if self._fast_step(dt_s, 1, float(thrust_n), float(m1), float(m2), float(m3), _L_NONE):
                self._advance_clock(dt_s)
                return
        self.step(dt_s, self.allocator.allocate_list(thrust_n, moments_flu_n_m, self._w_max_eff))

    def step_attitude(self, dt_s: float, inner_input: np.ndarray) -> bool:
        """:meth:`step_wrench` with the wrench of the se3 attitude law (eq. 59) on the present state, in one
        compiled call (:func:`_vehicle_step`); ``inner_input`` from
        :meth:`sitl_stub.attitude_loop.InnerLoop.kernel_input`. Returns False, having done nothing, when
        the step is not the compiled case (landed, in contact, pendulum, full inertia, sub-steps, or a
        wrench that is not finite): the caller then takes the Python path."""
        if self._fast_ok(dt_s) and self._fast_step(dt_s, 2, 0.0, 0.0, 0.0, 0.0, inner_input):
            self._advance_clock(dt_s)
            return True
        return False

    def _fast_ok(self, dt_s: float) -> bool:
        """Whether a step of ``dt_s`` is the compiled case (one sub-step, see :func:`_vehicle_step`)."""
        if not self._fast_static or self._landed or self._in_contact:
            return False
        if dt_s == self._fast_dt:
            return True
        if dt_s > 0.0 and math.isfinite(dt_s) and math.ceil(dt_s / self.options.max_step_s - 1e-9) <= 1:
            self._fast_dt = dt_s
            return True
        return False

    def _fast_step(self, h: float, mode: int, a: float, b: float, c: float, d: float, inner_input) -> bool:
        """One step of ``h`` s by :func:`_vehicle_step`, then the Python checks it flags; False if the
        command was not finite (nothing changed)."""
        if not self._xa:
            self._to_x()
        U = self._u
        if self._noise_on:
            U[_U_EXT : _U_EXT + 6] = self._ext()
        if self._ge_python:
            U[_U_KFS : _U_KFS + 4] = self._thrust_coefficients(self._x[:13].tolist())
        r = _vehicle_step(self._x, self._k, U, inner_input, mode, a, b, c, d, h)
        if r < 0:
            if self._noise_on:
                self._noise_i -= 1  # the draw is given back (a refused command draws nothing)
            return False
        t0 = self._t
        self._t = t0 + h
        if r:
            x = self._x.tolist()
            s0 = x[_X_S0 : _X_S0 + 13]
            if r & 1:
                kfs = tuple(x[_X_KFS : _X_KFS + 4])
                self._contact(s0, t0, h, kfs, x[_X_W : _X_W + 4], tuple(x[_X_EXT : _X_EXT + 6]))
            if self._grasp_check:
                if r & 3:
                    self._check_grasp(s0)
                else:
                    self._inside_capture = False  # the cheap reject of _check_grasp
        return True

    def _to_x(self) -> None:
        """Pack the Python fields into ``self._x`` (which becomes authoritative)."""
        d = self.__dict__
        X = self._x
        X[0:13] = d["_py_s"]
        X[_X_W : _X_W + 4] = d["_py_w"]
        dp = d["_py_drag_prev"]
        if dp is None:
            X[_X_DH] = 0.0
        else:
            X[_X_DH] = dp[0]
            X[_X_D : _X_D + 6] = dp[1]
        X[_X_SOC] = d["_py_soc"]
        X[_X_V] = d["_py_voltage"]
        X[_X_I] = d["_py_current"]
        X[_X_WMAX] = d["_py_w_max_eff"]
        X[_X_OCV : _X_OCV + 4] = d["_py_ocv_segment"]
        self._xa = True

    def _to_py(self) -> None:
        """Unpack ``self._x`` into the Python fields (which become authoritative)."""
        x = self._x.tolist()
        d = self.__dict__
        d["_py_s"] = x[0:13]
        d["_py_w"] = x[_X_W : _X_W + 4]
        dh = x[_X_DH]
        d["_py_drag_prev"] = (dh, tuple(x[_X_D : _X_D + 6])) if dh > 0.0 else None
        d["_py_soc"] = x[_X_SOC]
        d["_py_voltage"] = x[_X_V]
        d["_py_current"] = x[_X_I]
        d["_py_w_max_eff"] = x[_X_WMAX]
        d["_py_ocv_segment"] = tuple(x[_X_OCV : _X_OCV + 4])
        self._u_last = (None, None, None)
        self._xa = False

    def allocate(self, thrust_n: float, moments_flu_n_m) -> np.ndarray:
        """Rotor speed commands (rad/s, (4,)) for a wrench, within the present speed limits."""
        return self.allocator.allocate(thrust_n, moments_flu_n_m, self._w_max_eff)

    @property
    def state(self) -> VehicleState:
        """The body origin's state (``t_s`` = simulated time), ENU / FLU."""
        x = self.state_floats()
        return VehicleState(self._t, np.array(x[0:3]), np.array(x[3:6]), np.array(x[6:10]), np.array(x[10:13]))

    def state_floats(self) -> tuple[float, ...]:
        """:attr:`state` without the arrays: 13 floats ``(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz)``
        of the body origin (position ENU m, velocity ENU m/s, attitude FLU -> ENU, body rates FLU rad/s),
        for the simulator's per-step path (the four arrays and the dataclass cost ~5 us)."""
        s = self._x[:13].tolist() if self._xa else self.__dict__["_py_s"]
        cx, cy, cz = self._com_flu
        if not (cx or cy or cz):
            return tuple(s)
        px, py, pz, vx, vy, vz = s[0:6]
        r = _rotmat(*s[6:10])
        wx, wy, wz = s[10:13]
        ox, oy, oz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        px -= r[0] * cx + r[1] * cy + r[2] * cz
        py -= r[3] * cx + r[4] * cy + r[5] * cz
        pz -= r[6] * cx + r[7] * cy + r[8] * cz
        vx -= r[0] * ox + r[1] * oy + r[2] * oz
        vy -= r[3] * ox + r[4] * oy + r[5] * oz
        vz -= r[6] * ox + r[7] * oy + r[8] * oz
        return (px, py, pz, vx, vy, vz, *s[6:13])

    @property
    def t_s(self) -> float:
        """Simulated time, s."""
        return self._t

    @property
    def rotor_speed_rad_s(self) -> np.ndarray:
        """Present rotor speeds, rad/s, (4,), mixer order."""
        return self._x[_X_W : _X_W + 4].copy() if self._xa else np.array(self._w)

    @property
    def rotor_speed_max_rad_s(self) -> float:
        """Top rotor speed the battery allows now, rad/s."""
        return float(self._x[_X_WMAX]) if self._xa else self._w_max_eff

    @property
    def landed(self) -> bool:
        """Resting on a surface (rotors cannot lift it)."""
        return self._landed

    @property
    def in_contact(self) -> bool:
        """Touching a surface (landed, or skimming it with thrust >= weight)."""
        return self._in_contact

    @property
    def touchdown(self) -> Touchdown | None:
        """The latest touchdown, or ``None`` if the vehicle has not come down yet."""
        return self._touchdowns[-1] if self._touchdowns else None

    @property
    def touchdowns(self) -> tuple[Touchdown, ...]:
        """Every touchdown since the last reset, oldest first."""
        return tuple(self._touchdowns)

    @property
    def payload_attached(self) -> bool:
        """Whether the gripper holds the target."""
        return self._payload

    @property
    def grasp_events(self) -> tuple[GraspEvent, ...]:
        """Every pass into the target's capture radius since the last reset."""
        return tuple(self._grasp_events)

    @property
    def payload_position_enu_m(self) -> np.ndarray | None:
        """Payload centre, ENU, m, or ``None`` without payload."""
        if not self._payload:
            return None
        if self._pend_state is not None:
            return np.array(self._pend_state[0:3])
        return self._gripper_point()[0]

    @property
    def payload_velocity_enu_m_s(self) -> np.ndarray | None:
        """Payload centre velocity, ENU, m/s, or ``None`` without payload."""
        if not self._payload:
            return None
        if self._pend_state is not None:
            return np.array(self._pend_state[3:6])
        return self._gripper_point()[1]

    @property
    def mass_kg(self) -> float:
        """Current total mass, kg (vehicle plus payload if held)."""
        return self._mass_rigid + (self._payload_mass if self._pend_state is not None else 0.0)

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """Inertia about the current (rigid-body) centre of mass, body FLU axes, kg m^2."""
        return self._inertia.copy()

    @property
    def battery(self) -> BatteryState:
        """Voltage, current and remaining charge."""
        if self._xa:
            x = self._x
            return BatteryState(float(x[_X_V]), float(x[_X_I]), float(x[_X_SOC]))
        return BatteryState(self._voltage, self._current, self._soc)

    # ---------------------------------------------------------------- internals

    def _rebuild(self) -> None:
        """Pack the constants of :func:`_deriv` (after a reset or a change of payload)."""
        veh, o = self.vehicle, self.options
        cx, cy, cz = self._com_flu
        ax = [float(r.position_flu_m[0]) - cx for r in veh.rotors]
        ay = [float(r.position_flu_m[1]) - cy for r in veh.rotors]
        az = float(veh.rotors[0].position_flu_m[2]) - cz  # the rotor plane (coplanar hubs)
        km = [r.yaw_moment_sign * veh.k_m for r in veh.rotors]
        J = self._inertia
        Ji = np.linalg.inv(J)
        self._Pr = (*ax, *ay, *km)
        self._Pd = (
            *ax, *ay, az,
            *[a * a for a in ax], *[b * b for b in ay], *[a * b for a, b in zip(ax, ay)],
            o.rotor_drag_xy_kg_rad, o.rotor_drag_z_kg_rad,
            *o.body_drag_n_s2_m2, bool(o.rotor_drag), bool(o.body_drag),
        )
        self._drag_on = bool(o.rotor_drag or o.body_drag)
        self._noise_on = o.disturbance_force_std_n > 0.0 or o.disturbance_torque_std_n_m > 0.0
        self._j_diagonal = not np.any(J - np.diag(np.diag(J))) and not np.any(Ji - np.diag(np.diag(Ji)))  # _rigid_step
        self._P = (
            1.0 / self._mass_rigid, veh.gravity_m_s2,
            *[float(x) for x in J.reshape(-1)],
            *[float(x) for x in Ji.reshape(-1)],
        )
        self._hubs = [(float(r.position_flu_m[0]) - cx, float(r.position_flu_m[1]) - cy, float(r.position_flu_m[2]) - cz) for r in veh.rotors]
        kf = veh.k_f
        self._kfs_const = (kf, kf, kf, kf)
        self._u_last = (None, None, None)  # rotor terms cached across steps depend on the arms
        self._drag_prev = None  # (step, drag) of the previous step, for the extrapolation
        self._lag_on = bool(o.motor_lag) and veh.motor_time_constant_s > 0.0
        self._p_coef = veh.k_m / o.propulsion_efficiency
        # ground effect: skip when every hub is this far above the highest surface
        reach = max(math.sqrt(x * x + y * y + z * z) for x, y, z in self._hubs)
        self._ge_far = reach + _GE_CUTOFF_RADII * o.rotor_radius_m
        self._ge_top = max([self.world.floor_height_m] + [p.height_m for p in self.world.surfaces])
        # CoM height above which the contact point is over every surface, whatever the attitude (the
        # body origin is within |CoM offset| of the CoM, the contact point contact_offset_m below it)
        com_reach = math.sqrt(cx * cx + cy * cy + cz * cz)
        self._contact_far_z = self._ge_top + o.contact_offset_m + com_reach + 1e-6
        if self._pend_state is not None:
            d = o.gripper_offset_flu_m
            self._pend = (1.0 / self._payload_mass, d[0], d[1], d[2], o.pendulum_damping_n_s_m)
        else:
            self._pend = None
        self._pack_constants()

    def _pack_constants(self) -> None:
        """The constants of the compiled step (:func:`_vehicle_step`) in one array, and when it applies."""
        veh, o, world = self.vehicle, self.options, self.world
        k = np.zeros(_K_SIZE)
        k[_K_PR : _K_PR + 12] = self._Pr
        k[_K_PD : _K_PD + 28] = [float(v) for v in self._Pd]
        k[_K_P : _K_P + 20] = self._P
        k[_K_KF] = veh.k_f
        k[_K_GE_ON] = 1.0 if o.ground_effect and not world.surfaces else 0.0
        self._ge_python = bool(o.ground_effect and world.surfaces)  # coefficients over platforms: Python's
        k[_K_H_MIN] = o.ground_effect_min_height_ratio * o.rotor_radius_m
        k[_K_Q4] = 0.25 * o.rotor_radius_m
        k[_K_HUBS : _K_HUBS + 12] = [c for hub in self._hubs for c in hub]
        k[_K_FLOOR] = world.floor_height_m
        k[_K_GE_TOP] = self._ge_top
        k[_K_GE_FAR] = self._ge_far
        k[_K_DRAG_ON] = float(self._drag_on)
        k[_K_LAG_ON] = float(self._lag_on)
        k[_K_TAU] = veh.motor_time_constant_s
        k[_K_W_MIN] = veh.rotor_speed_min_rad_s
        k[_K_W_MAX] = veh.rotor_speed_max_rad_s
        ak = self.allocator._k
        k[_K_COLS : _K_COLS + 16] = ak[_K_COLS : _K_COLS + 16]
        k[_K_HEADROOM] = ak[_K_HEADROOM]
        k[_K_BAT_ON] = float(o.battery)
        k[_K_P_COEF] = self._p_coef
        k[_K_AVIONICS] = o.avionics_power_w
        k[_K_R_INT] = o.battery_internal_resistance_ohm
        k[_K_CELLS] = o.battery_cells
        k[_K_CAP] = o.battery_capacity_mah
        k[_K_V_REF] = o.battery_reference_voltage_v
        k[_K_LIPO_SOC : _K_LIPO_SOC + 9] = _LIPO_SOC
        k[_K_LIPO_V : _K_LIPO_V + 9] = _LIPO_V
        k[_K_CONTACT_FAR_Z] = self._contact_far_z
        target = world.grasp_target
        self._grasp_check = target is not None and not self._payload
        if self._grasp_check:
            d = o.gripper_offset_flu_m
            k[_K_GRASP_ON] = 1.0
            k[_K_GRASP_C : _K_GRASP_C + 3] = [float(x) for x in target.center_enu_m]
            k[_K_GRASP_REACH] = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) + target.capture_radius_m
        self._k = k
        self._u[_U_NOISE] = 1.0 if self._noise_on else 0.0
        self._u[_U_KFS_GIVEN] = 1.0 if self._ge_python else 0.0
        # the compiled case: rigid body with a diagonal inertia (the pendulum and a full J stay in Python)
        self._fast_static = self._pend is None and bool(self._j_diagonal)
        self._fast_dt = None

    def _settle(self) -> None:
        """Landed: stop, keep the heading, level the attitude."""
        self._drag_prev = None
        s = self._s
        qw, qz = s[6], s[9]
        yaw = math.atan2(2.0 * (qw * qz + s[7] * s[8]), 1.0 - 2.0 * (s[8] * s[8] + qz * qz))
        s[3:6] = [0.0, 0.0, 0.0]
        s[6:10] = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        s[10:13] = [0.0, 0.0, 0.0]
        if self._pend_state is not None:
            self._pend_state[3:6] = [0.0, 0.0, 0.0]

    def _thrust_coefficients(self, s) -> tuple[float, float, float, float]:
        """k_f times the Cheeseman-Bennett ratio for each rotor (held over a step).

        Above ``_GE_CUTOFF_RADII`` rotor radii over every surface the ratio differs
        from 1 by less than 1e-4 and is taken as 1.
        """
        pz = s[2]
        if pz - self._ge_top > self._ge_far:
            return self._kfs_const
        o = self.options
        kf = self.vehicle.k_f
        qw, qx, qy, qz = s[6], s[7], s[8], s[9]
        rr = o.rotor_radius_m
        h_min = o.ground_effect_min_height_ratio * rr
        q4 = 0.25 * rr
        world = self.world
        # third row of R: hub heights need only it over a floor-only world
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if not world.surfaces:
            # the four hubs written out (the loop and its list cost more than the arithmetic)
            floor = world.floor_height_m
            (x1, y1, z1), (x2, y2, z2), (x3, y3, z3), (x4, y4, z4) = self._hubs
            h1 = pz + r20 * x1 + r21 * y1 + r22 * z1 - floor
            h2 = pz + r20 * x2 + r21 * y2 + r22 * z2 - floor
            h3 = pz + r20 * x3 + r21 * y3 + r22 * z3 - floor
            h4 = pz + r20 * x4 + r21 * y4 + r22 * z4 - floor
            a1 = q4 / (h1 if h1 > h_min else h_min)
            a2 = q4 / (h2 if h2 > h_min else h_min)
            a3 = q4 / (h3 if h3 > h_min else h_min)
            a4 = q4 / (h4 if h4 > h_min else h_min)
            return (kf / (1.0 - a1 * a1), kf / (1.0 - a2 * a2), kf / (1.0 - a3 * a3), kf / (1.0 - a4 * a4))
        r = _rotmat(qw, qx, qy, qz)
        px, py = s[0], s[1]
        out = []
        for hx, hy, hz in self._hubs:
            z = pz + r20 * hx + r21 * hy + r22 * hz
            x = px + r[0] * hx + r[1] * hy + r[2] * hz
            y = py + r[3] * hx + r[4] * hy + r[5] * hz
            h = z - world.support_height(x, y, z)
            a = q4 / (h if h > h_min else h_min)
            out.append(kf / (1.0 - a * a))
        return tuple(out)

    def _ext(self) -> tuple[float, ...]:
        """The next random disturbance: force (world, N) and torque (body, N m), drawn in blocks."""
        o = self.options
        if self._noise is None or self._noise_i >= len(self._noise):
            scale = np.array([o.disturbance_force_std_n] * 3 + [o.disturbance_torque_std_n_m] * 3)
            self._noise = self._rng.standard_normal((1024, 6)) * scale
            self._noise_i = 0
        e = self._noise[self._noise_i].tolist()
        self._noise_i += 1
        return tuple(e)

    def _update_battery(self, w, h: float) -> None:
        """Terminal voltage, current and charge after drawing the power of rotor speeds ``w`` for ``h`` s."""
        o = self.options
        if not o.battery:
            self._voltage = o.battery_reference_voltage_v
            self._current = 0.0
            self._w_max_eff = self.vehicle.rotor_speed_max_rad_s
            return
        w1, w2, w3, w4 = w
        p = self._p_coef * (w1 * w1 * w1 + w2 * w2 * w2 + w3 * w3 * w3 + w4 * w4 * w4) + o.avionics_power_w
        soc = self._soc
        seg_lo, seg_hi, v0, slope = self._ocv_segment
        if not seg_lo <= soc <= seg_hi:
            i = bisect.bisect_right(_LIPO_SOC, soc) - 1
            i = min(max(i, 0), len(_LIPO_SOC) - 2)
            a, b = _LIPO_SOC[i], _LIPO_SOC[i + 1]
            slope = o.battery_cells * (_LIPO_V[i + 1] - _LIPO_V[i]) / (b - a)
            v0 = o.battery_cells * _LIPO_V[i] - slope * a
            self._ocv_segment = (a, b, v0, slope)
        v_oc = v0 + slope * soc
        disc = v_oc * v_oc - 4.0 * p * o.battery_internal_resistance_ohm
        v = 0.5 * (v_oc + math.sqrt(disc)) if disc > 0.0 else 0.5 * v_oc  # beyond: max-power point
        cur = p / v
        self._voltage = v
        self._current = cur
        if h > 0.0:
            soc -= cur * h / (3.6 * o.battery_capacity_mah)
            self._soc = soc if soc > 0.0 else 0.0
        ratio = v / o.battery_reference_voltage_v
        self._w_max_eff = self.vehicle.rotor_speed_max_rad_s * (ratio if ratio < 1.0 else 1.0)

    def _gripper_point(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper point position and velocity now, ENU (from the body origin's state)."""
        st = self.state
        r = _rotmat(*st.attitude_q_enu_flu)
        R = np.array(r).reshape(3, 3)
        d = np.array(self.options.gripper_offset_flu_m)
        return st.position_enu_m + R @ d, st.velocity_enu_m_s + R @ np.cross(st.omega_flu_rad_s, d)

    def _rotor_speeds(self, h, fn, c):
        """Rotor speeds at t, t + h/2 and t + h of a step of ``h`` s."""
        lo, hi = self.vehicle.rotor_speed_min_rad_s, self._w_max_eff
        if fn is not None:
            t0 = self._t
            ra, rb, rc = (np.asarray(fn(t), dtype=float).reshape(-1).tolist() for t in (t0, t0 + 0.5 * h, t0 + h))
            if not (len(ra) == len(rb) == len(rc) == 4) or not math.isfinite(sum(ra) + sum(rb) + sum(rc)):
                raise ValueError(f"step: the rotor speed command function gave {ra}, {rb}, {rc} (need 4 finite numbers)")
            ca = [0.0 if x <= 0.0 else (lo if x < lo else (hi if x > hi else x)) for x in ra]
            cb = [0.0 if x <= 0.0 else (lo if x < lo else (hi if x > hi else x)) for x in rb]
            cc = [0.0 if x <= 0.0 else (lo if x < lo else (hi if x > hi else x)) for x in rc]
        else:
            c1, c2, c3, c4 = c  # written out: a comprehension is a function call in CPython 3.11
            ca = cb = cc = [
                0.0 if c1 <= 0.0 else (lo if c1 < lo else (hi if c1 > hi else c1)),
                0.0 if c2 <= 0.0 else (lo if c2 < lo else (hi if c2 > hi else c2)),
                0.0 if c3 <= 0.0 else (lo if c3 < lo else (hi if c3 > hi else c3)),
                0.0 if c4 <= 0.0 else (lo if c4 < lo else (hi if c4 > hi else c4)),
            ]
        if not self._lag_on:
            return ca, cb, cc
        hc, e1, e2 = self._lag_cache
        if hc != h:
            e1 = math.exp(-0.5 * h / self.vehicle.motor_time_constant_s)
            e2 = e1 * e1
            self._lag_cache = (h, e1, e2)
        # exact solution of w' = (m - w) / tau with the (midpoint) command m held
        w1, w2, w3, w4 = self._w
        m1, m2, m3, m4 = cb
        wb = [m1 + (w1 - m1) * e1, m2 + (w2 - m2) * e1, m3 + (w3 - m3) * e1, m4 + (w4 - m4) * e1]
        wc = [m1 + (w1 - m1) * e2, m2 + (w2 - m2) * e2, m3 + (w3 - m3) * e2, m4 + (w4 - m4) * e2]
        return self._w, wb, wc

    def _substep(self, h: float, fn, c) -> None:
        o = self.options
        wa, wb, wc = self._rotor_speeds(h, fn, c)
        s0 = self._s
        kfs = self._thrust_coefficients(s0) if o.ground_effect else self._kfs_const
        ext = self._ext() if self._noise_on else _NO_EXT
        if self._drag_on:
            d = _drag_compiled(tuple(s0), tuple(wa), self._Pd)
            prev = self._drag_prev
            self._drag_prev = (h, d)
            if prev is not None:
                # Adams-Bashforth: extrapolate the drag to the middle of the step (2nd order).
                c = 0.5 * h / prev[0]
                d0, d1, d2, d3, d4, d5 = d
                p0, p1, p2, p3, p4, p5 = prev[1]
                d = (d0 + c * (d0 - p0), d1 + c * (d1 - p1), d2 + c * (d2 - p2),
                     d3 + c * (d3 - p3), d4 + c * (d4 - p4), d5 + c * (d5 - p5))  # fmt: skip
            if ext is _NO_EXT:
                ext = d  # no disturbance to add (0 + d is d)
            else:
                ext = (ext[0] + d[0], ext[1] + d[1], ext[2] + d[2], ext[3] + d[3], ext[4] + d[4], ext[5] + d[5])
        g = self.vehicle.gravity_m_s2
        if self._landed:
            r22 = 1.0 - 2.0 * (s0[7] * s0[7] + s0[8] * s0[8])
            lift = (kfs[0] * wc[0] ** 2 + kfs[1] * wc[1] ** 2 + kfs[2] * wc[2] ** 2 + kfs[3] * wc[3] ** 2) * r22
            if lift + ext[2] <= self.mass_kg * g:
                self._w = list(wc)
                self._update_battery(wc, h)
                self._t += h
                return
            self._landed = False
        pend = self._pend
        P = self._P
        Pr = self._Pr
        if pend is None and self._j_diagonal:  # the common case, compiled in one call
            s1, uc = _rigid_step(tuple(s0), h, tuple(wa), tuple(wb), tuple(wc), kfs, Pr, ext, P)
            s1 = list(s1)
        else:
            ub = _rotor_terms(wb, kfs, Pr)
            if wa is wb:
                ua = ub
            elif wa is self._u_last[0] and kfs is self._u_last[1]:
                ua = self._u_last[2]  # the end of the previous step
            else:
                ua = _rotor_terms(wa, kfs, Pr)
            uc = ub if wc is wb else _rotor_terms(wc, kfs, Pr)
            if pend is not None:
                s1 = _rk4(s0 + self._pend_state, h, ua, ub, uc, ext, P, pend)
                self._pend_state = s1[13:19]
                s1 = s1[:13]
            else:
                s1 = _rk4(s0, h, ua, ub, uc, ext, P, None)
            n = math.sqrt(s1[6] * s1[6] + s1[7] * s1[7] + s1[8] * s1[8] + s1[9] * s1[9])
            s1[6] /= n
            s1[7] /= n
            s1[8] /= n
            s1[9] /= n
        self._s = s1
        if pend is not None:
            self._project_pendulum()
        self._w = wc
        self._u_last = (wc, kfs, uc)
        t0 = self._t
        self._t = t0 + h
        if self._in_contact or s1[2] <= self._contact_far_z:  # else _contact would return at once
            self._contact(s0, t0, h, kfs, wc, ext)
        if self.world.grasp_target is not None and not self._payload:
            self._check_grasp(s0)
        self._update_battery(wc, h)

    def _origin_z(self, s) -> float:
        cx, cy, cz = self._com_flu
        if not (cx or cy or cz):
            return s[2]
        r = _rotmat(s[6], s[7], s[8], s[9])
        return s[2] - (r[6] * cx + r[7] * cy + r[8] * cz)

    def _contact(self, s0, t0, h, kfs, wc, ext) -> None:
        off = self.options.contact_offset_m
        s1 = self._s
        if self._com_flu == (0.0, 0.0, 0.0):
            z0 = s0[2] - off
            z1 = s1[2] - off
        else:
            z0 = self._origin_z(s0) - off
            z1 = self._origin_z(s1) - off
        if not self._in_contact and (z1 > self._ge_top or (z1 >= z0 and z1 >= self.world.floor_height_m)):
            return  # above every surface, or not descending: nothing to touch
        hit = self.world.first_crossing(s0[0], s0[1], z0, s1[0], s1[1], z1)
        if hit is None:
            if z1 > z0 or z1 > self.world.support_height(s1[0], s1[1], z1) + 1e-9:
                self._in_contact = False
            return
        f, sup = hit
        # Refine the crossing on the cubic Hermite interpolant of the step (positions and
        # velocities at both ends; exact for constant acceleration), by bisection.
        target_z = sup.height_m + (s1[2] - z1)
        if f > 0.0 and z0 > sup.height_m:
            lo_f, hi_f = 0.0, 1.0
            for _ in range(48):
                mid = 0.5 * (lo_f + hi_f)
                if _hermite(s0[2], s0[5], s1[2], s1[5], h, mid)[0] > target_z:
                    lo_f = mid
                else:
                    hi_f = mid
            f = 0.5 * (lo_f + hi_f)
        ptd = [_hermite(s0[j], s0[3 + j], s1[j], s1[3 + j], h, f) for j in range(3)]
        vtd = [pv[1] for pv in ptd]
        s1[2] += sup.height_m - z1  # clamp the contact point to the surface
        if s1[5] < 0.0:
            s1[5] = 0.0
        if not self._in_contact and vtd[2] < 0.0:
            pos_o = self.state.position_enu_m
            self._touchdowns.append(
                Touchdown(
                    t0 + f * h,
                    np.array([ptd[0][0] - (s1[0] - pos_o[0]), ptd[1][0] - (s1[1] - pos_o[1]), sup.height_m + off]),
                    np.array(vtd),
                    sup.name,
                )
            )
        self._in_contact = True
        r1 = _rotmat(s1[6], s1[7], s1[8], s1[9])
        lift = (kfs[0] * wc[0] ** 2 + kfs[1] * wc[1] ** 2 + kfs[2] * wc[2] ** 2 + kfs[3] * wc[3] ** 2) * r1[8]
        if lift + ext[2] <= self.mass_kg * self.vehicle.gravity_m_s2:
            self._landed = True
            # Stick where it touched (static friction), then settle level.
            s1[0] = ptd[0][0]
            s1[1] = ptd[1][0]
            self._settle()
            self._s[2] = sup.height_m + off + (self._s[2] - self._origin_z(self._s))
            if self._pend_state is not None:
                self._project_pendulum()

    def _project_pendulum(self) -> None:
        """Put the payload back on its link (|r| = L, no radial relative velocity)."""
        st = self._s
        ps = self._pend_state
        r = _rotmat(st[6], st[7], st[8], st[9])
        dx, dy, dz = self.options.gripper_offset_flu_m
        wx, wy, wz = st[10:13]
        gx = st[0] + r[0] * dx + r[1] * dy + r[2] * dz
        gy = st[1] + r[3] * dx + r[4] * dy + r[5] * dz
        gz = st[2] + r[6] * dx + r[7] * dy + r[8] * dz
        ox, oy, oz = wy * dz - wz * dy, wz * dx - wx * dz, wx * dy - wy * dx
        vgx = st[3] + r[0] * ox + r[1] * oy + r[2] * oz
        vgy = st[4] + r[3] * ox + r[4] * oy + r[5] * oz
        vgz = st[5] + r[6] * ox + r[7] * oy + r[8] * oz
        rx, ry, rz = ps[0] - gx, ps[1] - gy, ps[2] - gz
        n = math.sqrt(rx * rx + ry * ry + rz * rz)
        ex, ey, ez = rx / n, ry / n, rz / n
        L = self.world.grasp_target.pendulum_length_m  # type: ignore[union-attr]
        ux, uy, uz = ps[3] - vgx, ps[4] - vgy, ps[5] - vgz
        ur = ux * ex + uy * ey + uz * ez
        self._pend_state = [
            gx + L * ex, gy + L * ey, gz + L * ez,
            ps[3] - ur * ex, ps[4] - ur * ey, ps[5] - ur * ez,
        ]

    def _check_grasp(self, s0) -> None:
        target = self.world.grasp_target
        assert target is not None
        d = self.options.gripper_offset_flu_m
        c = target.center_enu_m
        s1 = self._s
        # Cheap reject: far from the target.
        reach = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) + target.capture_radius_m
        step_len = math.dist(s0[0:3], s1[0:3])
        if math.dist(s1[0:3], (float(c[0]), float(c[1]), float(c[2]))) > reach + step_len + 0.1:
            self._inside_capture = False
            return
        g0 = self._gripper_from(s0)
        g1 = self._gripper_from(s1)
        seg = g1 - g0
        l2 = float(seg @ seg)
        f = 0.0 if l2 < 1e-18 else min(1.0, max(0.0, float((c - g0) @ seg) / l2))
        dist = float(np.linalg.norm(g0 + f * seg - c))
        if dist > target.capture_radius_m:
            self._inside_capture = False
            return
        if self._inside_capture:
            return
        self._inside_capture = True
        _, vg = self._gripper_point()
        ok, speed, angle, reason = target.approach_ok(vg)
        self._grasp_events.append(GraspEvent(self._t, ok, speed, angle, reason))
        if ok:
            self._attach(target)

    def _gripper_from(self, s) -> np.ndarray:
        cx, cy, cz = self._com_flu
        d = self.options.gripper_offset_flu_m
        r = _rotmat(s[6], s[7], s[8], s[9])
        R = np.array(r).reshape(3, 3)
        return np.array(s[0:3]) + R @ (np.array(d) - np.array([cx, cy, cz]))

    def _attach(self, target) -> None:
        """Close the gripper: inelastic pick-up of the payload (linear momentum conserved)."""
        st = self.state
        m = self._mass_rigid
        mp = float(target.mass_kg)
        self._payload = True
        self._payload_mass = mp
        R = np.array(_rotmat(*st.attitude_q_enu_flu)).reshape(3, 3)
        d = np.array(self.options.gripper_offset_flu_m)
        v_new = st.velocity_enu_m_s * (m / (m + mp))
        if self.options.pendulum:
            # Hang it below the gripper point. The pivot passes an impulse along the link
            # (vertical) only: the vertical momentum is shared, the payload, at rest on its
            # rod, keeps no horizontal velocity, so it starts to swing.
            g = st.position_enu_m + R @ d
            L = target.pendulum_length_m
            vz = float(st.velocity_enu_m_s[2]) * m / (m + mp)
            self._pend_state = [float(g[0]), float(g[1]), float(g[2] - L), 0.0, 0.0, vz]
            self._s[5] = vz
        else:
            # Rigid: payload (a solid sphere) at the gripper point; new CoM and inertia.
            M = m + mp
            c = mp * d / M
            e3 = np.eye(3)
            j_sphere = 0.4 * mp * target.sphere_radius_m**2 * e3
            rv = -c  # vehicle CoM (the origin) relative to the new CoM
            rp = d - c
            J = (
                self._inertia
                + m * (float(rv @ rv) * e3 - np.outer(rv, rv))
                + j_sphere
                + mp * (float(rp @ rp) * e3 - np.outer(rp, rp))
            )
            self._mass_rigid = M
            self._com_flu = (float(c[0]), float(c[1]), float(c[2]))
            self._inertia = J
            p_com = st.position_enu_m + R @ c
            v_com = v_new  # momentum of vehicle + resting payload over the new mass
            self._s[0:3] = [float(x) for x in p_com]
            self._s[3:6] = [float(x) for x in v_com]
        self._rebuild()
