"""The recent past of one twin, rebuilt exactly at any tick: checkpoints plus a command journal.

The simulator is deterministic (same state, same commands at the same ticks: the same bits,
however a run is cut up), so the past needs no samples stored. ``History`` keeps

- a checkpoint (``Simulator.checkpoint``, a few kB) every ``checkpoint_s`` of simulated time;
- the journal: the commands queued at each tick boundary where there were any, with the
  settings each leads to, as the simulator accepted them;
- the spans it cannot rebuild: ticks run in mode external, or after it until a reset (the
  replies came from a controller outside the twin, and are not recorded).

``rebuild(tick)`` restores the last checkpoint at or before ``tick`` and replays the journal up
to it: at most ``checkpoint_s`` of simulated time, however far back the tick is (measured by
tests/bench/bench_history.py: the Angstrom's worst rebuild 8-10 ms, half a 20 ms frame; balls
and lamstf under 2 ms; ten minutes of the Angstrom's history 6.1 MB). The window is
``window_s`` of simulated time, or less where ``max_bytes`` is reached first; the oldest
checkpoints go first. Memory is counted as pickled sizes: the process's resident memory grew
1.7x that for the Angstrom (3x for the balls' smaller checkpoints).

Pure and single-threaded: the live runtime calls it under its lock (``server.live.runtime``).
"""

from __future__ import annotations

import pickle
from bisect import bisect_left, bisect_right
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from twin.commands import Command, SetMode, Settings
from twin.errors import ConflictError
from twin.external import EXTERNAL_MODE
from twin.rig import Rig
from twin.simulator import SampleBlock, Simulator

Queued = tuple[tuple[Command, Settings], ...]


@dataclass(frozen=True)
class HistoryLimits:
    """How much of the past a live twin keeps.

    Attributes:
        window_s: simulated seconds kept (10 minutes by default).
        max_bytes: most memory for checkpoints and journal, bytes (200 MB); the window
            shrinks first.
        checkpoint_s: simulated seconds between checkpoints: the most a rebuild replays.
    """

    window_s: float = 600.0
    max_bytes: int = 200_000_000
    checkpoint_s: float = 1.0


@dataclass(frozen=True)
class Checkpoint:
    tick: int
    state: Mapping[str, Any]
    bytes: int


class History:
    """Checkpoints, journal and opaque spans of one simulator of ``rig`` (see the module)."""

    def __init__(self, rig: Rig, limits: HistoryLimits | None = None) -> None:
        self.rig = rig
        self.limits = limits = limits or HistoryLimits()
        self._rate = rig.info.tick_rate_hz
        self._every = max(1, round(limits.checkpoint_s * self._rate))
        self._checkpoints: list[Checkpoint] = []
        self._journal: list[tuple[int, Queued, int]] = []  # (tick, queued, bytes)
        self._opaque: list[tuple[int, int]] = []  # [start, end) ticks that cannot be rebuilt
        self._bytes = 0
        self._external_run = False  # the run about to go ran in mode external at some tick (before_run)
        self.end_tick = 0  # the tick the twin has reached (the next one to run)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled with its rig's name (the rig is made again where it is unpickled: a worker)."""
        return {**self.__dict__, "rig": self.rig.info.name}

    def __setstate__(self, state: dict[str, Any]) -> None:
        from twin.rigs import make_rig

        self.__dict__.update({**state, "rig": make_rig(state["rig"])})

    # ------------------------------------------------------------------------------ recording
    def before_run(self, sim: Simulator) -> None:
        """The simulator is about to run from ``sim.tick``: checkpoint it if one is due (never in
        or after mode external until a reset) and journal its queued commands."""
        tick = sim.tick
        self.end_tick = tick
        due = not self._checkpoints or tick - self._checkpoints[-1].tick >= self._every or self._opaque_after(self._checkpoints[-1].tick)
        if due and sim.external is None and sim.settings.mode != EXTERNAL_MODE and (not self._checkpoints or self._checkpoints[-1].tick < tick):
            state = sim.checkpoint()
            size = len(pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))  # 0.1 ms a second: counted as it is
            self._checkpoints.append(Checkpoint(tick, state, size))
            self._bytes += size
        queued = sim.queued
        outside = sim.external is not None or sim.settings.mode == EXTERNAL_MODE
        # In or after mode external the run cannot be rebuilt (and commands may apply mid-run, while
        # the exchange waits): nothing to journal, or the journal would grow without bound.
        self._external_run = outside or any(isinstance(c, SetMode) and c.mode == EXTERNAL_MODE for c, _ in queued)
        if queued and not outside:
            size = len(pickle.dumps(queued, protocol=pickle.HIGHEST_PROTOCOL))
            self._journal.append((tick, queued, size))
            self._bytes += size
        self._trim()

    def after_run(self, sim: Simulator, first_tick: int) -> None:
        """The simulator ran ``first_tick`` .. ``sim.tick - 1``: mark them opaque where mode
        external was in force, or its loop is still kept (until a reset)."""
        self.end_tick = sim.tick
        if self._external_run or sim.external is not None or sim.settings.mode == EXTERNAL_MODE:
            if self._opaque and self._opaque[-1][1] >= first_tick:
                self._opaque[-1] = (self._opaque[-1][0], sim.tick)
            else:
                self._opaque.append((first_tick, sim.tick))

    def _opaque_after(self, tick: int) -> bool:
        return bool(self._opaque) and self._opaque[-1][1] > tick

    def _trim(self) -> None:
        """Drop the oldest checkpoints beyond the window or the budget (keeping the newest), and
        the journal and opaque spans before the oldest checkpoint left."""
        window = round(self.limits.window_s * self._rate)
        while len(self._checkpoints) > 1 and (self._checkpoints[1].tick <= self.end_tick - window or self._bytes > self.limits.max_bytes):
            self._bytes -= self._checkpoints.pop(0).bytes
        if not self._checkpoints:
            return
        first = self._checkpoints[0].tick
        while self._journal and self._journal[0][0] < first:
            self._bytes -= self._journal.pop(0)[2]
        self._opaque = [(a, b) for a, b in self._opaque if b > first]

    # -------------------------------------------------------------------------------- reading
    @property
    def start_tick(self) -> int:
        """The oldest tick that can be rebuilt (``end_tick`` if none)."""
        window = round(self.limits.window_s * self._rate)
        return max(self._checkpoints[0].tick, self.end_tick - window) if self._checkpoints else self.end_tick

    @property
    def bytes(self) -> int:
        """Memory held by checkpoints and journal (pickled sizes), bytes."""
        return self._bytes

    def describe(self) -> dict[str, Any]:
        """The window (ticks and s), the checkpoints, the memory against its budget and the spans that cannot be rebuilt."""
        dt = 1.0 / self._rate
        return {
            "from_tick": self.start_tick, "to_tick": self.end_tick, "from_t_s": self.start_tick * dt, "to_t_s": self.end_tick * dt,
            "window_s": self.limits.window_s, "checkpoint_s": self._every * dt, "checkpoints": len(self._checkpoints),
            "journal_entries": len(self._journal), "bytes": self._bytes, "max_bytes": self.limits.max_bytes,
            "unrebuildable": [{"from_t_s": a * dt, "to_t_s": b * dt, "reason": "mode external (the controller's replies are not recorded)"}
                              for a, b in self._opaque],
        }

    def check(self, tick: int, field: str = "t_s") -> Checkpoint:
        """The checkpoint a rebuild of ``tick`` starts from.

        Raises:
            ConflictError: ``tick`` is outside the window, or a span between its checkpoint and
                it ran in mode external (names ``field`` and the window, in s).
        """
        dt = 1.0 / self._rate
        if not self.start_tick <= tick <= self.end_tick:
            raise ConflictError(field, f"{tick * dt:.6g} s is outside the history window "
                                       f"{self.start_tick * dt:.6g} .. {self.end_tick * dt:.6g} s (simulated time)")
        k = bisect_right(self._checkpoints, tick, key=lambda c: c.tick) - 1
        if k < 0:
            raise ConflictError(field, f"{tick * dt:.6g} s: no checkpoint at or before it")
        start = self._checkpoints[k]
        for a, b in self._opaque:
            if a < tick and b > start.tick:
                raise ConflictError(field, f"{tick * dt:.6g} s cannot be rebuilt: {a * dt:.6g} .. {b * dt:.6g} s ran in mode external "
                                           "(the controller's replies are not recorded); pick a time outside that span or after a reset")
        return start

    def _journal_index(self, tick: int) -> int:
        """The first journal entry at or after ``tick``."""
        return bisect_left(self._journal, tick, key=lambda entry: entry[0])

    def rebuild(self, tick: int, field: str = "t_s") -> Simulator:
        """A simulator exactly as the twin was at ``tick`` (its commands queued for that tick
        included): it runs on bit for bit as the twin did, given the same commands.

        Raises:
            ConflictError: see ``check``.
        """
        start = self.check(tick, field)
        sim = Simulator.restore(self.rig, start.state)
        for at, queued, _ in self._journal[self._journal_index(start.tick):]:
            if at > tick:
                break
            if at > sim.tick:
                sim.run(at - sim.tick)
            sim.requeue(queued)
        if tick > sim.tick:
            sim.run(tick - sim.tick)
        sim.pop_events()
        return sim

    def replay(self, from_tick: int, to_tick: int) -> tuple[SampleBlock, Simulator]:
        """The samples of ticks ``from_tick`` .. ``to_tick - 1`` as the twin produced them, and
        the simulator at ``to_tick`` (its events: those of the replayed ticks)."""
        sim = self.rebuild(from_tick, "from_t_s")
        blocks: list[SampleBlock] = []
        for at, queued, _ in self._journal[self._journal_index(from_tick + 1):]:
            if at >= to_tick:
                break
            if at > sim.tick:
                blocks.append(sim.run(at - sim.tick))
            sim.requeue(queued)
        if to_tick > sim.tick:
            blocks.append(sim.run(to_tick - sim.tick))
        return SampleBlock.concatenate(blocks), sim

    def snapshot(self) -> History:
        """A copy that the live twin's later runs do not touch (for a rebuild on another thread)."""
        copy = History.__new__(History)
        copy.__dict__.update(self.__dict__)
        copy._checkpoints, copy._journal, copy._opaque = list(self._checkpoints), list(self._journal), list(self._opaque)
        return copy

    def cut(self, tick: int) -> History:
        """Split at ``tick`` (a rewind to it): this history keeps what came before, and the
        history returned holds the timeline that went on from there, to ``end_tick``, so that
        it can still be replayed."""
        later = self.snapshot()
        base = bisect_right(later._checkpoints, tick, key=lambda c: c.tick) - 1  # the later timeline starts from this one
        if base > 0:
            later._checkpoints = later._checkpoints[base:]
            later._journal = later._journal[later._journal_index(later._checkpoints[0].tick):]
            later._bytes = sum(c.bytes for c in later._checkpoints) + sum(j[2] for j in later._journal)
        self._checkpoints = [c for c in self._checkpoints if c.tick <= tick]
        self._journal = [j for j in self._journal if j[0] < tick]  # those at tick are queued in the rebuilt twin
        self._opaque = [(a, min(b, tick)) for a, b in self._opaque if a < tick]
        self._bytes = sum(c.bytes for c in self._checkpoints) + sum(j[2] for j in self._journal)
        self.end_tick = tick
        return later
