"""The fixed-step, multi-rate simulator shared by every rig.

The controller ticks at the rig's rate; the rig integrates its plant between ticks. Commands
are validated when submitted (a refused command raises and changes nothing), queued, and applied
at the next tick boundary, where they are recorded as events with that tick's time. One sample
of every channel is produced per tick. All randomness comes from one seeded generator, so the
same seed and the same command schedule give bit-identical traces, however a run is cut up.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.commands import (
    Command,
    Disturb,
    Reset,
    SetMode,
    Settings,
    apply_command,
    command_to_dict,
    commands_from_settings,
    default_settings,
)
from twin.rig import Rig


@dataclass(frozen=True)
class Event:
    """Something that happened at a tick boundary: an applied command, a fault.

    Attributes:
        tick: tick index at which it took effect.
        t_s: simulated time at which it took effect, s.
        kind: ``setpoint``, ``mode``, ``gains``, ``params``, ``disturbance``, ``reset``, ``fault``.
        data: details (the command's values, the fault's text).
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
        configured = default_settings(self.info)
        for command in commands_from_settings(settings or {}):
            configured = apply_command(self.info, configured, command)
        configured = apply_command(self.info, configured, Reset())
        self._settings = configured
        self._next_settings = configured
        self._pending: list[Command] = []
        self._state = rig.initial_state(configured)
        self._disturbance = np.zeros(len(self.info.disturbances))
        self._disturbance_ticks_left = 0
        self.tick = 0
        self.events: list[Event] = []
        self._last_row: np.ndarray | None = None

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

    @property
    def fault(self) -> str:
        """Current fault, '' if none."""
        return self._fault_text(self.rig.fault_code(self._state))

    def _fault_text(self, code: int) -> str:
        return self.rig.fault_names.get(code, f"fault {code}") if code else ""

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
        self._next_settings = apply_command(self.info, self._next_settings, command)
        self._pending.append(command)

    def submit_settings(self, settings: Mapping[str, Any]) -> None:
        """Validate and queue dotted settings as one unit: all or nothing."""
        commands = commands_from_settings(settings)
        trial = self._next_settings
        for command in commands:
            trial = apply_command(self.info, trial, command)
        self._next_settings = trial
        self._pending.extend(commands)

    def _apply_pending(self) -> None:
        for command in self._pending:
            if isinstance(command, SetMode) and command.mode == self._settings.mode:
                continue  # already in that mode: nothing to apply, nothing to record
            self._settings = apply_command(self.info, self._settings, command)
            if isinstance(command, Reset):
                self._state = self.rig.initial_state(self._settings)
                self._disturbance[:] = 0.0
                self._disturbance_ticks_left = 0
            elif isinstance(command, SetMode):
                self._state = self.rig.on_mode_change(self._state, self._settings)
            elif isinstance(command, Disturb):
                names = [d.name for d in self.info.disturbances]
                self._disturbance[:] = 0.0
                for name, value in command.values.items():
                    self._disturbance[names.index(name)] = float(value)
                self._disturbance_ticks_left = max(1, round(command.duration_s * self.info.tick_rate_hz))
            kind, data = next(iter(command_to_dict(command).items()))
            self.events.append(Event(self.tick, self.t_s, kind, data if isinstance(data, dict) else {"value": data}))
        self._pending.clear()
        self._next_settings = self._settings

    # -------------------------------------------------------------------------------- running
    def run(self, n_ticks: int) -> SampleBlock:
        """Apply queued commands, then advance ``n_ticks`` ticks and return their samples."""
        if n_ticks < 1:
            raise ValueError("n_ticks must be >= 1")
        self._apply_pending()
        blocks: list[np.ndarray] = []
        start = self.tick
        remaining = n_ticks
        while remaining:
            chunk = remaining
            if self._disturbance_ticks_left:
                chunk = min(chunk, self._disturbance_ticks_left)
            fault_before = self.rig.fault_code(self._state)
            self._state, rows = self.rig.advance(self._state, self._settings, self._disturbance, chunk, self._rng)
            fault_after = self.rig.fault_code(self._state)
            if fault_after != fault_before:
                self._record_fault(rows, fault_after)
            if self._disturbance_ticks_left:
                self._disturbance_ticks_left -= chunk
                if not self._disturbance_ticks_left:
                    self._disturbance[:] = 0.0
            self.tick += chunk
            blocks.append(rows)
            remaining -= chunk
        data = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        self._last_row = data[-1]
        t = np.arange(start, self.tick) * self.info.dt_s
        return SampleBlock(start, t, data, self.info.channel_names)

    def _record_fault(self, rows: np.ndarray, code: int) -> None:
        column = rows[:, self.info.channel_index("fault")]
        changed = np.flatnonzero(column == code)
        offset = int(changed[0]) if len(changed) else len(rows)
        tick = self.tick + offset
        self.events.append(
            Event(tick, tick * self.info.dt_s, "fault", {"code": code, "fault": self._fault_text(code)})
        )

    def run_for(self, duration_s: float) -> SampleBlock:
        """Advance by ``duration_s`` seconds (rounded to whole ticks, at least one)."""
        return self.run(max(1, round(duration_s * self.info.tick_rate_hz)))
