"""The simulator's motion-capture system: samples the true pose, degrades it, publishes it.

The simulator calls :meth:`MocapPublisher.on_tick` every physics step with the
true pose. At ``rate_hz`` it *captures*: stamps the measurement with the tick's
time (the time the true pose is valid), adds seeded noise, dropouts and outliers,
and holds it for ``latency_s`` of simulated time before publishing it on Zenoh in
the binary layout, ROS 2 CDR, or both (:mod:`offboard.wire`). For the lockstep
loop, :attr:`MocapPublisher.next_capture_time_s` says when the next capture is due
and ``on_tick`` returns the capture times it published.

The degradation model (:class:`MocapModel`) is pure and deterministic for a seed:
every capture draws the same random numbers in the same order whatever happens to
it, so one option changing does not reshuffle the rest.

* position noise: ``N(0, position_noise_std_m**2)`` per ENU axis, m;
* attitude noise: a rotation vector ``N(0, attitude_noise_std_rad**2)`` per FLU body
  axis, applied on the body side: ``q_meas = q_true * exp(dtheta / 2)``;
* dropout (probability per capture): nothing is published (the sequence number still
  advances, as a camera system that lost the body) or, with ``dropout_as_nan``, a
  pose of NaNs is (as some drivers report an occluded body);
* outlier (probability per capture): the position jumps by ``outlier_magnitude_m`` in
  a uniformly random direction (a marker swap).

Realistic values for a Vicon/OptiTrack room: noise 0.0005 m and 0.002 rad, latency
5-10 ms, dropouts 0.1-1 %.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import zenoh

from offboard.config import ConfigError, Table, load_toml, resolve_config
from offboard.frames import quat_multiply
from offboard.types import Pose
from offboard.wire import (
    PoseMessage,
    encode_pose,
    encode_pose_stamped,
    encode_rmw_zenoh_attachment,
    vehicle_hash,
)
from offboard.zenoh_config import (
    DEFAULT_KEY_PREFIX,
    Ros2KeyFormat,
    Ros2Settings,
    check_distinct_keys,
    check_key_chunk,
    mocap_pose_key,
    ros2_pose_key,
    sim_alive_key,
)

__all__ = [
    "MocapOptions",
    "load_mocap_options",
    "Measurement",
    "MocapModel",
    "MocapPublisher",
    "MocapPublisherStats",
]

_FORMATS = ("binary", "ros2", "both")
# Tick times are sums of float steps; a capture due at 0.005 must fire on a tick at 0.004999999.
_TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class MocapOptions:
    """How the simulated mocap system samples and degrades the true pose.

    Attributes:
        rate_hz: capture rate, Hz (> 0).
        latency_s: capture-to-publish delay, simulated s (>= 0).
        position_noise_std_m: white noise std per ENU axis, m.
        attitude_noise_std_rad: white noise std of the rotation vector per FLU axis, rad.
        dropout_probability: chance that a capture is lost, in [0, 1].
        dropout_as_nan: publish a NaN pose for a lost capture instead of nothing.
        outlier_probability: chance that a capture's position jumps, in [0, 1].
        outlier_magnitude_m: size of that jump, m.
        seed: seed of the random generator (same seed, same stream).
        format: ``"binary"``, ``"ros2"`` or ``"both"``.
        ros2: ROS 2 carrier, topic and frame id (for ``ros2`` / ``both``).
    """

    rate_hz: float = 200.0
    latency_s: float = 0.0
    position_noise_std_m: float = 0.0
    attitude_noise_std_rad: float = 0.0
    dropout_probability: float = 0.0
    dropout_as_nan: bool = False
    outlier_probability: float = 0.0
    outlier_magnitude_m: float = 0.5
    seed: int = 0
    format: str = "binary"
    ros2: Ros2Settings = field(default_factory=Ros2Settings)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"MocapOptions.rate_hz = {self.rate_hz} must be > 0")
        for name in ("latency_s", "position_noise_std_m", "attitude_noise_std_rad", "outlier_magnitude_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"MocapOptions.{name} = {v} must be finite and >= 0")
        for name in ("dropout_probability", "outlier_probability"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"MocapOptions.{name} = {v} must be in [0, 1]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"MocapOptions.seed = {self.seed!r} must be an integer >= 0")
        if self.format not in _FORMATS:
            raise ValueError(f"MocapOptions.format = {self.format!r} must be one of {', '.join(_FORMATS)}")


def load_mocap_options(
    name_or_path: str | Path, *, ros2: Ros2Settings | None = None, seed: int | None = None
) -> MocapOptions:
    """Read :class:`MocapOptions` from a TOML file (a path, or a name in ``configs/mocap/``).

    Keys are the field names of :class:`MocapOptions` (``rate_hz``, ``latency_s``,
    ``position_noise_std_m``, ...), all optional; unknown keys fail. ``ros2`` (usually
    from the Zenoh config) and ``seed`` (usually from the command line) override the file.
    """
    path = resolve_config(name_or_path, "mocap")
    t = Table(load_toml(path), str(path))
    d = MocapOptions()
    file_seed = t.integer("seed", d.seed, lo=0)
    try:
        options = MocapOptions(
            rate_hz=t.number("rate_hz", d.rate_hz, lo=0.0, lo_open=True, hi=10_000.0),
            latency_s=t.number("latency_s", d.latency_s, lo=0.0, hi=10.0),
            position_noise_std_m=t.number("position_noise_std_m", d.position_noise_std_m, lo=0.0),
            attitude_noise_std_rad=t.number("attitude_noise_std_rad", d.attitude_noise_std_rad, lo=0.0),
            dropout_probability=t.number("dropout_probability", d.dropout_probability, lo=0.0, hi=1.0),
            dropout_as_nan=t.boolean("dropout_as_nan", d.dropout_as_nan),
            outlier_probability=t.number("outlier_probability", d.outlier_probability, lo=0.0, hi=1.0),
            outlier_magnitude_m=t.number("outlier_magnitude_m", d.outlier_magnitude_m, lo=0.0),
            seed=seed if seed is not None else file_seed,
            format=t.string("format", d.format, choices=_FORMATS),
            ros2=ros2 if ros2 is not None else d.ros2,
        )
    except ConfigError:
        raise  # from Table: already names the file and the key
    except ValueError as e:  # from MocapOptions' own checks
        raise ConfigError(f"{path}: {e}") from None
    t.reject_unknown()
    return options


class Measurement(NamedTuple):
    """One capture as the mocap system reports it.

    Attributes:
        t_s: capture time, s (the tick at which the true pose was sampled).
        position_enu_m: measured position, ENU, m (NaN for a NaN dropout).
        attitude_q_enu_flu: measured attitude [w, x, y, z], FLU -> ENU (NaN for a NaN dropout).
        sequence: capture counter (uint32, wraps), also counting lost captures.
        dropout: the capture was lost.
        outlier: the position carries an outlier jump.
    """

    t_s: float
    position_enu_m: tuple[float, float, float]
    attitude_q_enu_flu: tuple[float, float, float, float]
    sequence: int
    dropout: bool
    outlier: bool


class MocapModel:
    """Sampling, degradation and latency, without I/O.

    :meth:`step` is :meth:`MocapPublisher.on_tick` minus the publishing: it returns
    the measurements whose latency has elapsed at ``t_s`` (lost captures included,
    flagged), oldest first.
    """

    def __init__(self, options: MocapOptions) -> None:
        self.options = options
        self._rng = np.random.default_rng(options.seed)
        self._period_s = 1.0 / options.rate_hz
        self._next_index = 0  # next capture at index / rate_hz
        self._sequence = 0
        self._in_flight: deque[Measurement] = deque()
        self.captures = 0  # captures taken so far, lost ones included
        self._perfect = (
            options.position_noise_std_m == 0.0 and options.attitude_noise_std_rad == 0.0
            and options.dropout_probability == 0.0 and options.outlier_probability == 0.0
        )  # fmt: skip

    @property
    def next_capture_time_s(self) -> float:
        """When the next capture is due, s (captured on the first tick at or after it)."""
        return self._next_index / self.options.rate_hz

    @property
    def next_event_time_s(self) -> float:
        """Before this simulated time :meth:`step` neither captures nor releases anything, s.

        A loop may skip the ticks before it (and the pose it would build for them). It errs
        early by 1 ns, so that a tick it lets through may do nothing, but none that would
        capture or release is skipped.
        """
        t = self.next_capture_time_s - _TIME_EPS_S
        if self._in_flight:
            t = min(t, self._in_flight[0].t_s + self.options.latency_s - _TIME_EPS_S)
        return t - 1e-9

    @property
    def in_flight_capture_times_s(self) -> list[float]:
        """Capture times taken but not yet released (latency), s."""
        return [m.t_s for m in self._in_flight]

    def step(self, t_s: float, true_pose: Pose) -> list[Measurement]:
        """Capture if due at ``t_s`` (true pose valid at ``t_s``); release what is due."""
        o = self.options
        if t_s >= self.next_capture_time_s - _TIME_EPS_S:
            self._in_flight.append(self._capture(t_s, true_pose))
            self.captures += 1
            # The next capture is the first grid point after the one taken: captures stay on
            # the k / rate_hz grid (no drift), at most one per tick. The same tolerance as
            # the due test above, so a point counted as taken is never taken again (above
            # 1 kHz) and one not yet due is never skipped.
            self._next_index = math.floor((t_s + _TIME_EPS_S) * o.rate_hz) + 1
        released = []
        while self._in_flight and self._in_flight[0].t_s + o.latency_s <= t_s + _TIME_EPS_S:
            released.append(self._in_flight.popleft())
        return released

    def _capture(self, t_s: float, true_pose: Pose) -> Measurement:
        o = self.options
        seq = self._sequence
        self._sequence = (seq + 1) & 0xFFFFFFFF
        if self._perfect:
            # no noise and no faults: the draws below would be unused, and nothing else reads this
            # generator, so skipping them changes no output (they cost ~5 us per capture)
            px, py, pz = true_pose.position_enu_m
            qw, qx, qy, qz = true_pose.attitude_q_enu_flu
            return Measurement(float(t_s), (float(px), float(py), float(pz)),
                               (float(qw), float(qx), float(qy), float(qz)), seq, False, False)  # fmt: skip
        # Fixed draws per capture, used or not: determinism independent of the branches.
        u_dropout, u_outlier = self._rng.random(2)
        normals = self._rng.standard_normal(9)
        if u_dropout < o.dropout_probability:
            nan = math.nan
            return Measurement(t_s, (nan, nan, nan), (nan, nan, nan, nan), seq, True, False)
        outlier = u_outlier < o.outlier_probability
        p = np.asarray(true_pose.position_enu_m, dtype=float) + o.position_noise_std_m * normals[0:3]
        if outlier:
            direction = normals[6:9] / max(float(np.linalg.norm(normals[6:9])), 1e-12)
            p = p + o.outlier_magnitude_m * direction
        q = np.asarray(true_pose.attitude_q_enu_flu, dtype=float)
        if o.attitude_noise_std_rad > 0.0:
            dtheta = o.attitude_noise_std_rad * normals[3:6]
            angle = float(np.linalg.norm(dtheta))
            axis = dtheta / angle if angle > 0.0 else dtheta
            dq = np.concatenate(([math.cos(0.5 * angle)], math.sin(0.5 * angle) * axis))
            q = quat_multiply(q, dq)
            q = q / np.linalg.norm(q)
        return Measurement(
            float(t_s),
            (float(p[0]), float(p[1]), float(p[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            seq,
            False,
            outlier,
        )


@dataclass(frozen=True)
class MocapPublisherStats:
    """Counters of a :class:`MocapPublisher`.

    Attributes:
        captures: captures taken (including lost ones).
        published: captures put on Zenoh (each counted once, whatever the format).
        dropouts: captures lost (published as NaN with ``dropout_as_nan``, else not at all).
        outliers: captures published with an outlier jump.
    """

    captures: int = 0
    published: int = 0
    dropouts: int = 0
    outliers: int = 0


class MocapPublisher:
    """Publishes the simulated mocap stream of one vehicle on Zenoh.

    Declares the publishers and the liveliness token ``<prefix>/<vehicle>/alive/sim``
    at construction; :meth:`close` undeclares them.

    Args:
        session: an open Zenoh session (:func:`sitl_stub.zenoh_io.open_session`).
        vehicle_name: one key chunk, e.g. ``cf1``.
        options: rate, latency, noise, faults, format.
        key_prefix: first chunk(s) of the project's keys.
    """

    def __init__(
        self,
        session: zenoh.Session,
        vehicle_name: str,
        options: MocapOptions = MocapOptions(),
        key_prefix: str = DEFAULT_KEY_PREFIX,
    ) -> None:
        self.vehicle_name = check_key_chunk(vehicle_name)
        self.options = options
        self.model = MocapModel(options)
        self.binary_key = mocap_pose_key(key_prefix, vehicle_name)
        self.ros2_key = ros2_pose_key(options.ros2, vehicle_name, subscribe=False)
        check_distinct_keys(self.binary_key, self.ros2_key)
        self.alive_key = sim_alive_key(key_prefix, vehicle_name)
        self._vehicle_hash = vehicle_hash(vehicle_name)
        self._publishers: list[tuple[str, zenoh.Publisher]] = []
        if options.format in ("binary", "both"):
            self._publishers.append(("binary", session.declare_publisher(self.binary_key)))
        if options.format in ("ros2", "both"):
            self._publishers.append(("ros2", session.declare_publisher(self.ros2_key)))
        # rmw_zenoh drops samples without its attachment; its GID only has to be stable.
        self._gid = hashlib.blake2b(self.ros2_key.encode(), digest_size=16).digest()
        self._rmw_attachment = options.ros2.key_format is Ros2KeyFormat.RMW_ZENOH
        self._token: zenoh.LivelinessToken | None = session.liveliness().declare_token(self.alive_key)
        self._published = self._dropouts = self._outliers = 0

    @property
    def next_capture_time_s(self) -> float:
        """When the next capture is due, simulated s."""
        return self.model.next_capture_time_s

    @property
    def next_event_time_s(self) -> float:
        """Before this simulated time :meth:`on_tick` publishes nothing and takes no capture, s
        (:attr:`MocapModel.next_event_time_s`)."""
        return self.model.next_event_time_s

    @property
    def has_subscribers(self) -> bool:
        """Whether some subscriber matches every stream this publisher sends."""
        return bool(self._publishers) and all(p.matching_status.matching for _, p in self._publishers)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block until every stream has a matching subscriber (or ``timeout_s`` passes).

        Lets a lockstep simulator start only once the app listens, so no capture is lost
        to discovery. Returns whether all streams are matched.
        """
        deadline_s = time.monotonic() + timeout_s
        for _, pub in self._publishers:
            matched = threading.Event()
            listener = pub.declare_matching_listener(lambda status: status.matching and matched.set())
            try:
                if not pub.matching_status.matching and not matched.wait(max(0.0, deadline_s - time.monotonic())):
                    return False
            finally:
                listener.undeclare()
        return True

    def on_tick(self, t_s: float, true_pose: Pose) -> list[float]:
        """Advance to simulated time ``t_s`` with the true pose valid then.

        Returns:
            The capture times (s) of the measurements published in this call, oldest first
            (a lost capture is not in it unless it was published as NaN).
        """
        released = self.model.step(t_s, true_pose)
        sent = []
        for m in released:
            if m.dropout:
                self._dropouts += 1
                if not self.options.dropout_as_nan:
                    continue
            elif m.outlier:
                self._outliers += 1
            self._publish(m)
            sent.append(m.t_s)
        return sent

    def _publish(self, m: Measurement) -> None:
        for kind, pub in self._publishers:
            if kind == "binary":
                msg = PoseMessage(m.t_s, m.position_enu_m, m.attitude_q_enu_flu, m.sequence, self._vehicle_hash)
                pub.put(encode_pose(msg, check=not m.dropout))
            else:
                payload = encode_pose_stamped(
                    m.t_s, m.position_enu_m, m.attitude_q_enu_flu, self.options.ros2.frame_id, check=not m.dropout
                )
                if self._rmw_attachment:
                    stamp_ns = round(m.t_s * 1e9)
                    pub.put(payload, attachment=encode_rmw_zenoh_attachment(m.sequence, stamp_ns, self._gid))
                else:
                    pub.put(payload)
        self._published += 1

    def stats(self) -> MocapPublisherStats:
        return MocapPublisherStats(self.model.captures, self._published, self._dropouts, self._outliers)

    @property
    def dropouts(self) -> int:
        """Captures lost so far (``stats().dropouts``, without building the stats)."""
        return self._dropouts

    def close(self) -> None:
        """Undeclare the liveliness token and the publishers (idempotent)."""
        token, self._token = self._token, None
        if token is not None:
            token.undeclare()
        for _, pub in self._publishers:
            pub.undeclare()
        self._publishers.clear()
