"""The app's mocap input: Zenoh samples -> decoded, validated :class:`~offboard.types.Pose`\\s.

Usage::

    async with MocapInput(session, "cf1") as mocap:
        async for pose in mocap:      # Pose(t_s, position_enu_m, attitude_q_enu_flu)
            ...
        print(mocap.stats())          # counts of rejected samples by reason

Pipeline per sample (on the Zenoh thread that delivers it, under one lock):

1. decode (:mod:`offboard.wire`): binary layout or ROS 2 CDR ``PoseStamped``;
   a :class:`~offboard.wire.WireError` becomes a rejection reason;
2. validate (:class:`MocapValidator`, pure): vehicle hash, capture time strictly
   increasing, position jump within ``max_speed * dt + tolerance``;
3. push the accepted pose into a bounded queue that keeps the newest (the oldest is
   dropped and counted), and wake the consumer with ``loop.call_soon_threadsafe``
   (once per wait, so a blocked loop does not pile up callbacks).

When the consumer takes a pose, one older than ``max_age_s`` behind the newest
accepted pose is skipped as stale: a consumer that fell behind gets fresh data.
Nothing in this path raises into the consumer; every bad sample is counted.
No clock is read: all times are the mocap capture times.
"""

from __future__ import annotations

import asyncio
import enum
import math
import threading
from collections import deque
from dataclasses import dataclass, field

import zenoh

from offboard.types import Pose
from offboard.wire import WireError, WireErrorKind, decode_pose, decode_pose_stamped, peek_sequence, vehicle_hash
from offboard.zenoh_config import (
    DEFAULT_KEY_PREFIX,
    Ros2Settings,
    check_distinct_keys,
    check_key_chunk,
    mocap_pose_key,
    ros2_pose_key,
)

__all__ = [
    "MocapSource",
    "RejectReason",
    "MocapValidation",
    "MocapValidator",
    "MocapStats",
    "MocapInput",
]


class MocapSource(str, enum.Enum):
    """Which payloads to subscribe to."""

    BINARY = "binary"
    ROS2 = "ros2"
    BOTH = "both"


class RejectReason(str, enum.Enum):
    """Why a received sample did not reach the consumer."""

    MALFORMED = "malformed"  # wrong size, magic, version, frame, encapsulation, string, stamp
    NOT_FINITE = "not_finite"  # NaN or inf in time, position or quaternion
    NON_UNIT_QUATERNION = "non_unit_quaternion"
    WRONG_VEHICLE = "wrong_vehicle"  # binary vehicle hash of another vehicle
    NOT_INCREASING = "not_increasing"  # capture time <= previous accepted one (+ resolution)
    OUTLIER = "outlier"  # position jump faster than max_speed_m_s
    STALE = "stale"  # taken from the queue more than max_age_s behind the newest
    QUEUE_FULL = "queue_full"  # dropped (oldest first) because the consumer lagged


_WIRE_REASON = {
    WireErrorKind.NOT_FINITE: RejectReason.NOT_FINITE,
    WireErrorKind.NON_UNIT_QUATERNION: RejectReason.NON_UNIT_QUATERNION,
}


@dataclass(frozen=True)
class MocapValidation:
    """Bounds of a plausible mocap stream.

    Attributes:
        max_speed_m_s: fastest plausible vehicle speed, m/s; a position jump larger than
            ``max_speed_m_s * dt + position_tolerance_m`` since the last accepted pose is
            an outlier.
        position_tolerance_m: jump always allowed (measurement noise, jitter), m.
        max_age_s: a queued pose older than this behind the newest accepted one is
            stale when the consumer takes it, s.
        time_resolution_s: two capture times closer than this are the same capture
            (e.g. binary and ROS copies, whose stamps differ by ns rounding), s.
        reacquire_after: after this many outliers in a row, the next sample is accepted
            as the new reference (a wrong first fix must not lock the stream out forever);
            likewise after this many capture times in a row that do not increase, the
            stream is taken to have restarted (a mocap or simulator restart resets its
            clock) and the sample starts a new stream.
        queue_size: poses buffered for a slow consumer (the newest are kept).
    """

    max_speed_m_s: float = 10.0
    position_tolerance_m: float = 0.05
    max_age_s: float = 0.1
    time_resolution_s: float = 1e-6
    reacquire_after: int = 10
    queue_size: int = 16

    def __post_init__(self) -> None:
        for name in ("max_speed_m_s", "position_tolerance_m", "max_age_s", "time_resolution_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"MocapValidation.{name} = {v} must be finite and >= 0")
        if self.reacquire_after < 1 or self.queue_size < 1:
            raise ValueError("MocapValidation.reacquire_after and queue_size must be >= 1")


class MocapValidator:
    """Pure per-stream checks on decoded poses (no I/O, no clock, not thread-safe).

    Args:
        validation: the bounds.
        expected_vehicle_hash: :func:`offboard.wire.vehicle_hash` of this vehicle; a
            binary sample carrying another non-zero hash is rejected.
    """

    def __init__(self, validation: MocapValidation, expected_vehicle_hash: int = 0) -> None:
        self.validation = validation
        self.expected_vehicle_hash = expected_vehicle_hash
        self.last_t_s: float | None = None
        self.last_position_enu_m: tuple[float, float, float] | None = None
        self.consecutive_outliers = 0
        self.consecutive_not_increasing = 0
        self.reacquired = 0
        self.restarts = 0

    def check(
        self, t_s: float, position_enu_m: tuple[float, float, float], sample_vehicle_hash: int = 0
    ) -> RejectReason | None:
        """``None`` and remember the pose if it is plausible, else the reason to drop it."""
        v = self.validation
        if sample_vehicle_hash and self.expected_vehicle_hash and sample_vehicle_hash != self.expected_vehicle_hash:
            return RejectReason.WRONG_VEHICLE
        last_t = self.last_t_s
        if last_t is not None and t_s - last_t <= v.time_resolution_s:
            # Duplicates (both formats) and reordered samples alternate with accepted
            # ones; only a run of them means the source's clock went back.
            self.consecutive_not_increasing += 1
            if self.consecutive_not_increasing <= v.reacquire_after:
                return RejectReason.NOT_INCREASING
            self.restarts += 1
            last_t = None
        self.consecutive_not_increasing = 0
        if last_t is not None:
            dt = t_s - last_t
            lx, ly, lz = self.last_position_enu_m
            x, y, z = position_enu_m
            jump2 = (x - lx) ** 2 + (y - ly) ** 2 + (z - lz) ** 2
            allowed = v.max_speed_m_s * dt + v.position_tolerance_m
            if jump2 > allowed * allowed:
                self.consecutive_outliers += 1
                if self.consecutive_outliers <= v.reacquire_after:
                    return RejectReason.OUTLIER
                self.reacquired += 1
        self.consecutive_outliers = 0
        self.last_t_s = t_s
        self.last_position_enu_m = position_enu_m
        return None


@dataclass(frozen=True)
class MocapStats:
    """A snapshot of a :class:`MocapInput`'s counters.

    Attributes:
        received: samples delivered by Zenoh (all sources).
        accepted: samples that passed decoding and validation (queued for the consumer).
        delivered: poses handed to the consumer.
        rejected: count per :class:`RejectReason` (only reasons seen are present).
        missed: binary sequence numbers never received (gaps), i.e. publisher-side dropouts
            or transport losses; not counted for ROS 2 samples, which carry no sequence.
        reacquired: times the outlier check was reset after ``reacquire_after`` outliers.
        restarts: times the stream's clock went back (``reacquire_after`` non-increasing
            capture times in a row) and a new stream was started; the queue of the old
            one is dropped, so the consumer sees the new clock from then on.
        last_error: message of the last decoding error, for diagnosis.
    """

    received: int = 0
    accepted: int = 0
    delivered: int = 0
    rejected: dict[RejectReason, int] = field(default_factory=dict)
    missed: int = 0
    reacquired: int = 0
    restarts: int = 0
    last_error: str = ""

    def rejected_count(self, reason: RejectReason) -> int:
        return self.rejected.get(reason, 0)


class MocapInput:
    """Validated mocap poses of one vehicle, as an async iterator.

    Args:
        session: an open Zenoh session (:func:`offboard.link.zenoh_session.open_session`).
        vehicle: vehicle name, one key chunk (``cf1``).
        source: binary layout, ROS 2 CDR, or both (duplicates of one capture are then
            dropped as NOT_INCREASING).
        key_prefix: first chunk(s) of the project's keys.
        ros2: where the ROS 2 stream is (only for ROS2 / BOTH).
        validation: plausibility bounds and queue size.

    Subscribes when entered (``async with``) or first iterated; :meth:`close` undeclares.
    """

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        *,
        source: MocapSource | str = MocapSource.BINARY,
        key_prefix: str = DEFAULT_KEY_PREFIX,
        ros2: Ros2Settings = Ros2Settings(),
        validation: MocapValidation = MocapValidation(),
    ) -> None:
        self.vehicle = check_key_chunk(vehicle)
        self.source = MocapSource(source)
        self.validation = validation
        self.binary_key = mocap_pose_key(key_prefix, vehicle)
        self.ros2_key = ros2_pose_key(ros2, vehicle, subscribe=True)
        check_distinct_keys(self.binary_key, self.ros2_key)
        self._session = session
        self._validator = MocapValidator(validation, vehicle_hash(vehicle))
        self._lock = threading.Lock()
        self._queue: deque[Pose] = deque()
        self._newest_t_s = -math.inf
        self._waiter: asyncio.Future | None = None
        self._received_waiters: list[tuple[int, asyncio.Future]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subscribers: list = []
        self._closed = False
        self._last_sequence: int | None = None
        self._counts = {"received": 0, "accepted": 0, "delivered": 0, "missed": 0}
        self._rejected: dict[RejectReason, int] = {}
        self._last_error = ""

    # --- lifecycle ---------------------------------------------------------------

    def start(self) -> None:
        """Declare the subscribers (idempotent); must be called from the consuming event loop."""
        if self._subscribers or self._closed:
            return
        self._loop = asyncio.get_running_loop()
        if self.source in (MocapSource.BINARY, MocapSource.BOTH):
            self._subscribers.append(self._session.declare_subscriber(self.binary_key, self._on_binary))
        if self.source in (MocapSource.ROS2, MocapSource.BOTH):
            self._subscribers.append(self._session.declare_subscriber(self.ros2_key, self._on_ros2))

    def close(self) -> None:
        """Undeclare the subscribers; a waiting consumer's iteration ends."""
        with self._lock:
            self._closed = True
            waiter, self._waiter = self._waiter, None
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers.clear()
        if waiter is not None and self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(_wake, waiter)

    async def __aenter__(self) -> "MocapInput":
        self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        self.close()

    # --- consumer side -------------------------------------------------------------

    def __aiter__(self) -> "MocapInput":
        self.start()
        return self

    async def __anext__(self) -> Pose:
        while True:
            with self._lock:
                pose = self._take_locked()
                if pose is not None:
                    return pose
                if self._closed:
                    raise StopAsyncIteration
                waiter = self._waiter = self._loop.create_future()
            await waiter

    async def next_pose(self, timeout_s: float) -> Pose:
        """The next valid pose, waiting at most ``timeout_s``.

        Raises:
            TimeoutError: no valid pose in time.
            StopAsyncIteration: the input was closed.
        """
        self.start()
        async with asyncio.timeout(timeout_s):
            return await self.__anext__()

    async def wait_until_received(self, count: int, timeout_s: float) -> None:
        """Wait until ``count`` samples have been received (accepted or rejected).

        For lockstep runs and tests: it tells that the samples sent were processed even
        when none of them reaches the consumer.

        Raises:
            TimeoutError: fewer samples arrived within ``timeout_s``.
        """
        self.start()
        with self._lock:
            if self._counts["received"] >= count:
                return
            fut = self._loop.create_future()
            self._received_waiters.append((count, fut))
        try:
            async with asyncio.timeout(timeout_s):
                await fut
        except TimeoutError:
            raise TimeoutError(
                f"{self._counts['received']} of {count} samples received within {timeout_s} s"
            ) from None
        finally:
            with self._lock:
                self._received_waiters = [(c, f) for c, f in self._received_waiters if f is not fut]

    def _take_locked(self) -> Pose | None:
        q = self._queue
        oldest_fresh = self._newest_t_s - self.validation.max_age_s
        while q:
            pose = q.popleft()
            if pose.t_s < oldest_fresh:
                self._reject_locked(RejectReason.STALE)
                continue
            self._counts["delivered"] += 1
            return pose
        return None

    def stats(self) -> MocapStats:
        """A consistent snapshot of the counters."""
        with self._lock:
            c = self._counts
            return MocapStats(
                received=c["received"],
                accepted=c["accepted"],
                delivered=c["delivered"],
                rejected=dict(self._rejected),
                missed=c["missed"],
                reacquired=self._validator.reacquired,
                restarts=self._validator.restarts,
                last_error=self._last_error,
            )

    # --- Zenoh threads ---------------------------------------------------------------

    def _on_binary(self, sample: zenoh.Sample) -> None:
        self._ingest(sample.payload.to_bytes(), binary=True)

    def _on_ros2(self, sample: zenoh.Sample) -> None:
        self._ingest(sample.payload.to_bytes(), binary=False)

    def _ingest(self, payload: bytes, *, binary: bool) -> None:
        """Decode, validate and queue one payload. Never raises (it runs on a Zenoh thread)."""
        with self._lock:
            self._counts["received"] += 1
            try:
                waiter = self._ingest_locked(payload, binary)
            except Exception as e:  # a bug here must not kill Zenoh's thread silently
                self._last_error = f"internal error: {e!r}"
                self._reject_locked(RejectReason.MALFORMED)
                waiter = None
            if self._received_waiters:  # after the outcome is counted, so a woken waiter sees it
                self._wake_received_locked()
        if waiter is not None:
            try:
                self._loop.call_soon_threadsafe(_wake, waiter)
            except RuntimeError:  # the loop was closed under us; nobody is waiting any more
                pass

    def _ingest_locked(self, payload: bytes, binary: bool) -> asyncio.Future | None:
        """Steps 1-3 of the module docstring; returns the consumer's waiter to wake, if any."""
        try:
            if binary:
                sequence = peek_sequence(payload)
                if sequence is not None:  # count gaps even if the values are bad
                    self._count_gap_locked(sequence)
                msg = decode_pose(payload)
                vhash = msg.vehicle_hash
            else:
                msg = decode_pose_stamped(payload)
                vhash = 0
        except WireError as e:
            self._last_error = str(e)
            self._reject_locked(_WIRE_REASON.get(e.kind, RejectReason.MALFORMED))
            return None
        restarts = self._validator.restarts
        reason = self._validator.check(msg.t_s, msg.position_enu_m, vhash)
        if reason is not None:
            self._reject_locked(reason)
            return None
        if self._validator.restarts != restarts:
            # A new stream: forget the old clock (staleness reference, queued poses).
            self._newest_t_s = -math.inf
            self._queue.clear()
        self._counts["accepted"] += 1
        if msg.t_s > self._newest_t_s:
            self._newest_t_s = msg.t_s
        if len(self._queue) >= self.validation.queue_size:
            self._queue.popleft()
            self._reject_locked(RejectReason.QUEUE_FULL)
        self._queue.append(msg.to_pose())
        waiter, self._waiter = self._waiter, None
        return waiter

    def _wake_received_locked(self) -> None:
        """Wake (once) every :meth:`wait_until_received` whose count is reached."""
        received = self._counts["received"]
        waiting = []
        for count, fut in self._received_waiters:
            if count > received:
                waiting.append((count, fut))
                continue
            try:
                self._loop.call_soon_threadsafe(_wake, fut)
            except RuntimeError:
                pass
        self._received_waiters = waiting

    def _count_gap_locked(self, sequence: int) -> None:
        last = self._last_sequence
        if last is not None:
            gap = (sequence - last - 1) & 0xFFFFFFFF
            if gap < 0x80000000:  # a forward jump; a backward one (reorder, restart) is not a gap
                self._counts["missed"] += gap
        if last is None or ((sequence - last) & 0xFFFFFFFF) < 0x80000000:
            self._last_sequence = sequence

    def _reject_locked(self, reason: RejectReason) -> None:
        self._rejected[reason] = self._rejected.get(reason, 0) + 1


def _wake(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)
