"""The twin as the plant of an external controller (mode ``external``): pure, no I/O, no clocks.

In mode ``external`` a rig's own controller is replaced by a remote one. Each controller tick k
the twin hands out the sensor reading its own controller would have used (same sampling, noise,
quantization, filters: the rig's ``ExternalSpec.sensors`` channels of that tick's sample) and
takes back the actuator command (``ExternalSpec.actuators``, in the rig's input units), which
goes through the rig's amplifier limits, computational delay and injected faults exactly as its
own controller's output would. The rig keeps running its own controller alongside, its output
unused (a shadow), so that the fallback after a lost controller takes over bumplessly.

How a reply is taken (``ExternalLoop.take``), per tick, deterministic:

- accepted: a reply for this tick, of the right length, finite, inside every actuator's range;
- refused (wrong tick, wrong length, not a number, out of range): counted by reason, never
  reaches the plant, and the tick counts as a miss;
- missed (no reply by the deadline, or refused): the previous command is held;
- lost: no accepted reply for ``timeout_s`` of simulated time (or the transport says so): the
  latched fault ``controller_lost``, and the rig's ``fallback_mode`` takes over.
- before its first accepted reply the controller is not engaged: the rig's own controller holds
  the plant (the readings go out all the same), and silence is neither a miss nor a loss. So a
  switch to ``external`` before the controller is up drops nothing.

The alarm ``controller_late`` is raised while more than ``miss_alarm_fraction`` of the last
``MISS_WINDOW`` ticks were missed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.catalog import FlagSpec, SettingSpec
from twin.errors import ConflictError

EXTERNAL_MODE = "external"
LOCKSTEP, REALTIME = "lockstep", "realtime"
"""The transport's timings: wait for every reply, or a deadline per tick (``server.live.external_io``)."""
CONTROLLER_LOST = FlagSpec("controller_lost", "the external controller stopped answering: the rig's own controller took over")
CONTROLLER_LATE = FlagSpec("controller_late", "the external controller misses its deadline on many ticks: its previous output is held")
MISS_WINDOW = 100
"""Ticks over which the miss rate of ``controller_late`` is taken."""
LOST = object()
"""What a transport hands ``ExternalLoop.take`` when it knows the controller is gone."""


@dataclass(frozen=True)
class ExternalSpec:
    """What a rig offers an external controller.

    Attributes:
        sensors: channels of the tick's sample that the rig's own controller reads, in order.
        actuators: the command, in the rig's input units, each with the range its amplifier
            accepts (a command outside it is refused, not clamped).
        fallback_mode: the rig's own mode that takes over when the controller is lost.
        description: what the sensors and actuators are, for the wire schema.
        timeout_s: the rig's default for ``ExternalTiming.timeout_s``: how long a held command
            may stand in for a silent controller before the fallback, s of simulated time. An
            open-loop unstable body (a levitated magnet) needs it short.
    """

    sensors: tuple[str, ...]
    actuators: tuple[SettingSpec, ...]
    fallback_mode: str
    description: str = ""
    timeout_s: float = 0.1

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actuators)

    def no_operating_point(self) -> ConflictError:
        """What analysing mode external answers: its controller is not the twin's to model."""
        return ConflictError("operating_point", "mode external: the controller is elsewhere (its model is not the twin's); "
                                                f"analyse {self.fallback_mode} for the plant and the fallback")

    def as_dict(self, units: dict[str, str]) -> dict[str, Any]:
        return {
            "sensors": [{"name": name, "unit": units.get(name, "")} for name in self.sensors],
            "actuators": [{"name": a.name, "unit": a.unit, "minimum": a.minimum, "maximum": a.maximum} for a in self.actuators],
            "fallback_mode": self.fallback_mode, "description": self.description, "timeout_s": self.timeout_s,
        }


@dataclass(frozen=True)
class ExternalTiming:
    """How long the twin waits (the transport's business) and when it gives up.

    Attributes:
        timeout_s: no accepted reply for this long (simulated s): controller lost; None: the
            rig's ``ExternalSpec.timeout_s``.
        miss_alarm_fraction: ``controller_late`` above this fraction of missed ticks.
    """

    timeout_s: float | None = None
    miss_alarm_fraction: float = 0.1


@dataclass
class ExternalLoop:
    """The counters and the held command of one external controller (see the module doc)."""

    spec: ExternalSpec
    dt_s: float
    timing: ExternalTiming = field(default_factory=ExternalTiming)
    accepted: int = 0
    missed: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    lost: bool = False
    last_refusal: str = ""

    def __post_init__(self) -> None:
        self.command = np.array([_rest(a) for a in self.spec.actuators], dtype=float)
        self._since_accepted_s = 0.0
        self._window: deque[bool] = deque(maxlen=MISS_WINDOW)
        self._lo = np.array([a.minimum for a in self.spec.actuators])
        self._hi = np.array([a.maximum for a in self.spec.actuators])

    @property
    def timeout_s(self) -> float:
        return self.spec.timeout_s if self.timing.timeout_s is None else self.timing.timeout_s

    @property
    def engaged(self) -> bool:
        """A reply has been accepted: the external controller drives the plant. Until then the
        rig's own controller (its fallback mode) holds it while the readings go out."""
        return self.accepted > 0

    @property
    def late(self) -> bool:
        """``controller_late``: too many of the last ticks missed (never once lost: the rig's own
        controller holds the plant then, and ``controller_lost`` says why)."""
        return not self.lost and bool(self._window) and sum(self._window) > self.timing.miss_alarm_fraction * MISS_WINDOW

    def take(self, tick: int, reply: Any) -> np.ndarray:
        """The command for ``tick`` given the transport's ``reply``: a mapping ``{"tick",
        "actuators"}``, None (nothing by the deadline) or ``LOST``. Returns the command applied
        (the previous one held unless accepted)."""
        if self.lost:
            return self.command
        if not self.engaged and (reply is None or reply is LOST):
            return self.command  # no controller yet: nothing is missed, nothing is lost
        problem = "" if reply is None or reply is LOST else self._check(tick, reply)
        if reply is not None and reply is not LOST and not problem:
            self.command = np.array(reply["actuators"], dtype=float)
            self.accepted += 1
            self._since_accepted_s = 0.0
            self._window.append(False)
            return self.command
        if problem:
            reason = problem.split(":", 1)[0]
            self.refused[reason] = self.refused.get(reason, 0) + 1
            self.last_refusal = problem
        self.missed += 1
        self._window.append(True)
        self._since_accepted_s += self.dt_s
        if reply is LOST or self._since_accepted_s >= self.timeout_s:
            self.lost = True
        return self.command

    def _check(self, tick: int, reply: Any) -> str:
        """'' if ``reply`` is acceptable for ``tick``, else "reason: detail"."""
        if not isinstance(reply, dict):
            return "format: a reply is an object {tick, actuators}"
        if reply.get("tick") != tick or isinstance(reply.get("tick"), bool):
            return f"tick: a reply for tick {reply.get('tick')!r}, expected {tick}"
        values = reply.get("actuators")
        if not isinstance(values, list | tuple) or len(values) != len(self.spec.actuators):
            return f"length: expected {len(self.spec.actuators)} actuators ({', '.join(self.spec.actuator_names)})"
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            return "value: every actuator command must be a finite number"
        array = np.array(values, dtype=float)
        outside = np.flatnonzero((array < self._lo) | (array > self._hi))
        if len(outside):
            a = self.spec.actuators[int(outside[0])]
            return f"range: {a.name} = {array[outside[0]]:g} {a.unit} is outside {a.minimum:g}..{a.maximum:g}"
        return ""

    def stats(self) -> dict[str, Any]:
        return {"engaged": self.engaged, "accepted": self.accepted, "missed": self.missed, "refused": dict(self.refused), "lost": self.lost,
                "late": self.late, "last_refusal": self.last_refusal}


def _rest(actuator: SettingSpec) -> float:
    """The command held before the first reply: the actuator's default (the rig's rest)."""
    return float(actuator.default)


__all__ = ["EXTERNAL_MODE", "LOCKSTEP", "REALTIME", "CONTROLLER_LATE", "CONTROLLER_LOST", "LOST", "ExternalLoop", "ExternalSpec", "ExternalTiming"]
