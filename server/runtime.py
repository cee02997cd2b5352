"""The live twin: one simulator stepped in real time, in frames, on its own thread.

Every command, from REST, the dashboard or anywhere else, goes through ``Runtime`` methods:
they take the runtime's lock, hand the command to the simulator's own validation (a refused
command raises ``TwinError`` and changes nothing) and wake the loop, so that the command takes
effect at the next tick boundary. Each frame the loop runs the ticks that are due on the wall
clock, stores them in a bounded ring buffer and hands them to the listeners (zenoh publisher,
dashboard) outside the lock. A frame that cannot keep up is counted as an overrun and its ticks
still run; beyond ``max_catch_up_s`` of lag the pacing is re-anchored and the slip reported.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from server.threads import name_os_thread
from twin import Command, ConflictError, Reset, RigInfo, SampleBlock, Simulator, ValidationError, make_rig
from twin.catalog import SettingSpec
from twin.commands import check_value

log = logging.getLogger(__name__)

SPEED = SettingSpec("speed", "1", 0.1, 100.0, 1.0, "simulated seconds per wall-clock second")
STEP_TICKS = SettingSpec("ticks", "1", 1, 100_000, 1, "ticks to advance while paused")


@dataclass(frozen=True)
class Batch:
    """One frame's samples as handed to listeners.

    Attributes:
        twin_id: the twin's name (zenoh key segment).
        rig: rig name.
        run_id: random id of this runtime's life; a new id means the twin restarted.
        seq: runtime-wide number of the first sample (no gaps across rig switches and resets).
        block: the samples (``block.seq`` is the simulator's own tick number).
        units: channel -> SI unit.
        wall_t0: Unix time at which the first sample was due in real time, s.
        speed: simulated s per wall-clock s while these samples were paced; 0 when they were
            not paced (stepped while paused): then every sample carries ``wall_t0``.
    """

    twin_id: str
    rig: str
    run_id: str
    seq: int
    block: SampleBlock
    units: dict[str, str]
    wall_t0: float
    speed: float = 1.0


class Listener(Protocol):
    """Receives every batch and every event, in seq order, on the thread that computed them:
    must return quickly and must not call back into the runtime."""

    def on_samples(self, batch: Batch) -> None: ...

    def on_event(self, event: dict[str, Any]) -> None: ...


MAX_BATCH_SAMPLES = 1000
"""Largest batch handed to listeners: a long step or a catch-up frame is cut into pieces of
at most this many samples, so that no zenoh message grows beyond ~200 kB."""


def _split(batch: Batch, size: int) -> list[Batch]:
    n = len(batch.block)
    if n <= size:
        return [batch]
    t = batch.block.t_s
    return [
        replace(
            batch,
            seq=batch.seq + start,
            block=SampleBlock(batch.block.seq + start, batch.block.t_s[start:start + size], batch.block.data[start:start + size], batch.block.channels),
            wall_t0=batch.wall_t0 + ((t[start] - t[0]) / batch.speed if batch.speed else 0.0),
        )
        for start in range(0, n, size)
    ]


def _pending_params(settings: Any) -> dict[str, float]:
    """Params set since the last reset (they take effect at the next one), dotted names."""
    return {f"params.{k}": v for k, v in settings.params.items() if settings.active_params.get(k) != v}


class SampleRing:
    """Bounded store of the most recent samples (fixed memory: capacity x channels floats)."""

    def __init__(self, capacity: int, channels: tuple[str, ...]) -> None:
        self.channels = channels
        self.capacity = capacity
        self._seq = np.zeros(capacity, dtype=np.int64)
        self._t = np.zeros(capacity)
        self._data = np.zeros((capacity, len(channels)))
        self._count = 0  # total samples ever appended

    def append(self, seq0: int, block: SampleBlock) -> None:
        n = len(block)
        if n >= self.capacity:
            block = SampleBlock(block.seq + n - self.capacity, block.t_s[-self.capacity:], block.data[-self.capacity:], block.channels)
            seq0 += n - self.capacity
            n = self.capacity
        index = (self._count + np.arange(n)) % self.capacity
        self._seq[index] = seq0 + np.arange(n)
        self._t[index] = block.t_s
        self._data[index] = block.data
        self._count += n

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    def latest(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last ``n`` samples (fewer if fewer are held): (seq, t in s, data)."""
        n = min(n, len(self))
        index = (self._count - n + np.arange(n)) % self.capacity
        return self._seq[index], self._t[index], self._data[index]


class Runtime:
    """The live twin and its real-time loop.

    Args:
        rig: initial rig name.
        twin_id: name of this twin (zenoh keys ``maglev/<twin_id>/...``).
        seed: noise seed of each new simulator.
        frame_s: pacing frame, s (DESIGN.md: 20 ms).
        speed: initial speed factor.
        buffer_s: seconds of samples kept in the ring buffer.
        max_catch_up_s: lag beyond which pacing is re-anchored instead of caught up, s.
    """

    def __init__(
        self,
        rig: str = "balls",
        *,
        twin_id: str = "twin",
        seed: int = 0,
        frame_s: float = 0.02,
        speed: float = 1.0,
        buffer_s: float = 60.0,
        max_catch_up_s: float = 1.0,
    ) -> None:
        self.twin_id = twin_id
        self.seed = seed
        self.frame_s = frame_s
        self.buffer_s = buffer_s
        self.max_catch_up_s = max_catch_up_s
        self.run_id = secrets.token_hex(4)
        self._lock = threading.RLock()
        # Batches computed in order (loop thread, step from a REST thread) reach the listeners
        # in that order: each takes a ticket under _lock and publishes when its turn comes,
        # waiting outside _lock so that commands and reads never wait for a listener.
        self._turn = threading.Condition()
        self._next_ticket = 0
        self._serving = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Listener] = []
        self._speed = check_value("speed", speed, SPEED)
        self._running = True
        self._seq = 0  # runtime-wide sample counter
        self._pending_events: list[dict[str, Any]] = []
        self._install(Simulator(make_rig(rig), seed=seed))
        # metrics
        self._frames: deque[tuple[float, float]] = deque(maxlen=200)  # (wall perf time, sim time total)
        self._sim_total_s = 0.0
        self._lags: deque[float] = deque(maxlen=5000)
        self._cpu: deque[float] = deque(maxlen=500)
        self.overruns = 0
        self.slips = 0
        self.frames = 0

    # ------------------------------------------------------------------------------ lifecycle
    def _install(self, sim: Simulator) -> None:
        self._sim = sim
        self._ring = SampleRing(max(1, int(self.buffer_s * sim.info.tick_rate_hz)), sim.info.channel_names)
        self._anchor(time.perf_counter())

    def _anchor(self, now: float) -> None:
        self._anchor_wall = now
        self._anchor_tick = self._sim.tick

    def _position(self, now: float) -> float:
        """Where simulated time should be at wall time ``now`` (perf_counter), in ticks."""
        return self._anchor_tick + (now - self._anchor_wall) * self._speed * self._sim.info.tick_rate_hz

    def _due(self, tick: float) -> float:
        """Wall time (perf_counter) at which ``tick`` falls due."""
        return self._anchor_wall + (tick - self._anchor_tick) / (self._sim.info.tick_rate_hz * self._speed)

    def start(self) -> None:
        """Start the real-time loop on its own thread."""
        if self._thread is not None:
            return
        with self._lock:
            self._anchor(time.perf_counter())
        self._thread = threading.Thread(target=self._loop, name=f"maglev-runtime-{self.twin_id}", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the loop and wait for its thread."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def add_listener(self, listener: Listener) -> None:
        with self._lock:
            self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    # ------------------------------------------------------------------------------- commands
    def submit(self, command: Command) -> dict[str, Any]:
        """Validate and queue one command for the next tick boundary.

        Returns:
            ``{"tick": tick at which it applies, "t": its sim time in s, "settings": ...}``.

        Raises:
            TwinError: refused by the twin's validation; nothing changed.
        """
        with self._lock:
            self._sim.submit(command)
            receipt = self._receipt()
        self._wake.set()
        return receipt

    def submit_settings(self, settings: dict[str, Any]) -> dict[str, Any]:
        """Validate and queue dotted settings, all or nothing (see ``Simulator.submit_settings``)."""
        with self._lock:
            self._sim.submit_settings(settings)
            receipt = self._receipt()
        self._wake.set()
        return receipt

    def reset(self) -> dict[str, Any]:
        return self.submit(Reset())

    def _receipt(self) -> dict[str, Any]:
        pending = self._sim.pending_settings
        return {"tick": self._sim.tick, "t": self._sim.t_s, "settings": pending.as_dict(), "pending_params": _pending_params(pending)}

    def set_run(self, running: bool | None = None, speed: float | None = None) -> dict[str, Any]:
        """Pause/resume and/or change the speed factor.

        Raises:
            ValidationError: speed not a number in [0.1, 100], running not a bool.
        """
        if running is not None and not isinstance(running, bool):
            raise ValidationError("running", f"must be true or false, got {running!r}")
        new_speed = check_value("speed", speed, SPEED) if speed is not None else None
        with self._lock:
            now = time.perf_counter()
            changes: dict[str, Any] = {}
            if new_speed is not None and new_speed != self._speed:
                changes["speed"] = new_speed
            if running is not None and running != self._running:
                changes["running"] = running
            if changes:  # a request that changes nothing must not disturb the pacing
                if self._running:
                    # Rebase at the current (fractional) position: ticks already due stay due.
                    self._anchor_tick = self._position(now)
                    self._anchor_wall = now
                self._speed = changes.get("speed", self._speed)
                if changes.get("running") is True:
                    self._anchor(now)
                self._running = changes.get("running", self._running)
                self._queue_event("run", changes)
        self._wake.set()
        return {"running": self._running, "speed": self._speed}

    def step(self, ticks: int = 1) -> dict[str, Any]:
        """Advance ``ticks`` ticks now; only while paused.

        Raises:
            ValidationError: ticks not an integer in [1, 100000].
            ConflictError: the twin is running.
        """
        if isinstance(ticks, bool) or not isinstance(ticks, int):
            raise ValidationError("ticks", f"must be an integer, got {ticks!r}")
        check_value("ticks", ticks, STEP_TICKS)
        with self._lock:
            if self._running:
                raise ConflictError("running", "the twin is running; pause it (PUT /api/twin/run) before stepping")
            batch, events = self._advance(ticks, time.perf_counter())
            self._anchor(time.perf_counter())
            reply = {"tick": self._sim.tick, "t": self._sim.t_s}
            ticket = self._take_ticket()
        self._publish(ticket, batch, events)
        return reply

    def switch_rig(self, name: str) -> dict[str, Any]:
        """Replace the live twin by a new one of rig ``name``, from its initial state.

        Raises:
            ValidationError: unknown rig.
        """
        sim = Simulator(make_rig(name), seed=self.seed)  # built outside the lock: may compile
        with self._lock:
            old = self._sim.info.name
            self._install(sim)
            self._queue_event("rig", {"from": old, "to": name})
        self._wake.set()
        return {"rig": name}

    def _queue_event(self, kind: str, data: dict[str, Any]) -> None:
        self._pending_events.append(self._event_dict(kind, self._sim.tick, self._sim.t_s, data))

    def _event_dict(self, kind: str, tick: int, t: float, data: dict[str, Any]) -> dict[str, Any]:
        return {
            "twin": self.twin_id, "rig": self._sim.info.name, "run": self.run_id, "kind": kind,
            "tick": tick, "t": t, "seq": self._seq + (tick - self._sim.tick), "data": data, "wall_time": time.time(),
        }

    # ---------------------------------------------------------------------------------- reads
    @property
    def info(self) -> RigInfo:
        return self._sim.info

    @property
    def running(self) -> bool:
        return self._running

    @property
    def speed(self) -> float:
        return self._speed

    def simulator_settings(self) -> dict[str, Any]:
        with self._lock:
            return self._sim.settings.as_dict()

    def latest(self) -> dict[str, Any]:
        """The latest sample with its context: ``{twin, rig, run, seq, t, channels, units,
        settings, fault}``; before the first tick, ``seq`` is -1 and channels are empty."""
        with self._lock:
            seq, t, data = self._ring.latest(1)
            sim = self._sim
            channels = dict(zip(sim.info.channel_names, data[0].tolist())) if len(seq) else {}
            return {
                "twin": self.twin_id, "rig": sim.info.name, "run": self.run_id,
                "seq": int(seq[0]) if len(seq) else -1, "t": float(t[0]) if len(seq) else 0.0,
                "channels": channels, "units": sim.info.units,
                "settings": sim.settings.as_dict(), "pending_params": _pending_params(sim.pending_settings), "fault": sim.fault,
            }

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
        """Samples of the last ``seconds`` of simulated time: (seq, t in s, data, channels)."""
        with self._lock:
            n = int(seconds * self._sim.info.tick_rate_hz)
            seq, t, data = self._ring.latest(max(n, 1))
            return seq, t, data, self._ring.channels

    def status(self) -> dict[str, Any]:
        """Sim time, run state and the loop's health (real-time factor, lag, overruns, CPU)."""
        with self._lock:
            frames = list(self._frames)
            lag_p50, lag_p99 = np.percentile(np.array(self._lags) if self._lags else np.zeros(1), [50, 99])
            cpu = np.array(self._cpu) if self._cpu else np.zeros(1)
            rtf = 0.0
            if len(frames) >= 2 and frames[-1][0] > frames[0][0]:
                rtf = (frames[-1][1] - frames[0][1]) / (frames[-1][0] - frames[0][0])
            sim = self._sim
            return {
                "twin_id": self.twin_id, "run": self.run_id, "rig": sim.info.name, "mode": sim.settings.mode,
                "sim_time_s": sim.t_s, "tick": sim.tick, "seq": self._seq, "running": self._running,
                "speed": self._speed, "realtime_factor": rtf, "fault": sim.fault,
                "frame_s": self.frame_s, "frames": self.frames, "overruns": self.overruns, "slips": self.slips,
                "lag_p50_s": float(lag_p50), "lag_p99_s": float(lag_p99),
                "cpu_per_frame_s": float(np.mean(cpu)), "alive": self.alive,
            }

    # ----------------------------------------------------------------------------------- loop
    def _advance(self, n: int, now: float) -> tuple[Batch | None, list[dict[str, Any]]]:
        """Run n ticks under the lock; return the batch and the events to publish."""
        sim = self._sim
        first_tick = sim.tick
        block = sim.run(n)
        seq0 = self._seq
        self._ring.append(seq0, block)
        self._seq += n
        events = self._pending_events
        self._pending_events = []
        for event in sim.pop_events():
            events.append(self._event_dict(event.kind, event.tick, event.t_s, event.data))
        wall_t0 = time.time() - (now - self._due(first_tick)) if self._running else time.time()
        speed = self._speed if self._running else 0.0
        return Batch(self.twin_id, sim.info.name, self.run_id, seq0, block, sim.info.units, wall_t0, speed), events

    def _take_ticket(self) -> int:
        """Call under ``_lock``: the publishing turn of what was just computed."""
        ticket = self._next_ticket
        self._next_ticket += 1
        return ticket

    def _publish(self, ticket: int, batch: Batch | None, events: list[dict[str, Any]]) -> None:
        """Hand a batch and events to the listeners, in ticket (= seq) order."""
        with self._turn:
            self._turn.wait_for(lambda: self._serving == ticket)
        try:
            listeners = list(self._listeners)
            parts = _split(batch, MAX_BATCH_SAMPLES) if batch is not None else []
            for listener in listeners:
                try:
                    for event in events:
                        listener.on_event(event)
                    for part in parts:
                        listener.on_samples(part)
                except Exception:  # a broken listener must never stop the twin
                    log.exception("listener %r failed", listener)
        finally:
            with self._turn:
                self._serving += 1
                self._turn.notify_all()

    def _loop(self) -> None:
        name_os_thread()
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            self._wake.wait(max(0.0, next_frame - time.perf_counter()))
            self._wake.clear()
            if self._stop.is_set():
                break
            self._frame()
            now = time.perf_counter()
            if now >= next_frame:
                next_frame += self.frame_s
                if now - next_frame > self.frame_s:  # more than a frame late: count, re-phase
                    self.overruns += 1
                    next_frame = now + self.frame_s

    def _frame(self) -> None:
        cpu0 = time.thread_time()
        batch: Batch | None = None
        with self._lock:
            now = time.perf_counter()
            events: list[dict[str, Any]] = []
            rate = self._sim.info.tick_rate_hz
            if self._running:
                target = math.floor(self._position(now) + 1e-9)
                due = target - self._sim.tick
                limit = max(1, int(self.max_catch_up_s * self._speed * rate))
                if due > limit:  # hopelessly behind: run what we can, re-anchor, report
                    self.slips += 1
                    due = limit
                    self._anchor_wall = now
                    self._anchor_tick = self._sim.tick + due
                if due > 0:
                    batch, events = self._advance(due, now)
                    self._sim_total_s += due / rate
                    self._lags.append(max(0.0, time.perf_counter() - self._due(self._sim.tick - 1)))
            if self._pending_events and batch is None:
                events, self._pending_events = self._pending_events, []
            self.frames += 1
            self._frames.append((now, self._sim_total_s))
            ticket = self._take_ticket()
        self._publish(ticket, batch, events)
        work = time.thread_time() - cpu0
        self._cpu.append(work)
