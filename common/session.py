"""Zenoh session set-up shared by every process (services, launcher, CLI, tests).

Defaults follow ARCHITECTURE.md: client mode connecting to ``tcp/127.0.0.1:7447``, multicast
scouting off. A Zenoh JSON5 config file (``--zenoh-config FILE`` or ``ZENOH_CONFIG``) is passed
through untouched, for TLS, authentication and access control; only an explicitly given
``--connect`` / ``--mode`` is layered on top of it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

import zenoh

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("client", "peer", "router")
_log_initialised = False


def _init_zenoh_logging() -> None:
    global _log_initialised
    if not _log_initialised:
        # Zenoh's own (Rust) log stays quiet unless RUST_LOG asks for more.
        zenoh.init_log_from_env_or("error")
        _log_initialised = True


def make_config(mode: str | None = None, connect: Sequence[str] | None = None,
                listen: Sequence[str] | None = None, config_file: str | None = None
                ) -> zenoh.Config:
    """Build a zenoh.Config.

    Without a config file: `mode` (default client), `connect` (default the local router unless
    in router mode), `listen`, multicast scouting off. With a config file (argument or the
    ZENOH_CONFIG environment variable): the file as written, plus only what is passed explicitly.
    """
    config_file = config_file or os.environ.get("ZENOH_CONFIG") or None
    if mode is not None and mode not in MODES:
        raise ValueError(f"zenoh mode {mode!r}: expected one of {', '.join(MODES)}")
    if config_file:
        conf = zenoh.Config.from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        mode = mode or "client"
        if connect is None and mode != "router":
            connect = [DEFAULT_ENDPOINT]
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return conf


def open_session(mode: str | None = None, connect: Sequence[str] | None = None,
                 listen: Sequence[str] | None = None, config_file: str | None = None
                 ) -> zenoh.Session:
    """Open a Zenoh session with `make_config`'s rules."""
    _init_zenoh_logging()
    return zenoh.open(make_config(mode, connect, listen, config_file))


def open_router(listen: Sequence[str] = (DEFAULT_ENDPOINT,), config_file: str | None = None
                ) -> zenoh.Session:
    """A Zenoh router as a Python session (no zenohd binary needed)."""
    return open_session(mode="router", connect=None, listen=listen, config_file=config_file)
