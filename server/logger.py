"""``maglev-twin log``: a zenoh subscriber that records every sample it receives.

It subscribes to ``<key>`` (default ``maglev/**``) and keeps the messages whose key ends in
``/state`` (a frame of samples, column-wise, see ``server.telemetry.encode_state``) or
``/events``. The zenoh callback only decodes and queues; the main thread writes files.

Streams. Samples are written per stream: one twin run with one column set. A new stream starts
for another twin, for a restart of the twin (a new ``run`` id, where ``seq`` starts again) and
for a new column set (after a rig switch). A rig switch that keeps the column set stays in the
same stream: ``seq`` goes on without a break while ``t`` (the new twin's sim time) restarts.

- CSV: the first stream writes ``--out``; later ones write ``--out`` with ``.<twin>`` (and
  ``.<n>`` from a twin's second stream on) before the extension: ``run.csv``, ``run.b.csv``,
  ``run.a.2.csv``. Header ``seq,t [s],<channel> [<unit>],...`` as ``server.records``; floats
  written ``%.17g`` (exact), ``nan`` where a value was null. Events go to
  ``<stem>.events.jsonl``, one JSON object a line, once the first event arrives.
- MCAP: one file; a channel per (twin, rig, column set) on topic ``/maglev/<twin>/state`` with
  a jsonschema schema, one JSON message per sample ``{"seq", "t", "run", <channel>: value}``;
  ``log_time`` is the receive time, ``publish_time`` the sample's due wall time (``wall_t0``
  plus its sim-time offset in the frame). Events on ``/maglev/<twin>/events``.

Gaps. ``seq`` numbers a run's samples without gaps, so a jump forward in one run is a loss,
reported at once on stderr and in the summary. A new ``run`` id is a restart, not a gap; the
first message of a run that starts above seq 0 (the logger joined late, or reconnected after
the restart) is noted as such, not counted as a gap.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NoReturn

import orjson

from server.telemetry import Frame, parse_frame
from server.threads import exit_now, stop_on_signals

FLUSH_S = 0.2  # files are flushed at least this often while samples arrive
MCAP_CHUNK_BYTES = 256 * 1024  # a killed logger loses at most the open MCAP chunk (~0.5 s at 1 kHz)
RETRY_S = 0.5  # reconnect period while a --connect endpoint is not up (client mode)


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


@dataclass
class Observation:
    """What one message meant for the sequence: a new twin or run, a gap, duplicates."""

    new_twin: bool = False
    restart_from: str | None = None  # the previous run id of this twin, if this is a new run
    new_run: bool = False
    gap: Gap | None = None
    duplicates: int = 0  # samples at or below a seq already seen


class GapTracker:
    """Sequence continuity per (twin, run).

    ``observe(twin, run, seq, n)`` is called for each message of ``n`` samples starting at
    ``seq``. Within a run, the next message must start where the last one ended; a higher seq
    is a gap, a lower one a duplicate (or out-of-order) delivery. Runs are tracked separately,
    so a restart (new run) never counts as a gap, and two runs interleaving (two twins with the
    same id) do not produce false gaps either.
    """

    def __init__(self) -> None:
        self.runs: dict[tuple[str, str], RunTrack] = {}
        self.current_run: dict[str, str] = {}  # twin -> run of its latest message
        self.gaps: list[Gap] = []

    def observe(self, twin: str, run: str, seq: int, n: int) -> Observation:
        obs = Observation()
        track = self.runs.get((twin, run))
        if track is None:
            previous = self.current_run.get(twin)
            obs.new_twin = previous is None
            obs.new_run = True
            obs.restart_from = previous
            track = self.runs[(twin, run)] = RunTrack(twin, run, first_seq=seq, next_seq=seq)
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


# ----------------------------------------------------------------------------------- sinks
class CsvSink:
    """One CSV file per stream (see the module docstring for the names), events as JSON lines."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.files: list[Path] = []
        self._streams_per_twin: dict[str, int] = {}
        self._open: list[IO[str]] = []
        self._events: IO[bytes] | None = None
        self.events_path = out.with_name(out.stem + ".events.jsonl")

    def path_for(self, twin: str) -> Path:
        n = self._streams_per_twin.get(twin, 0) + 1
        self._streams_per_twin[twin] = n
        if not self.files:
            return self.out
        suffix = f".{_safe(twin)}" + (f".{n}" if n > 1 else "")
        return self.out.with_name(self.out.stem + suffix + self.out.suffix)

    def open_stream(self, stream: Stream) -> None:
        from server.records import csv_header

        path = self.path_for(stream.twin)
        handle = open(path, "w", newline="")
        handle.write(csv_header(tuple(n for n, _ in stream.column_set), dict(stream.column_set)) + "\n")
        self.files.append(path)
        self._open.append(handle)
        stream.handle = handle
        stream.target = str(path)

    def close_stream(self, stream: Stream) -> None:
        if stream.handle is not None and not stream.handle.closed:
            stream.handle.close()

    def write(self, stream: Stream, frame: Frame) -> None:
        from server.records import write_csv
        from twin.simulator import SampleBlock

        write_csv(stream.handle, SampleBlock(frame.seq, frame.t, frame.data, frame.names), frame.units, header=False)

    def event(self, twin: str, event: dict[str, Any], received_ns: int) -> None:
        if self._events is None:
            self._events = open(self.events_path, "wb")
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
        if self._events is not None:
            self._events.close()


class McapSink:
    """One MCAP file: a JSON channel per (twin, rig, column set), events per twin."""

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
    """

    sink: CsvSink | McapSink
    say: Callable[[str], None] = _say
    tracker: GapTracker = field(default_factory=GapTracker)
    streams: list[Stream] = field(default_factory=list)
    current: dict[tuple[str, str], Stream] = field(default_factory=dict)  # (twin, run) -> its open stream
    counts: dict[str, TwinCounts] = field(default_factory=dict)
    bad_messages: int = 0
    started: float = field(default_factory=time.monotonic)
    _last_flush: float = 0.0

    def _counts(self, twin: str) -> TwinCounts:
        return self.counts.setdefault(twin, TwinCounts())

    def on_state(self, frame: Frame) -> None:
        if not len(frame):
            return
        obs = self.tracker.observe(frame.twin, frame.run, frame.seq, len(frame))
        if obs.new_run:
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
        if force or now - self._last_flush >= FLUSH_S:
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
    from server.telemetry import zenoh_config

    connect = list(args.connect or [])
    listen = [args.listen] if args.listen else []
    mode = args.mode
    if mode is None and connect:
        mode = "client"
    if mode is None and args.zenoh_config:
        import zenoh

        mode = json.loads(zenoh.Config.from_file(args.zenoh_config).get_json("mode") or '"peer"')
    mode = mode or "peer"
    return mode, zenoh_config(mode=mode, listen=listen, connect=connect, config_file=args.zenoh_config)


def _open_session(config: Any, mode: str, stop: threading.Event, endpoints: Sequence[str]) -> Any:
    """``zenoh.open``; a client whose endpoint is not up yet retries until it is or ``stop``."""
    import zenoh

    waiting = False
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as error:
            if mode != "client" or "Unable to connect" not in str(error):
                raise
            if not waiting:
                _say(f"waiting for {', '.join(endpoints) or 'a router'} ...")
                waiting = True
            if stop.wait(RETRY_S):
                return None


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

    out = Path(args.out)
    fmt = args.format or ("mcap" if out.suffix.lower() == ".mcap" else "csv")
    if not out.parent.is_dir():
        raise OSError(f"--out: no directory {str(out.parent)!r}")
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

    sink: CsvSink | McapSink = McapSink(out) if fmt == "mcap" else CsvSink(out)
    logger = Logger(sink)

    def handle(item: tuple[str, str, Any, int]) -> None:
        kind, key, data, received_ns = item
        if kind == "state":
            try:
                frame = parse_frame(data, key, received_ns)
            except ValueError as error:
                logger.on_bad(key, str(error))
                return
            logger.on_state(frame)
        elif kind == "events":
            from server.telemetry import twin_from_key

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
                session = _open_session(config, mode, stop, list(args.connect or []))
            except zenoh.ZError as error:
                print(f"maglev-twin: error: zenoh: {error}", file=sys.stderr)
                return 2
            if session is not None:
                # Keep references: the subscribers live as long as the session.
                subscribers = [
                    session.declare_subscriber(args.key, on_sample),
                    session.liveliness().declare_subscriber(args.key, on_liveliness, history=True),
                ]
                where = ", ".join(args.connect or ([args.listen] if args.listen else []))
                if not where:
                    where = f"as in {args.zenoh_config}" if args.zenoh_config else "connected nowhere (give --connect EP or --listen EP)"
                _say(f"{mode} {where}: recording {args.key} to {out} ({fmt}); Ctrl-C stops")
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
    log.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    log.add_argument("--zenoh-config", metavar="FILE", help="full zenoh JSON5 config (auth, TLS)")
    log.set_defaults(func=run_log)
    return log


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value
