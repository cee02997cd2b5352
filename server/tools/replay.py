"""``maglev-twin replay``: a recording opened in the dashboard, read-only, with play, pause,
speed and the timeline.

A recording is an MCAP from ``maglev-twin log`` (one twin of it: ``--twin``) or a CSV from
``maglev-twin log`` or ``simulate``. Its samples are played in the order they were recorded, one
run segment after another (a restart or a rewind of the twin starts a new segment: the plots
start again there, as on the live twin). ``ReplayLink`` is the dashboard's link to it
(``web.link.TwinLink``): *Resume*, *Pause* and *Speed* play it; *Rewind here* on the timeline
moves the playhead to the time shown; every command that would change a twin is refused, naming
the replay.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from server.tools.recording import Recording, load
from server.wire.events import EventLog
from twin import ConflictError, SampleBlock, ValidationError
from twin.commands import COMMAND_KINDS


class ReplayLink:
    """The dashboard's link to a recording (see the module): a playhead over its samples.

    With ``resimulated`` (``server.tools.resimulate``) it plays the samples simulated again and
    can branch: *Branch from here* runs a what-if from the rebuilt state of the time shown, in
    this process, and lists it for the overlay beside the recording."""

    def __init__(self, recording: Recording, resimulated: Any = None) -> None:
        from twin import make_rig

        if resimulated is not None:
            recording = Recording(recording.path, recording.twin, recording.rig, recording.version, recording.channels, recording.units,
                                  resimulated.segments, recording.events)
        self.resimulated = resimulated
        self._branches: dict[str, dict[str, Any]] = {}
        self.recording = recording
        self.twin_id = f"replay of {recording.path.name}" + (f" ({recording.twin})" if recording.twin != "csv" else "")
        self._info = make_rig(recording.rig).info.as_dict()
        self._lock = threading.Lock()
        self._t = np.concatenate([s.t_s for s in recording.segments])
        self._seq = np.concatenate([s.seq for s in recording.segments])
        self._starts = np.cumsum([0] + [len(s.t_s) for s in recording.segments])
        self._position = 0.0  # samples played (a fraction between two)
        self._playing, self._speed = False, 1.0  # at the first sample, paused: Resume plays
        self._clock = time.monotonic()
        self._events = EventLog()
        self._events_shown = 0
        catalog = [c["name"] for c in self._info["channels"]]
        self.channels = tuple(catalog)
        data = np.concatenate([s.data for s in recording.segments])
        self._rows = np.full((len(data), len(catalog)), np.nan)  # in the catalog's order: NaN where the recording lacks one
        for k, name in enumerate(catalog):
            if name in recording.channels:
                self._rows[:, k] = data[:, recording.channels.index(name)]
        self.missing = sorted(set(catalog) - set(recording.channels))

    # ---------------------------------------------------------------------------- the playhead
    def _index(self) -> int:
        """The last sample played (advancing the playhead while playing)."""
        now = time.monotonic()
        if self._playing:
            rate = float(self._info["tick_rate_hz"])
            self._position = min(len(self._t) - 1.0, self._position + (now - self._clock) * rate * self._speed)
            if self._position >= len(self._t) - 1:
                self._playing = False  # the end: paused there
        self._clock = now
        index = int(self._position)
        for event in self.recording.events[self._events_shown:]:
            if event.get("seq", 0) > self._seq[index]:
                break
            self._events.append(event)
            self._events_shown += 1
        return index

    def _segment_start(self, index: int) -> int:
        return int(self._starts[np.searchsorted(self._starts, index, side="right") - 1])

    # ------------------------------------------------------------------------ TwinLink
    def rig_info(self) -> dict[str, Any]:
        return self._info

    def status(self) -> dict[str, Any]:
        with self._lock:
            index = self._index()
            row = dict(zip(self.channels, self._rows[index].tolist()))
            mode = self._info["modes"][int(row["mode"])]["name"] if np.isfinite(row.get("mode", np.nan)) else self._info["default_mode"]
            return {
                "twin_id": self.twin_id, "rig": self.recording.rig, "rig_version": self.recording.version, "mode": mode,
                "sim_time_s": float(self._t[index]), "tick": index, "running": self._playing, "speed": self._speed, "max_speed": 100.0,
                "fault": "", "faults": [], "alarms": [], "realtime_factor": self._speed if self._playing else 0.0, "replay": str(self.recording.path),
                "run": self.recording.segments[int(np.searchsorted(self._starts, index, side="right") - 1)].run,
            }

    def latest(self) -> dict[str, Any]:
        status = self.status()
        return {"settings": {"mode": status["mode"]}, "channels": {}, "seq": status["tick"], "t": status["sim_time_s"]}

    def samples(self, seconds: float) -> SampleBlock:
        with self._lock:
            index = self._index()
            rate = float(self._info["tick_rate_hz"])
            first = max(self._segment_start(index), index + 1 - max(1, int(seconds * rate)))
            return SampleBlock(int(self._seq[first]), self._t[first:index + 1].copy(), self._rows[first:index + 1].copy(), self.channels)

    def samples_between(self, from_t_s: float, to_t_s: float) -> SampleBlock:
        """The samples of the segment played now from ``from_t_s`` to ``to_t_s`` (s)."""
        with self._lock:
            index = self._index()
            k = int(np.searchsorted(self._starts, index, side="right") - 1)
            span = slice(int(self._starts[k]), int(self._starts[k + 1]))
            t = self._t[span]
            inside = (t >= from_t_s) & (t < to_t_s)
            if not inside.any():
                raise ConflictError("t_s", f"the recording's segment shown holds {t[0]:.3f} .. {t[-1]:.3f} s")
            return SampleBlock(int(self._seq[span][inside][0]), t[inside].copy(), self._rows[span][inside].copy(), self.channels)

    def history(self) -> dict[str, Any]:
        """The span the timeline can look back over: the segment played now, up to the playhead."""
        with self._lock:
            index = self._index()
            start = self._segment_start(index)
            return {"from_t_s": float(self._t[start]), "to_t_s": float(self._t[index])}

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]:
        return self._events.since(count)

    def command(self, kind: str, payload: Any = None) -> Any:
        if kind not in COMMAND_KINDS:
            raise ValidationError("command", f"unknown command {kind!r}")
        with self._lock:
            if kind == "run":
                self._index()
                if payload.get("speed") is not None:
                    self._speed = float(payload["speed"])
                if payload.get("running") is not None:
                    self._playing = bool(payload["running"]) and self._position < len(self._t) - 1
                return {"running": self._playing, "speed": self._speed}
            if kind == "rewind":  # the timeline's "Rewind here": the playhead moves there
                target = float(payload.get("t_s", 0.0))
                index = self._index()
                start = self._segment_start(index)
                self._position = float(start + int(np.searchsorted(self._t[start:index + 1], target, side="left")))
                self._playing = False
                return {"t": float(self._t[int(self._position)]), "branch": {"id": "(replay: the playhead moved)"}}
        raise ConflictError(kind, f"a replay of {self.recording.path.name} is read-only: it plays, pauses and seeks, nothing else")

    def branches(self) -> list[dict[str, Any]]:
        with self._lock:
            return [{k: v for k, v in b.items() if k != "csv"} for b in self._branches.values()]

    def branch(self, body: dict[str, Any]) -> dict[str, Any]:
        """A what-if from a tick of the segment shown, with other settings (``--resimulate`` only)."""
        if self.resimulated is None:
            raise ConflictError("branch", "a replay branches only with --resimulate (it rebuilds the recorded run)")
        from server.tools.experiments import metrics
        from server.wire.records import csv_comment, csv_text

        rate = float(self._info["tick_rate_hz"])
        with self._lock:
            index = self._index()
            k = int(np.searchsorted(self._starts, index, side="right") - 1)
            run, span = self.recording.segments[k].run, slice(int(self._starts[k]), int(self._starts[k + 1]))
            tick = round(float(body.get("from_t_s", self._t[index])) * rate)
        history = self.resimulated.histories[run]
        sim = history.rebuild(tick, "from_t_s")
        if body.get("settings"):
            sim.submit_settings(body["settings"])
        ticks = max(1, round(float(body.get("duration_s", 1.0)) * rate))
        started = time.perf_counter()
        block = sim.run(ticks)
        units = sim.info.units
        branch_id = f"r-{len(self._branches) + 1}"
        described = {"from_tick": tick, "from_t_s": tick / rate, "to_tick": tick + ticks, "duration_s": ticks / rate,
                     "settings": body.get("settings") or {}}
        t, rows = self._t[span], self._rows[span]  # the recording's own samples of those ticks, in the segment branched from
        recorded = (np.rint(t * rate) >= tick) & (np.rint(t * rate) < tick + ticks)
        live = None
        if recorded.sum() == ticks:
            live = metrics(SampleBlock(tick, t[recorded], rows[recorded], self.channels), units, 0.0, "")
        entry = {"id": branch_id, "status": "done", "kind": "branch", "branch": described, "error": None,
                 "metrics": metrics(block, units, time.perf_counter() - started, sim.fault), "live": live,
                 "csv": csv_text(block, units, csv_comment(sim.info.name, sim.info.version))}
        with self._lock:
            self._branches[branch_id] = entry
        return {"id": branch_id, "status": "done"}

    def branch_csv(self, branch_id: str) -> str:
        with self._lock:
            if branch_id not in self._branches:
                raise ConflictError("branch_id", f"no branch {branch_id!r}")
            return self._branches[branch_id]["csv"]

    def close(self) -> None:
        pass


def cmd_replay(args: Any) -> int:
    """``maglev-twin replay FILE``: the recording in the dashboard until Ctrl-C (exit 2 if it
    cannot be read or its port is taken)."""
    import sys
    import threading

    from server.wire.threads import exit_now, stop_on_signals
    from twin import TwinError
    from web.dashboard import Dashboard

    try:
        recording = load(Path(args.recording), args.twin)
        resimulated = None
        if args.resimulate:
            from server.tools.resimulate import resimulate

            resimulated = resimulate(recording)
            exact = sum(resimulated.differing) == 0
            print(f"maglev-twin replay --resimulate: {recording.samples} samples simulated again, "
                  + ("every one bit for bit as recorded" if exact else f"{sum(resimulated.differing)} differing from the recording"),
                  file=sys.stderr)
        link = ReplayLink(recording, resimulated)
    except (TwinError, OSError) as error:
        field_name, message = (error.field, error.message) if isinstance(error, TwinError) else ("recording", str(error))
        print(f"maglev-twin: error: {field_name}: {message}", file=sys.stderr)
        return 2
    stop = threading.Event()
    with stop_on_signals(stop):
        try:
            dashboard = Dashboard(link, host=args.host, port=args.viser_port, light_scene=args.light_scene)
        except OSError as error:
            print(f"maglev-twin: error: --viser-port: {args.viser_port}: {error.strerror or error}", file=sys.stderr)
            return 2
        try:
            lacking = f"; channels not in it (shown empty): {', '.join(link.missing)}" if link.missing else ""
            print(f"maglev-twin replay of {recording.path} (twin {recording.twin}, rig {recording.rig}, model {recording.version or '?'}; "
                  f"{recording.samples} samples in {len(recording.segments)} run segment(s), {len(recording.events)} events{lacking})\n"
                  f"  dashboard   {dashboard.url}   (paused at the start: Resume plays it)\n  Ctrl-C stops", file=sys.stderr)
            while not stop.wait(0.5):
                pass
        finally:
            dashboard.close()
    exit_now(0)
    return 0

