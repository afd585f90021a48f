"""Perch and grasp mission builders (paper §VI, §VII, §VIII-B).

Both start from the vehicle's current flat state (position, velocity,
acceleration and jerk, from the estimator or the active trajectory) so that a
maneuver can be commanded in flight, as in the paper's experiments (§VIII-C,
§VIII-D). They return a spec (the dict format of :mod:`.spec`), so the same
mission can be planned with any method, written to a file, or inspected;
:func:`plan_mission` plans it and makes sure the vehicle can fly it.

* **Perch** (§VI): from the current state to a perch point, arriving with a small
  downward velocity (non-zero final boundary conditions) and an optional final
  acceleration (default zero: level at contact), final jerk zero. The descent
  must keep ``u1 >= eps > 0``: with limits.thrust the OSQP method imposes it, and
  for every method the result is checked and, if needed, slowed down.
* **Grasp** (§VII, §VIII-B): current state -> pickup point with a given pickup
  velocity (the paper: a slight velocity along +a1 improved grasp success) and
  zero acceleration and jerk there so the vehicle is level while grasping ->
  a final point at rest, solved as one two-segment problem.

Pure math, no I/O.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from offboard.config import VehicleParams
from offboard.planner.spec import PlanError, parse_spec
from offboard.planner.trajectory import Trajectory
from offboard.types import FlatOutput

__all__ = ["perch", "grasp", "plan_mission"]


def _start_waypoint(start: FlatOutput, t_s: float) -> dict[str, Any]:
    w = {
        "t": t_s,
        "position": np.asarray(start.position_m, float).tolist(),
        "velocity": np.asarray(start.velocity_m_s, float).tolist(),
        "acceleration": np.asarray(start.acceleration_m_s2, float).tolist(),
        "jerk": np.asarray(start.jerk_m_s3, float).tolist(),
        "yaw": float(start.yaw_rad),
        "yaw_rate": float(start.yaw_rate_rad_s),
    }
    return w


def perch(
    start: FlatOutput,
    perch_point_m: np.ndarray,
    *,
    duration_s: float,
    descent_speed_m_s: float = 0.3,
    final_acceleration_m_s2: np.ndarray | None = None,
    yaw_rad: float | None = None,
    vehicle: str = "hummingbird",
    order: int = 11,
) -> dict[str, Any]:
    """Spec of a perching maneuver (§VI).

    Args:
        start: current flat state (ENU; its ``t_s`` is the start time).
        perch_point_m: where the vehicle touches the surface, ENU, m.
        duration_s: planned duration, s (:func:`plan_mission` lengthens it if the
            vehicle cannot fly it).
        descent_speed_m_s: downward speed at contact, m/s (>= 0): final velocity
            ``(0, 0, -descent_speed_m_s)``.
        final_acceleration_m_s2: acceleration at contact, ENU, m/s^2 (default 0).
        yaw_rad: heading at contact (default: keep the start heading).
        vehicle: vehicle config for the thrust limits.
        order: polynomial order for the QP methods.
    """
    if not duration_s > 0:
        raise PlanError(f"duration_s: must be > 0, got {duration_s}")
    if not descent_speed_m_s >= 0:
        raise PlanError(f"descent_speed_m_s: must be >= 0, got {descent_speed_m_s}")
    t0 = float(start.t_s)
    end = {
        "t": t0 + duration_s,
        "position": np.asarray(perch_point_m, float).tolist(),
        "velocity": [0.0, 0.0, -float(descent_speed_m_s)],
        "acceleration": np.zeros(3).tolist() if final_acceleration_m_s2 is None else np.asarray(final_acceleration_m_s2, float).tolist(),
        "jerk": [0.0, 0.0, 0.0],
        "yaw": float(start.yaw_rad if yaw_rad is None else yaw_rad),
        "yaw_rate": 0.0,
    }
    return {
        "name": "perch",
        "waypoints": [_start_waypoint(start, t0), end],
        "order": order,
        "vehicle": vehicle,
        "limits": {"thrust": True},
    }


def grasp(
    start: FlatOutput,
    pickup_point_m: np.ndarray,
    final_point_m: np.ndarray,
    *,
    pickup_time_s: float,
    final_time_s: float,
    pickup_velocity_m_s: np.ndarray | None = None,
    pickup_speed_m_s: float = 0.5,
    yaw_rad: float | None = None,
    vehicle: str = "hummingbird",
    order: int = 11,
) -> dict[str, Any]:
    """Spec of a grasping maneuver (§VII, §VIII-B): start -> pickup -> final, one problem.

    Args:
        start: current flat state (its ``t_s`` is the start time).
        pickup_point_m: where the gripper meets the target, ENU, m.
        final_point_m: where the vehicle comes to rest afterwards, ENU, m.
        pickup_time_s, final_time_s: durations from the start to the pickup and
            from the pickup to the final point, s.
        pickup_velocity_m_s: velocity at pickup, ENU, m/s. Default: ``pickup_speed_m_s``
            along the horizontal direction from start to final point (the paper's
            approach angle, §VIII-B), i.e. along +a1 for the paper's grasp.
        yaw_rad: heading at pickup and after (default: keep the start heading).
    """
    if not (pickup_time_s > 0 and final_time_s > 0):
        raise PlanError(f"pickup_time_s, final_time_s: must be > 0, got {pickup_time_s}, {final_time_s}")
    p0 = np.asarray(start.position_m, float)
    pf = np.asarray(final_point_m, float)
    if pickup_velocity_m_s is None:
        d = (pf - p0) * np.array([1.0, 1.0, 0.0])
        n = float(np.linalg.norm(d))
        direction = d / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
        pickup_velocity_m_s = pickup_speed_m_s * direction
    yaw = float(start.yaw_rad if yaw_rad is None else yaw_rad)
    t0 = float(start.t_s)
    pickup = {
        "t": t0 + pickup_time_s,
        "position": np.asarray(pickup_point_m, float).tolist(),
        "velocity": np.asarray(pickup_velocity_m_s, float).tolist(),
        "acceleration": [0.0, 0.0, 0.0],
        "jerk": [0.0, 0.0, 0.0],
        "yaw": yaw,
    }
    final = {
        "t": t0 + pickup_time_s + final_time_s,
        "position": pf.tolist(),
        "velocity": [0.0, 0.0, 0.0],
        "acceleration": [0.0, 0.0, 0.0],
        "jerk": [0.0, 0.0, 0.0],
        "yaw": yaw,
        "yaw_rate": 0.0,
    }
    return {
        "name": "grasp",
        "waypoints": [_start_waypoint(start, t0), pickup, final],
        "order": order,
        "vehicle": vehicle,
        "limits": {"thrust": True},
    }


def plan_mission(spec: dict[str, Any], method: str = "euler-lagrange", vehicle: VehicleParams | None = None) -> Trajectory:
    """Plan a mission spec and make sure the vehicle can fly it.

    The trajectory is planned at the spec's times with ``method``; if it breaks a
    vehicle limit (thrust below eps or above max, tilt, body rate, rotor speed) all
    segment times are stretched by one factor to the shortest duration that the
    vehicle can fly (:func:`.timing.shortest_feasible_duration`).
    """
    from offboard.planner.osqp_qp import vehicle_of
    from offboard.planner.timing import shortest_feasible_duration

    problem = parse_spec(spec)
    vehicle = vehicle or vehicle_of(problem)
    # Never faster than the spec asks (min_scale 1): only slow down to make it flyable.
    # The OSQP method imposes the thrust bounds itself; the search also checks tilt,
    # body rates and rotor speeds, which are not linear in the flat outputs.
    return shortest_feasible_duration(problem, vehicle, method, min_scale=1.0).trajectory
