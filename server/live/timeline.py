"""The live twin's past and the timelines a rewind left behind.

``Timeline`` holds the current rig's ``twin.history.History`` (checkpoints and journal, within
``HistoryLimits``) and, after each rewind, the timeline that went on from the branch point as a
*branch*: kept, not thrown away, replayable sample for sample (``server.tools.branches.replay_left``). At most
``max_branches`` are kept, the oldest dropped first. Called under the runtime's lock.
"""

from __future__ import annotations

import contextlib
import secrets
import time
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from twin import ConflictError, Simulator, ValidationError
from twin.errors import RigFailure
from twin.history import History, HistoryLimits
from twin.rig import Rig
from twin.values import finite_number

FAR_TICKS = 1e15
"""More ticks than any window holds (30,000 years at 1 kHz): a time beyond is refused as outside it."""
MAX_BRANCHES = 8
"""Timelines left by rewinds that are kept (each its checkpoints and journal: kB to a few MB)."""


@contextlib.contextmanager
def rig_failure_as_conflict(field: str) -> Iterator[None]:
    """A rig failure met while rebuilding the past: a 409 naming ``field``, not a 500."""
    try:
        yield
    except RigFailure as error:
        raise ConflictError(field, f"the rig failed before that point ({error.message}); pick an earlier time") from None


@dataclass
class LeftBranch:
    """The timeline a rewind left: from the branch point to where the twin had got."""

    id: str
    rig: str
    run: str
    from_tick: int
    to_tick: int
    dt_s: float
    history: History
    created_at: float = field(default_factory=time.time)

    def summary(self) -> dict[str, Any]:
        return {"id": self.id, "kind": "rewound", "rig": self.rig, "run": self.run, "from_tick": self.from_tick, "to_tick": self.to_tick,
                "from_t_s": self.from_tick * self.dt_s, "to_t_s": self.to_tick * self.dt_s, "created_at": self.created_at,
                "status": "done"}


class Timeline:
    """History of the live simulator and the branches rewinds left (see the module)."""

    def __init__(self, limits: HistoryLimits | None = None, max_branches: int = MAX_BRANCHES) -> None:
        self.limits = limits or HistoryLimits()
        self.max_branches = max_branches
        self.history: History | None = None
        self.branches: OrderedDict[str, LeftBranch] = OrderedDict()

    def start(self, rig: Rig) -> None:
        """A new simulator of ``rig`` (start, rig switch): its history starts empty."""
        self.history = History(rig, self.limits)

    def target(self, sim: Simulator, t_s: Any = None, seconds_back: Any = None, field_prefix: str = "") -> tuple[int, str]:
        """The tick a rewind (or branch) asks for, and the field that named it.

        Raises:
            ValidationError: neither or both given, not a finite number, a negative ``seconds_back``.
        """
        given = [(name, value) for name, value in ((f"{field_prefix}t_s", t_s), (f"{field_prefix}seconds_back", seconds_back)) if value is not None]
        if len(given) != 1:
            raise ValidationError(f"{field_prefix}t_s", "give exactly one of t_s (simulated time, s) or seconds_back (s)")
        name, value = given[0]
        value = finite_number(name, value)
        if value < 0:
            raise ValidationError(name, f"must be >= 0 s, got {value!r}")
        ticks = round(min(value * sim.info.tick_rate_hz, FAR_TICKS))  # 1e308 s: far outside the window, not an overflow
        return (sim.tick - ticks if name.endswith("seconds_back") else ticks), name

    def rebuild(self, tick: int, field: str) -> Simulator:
        """The live twin as it was at ``tick``.

        Raises:
            ConflictError: outside the window, across mode external, or through a rig failure.
        """
        assert self.history is not None
        return self.rebuild_from(self.history, tick, field)

    @staticmethod
    def rebuild_from(history: History, tick: int, field: str) -> Simulator:
        """``history.rebuild``, a rig failure on the way answered as a conflict naming ``field``."""
        with rig_failure_as_conflict(field):
            return history.rebuild(tick, field)

    def rewind(self, sim: Simulator, tick: int, field: str, run: str) -> tuple[Simulator, LeftBranch]:
        """Rebuild the twin at ``tick`` and keep what came after as a branch; returns both."""
        assert self.history is not None
        rebuilt = self.rebuild(tick, field)
        left = LeftBranch(f"b-{secrets.token_hex(4)}", sim.info.name, run, tick, sim.tick, sim.info.dt_s, self.history.cut(tick))
        self.branches[left.id] = left
        while len(self.branches) > self.max_branches:
            self.branches.popitem(last=False)
        return rebuilt, left

    def describe(self) -> dict[str, Any]:
        assert self.history is not None
        return {**self.history.describe(), "branches": [b.summary() for b in self.branches.values()]}
