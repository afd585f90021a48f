"""Zenoh session settings and key expressions, as pure data (no zenoh import).

Why here and not in ``offboard/link``: the app (``offboard.link``) and the
simulator (``sitl_stub``) must agree on the configuration shape and on every key
expression, but ``sitl_stub`` may not import ``offboard.link`` (DESIGN.md). So the
agreement lives in this pure module, next to :mod:`offboard.wire`; each side opens
its own session from it (:mod:`offboard.link.zenoh_session`,
:mod:`sitl_stub.zenoh_io`, a few lines each).

Keys (``prefix`` defaults to ``offboard``, see DESIGN.md):

* ``<prefix>/<vehicle>/mocap/pose`` -- poses in the binary layout of :mod:`offboard.wire`.
* ``<prefix>/<vehicle>/alive/sim`` -- liveliness token of a running simulator.
* ROS 2 ``geometry_msgs/msg/PoseStamped`` on a ROS topic (default
  ``/<vehicle>/mocap/pose``), keyed as one of the two ROS 2 / Zenoh carriers does:

  - ``rmw_zenoh``: ``<domain_id>/<topic without leading and trailing '/'>/<DDS type>/<type hash>``,
    e.g. ``0/cf1/mocap/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3...``
    (rmw_zenoh_cpp ``liveliness_utils.cpp``, ``TopicInfo``; docs/design.md). Subscribers
    use ``*`` for the hash, so Humble's ``TypeHashNotSupported`` matches too.
  - ``ros2dds`` (zenoh-bridge-ros2dds): the topic without its leading ``/``, prefixed with
    the bridge's ``namespace`` when that is not ``/``, e.g. ``cf1/mocap/pose``
    (zenoh-plugin-ros2dds ``ros2_utils.rs``, ``ros2_name_to_key_expr``).

The TOML file (``configs/zenoh/default.toml``) has common keys at the top and a
``[app]`` and a ``[sim]`` table for the endpoints of each side; see
:func:`load_zenoh_config`.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path

from offboard.config import ConfigError, Table, load_toml, resolve_config
from offboard.wire import ROS2_POSE_STAMPED_DDS_TYPE, ROS2_POSE_STAMPED_TYPE_HASH

__all__ = [
    "SessionMode",
    "Ros2KeyFormat",
    "Ros2Settings",
    "ZenohConfig",
    "DEFAULT_KEY_PREFIX",
    "DEFAULT_ENDPOINT",
    "load_zenoh_config",
    "check_key_chunk",
    "check_key_prefix",
    "mocap_pose_key",
    "sim_alive_key",
    "ros2_topic_for",
    "ros2_pose_key",
    "check_distinct_keys",
]

DEFAULT_KEY_PREFIX = "offboard"
#: Where the simulator listens and the app connects by default (loopback only).
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_FORBIDDEN_IN_KEYS = set("*$?#")


class SessionMode(str, enum.Enum):
    """Zenoh's ``mode``: peers talk directly; a router joins machines; a client needs a router."""

    PEER = "peer"
    CLIENT = "client"
    ROUTER = "router"


class Ros2KeyFormat(str, enum.Enum):
    """How a ROS 2 topic is mapped to a Zenoh key (see the module docstring)."""

    RMW_ZENOH = "rmw_zenoh"
    ROS2DDS = "ros2dds"


@dataclass(frozen=True)
class Ros2Settings:
    """Where the ROS 2 ``PoseStamped`` mocap stream lives.

    Attributes:
        key_format: the carrier (rmw_zenoh or zenoh-bridge-ros2dds).
        domain_id: ``ROS_DOMAIN_ID`` (rmw_zenoh keys start with it).
        bridge_namespace: zenoh-bridge-ros2dds ``namespace`` setting, ``/`` = none.
        topic_template: ROS topic name, ``{vehicle}`` replaced by the vehicle name;
            e.g. ``/vrpn_mocap/{vehicle}/pose`` for the ``vrpn_mocap`` driver.
        frame_id: ``header.frame_id`` the simulator writes (the app accepts any).
    """

    key_format: Ros2KeyFormat = Ros2KeyFormat.RMW_ZENOH
    domain_id: int = 0
    bridge_namespace: str = "/"
    topic_template: str = "/{vehicle}/mocap/pose"
    frame_id: str = "map"

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"ros2.domain_id: {self.domain_id} is outside [0, 232]")
        if not self.bridge_namespace.startswith("/"):
            raise ConfigError(f"ros2.bridge_namespace: {self.bridge_namespace!r} must start with '/'")
        if not self.topic_template.startswith("/"):
            raise ConfigError(f"ros2.topic_template: {self.topic_template!r} must start with '/'")
        try:
            self.topic_template.format(vehicle="v")
        except (KeyError, IndexError, ValueError) as e:
            raise ConfigError(
                f"ros2.topic_template: {self.topic_template!r} may use only the placeholder {{vehicle}} ({e!r})"
            ) from None


@dataclass(frozen=True)
class ZenohConfig:
    """One side's Zenoh session settings.

    Attributes:
        mode: peer (default), client or router.
        listen_endpoints: endpoints this session listens on, e.g. ``tcp/127.0.0.1:7447``.
        connect_endpoints: endpoints this session connects to (retried until up in peer mode).
        router_endpoints: extra routers to connect to, for multi-machine labs
            (e.g. ``tcp/192.168.1.10:7447`` where ``zenohd`` runs); empty on one laptop.
        multicast_scouting: UDP multicast discovery (off: only the endpoints above are used,
            so tests and a forgotten simulator never cross-talk).
        gossip_scouting: peers tell each other of peers they know (Zenoh's default, on).
        key_prefix: first chunk(s) of every project key, ``offboard`` by default.
        ros2: where the ROS 2 pose stream is (:class:`Ros2Settings`).
    """

    mode: SessionMode = SessionMode.PEER
    listen_endpoints: tuple[str, ...] = ()
    connect_endpoints: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    router_endpoints: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip_scouting: bool = True
    key_prefix: str = DEFAULT_KEY_PREFIX
    ros2: Ros2Settings = field(default_factory=Ros2Settings)

    def __post_init__(self) -> None:
        check_key_prefix(self.key_prefix)
        for name in ("listen_endpoints", "connect_endpoints", "router_endpoints"):
            for ep in getattr(self, name):
                _check_endpoint(ep, name)

    def zenoh_entries(self) -> dict[str, str]:
        """Zenoh configuration as ``{path: JSON5 value}``, for ``zenoh.Config.insert_json5``.

        Only the keys set here; everything else keeps Zenoh's defaults.
        """
        connect = list(dict.fromkeys(self.connect_endpoints + self.router_endpoints))
        return {
            "mode": json.dumps(self.mode.value),
            "listen/endpoints": json.dumps(list(self.listen_endpoints)),
            "connect/endpoints": json.dumps(connect),
            "scouting/multicast/enabled": json.dumps(self.multicast_scouting),
            "scouting/gossip/enabled": json.dumps(self.gossip_scouting),
        }

    @staticmethod
    def loopback_pair(port: int, key_prefix: str = DEFAULT_KEY_PREFIX) -> tuple["ZenohConfig", "ZenohConfig"]:
        """``(listener, connector)`` settings for two sessions on ``tcp/127.0.0.1:port`` (tests, SITL)."""
        ep = f"tcp/127.0.0.1:{port}"
        return (
            ZenohConfig(listen_endpoints=(ep,), connect_endpoints=(), key_prefix=key_prefix),
            ZenohConfig(listen_endpoints=(), connect_endpoints=(ep,), key_prefix=key_prefix),
        )


def _check_endpoint(ep: str, name: str) -> None:
    proto, sep, rest = ep.partition("/")
    if not sep or not proto or not rest:
        raise ConfigError(f"{name}: {ep!r} is not a Zenoh endpoint like 'tcp/127.0.0.1:7447'")


def check_key_chunk(chunk: str, what: str = "vehicle name") -> str:
    """``chunk`` if it is one non-empty Zenoh key chunk (no ``/``, no ``* $ ? #``)."""
    if not chunk or "/" in chunk or _FORBIDDEN_IN_KEYS & set(chunk):
        raise ConfigError(f"{what} {chunk!r} must be non-empty without '/', '*', '$', '?', '#'")
    return chunk


def check_key_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid non-wildcard key (chunks joined by single ``/``)."""
    if not prefix or prefix.startswith("/") or prefix.endswith("/") or "//" in prefix:
        raise ConfigError(f"key_prefix {prefix!r} must be non-empty, without leading, trailing or double '/'")
    for chunk in prefix.split("/"):
        check_key_chunk(chunk, "key_prefix chunk")
    return prefix


def mocap_pose_key(key_prefix: str, vehicle: str) -> str:
    """``<prefix>/<vehicle>/mocap/pose``: binary-layout poses of one vehicle."""
    return f"{check_key_prefix(key_prefix)}/{check_key_chunk(vehicle)}/mocap/pose"


def sim_alive_key(key_prefix: str, vehicle: str) -> str:
    """``<prefix>/<vehicle>/alive/sim``: liveliness token of the simulator of one vehicle."""
    return f"{check_key_prefix(key_prefix)}/{check_key_chunk(vehicle)}/alive/sim"


def ros2_topic_for(ros2: Ros2Settings, vehicle: str) -> str:
    """The ROS 2 topic name of ``vehicle``'s mocap poses, e.g. ``/cf1/mocap/pose``."""
    return ros2.topic_template.format(vehicle=check_key_chunk(vehicle))


def ros2_pose_key(ros2: Ros2Settings, vehicle: str, *, subscribe: bool) -> str:
    """The Zenoh key carrying ``geometry_msgs/msg/PoseStamped`` on ``vehicle``'s topic.

    Args:
        ros2: carrier and names.
        vehicle: vehicle name (one key chunk).
        subscribe: True for a subscriber (rmw_zenoh type hash is ``*``), False for a
            publisher (the Iron+ RIHS01 hash of PoseStamped).
    """
    topic = ros2_topic_for(ros2, vehicle).strip("/")
    if not topic or "//" in topic:
        raise ConfigError(f"ros2 topic {ros2_topic_for(ros2, vehicle)!r} is not a valid ROS name")
    if ros2.key_format is Ros2KeyFormat.ROS2DDS:
        ns = ros2.bridge_namespace.strip("/")
        return f"{ns}/{topic}" if ns else topic
    type_hash = "*" if subscribe else ROS2_POSE_STAMPED_TYPE_HASH
    return f"{ros2.domain_id}/{topic}/{ROS2_POSE_STAMPED_DDS_TYPE}/{type_hash}"


def check_distinct_keys(binary_key: str, ros2_key: str) -> None:
    """Fail if the binary and ROS 2 streams would share a key (``*`` matches one chunk).

    E.g. key prefix ``offboard`` with a zenoh-bridge-ros2dds namespace ``/offboard`` and
    topic ``/{vehicle}/mocap/pose`` puts CDR and binary payloads on the same key.
    """
    a, b = binary_key.split("/"), ros2_key.split("/")
    if len(a) == len(b) and all(x == y or "*" in (x, y) for x, y in zip(a, b)):
        raise ConfigError(
            f"the ROS 2 key {ros2_key!r} overlaps the binary pose key {binary_key!r}; "
            "change ros2.topic_template, ros2.bridge_namespace or key_prefix"
        )


def load_zenoh_config(name_or_path: str | Path = "default", role: str = "app") -> ZenohConfig:
    """Load ``configs/zenoh/NAME.toml`` (or a path) for ``role`` ``"app"`` or ``"sim"``.

    Top-level keys: ``mode``, ``multicast_scouting``, ``gossip_scouting``,
    ``key_prefix``, ``router_endpoints``; table ``[ros2]``; tables ``[app]`` and
    ``[sim]`` with ``listen_endpoints`` and ``connect_endpoints``. Unknown keys fail.
    """
    if role not in ("app", "sim"):
        raise ConfigError(f"role {role!r} must be 'app' or 'sim'")
    path = resolve_config(name_or_path, "zenoh")
    raw = load_toml(path)
    source = str(path)
    # Endpoint lists are taken out before the Table reads the scalars (Table has no
    # list-of-strings reader); unknown keys still fail in reject_unknown.
    routers = _take_endpoints(raw, "router_endpoints", source, "")
    sides: dict[str, tuple[list[str], list[str]]] = {}
    for side in ("app", "sim"):
        if side in raw:
            sub = raw.pop(side)
            if not isinstance(sub, dict):
                raise ConfigError(f"{source}: {side}: expected a table, got {sub!r}")
            sub = dict(sub)
            listen = _take_endpoints(sub, "listen_endpoints", source, side)
            connect = _take_endpoints(sub, "connect_endpoints", source, side)
            Table(sub, source, side).reject_unknown()
            sides[side] = (listen, connect)
    t = Table(raw, source)
    mode = SessionMode(t.string("mode", "peer", choices=tuple(m.value for m in SessionMode)))
    multicast = t.boolean("multicast_scouting", False)
    gossip = t.boolean("gossip_scouting", True)
    prefix = t.string("key_prefix", DEFAULT_KEY_PREFIX)
    ros2 = Ros2Settings()
    if t.has("ros2"):
        r = t.table("ros2")
        ros2 = _wrap(
            r,
            lambda: Ros2Settings(
                key_format=Ros2KeyFormat(
                    r.string("key_format", "rmw_zenoh", choices=tuple(f.value for f in Ros2KeyFormat))
                ),
                domain_id=r.integer("domain_id", 0, lo=0, hi=232),
                bridge_namespace=r.string("bridge_namespace", "/"),
                topic_template=r.string("topic_template", "/{vehicle}/mocap/pose"),
                frame_id=r.string("frame_id", "map"),
            ),
        )
        r.reject_unknown()
    t.reject_unknown()
    default = ([], [DEFAULT_ENDPOINT]) if role == "app" else ([DEFAULT_ENDPOINT], [])
    listen, connect = sides.get(role, default)
    return _wrap(
        t,
        lambda: ZenohConfig(
            mode=mode,
            listen_endpoints=tuple(listen),
            connect_endpoints=tuple(connect),
            router_endpoints=tuple(routers),
            multicast_scouting=multicast,
            gossip_scouting=gossip,
            key_prefix=prefix,
            ros2=ros2,
        ),
    )


def _take_endpoints(raw: dict, key: str, source: str, prefix: str) -> list[str]:
    """Remove ``key`` from ``raw`` and return it as a checked list of endpoint strings."""
    name = f"{prefix}.{key}" if prefix else key
    v = raw.pop(key, [])
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{source}: {name}: expected a list of endpoint strings, got {v!r}")
    for ep in v:
        _check_endpoint(ep, f"{source}: {name}")
    return v


def _wrap(t: Table, build):
    """Re-raise a ConfigError from a dataclass check with the file name in front."""
    try:
        return build()
    except ConfigError as e:
        raise ConfigError(f"{t.source}: {e}") from None
