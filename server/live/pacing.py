"""Wall-clock pacing of the live twin and the health of its loop.

``Pacer`` says where simulated time should be at a wall time: an anchor (wall time, tick) and a
speed factor, re-anchored on resume, on a speed change and after a slip. ``LoopHealth`` keeps
what ``GET /api/twin`` reports of the loop: real-time factor, lag, CPU per frame, overruns,
slips, and the cost per tick that sizes each frame's budget.
"""

from __future__ import annotations

from collections import deque

import numpy as np

COST_EWMA = 0.2
"""Weight of the newest measurement in the cost-per-tick estimate behind the frame budget."""


class Pacer:
    """Simulated time against the wall clock (``time.perf_counter``), in ticks.

    Args:
        tick_rate_hz: the rig's tick rate, Hz.
        speed: simulated s per wall-clock s.
    """

    def __init__(self, tick_rate_hz: float, speed: float) -> None:
        self.tick_rate_hz = tick_rate_hz
        self.speed = speed
        self.anchor_wall = 0.0
        self.anchor_tick = 0.0

    def anchor(self, now: float, tick: float) -> None:
        """Tick ``tick`` falls due at wall time ``now``."""
        self.anchor_wall, self.anchor_tick = now, tick

    def position(self, now: float) -> float:
        """Where simulated time should be at wall time ``now``, in (fractional) ticks."""
        return self.anchor_tick + (now - self.anchor_wall) * self.speed * self.tick_rate_hz

    def due(self, tick: float) -> float:
        """Wall time at which ``tick`` falls due."""
        return self.anchor_wall + (tick - self.anchor_tick) / (self.tick_rate_hz * self.speed)

    def rebase(self, now: float) -> None:
        """Re-anchor at the current fractional position (before a speed change): ticks already
        due stay due."""
        self.anchor(now, self.position(now))


class LoopHealth:
    """The loop's measurements: per frame (wall time, simulated time), lags, CPU per frame, and
    the cost per tick (CPU s, an EWMA) that plans each frame's budget."""

    def __init__(self) -> None:
        self.frames_seen: deque[tuple[float, float]] = deque(maxlen=200)  # (wall perf time, sim time total)
        self.sim_total_s = 0.0
        self.lags: deque[float] = deque(maxlen=5000)
        self.cpu: deque[float] = deque(maxlen=500)
        self.overruns = 0
        self.slips = 0
        self.frames = 0
        self.cost_per_tick: float | None = None

    def forget_cost(self) -> None:
        """A new rig: its cost per tick is measured afresh."""
        self.cost_per_tick = None

    def add_cost(self, cost_s: float) -> None:
        """One run's CPU s per tick."""
        old = self.cost_per_tick
        self.cost_per_tick = cost_s if old is None else old + COST_EWMA * (cost_s - old)

    def chunk_ticks(self, budget_s: float, most: int) -> int:
        """Ticks that fit in ``budget_s`` of CPU at the estimated cost per tick, at most ``most``."""
        cost = self.cost_per_tick
        return most if not cost else max(1, min(most, int(budget_s / cost)))

    def frame(self, now: float) -> None:
        """A frame began at ``now``, with ``sim_total_s`` simulated so far."""
        self.frames += 1
        self.frames_seen.append((now, self.sim_total_s))

    def report(self) -> dict[str, float | int]:
        """The ``GET /api/twin`` fields of the loop."""
        frames = list(self.frames_seen)
        lag_p50, lag_p99 = np.percentile(np.array(self.lags) if self.lags else np.zeros(1), [50, 99])
        rtf = 0.0
        if len(frames) >= 2 and frames[-1][0] > frames[0][0]:
            rtf = (frames[-1][1] - frames[0][1]) / (frames[-1][0] - frames[0][0])
        return {
            "realtime_factor": rtf, "frames": self.frames, "overruns": self.overruns, "slips": self.slips,
            "lag_p50_s": float(lag_p50), "lag_p99_s": float(lag_p99),
            "cpu_per_frame_s": float(np.mean(np.array(self.cpu) if self.cpu else np.zeros(1))),
            "cost_per_tick_s": self.cost_per_tick or 0.0,
        }
