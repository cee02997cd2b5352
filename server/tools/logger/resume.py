"""Resume: re-open the recording a killed (or stopped) logger left at ``--out`` and carry on.

``scan_csv`` and ``scan_mcap`` read where each (twin, run) of the recording stopped, from its
last complete row or message. CSV files are cut after their last complete line (a killed logger
may leave half a row) and later appended to, their (twin, run) taken from
``<stem>.streams.jsonl`` (a line per stream, written when the stream opens); each file must
start with the comment line (rig, model version) and the header its index line gives (a file
without the comment, from a logger older than it, is resumed too). An MCAP is read with the
streaming reader (no summary or footer needed, a torn last chunk is ignored) and left as it
is; the new samples go to the next free ``<stem>.<k>.mcap``. The ``Earlier`` they return
seeds the gap tracker: the samples between a run's last recorded seq and its first new one are
a gap.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson

from server.tools.logger.layout import Stream, events_path, file_head, read_index, streams_index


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


def scan_csv(out: Path) -> Earlier:
    """Read (and repair) a CSV recording for ``--resume``: each stream file is cut after its last
    complete row; its first and last seq come from its first and last row."""
    earlier = Earlier()
    index = streams_index(out)
    if not index.exists():
        raise ResumeError(f"--out: {out} has no {index.name} beside it (not written by this logger?): cannot --resume it; give --overwrite or another --out")
    _cut_torn_line(index)
    for entry in read_index(index):
        try:
            path = out.with_name(str(entry["file"]))
            twin, run, rig, version = str(entry["twin"]), str(entry["run"]), str(entry.get("rig", "")), str(entry.get("version", ""))
            column_set = tuple((str(name), str(unit)) for name, unit in entry["columns"])
        except (KeyError, TypeError, ValueError):
            earlier.notes.append(f"{index.name}: ignored a line that is not a stream: {entry!r:.80}")
            continue
        earlier.streams_per_twin[twin] = earlier.streams_per_twin.get(twin, 0) + 1
        if not path.is_file():
            earlier.notes.append(f"{path.name} (twin {twin} run {run}) is missing")
            continue
        stream = Stream(twin, run, rig, column_set, target=str(path), first_seq=-1, version=version)
        stream = _scan_csv_file(stream, index.name, earlier)
        # the last stream of a (twin, run) is the one its next samples continue
        earlier.streams = [s for s in earlier.streams if (s.twin, s.run) != (twin, run)] + [stream]
    events = events_path(out)
    if events.exists() and (cut := _cut_torn_line(events)):
        earlier.notes.append(f"{events.name}: cut a torn last line ({cut} bytes)")
    return earlier


def _scan_csv_file(stream: Stream, index_name: str, earlier: Earlier) -> Stream:
    """Cut a stream file's torn last row, check its comment and header, read its first and last seq."""
    path = Path(stream.target)
    cut = _cut_torn_line(path)
    if cut:
        earlier.notes.append(f"{path.name}: cut a torn last row ({cut} bytes)")
    comment, header = (line.encode() for line in file_head(stream))
    with open(path, "rb") as handle:
        first_line, second_line = handle.readline().rstrip(b"\n"), handle.readline().rstrip(b"\n")
        if first_line.startswith(b"#"):  # the comment line (a file of a logger older than it has none)
            if first_line != comment:
                raise ResumeError(f"--out: {path} does not start with the comment {index_name} gives it ({comment.decode()!r}): cannot --resume it")
            first_line, second_line = second_line, handle.readline().rstrip(b"\n")
    if first_line and first_line != header:
        raise ResumeError(f"--out: {path} does not start with the header {index_name} gives it: cannot --resume it")
    earlier.files.append(path)
    if not second_line:
        earlier.last_run[stream.twin] = stream.run
        return stream
    width = len(stream.column_set) + 2
    last_line = _last_line(path)
    try:
        fields_first, fields_last = second_line.split(b","), last_line.split(b",")
        if len(fields_first) != width or len(fields_last) != width:
            raise ValueError("wrong number of fields")
        stream.first_seq, stream.last_seq = int(fields_first[0]), int(fields_last[0])
    except ValueError as error:
        raise ResumeError(f"--out: {path}: a row this logger did not write ({error}): cannot --resume it") from None
    earlier.add(stream.twin, stream.run, stream.first_seq, stream.last_seq)
    return stream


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
