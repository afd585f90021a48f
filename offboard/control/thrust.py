"""Thrust model (newtons <-> normalized command) and the online hover-thrust estimator.

**Thrust model.** An autopilot takes collective thrust as a command ``c`` in
[0, 1] (MAVLink SET_ATTITUDE_TARGET ``thrust``). PX4 maps it to a thrust
fraction with its ``THR_MDL_FAC`` parameter (``src/lib/mixer_module/motor_params.c``:
"rel_thrust = factor * rel_signal^2 + (1 - factor) * rel_signal")::

    f = (1 - THR_MDL_FAC) c + THR_MDL_FAC c^2,     thrust_n = f * thrust_max_n

``THR_MDL_FAC = 0`` is the linear model. The model is fixed by ``thrust_max_n``
(thrust at ``c = 1``) or, equivalently, by the command that hovers the vehicle
(PX4's ``MPC_THR_HOVER``): ``thrust_max_n = m g / f(c_hover)``.

What a real PX4 does with it: THR_MDL_FAC describes the *motors* (signal ->
thrust), and PX4 inverts it in its output driver (``FunctionMotors::updateValues``),
after control allocation. The collective thrust of SET_ATTITUDE_TARGET is therefore
relative *thrust*: on a PX4 whose THR_MDL_FAC matches its motors the command is
linear in newtons, i.e. ``thr_mdl_fac = 0`` here. A nonzero ``thr_mdl_fac`` models
an autopilot that leaves the motor curve uncompensated (PX4 with THR_MDL_FAC = 0
on motors of that curvature), which is what ``sitl_stub`` simulates with this
same model.

**Hover-thrust estimator (§VIII-D).** A grasped payload changes the mass, and a
position law whose feed-forward uses the old ``m g`` sags by ``dm g / k_p``. The
estimator is a scalar Kalman filter on ``theta = 1/m`` with the vertical part of
eq. (4) as its measurement, linear in theta::

    r''_z + g = theta * u1 * b3_z

where ``r''_z`` is the difference of successive vertical velocities and ``u1``
the thrust commanded over that interval. A mismatch of the thrust curve itself
(battery sag) shows up the same way, as an *effective* mass: either way the
controller gets the thrust that holds altitude. This is what PX4's
``mc_hover_thrust_estimator`` does with the hover throttle as its state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.config import VehicleParams
from offboard.control.gains import ControllerGains, HoverEstimatorConfig, ThrustModelConfig, resolve_gains

__all__ = ["ThrustModel", "HoverThrustEstimator", "hover_estimator_for"]


@dataclass(frozen=True, slots=True)
class ThrustModel:
    """Collective thrust (N) <-> normalized autopilot command (PX4 THR_MDL_FAC form).

    Attributes:
        thrust_max_n: collective thrust at command 1, N.
        thr_mdl_fac: PX4's THR_MDL_FAC in [0, 1]; 0 is linear.
    """

    thrust_max_n: float
    thr_mdl_fac: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.thrust_max_n) and self.thrust_max_n > 0.0):
            raise ValueError(f"thrust_max_n must be a finite number > 0, got {self.thrust_max_n}")
        if not 0.0 <= self.thr_mdl_fac <= 1.0:
            raise ValueError(f"thr_mdl_fac must lie in [0, 1], got {self.thr_mdl_fac}")

    @classmethod
    def from_config(cls, source: ThrustModelConfig | ControllerGains | VehicleParams) -> "ThrustModel":
        """The model of a ``[thrust_model]`` table, of a gains set, or of a vehicle.

        A :class:`VehicleParams` loads ``configs/gains/<vehicle.name>.toml``.
        """
        if isinstance(source, VehicleParams):
            source = resolve_gains(None, source)
        if isinstance(source, ControllerGains):
            source = source.thrust_model
        return cls(source.thrust_max_n, source.thr_mdl_fac)

    @classmethod
    def from_hover(cls, hover_thrust_n: float, hover_normalized: float, thr_mdl_fac: float = 0.0) -> "ThrustModel":
        """The model in which command ``hover_normalized`` gives ``hover_thrust_n`` (m g)."""
        c = hover_normalized
        if not 0.0 < c <= 1.0:
            raise ValueError(f"hover_normalized must lie in (0, 1], got {c}")
        return cls(hover_thrust_n / ((1.0 - thr_mdl_fac) * c + thr_mdl_fac * c * c), thr_mdl_fac)

    def newtons_to_normalized(self, thrust_n: float) -> float:
        """Command in [0, 1] for a collective thrust in N (clipped to the model's range).

        Inverse of ``f = (1 - a) c + a c^2``, written as ``c = 2 f / ((1 - a) +
        sqrt((1 - a)^2 + 4 a f))`` so it holds for ``a = 0`` too.
        """
        f = thrust_n / self.thrust_max_n
        if f <= 0.0:
            return 0.0
        if f >= 1.0:
            return 1.0
        a = self.thr_mdl_fac
        b = 1.0 - a
        return 2.0 * f / (b + math.sqrt(b * b + 4.0 * a * f))

    def normalized_to_newtons(self, cmd: float) -> float:
        """Collective thrust in N for a command (clipped to [0, 1])."""
        c = 0.0 if cmd <= 0.0 else 1.0 if cmd >= 1.0 else cmd
        a = self.thr_mdl_fac
        return ((1.0 - a) * c + a * c * c) * self.thrust_max_n

    def hover_normalized(self, hover_thrust_n: float) -> float:
        """The command that gives ``hover_thrust_n``: PX4's MPC_THR_HOVER for this model."""
        return self.newtons_to_normalized(hover_thrust_n)


class HoverThrustEstimator:
    """Kalman filter on the inverse (effective) mass from vertical dynamics (eq. 4).

    Call :meth:`update` once per control tick with the measured vertical velocity,
    the current b3_z and the thrust commanded now; the previous tick's thrust is
    taken as the one that acted over the interval. The first call only stores.
    """

    __slots__ = (
        "_cfg",
        "_m0",
        "_g",
        "_theta",
        "_p",
        "_q_theta",
        "_r",
        "_theta_min",
        "_theta_max",
        "_gate2",
        "_t_prev",
        "_vz_prev",
        "_b3z_prev",
        "_u_prev",
        "rejected",
    )

    def __init__(self, config: HoverEstimatorConfig, nominal_mass_kg: float, gravity_m_s2: float) -> None:
        self._cfg = config
        self._m0 = nominal_mass_kg
        self._g = gravity_m_s2
        # theta = 1/m; d theta = -dm / m^2 maps mass noise to theta noise.
        self._q_theta = (config.mass_rate_noise_kg_s / nominal_mass_kg**2) ** 2
        self._r = config.accel_noise_m_s2**2
        self._theta_min = 1.0 / config.max_mass_kg
        self._theta_max = 1.0 / config.min_mass_kg
        self._gate2 = config.gate_sigma**2
        self.reset()

    def reset(self) -> None:
        """Back to the nominal mass and the prior uncertainty; forget the last sample."""
        self._theta = 1.0 / self._m0
        self._p = (self._cfg.initial_mass_std_kg / self._m0**2) ** 2
        self._t_prev = None
        self._vz_prev = 0.0
        self._b3z_prev = 1.0
        self._u_prev = 0.0
        self.rejected = 0

    @property
    def mass_kg(self) -> float:
        """Estimated (effective) mass, kg."""
        return 1.0 / self._theta

    @property
    def mass_std_kg(self) -> float:
        """One standard deviation of the mass estimate, kg (linearized)."""
        return math.sqrt(self._p) / (self._theta * self._theta)

    @property
    def hover_thrust_n(self) -> float:
        """Estimated thrust that holds a level hover, m g, N."""
        return self._g / self._theta

    def update(self, t_s: float, velocity_z_m_s: float, b3_z: float, thrust_n: float) -> float:
        """One filter step; returns the mass estimate, kg.

        Args:
            t_s: time of the velocity sample, s.
            velocity_z_m_s: measured r'_z (ENU up), m/s.
            b3_z: a3 . b3 of the measured attitude (cosine of the tilt).
            thrust_n: collective thrust commanded at this tick, N (acts until the next call).
        """
        t_prev = self._t_prev
        if t_prev is not None and t_s > t_prev:
            dt = t_s - t_prev
            p = self._p + self._q_theta * dt
            h = self._u_prev * 0.5 * (b3_z + self._b3z_prev)
            theta = self._theta
            innov = (velocity_z_m_s - self._vz_prev) / dt + self._g - h * theta
            s = h * h * p + self._r
            if innov * innov <= self._gate2 * s:
                k = p * h / s
                theta += k * innov
                self._theta = self._theta_min if theta < self._theta_min else (
                    self._theta_max if theta > self._theta_max else theta
                )
                p -= k * h * p
            else:
                self.rejected += 1
            self._p = p
        self._t_prev = t_s
        self._vz_prev = velocity_z_m_s
        self._b3z_prev = b3_z
        self._u_prev = thrust_n
        return 1.0 / self._theta


def hover_estimator_for(vehicle, gains) -> "HoverThrustEstimator | None":
    """The estimator a position controller uses, or ``None`` when ``[hover_estimator]`` is off."""
    if not gains.hover_estimator.enabled:
        return None
    return HoverThrustEstimator(gains.hover_estimator, vehicle.mass_kg, vehicle.gravity_m_s2)
