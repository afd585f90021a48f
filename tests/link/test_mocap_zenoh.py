"""Simulator mocap -> Zenoh (loopback) -> app mocap input, with real sessions.

Every test uses its own free TCP port and a unique key prefix, so tests run in
parallel and beside a running simulator. Results are awaited with bounded
timeouts, never slept for; no assertion is about wall-clock timing.
"""

from __future__ import annotations

import asyncio
import functools
import math
import socket
import uuid

import numpy as np
import pytest
import zenoh

from offboard.config import ConfigError
from offboard.frames import quat_conjugate, quat_from_yaw, quat_multiply
from offboard.link.mocap import MocapInput, MocapValidation, MocapValidator, RejectReason
from offboard.link.zenoh_session import await_liveliness, open_session, query_liveliness
from offboard.types import Pose
from offboard.wire import (
    ROS2_POSE_STAMPED_TYPE_HASH,
    PoseMessage,
    decode_rmw_zenoh_attachment,
    encode_pose,
    vehicle_hash,
)
from offboard.zenoh_config import (
    Ros2KeyFormat,
    Ros2Settings,
    ZenohConfig,
    load_zenoh_config,
    mocap_pose_key,
    ros2_pose_key,
    sim_alive_key,
)
from sitl_stub import zenoh_io
from sitl_stub.mocap import MocapModel, MocapOptions, MocapPublisher, load_mocap_options

TIMEOUT_S = 10.0  # bound on every wait; the tests normally finish far sooner
VEHICLE = "cf1"


def async_test(fn):
    """Run an async test in a fresh event loop (pytest-asyncio is not a dependency)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        return asyncio.run(asyncio.wait_for(fn(*args, **kwargs), 6 * TIMEOUT_S))

    return wrapper


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def link():
    """(sim session, app session, key prefix) connected on a fresh loopback port."""
    prefix = f"test-{uuid.uuid4().hex}"
    sim_cfg, app_cfg = ZenohConfig.loopback_pair(_free_port(), key_prefix=prefix)
    sim = zenoh_io.open_session(sim_cfg)
    app = open_session(app_cfg)
    yield sim, app, prefix
    app.close()
    sim.close()


def truth(t_s: float) -> Pose:
    """A vehicle flying a 1 m circle at 1 rad/s, facing along its path."""
    return Pose(
        t_s,
        np.array([math.cos(t_s), math.sin(t_s), 1.0 + 0.1 * t_s]),
        quat_from_yaw(t_s + 0.5 * math.pi),
    )


def hover(t_s: float) -> Pose:
    return Pose(t_s, np.array([0.5, -0.25, 1.0]), quat_from_yaw(0.3))


def _start(pub: MocapPublisher, mocap: MocapInput) -> None:
    mocap.start()
    assert pub.wait_for_subscribers(TIMEOUT_S), "the app's subscriber was never matched"


def _ticks(duration_s: float, dt_s: float = 0.001):
    """Physics ticks as a simulator makes them: accumulated float steps."""
    t = 0.0
    for _ in range(int(round(duration_s / dt_s))):
        yield t
        t += dt_s


async def _lockstep(pub: MocapPublisher, mocap: MocapInput, duration_s: float, world=truth, dt_s=0.001):
    """Run the simulator; after each publishing tick await exactly the poses it sent."""
    sent_all, got = [], []
    for t in _ticks(duration_s, dt_s):
        sent = pub.on_tick(t, world(t))
        for _ in sent:
            got.append(await mocap.next_pose(TIMEOUT_S))
        sent_all += sent
    return sent_all, got


# --- binary path -------------------------------------------------------------------


@async_test
async def test_binary_poses_arrive_in_order_with_their_capture_stamps(link):
    sim, app, prefix = link
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(rate_hz=200.0), key_prefix=prefix)
    async with MocapInput(app, VEHICLE, key_prefix=prefix) as mocap:
        _start(pub, mocap)
        sent, got = await _lockstep(pub, mocap, duration_s=0.5)
        stats = mocap.stats()
    pub.close()
    # GIVEN 0.5 s at 200 Hz THEN 100 captures on the 5 ms grid, all delivered, in order
    assert len(sent) == 100
    np.testing.assert_allclose(np.diff(sent), 0.005, atol=1.5e-3)
    assert [p.t_s for p in got] == sent
    for p in got:  # perfect mocap: the true pose at the capture time
        np.testing.assert_allclose(p.position_enu_m, truth(p.t_s).position_enu_m, atol=1e-12)
        np.testing.assert_allclose(p.attitude_q_enu_flu, truth(p.t_s).attitude_q_enu_flu, atol=1e-12)
    assert (stats.received, stats.accepted, stats.delivered, stats.rejected, stats.missed) == (100, 100, 100, {}, 0)


@async_test
async def test_noise_statistics_match_the_configured_std(link):
    sim, app, prefix = link
    sigma_p, sigma_a = 0.004, 0.01
    options = MocapOptions(rate_hz=200.0, position_noise_std_m=sigma_p, attitude_noise_std_rad=sigma_a, seed=11)
    pub = MocapPublisher(sim, VEHICLE, options, key_prefix=prefix)
    async with MocapInput(app, VEHICLE, key_prefix=prefix) as mocap:
        _start(pub, mocap)
        sent, got = await _lockstep(pub, mocap, duration_s=15.0, world=hover, dt_s=0.005)
    pub.close()
    n = len(got)
    assert n == len(sent) == 3000
    true = hover(0.0)
    dp = np.array([p.position_enu_m for p in got]) - true.position_enu_m
    # attitude error as a body-frame rotation vector: 2 * vec(q_true^-1 * q_meas) (small angles)
    q_err = np.array([quat_multiply(quat_conjugate(true.attitude_q_enu_flu), p.attitude_q_enu_flu) for p in got])
    q_err *= np.sign(q_err[:, :1])
    da = 2.0 * q_err[:, 1:]
    # THEN per-axis std within 8 % (std of a sample std is ~1.3 % for n = 3000) and zero mean
    np.testing.assert_allclose(dp.std(axis=0), sigma_p, rtol=0.08)
    np.testing.assert_allclose(da.std(axis=0), sigma_a, rtol=0.08)
    assert np.all(np.abs(dp.mean(axis=0)) < 4 * sigma_p / math.sqrt(n))
    assert np.all(np.abs(da.mean(axis=0)) < 4 * sigma_a / math.sqrt(n))
    # and the axes are uncorrelated
    assert np.all(np.abs(np.corrcoef(dp.T) - np.eye(3)) < 0.08)


@async_test
async def test_dropouts_and_outliers_are_counted_by_reason(link):
    sim, app, prefix = link
    options = MocapOptions(
        rate_hz=200.0,
        position_noise_std_m=0.001,
        dropout_probability=0.05,
        outlier_probability=0.05,
        outlier_magnitude_m=0.5,
        seed=3,
    )
    pub = MocapPublisher(sim, VEHICLE, options, key_prefix=prefix)
    big_queue = MocapValidation(queue_size=10_000, max_age_s=1e9)
    async with MocapInput(app, VEHICLE, key_prefix=prefix, validation=big_queue) as mocap:
        _start(pub, mocap)
        for t in _ticks(5.0):
            pub.on_tick(t, truth(t))
        sim_stats = pub.stats()
        await mocap.wait_until_received(sim_stats.published, TIMEOUT_S)
        stats = mocap.stats()
        delivered = [await mocap.next_pose(TIMEOUT_S) for _ in range(stats.accepted)]
    pub.close()
    # GIVEN 1000 captures with 5 % dropouts and 5 % outliers (seeded)
    assert sim_stats.captures == 1000
    assert 20 < sim_stats.dropouts < 90 and 20 < sim_stats.outliers < 90
    assert sim_stats.published == sim_stats.captures - sim_stats.dropouts
    # THEN each lost capture is a sequence gap, each outlier a rejection, nothing else is lost
    assert stats.received == sim_stats.published
    assert stats.missed == sim_stats.dropouts
    assert stats.rejected == {RejectReason.OUTLIER: sim_stats.outliers}
    assert stats.accepted == sim_stats.published - sim_stats.outliers
    for p in delivered:  # what got through is the truth plus small noise
        assert np.linalg.norm(p.position_enu_m - truth(p.t_s).position_enu_m) < 0.01


@async_test
async def test_nan_dropouts_are_rejected_as_not_finite(link):
    sim, app, prefix = link
    options = MocapOptions(rate_hz=200.0, dropout_probability=0.1, dropout_as_nan=True, seed=5)
    pub = MocapPublisher(sim, VEHICLE, options, key_prefix=prefix)
    async with MocapInput(app, VEHICLE, key_prefix=prefix, validation=MocapValidation(queue_size=10_000)) as mocap:
        _start(pub, mocap)
        for t in _ticks(2.0):
            pub.on_tick(t, truth(t))
        sim_stats = pub.stats()
        await mocap.wait_until_received(sim_stats.published, TIMEOUT_S)
        stats = mocap.stats()
    pub.close()
    assert sim_stats.published == sim_stats.captures == 400 and sim_stats.dropouts > 10
    assert stats.rejected == {RejectReason.NOT_FINITE: sim_stats.dropouts}
    assert stats.missed == 0
    assert "nan" in stats.last_error


@async_test
async def test_latency_delays_publication_not_the_capture_stamp(link):
    sim, app, prefix = link
    latency_s = 0.02
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(rate_hz=100.0, latency_s=latency_s), key_prefix=prefix)
    async with MocapInput(app, VEHICLE, key_prefix=prefix) as mocap:
        _start(pub, mocap)
        got, first_publish_tick = [], None
        for t in _ticks(0.5):
            due = pub.next_capture_time_s
            sent = pub.on_tick(t, truth(t))
            # a capture is taken on the first tick at or after next_capture_time_s
            if t >= due - 1e-9:
                assert pub.next_capture_time_s > t
            for capture_t in sent:
                # released on the first tick at least latency_s after the capture
                assert capture_t + latency_s <= t + 1e-9
                assert capture_t + latency_s > t - 0.001 - 1e-9
                first_publish_tick = t if first_publish_tick is None else first_publish_tick
                pose = await mocap.next_pose(TIMEOUT_S)
                got.append(pose)
                # THEN the pose carries the capture time and the truth of that time
                assert pose.t_s == capture_t
                np.testing.assert_allclose(pose.position_enu_m, truth(capture_t).position_enu_m, atol=1e-12)
    # the capture at t = 0 is first published 20 ticks later; the last 2 captures are in flight
    assert first_publish_tick == pytest.approx(latency_s, abs=1e-9)
    assert len(got) == 50 - 2
    assert len(pub.model.in_flight_capture_times_s) == 2
    pub.close()


# --- ROS 2 CDR path ------------------------------------------------------------------


@async_test
async def test_ros2_rmw_zenoh_poses_arrive_with_the_rmw_attachment(link):
    sim, app, prefix = link
    ros2 = Ros2Settings(domain_id=7, topic_template=f"/{prefix}/{{vehicle}}/pose")
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(format="ros2", ros2=ros2), key_prefix=prefix)
    assert pub.ros2_key == f"7/{prefix}/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/{ROS2_POSE_STAMPED_TYPE_HASH}"
    raw: asyncio.Queue = asyncio.Queue()
    loop = asyncio.get_running_loop()
    spy = app.declare_subscriber(
        ros2_pose_key(ros2, VEHICLE, subscribe=True),
        lambda s: loop.call_soon_threadsafe(raw.put_nowait, (str(s.key_expr), s.attachment.to_bytes())),
    )
    async with MocapInput(app, VEHICLE, source="ros2", key_prefix=prefix, ros2=ros2) as mocap:
        _start(pub, mocap)
        sent, got = await _lockstep(pub, mocap, duration_s=0.1)
    pub.close()
    assert len(sent) == 20
    assert [p.t_s for p in got] == pytest.approx(sent, abs=1e-9)  # stamps are whole ns
    for p in got:
        np.testing.assert_allclose(p.position_enu_m, truth(p.t_s).position_enu_m, atol=1e-6)
        np.testing.assert_allclose(p.attitude_q_enu_flu, truth(p.t_s).attitude_q_enu_flu, atol=1e-6)
    key, attachment = await asyncio.wait_for(raw.get(), TIMEOUT_S)
    spy.undeclare()
    assert key == pub.ros2_key
    seq, stamp_ns, gid = decode_rmw_zenoh_attachment(attachment)
    assert (seq, stamp_ns, len(gid)) == (0, 0, 16)


@async_test
async def test_ros2_bridge_key_format_and_both_formats_give_each_capture_once(link):
    sim, app, prefix = link
    ros2 = Ros2Settings(key_format=Ros2KeyFormat.ROS2DDS, bridge_namespace=f"/{prefix}/ros")
    assert ros2_pose_key(ros2, VEHICLE, subscribe=True) == f"{prefix}/ros/cf1/mocap/pose"
    # a bridge namespace equal to the key prefix would put both formats on one key
    clash = Ros2Settings(key_format=Ros2KeyFormat.ROS2DDS, bridge_namespace=f"/{prefix}")
    with pytest.raises(ConfigError, match="overlaps the binary pose key"):
        MocapInput(app, VEHICLE, source="both", key_prefix=prefix, ros2=clash)
    with pytest.raises(ConfigError, match="overlaps the binary pose key"):
        MocapPublisher(sim, VEHICLE, MocapOptions(format="both", ros2=clash), key_prefix=prefix)
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(format="both", ros2=ros2), key_prefix=prefix)
    async with MocapInput(app, VEHICLE, source="both", key_prefix=prefix, ros2=ros2) as mocap:
        _start(pub, mocap)
        sent, got = await _lockstep(pub, mocap, duration_s=0.1)
        await mocap.wait_until_received(2 * len(sent), TIMEOUT_S)
        stats = mocap.stats()
    pub.close()
    # THEN every capture arrives twice (binary + CDR) and is delivered once
    assert [p.t_s for p in got] == pytest.approx(sent, abs=1e-9)
    assert stats.received == 2 * len(sent) == 40
    assert stats.rejected == {RejectReason.NOT_INCREASING: len(sent)}


# --- robustness and liveliness -----------------------------------------------------


@async_test
async def test_garbage_and_foreign_samples_are_counted_and_never_reach_the_consumer(link):
    sim, app, prefix = link
    key = mocap_pose_key(prefix, VEHICLE)
    good = PoseMessage(1.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), 0, vehicle_hash(VEHICLE))
    foreign = good._replace(t_s=1.5, sequence=1, vehicle_hash=vehicle_hash("other"))
    pub = sim.declare_publisher(key)
    async with MocapInput(app, VEHICLE, key_prefix=prefix) as mocap:
        listener_ok = asyncio.Event()
        loop = asyncio.get_running_loop()
        ml = pub.declare_matching_listener(lambda st: st.matching and loop.call_soon_threadsafe(listener_ok.set))
        if not pub.matching_status.matching:
            await asyncio.wait_for(listener_ok.wait(), TIMEOUT_S)
        ml.undeclare()
        for payload in (b"garbage", b"OBPS" + b"\x00" * 76, encode_pose(foreign), encode_pose(good)):
            pub.put(payload)
        await mocap.wait_until_received(4, TIMEOUT_S)
        pose = await mocap.next_pose(TIMEOUT_S)
        stats = mocap.stats()
    pub.undeclare()
    assert pose.t_s == 1.0
    assert stats.rejected == {RejectReason.MALFORMED: 2, RejectReason.WRONG_VEHICLE: 1}


@async_test
async def test_the_simulator_liveliness_token_can_be_awaited_and_queried(link):
    sim, app, prefix = link
    key = sim_alive_key(prefix, VEHICLE)
    assert key == f"{prefix}/cf1/alive/sim"
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(), key_prefix=prefix)
    assert await await_liveliness(app, key, TIMEOUT_S) == key
    assert query_liveliness(app, f"{prefix}/*/alive/sim", timeout_s=TIMEOUT_S) == [key]
    pub.close()
    pub.close()  # idempotent: a second close (e.g. from a finally) must not raise
    with pytest.raises(TimeoutError, match="no liveliness token"):
        await await_liveliness(app, sim_alive_key(prefix, "nobody"), timeout_s=0.2)


@async_test
async def test_a_slow_consumer_gets_the_newest_poses(link):
    sim, app, prefix = link
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(rate_hz=200.0), key_prefix=prefix)
    validation = MocapValidation(queue_size=4, max_age_s=0.008)
    async with MocapInput(app, VEHICLE, key_prefix=prefix, validation=validation) as mocap:
        _start(pub, mocap)
        for t in _ticks(0.1):  # 20 captures while nobody reads
            pub.on_tick(t, truth(t))
        await mocap.wait_until_received(20, TIMEOUT_S)
        newest = [await mocap.next_pose(TIMEOUT_S)]
        stats = mocap.stats()
    pub.close()
    # 16 dropped as the queue filled; of the 4 kept (0.080-0.095 s), the 2 older than 8 ms behind the newest are
    # stale, so the consumer gets the capture at 0.090 s next (then 0.095 s).
    assert stats.rejected == {RejectReason.QUEUE_FULL: 16, RejectReason.STALE: 2}
    assert newest[0].t_s == pytest.approx(0.090, abs=1.5e-3)


# --- pure parts ----------------------------------------------------------------------


def test_the_mocap_model_is_deterministic_for_a_seed():
    options = MocapOptions(
        position_noise_std_m=0.01, attitude_noise_std_rad=0.01, dropout_probability=0.1, outlier_probability=0.1
    )

    def run(seed):
        model = MocapModel(MocapOptions(**{**options.__dict__, "seed": seed}))
        return [m for t in _ticks(1.0) for m in model.step(t, truth(t))]

    a, b, c = run(1), run(1), run(2)
    assert len(a) == 200
    assert a == b
    assert a != c


def test_the_mocap_model_takes_each_grid_point_once_near_its_tolerance():
    """GIVEN ticks that land a fraction of a nanosecond before a capture grid point (accumulated
    float steps), at 5 kHz, and a long tick 3 ns before the next grid point at 200 Hz
    WHEN the model steps through them
    THEN each grid point is captured once: no second capture of a point already taken, and
    no point skipped because the tick before it was close to it."""

    def captures(rate_hz, ticks):
        model = MocapModel(MocapOptions(rate_hz=rate_hz))
        return [m.t_s for t in ticks for m in model.step(t, hover(t))]

    # grid 0, 0.2, 0.4 ms: the tick at 0.3 ms must not capture 0.2 ms again
    assert captures(5000.0, [0.0, 0.0002 - 5e-10, 0.0003, 0.0004]) == [0.0, 0.0002 - 5e-10, 0.0004]
    # grid 0, 5, 10 ms: the late capture of 5 ms (taken at 10 ms - 3 ns) must not skip 10 ms
    assert captures(200.0, [0.0, 0.01 - 3e-9, 0.0101]) == [0.0, 0.01 - 3e-9, 0.0101]


def test_validator_rejects_time_going_back_and_implausible_jumps_then_reacquires():
    v = MocapValidator(MocapValidation(max_speed_m_s=1.0, position_tolerance_m=0.01, reacquire_after=2))
    assert v.check(1.0, (0.0, 0.0, 0.0)) is None
    assert v.check(1.0, (0.0, 0.0, 0.0)) is RejectReason.NOT_INCREASING
    assert v.check(0.5, (0.0, 0.0, 0.0)) is RejectReason.NOT_INCREASING
    assert v.check(1.1, (0.105, 0.0, 0.0)) is None  # 1 m/s * 0.1 s + 0.01 m allows 0.11 m
    assert v.check(1.2, (5.0, 0.0, 0.0)) is RejectReason.OUTLIER
    assert v.check(1.3, (5.0, 0.0, 0.0)) is RejectReason.OUTLIER
    assert v.check(1.4, (5.0, 0.0, 0.0)) is None  # third in a row: accepted as the new reference
    assert v.reacquired == 1
    assert v.check(1.5, (5.05, 0.0, 0.0)) is None


def test_zenoh_config_file_and_key_checks():
    app, sim = load_zenoh_config("default", "app"), load_zenoh_config("default", "sim")
    assert app.connect_endpoints == sim.listen_endpoints == ("tcp/127.0.0.1:7447",)
    assert app.listen_endpoints == sim.connect_endpoints == ()
    assert app.zenoh_entries()["scouting/multicast/enabled"] == "false"
    assert app.key_prefix == "offboard" and app.ros2.key_format is Ros2KeyFormat.RMW_ZENOH
    assert mocap_pose_key("offboard", "cf1") == "offboard/cf1/mocap/pose"
    for bad in ("", "a/b", "a*", "x$"):
        with pytest.raises(ConfigError, match="vehicle name"):
            mocap_pose_key("offboard", bad)
    with pytest.raises(ConfigError, match="key_prefix"):
        ZenohConfig(key_prefix="/offboard")
    with pytest.raises(ConfigError, match="not a Zenoh endpoint"):
        ZenohConfig(connect_endpoints=("127.0.0.1:7447",))


def test_zenoh_config_file_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('mode = "peer"\n[app]\nlisten_endpoints = "tcp/127.0.0.1:1"\n')
    with pytest.raises(ConfigError, match=r"app\.listen_endpoints: expected a list"):
        load_zenoh_config(bad)
    bad.write_text('mdoe = "peer"\n')
    with pytest.raises(ConfigError, match="mdoe: unknown key"):
        load_zenoh_config(bad)
    bad.write_text('[ros2]\ndomain_id = 999\n')
    with pytest.raises(ConfigError, match="ros2.domain_id"):
        load_zenoh_config(bad)
    bad.write_text('[sim]\nlisten_endpoints = ["127.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match=r"sim\.listen_endpoints: '127.0.0.1:7447' is not a Zenoh endpoint"):
        load_zenoh_config(bad, "sim")
    # a topic template with another placeholder fails at load, not later as a KeyError
    bad.write_text('[ros2]\ntopic_template = "/{robot}/pose"\n')
    with pytest.raises(ConfigError, match="ros2.topic_template"):
        load_zenoh_config(bad)


def test_a_listen_port_in_use_fails_loudly():
    port = _free_port()
    listener, _ = ZenohConfig.loopback_pair(port)
    first = open_session(listener)
    try:
        with pytest.raises(zenoh.ZError, match="Address already in use"):
            open_session(listener)
    finally:
        first.close()


def test_mocap_options_file(tmp_path):
    f = tmp_path / "vicon.toml"
    f.write_text("rate_hz = 100.0\nlatency_s = 0.008\nposition_noise_std_m = 0.0005\nformat = 'both'\nseed = 4\n")
    o = load_mocap_options(f)
    assert (o.rate_hz, o.latency_s, o.position_noise_std_m, o.format, o.seed) == (100.0, 0.008, 0.0005, "both", 4)
    assert load_mocap_options(f, seed=9).seed == 9
    f.write_text("rate_hz = 100.0\nlatncy_s = 0.008\n")
    with pytest.raises(ConfigError, match="latncy_s: unknown key"):
        load_mocap_options(f)
    f.write_text("dropout_probability = 1.5\n")
    with pytest.raises(ConfigError, match="dropout_probability"):
        load_mocap_options(f)
    with pytest.raises(ValueError, match="rate_hz"):
        MocapOptions(rate_hz=0.0)
    # a bad value names the file once and the key; a negative seed is refused up front
    f.write_text("rate_hz = -5.0\n")
    with pytest.raises(ConfigError) as e:
        load_mocap_options(f)
    assert str(e.value).count(str(f)) == 1 and "rate_hz" in str(e.value)
    f.write_text("seed = -1\n")
    with pytest.raises(ConfigError, match="seed"):
        load_mocap_options(f)
    with pytest.raises(ValueError, match="seed"):
        MocapOptions(seed=-1)


def test_validator_starts_a_new_stream_when_the_clock_goes_back_for_good():
    """GIVEN a stream at t = 100 s WHEN its source restarts at t = 0 THEN the first
    reacquire_after samples are rejected as not increasing, the next starts a new stream
    (counted), and the stream goes on from the new clock; a lone duplicate never does."""
    v = MocapValidator(MocapValidation(reacquire_after=3))
    assert v.check(100.0, (0.0, 0.0, 1.0)) is None
    assert v.check(100.0, (0.0, 0.0, 1.0)) is RejectReason.NOT_INCREASING  # a duplicate ...
    assert v.check(100.005, (0.0, 0.0, 1.0)) is None  # ... between good samples: no restart
    for t in (0.005, 0.010, 0.015):
        assert v.check(t, (0.0, 0.0, 1.0)) is RejectReason.NOT_INCREASING
    assert v.restarts == 0
    assert v.check(0.020, (0.0, 0.0, 1.0)) is None
    assert v.restarts == 1
    assert v.check(0.025, (0.0, 0.0, 1.0)) is None


@async_test
async def test_a_restarted_simulator_is_followed_after_a_few_rejected_samples(link):
    """GIVEN poses delivered up to t = 0.2 s WHEN the publisher restarts its clock at 0
    THEN after reacquire_after rejections the new stream's poses arrive, none is lost as
    stale against the old clock, and stats count one restart."""
    sim, app, prefix = link
    validation = MocapValidation(reacquire_after=5)
    pub = MocapPublisher(sim, VEHICLE, MocapOptions(rate_hz=200.0), key_prefix=prefix)
    async with MocapInput(app, VEHICLE, key_prefix=prefix, validation=validation) as mocap:
        _start(pub, mocap)
        await _lockstep(pub, mocap, duration_s=0.2, world=hover)
        pub.close()
        pub = MocapPublisher(sim, VEHICLE, MocapOptions(rate_hz=200.0), key_prefix=prefix)
        assert pub.wait_for_subscribers(TIMEOUT_S)
        sent = []
        for t in _ticks(0.1):
            sent += pub.on_tick(t, hover(t))
        await mocap.wait_until_received(40 + len(sent), TIMEOUT_S)
        got = [await mocap.next_pose(TIMEOUT_S) for _ in range(len(sent) - 5)]
        stats = mocap.stats()
    pub.close()
    # The restarted stream's first five captures (t = 0 .. 0.02 s) are not increasing
    # after 0.195 s; the sixth starts the new stream.
    assert stats.rejected_count(RejectReason.NOT_INCREASING) == 5
    assert stats.restarts == 1
    assert stats.rejected_count(RejectReason.STALE) == 0
    assert [p.t_s for p in got] == sent[5:]


def test_bundled_mocap_configs_load():
    """GIVEN the bundled configs/mocap files THEN each loads by name; perfect is noise-free."""
    perfect, vicon = load_mocap_options("perfect"), load_mocap_options("vicon")
    assert (perfect.position_noise_std_m, perfect.dropout_probability, perfect.latency_s) == (0.0, 0.0, 0.0)
    assert vicon.position_noise_std_m > 0 and 0 < vicon.dropout_probability < 0.05
