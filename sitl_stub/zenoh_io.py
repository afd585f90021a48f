"""The simulator's own Zenoh session opener (sitl_stub may not import offboard.link).

Same settings as the app (:class:`offboard.zenoh_config.ZenohConfig`, the pure
shared contract); the ``[sim]`` table of ``configs/zenoh/*.toml`` gives its endpoints.
"""

from __future__ import annotations

import zenoh

from offboard.zenoh_config import ZenohConfig, load_zenoh_config

__all__ = ["open_session", "open_session_from_file"]


def open_session(config: ZenohConfig) -> zenoh.Session:
    """A Zenoh session with ``config``'s mode, endpoints and scouting; Zenoh defaults otherwise."""
    zc = zenoh.Config()
    for path, value in config.zenoh_entries().items():
        zc.insert_json5(path, value)
    return zenoh.open(zc)


def open_session_from_file(name_or_path: str = "default") -> tuple[zenoh.Session, ZenohConfig]:
    """Load ``configs/zenoh/NAME.toml`` for the simulator side and open the session."""
    config = load_zenoh_config(name_or_path, role="sim")
    return open_session(config), config
