"""Zenoh telemetry: one key scheme, one config builder, one codec (CONVENTIONS.md 11).

Keys under ``maglev/<twin-id>/``: ``state`` (one JSON message per frame, column-wise, ``seq``
numbering samples without gaps), ``events`` (applied commands, faults, rig switches, run
changes), ``snapshot`` (a queryable answering with the latest full state) and the liveliness
token ``maglev/<twin-id>`` while the twin runs; ``info`` (a queryable answering with the twin's
announcement: rig, sim time, URLs; ``server.network``). Publishers use congestion control DROP: a slow
or dead subscriber never stalls the twin.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson
import zenoh

if TYPE_CHECKING:  # annotations only: `log` and `dashboard` start without the twin's numerics
    from server.runtime import Batch, Runtime

log = logging.getLogger(__name__)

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


# ---------------------------------------------------------------------------------------- codec
def encode_state(batch: Batch) -> bytes:
    """A frame's samples as the ``state`` JSON message (NaN becomes null)."""
    columns = np.ascontiguousarray(batch.block.data.T)
    return orjson.dumps(
        {
            "twin": batch.twin_id, "rig": batch.rig, "run": batch.run_id, "seq": batch.seq,
            "t": batch.block.t_s, "channels": dict(zip(batch.block.channels, columns)),
            "units": batch.units, "wall_t0": batch.wall_t0, "speed": batch.speed,
        },
        option=orjson.OPT_SERIALIZE_NUMPY,
    )


def decode_state(payload: bytes) -> dict[str, Any]:
    """Inverse of ``encode_state``: lists of floats, with None where a value was NaN."""
    return orjson.loads(payload)


@dataclass
class Frame:
    """One decoded ``state`` message."""

    twin: str
    run: str
    rig: str
    seq: int
    t: np.ndarray  # (n,) sim time, s
    names: tuple[str, ...]
    data: np.ndarray  # (n, len(names)) float64, NaN where the wire had null
    units: dict[str, str]
    wall_t0: float | None
    received_ns: int
    speed: float = 1.0  # pacing of these samples; 0: stepped while paused (all due at wall_t0)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def column_set(self) -> tuple[tuple[str, str], ...]:
        return tuple((name, self.units.get(name, "")) for name in self.names)


def parse_frame(data: dict[str, Any], key: str, received_ns: int) -> Frame:
    """Check and unpack a decoded ``state`` message.

    Raises:
        ValueError: a field is missing, a value is not a number (or null), or the columns do
            not match ``t`` in length.
    """
    try:
        t = list(data["t"])
        columns = dict(data["channels"])
        seq = data["seq"]
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"not a state message: {error!r}") from None
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise ValueError(f"bad seq {seq!r}")
    for name, column in columns.items():
        if not isinstance(column, list) or len(column) != len(t):
            raise ValueError(f"channel {name!r} does not match t in length")
        if not all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in column):
            raise ValueError(f"channel {name!r} holds a value that is not a number or null")
    try:  # None -> NaN; anything that is not a number is refused here, before it reaches a file
        times = np.array(t, dtype=float)
        values = np.array(list(columns.values()), dtype=float).T.reshape(len(t), len(columns))
    except (TypeError, ValueError) as error:
        raise ValueError(f"non-numeric value: {error}") from None
    wall_t0, speed = data.get("wall_t0"), data.get("speed", 1.0)
    return Frame(
        twin=str(data.get("twin") or twin_from_key(key)), run=str(data.get("run") or ""), rig=str(data.get("rig") or ""),
        seq=seq, t=times, names=tuple(columns), data=values, units=dict(data.get("units") or {}),
        wall_t0=float(wall_t0) if isinstance(wall_t0, int | float) and not isinstance(wall_t0, bool) else None,
        received_ns=received_ns,
        speed=float(speed) if isinstance(speed, int | float) and not isinstance(speed, bool) and speed >= 0 else 1.0,
    )


def encode(data: Any) -> bytes:
    """Events and snapshots: JSON with numpy support, NaN as null."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)


class ZenohTelemetry:
    """Publishes a runtime over zenoh: a runtime listener plus queryables and a token.

    Args:
        runtime: the live twin.
        session: an open session (``zenoh_config``, ``open_session``); closed by ``close``.
        describe: the twin's announcement for ``maglev/<twin-id>/info`` (``server.network``);
            none: the twin is not announced.
    """

    def __init__(self, runtime: Runtime, session: zenoh.Session, describe: Any = None) -> None:
        from server.network import Announcer

        self.runtime = runtime
        twin = runtime.twin_id
        self.session = session
        json_encoding = zenoh.Encoding.APPLICATION_JSON
        drop = zenoh.CongestionControl.DROP
        # Keep every declared entity referenced: undeclared on garbage collection otherwise.
        self._state = self.session.declare_publisher(state_key(twin), encoding=json_encoding, congestion_control=drop)
        self._events = self.session.declare_publisher(events_key(twin), encoding=json_encoding, congestion_control=drop)
        self._snapshot = self.session.declare_queryable(snapshot_key(twin), self._answer_snapshot)
        self._announcer = Announcer(self.session, twin, describe) if describe is not None else None
        self._token = self.session.liveliness().declare_token(liveliness_key(twin))  # last: announced once it answers
        self.published = 0
        runtime.add_listener(self)

    def _answer_snapshot(self, query: zenoh.Query) -> None:
        with query:  # a Query kept alive would make the caller wait for its timeout
            try:
                snapshot = {**self.runtime.latest(), "status": self.runtime.status()}
                query.reply(snapshot_key(self.runtime.twin_id), encode(snapshot), encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception:
                log.exception("snapshot query failed")

    def on_samples(self, batch: Batch) -> None:
        self._state.put(encode_state(batch))
        self.published += len(batch.block)

    def on_event(self, event: dict[str, Any]) -> None:
        self._events.put(encode(event))

    def close(self) -> None:
        """Stop publishing, drop the token (subscribers see it vanish) and close the session."""
        self.runtime.remove_listener(self)
        if self._announcer is not None:
            self._announcer.close()
        for entity in (self._token, self._snapshot, self._state, self._events):
            try:
                entity.undeclare()
            except Exception:
                pass
        self.session.close()
