"""``maglev-twin log``: a zenoh subscriber that records every sample it receives.

It subscribes to ``<key>`` (default ``maglev/**``) and keeps the messages whose key ends in
``/state`` (a frame of samples, column-wise, see ``server.wire.messages.encode_state``) or
``/events``. The zenoh callback only decodes and queues; the main thread writes files.

Streams. Samples are written per stream: one twin run with one column set. A new stream starts
for another twin, for a restart of the twin (a new ``run`` id, where ``seq`` starts again) and
for a new column set (after a rig switch). A rig switch that keeps the column set stays in the
same stream: ``seq`` goes on without a break while ``t`` (the new twin's sim time) restarts.

- CSV: the first stream writes ``--out``; later ones write ``--out`` with ``.<twin>`` (and
  ``.<n>`` from a twin's second stream on) before the extension: ``run.csv``, ``run.b.csv``,
  ``run.a.2.csv``. Header ``seq,t [s],<channel> [<unit>],...`` as ``server.wire.records``; floats
  written ``%.17g`` (exact), ``nan`` where a value was null. Events go to
  ``<stem>.events.jsonl``, one JSON object a line, once the first event arrives;
  ``<stem>.streams.jsonl`` names each file's twin, run, rig and columns (for ``--resume``).
- MCAP: one file (one more per ``--resume``, see below); a channel per (twin, rig, column
  set) on topic ``/maglev/<twin>/state`` with a jsonschema schema, one JSON message per sample ``{"seq", "t", "run", <channel>: value}``;
  ``log_time`` is the receive time, ``publish_time`` the sample's due wall time (``wall_t0``
  plus its sim-time offset in the frame). Events on ``/maglev/<twin>/events``.

Gaps. ``seq`` numbers a run's samples without gaps, so a jump forward in one run is a loss,
reported at once on stderr and in the summary. A new ``run`` id is a restart, not a gap; the
first message of a run that starts above seq 0 (the logger joined late, or reconnected after
the restart) is noted as such, not counted as a gap.

Resume. An ``--out`` that already holds a recording (the logger was killed, or stopped) is
refused unless ``--resume`` (continue it) or ``--overwrite`` (delete its files, start again) is
given; ``--resume`` without an earlier recording just starts one, so a supervisor can always
pass it. On resume the logger reads where each (twin, run) of the recording stopped, from the
last complete row or message: CSV files are cut after their last complete line (a killed logger
may leave half a row) and appended to, their (twin, run) taken from ``<stem>.streams.jsonl``
(one line per stream, written when the stream opens); an MCAP is read with the streaming reader
(no summary or footer needed, a torn last chunk is ignored) and left as it is, the new samples
going to the next free ``<stem>.<k>.mcap`` (``run.1.mcap``, ``run.2.mcap``). When a run of the
recording shows up again, the samples between its last recorded seq and the first new one are
a gap, reported like a loss while running; a new run id is a restart, as above.

CSV files are flushed every frame (``FLUSH_S``), an MCAP every 0.1 s (``MCAP_FLUSH_S``, by
closing its chunk), so a killed logger loses at most that much besides what it never received;
both count in the gap reported on resume.

Stops on Ctrl-C, SIGTERM or ``--duration`` (counted from when the subscription is up): closes
the zenoh session, writes what is queued, closes the files (MCAP with its summary) and prints a
summary. Exit code 0.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NoReturn

import orjson

from server.wire.messages import Frame, parse_frame
from server.wire.records import csv_header, write_csv_rows
from server.wire.threads import exit_now, stop_on_signals

FLUSH_S = 0.02  # CSV files are flushed this often while samples arrive: every frame
# An MCAP is flushed by closing its chunk: every frame would cost ~400 bytes of chunk index a
# chunk in the writer's memory (75 MB an hour); every 0.1 s is 15 MB an hour.
MCAP_FLUSH_S = 0.1
MCAP_CHUNK_BYTES = 256 * 1024  # upper bound of a chunk between flushes


def _say(message: str) -> None:
    print(f"log: {message}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------ gaps
@dataclass(frozen=True)
class Gap:
    """Samples ``first..last`` (inclusive) of one twin run never arrived."""

    twin: str
    run: str
    first: int
    last: int

    @property
    def count(self) -> int:
        return self.last - self.first + 1

    def describe(self) -> str:
        span = f"{self.first}-{self.last}" if self.last > self.first else f"{self.first}"
        plural = "s" if self.count != 1 else ""
        return f"twin {self.twin} missing seq {span} ({self.count} sample{plural})"


@dataclass
class RunTrack:
    """What has been seen of one twin run."""

    twin: str
    run: str
    first_seq: int
    next_seq: int
    samples: int = 0
    duplicates: int = 0
    resumed_after: int | None = None  # the last seq of this run in the recording resumed


@dataclass
class Observation:
    """What one message meant for the sequence: a new twin or run, a gap, duplicates."""

    new_twin: bool = False
    restart_from: str | None = None  # the previous run id of this twin, if this is a new run
    new_run: bool = False
    resumed: tuple[int, int] | None = None  # (first, last) seq of this run in the recording resumed
    gap: Gap | None = None
    duplicates: int = 0  # samples at or below a seq already seen


class GapTracker:
    """Sequence continuity per (twin, run).

    ``observe(twin, run, seq, n)`` is called for each message of ``n`` samples starting at
    ``seq``. Within a run, the next message must start where the last one ended; a higher seq
    is a gap, a lower one a duplicate (or out-of-order) delivery. Runs are tracked separately,
    so a restart (new run) never counts as a gap, and two runs interleaving (two twins with the
    same id) do not produce false gaps either.

    ``earlier``: (first, last) seq per (twin, run) of a recording being resumed, and
    ``earlier_run`` the run each twin was at there: such a run seen again continues after its
    last recorded seq (what lies between is a gap); another run of that twin is a restart.
    """

    def __init__(self, earlier: dict[tuple[str, str], tuple[int, int]] | None = None, earlier_run: dict[str, str] | None = None) -> None:
        self.runs: dict[tuple[str, str], RunTrack] = {}
        self.current_run: dict[str, str] = dict(earlier_run or {})  # twin -> run of its latest message
        self.earlier = dict(earlier or {})
        self.gaps: list[Gap] = []

    def observe(self, twin: str, run: str, seq: int, n: int) -> Observation:
        obs = Observation()
        track = self.runs.get((twin, run))
        if track is None:
            previous = self.current_run.get(twin)
            obs.resumed = self.earlier.get((twin, run))
            obs.new_twin = previous is None
            obs.new_run = True
            obs.restart_from = previous if previous != run else None
            track = self.runs[(twin, run)] = RunTrack(twin, run, first_seq=seq, next_seq=seq)
            if obs.resumed is not None:
                track.resumed_after = obs.resumed[1]
                track.next_seq = obs.resumed[1] + 1
        self.current_run[twin] = run
        if seq > track.next_seq:
            obs.gap = Gap(twin, run, track.next_seq, seq - 1)
            self.gaps.append(obs.gap)
        elif seq < track.next_seq:
            late = self._fill(twin, run, seq, min(seq + n, track.next_seq) - 1)
            obs.duplicates = min(n, track.next_seq - seq) - late  # samples that filled a gap are not repeats
            track.duplicates += obs.duplicates
        track.samples += n
        track.next_seq = max(track.next_seq, seq + n)
        return obs

    def _fill(self, twin: str, run: str, first: int, last: int) -> int:
        """A late message covering ``first..last``: shrink or split the gaps it fills; return
        how many missing samples it delivered."""
        filled, kept = 0, []
        for gap in self.gaps:
            if gap.twin != twin or gap.run != run or gap.last < first or gap.first > last:
                kept.append(gap)
                continue
            filled += min(gap.last, last) - max(gap.first, first) + 1
            if gap.first < first:
                kept.append(Gap(twin, run, gap.first, first - 1))
            if gap.last > last:
                kept.append(Gap(twin, run, last + 1, gap.last))
        self.gaps = kept
        return filled

    def twins(self) -> list[str]:
        return sorted({twin for twin, _ in self.runs})

    def runs_of(self, twin: str) -> list[RunTrack]:
        return [track for (t, _), track in self.runs.items() if t == twin]

    def gaps_of(self, twin: str) -> list[Gap]:
        return [gap for gap in self.gaps if gap.twin == twin]


@dataclass
class Stream:
    """A run of consecutive samples of one twin with one column set, and where it goes."""

    twin: str
    run: str
    rig: str
    column_set: tuple[tuple[str, str], ...]
    target: str  # file name (CSV) or MCAP topic
    first_seq: int
    last_seq: int = -1
    handle: Any = None  # the sink's own state (open file, channel id)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


# ---------------------------------------------------------------------------------- resume
class ResumeError(OSError):
    """The recording at ``--out`` cannot be continued (one line, naming ``--out``)."""


@dataclass
class Earlier:
    """What a recording being resumed holds: where each (twin, run) stopped, and its files."""

    runs: dict[tuple[str, str], tuple[int, int]] = field(default_factory=dict)  # (twin, run) -> (first, last) seq
    last_run: dict[str, str] = field(default_factory=dict)  # twin -> the run it was at, last
    streams: list[Stream] = field(default_factory=list)  # CSV: the streams to append to, no handle yet
    streams_per_twin: dict[str, int] = field(default_factory=dict)  # CSV: for the names of new files
    files: list[Path] = field(default_factory=list)  # what was read
    notes: list[str] = field(default_factory=list)  # repairs and damage, said on stderr

    def add(self, twin: str, run: str, first: int, last: int) -> None:
        known = self.runs.get((twin, run))
        self.runs[(twin, run)] = (first, last) if known is None else (min(known[0], first), max(known[1], last))
        self.last_run[twin] = run

    def describe(self) -> str:
        return "; ".join(f"twin {twin} run {run} seq {first}-{last}" for (twin, run), (first, last) in self.runs.items()) or "no samples"


def streams_index(out: Path) -> Path:
    """CSV: one JSON line per stream (file, twin, run, rig, columns) beside ``out``."""
    return out.with_name(out.stem + ".streams.jsonl")


def events_path(out: Path) -> Path:
    return out.with_name(out.stem + ".events.jsonl")


def mcap_parts(out: Path) -> list[Path]:
    """``run.mcap``, ``run.1.mcap``, ``run.2.mcap`` ...: the files of an MCAP recording, as far
    as they exist without a hole."""
    parts = [out] if out.exists() else []
    k = 1
    while parts and (part := out.with_name(f"{out.stem}.{k}{out.suffix}")).exists():
        parts.append(part)
        k += 1
    return parts


def recording_files(out: Path, fmt: str) -> list[Path]:
    """The existing files of the recording at ``out``."""
    if fmt == "mcap":
        return mcap_parts(out)
    files = [path for path in (out, streams_index(out), events_path(out)) if path.exists()]
    for entry in _read_index(streams_index(out), repair=False):
        name = entry.get("file")
        path = out.with_name(name) if isinstance(name, str) and name and "/" not in name else None
        if path is not None and path.is_file() and path not in files:
            files.append(path)
    return files


def _tails(handle: Any, size: int) -> Iterator[tuple[int, bytes]]:
    """Ever longer tails of a file of ``size`` bytes: (offset, bytes) from 4 kB on, by 4x, until
    the whole file (a last line is found without reading a long recording)."""
    block = 4096
    while True:
        start = max(0, size - block)
        handle.seek(start)
        yield start, handle.read(size - start)
        if start == 0:
            return
        block *= 4


def _cut_torn_line(path: Path) -> int:
    """Cut the bytes after the last newline (a line a killed writer left half written); return
    how many were cut."""
    size = path.stat().st_size
    with open(path, "r+b") as handle:
        keep = 0  # no newline at all
        for start, tail in _tails(handle, size):
            newline = tail.rfind(b"\n")
            if newline >= 0:
                keep = start + newline + 1
                break
        if keep < size:
            handle.truncate(keep)
    return size - keep


def _last_line(path: Path) -> bytes:
    """The last line of a file that ends with a newline (after ``_cut_torn_line``)."""
    size = path.stat().st_size
    body = b""
    with open(path, "rb") as handle:
        for _, tail in _tails(handle, size):
            body = tail[:-1] if tail.endswith(b"\n") else tail
            newline = body.rfind(b"\n")
            if newline >= 0:
                return body[newline + 1:]
    return body


def _read_index(index: Path, repair: bool) -> list[dict[str, Any]]:
    if not index.exists():
        return []
    if repair:
        _cut_torn_line(index)
    entries = []
    for line in index.read_bytes().splitlines():
        try:
            entry = orjson.loads(line)
        except orjson.JSONDecodeError:
            continue  # a torn last line (without repair)
        if isinstance(entry, dict):
            entries.append(entry)
    return entries


def scan_csv(out: Path) -> Earlier:
    """Read (and repair) a CSV recording for ``--resume``: each stream file is cut after its last
    complete row; its first and last seq come from its first and last row."""
    earlier = Earlier()
    index = streams_index(out)
    if not index.exists():
        raise ResumeError(f"--out: {out} has no {index.name} beside it (not written by this logger?): cannot --resume it; give --overwrite or another --out")
    for entry in _read_index(index, repair=True):
        try:
            path = out.with_name(str(entry["file"]))
            twin, run, rig = str(entry["twin"]), str(entry["run"]), str(entry.get("rig", ""))
            column_set = tuple((str(name), str(unit)) for name, unit in entry["columns"])
        except (KeyError, TypeError, ValueError):
            earlier.notes.append(f"{index.name}: ignored a line that is not a stream: {entry!r:.80}")
            continue
        earlier.streams_per_twin[twin] = earlier.streams_per_twin.get(twin, 0) + 1
        if not path.is_file():
            earlier.notes.append(f"{path.name} (twin {twin} run {run}) is missing")
            continue
        cut = _cut_torn_line(path)
        if cut:
            earlier.notes.append(f"{path.name}: cut a torn last row ({cut} bytes)")
        header = csv_header(tuple(name for name, _ in column_set), dict(column_set)).encode()
        with open(path, "rb") as handle:
            first_line, second_line = handle.readline().rstrip(b"\n"), handle.readline().rstrip(b"\n")
        if first_line and first_line != header:
            raise ResumeError(f"--out: {path} does not start with the header {index.name} gives it: cannot --resume it")
        earlier.files.append(path)
        stream = Stream(twin, run, rig, column_set, target=str(path), first_seq=-1)
        if second_line:
            width = len(column_set) + 2
            last_line = _last_line(path)
            try:
                fields_first, fields_last = second_line.split(b","), last_line.split(b",")
                if len(fields_first) != width or len(fields_last) != width:
                    raise ValueError("wrong number of fields")
                stream.first_seq, stream.last_seq = int(fields_first[0]), int(fields_last[0])
            except ValueError as error:
                raise ResumeError(f"--out: {path}: a row this logger did not write ({error}): cannot --resume it") from None
            earlier.add(twin, run, stream.first_seq, stream.last_seq)
        else:
            earlier.last_run[twin] = run
        # the last stream of a (twin, run) is the one its next samples continue
        earlier.streams = [s for s in earlier.streams if (s.twin, s.run) != (twin, run)] + [stream]
    events = events_path(out)
    if events.exists() and (cut := _cut_torn_line(events)):
        earlier.notes.append(f"{events.name}: cut a torn last line ({cut} bytes)")
    return earlier


def scan_mcap(parts: Sequence[Path]) -> Earlier:
    """Read an MCAP recording (its parts in order) for ``--resume`` with the streaming reader:
    a file without summary or footer (killed) is read up to its last complete chunk."""
    from mcap.exceptions import InvalidMagic
    from mcap.records import Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    from server.wire.keys import twin_from_key

    earlier = Earlier()
    for path in parts:
        state_channels: dict[int, str] = {}  # channel id -> twin
        runs: dict[tuple[str, str], list[int]] = {}
        finished, messages = False, 0
        with open(path, "rb") as handle:
            try:
                for record in StreamReader(handle).records:
                    if isinstance(record, Message):
                        twin = state_channels.get(record.channel_id)
                        if twin is None:
                            continue
                        message = orjson.loads(record.data)
                        messages += 1
                        seq, run = int(message["seq"]), str(message.get("run", ""))
                        span = runs.get((twin, run))
                        if span is None:
                            runs[(twin, run)] = [seq, seq]
                        else:
                            span[0], span[1] = min(span[0], seq), max(span[1], seq)
                        earlier.last_run[twin] = run
                    elif isinstance(record, Channel) and record.topic.endswith("/state"):
                        state_channels[record.id] = record.metadata.get("twin") or twin_from_key(record.topic.lstrip("/"))
                    elif isinstance(record, Footer):
                        finished = True
            except InvalidMagic:
                raise ResumeError(f"--out: {path} is not an MCAP file: cannot --resume it") from None
            except Exception as error:  # the end of a file without footer, or a torn tail: anywhere in the reader
                if not finished:  # what was read before it stands
                    earlier.notes.append(f"{path.name}: no footer (the logger was killed): {messages} samples read, "
                                         f"up to byte {handle.tell()} ({type(error).__name__} there)")
        for (twin, run), (first, last) in runs.items():
            known = earlier.runs.get((twin, run))
            earlier.runs[(twin, run)] = (first, last) if known is None else (min(known[0], first), max(known[1], last))
        earlier.files.append(path)
    return earlier


# ----------------------------------------------------------------------------------- sinks
class CsvSink:
    """One CSV file per stream (see the module docstring for the names), events as JSON lines,
    and ``<stem>.streams.jsonl``: a line per stream (file, twin, run, rig, columns), written
    when it opens, so that ``--resume`` knows what each file holds.

    Args:
        out: ``--out``.
        earlier: the recording being resumed (``scan_csv``): its files are appended to, new
            streams get names it has not used.
    """

    def __init__(self, out: Path, earlier: Earlier | None = None) -> None:
        self.out = out
        self.files: list[Path] = []  # written in this session
        self._streams_per_twin: dict[str, int] = dict(earlier.streams_per_twin) if earlier else {}
        self._taken: set[Path] = set(earlier.files) if earlier else set()
        self._open: list[IO[str]] = []
        self._events: IO[bytes] | None = None
        self.events_path = events_path(out)
        self._index_path = streams_index(out)
        self._index: IO[bytes] | None = None

    def path_for(self, twin: str) -> Path:
        n = self._streams_per_twin.get(twin, 0) + 1
        path = self.out
        if self._taken:
            while True:
                suffix = f".{_safe(twin)}" + (f".{n}" if n > 1 else "")
                path = self.out.with_name(self.out.stem + suffix + self.out.suffix)
                if path not in self._taken:
                    break
                n += 1
        self._streams_per_twin[twin] = n
        self._taken.add(path)
        return path

    def open_stream(self, stream: Stream) -> None:
        path = self.path_for(stream.twin)
        if self._index is None:
            self._index = open(self._index_path, "ab")
        entry = {"file": path.name, "twin": stream.twin, "run": stream.run, "rig": stream.rig, "columns": stream.column_set}
        self._index.write(orjson.dumps(entry) + b"\n")
        self._index.flush()  # before any row: a file's rows never exist without its line here
        handle = open(path, "w", newline="")
        handle.write(csv_header(tuple(n for n, _ in stream.column_set), dict(stream.column_set)) + "\n")
        self.files.append(path)
        self._open.append(handle)
        stream.handle = handle
        stream.target = str(path)

    def reopen_stream(self, stream: Stream) -> None:
        """Append to a stream of the recording resumed (its torn last row already cut)."""
        path = Path(stream.target)
        handle = open(path, "a", newline="")
        if handle.tell() == 0:  # killed before even the header reached the file
            handle.write(csv_header(tuple(n for n, _ in stream.column_set), dict(stream.column_set)) + "\n")
        self.files.append(path)
        self._open.append(handle)
        stream.handle = handle

    def close_stream(self, stream: Stream) -> None:
        if stream.handle is not None and not stream.handle.closed:
            stream.handle.close()

    def write(self, stream: Stream, frame: Frame) -> None:
        write_csv_rows(stream.handle, frame.seq, frame.t, frame.data)

    def event(self, twin: str, event: dict[str, Any], received_ns: int) -> None:
        if self._events is None:
            self._events = open(self.events_path, "ab")  # a file left by the recording resumed goes on
            self.files.append(self.events_path)
        self._events.write(orjson.dumps({**event, "received_ns": received_ns}) + b"\n")

    def flush(self) -> None:
        for handle in self._open:
            if not handle.closed:
                handle.flush()
        if self._events is not None:
            self._events.flush()

    def close(self) -> None:
        for handle in self._open:
            handle.close()
        for extra in (self._events, self._index):
            if extra is not None:
                extra.close()


class McapSink:
    """One MCAP file: a JSON channel per (twin, rig, column set), events per twin. ``out`` is
    ``--out`` or, on resume, the next part beside it (``run.1.mcap``)."""

    def __init__(self, out: Path) -> None:
        from mcap.writer import Writer

        self.out = out
        self.files = [out]
        self._file = open(out, "wb")
        self._writer = Writer(self._file, chunk_size=MCAP_CHUNK_BYTES)
        self._writer.start(profile="", library="maglev-twin log")
        self._channels: dict[tuple[str, str, tuple[tuple[str, str], ...]], int] = {}
        self._event_channels: dict[str, int] = {}
        self._event_schema: int | None = None
        self._sequence: dict[int, int] = {}

    def _state_channel(self, stream: Stream) -> int:
        key = (stream.twin, stream.rig, stream.column_set)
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
            metadata = {"twin": stream.twin, "rig": stream.rig, "units": json.dumps(dict(stream.column_set))}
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


# ---------------------------------------------------------------------------------- logger
@dataclass
class TwinCounts:
    messages: int = 0
    samples: int = 0
    events: int = 0


@dataclass
class Logger:
    """Turns queued messages into files and notices. Not thread-safe: one thread feeds it.

    Args:
        sink: a ``CsvSink`` or ``McapSink``.
        say: where notices go (stderr by default).
        earlier: the recording being resumed: its runs continue (a gap up to their first new
            sample), its CSV streams are appended to.
    """

    sink: CsvSink | McapSink
    say: Callable[[str], None] = _say
    tracker: GapTracker = field(default_factory=GapTracker)
    streams: list[Stream] = field(default_factory=list)
    current: dict[tuple[str, str], Stream] = field(default_factory=dict)  # (twin, run) -> its open stream
    counts: dict[str, TwinCounts] = field(default_factory=dict)
    bad_messages: int = 0
    started: float = field(default_factory=time.monotonic)
    earlier: Earlier | None = None
    _last_flush: float = 0.0

    def __post_init__(self) -> None:
        if self.earlier is not None:
            self.tracker = GapTracker(self.earlier.runs, self.earlier.last_run)
            if isinstance(self.sink, CsvSink):
                self.current.update({(s.twin, s.run): s for s in self.earlier.streams})

    def _counts(self, twin: str) -> TwinCounts:
        return self.counts.setdefault(twin, TwinCounts())

    def on_state(self, frame: Frame) -> None:
        if not len(frame):
            return
        obs = self.tracker.observe(frame.twin, frame.run, frame.seq, len(frame))
        if obs.resumed is not None:
            first, last = obs.resumed
            self.say(f"twin {frame.twin}: run {frame.run} resumed, rig {frame.rig}, first seq {frame.seq} "
                     f"(seq {first}-{last} recorded before the logger restarted)")
        elif obs.new_run:
            joined = f" (joined at seq {frame.seq}: seq 0-{frame.seq - 1} not received, not counted as a gap)" if frame.seq > 0 else ""
            if obs.new_twin:
                self.say(f"twin {frame.twin}: run {frame.run}, rig {frame.rig}, first seq {frame.seq}{joined}")
            else:
                self.say(f"twin {frame.twin} restarted: run {obs.restart_from} -> {frame.run}, rig {frame.rig}, first seq {frame.seq}{joined}")
        if obs.gap is not None:
            self.say(f"gap: {obs.gap.describe()}")
        if obs.duplicates:
            self.say(f"twin {frame.twin}: {obs.duplicates} sample(s) at or below seq {frame.seq + obs.duplicates - 1} arrived again (recorded as received)")
        counts = self._counts(frame.twin)
        counts.messages += 1
        counts.samples += len(frame)
        stream = self._stream_for(frame)
        self.sink.write(stream, frame)
        stream.last_seq = frame.seq + len(frame) - 1

    def _stream_for(self, frame: Frame) -> Stream:
        key = (frame.twin, frame.run)
        stream = self.current.get(key)
        if stream is not None and stream.column_set == frame.column_set and stream.rig == frame.rig:
            if stream.handle is None and isinstance(self.sink, CsvSink):  # of the recording resumed
                self.sink.reopen_stream(stream)
                self.streams.append(stream)
                self.say(f"twin {frame.twin} run {frame.run} rig {frame.rig} ({len(frame.names)} channels) -> {stream.target} (appending)")
            return stream
        if stream is not None:
            self.sink.close_stream(stream)
        stream = Stream(frame.twin, frame.run, frame.rig, frame.column_set, target="", first_seq=frame.seq)
        self.sink.open_stream(stream)
        self.streams.append(stream)
        self.current[key] = stream
        self.say(f"twin {frame.twin} run {frame.run} rig {frame.rig} ({len(frame.names)} channels) -> {stream.target}")
        return stream

    def on_event(self, twin: str, event: dict[str, Any], received_ns: int) -> None:
        self._counts(twin).events += 1
        self.sink.event(twin, event, received_ns)
        kind = event.get("kind")
        if kind in ("rig", "fault"):
            self.say(f"twin {twin} event {kind} at seq {event.get('seq')}: {json.dumps(event.get('data'))}")

    def on_bad(self, key: str, error: str) -> None:
        self.bad_messages += 1
        if self.bad_messages <= 5:
            self.say(f"ignored a malformed message on {key}: {error}")

    def maybe_flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_flush >= (MCAP_FLUSH_S if isinstance(self.sink, McapSink) else FLUSH_S):
            self.sink.flush()
            self._last_flush = now

    def summary(self) -> str:
        elapsed = time.monotonic() - self.started
        lines = [f"summary: {elapsed:.1f} s, {len(self.tracker.twins())} twin(s)"]
        for twin in self.tracker.twins():
            counts = self._counts(twin)
            gaps = self.tracker.gaps_of(twin)
            missing = sum(g.count for g in gaps)
            lines.append(
                f"  twin {twin}: {counts.samples} samples in {counts.messages} messages, {counts.events} events, "
                f"{len(gaps)} gap(s), {missing} sample(s) missing"
            )
            for track in self.tracker.runs_of(twin):
                extra = f", {track.duplicates} duplicate(s)" if track.duplicates else ""
                if track.resumed_after is not None:
                    extra += f", resumed after seq {track.resumed_after}"
                lines.append(
                    f"    run {track.run}: seq {track.first_seq}-{track.next_seq - 1}, {track.samples} samples{extra}"
                )
            for gap in gaps:
                lines.append(f"    gap: {gap.describe()}")
        if self.bad_messages:
            lines.append(f"  {self.bad_messages} malformed message(s) ignored")
        if not self.tracker.runs:
            lines.append("  no samples received")
        lines.append("  files:" + ("" if self.sink.files else " none"))
        for path in self.sink.files:
            streams = [s for s in self.streams if s.target == str(path)] if isinstance(self.sink, CsvSink) else self.streams
            what = "; ".join(f"twin {s.twin} run {s.run} rig {s.rig} seq {s.first_seq}-{s.last_seq}" for s in streams)
            size = path.stat().st_size if path.exists() else 0
            lines.append(f"    {path} ({size} bytes{': ' + what if what else ''})")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------ zenoh
def _mode_and_config(args: argparse.Namespace) -> Any:
    from server.wire.session import config_mode, zenoh_config

    connect = list(args.connect or [])
    listen = [args.listen] if args.listen else []
    # client with --connect; else the config file's mode, else peer
    config = zenoh_config(mode=args.mode or ("client" if connect else None), listen=listen, connect=connect, config_file=args.zenoh_config)
    return config_mode(config), config


def run_log(args: argparse.Namespace) -> NoReturn:
    """The ``log`` command: ``record``, then end the process at once.

    Everything the logger owns is closed and the summary printed by then; the interpreter's
    own teardown of the native runtimes (zenoh's tokio pools, numba's LLVM) would add another
    0.5-2 s to Ctrl-C, as in ``serve``. Call ``record`` to log in-process.
    """
    exit_now(record(args))


def record(args: argparse.Namespace) -> int:
    """Log until Ctrl-C, SIGTERM or ``args.duration``; return the exit code (see the module docstring)."""
    import zenoh

    from server.wire.session import open_session

    out = Path(args.out)
    fmt = args.format or ("mcap" if out.suffix.lower() == ".mcap" else "csv")
    if not out.parent.is_dir():
        raise OSError(f"--out: no directory {str(out.parent)!r}")
    existing = recording_files(out, fmt)
    if existing and not (args.resume or args.overwrite):
        raise OSError(f"--out: {out} exists (an earlier recording): give --resume to continue it or --overwrite to replace it")
    try:
        mode, config = _mode_and_config(args)
    except zenoh.ZError as error:
        print(f"maglev-twin: error: zenoh config: {error}", file=sys.stderr)
        return 2

    stop = threading.Event()
    inbox: queue.SimpleQueue[tuple[str, str, Any, int]] = queue.SimpleQueue()

    def on_sample(sample: zenoh.Sample) -> None:  # zenoh's thread: decode and queue, nothing else
        received_ns = time.time_ns()
        key = str(sample.key_expr)
        kind = "state" if key.endswith("/state") else "events" if key.endswith("/events") else ""
        if not kind:
            return
        try:
            inbox.put((kind, key, orjson.loads(sample.payload.to_bytes()), received_ns))
        except orjson.JSONDecodeError as error:
            inbox.put(("bad", key, str(error), received_ns))

    def on_liveliness(sample: zenoh.Sample) -> None:
        inbox.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.time_ns()))

    sink: CsvSink | McapSink | None = None
    logger: Logger | None = None

    def prepare() -> tuple[CsvSink | McapSink, Logger]:
        """The sink and logger, after reading the recording to resume (nothing is lost meanwhile:
        the subscription is up and queues)."""
        if existing and args.overwrite:
            for path in existing:
                path.unlink(missing_ok=True)
            _say(f"--overwrite: removed {', '.join(path.name for path in existing)}")
        if not (existing and args.resume):
            if args.resume:
                _say(f"--resume: no recording at {out} yet, starting one")
            new_sink = McapSink(out) if fmt == "mcap" else CsvSink(out)
            return new_sink, Logger(new_sink)
        started = time.monotonic()
        earlier = scan_mcap(existing) if fmt == "mcap" else scan_csv(out)
        for note in earlier.notes:
            _say(f"--resume: {note}")
        if fmt == "mcap":
            part = out.with_name(f"{out.stem}.{len(existing)}{out.suffix}")
            new_sink: CsvSink | McapSink = McapSink(part)
            where = f"; new samples go to {part.name}"
        else:
            new_sink, where = CsvSink(out, earlier), ""
        _say(f"--resume: read {', '.join(path.name for path in earlier.files) or out.name} in {time.monotonic() - started:.2f} s: "
             f"{earlier.describe()}{where}")
        return new_sink, Logger(new_sink, earlier=earlier)

    def handle(item: tuple[str, str, Any, int]) -> None:
        assert logger is not None  # prepared before anything is handled
        kind, key, data, received_ns = item
        if kind == "state":
            try:
                frame = parse_frame(data, key, received_ns)
            except ValueError as error:
                logger.on_bad(key, str(error))
                return
            logger.on_state(frame)
        elif kind == "events":
            from server.wire.keys import twin_from_key

            if isinstance(data, dict):
                logger.on_event(str(data.get("twin") or twin_from_key(key)), data, received_ns)
            else:
                logger.on_bad(key, "event is not a JSON object")
        elif kind == "alive":
            _say(f"{key} {'online' if data else 'offline'}")
        elif kind == "bad":
            logger.on_bad(key, data)

    session = None
    try:
        with stop_on_signals(stop):
            try:
                session = open_session(config, stop, lambda _error: _say(f"waiting for {', '.join(args.connect or []) or 'a router'} ..."))
            except zenoh.ZError as error:
                print(f"maglev-twin: error: zenoh: {error}", file=sys.stderr)
                return 2
            # Keep references: the subscribers live as long as the session. Declared before the
            # recording to resume is read: what arrives meanwhile waits in the inbox.
            subscribers = [] if session is None else [
                session.declare_subscriber(args.key, on_sample),
                session.liveliness().declare_subscriber(args.key, on_liveliness, history=True),
            ]
            if session is not None:
                where = ", ".join(args.connect or ([args.listen] if args.listen else []))
                if not where:
                    where = f"as in {args.zenoh_config}" if args.zenoh_config else "connected nowhere (give --connect EP or --listen EP)"
                _say(f"{mode} {where}: recording {args.key} to {out} ({fmt}); Ctrl-C stops")
            sink, logger = prepare()
            if session is not None:
                deadline = time.monotonic() + args.duration if args.duration is not None else None
                logger.started = time.monotonic()
                while not stop.is_set():
                    if deadline is not None and time.monotonic() >= deadline:
                        break
                    timeout = 0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic()))
                    try:
                        handle(inbox.get(timeout=timeout))
                        for _ in range(1000):  # drain what is there (bounded: stop and flush stay timely)
                            handle(inbox.get_nowait())
                    except queue.Empty:
                        pass
                    logger.maybe_flush()
                del subscribers
    except KeyboardInterrupt:  # a second Ctrl-C: stop at once, still closing everything below
        pass
    finally:
        if session is not None:
            session.close()  # no more callbacks after this; must happen, or exit hangs
        if sink is not None and logger is not None:
            try:
                while True:
                    handle(inbox.get_nowait())
            except queue.Empty:
                pass
            try:
                if isinstance(sink, McapSink):
                    sink.add_metadata("maglev-twin log", _metadata(logger, args))
            finally:
                sink.close()
            print(logger.summary(), file=sys.stderr, flush=True)
    return 0


def _metadata(logger: Logger, args: argparse.Namespace) -> dict[str, str]:
    tracker = logger.tracker
    return {
        "key": args.key,
        "twins": json.dumps(tracker.twins()),
        "samples": json.dumps({twin: logger._counts(twin).samples for twin in tracker.twins()}),
        "gaps": json.dumps([[g.twin, g.run, g.first, g.last] for g in tracker.gaps]),
        "resumes": json.dumps([path.name for path in logger.earlier.files] if logger.earlier else []),
    }


def add_log_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``log`` on the CLI's subparsers."""
    log = subparsers.add_parser("log", help="record the twins' zenoh telemetry to CSV or MCAP, reporting gaps")
    log.add_argument("--connect", action="append", metavar="EP", help="zenoh endpoint to join, e.g. tcp/127.0.0.1:7447 (repeatable)")
    log.add_argument("--listen", metavar="EP", help="endpoint to listen on (peer mode)")
    log.add_argument("--mode", choices=("client", "peer"), help="zenoh mode (default: client with --connect, else peer)")
    log.add_argument("--key", default="maglev/**", help="key expression to record (default maglev/**)")
    log.add_argument("--out", required=True, metavar="FILE", help="output file (.mcap -> MCAP, else CSV)")
    log.add_argument("--format", choices=("csv", "mcap"), help="default from the extension of --out")
    existing = log.add_mutually_exclusive_group()
    existing.add_argument("--resume", action="store_true",
                          help="continue the recording at --out (CSV: append; MCAP: the next run.<k>.mcap); "
                               "what was missed meanwhile is a gap. Without a recording there: start one")
    existing.add_argument("--overwrite", action="store_true", help="delete the recording at --out and start again")
    log.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    log.add_argument("--zenoh-config", metavar="FILE", help="full zenoh JSON5 config (auth, TLS)")
    log.set_defaults(func=run_log)
    return log


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value
