"""Mode external on the live twin: its port to a controller elsewhere.

The port holds the transport (``server.live.external_io.ZenohIO``, attached once zenoh is up,
absent with ``--no-zenoh``), the twin-side timeout (``twin.external.ExternalTiming``) and the
share of a tick a real-time reply may take. The runtime asks it per tick; the service attaches
and detaches the transport.
"""

from __future__ import annotations

from typing import Any

from server.live.external_io import ZenohIO
from twin.external import EXTERNAL_MODE, REALTIME, ExternalTiming


class ExternalPort:
    """Args:
        timing: the twin-side timeout and fallback rules (``twin.external``).
        deadline_fraction: real time: the share of the tick period (wall time) a reply may take.
    """

    def __init__(self, timing: ExternalTiming | None = None, deadline_fraction: float = 0.8) -> None:
        self.timing = timing or ExternalTiming()
        self.deadline_fraction = deadline_fraction
        self.io: ZenohIO | None = None

    def attach(self, io: ZenohIO) -> None:
        """Controllers reach the twin through ``io`` from now on."""
        self.io = io

    def detach(self) -> None:
        """Close the transport (the service stops, or zenoh goes)."""
        io, self.io = self.io, None
        if io is not None:
            io.close()

    def paced(self, mode: str) -> bool:
        """Whether ticks in ``mode`` wait for their wall-clock time before the reading goes out."""
        return self.io is not None and self.io.timing == REALTIME and mode == EXTERNAL_MODE

    def deadline_s(self, dt_s: float, speed: float) -> float:
        """How long after the reading a reply may come, s of wall time."""
        return self.deadline_fraction * dt_s / speed

    def dropped(self) -> int:
        """Replies on ``io/actuators`` never read, in any mode (``ZenohIO.dropped``)."""
        io = self.io
        return io.dropped if io is not None else 0

    def status(self, loop_stats: dict[str, Any]) -> dict[str, Any]:
        """``GET /api/twin``'s ``external``: who controls the twin, the simulator's counts
        (``loop_stats``) and the transport's round trips."""
        io = self.io
        if io is None:
            return {"controller": "", "timing": "none", **loop_stats, "stale": 0, "dropped": 0}
        return {"controller": io.controller, "timing": io.timing, **loop_stats, **io.latency(), "stale": io.stale, "dropped": io.dropped}
