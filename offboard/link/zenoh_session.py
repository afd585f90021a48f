"""Open the app's Zenoh session and wait for liveliness tokens.

The settings and key expressions are pure data in :mod:`offboard.zenoh_config`
(shared with the simulator, which opens its own session in
:mod:`sitl_stub.zenoh_io`); this module only turns them into a ``zenoh.Session``.
"""

from __future__ import annotations

import asyncio

import zenoh

from offboard.zenoh_config import ZenohConfig, load_zenoh_config

__all__ = ["open_session", "open_session_from_file", "await_liveliness", "query_liveliness"]


def open_session(config: ZenohConfig) -> zenoh.Session:
    """A Zenoh session with ``config``'s mode, endpoints and scouting; Zenoh defaults otherwise.

    Raises:
        zenoh.ZError: e.g. a listen endpoint already in use.
    """
    zc = zenoh.Config()
    for path, value in config.zenoh_entries().items():
        zc.insert_json5(path, value)
    return zenoh.open(zc)


def open_session_from_file(name_or_path: str = "default") -> tuple[zenoh.Session, ZenohConfig]:
    """Load ``configs/zenoh/NAME.toml`` for the app side and open the session."""
    config = load_zenoh_config(name_or_path, role="app")
    return open_session(config), config


def query_liveliness(session: zenoh.Session, key_expr: str, timeout_s: float = 1.0) -> list[str]:
    """Keys of the liveliness tokens alive now under ``key_expr`` (blocks up to ``timeout_s``)."""
    replies = session.liveliness().get(key_expr, timeout=timeout_s)
    return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)


async def await_liveliness(session: zenoh.Session, key_expr: str, timeout_s: float) -> str:
    """Wait until a liveliness token matching ``key_expr`` is alive; return its key.

    Tokens declared before the call count (the subscription asks for history).

    Raises:
        TimeoutError: none appeared within ``timeout_s``.
    """
    loop = asyncio.get_running_loop()
    found: asyncio.Future[str] = loop.create_future()

    def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread
        if sample.kind == zenoh.SampleKind.PUT:
            key = str(sample.key_expr)
            try:
                loop.call_soon_threadsafe(_resolve, found, key)
            except RuntimeError:  # loop already closed
                pass

    sub = session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
    try:
        async with asyncio.timeout(timeout_s):
            return await found
    except TimeoutError:
        raise TimeoutError(f"no liveliness token on {key_expr!r} within {timeout_s} s") from None
    finally:
        sub.undeclare()


def _resolve(fut: asyncio.Future, value) -> None:
    if not fut.done():
        fut.set_result(value)
