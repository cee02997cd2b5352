"""The messages on the wire: the ``state`` frame (``Batch`` out, ``Frame`` in), events and
snapshots, the announcement, and the JSON Schemas of the ``io/`` messages. NaN travels as null."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from server.wire.keys import twin_from_key

if TYPE_CHECKING:  # a logger decodes frames without loading the twin's numerics
    from twin.simulator import SampleBlock


@dataclass(frozen=True)
class Batch:
    """One frame's samples as handed to listeners.

    Attributes:
        twin_id: the twin's name (zenoh key segment).
        rig: rig name.
        run_id: random id of this runtime's life; a new id means the twin restarted.
        seq: runtime-wide number of the first sample (no gaps across rig switches and resets).
        block: the samples (``block.seq`` is the simulator's own tick number).
        units: channel -> SI unit.
        wall_t0: Unix time at which the first sample was due in real time, s.
        speed: simulated s per wall-clock s while these samples were paced; 0 when they were
            not paced (stepped while paused): then every sample carries ``wall_t0``.
        rig_version: the rig's model version (``RigInfo.version``).
    """

    twin_id: str
    rig: str
    run_id: str
    seq: int
    block: SampleBlock
    units: dict[str, str]
    wall_t0: float
    speed: float = 1.0
    rig_version: str = ""


MAX_BATCH_SAMPLES = 1000
"""Most samples in one batch handed to listeners (a long step or a catch-up frame is cut)."""
MAX_BATCH_BYTES = 200_000
"""Budget of one batch as JSON: a wide rig (65 channels x 1000 samples is 1.5 MB) is cut into
more, smaller pieces, so that no zenoh message grows beyond ~200 kB."""
JSON_NUMBER_BYTES = 24
"""Bytes of one float in the state message's JSON (orjson: up to 17 digits, sign, exponent, comma)."""


def batch_rows(n_channels: int) -> int:
    """Samples per piece for ``n_channels`` channels (plus ``t``) within ``MAX_BATCH_BYTES``."""
    return max(1, min(MAX_BATCH_SAMPLES, MAX_BATCH_BYTES // (JSON_NUMBER_BYTES * (n_channels + 1))))


def split_batch(batch: Batch, size: int) -> list[Batch]:
    """``batch`` cut into pieces of at most ``size`` samples, each with its own seq and wall_t0."""
    n = len(batch.block)
    if n <= size:
        return [batch]
    t = batch.block.t_s
    return [
        replace(
            batch,
            seq=batch.seq + start,
            block=replace(batch.block, seq=batch.block.seq + start, t_s=batch.block.t_s[start:start + size], data=batch.block.data[start:start + size]),
            wall_t0=batch.wall_t0 + ((t[start] - t[0]) / batch.speed if batch.speed else 0.0),
        )
        for start in range(0, n, size)
    ]


def encode_state(batch: Batch) -> bytes:
    """A frame's samples as the ``state`` JSON message (NaN becomes null)."""
    columns = np.ascontiguousarray(batch.block.data.T)
    return orjson.dumps(
        {
            "twin": batch.twin_id, "rig": batch.rig, "run": batch.run_id, "seq": batch.seq,
            "t": batch.block.t_s, "channels": dict(zip(batch.block.channels, columns)),
            "units": batch.units, "wall_t0": batch.wall_t0, "speed": batch.speed, "version": batch.rig_version,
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
    version: str = ""  # the rig's model version; "" from a twin older than the field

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
        received_ns=received_ns, version=str(data.get("version") or ""),
        speed=float(speed) if isinstance(speed, int | float) and not isinstance(speed, bool) and speed >= 0 else 1.0,
    )


def event_message(*, twin: str, rig: str, run: str, kind: str, tick: int, t_s: float, seq: int, data: dict[str, Any],
                  wall_time: float) -> dict[str, Any]:
    """One ``events`` message (``server.wire.schemas.EVENT``): an applied command, a fault or
    alarm change, a rig switch, a run change. ``seq``: the sample it applies at; ``t``: its
    simulated time, s; ``wall_time``: Unix time it was published, s."""
    return {"twin": twin, "rig": rig, "run": run, "kind": kind, "tick": tick, "t": t_s, "seq": seq, "data": data, "wall_time": wall_time}


def encode(data: Any) -> bytes:
    """Events and snapshots: JSON with numpy support, NaN as null."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)


ANNOUNCED = ("twin_id", "run", "rig", "rig_version", "mode", "sim_time_s", "running", "speed", "realtime_factor", "fault", "faults", "alarms")
"""The ``GET /api/twin`` fields a twin announces, besides its URLs."""


def announcement(status: dict[str, Any], urls: dict[str, Any]) -> dict[str, Any]:
    """What a twin answers on ``maglev/<twin-id>/info``: its status fields (``ANNOUNCED``) and
    ``api_url``, ``dashboard_url`` (None without a dashboard), ``token_required`` (writes and
    the dashboard need the bearer token, which is never announced), ``hostname`` and ``pid``."""
    return {**{name: status.get(name) for name in ANNOUNCED}, **urls}
