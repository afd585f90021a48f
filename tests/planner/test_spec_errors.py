"""Bad specs: every one is refused with a PlanError whose message starts with the field.

The format is ``<field>: <what is wrong>`` (module docstring of
:mod:`offboard.planner.spec`: ``waypoints[1].velocity: expected 3 numbers, got 2``),
so each case below gives the field the message must start with and a fragment of
the explanation. Each case starts from a valid grasp spec and breaks one thing.
"""

from __future__ import annotations

import copy
import math
import re

import pytest

from offboard.planner import METHODS, PlanError, plan

ZERO = (0.0, 0.0, 0.0)


def _zero() -> list:
    return list(ZERO)  # a fresh list per field, so an edit breaks exactly one field


def grasp_spec() -> dict:
    """Valid: rest -> pickup at t = 2 s with v = (0.5, 0, 0), a = 0 -> rest at t = 4 s."""
    return {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.5], "velocity": _zero(), "acceleration": _zero(), "jerk": _zero(), "yaw": 0.0},
            {"t": 2.0, "position": [1.5, 0.0, 0.5], "velocity": [0.5, 0.0, 0.0], "acceleration": _zero()},
            {"t": 4.0, "position": [3.0, 0.0, 1.5], "velocity": _zero(), "acceleration": _zero(), "jerk": _zero()},
        ],
        "order": 11,
    }


def broken(edit) -> dict:
    spec = copy.deepcopy(grasp_spec())
    edit(spec)
    return spec


def _set(path, value):
    """An edit setting spec[path[0]][path[1]]... = value (creating nothing else)."""

    def edit(spec):
        node = spec
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return edit


def _delete(path):
    def edit(spec):
        node = spec
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return edit


def _only_positions(spec):
    for w in spec["waypoints"]:
        for key in ("velocity", "acceleration", "jerk"):
            w.pop(key, None)


# (id, edit, method, field the message starts with, fragment of the explanation)
CASES = [
    # times
    ("t-equal", _set(["waypoints", 2, "t"], 2.0), "qp", "waypoints[2].t", "increase"),
    ("t-decreasing", _set(["waypoints", 1, "t"], 5.0), "qp", "waypoints[2].t", "increase"),
    ("t-nan", _set(["waypoints", 1, "t"], math.nan), "qp", "waypoints[1].t", "finite"),
    ("t-inf", _set(["waypoints", 2, "t"], math.inf), "qp", "waypoints[2].t", "finite"),
    ("t-string", _set(["waypoints", 1, "t"], "2"), "qp", "waypoints[1].t", "finite number"),
    ("t-missing-first", _delete(["waypoints", 0, "t"]), "qp", "waypoints[0].t", "first waypoint"),
    ("t-missing-middle", _delete(["waypoints", 1, "t"]), "qp", "waypoints[2].t", "first one only"),
    # not finite
    ("position-nan", _set(["waypoints", 1, "position", 1], math.nan), "qp", "waypoints[1].position[1]", "finite"),
    ("velocity-inf", _set(["waypoints", 0, "velocity", 2], -math.inf), "qp", "waypoints[0].velocity[2]", "finite"),
    ("jerk-nan", _set(["waypoints", 2, "jerk", 0], math.nan), "euler-lagrange", "waypoints[2].jerk[0]", "finite"),
    ("yaw-nan", _set(["waypoints", 1, "yaw"], math.nan), "qp", "waypoints[1].yaw", "finite"),
    ("yaw-rate-inf", _set(["waypoints", 0, "yaw_rate"], math.inf), "qp", "waypoints[0].yaw_rate", "finite"),
    ("position-bool", _set(["waypoints", 1, "position", 2], True), "qp", "waypoints[1].position[2]", "finite number"),
    ("position-string-item", _set(["waypoints", 1, "position", 0], "1.5"), "qp", "waypoints[1].position[0]", "finite number"),
    # wrong vector length / type
    ("velocity-2", _set(["waypoints", 1, "velocity"], [0.5, 0.0]), "qp", "waypoints[1].velocity", "3 numbers, got 2"),
    ("acceleration-4", _set(["waypoints", 1, "acceleration"], [0.0] * 4), "qp", "waypoints[1].acceleration", "3 numbers, got 4"),
    ("position-1", _set(["waypoints", 2, "position"], [3.0]), "qp", "waypoints[2].position", "3 numbers, got 1"),
    ("jerk-scalar", _set(["waypoints", 0, "jerk"], 0.0), "qp", "waypoints[0].jerk", "3 numbers"),
    ("snap-string", _set(["waypoints", 1, "snap"], "zero"), "qp", "waypoints[1].snap", "3 numbers"),
    ("position-missing", _delete(["waypoints", 1, "position"]), "qp", "waypoints[1].position", "required"),
    # unknown keys
    ("unknown-top", _set(["velocity_limit"], 2.0), "qp", "velocity_limit", "unknown key"),
    ("unknown-waypoint", _set(["waypoints", 1, "vel"], _zero()), "qp", "waypoints[1].vel", "unknown key"),
    ("unknown-limit", _set(["limits"], {"velocity": 2.0}), "osqp", "limits.velocity", "unknown key"),
    ("unknown-time-allocation", _set(["time_allocation"], {"wieght": 5.0}), "qp", "time_allocation.wieght", "unknown key"),
    # structure
    ("spec-list", None, "qp", "spec", "table"),
    ("waypoints-missing", _delete(["waypoints"]), "qp", "waypoints", "at least 2"),
    ("waypoints-one", lambda s: s.update(waypoints=s["waypoints"][:1]), "qp", "waypoints", "at least 2"),
    ("waypoint-not-table", _set(["waypoints", 1], [1.5, 0.0, 0.5]), "qp", "waypoints[1]", "table"),
    ("limits-not-table", _set(["limits"], [2.0]), "osqp", "limits", "table"),
    ("time-allocation-not-table", _set(["time_allocation"], 3.0), "qp", "time_allocation", "table"),
    # numbers out of range
    ("order-6", _set(["order"], 6), "qp", "order", "[7, 21]"),
    ("order-float", _set(["order"], 11.0), "qp", "order", "integer"),
    ("yaw-order-2", _set(["yaw_order"], 2), "qp", "yaw_order", "integer"),
    ("velocity-bound-negative", _set(["limits"], {"velocity_m_s": -1.0}), "osqp", "limits.velocity_m_s", "> 0"),
    ("acceleration-bound-zero", _set(["limits"], {"acceleration_m_s2": [1.0, 0.0, 1.0]}), "osqp", "limits.acceleration_m_s2", "> 0"),
    ("velocity-bound-2", _set(["limits"], {"velocity_m_s": [1.0, 1.0]}), "osqp", "limits.velocity_m_s", "3 numbers"),
    ("box-inverted", _set(["limits"], {"position_min_m": [0, 0, 0], "position_max_m": [5, 0, 5]}), "osqp", "limits.position_min_m", "below"),
    ("thrust-not-bool", _set(["limits"], {"thrust": "yes"}), "osqp", "limits.thrust", "true or false"),
    ("samples-1", _set(["limits"], {"velocity_m_s": 5.0, "samples_per_segment": 1}), "osqp", "limits.samples_per_segment", "[2, 200]"),
    ("weight-negative", _set(["time_allocation"], {"weight": -1.0}), "qp", "time_allocation.weight", "> 0"),
    ("min-segment-zero", _set(["time_allocation"], {"min_segment_s": 0.0}), "qp", "time_allocation.min_segment_s", "> 0"),
    ("vehicle-number", _set(["vehicle"], 3), "qp", "vehicle", "config name"),
    # snap pins
    ("snap-order-7", lambda s: s.update(order=7) or s["waypoints"][1].update(snap=_zero()), "qp", "waypoints[1].snap", "order >= 9"),
    ("snap-order-8-osqp", lambda s: s.update(order=8, limits={"velocity_m_s": 9.0}) or s["waypoints"][1].update(snap=_zero()), "osqp", "waypoints[1].snap", "order >= 9"),
    ("snap-euler-lagrange", lambda s: s["waypoints"][1].update(snap=_zero()), "euler-lagrange", "waypoints", "qp or osqp"),
    # method
    ("method-unknown", None, "lqr", "method", "euler-lagrange, qp, osqp"),
    ("method-case", None, "QP", "method", "not one of"),
]


def _spec_for(case_id: str, edit):
    if case_id == "spec-list":
        return [grasp_spec()]
    if edit is None:
        return grasp_spec()
    return broken(edit)


@pytest.mark.parametrize("case_id,edit,method,field,fragment", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_a_plan_error_naming_the_field(case_id, edit, method, field, fragment):
    """GIVEN a valid grasp spec with one thing broken
    WHEN it is planned
    THEN PlanError is raised, its message starts with '<field>:' and explains the problem.
    """
    spec = _spec_for(case_id, edit)
    with pytest.raises(PlanError) as info:
        plan(spec, method)
    message = str(info.value)
    assert message.startswith(field + ":"), message
    assert fragment in message, message


def test_the_unbroken_spec_plans_with_every_method():
    """GIVEN the valid grasp spec every case above starts from
    WHEN it is planned by each method (OSQP with a loose velocity bound)
    THEN no error: the failures above come from the one broken thing.
    """
    for method in METHODS:
        spec = grasp_spec()
        if method == "osqp":
            spec["limits"] = {"velocity_m_s": 9.0}
        plan(spec, method)


@pytest.mark.parametrize("method", METHODS)
def test_positions_only_on_two_waypoints_is_not_well_posed(method):
    """GIVEN two waypoints with position only (a cubic through them costs zero snap)
    WHEN planned by any method
    THEN PlanError says position is not well-posed, lists the two given conditions and asks
    for at least 4.
    """
    spec = {"waypoints": [{"t": 0.0, "position": _zero()}, {"t": 2.0, "position": [1.0, 0.0, 0.0]}]}
    if method == "osqp":
        spec["limits"] = {"velocity_m_s": 9.0}
    with pytest.raises(PlanError) as info:
        plan(spec, method)
    message = str(info.value)
    assert message.startswith("waypoints:")
    assert "position is not well-posed" in message
    assert "position at waypoint 0" in message and "position at waypoint 1" in message
    assert "at least 4" in message


def test_three_positions_only_are_not_well_posed():
    """GIVEN the grasp with position only at its three waypoints (a cubic through three
    points is still free in one direction and costs zero snap)
    WHEN planned
    THEN PlanError: position is not well-posed, naming the three given positions.
    """
    with pytest.raises(PlanError, match=r"^waypoints: position is not well-posed") as info:
        plan(broken(_only_positions), "qp")
    for i in range(3):
        assert f"position at waypoint {i}" in str(info.value)


def test_one_segment_with_three_conditions_is_not_well_posed():
    """GIVEN one segment with both positions and only the start velocity (three conditions)
    WHEN planned by Euler-Lagrange
    THEN PlanError: not well-posed, naming the start velocity among the given conditions.
    """
    spec = {"waypoints": [{"t": 0.0, "position": _zero(), "velocity": _zero()}, {"t": 1.0, "position": [1.0, 0.0, 0.0]}]}
    with pytest.raises(PlanError, match=r"^waypoints: position is not well-posed.*velocity at waypoint 0"):
        plan(spec, "euler-lagrange")


def test_four_positions_only_are_well_posed():
    """GIVEN four waypoints with position only (they fix a cubic, the cost's null space)
    WHEN planned
    THEN it plans, and passes through the four points.
    """
    pts = [[0, 0, 1], [1, 0, 1.5], [2, 1, 1], [3, 0, 2]]
    spec = {"waypoints": [{"t": float(i), "position": p} for i, p in enumerate(pts)]}
    traj = plan(spec, "euler-lagrange")
    for i, p in enumerate(pts):
        assert max(abs(a - b) for a, b in zip(traj.position_derivative(float(i), 0), p)) <= 1e-9


def test_velocity_bound_below_a_pinned_velocity_is_infeasible_and_says_which():
    """GIVEN the grasp, pinning v = (0.5, 0, 0) at the pickup, with |v| <= 0.3 m/s per axis
    WHEN planned by OSQP
    THEN PlanError: limits.velocity_m_s is infeasible, naming waypoint 1 and its velocity.
    """
    spec = grasp_spec() | {"limits": {"velocity_m_s": 0.3}}
    with pytest.raises(PlanError) as info:
        plan(spec, "osqp")
    message = str(info.value)
    assert message.startswith("limits.velocity_m_s:")
    assert "infeasible" in message and "waypoint 1" in message and "0.5" in message


def test_acceleration_bound_below_a_pinned_acceleration_is_infeasible():
    """GIVEN a grasp pinning acceleration (0, 0, 2) m/s^2 at the pickup, |a| <= 1 m/s^2
    WHEN planned by OSQP
    THEN PlanError: limits.acceleration_m_s2 is infeasible at waypoint 1.
    """
    spec = broken(_set(["waypoints", 1, "acceleration"], [0.0, 0.0, 2.0])) | {"limits": {"acceleration_m_s2": 1.0}}
    with pytest.raises(PlanError, match=r"^limits\.acceleration_m_s2: infeasible.*waypoint 1"):
        plan(spec, "osqp")


def test_waypoint_outside_the_position_box_is_infeasible():
    """GIVEN the grasp with a position box z in [1, 3] m (the pickup is at z = 0.5 m)
    WHEN planned by OSQP
    THEN PlanError names the position limits and waypoint 1.
    """
    spec = grasp_spec() | {"limits": {"position_min_m": [-1.0, -1.0, 1.0], "position_max_m": [4.0, 1.0, 3.0]}}
    with pytest.raises(PlanError, match=r"^limits\.position_m(in|ax)_m: infeasible: waypoint 1"):
        plan(spec, "osqp")


def test_pinned_free_fall_violates_the_thrust_limit():
    """GIVEN a start acceleration of (0, 0, -g) pinned (u1 = 0 < eps) and limits.thrust
    WHEN planned by OSQP
    THEN PlanError: limits.thrust is infeasible at waypoint 0.
    """
    spec = broken(_set(["waypoints", 0, "acceleration"], [0.0, 0.0, -9.81])) | {"limits": {"thrust": True}}
    with pytest.raises(PlanError, match=r"^limits\.thrust: infeasible: waypoint 0"):
        plan(spec, "osqp")


def test_velocity_bound_too_low_to_reach_the_waypoints_in_time_is_infeasible():
    """GIVEN the grasp without the pickup velocity pin, 1.8 m between waypoints in 2 s, and
    |v| <= 0.3 m/s at 40 samples per segment (at most ~0.6 m per segment)
    WHEN planned by OSQP
    THEN PlanError: the limits are infeasible at these times, naming the velocity bound.
    """
    spec = broken(_delete(["waypoints", 1, "velocity"])) | {"limits": {"velocity_m_s": 0.3, "samples_per_segment": 40}}
    with pytest.raises(PlanError) as info:
        plan(spec, "osqp")
    message = str(info.value)
    assert message.startswith("limits:")
    assert "infeasible" in message and "velocity_m_s" in message


def test_unknown_vehicle_with_thrust_limits_is_a_plan_error_naming_vehicle():
    """GIVEN the grasp with vehicle "no-such-quad" and limits.thrust (the vehicle is needed)
    WHEN planned by OSQP
    THEN PlanError whose message starts with 'vehicle:'.
    """
    spec = grasp_spec() | {"vehicle": "no-such-quad", "limits": {"thrust": True}}
    with pytest.raises(PlanError, match=r"^vehicle:"):
        plan(spec, "osqp")


def test_plan_error_is_a_value_error():
    """GIVEN a PlanError
    THEN callers catching ValueError catch it too (it is documented as a ValueError).
    """
    assert issubclass(PlanError, ValueError)
    assert re.match(r"^method:", str(pytest.raises(ValueError, plan, grasp_spec(), "x").value))


@pytest.mark.parametrize("method", METHODS)
def test_planning_leaves_the_spec_unchanged_and_is_repeatable(method):
    """GIVEN a valid spec (yaw across +-pi, limits for OSQP) and a deep copy of it
    WHEN it is planned twice, once as a dict and once as its parsed problem
    THEN the dict still equals the copy (nothing written into the caller's data), and the
    three plans give identical coefficients.
    """
    from offboard.planner import parse_spec

    spec = grasp_spec()
    spec["waypoints"][0]["yaw"] = 3.0
    spec["waypoints"][2]["yaw"] = -3.0
    spec["limits"] = {"velocity_m_s": 1.2} if method == "osqp" else {}
    before = copy.deepcopy(spec)
    first = plan(spec, method)
    assert spec == before
    problem = parse_spec(spec)
    second, third = plan(spec, method), plan(problem, method)
    for other in (second, third):
        assert (other.position_coeffs == first.position_coeffs).all()
        assert (other.yaw_coeffs == first.yaw_coeffs).all()
        assert (other.times_s == first.times_s).all()
