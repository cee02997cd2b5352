"""Simulating a recorded run again (``maglev-twin replay --resimulate``), bit for bit.

A twin announces what its run starts from in a ``start`` event (rig, model version, seed), and
every command it applied is an event with its tick; a rewind's event names the run and the tick
it went back to. A recording that holds them from the twin's start (the logger was there before
the twin) can therefore be run again by this version of the twin: each run segment from its
start (a fresh twin of that seed) or from the tick of the earlier segment it was rewound to
(rebuilt as the live twin rebuilt it, ``twin.history``), with the segment's commands at their
ticks. The samples recomputed are compared with the recorded ones; every differing sample is
counted. Refused, naming why: no ``start`` event (the logger joined late, or an older twin), a
model version other than this twin's, a rig switch, a span in mode external (the controller's
replies are not recorded).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from server.tools.recording import Recording, Segment
from twin import Simulator, ValidationError, command_from_dict, make_rig
from twin.commands import TWIN_COMMAND_KINDS, Command
from twin.external import EXTERNAL_MODE
from twin.history import History, HistoryLimits


@dataclass
class Resimulated:
    """A recording simulated again: per segment, the samples recomputed, how many differ from
    the recorded ones, and the history to branch from."""

    segments: list[Segment]
    differing: list[int]
    histories: dict[str, History]


def command_of(event: dict[str, Any]) -> Command:
    """The command an applied-command event records (its ``derived`` settings left out)."""
    data = {k: v for k, v in (event.get("data") or {}).items() if k != "derived"}
    value = data["value"] if set(data) == {"value"} else data
    return command_from_dict({event["kind"]: value})


def resimulate(recording: Recording) -> Resimulated:
    """See the module.

    Raises:
        ValidationError: field ``--resimulate``, saying why this recording cannot be run again.
    """
    events = recording.events
    start = next((e for e in events if e.get("kind") == "start"), None)
    if start is None:
        raise ValidationError("--resimulate", "the recording has no start event: the logger joined after the twin started "
                                              "(or the twin is older), so its seed and first commands are not in it")
    rig = make_rig(start["data"]["rig"])
    if str(start["data"].get("version")) != rig.info.version:
        raise ValidationError("--resimulate", f"recorded with model {start['data'].get('version')} of rig {rig.info.name}; "
                                              f"this twin's is {rig.info.version}")
    if any(e.get("kind") == "rig" for e in events):
        raise ValidationError("--resimulate", "the twin switched rigs during the recording; a resimulation follows one rig")
    if any(e.get("kind") == "mode" and (e.get("data") or {}).get("value") == EXTERNAL_MODE for e in events):
        raise ValidationError("--resimulate", "the twin ran in mode external: its controller's replies are not recorded")
    commands: dict[str, list[dict[str, Any]]] = {}
    rewinds: dict[str, dict[str, Any]] = {}
    for e in events:
        if e.get("kind") in TWIN_COMMAND_KINDS:
            commands.setdefault(e["run"], []).append(e)
        elif e.get("kind") == "rewind":
            rewinds[e["run"]] = e["data"]
    histories: dict[str, History] = {}
    out, differing = [], []
    rate = rig.info.tick_rate_hz
    for segment in recording.segments:
        if segment.run == start["run"]:
            sim = Simulator(rig, seed=int(start["data"]["seed"]), settings=start["data"].get("settings") or {})
            history, skip = History(rig, HistoryLimits(window_s=1e9)), 0
        elif segment.run in rewinds and rewinds[segment.run]["previous_run"] in histories:
            back = rewinds[segment.run]
            history = histories[back["previous_run"]].snapshot()
            sim = history.rebuild(int(back["to_tick"]), "--resimulate")
            history.cut(int(back["to_tick"]))
            skip = len(sim.queued)  # re-applied at the branch point, and recorded again there
        else:
            raise ValidationError("--resimulate", f"run segment {segment.run}: neither the twin's start nor a rewind of a run before it")
        ticks = np.rint(segment.t_s * rate).astype(np.int64)
        block = _run(sim, history, [e for e in commands.get(segment.run, []) if e["tick"] >= sim.tick][skip:], int(ticks[-1]) + 1)
        histories[segment.run] = history
        rows = block.data[ticks - block.seq]
        columns = [block.channels.index(name) for name in recording.channels]
        again = rows[:, columns]
        same = (again == segment.data) | (np.isnan(again) & np.isnan(segment.data))
        differing.append(int((~same.all(axis=1)).sum()))
        out.append(Segment(segment.run, segment.seq, segment.t_s, again))
    return Resimulated(out, differing, histories)


def _run(sim: Simulator, history: History, events: list[dict[str, Any]], end_tick: int) -> Any:
    """Run ``sim`` to ``end_tick`` with ``events``' commands at their ticks, recording its
    history as the live runtime does; the samples from where it stood."""
    from twin import SampleBlock

    blocks = []
    k = 0
    while sim.tick < end_tick:
        while k < len(events) and events[k]["tick"] <= sim.tick:
            sim.submit(command_of(events[k]))
            k += 1
        upto = min(end_tick, events[k]["tick"]) if k < len(events) else end_tick
        history.before_run(sim)
        first = sim.tick
        blocks.append(sim.run(upto - sim.tick))
        history.after_run(sim, first)
    return SampleBlock.concatenate(blocks)
