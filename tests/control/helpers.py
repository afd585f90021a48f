"""Shared fixtures-as-functions for the control tests (not a test module)."""

from __future__ import annotations

import math

import numpy as np

from offboard.config import load_vehicle
from offboard.control.gains import load_gains
from offboard.frames import quat_normalize
from offboard.types import FlatOutput, VehicleState

VEHICLES = ("hummingbird", "px4_250")
CONTROLLERS = ("se3", "pid", "lqr", "lqr_full")


def vehicle_and_gains(name: str):
    v = load_vehicle(name)
    return v, load_gains(name, v)


def random_state(rng: np.random.Generator, t_s: float = 0.0) -> VehicleState:
    """A state anywhere near the workspace, any attitude, moderate rates."""
    return VehicleState(
        t_s,
        rng.uniform(-3.0, 3.0, 3) + np.array([0.0, 0.0, 1.5]),
        rng.normal(0.0, 1.5, 3),
        quat_normalize(rng.normal(size=4)),
        rng.normal(0.0, 2.0, 3),
    )


def random_reference(rng: np.random.Generator, t_s: float = 0.0) -> FlatOutput:
    """A feasible-looking reference: accelerations well inside g, any yaw."""
    return FlatOutput(
        t_s,
        rng.uniform(-3.0, 3.0, 3) + np.array([0.0, 0.0, 1.5]),
        rng.normal(0.0, 1.0, 3),
        rng.normal(0.0, 2.0, 3),
        rng.normal(0.0, 5.0, 3),
        rng.normal(0.0, 20.0, 3),
        float(rng.uniform(-math.pi, math.pi)),
        float(rng.normal(0.0, 0.5)),
        float(rng.normal(0.0, 1.0)),
    )


def hover_state(position_m, yaw_rad: float = 0.0, t_s: float = 0.0) -> VehicleState:
    z = np.zeros(3)
    q = np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])
    return VehicleState(t_s, np.asarray(position_m, dtype=float), z, q, z)


def rotation_about(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues: the rotation by ``angle_rad`` about unit ``axis``."""
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * K @ K
