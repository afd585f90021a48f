"""Typed, validated configuration loaded from TOML (``configs/``).

Every file is read once, checked key by key, and turned into frozen dataclasses.
A bad value raises :class:`ConfigError` whose message names the file and the
dotted key, e.g. ``configs/vehicles/x.toml: rotors[2].position_flu_m: expected 3
numbers, got 2``. Nothing downstream re-validates.

The helpers here (:class:`Table`) are shared by every config section of the
project (vehicle, gains, missions, links) so each section is a short list of
typed reads.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ConfigError",
    "Table",
    "Rotor",
    "VehicleParams",
    "CONFIG_DIR",
    "load_toml",
    "load_vehicle",
    "resolve_config",
]

GRAVITY_M_S2 = 9.80665
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of bounds."""


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a syntax error becomes a :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def resolve_config(name_or_path: str | Path, kind: str) -> Path:
    """A config given as a path, or as a bare name looked up in ``configs/<kind>/NAME.toml``."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = CONFIG_DIR / kind / f"{p.name}.toml"
    if candidate.exists():
        return candidate
    known = sorted(f.stem for f in (CONFIG_DIR / kind).glob("*.toml"))
    raise ConfigError(f"no {kind} config named {str(name_or_path)!r}; known: {', '.join(known)}")


class Table:
    """Typed reads from one TOML table, with error messages naming ``source: dotted.key``."""

    def __init__(self, data: dict[str, Any], source: str, prefix: str = "") -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {prefix or 'top level'}: expected a table, got {type(data).__name__}")
        self.data = data
        self.source = source
        self.prefix = prefix
        self._read: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self._name(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "required key is missing")
        return default

    def number(
        self,
        key: str,
        default: Any = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
        v = self._get(key, _REQUIRED if default is None else default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"expected a finite number, got {v}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.error(key, f"{v} is below the minimum {'>' if lo_open else '>='} {lo}")
        if hi is not None and v > hi:
            raise self.error(key, f"{v} is above the maximum {hi}")
        return v

    def integer(self, key: str, default: Any = None, *, lo: int | None = None, hi: int | None = None) -> int:
        v = self._get(key, _REQUIRED if default is None else default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(key, f"{v} is outside [{lo}, {hi}]")
        return v

    def string(self, key: str, default: Any = None, *, choices: tuple[str, ...] | None = None) -> str:
        v = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def boolean(self, key: str, default: Any = None) -> bool:
        v = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {v!r}")
        return v

    def vector(self, key: str, length: int, default: Any = None, *, lo: float | None = None) -> np.ndarray:
        """A list of ``length`` finite numbers, as a float array."""
        v = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(v, (list, tuple)) or len(v) != length:
            n = len(v) if isinstance(v, (list, tuple)) else type(v).__name__
            raise self.error(key, f"expected {length} numbers, got {n}")
        out = np.empty(length)
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.error(key, f"element {i} is not a finite number: {x!r}")
            if lo is not None and x < lo:
                raise self.error(key, f"element {i} = {x} is below the minimum {lo}")
            out[i] = x
        return out

    def table(self, key: str, default: Any = None) -> "Table":
        v = self._get(key, _REQUIRED if default is None else default)
        return Table(v, self.source, self._name(key))

    def tables(self, key: str) -> list["Table"]:
        """An array of tables (``[[key]]``)."""
        v = self._get(key, _REQUIRED)
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [Table(x, self.source, f"{self._name(key)}[{i}]") for i, x in enumerate(v)]

    def reject_unknown(self) -> None:
        """Fail on keys that were never read: a typo must not silently become a default."""
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            raise self.error(unknown[0], f"unknown key (known: {', '.join(sorted(self._read))})")


class _Required:
    pass


_REQUIRED = _Required()


@dataclass(frozen=True, eq=False)
class Rotor:
    """One rotor: where it sits and which way it spins.

    Attributes:
        position_flu_m: rotor hub in the body frame (FLU), m; only x and y enter the mixer.
        yaw_moment_sign: +1 if its reaction moment about b3 is +k_m w^2, -1 otherwise (eq. 2).
    """

    position_flu_m: np.ndarray
    yaw_moment_sign: int


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Rigid-body and actuator parameters of one quadrotor (eq. 1-5).

    Compared by identity (it holds arrays): load it once and pass it around.

    Attributes:
        name: identifier, e.g. ``hummingbird``.
        mass_kg: m, kg.
        inertia_kg_m2: J, 3x3, body FLU axes, kg m^2.
        arm_length_m: l, rotor hub to centre, m.
        k_f: thrust coefficient, F_i = k_f w_i^2, N/(rad/s)^2 (eq. 1).
        k_m: drag-moment coefficient, M_i = +-k_m w_i^2, N m/(rad/s)^2 (eq. 2).
        rotor_speed_min_rad_s, rotor_speed_max_rad_s: w_i limits, rad/s.
        motor_time_constant_s: first-order lag of each rotor's speed, s.
        rotors: geometry and spin of each rotor, in mixer order.
        thrust_min_n: eps of §VI, the least collective thrust a plan may ask for, N (> 0).
        thrust_max_n: the most collective thrust a plan may ask for, N (<= 4 k_f w_max^2).
        max_tilt_rad: largest angle between b3 and a3 a plan may ask for, rad.
        max_body_rate_rad_s: largest |Omega| a plan may ask for, rad/s.
        gravity_m_s2: g, m/s^2.
        sources: where each number comes from (free text per key).
    """

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    arm_length_m: float
    k_f: float
    k_m: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    motor_time_constant_s: float
    rotors: tuple[Rotor, ...]
    thrust_min_n: float
    thrust_max_n: float
    max_tilt_rad: float
    max_body_rate_rad_s: float
    gravity_m_s2: float = GRAVITY_M_S2
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def hover_thrust_n(self) -> float:
        """m g, N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def mixer(self) -> np.ndarray:
        """4x4 matrix of eq. (3): ``[u1, u2, u3, u4] = mixer @ w**2``.

        Rows: collective thrust (N), moments about b1, b2, b3 (N m). A rotor at
        (x, y) in FLU pushing up with F makes the moment (y F, -x F) about (b1, b2).
        """
        m = np.empty((4, len(self.rotors)))
        for i, r in enumerate(self.rotors):
            x, y = r.position_flu_m[0], r.position_flu_m[1]
            m[:, i] = (self.k_f, y * self.k_f, -x * self.k_f, r.yaw_moment_sign * self.k_m)
        return m

    @property
    def rotor_thrust_max_total_n(self) -> float:
        """Collective thrust with every rotor at its top speed, N."""
        return len(self.rotors) * self.k_f * self.rotor_speed_max_rad_s**2


def load_vehicle(name_or_path: str | Path) -> VehicleParams:
    """Load and validate a vehicle file (a path, or a name in ``configs/vehicles/``)."""
    path = resolve_config(name_or_path, "vehicles")
    t = Table(load_toml(path), str(path))
    name = t.string("name")
    mass = t.number("mass_kg", lo=0.0, lo_open=True, hi=100.0)
    inertia_diag = t.vector("inertia_diag_kg_m2", 3, lo=0.0)
    if np.any(inertia_diag <= 0):
        raise t.error("inertia_diag_kg_m2", "every principal moment must be > 0")
    ixx, iyy, izz = inertia_diag
    if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
        raise t.error("inertia_diag_kg_m2", "violates the triangle inequality of a rigid body")
    arm = t.number("arm_length_m", lo=0.0, lo_open=True, hi=5.0)
    k_f = t.number("k_f_n_per_rad_s2", lo=0.0, lo_open=True)
    k_m = t.number("k_m_nm_per_rad_s2", lo=0.0, lo_open=True)
    w_min = t.number("rotor_speed_min_rad_s", lo=0.0)
    w_max = t.number("rotor_speed_max_rad_s", lo=0.0, lo_open=True)
    if w_min >= w_max:
        raise t.error("rotor_speed_min_rad_s", f"{w_min} must be below rotor_speed_max_rad_s = {w_max}")
    tau = t.number("motor_time_constant_s", lo=0.0, hi=1.0)
    layout = t.string("layout", choices=("plus", "x", "custom"))
    if layout == "custom":
        rotors = []
        for r in t.tables("rotors"):
            pos = r.vector("position_flu_m", 3)
            sign = r.integer("yaw_moment_sign", lo=-1, hi=1)
            if sign == 0:
                raise r.error("yaw_moment_sign", "must be +1 or -1")
            r.reject_unknown()
            rotors.append(Rotor(pos, sign))
        if len(rotors) != 4:
            raise t.error("rotors", f"a quadrotor has 4 rotors, got {len(rotors)}")
    else:
        rotors = _standard_layout(layout, arm)
    g = t.number("gravity_m_s2", GRAVITY_M_S2, lo=0.0, lo_open=True, hi=30.0)
    thrust_min = t.number("thrust_min_n", lo=0.0, lo_open=True)
    thrust_max = t.number("thrust_max_n", lo=0.0, lo_open=True)
    top = 4 * k_f * w_max**2
    if thrust_max > top * (1 + 1e-9):
        raise t.error("thrust_max_n", f"{thrust_max} N exceeds what the rotors give at full speed ({top:.3f} N)")
    if thrust_min >= mass * g or thrust_min < 4 * k_f * w_min**2 * (1 - 1e-9):
        raise t.error(
            "thrust_min_n",
            f"{thrust_min} N must lie in [{4 * k_f * w_min**2:.3f}, {mass * g:.3f}) N "
            "(idle rotor thrust, hover thrust)",
        )
    if thrust_max <= mass * g:
        raise t.error("thrust_max_n", f"{thrust_max} N cannot lift the vehicle (m g = {mass * g:.3f} N)")
    tilt = math.radians(t.number("max_tilt_deg", lo=0.0, lo_open=True, hi=90.0))
    rate = t.number("max_body_rate_rad_s", lo=0.0, lo_open=True)
    sources = {}
    if t.has("sources"):
        src = t.table("sources")
        sources = {k: src.string(k) for k in src.data}
    t.reject_unknown()
    return VehicleParams(
        name=name,
        mass_kg=mass,
        inertia_kg_m2=np.diag(inertia_diag),
        arm_length_m=arm,
        k_f=k_f,
        k_m=k_m,
        rotor_speed_min_rad_s=w_min,
        rotor_speed_max_rad_s=w_max,
        motor_time_constant_s=tau,
        rotors=tuple(rotors),
        thrust_min_n=thrust_min,
        thrust_max_n=thrust_max,
        max_tilt_rad=tilt,
        max_body_rate_rad_s=rate,
        gravity_m_s2=g,
        sources=sources,
    )


def _standard_layout(layout: str, arm: float) -> list[Rotor]:
    """Rotor geometry of the two usual layouts, in mixer order.

    ``plus``: the paper's eq. (3): rotor 1 on +b1, 2 on +b2, 3 on -b1, 4 on -b2,
    with yaw-moment signs +, -, +, -.
    ``x``: PX4's quad-x order (1 front-right, 2 rear-left, 3 front-left,
    4 rear-right). PX4 spins rotors 1 and 2 counter-clockwise seen from above; the
    reaction moment of a CCW rotor turns the body clockwise, i.e. -k_m w^2 about
    FLU z, so their sign is -1 and that of rotors 3 and 4 is +1.
    """
    if layout == "plus":
        pts = [(arm, 0.0, +1), (0.0, arm, -1), (-arm, 0.0, +1), (0.0, -arm, -1)]
    else:
        a = arm / math.sqrt(2.0)
        # In FLU: front-right is (+x, -y), rear-left (-x, +y), front-left (+x, +y).
        pts = [(a, -a, -1), (-a, a, -1), (a, a, +1), (-a, -a, +1)]
    return [Rotor(np.array([x, y, 0.0]), s) for x, y, s in pts]
