"""The recorder: turns decoded messages into sink writes, notices on stderr and a summary.

Samples are written per stream: one twin run with one rig, model version and column set. A new
stream starts for another twin, for a restart of the twin (a new ``run`` id, where ``seq``
starts again), for a new rig or column set (a rig switch) and for a new model version
(``Frame.version``) of the rig; a reset to the same rig keeps the stream, ``seq`` going on
while ``t`` (the twin's sim time) restarts. A new stream is flushed with its first rows (a CSV
file's comment line and header, an MCAP channel's schema) before it is named on stderr
(``... -> run.csv``): a logger killed after that line has them on disk. Gaps are told at once
(``gap: twin T missing seq A-B (n samples)``) and again in the summary.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from server.tools.logger.csv_sink import FLUSH_S, CsvSink
from server.tools.logger.gaps import GapTracker
from server.tools.logger.layout import Stream
from server.tools.logger.mcap_sink import MCAP_FLUSH_S, McapSink
from server.tools.logger.resume import Earlier
from server.wire.messages import Frame


def say_stderr(message: str) -> None:
    """A notice on stderr, ``log: ...``, at once."""
    print(f"log: {message}", file=sys.stderr, flush=True)


@dataclass
class TwinCounts:
    """What arrived from one twin, for the summary."""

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
    say: Callable[[str], None] = say_stderr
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

    def counts_of(self, twin: str) -> TwinCounts:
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
        counts = self.counts_of(frame.twin)
        counts.messages += 1
        counts.samples += len(frame)
        stream, opened = self._stream_for(frame)
        self.sink.write(stream, frame)
        stream.last_seq = frame.seq + len(frame) - 1
        if opened:  # a new file (or channel): its head and first rows on disk before it is announced
            self.maybe_flush(force=True)
            self.say(opened)

    def _stream_for(self, frame: Frame) -> tuple[Stream, str]:
        """The stream ``frame`` belongs to, and (when it was opened just now) its announcement."""
        key = (frame.twin, frame.run)
        stream = self.current.get(key)
        where = f"twin {frame.twin} run {frame.run} rig {frame.rig} ({len(frame.names)} channels) ->"
        if stream is not None and (stream.column_set, stream.rig, stream.version) == (frame.column_set, frame.rig, frame.version):
            if stream.handle is None and isinstance(self.sink, CsvSink):  # of the recording resumed
                self.sink.reopen_stream(stream)
                self.streams.append(stream)
                return stream, f"{where} {stream.target} (appending)"
            return stream, ""
        if stream is not None:
            self.sink.close_stream(stream)
        stream = Stream(frame.twin, frame.run, frame.rig, frame.column_set, target="", first_seq=frame.seq, version=frame.version)
        self.sink.open_stream(stream)
        self.streams.append(stream)
        self.current[key] = stream
        return stream, f"{where} {stream.target}"

    def on_event(self, twin: str, event: dict[str, Any], received_ns: int) -> None:
        self.counts_of(twin).events += 1
        self.sink.event(twin, event, received_ns)
        kind = event.get("kind")
        if kind in ("rig", "fault"):
            self.say(f"twin {twin} event {kind} at seq {event.get('seq')}: {json.dumps(event.get('data'))}")
        elif kind == "rewind":  # its new run is a new stream; this says why simulated time went back
            data = event.get("data") or {}
            self.say(f"twin {twin} rewound at seq {event.get('seq')}: run {data.get('previous_run')} -> {event.get('run')}, "
                     f"t {data.get('from_t_s')} -> {data.get('to_t_s')} s (branch {data.get('branch')})")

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
            counts = self.counts_of(twin)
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
