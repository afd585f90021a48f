"""What the simulated vehicle can touch: the floor, perch platforms, a grasp target.

Geometry only, no dynamics: :mod:`sitl_stub.physics` asks the world where the
surface below a point is (for contact and ground effect, paper §VI and §VIII-C)
and where the grasp target is (§VII). World frame ENU (z up), metres.

Pure and immutable: a :class:`World` is a frozen description; the vehicle's
contact and capture bookkeeping lives in the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PerchSurface", "GraspTarget", "World", "Support"]


@dataclass(frozen=True)
class PerchSurface:
    """A horizontal rectangular platform the vehicle may land (perch) on (§VI).

    Only its top face is solid, and only from above: a vehicle below the platform
    passes under it (the platform is a thin plate on a stand that is not modelled).

    Attributes:
        name: identifier used in touchdown records, e.g. ``"platform"``.
        center_enu_m: centre of the top face, ENU, m (its z is the surface height).
        size_m: edge lengths along world x and y, m (axis-aligned rectangle).
    """

    name: str
    center_enu_m: np.ndarray
    size_m: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.center_enu_m, dtype=float).reshape(3)
        s = np.asarray(self.size_m, dtype=float).reshape(2)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"perch surface {self.name!r}: center {c.tolist()} must be finite")
        if not (np.all(np.isfinite(s)) and np.all(s > 0.0)):
            raise ValueError(f"perch surface {self.name!r}: size {s.tolist()} must be finite and > 0")
        object.__setattr__(self, "center_enu_m", c)
        object.__setattr__(self, "size_m", s)

    @property
    def height_m(self) -> float:
        """z of the top face, ENU, m."""
        return float(self.center_enu_m[2])

    @property
    def bounds_xy_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)``, ENU, m."""
        cx, cy = float(self.center_enu_m[0]), float(self.center_enu_m[1])
        hx, hy = 0.5 * float(self.size_m[0]), 0.5 * float(self.size_m[1])
        return (cx - hx, cx + hx, cy - hy, cy + hy)

    def contains_xy(self, x_m: float, y_m: float) -> bool:
        """Whether the vertical line through ``(x, y)`` (ENU, m) meets the top face."""
        x0, x1, y0, y1 = self.bounds_xy_m
        return x0 <= x_m <= x1 and y0 <= y_m <= y1


@dataclass(frozen=True)
class GraspTarget:
    """A sphere on a rod, the grasp target of §VII (Fig. 1).

    The gripper closes when its point passes within ``capture_radius_m`` of the
    sphere centre with an approach velocity inside the window: speed in
    ``[speed_min_m_s, speed_max_m_s]`` and direction within
    ``max_approach_angle_rad`` of ``approach_direction_enu`` (the paper: success
    improved with a slight velocity along +a1, so +a1 is the default).

    Attributes:
        center_enu_m: sphere centre, ENU, m.
        sphere_radius_m: sphere radius, m (for its own inertia, 2/5 m r^2).
        rod_length_m: rod from the sphere down to its stand, m (drawn, not collided).
        mass_kg: payload mass added to the vehicle on capture, kg.
        capture_radius_m: gripper-point to sphere-centre distance that closes the gripper, m.
        speed_min_m_s, speed_max_m_s: approach speed window of the gripper point, m/s.
        approach_direction_enu: preferred approach direction (unit vector, ENU).
        max_approach_angle_rad: largest angle between the approach velocity and
            ``approach_direction_enu``, rad.
        pendulum_length_m: when the physics swings the payload (``PhysicsOptions.pendulum``),
            the link length from the gripper point to the payload centre, m.
    """

    center_enu_m: np.ndarray
    mass_kg: float = 0.05
    sphere_radius_m: float = 0.03
    rod_length_m: float = 0.5
    capture_radius_m: float = 0.05
    speed_min_m_s: float = 0.05
    speed_max_m_s: float = 1.0
    approach_direction_enu: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    max_approach_angle_rad: float = math.radians(45.0)
    pendulum_length_m: float = 0.1

    def __post_init__(self) -> None:
        c = np.asarray(self.center_enu_m, dtype=float).reshape(3)
        d = np.asarray(self.approach_direction_enu, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"grasp target: center_enu_m {c.tolist()} must be finite")
        n = float(np.linalg.norm(d))
        if not (n > 1e-9 and math.isfinite(n)):
            raise ValueError(f"grasp target: approach_direction_enu {d.tolist()} must be finite and not zero")
        if not self.mass_kg > 0.0 or not self.capture_radius_m > 0.0 or not self.sphere_radius_m > 0.0:
            raise ValueError("grasp target: mass, sphere radius and capture radius must be > 0")
        if not 0.0 <= self.speed_min_m_s <= self.speed_max_m_s:
            raise ValueError("grasp target: need 0 <= speed_min_m_s <= speed_max_m_s")
        if not 0.0 < self.max_approach_angle_rad <= math.pi:
            raise ValueError("grasp target: max_approach_angle_rad must be in (0, pi]")
        if not self.pendulum_length_m > 0.0:
            raise ValueError("grasp target: pendulum_length_m must be > 0")
        object.__setattr__(self, "center_enu_m", c)
        object.__setattr__(self, "approach_direction_enu", d / n)

    def approach_ok(self, velocity_enu_m_s: np.ndarray) -> tuple[bool, float, float, str]:
        """Judge an approach velocity of the gripper point (ENU, m/s).

        Returns:
            ``(ok, speed_m_s, angle_rad, reason)``; ``reason`` is ``""`` when ok,
            else ``"too slow"``, ``"too fast"`` or ``"wrong direction"``.
        """
        v = np.asarray(velocity_enu_m_s, dtype=float)
        speed = float(np.linalg.norm(v))
        if speed > 1e-12:
            cosang = float(v @ self.approach_direction_enu) / speed
            angle = math.acos(max(-1.0, min(1.0, cosang)))
        else:
            angle = math.pi
        if speed < self.speed_min_m_s:
            return False, speed, angle, "too slow"
        if speed > self.speed_max_m_s:
            return False, speed, angle, "too fast"
        if angle > self.max_approach_angle_rad:
            return False, speed, angle, "wrong direction"
        return True, speed, angle, ""


@dataclass(frozen=True)
class Support:
    """The solid surface under a point.

    Attributes:
        height_m: z of the surface, ENU, m.
        name: ``"floor"`` or the perch surface's name.
    """

    height_m: float
    name: str


@dataclass(frozen=True)
class World:
    """The static environment: a floor at ``floor_height_m``, perch platforms, a target.

    Attributes:
        floor_height_m: z of the floor, ENU, m (0 by the project's convention).
        surfaces: perch platforms (horizontal rectangles).
        grasp_target: the sphere-on-a-rod target, or ``None``.
    """

    floor_height_m: float = 0.0
    surfaces: tuple[PerchSurface, ...] = ()
    grasp_target: GraspTarget | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "surfaces", tuple(self.surfaces))
        names = [s.name for s in self.surfaces]
        if "floor" in names or len(set(names)) != len(names):
            raise ValueError(f"perch surface names must be unique and not 'floor': {names}")
        # Plain-float table for the physics' hot loop: (x0, x1, y0, y1, z, name).
        object.__setattr__(
            self,
            "_table",
            tuple((*s.bounds_xy_m, s.height_m, s.name) for s in self.surfaces if s.height_m > self.floor_height_m),
        )

    def support_height(self, x_m: float, y_m: float, z_m: float) -> float:
        """Height (ENU z, m) of the highest solid surface at or below ``(x, y, z)``.

        The floor when no platform lies under the point. A point exactly on a
        surface counts as above it.
        """
        best = self.floor_height_m
        for x0, x1, y0, y1, zs, _ in self._table:  # type: ignore[attr-defined]
            if best < zs <= z_m + 1e-9 and x0 <= x_m <= x1 and y0 <= y_m <= y1:
                best = zs
        return best

    def support(self, x_m: float, y_m: float, z_m: float) -> Support:
        """Like :meth:`support_height`, with the surface's name."""
        best, name = self.floor_height_m, "floor"
        for x0, x1, y0, y1, zs, n in self._table:  # type: ignore[attr-defined]
            if best < zs <= z_m + 1e-9 and x0 <= x_m <= x1 and y0 <= y_m <= y1:
                best, name = zs, n
        return Support(best, name)

    def first_crossing(
        self, x0: float, y0: float, z0: float, x1: float, y1: float, z1: float
    ) -> tuple[float, Support] | None:
        """First surface a point moving on the segment (x0,y0,z0) -> (x1,y1,z1) passes down through.

        This is the anti-tunnelling test: a step that starts above a surface and
        ends below it crosses it, however long the step. Only downward crossings
        count (surfaces are solid from above).

        Returns:
            ``(fraction, support)`` with ``fraction`` in [0, 1] the part of the
            segment travelled before touching, or ``None``.
        """
        if z1 >= z0:
            # Not descending: only an end below the floor (e.g. a bad initial state) counts.
            if z1 < self.floor_height_m:
                return 0.0, Support(self.floor_height_m, "floor")
            return None
        best: tuple[float, Support] | None = None
        dz = z0 - z1
        candidates = [(self.floor_height_m, "floor", None)]
        candidates += [(zs, n, (a, b, c, d)) for a, b, c, d, zs, n in self._table]  # type: ignore[attr-defined]
        for zs, name, box in candidates:
            if not (z1 < zs <= z0 + 1e-9):
                continue
            f = min(1.0, max(0.0, (z0 - zs) / dz))
            if box is not None:
                xc, yc = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
                if not (box[0] <= xc <= box[1] and box[2] <= yc <= box[3]):
                    continue
            if best is None or f < best[0]:
                best = (f, Support(zs, name))
        if best is None and z1 < self.floor_height_m:
            return 0.0, Support(self.floor_height_m, "floor")
        return best
