"""Tests of sitl_stub.world (geometry) and sitl_stub.scenario (typed scenario files)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.config import ConfigError, load_vehicle
from sitl_stub.physics import PhysicsOptions, Quadrotor
from sitl_stub.scenario import load_scenario
from sitl_stub.world import GraspTarget, PerchSurface, World

PLATFORM = PerchSurface("platform", np.array([2.0, 0.0, 1.0]), np.array([0.6, 0.4]))
WORLD = World(surfaces=(PLATFORM,))


def test_support_is_the_highest_surface_below_the_point():
    """GIVEN a floor at 0 and a 0.6 x 0.4 m platform whose top is 1 m up at (2, 0)
    WHEN asking for the support under points above, beside and below the platform
    THEN it is the platform above it, the floor beside it and under it."""
    assert WORLD.support(2.0, 0.0, 1.5).name == "platform"
    assert WORLD.support_height(2.29, 0.19, 1.0) == 1.0  # on the edge, on the top
    assert WORLD.support(2.31, 0.0, 1.5).name == "floor"
    assert WORLD.support(2.0, 0.21, 1.5).name == "floor"
    assert WORLD.support_height(2.0, 0.0, 0.5) == 0.0  # under the platform


def test_first_crossing_finds_the_surface_a_segment_passes_down_through():
    """GIVEN the platform and the floor
    WHEN segments go down through the platform, beside it, and up through it
    THEN the first is cut at the platform, the second at the floor, the third not at all."""
    f, sup = WORLD.first_crossing(2.0, 0.0, 1.5, 2.0, 0.0, -0.5)
    assert sup.name == "platform" and f == pytest.approx(0.25)
    f, sup = WORLD.first_crossing(3.0, 0.0, 1.5, 3.0, 0.0, -0.5)
    assert sup.name == "floor" and f == pytest.approx(0.75)
    assert WORLD.first_crossing(2.0, 0.0, 0.5, 2.0, 0.0, 1.5) is None
    # A slanted path that is beside the platform (x = 2.5) when at its height misses it.
    assert WORLD.first_crossing(2.0, 0.0, 1.1, 3.0, 0.0, 0.9) is None
    f, sup = WORLD.first_crossing(2.6, 0.0, 1.1, 2.0, 0.0, -0.9)  # beside it at z = 1, then over it
    assert sup.name == "floor" and f == pytest.approx(0.55)


def test_grasp_window_judges_speed_and_direction():
    """GIVEN a target with a speed window [0.1, 0.8] m/s within 30 deg of +a1
    WHEN approach velocities inside and outside it are judged
    THEN only the ones inside pass, and the others say why."""
    t = GraspTarget(np.array([0.0, 0.0, 1.0]), speed_min_m_s=0.1, speed_max_m_s=0.8, max_approach_angle_rad=math.radians(30))
    ok, speed, angle, _ = t.approach_ok([0.3, 0.1, 0.0])
    assert ok and speed == pytest.approx(math.hypot(0.3, 0.1)) and angle == pytest.approx(math.atan2(0.1, 0.3))
    assert t.approach_ok([0.05, 0.0, 0.0])[3] == "too slow"
    assert t.approach_ok([1.0, 0.0, 0.0])[3] == "too fast"
    assert t.approach_ok([0.3, 0.3, 0.0])[3] == "wrong direction"  # 45 deg off


def test_world_rejects_duplicate_or_floor_named_surfaces():
    """GIVEN two platforms with one name, or one named 'floor'
    WHEN a World is built
    THEN it refuses."""
    with pytest.raises(ValueError):
        World(surfaces=(PLATFORM, PLATFORM))
    with pytest.raises(ValueError):
        World(surfaces=(PerchSurface("floor", np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0])),))


def test_non_finite_geometry_is_refused_naming_the_field():
    """GIVEN a platform or a target whose centre holds NaN
    WHEN built
    THEN it refuses, naming the centre (not the size)."""
    with pytest.raises(ValueError, match="center"):
        PerchSurface("p", np.array([0.0, math.nan, 1.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="center_enu_m"):
        GraspTarget(np.array([math.inf, 0.0, 1.0]))
    with pytest.raises(ValueError, match="approach_direction_enu"):
        GraspTarget(np.array([0.0, 0.0, 1.0]), approach_direction_enu=np.array([math.nan, 0.0, 0.0]))


def test_bundled_scenarios_load_with_their_geometry():
    """GIVEN the scenario files in configs/scenarios
    WHEN loaded by name
    THEN default has only the floor, perch a platform, grasp the sphere at (1.5, 0, 0.5) m."""
    d = load_scenario("default")
    assert d.world.surfaces == () and d.world.grasp_target is None
    p = load_scenario("perch")
    (s,) = p.world.surfaces
    assert s.name == "platform" and s.height_m > 0.0
    g = load_scenario("grasp")
    np.testing.assert_allclose(g.world.grasp_target.center_enu_m, [1.5, 0.0, 0.5])
    np.testing.assert_allclose(g.world.grasp_target.approach_direction_enu, [1.0, 0.0, 0.0])
    assert g.physics.pendulum
    assert g.initial_state().position_enu_m.tolist() == [0.0, 0.0, 0.0]


def test_a_scenario_vehicle_starts_landed_on_the_floor():
    """GIVEN the default scenario (start on the floor)
    WHEN a Quadrotor is made from it
    THEN it is landed at the initial position with stopped rotors."""
    sc = load_scenario("default")
    quad = Quadrotor(load_vehicle("hummingbird"), sc.world, sc.physics, sc.initial_state())
    assert quad.landed
    np.testing.assert_allclose(quad.rotor_speed_rad_s, 0.0)


@pytest.mark.parametrize(
    "body, key",
    [
        ('name = "x"\n[physics]\nground_efect = true\n', "physics.ground_efect"),
        ('name = "x"\n[physics]\nrotor_radius_m = -1.0\n', "physics.rotor_radius_m"),
        ('name = "x"\n[[perch_surfaces]]\nname = "p"\ncenter_enu_m = [0, 0, 1]\nsize_m = [1]\n', "perch_surfaces[0].size_m"),
        ('name = "x"\n[grasp_target]\ncenter_enu_m = [1, 0, 1]\nspeed_min_m_s = 2.0\n', "grasp_target.speed_min_m_s"),
        ('name = "x"\n[initial]\nposition_enu_m = [0, 0, -1]\n', "initial.position_enu_m"),
    ],
)
def test_bad_scenario_files_fail_naming_the_key(tmp_path, body, key):
    """GIVEN a scenario file with a typo, a bad value or a bad shape
    WHEN loaded
    THEN ConfigError names the file and the dotted key."""
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert str(path) in str(e.value) and key in str(e.value)


def test_a_physics_typo_lists_the_valid_keys(tmp_path):
    """GIVEN a [physics] table with a misspelt key
    WHEN loaded
    THEN the error names the key and lists the PhysicsOptions fields, so the fix is visible."""
    path = tmp_path / "typo.toml"
    path.write_text('name = "x"\n[physics]\nground_efect = true\n')
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "physics.ground_efect: unknown key" in str(e.value)
    assert "ground_effect" in str(e.value).split("known:", 1)[1]


def test_physics_table_overrides_only_the_keys_it_names(tmp_path):
    """GIVEN a scenario whose [physics] table turns the battery off and sets a seed
    WHEN loaded
    THEN those two options change and every other keeps its default."""
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[physics]\nbattery = false\nseed = 42\ngripper_offset_flu_m = [0.0, 0.0, -0.2]\n')
    opts = load_scenario(path).physics
    assert opts.battery is False and opts.seed == 42 and opts.gripper_offset_flu_m == (0.0, 0.0, -0.2)
    d = PhysicsOptions()
    assert opts.ground_effect == d.ground_effect and opts.rotor_radius_m == d.rotor_radius_m
