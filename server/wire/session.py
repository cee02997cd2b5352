"""The one place zenoh sessions are configured and opened (loopback-safe defaults, reconnection)."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

import zenoh

RECONNECT = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}
"""How often a client retries a router it lost (zenoh's default backs off to 4 s): a restarted
router has its twins, loggers and dashboards back within about a second."""
RETRY_S = 0.5
"""Period of ``open_session``'s attempts while a client's router is not up yet."""


def zenoh_config(
    *,
    mode: str | None = None,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
) -> zenoh.Config:
    """The one place zenoh sessions are configured.

    Args:
        mode: ``peer`` or ``client``; by default the file's mode, or ``peer`` without a file.
        listen: endpoints to listen on (``tcp/127.0.0.1:7447``).
        connect: routers or peers to join.
        config_file: a full zenoh JSON5 config (auth, TLS, ...); ``mode``, ``listen`` and
            ``connect`` given here still override it, and multicast scouting is only turned
            off when no file is given.
    """
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode is not None or not config_file:
        config.insert_json5("mode", json.dumps(mode or "peer"))
    if not config_file:
        # Loopback only, no multicast: tests and single-machine use must not scout the LAN.
        config.insert_json5("scouting/multicast/enabled", "false")
        # No scouting to wait for: open() returns at once instead of after 0.5 s.
        config.insert_json5("scouting/delay", "0")
    if listen or not config_file:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect or not config_file:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if config.get_json("connect/retry") == "null":  # unless the file sets its own
        config.insert_json5("connect/retry", json.dumps(RECONNECT))
    # zenoh's shared-memory transport stays on (its default): between processes on one host it
    # carries every message over 3 kB (a LAMSTF or Angstrom frame) through a 16 MB pool instead of
    # TCP. Turned off, test_load's subscribers lost samples under 50 clients. Its cost: the pool's
    # segment stays in /dev/shm after the process ends, until a later zenoh process sweeps it.
    return config


def zenoh_message(error: Exception) -> str:
    """zenoh's error text without its Rust source locations and JSON5 wrapping."""
    text = str(error)
    wrapped = re.search(r'msg: "(.*?)"', text)
    text = wrapped.group(1) if wrapped else text
    return re.sub(r" at /\S+?\.rs:\d+\.?", "", text).strip()


def config_mode(config: zenoh.Config) -> str:
    """The session mode a config opens (``peer`` when it does not say)."""
    return json.loads(config.get_json("mode")) or "peer"


def unreachable(error: Exception) -> bool:
    """A client's ``zenoh.open`` failed only because no router (or peer) answered yet."""
    return "Unable to connect" in str(error)


def open_session(config: zenoh.Config, stop: Any, on_waiting: Any = None) -> zenoh.Session | None:
    """``zenoh.open``; a client whose router is not up yet retries every ``RETRY_S`` until it is
    (``None`` if ``stop``, a ``threading.Event``, is set first).

    Args:
        on_waiting: called once, with the error, when the first attempt finds no router.

    Raises:
        zenoh.ZError: any other failure (a bad endpoint, a port in use, refused credentials
            look like "Unable to connect" and are retried).
    """
    waiting = False
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as error:
            if config_mode(config) != "client" or not unreachable(error):
                raise
            if not waiting and on_waiting is not None:
                on_waiting(error)
            waiting = True
            if stop.wait(RETRY_S):
                return None


def client_config(connect: list[str], config_file: str | None) -> zenoh.Config:
    """A client of the network: to ``connect``, or as the config file says (mode included)."""
    return zenoh_config(mode=None if config_file and not connect else "client", connect=connect, config_file=config_file)
