"""The MCAP sink: one file (one more per ``--resume``) that Foxglove and PlotJuggler open.

A channel per (twin, rig, model version, column set) on topic ``/maglev/<twin>/state`` with a
jsonschema schema and the channel metadata ``twin``, ``rig``, ``rig_version`` (the rig's model
version, ``Frame.version``: ``"1"``, or ``""`` from an older twin) and ``units`` (a JSON object,
channel -> unit); a change of version mid-run opens a new channel. One JSON message per sample
``{"seq", "t", "run", <channel>: value}`` (null where NaN). ``log_time`` is the receive time,
``publish_time`` the sample's due wall time (``wall_t0`` plus its sim-time offset in the frame).
Events on ``/maglev/<twin>/events``. Flushed every ``MCAP_FLUSH_S`` by closing its chunk; the
summary (and a ``maglev-twin log`` metadata record) is written on close.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import orjson
from mcap.writer import Writer

from server.tools.logger.layout import Stream
from server.wire.messages import Frame

# An MCAP is flushed by closing its chunk: every frame would cost ~400 bytes of chunk index a
# chunk in the writer's memory (75 MB an hour); every 0.1 s is 15 MB an hour.
MCAP_FLUSH_S = 0.1
MCAP_CHUNK_BYTES = 256 * 1024  # upper bound of a chunk between flushes


class McapSink:
    """One MCAP file: a JSON channel per (twin, rig, model version, column set), events per twin. ``out`` is
    ``--out`` or, on resume, the next part beside it (``run.1.mcap``)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.files = [out]
        self._file = open(out, "wb")
        self._writer = Writer(self._file, chunk_size=MCAP_CHUNK_BYTES)
        self._writer.start(profile="", library="maglev-twin log")
        self._channels: dict[tuple[str, str, str, tuple[tuple[str, str], ...]], int] = {}
        self._event_channels: dict[str, int] = {}
        self._event_schema: int | None = None
        self._sequence: dict[int, int] = {}

    def _state_channel(self, stream: Stream) -> int:
        key = (stream.twin, stream.rig, stream.version, stream.column_set)
        if key not in self._channels:
            properties: dict[str, Any] = {
                "seq": {"type": "integer", "description": "sample number of the twin run"},
                "t": {"type": "number", "description": "simulated time, s"},
                "run": {"type": "string", "description": "id of the twin run (changes on restart)"},
            }
            for name, unit in stream.column_set:
                properties[name] = {"type": ["number", "null"], "description": f"unit {unit}; null where NaN"}
            schema = {
                "title": f"maglev.{stream.rig}.state", "type": "object", "properties": properties,
                "required": ["seq", "t", *(name for name, _ in stream.column_set)],
            }
            schema_id = self._writer.register_schema(
                name=f"maglev.{stream.rig or 'unknown'}.state.{len(self._channels) + 1}", encoding="jsonschema",
                data=json.dumps(schema).encode(),
            )
            metadata = {"twin": stream.twin, "rig": stream.rig, "rig_version": stream.version, "units": json.dumps(dict(stream.column_set))}
            self._channels[key] = self._writer.register_channel(
                topic=f"/maglev/{stream.twin}/state", message_encoding="json", schema_id=schema_id, metadata=metadata,
            )
        return self._channels[key]

    def open_stream(self, stream: Stream) -> None:
        stream.handle = self._state_channel(stream)
        stream.target = f"{self.out} /maglev/{stream.twin}/state"

    def close_stream(self, stream: Stream) -> None:
        pass

    def _next_sequence(self, channel: int) -> int:
        n = self._sequence.get(channel, 0)
        self._sequence[channel] = n + 1
        return n & 0xFFFFFFFF

    def write(self, stream: Stream, frame: Frame) -> None:
        channel = stream.handle
        times = frame.t.tolist()
        t0 = times[0] if times else 0.0
        for i, (t, row) in enumerate(zip(times, frame.data.tolist())):
            message: dict[str, Any] = {"seq": frame.seq + i, "t": t, "run": frame.run}
            message.update(zip(frame.names, row))  # orjson writes NaN as null
            publish_ns = frame.received_ns
            if frame.wall_t0 is not None and math.isfinite(t - t0):
                publish_ns = round((frame.wall_t0 + ((t - t0) / frame.speed if frame.speed else 0.0)) * 1e9)
                if not 0 <= publish_ns < 2**64:
                    publish_ns = frame.received_ns
            self._writer.add_message(
                channel_id=channel, log_time=frame.received_ns, data=orjson.dumps(message),
                publish_time=publish_ns, sequence=self._next_sequence(channel),
            )

    def event(self, twin: str, event: dict[str, Any], received_ns: int) -> None:
        if self._event_schema is None:
            schema = {"title": "maglev.event", "type": "object", "description": "an applied command, fault, rig or run change"}
            self._event_schema = self._writer.register_schema(
                name="maglev.event", encoding="jsonschema", data=json.dumps(schema).encode()
            )
        if twin not in self._event_channels:
            self._event_channels[twin] = self._writer.register_channel(
                topic=f"/maglev/{twin}/events", message_encoding="json", schema_id=self._event_schema,
                metadata={"twin": twin},
            )
        channel = self._event_channels[twin]
        wall = event.get("wall_time")
        publish_ns = received_ns
        if isinstance(wall, int | float) and math.isfinite(wall) and 0 <= wall * 1e9 < 2**64:
            publish_ns = round(wall * 1e9)
        self._writer.add_message(
            channel_id=channel, log_time=received_ns, data=orjson.dumps(event),
            publish_time=publish_ns, sequence=self._next_sequence(channel),
        )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def flush(self) -> None:
        flush = getattr(self._writer, "flush", None)  # mcap >= 1.2: closes the open chunk
        if flush is not None:
            flush()
        else:
            self._file.flush()  # completed chunks only: the writer holds the open one

    def close(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._file.close()
