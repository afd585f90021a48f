"""The planner's own trajectories, flown by the controllers (planner -> control, end to end).

The other closed-loop tests use a reference built inside the tests; these fly what
`offboard.planner` produces from the bundled mission files and the perch builder,
through the same cascade as app + autopilot (tests/control/rigid_body.py).
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from offboard.config import CONFIG_DIR
from offboard.control.base import make_controller
from offboard.planner import plan
from offboard.planner.missions import perch, plan_mission
from offboard.types import FlatOutput

from tests.control.helpers import vehicle_and_gains
from tests.control.rigid_body import RigidBody, simulate


def _mission(name: str) -> dict:
    with open(CONFIG_DIR / "missions" / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


@pytest.mark.parametrize("name, inner, bound_m", [("se3", "se3", 0.01), ("pid", "pid", 0.06), ("lqr", "lqr", 0.05)])
def test_the_planned_grasp_is_flown_within_centimetres(name, inner, bound_m):
    """GIVEN the bundled grasp mission planned by the equality QP at order 11
    WHEN each controller flies it on the Hummingbird THEN the tracking error stays within
    the bound and the vehicle passes the pickup point with the pickup velocity."""
    v, g = vehicle_and_gains("hummingbird")
    traj = plan(_mission("grasp"), "qp")
    log = simulate(v, g, make_controller(name, v, g), traj.sample, traj.end_time_s + 1.0, RigidBody(v, [0.0, 0.0, 1.5]), inner=inner)
    assert np.all(np.isfinite(log.position_error_m))
    assert log.position_error_m.max() < bound_m
    k = int(np.argmin(np.abs(log.t_s - 2.0)))
    np.testing.assert_allclose(log.position_m[k], [1.5, 0.0, 0.5], atol=bound_m)
    # Finite-difference velocity of the flown path at the pickup: about (0.5, 0, 0) m/s.
    vel = (log.position_m[k + 1] - log.position_m[k - 1]) / (log.t_s[k + 1] - log.t_s[k - 1])
    np.testing.assert_allclose(vel, [0.5, 0.0, 0.0], atol=0.05 + 5 * bound_m)


def test_a_planned_perch_is_flown_down_to_the_perch_point():
    """GIVEN a perch from a hover at 1.5 m onto (1.2, 0, 0.6) arriving at 0.3 m/s down, planned
    to be flyable WHEN SE(3) flies it THEN it arrives within 1 cm of the perch point, descending."""
    v, g = vehicle_and_gains("hummingbird")
    spec = perch(FlatOutput.hover([0.0, 0.0, 1.5]), np.array([1.2, 0.0, 0.6]), duration_s=1.5)
    traj = plan_mission(spec, "qp", v)
    log = simulate(v, g, make_controller("se3", v, g), traj.sample, traj.end_time_s, RigidBody(v, [0.0, 0.0, 1.5]))
    assert log.position_error_m.max() < 0.01
    np.testing.assert_allclose(log.position_m[-1], [1.2, 0.0, 0.6], atol=0.01)
    vz = (log.position_m[-1][2] - log.position_m[-3][2]) / (log.t_s[-1] - log.t_s[-3])
    assert -0.4 < vz < -0.2
