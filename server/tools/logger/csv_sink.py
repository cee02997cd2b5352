"""The CSV sink: a file per stream, events as JSON lines, an index of the streams.

Each file: first the comment line ``csv_comment(rig, version)`` of ``server.wire.records``,
``# rig balls, model 1`` (the rig and its model version, ``Frame.version``; ``# rig balls, model ``
from a twin older than the version), then the header ``seq,t [s],<channel> [<unit>],...``
(``csv_header``), then a row per sample, floats ``%.17g`` (exact), ``nan`` where a value was
null. Read it with ``comment="#"`` (pandas, numpy). A new model version mid-run starts a new
file, as a new rig or column set does (``recorder``). A new file is flushed with its head and
first rows at once (everything the writer needs is imported before the logger subscribes), then
every frame (``FLUSH_S``), so a killed logger loses at most a frame besides what it never
received. The names are in ``layout``.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import orjson

from server.tools.logger.layout import Stream, events_path, file_head, safe_name, streams_index
from server.wire.messages import Frame
from server.wire.records import write_csv_rows

if TYPE_CHECKING:
    from server.tools.logger.resume import Earlier

FLUSH_S = 0.02  # CSV files are flushed this often while samples arrive: every frame


class CsvSink:
    """One CSV file per stream (see the module docstring for the names), events as JSON lines,
    and ``<stem>.streams.jsonl``: a line per stream (file, twin, run, rig, version, columns), written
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
                suffix = f".{safe_name(twin)}" + (f".{n}" if n > 1 else "")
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
        entry = {"file": path.name, "twin": stream.twin, "run": stream.run, "rig": stream.rig, "version": stream.version,
                 "columns": stream.column_set}
        self._index.write(orjson.dumps(entry) + b"\n")
        self._index.flush()  # before any row: a file's rows never exist without its line here
        handle = open(path, "w", newline="")
        handle.write("".join(line + "\n" for line in file_head(stream)))
        self.files.append(path)
        self._open.append(handle)
        stream.handle = handle
        stream.target = str(path)

    def reopen_stream(self, stream: Stream) -> None:
        """Append to a stream of the recording resumed (its torn last row already cut)."""
        path = Path(stream.target)
        with open(path, "rb") as existing:
            first = existing.readline()
        comment, header = file_head(stream)
        handle = open(path, "a", newline="")
        if not first:  # killed before even the comment reached the file
            handle.write(f"{comment}\n{header}\n")
        elif first.startswith(b"#") and path.stat().st_size == len(first):  # killed between comment and header
            handle.write(header + "\n")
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
