"""Every zenoh key of the project, ``maglev/<twin-id>/...``.

- ``maglev/<twin-id>``: the liveliness token, held while the twin runs;
- ``state``: one JSON message per frame, column-wise, ``seq`` numbering samples without gaps;
- ``events``: applied commands, faults, rig switches, run changes;
- ``snapshot``: a queryable answering with the latest full state;
- ``info``: a queryable answering with the twin's announcement (``server.wire.discovery``);
- ``io/sensors``, ``io/actuators``, ``io/spec``: mode ``external`` (``server.live.external_io``).
"""

from __future__ import annotations

import re

PREFIX = "maglev"
TWIN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A twin id is one zenoh key segment, the same in every key: ``maglev/<twin-id>/...``."""


def state_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}/state"


def events_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}/events"


def snapshot_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}/snapshot"


def liveliness_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}"


def twin_from_key(key: str) -> str:
    """``maglev/<twin>/state`` -> ``<twin>``."""
    parts = str(key).split("/")
    return parts[1] if len(parts) > 1 else ""


def info_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}/info"


def io_key(twin_id: str, leaf: str) -> str:
    """``leaf``: ``sensors``, ``actuators`` or ``spec``."""
    return f"{PREFIX}/{twin_id}/io/{leaf}"


EVERYTHING = f"{PREFIX}/**"
"""Every key of every twin (the recorder's default)."""
ALL_TWINS = f"{PREFIX}/*"
"""Every twin's liveliness token (discovery, the router's join/leave lines)."""
ALL_INFO = f"{PREFIX}/*/info"
"""Every twin's announcement queryable."""
