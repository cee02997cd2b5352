"""A recording as the replay reads it: an MCAP of ``maglev-twin log`` (one twin of it) or a CSV
of ``log`` or ``simulate``, as run segments of samples and the twin's events
(``server.tools.replay`` plays it, ``server.tools.resimulate`` runs it again)."""

from __future__ import annotations

import csv
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin import ValidationError


@dataclass
class Segment:
    """One run of the twin in the recording: its samples in order."""

    run: str
    seq: np.ndarray
    t_s: np.ndarray
    data: np.ndarray


@dataclass
class Recording:
    """What a replay shows: one twin's rig, channels and run segments, and its events."""

    path: Path
    twin: str
    rig: str
    version: str
    channels: tuple[str, ...]
    units: dict[str, str]
    segments: list[Segment]
    events: list[dict[str, Any]] = field(default_factory=list)
    schedule: dict[str, Any] | None = None
    """A batch run's CSV (``simulate``, an experiment's data): the schedule it ran."""

    @property
    def samples(self) -> int:
        return sum(len(s.t_s) for s in self.segments)


def load(path: Path, twin: str | None = None) -> Recording:
    """Read a recording (MCAP or CSV, by its suffix).

    Raises:
        ValidationError: unreadable, empty, of several twins without ``twin`` named, or naming
            a twin it does not hold (field ``recording`` or ``--twin``).
    """
    if not path.is_file():
        raise ValidationError("recording", f"{path}: no such file")
    recording = _load_mcap(path, twin) if path.suffix == ".mcap" else _load_csv(path)
    if not recording.samples:
        raise ValidationError("recording", f"{path}: no samples")
    return recording


def _load_csv(path: Path) -> Recording:
    rig, version = "", ""
    with open(path, newline="") as handle:
        lines = iter(handle)
        first = next(lines, "")
        schedule = None
        while first.startswith("#"):  # ``# rig balls, model 1``, ``# schedule {...}`` (server.wire.records.csv_comment)
            if first.startswith("# rig "):
                rig, _, version = first[len("# rig "):].strip().partition(", model ")
            elif first.startswith("# schedule "):
                try:
                    schedule = json.loads(first[len("# schedule "):])
                except ValueError:
                    raise ValidationError("recording", f"{path}: its '# schedule' line is not JSON") from None
            first = next(lines, "")
        columns = next(csv.reader([first]), [])
        if columns[:2] != ["seq", "t [s]"]:
            raise ValidationError("recording", f"{path}: not a maglev-twin CSV (its header starts {columns[:2]})")
        names = tuple(c.rsplit(" [", 1)[0] for c in columns[2:])
        units = {n: c.rsplit(" [", 1)[1].rstrip("]") if " [" in c else "" for n, c in zip(names, columns[2:])}
        table = np.loadtxt(lines, delimiter=",", ndmin=2) if names else np.zeros((0, 2))
    if not rig:
        raise ValidationError("recording", f"{path}: no '# rig' line: which rig recorded it is not known")
    segment = Segment("", table[:, 0].astype(np.int64), table[:, 1], table[:, 2:])
    return Recording(path, "csv", rig, version, names, units, [segment], schedule=schedule)


def _load_mcap(path: Path, twin: str | None) -> Recording:
    import orjson
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, Channel] = {}
    rows: dict[str, list[dict[str, Any]]] = {}
    events: dict[str, list[dict[str, Any]]] = {}
    with open(path, "rb") as handle:
        try:
            for item in StreamReader(handle).records:
                if isinstance(item, Channel):
                    channels[item.id] = item
                elif isinstance(item, Message) and item.channel_id in channels:
                    channel = channels[item.channel_id]
                    name = channel.metadata.get("twin") or channel.topic.split("/")[2]
                    target = events if channel.topic.endswith("/events") else rows
                    target.setdefault(name, []).append(orjson.loads(item.data) | {"_channel": item.channel_id})
        except (McapError, struct.error, ValueError):  # a torn end (a killed logger's): what came before is kept
            pass
    if not rows:
        raise ValidationError("recording", f"{path}: no twin's samples in it")
    if twin is None:
        if len(rows) > 1:
            raise ValidationError("--twin", f"{path} holds twins {', '.join(sorted(rows))}: name one")
        twin = next(iter(rows))
    if twin not in rows:
        raise ValidationError("--twin", f"{path} holds no twin {twin!r} (it holds {', '.join(sorted(rows))})")
    messages = rows[twin]
    first = channels[messages[0]["_channel"]]
    rig, version = first.metadata.get("rig", ""), first.metadata.get("rig_version", "")
    units = json.loads(first.metadata.get("units", "{}"))
    names = tuple(units)
    segments: list[Segment] = []
    run, chunk = None, []
    for m in [m for m in messages if channels[m["_channel"]].metadata.get("rig", "") == rig]:  # the first rig's (a rig switch: another replay)
        if m["run"] != run and chunk:
            segments.append(_segment(run, chunk, names))
            chunk = []
        run = m["run"]
        chunk.append(m)
    if chunk:
        segments.append(_segment(run, chunk, names))
    return Recording(path, twin, rig, version, names, units, segments, [e for e in events.get(twin, []) if e.pop("_channel", True)])


def _segment(run: str | None, messages: list[dict[str, Any]], names: tuple[str, ...]) -> Segment:
    t = np.array([m["t"] for m in messages], dtype=float)
    seq = np.array([m["seq"] for m in messages], dtype=np.int64)
    data = np.array([[np.nan if m.get(n) is None else m[n] for n in names] for m in messages], dtype=float)
    return Segment(run or "", seq, t, data.reshape(len(messages), len(names)))
