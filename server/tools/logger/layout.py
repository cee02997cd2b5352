"""Where a recording lives on disk: the names of its files, and the ``Stream`` each holds.

CSV: the first stream writes ``--out``; later ones write ``--out`` with ``.<twin>`` (and
``.<n>`` from a twin's second stream on) before the extension (``run.csv``, ``run.b.csv``,
``run.a.2.csv``); events go to ``<stem>.events.jsonl`` and ``<stem>.streams.jsonl`` names each
file's twin, run, rig, model version and columns, a JSON line per stream. MCAP: ``run.mcap``, then one part
per ``--resume``: ``run.1.mcap``, ``run.2.mcap``. The sinks write these names, resume reads them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson

from server.wire.records import csv_comment, csv_header


@dataclass
class Stream:
    """A run of consecutive samples of one twin with one rig, model version and column set, and
    where it goes."""

    twin: str
    run: str
    rig: str
    column_set: tuple[tuple[str, str], ...]
    target: str  # file name (CSV) or MCAP topic
    first_seq: int
    last_seq: int = -1
    handle: Any = None  # the sink's own state (open file, channel id)
    version: str = ""  # the rig's model version (``Frame.version``; "" from an older twin)


def safe_name(name: str) -> str:
    """A twin id as a part of a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def streams_index(out: Path) -> Path:
    """CSV: one JSON line per stream (file, twin, run, rig, version, columns) beside ``out``."""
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


def read_index(index: Path) -> list[dict[str, Any]]:
    """The entries of ``<stem>.streams.jsonl``; a torn last line is skipped."""
    if not index.exists():
        return []
    entries = []
    for line in index.read_bytes().splitlines():
        try:
            entry = orjson.loads(line)
        except orjson.JSONDecodeError:
            continue  # a torn last line (a killed logger)
        if isinstance(entry, dict):
            entries.append(entry)
    return entries


def recording_files(out: Path, fmt: str) -> list[Path]:
    """The existing files of the recording at ``out``."""
    if fmt == "mcap":
        return mcap_parts(out)
    files = [path for path in (out, streams_index(out), events_path(out)) if path.exists()]
    for entry in read_index(streams_index(out)):
        name = entry.get("file")
        path = out.with_name(name) if isinstance(name, str) and name and "/" not in name else None
        if path is not None and path.is_file() and path not in files:
            files.append(path)
    return files


def file_head(stream: Stream) -> tuple[str, str]:
    """The two lines a stream's file starts with: the comment (rig, model version), the header."""
    return csv_comment(stream.rig, stream.version), csv_header(tuple(n for n, _ in stream.column_set), dict(stream.column_set))
