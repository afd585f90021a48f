"""Scenario files: the world, the physics options and the start of a SITL run.

A scenario is a TOML file in ``configs/scenarios/`` (or any path), read once with
:class:`offboard.config.Table`, so a bad value fails with a message naming the file
and the dotted key. Layout (every table optional, units in the key names)::

    name = "perch"

    [initial]
    position_enu_m = [0.0, 0.0, 0.0]   # body origin; on a surface -> starts landed
    yaw_deg = 0.0

    [world]
    floor_height_m = 0.0

    [physics]                           # any field of sitl_stub.physics.PhysicsOptions
    ground_effect = true
    rotor_radius_m = 0.1

    [[perch_surfaces]]                  # horizontal platforms (§VI)
    name = "platform"
    center_enu_m = [2.0, 0.0, 1.0]      # centre of the top face
    size_m = [0.6, 0.6]                 # along world x, y

    [grasp_target]                      # a sphere on a rod (§VII)
    center_enu_m = [1.5, 0.0, 0.5]
    mass_kg = 0.05
    max_approach_angle_deg = 45.0

No I/O besides reading the file; no clock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offboard.config import Table, load_toml, resolve_config
from offboard.types import VehicleState
from sitl_stub.physics import PhysicsOptions
from sitl_stub.world import GraspTarget, PerchSurface, World

__all__ = ["Scenario", "load_scenario", "physics_options_from_table"]


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario.

    Attributes:
        name: identifier.
        world: floor, perch surfaces, grasp target.
        physics: physics switches and coefficients.
        initial_position_enu_m: start of the body origin, ENU, m.
        initial_yaw_rad: start heading about world z (ENU, 0 = east), rad.
        source: the file it came from.
    """

    name: str
    world: World
    physics: PhysicsOptions
    initial_position_enu_m: np.ndarray
    initial_yaw_rad: float = 0.0
    source: str = ""

    def initial_state(self, t_s: float = 0.0) -> VehicleState:
        """The start state: at rest, level, at the initial position and heading."""
        y = self.initial_yaw_rad
        return VehicleState(
            t_s,
            np.array(self.initial_position_enu_m, dtype=float),
            np.zeros(3),
            np.array([math.cos(0.5 * y), 0.0, 0.0, math.sin(0.5 * y)]),
            np.zeros(3),
        )


def physics_options_from_table(t: Table) -> PhysicsOptions:
    """Read the fields of :class:`PhysicsOptions` present in a table; the rest keep defaults."""
    defaults = PhysicsOptions()
    fields = dataclasses.fields(PhysicsOptions)
    known = {f.name for f in fields}
    for key in sorted(t.data):
        if key not in known:  # Table.reject_unknown would list only the keys present
            raise t.error(key, f"unknown key (known: {', '.join(sorted(known))})")
    values = {}
    for f in fields:
        if not t.has(f.name):
            continue
        d = getattr(defaults, f.name)
        if isinstance(d, bool):
            values[f.name] = t.boolean(f.name)
        elif isinstance(d, int):
            values[f.name] = t.integer(f.name, lo=0 if f.name == "seed" else 1)
        elif isinstance(d, float):
            values[f.name] = t.number(f.name)
        elif isinstance(d, tuple):
            values[f.name] = tuple(float(x) for x in t.vector(f.name, len(d)))
    try:
        return PhysicsOptions(**values)
    except ValueError as e:
        # PhysicsOptions names the field; point at the file and table too.
        raise t.error(str(e).split(" ", 1)[0].removeprefix("PhysicsOptions.").rstrip(":"), str(e)) from None


def _grasp_target(t: Table) -> GraspTarget:
    d = GraspTarget(center_enu_m=np.zeros(3))
    kw = dict(
        center_enu_m=t.vector("center_enu_m", 3),
        mass_kg=t.number("mass_kg", d.mass_kg, lo=0.0, lo_open=True),
        sphere_radius_m=t.number("sphere_radius_m", d.sphere_radius_m, lo=0.0, lo_open=True),
        rod_length_m=t.number("rod_length_m", d.rod_length_m, lo=0.0),
        capture_radius_m=t.number("capture_radius_m", d.capture_radius_m, lo=0.0, lo_open=True),
        speed_min_m_s=t.number("speed_min_m_s", d.speed_min_m_s, lo=0.0),
        speed_max_m_s=t.number("speed_max_m_s", d.speed_max_m_s, lo=0.0),
        approach_direction_enu=t.vector("approach_direction_enu", 3, d.approach_direction_enu.tolist()),
        max_approach_angle_rad=math.radians(
            t.number("max_approach_angle_deg", math.degrees(d.max_approach_angle_rad), lo=0.0, lo_open=True, hi=180.0)
        ),
        pendulum_length_m=t.number("pendulum_length_m", d.pendulum_length_m, lo=0.0, lo_open=True),
    )
    if kw["speed_min_m_s"] > kw["speed_max_m_s"]:
        raise t.error("speed_min_m_s", f"{kw['speed_min_m_s']} exceeds speed_max_m_s = {kw['speed_max_m_s']}")
    if not np.linalg.norm(kw["approach_direction_enu"]) > 1e-9:
        raise t.error("approach_direction_enu", "must not be zero")
    t.reject_unknown()
    return GraspTarget(**kw)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario (a path, or a name in ``configs/scenarios/``).

    Raises:
        offboard.config.ConfigError: naming the file and key of any bad value.
    """
    path = resolve_config(name_or_path, "scenarios")
    t = Table(load_toml(path), str(path))
    name = t.string("name")
    floor = 0.0
    if t.has("world"):
        w = t.table("world")
        floor = w.number("floor_height_m", 0.0)
        w.reject_unknown()
    surfaces = []
    if t.has("perch_surfaces"):
        for s in t.tables("perch_surfaces"):
            sname = s.string("name")
            center = s.vector("center_enu_m", 3)
            size = s.vector("size_m", 2)
            if np.any(size <= 0.0):
                raise s.error("size_m", f"{size.tolist()}: both edges must be > 0")
            if center[2] <= floor:
                raise s.error("center_enu_m", f"platform top z = {center[2]} must be above the floor ({floor})")
            if sname == "floor" or sname in [p.name for p in surfaces]:
                raise s.error("name", f"{sname!r} is 'floor' or used twice")
            s.reject_unknown()
            surfaces.append(PerchSurface(sname, center, size))
    target = _grasp_target(t.table("grasp_target")) if t.has("grasp_target") else None
    physics = physics_options_from_table(t.table("physics")) if t.has("physics") else PhysicsOptions()
    position = np.array([0.0, 0.0, floor])
    yaw = 0.0
    if t.has("initial"):
        i = t.table("initial")
        position = i.vector("position_enu_m", 3, [0.0, 0.0, floor])
        yaw = math.radians(i.number("yaw_deg", 0.0, lo=-360.0, hi=360.0))
        if position[2] < floor:
            raise i.error("position_enu_m", f"z = {position[2]} is below the floor ({floor})")
        i.reject_unknown()
    t.reject_unknown()
    return Scenario(
        name=name,
        world=World(floor_height_m=floor, surfaces=tuple(surfaces), grasp_target=target),
        physics=physics,
        initial_position_enu_m=position,
        initial_yaw_rad=yaw,
        source=str(path),
    )
