"""Timed command schedules: the file format shared by ``simulate --schedule`` and
``POST /experiments``.

JSON::

    {"rig": "balls", "seed": 0, "duration_s": 2.0,
     "settings": {"mode": "indirect", "params.sensor_noise": 0},
     "commands": [{"t": 0.5, "setpoint": {"z2": 0.0345}},
                  {"t": 1.0, "disturbance": {"force/pm": 0.005, "duration_s": 0.01}},
                  {"t": 1.5, "gains": {"k1": 80}}, {"t": 1.6, "inject": {"coil_open": true}},
                  {"t": 1.8, "reset": true}]}

``settings`` use the dotted vocabulary and apply before t = 0; each command applies at the
first tick at or after its ``t`` (s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from twin.commands import (
    Command,
    apply_command,
    apply_commands,
    command_from_dict,
    commands_from_settings,
    default_settings,
)
from twin.errors import TwinError, ValidationError
from twin.rigs import make_rig
from twin.simulator import Event, SampleBlock, Simulator
from twin.values import finite_number, whole_number

if TYPE_CHECKING:
    from twin.rig import Rig


@dataclass(frozen=True)
class Schedule:
    """A scripted run.

    Attributes:
        rig: rig registry name.
        duration_s: simulated length, s.
        seed: noise seed.
        settings: dotted settings applied before t = 0.
        commands: (time in s, command), sorted by time.
    """

    rig: str
    duration_s: float
    seed: int = 0
    settings: Mapping[str, Any] = field(default_factory=dict)
    commands: tuple[tuple[float, Command], ...] = ()

    @staticmethod
    def from_dict(data: Mapping[str, Any], *, max_duration_s: float = 3600.0, rig: Rig | None = None) -> Schedule:
        """Parse and validate a schedule against its rig; errors name the field
        (``commands[2].setpoint.z1``) and the schedule is refused as a whole. ``rig``: one of
        the schedule's rig already built (a sweep validates thousands against one), else a new one.

        Raises:
            ValidationError, ConflictError: see above.
        """
        if not isinstance(data, Mapping):
            raise ValidationError("schedule", "expected a JSON object")
        rig_name = data.get("rig", "balls")
        rig = rig if rig is not None and rig.info.name == rig_name else make_rig(rig_name)
        duration = finite_number("duration_s", data.get("duration_s"))
        if not 0 < duration <= max_duration_s:
            raise ValidationError("duration_s", f"must be in (0, {max_duration_s:g}] s, got {duration:g}")
        seed = whole_number(raw_seed := data.get("seed", 0))
        if seed is None or not 0 <= seed < 2**63:
            raise ValidationError("seed", f"must be an integer in [0, 2^63), got {str(raw_seed)[:40]}")
        settings = data.get("settings", {})  # null is not an object: refused, as the schema says
        if not isinstance(settings, Mapping):
            raise ValidationError("settings", "expected an object of dotted settings")
        state = default_settings(rig)
        steps = apply_commands(rig, state, commands_from_settings(settings))
        state = steps[-1] if steps else state
        raw = data.get("commands", [])
        if not isinstance(raw, list):
            raise ValidationError("commands", "expected a list")
        timed: list[tuple[float, Command]] = []
        for i, entry in enumerate(raw):
            where = f"commands[{i}]"
            if not isinstance(entry, Mapping):
                raise ValidationError(where, "expected an object with t and one command")
            t = finite_number(f"{where}.t", entry.get("t"))
            if not 0 <= t <= duration:
                raise ValidationError(f"{where}.t", f"must be a time in [0, {duration:g}] s, got {t:g}")
            try:
                timed.append((t, command_from_dict(entry)))
            except TwinError as error:
                raise type(error)(f"{where}.{error.field}", error.message) from None
        timed.sort(key=lambda item: item[0])
        for i, (_, command) in enumerate(timed):
            try:
                state = apply_command(rig, state, command)
            except TwinError as error:
                raise type(error)(f"commands[{i}].{error.field}", error.message) from None
        return Schedule(rig_name, duration, seed, dict(settings), tuple(timed))


def run_schedule(
    schedule: Schedule,
    *,
    progress: Callable[[float], None] | None = None,
    chunk_s: float = 1.0,
    sink: Callable[[SampleBlock], None] | None = None,
    exchange_for: Callable[[Simulator], Any] | None = None,
    rig: Rig | None = None,
) -> tuple[SampleBlock | None, list[Event], Simulator]:
    """Run ``schedule`` as fast as the CPU allows.

    Args:
        schedule: the run.
        progress: called with the fraction done (0..1) after each chunk.
        chunk_s: simulated seconds per ``Simulator.run`` call between progress reports.
        sink: if given, receives each chunk of samples as it is produced (e.g. a file writer)
            and nothing is kept in memory.
        exchange_for: given the simulator before it runs, returns the transport of an external
            controller (``twin.simulator.Exchange``) for the ticks in mode ``external``.
        rig: one of the schedule's rig already built, to run on (rigs are pure: runs that share
            one share only its caches of data derived from settings); default a new one.

    Returns:
        All samples (None with a ``sink``), all events, and the simulator at the end.
    """
    rig = rig if rig is not None and rig.info.name == schedule.rig else make_rig(schedule.rig)
    sim = Simulator(rig, seed=schedule.seed, settings=schedule.settings)
    exchange = exchange_for(sim) if exchange_for is not None else None
    rate = sim.info.tick_rate_hz
    total = max(1, round(schedule.duration_s * rate))
    chunk = max(1, round(chunk_s * rate))
    boundaries = [(min(total, math.ceil(t * rate - 1e-9)), command) for t, command in schedule.commands]
    blocks: list[SampleBlock] = []
    events: list[Event] = []
    next_command = 0
    while sim.tick < total:
        while next_command < len(boundaries) and boundaries[next_command][0] <= sim.tick:
            sim.submit(boundaries[next_command][1])
            next_command += 1
        stop = boundaries[next_command][0] if next_command < len(boundaries) else total
        stop = min(stop, sim.tick + chunk, total)
        block = sim.run(max(1, stop - sim.tick), exchange)
        if sink is not None:
            sink(block)
        else:
            blocks.append(block)
        events.extend(sim.pop_events())
        if progress:
            progress(sim.tick / total)
    return (SampleBlock.concatenate(blocks) if sink is None else None), events, sim
