"""The fixed-step, multi-rate simulator shared by every rig.

The controller ticks at the rig's rate; the rig integrates its plant between ticks. Commands
are validated when submitted (a refused command raises and changes nothing), queued, and applied
at the next tick boundary, where they are recorded as events with that tick's time. One sample
of every channel is produced per tick. All randomness comes from one seeded generator, so the
same seed and the same command schedule give bit-identical traces, however a run is cut up.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from twin.catalog import RigInfo
from twin.commands import (
    Command,
    Disturb,
    Reset,
    SetMode,
    Settings,
    apply_command,
    apply_commands,
    command_fields,
    command_to_dict,
    commands_from_settings,
    default_settings,
)
from twin.errors import RigFailure
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST, EXTERNAL_MODE, ExternalLoop, ExternalTiming
from twin.rig import Rig

Exchange = Callable[[int, float, np.ndarray], Any]
"""An external controller's transport: (tick, t in s, sensor reading) -> its reply for that tick
(``{"tick", "actuators"}``), None when nothing came by the deadline, or ``twin.external.LOST``."""


@dataclass(frozen=True)
class Event:
    """Something that happened at a tick boundary: an applied command, a fault.

    Attributes:
        tick: tick index at which it took effect.
        t_s: simulated time at which it took effect, s.
        kind: ``setpoint``, ``mode``, ``gains``, ``params``, ``inject``, ``disturbance``, ``reset``
            (applied commands), ``fault`` (flags raised, latching), ``alarm`` (flags raised or cleared),
            ``level`` (an enumerated channel changed: a sub-mode switch per axis).
        data: details (the command's values; the flags raised/cleared and their text).
    """

    tick: int
    t_s: float
    kind: str
    data: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {"tick": self.tick, "t": self.t_s, "kind": self.kind, "data": self.data}


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive samples, column-wise.

    Attributes:
        seq: tick number of the first row (samples are numbered without gaps from 0).
        t_s: simulated time of each row, s.
        data: shape (rows, channels), SI units, columns as ``channels``.
        channels: channel names.
    """

    seq: int
    t_s: np.ndarray
    data: np.ndarray
    channels: tuple[str, ...] = field(default=())

    def __len__(self) -> int:
        return len(self.t_s)

    def column(self, name: str) -> np.ndarray:
        """All rows of channel ``name``."""
        return self.data[:, self.channels.index(name)]

    @staticmethod
    def concatenate(blocks: list[SampleBlock]) -> SampleBlock:
        """Join consecutive blocks (same channels) into one."""
        return SampleBlock(
            seq=blocks[0].seq,
            t_s=np.concatenate([b.t_s for b in blocks]),
            data=np.concatenate([b.data for b in blocks]),
            channels=blocks[0].channels,
        )


class Simulator:
    """One twin instance: a rig, its state, its settings and its event record.

    Args:
        rig: the rig to simulate.
        seed: seed of the twin's random generator (sensor noise).
        settings: initial dotted settings (``{"gains.k1": 125, "params.sensor_noise": 0}``),
            applied before the initial state is built.

    Raises:
        TwinError: an initial setting is invalid (names it).
    """

    def __init__(self, rig: Rig, *, seed: int = 0, settings: Mapping[str, Any] | None = None) -> None:
        self.rig = rig
        self.info = rig.info
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        configured = default_settings(rig)
        steps = apply_commands(rig, configured, commands_from_settings(settings or {}))
        configured = steps[-1] if steps else configured
        # The initial reset makes the params active; injections given here stay on from t = 0.
        configured = replace(apply_command(rig, configured, Reset()), inject=configured.inject)
        self._settings = configured
        self._next_settings = configured
        self._pending: list[tuple[Command, Settings]] = []  # with the settings each leads to
        self._state = rig.initial_state(configured)
        self._disturbance = np.zeros(len(self.info.disturbances))
        self._disturbance_ticks_left = np.zeros(len(self.info.disturbances), dtype=np.int64)  # per input
        self.tick = 0
        self.events: list[Event] = []
        self._last_row: np.ndarray | None = None
        self._fault_column = self.info.channel_index("fault")
        self._alarm_column = self.info.channel_index("alarm")
        self._mode_column = self.info.channel_index("mode")
        self._alarm_bits = 0  # as of the last row produced
        self._level_columns = [(i, c) for i, c in enumerate(self.info.channels) if c.levels]
        self._levels = {i: math.nan for i, _ in self._level_columns}  # last value of each
        self._failure = ""  # text of an exception the rig raised; cleared by a reset
        # Mode external (twin.external): the loop's counters and held command, and the bits of the
        # twin's own flags (controller_lost latching until a reset, controller_late per tick).
        self.external_timing = ExternalTiming()
        self.external: ExternalLoop | None = None
        self._own_fault_bits = 0
        self._reported_faults = 0  # the fault column of the last row: a bit not in it is news
        self._lost_bit = 1 << self.info.faults.index(CONTROLLER_LOST) if CONTROLLER_LOST in self.info.faults else 0
        self._late_bit = 1 << self.info.alarms.index(CONTROLLER_LATE) if CONTROLLER_LATE in self.info.alarms else 0

    # -------------------------------------------------------------------------------- history
    _SHARED = ("rig", "info", "external_timing", "external")
    """Attributes a checkpoint does not copy: the rig and its catalog (fixed), and mode
    external's loop and timing (a checkpoint is never taken in mode external: ``twin.history``)."""

    def checkpoint(self) -> dict[str, Any]:
        """This twin as it stands between two ticks, for ``restore``: its state, settings, random
        generator, disturbances, flags and counters, copied. Left out: what ``_SHARED`` names, the
        recorded events (already handed on) and the queued commands (``twin.history`` journals
        them apart, with the tick they apply at). A few kB (the Angstrom's: 9.7 kB pickled), 0.2 ms."""
        memo = {id(value): value for value in (getattr(self, name) for name in self._SHARED)}
        state = {k: copy.deepcopy(v, memo) for k, v in self.__dict__.items() if k not in self._SHARED and k not in ("events", "_pending")}
        return {**state, "events": [], "_pending": []}

    @classmethod
    def restore(cls, rig: Rig, state: Mapping[str, Any]) -> Simulator:
        """A twin of ``rig`` as ``checkpoint`` left it (``state`` is not consumed: restore it again
        for another copy); it runs on exactly as the original did from there."""
        sim = cls.__new__(cls)
        sim.rig, sim.info = rig, rig.info
        sim.__dict__.update(copy.deepcopy(dict(state)))
        sim.external_timing, sim.external = ExternalTiming(), None
        return sim

    @property
    def queued(self) -> tuple[tuple[Command, Settings], ...]:
        """The commands queued for the next tick boundary, each with the settings it leads to."""
        return tuple(self._pending)

    def requeue(self, queued: tuple[tuple[Command, Settings], ...]) -> None:
        """Queue commands as ``queued`` gave them, without validating them again: a replay of
        commands this rig accepted at this point of the same run (``twin.history``)."""
        self._pending.extend(queued)
        if queued:
            self._next_settings = queued[-1][1]

    # ----------------------------------------------------------------------------- inspection
    @property
    def t_s(self) -> float:
        """Simulated time of the next tick, s."""
        return self.tick * self.info.dt_s

    @property
    def settings(self) -> Settings:
        """Settings in force (pending commands not yet applied)."""
        return self._settings

    @property
    def pending_settings(self) -> Settings:
        """Settings as they will be once the queued commands are applied."""
        return self._next_settings

    @property
    def state(self) -> np.ndarray:
        """Copy of the full rig state (layout: ``rig.state_names``)."""
        return self._state.copy()

    def _fault_word(self) -> int:
        """The latched fault bits: the rig's (in its state) and the twin's own (controller_lost)."""
        return self.rig.fault_bits(self._state) | self._own_fault_bits

    @property
    def faults(self) -> list[str]:
        """Names of the latched faults (``internal`` once the rig has raised), [] if none."""
        names = RigInfo.flag_names(self.info.faults, self._fault_word())
        return names + (["internal"] if self._failure else [])

    @property
    def alarms(self) -> list[str]:
        """Names of the alarms raised at the last tick, [] if none."""
        return RigInfo.flag_names(self.info.alarms, self._alarm_bits)

    @property
    def fault(self) -> str:
        """Current faults as text ('; '-separated), '' if none."""
        texts = [f.text for k, f in enumerate(self.info.faults) if self._fault_word() >> k & 1]
        return "; ".join(texts + ([self._failure] if self._failure else []))

    @property
    def alarm(self) -> str:
        """Current alarms as text, '' if none."""
        return "; ".join(f.text for k, f in enumerate(self.info.alarms) if self._alarm_bits >> k & 1)

    def warm_up(self) -> None:
        """Compile (or load) the rig's kernels now, leaving this twin untouched."""
        self.rig.warm_up()

    def latest_sample(self) -> dict[str, float]:
        """The last produced sample as {channel: value}, plus ``t`` (s) and ``seq``."""
        if self._last_row is None:
            return {}
        out = {"seq": self.tick - 1, "t": (self.tick - 1) * self.info.dt_s}
        out.update(zip(self.info.channel_names, self._last_row.tolist()))
        return out

    def pop_events(self) -> list[Event]:
        """Remove and return the events recorded so far."""
        events, self.events = self.events, []
        return events

    # ------------------------------------------------------------------------------- commands
    def submit(self, command: Command) -> None:
        """Validate ``command`` and queue it for the next tick boundary.

        Raises:
            ValidationError: malformed command (names the field); nothing is queued.
            ConflictError: the command does not fit the rig's mode or state.
        """
        self._next_settings = apply_command(self.rig, self._next_settings, command)
        self._pending.append((command, self._next_settings))

    def submit_settings(self, settings: Mapping[str, Any]) -> None:
        """Validate and queue dotted settings as one unit: all or nothing, checked as a whole
        (``apply_commands``), so that their order does not matter."""
        commands = commands_from_settings(settings)
        steps = apply_commands(self.rig, self._next_settings, commands)
        if steps:
            self._next_settings = steps[-1]
        self._pending.extend(zip(commands, steps))

    def _apply_pending(self) -> None:
        pending, self._pending = self._pending, []
        for i, (command, after) in enumerate(pending):
            if isinstance(command, SetMode) and command.mode == self._settings.mode:
                continue  # already in that mode: nothing to apply, nothing to record
            before = self._settings
            self._settings = after  # validated when submitted
            if isinstance(command, Reset):
                self._state = self.rig.initial_state(self._settings)
                self._disturbance[:] = 0.0
                self._disturbance_ticks_left[:] = 0
                self._failure = ""
                self._own_fault_bits = 0
                self._reported_faults = 0
                self.external = None
            elif isinstance(command, SetMode):
                self._state, self._settings = self.rig.on_mode_change(self._state, self._settings)
                if command.mode == EXTERNAL_MODE:
                    self.external = None  # a new external controller starts with fresh counters (the last one's stay until then)
                if self._settings is not after:  # the rig moved settings (bumpless): the rest follows
                    settings = self._settings
                    for j in range(i + 1, len(pending)):
                        settings = apply_command(self.rig, settings, pending[j][0], check=False)
                        pending[j] = (pending[j][0], settings)
            elif isinstance(command, Disturb):  # only the inputs named; a pulse on another runs on
                names = [d.name for d in self.info.disturbances]
                ticks = max(1, round(command.duration_s * self.info.tick_rate_hz))
                for name, value in command.values.items():
                    self._disturbance[names.index(name)] = float(value)
                    self._disturbance_ticks_left[names.index(name)] = ticks
            kind, data = next(iter(command_to_dict(command).items()))
            data = data if isinstance(data, dict) else {"value": data}
            derived = _changed(before, self._settings, command)
            if derived:  # what the rig derived from the command (bumpless transfer, derived gains)
                data = {**data, "derived": derived}
            self.events.append(Event(self.tick, self.t_s, kind, data))
        self._next_settings = self._settings

    # -------------------------------------------------------------------------------- running
    def run(self, n_ticks: int, exchange: Exchange | None = None) -> SampleBlock:
        """Apply queued commands, then advance ``n_ticks`` ticks and return their samples.

        In mode ``external`` every tick goes through ``exchange`` (``run_external``); without
        one nothing answers, no controller engages, and the rig's own controller holds the plant.

        Raises:
            RigFailure: the rig raised inside ``advance``; recorded as the fault ``internal``
                (an event), nothing advanced; every further run raises it until a reset.
        """
        if n_ticks < 1:
            raise ValueError("n_ticks must be >= 1")
        self._apply_pending()
        if self._failure:
            raise RigFailure("rig", self._failure)
        if self._settings.mode == EXTERNAL_MODE and self.rig.external is not None:
            return self.run_external(n_ticks, exchange or _nobody)
        return self._run(n_ticks)

    def _run(self, n_ticks: int, command: np.ndarray | None = None, settings: Settings | None = None) -> SampleBlock:
        """``n_ticks`` ticks with the queued commands applied (``command``: the external one;
        ``settings``: in place of the settings in force, for these ticks)."""
        settings = settings or self._settings
        blocks: list[np.ndarray] = []
        start = self.tick
        remaining = n_ticks
        while remaining:
            chunk = remaining
            running = self._disturbance_ticks_left[self._disturbance_ticks_left > 0]
            if len(running):
                chunk = min(chunk, int(running.min()))
            fault_before = self._reported_faults
            try:
                if command is None:
                    self._state, rows = self.rig.advance(self._state, settings, self._disturbance, chunk, self._rng)
                else:
                    self._state, rows = self.rig.advance(self._state, settings, self._disturbance, chunk, self._rng, command=command)
            except Exception as error:  # a bug or a numerical breakdown: never a silent death
                self._fail(error)
                if blocks:  # keep what was computed before the failure
                    break
                raise RigFailure("rig", self._failure) from error
            if self._own_fault_bits or (self.external is not None and self.external.late):
                rows[:, self._fault_column] = rows[:, self._fault_column].astype(np.int64) | self._own_fault_bits
                if self.external is not None and self.external.late:
                    rows[:, self._alarm_column] = rows[:, self._alarm_column].astype(np.int64) | self._late_bit
            self._record_flags(rows, fault_before)
            self._reported_faults = int(rows[-1, self._fault_column])
            if len(running):
                self._disturbance_ticks_left = np.maximum(self._disturbance_ticks_left - chunk, 0)
                self._disturbance[self._disturbance_ticks_left == 0] = 0.0
            self.tick += chunk
            blocks.append(rows)
            remaining -= chunk
        data = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        self._last_row = data[-1]
        t = np.arange(start, self.tick) * self.info.dt_s
        return SampleBlock(start, t, data, self.info.channel_names)

    def run_external(self, n_ticks: int, exchange: Exchange) -> SampleBlock:
        """``n_ticks`` ticks in mode ``external``, one exchange each (see ``twin.external``).

        Per tick: the queued commands are applied; the tick is run once on a copy (the rig's
        ``advance`` leaves its input alone; the random generator is rewound after it) for the
        sensor reading, which does not depend on this tick's command; ``exchange`` gets it and
        returns the reply; ``ExternalLoop.take`` makes it the command (or holds the previous);
        the tick is run for real with it. A lost controller raises ``controller_lost`` and
        switches to the rig's fallback mode from the next tick; the remaining ticks run there.
        """
        spec = self.rig.external
        assert spec is not None
        sensor_columns = [self.info.channel_index(name) for name in spec.sensors]
        blocks = []
        for _ in range(n_ticks):
            self._apply_pending()
            if self._failure:
                if blocks:
                    break
                raise RigFailure("rig", self._failure)
            if self._settings.mode != EXTERNAL_MODE:  # lost, or switched by a command
                blocks.append(self._run(1))
                continue
            if self.external is None:
                self.external = ExternalLoop(spec, self.info.dt_s, self.external_timing)
            loop = self.external
            rewind = self._rng.bit_generator.state
            _, rows = self.rig.advance(self._state, self._settings, self._disturbance, 1, self._rng, command=loop.command)
            self._rng.bit_generator.state = rewind
            sensors = rows[0, sensor_columns]
            command = loop.take(self.tick, exchange(self.tick, self.t_s, sensors))
            if loop.engaged:
                blocks.append(self._run(1, command))
            else:  # no controller yet: the rig's own holds the plant, the mode stays external
                block = self._run(1, settings=replace(self._settings, mode=spec.fallback_mode))
                block.data[:, self._mode_column] = self.info.mode_names.index(EXTERNAL_MODE)
                blocks.append(block)
            if loop.lost and not self._own_fault_bits & self._lost_bit:  # latched; the fallback from the next tick
                self._own_fault_bits |= self._lost_bit
                self.submit(SetMode(spec.fallback_mode))
        return SampleBlock.concatenate(blocks)

    def _fail(self, error: Exception) -> None:
        self._failure = f"internal error in rig {self.info.name!r} at tick {self.tick}: {type(error).__name__}: {error}"
        self.events.append(Event(self.tick, self.t_s, "fault", {"raised": ["internal"], "fault": self._failure}))

    def _record_flags(self, rows: np.ndarray, fault_before: int) -> None:
        """Events for the fault and alarm bits that changed within ``rows`` (at their tick)."""
        for column, previous, flags, kind in (
            (self._fault_column, fault_before, self.info.faults, "fault"),
            (self._alarm_column, self._alarm_bits, self.info.alarms, "alarm"),
        ):
            values = rows[:, column].astype(np.int64)
            if values[-1] == previous and np.all(values == previous):
                continue
            changes = np.flatnonzero(np.diff(values, prepend=previous))
            for offset in changes:
                now, was = int(values[offset]), int(values[offset - 1]) if offset else previous
                tick = self.tick + int(offset)
                data: dict[str, Any] = {"raised": RigInfo.flag_names(flags, now & ~was)}
                if kind == "alarm":
                    data["cleared"] = RigInfo.flag_names(flags, was & ~now)
                data["text"] = "; ".join(f.text for f in flags if f.name in data["raised"])
                self.events.append(Event(tick, tick * self.info.dt_s, kind, data))
        self._alarm_bits = int(rows[-1, self._alarm_column])
        for column, spec in self._level_columns:  # enumerated channels: an event per change
            values = rows[:, column]
            previous = self._levels[column]
            previous = values[0] if math.isnan(previous) else previous  # the first value is no change
            changes = np.flatnonzero(values != np.concatenate(([previous], values[:-1])))
            for offset in changes:
                was = values[offset - 1] if offset else previous
                tick = self.tick + int(offset)
                data = {"channel": spec.name, "value": _level(spec.levels, values[offset]), "from": _level(spec.levels, was)}
                self.events.append(Event(tick, tick * self.info.dt_s, "level", data))
            self._levels[column] = values[-1]

    def run_for(self, duration_s: float) -> SampleBlock:
        """Advance by ``duration_s`` seconds (rounded to whole ticks, at least one)."""
        return self.run(max(1, round(duration_s * self.info.tick_rate_hz)))


def _nobody(_tick: int, _t: float, _sensors: np.ndarray) -> None:
    """No external controller attached: nothing ever answers."""
    return None


def _level(levels: tuple[str, ...], value: float) -> str | None:
    """Name of an enumerated channel's value (None before the first sample)."""
    return levels[int(value)] if np.isfinite(value) and 0 <= value < len(levels) else None


def _changed(before: Settings, after: Settings, command: Command) -> dict[str, Any]:
    """Dotted settings that ``command`` changed beyond what it set itself (derived by the rig)."""
    if isinstance(command, Reset | Disturb):
        return {}
    old = replace(before, mode=after.mode).as_dict()  # a mode switch: the new mode's own settings
    new = after.as_dict()
    own = {f"{group}.{k}" for group, k in command_fields(command)}
    return {k: v for k, v in new.items() if old.get(k) != v and k not in own and k != "mode"}
