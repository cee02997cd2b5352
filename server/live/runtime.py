"""The live twin: one simulator stepped in real time, in frames, on its own thread.

Every command, from REST, the dashboard or anywhere else, goes through ``Runtime`` methods:
they take the runtime's lock, hand the command to the simulator's own validation (a refused
command raises ``TwinError`` and changes nothing) and wake the loop, so that the command takes
effect at the next tick boundary. Each frame the loop runs the ticks that are due on the wall
clock, stores them in a bounded ring buffer and hands them to the listeners (zenoh publisher,
dashboard) outside the lock. A frame computes for at most its budget (a share of the frame,
estimated from the cost per tick so far): a rig too heavy for the speed falls behind, is counted
as an overrun, and beyond ``max_catch_up_s`` of lag the pacing is re-anchored and the slip
reported; REST and the listeners keep their share of the machine.

A rig that raises (``RigFailure`` from the simulator, or anything else as a last line of
defence) never kills the loop: the twin pauses, a ``fault`` event goes to the listeners, reads
and commands keep answering, and a reset recovers (resuming the twin if the fault paused it).
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from server.live.design import DesignWatch
from server.live.external_io import spec_of
from server.live.external_port import ExternalPort
from server.live.faults import FailureLatch, is_internal, warm_up
from server.live.locks import YieldableLock
from server.live.pacing import LoopHealth, Pacer
from server.live.publishing import Listener, OrderedPublisher
from server.live.timeline import FAR_TICKS, LeftBranch, Timeline, rig_failure_as_conflict
from server.wire.messages import Batch, batch_rows, event_message
from server.wire.ring import SampleRing
from server.wire.threads import name_os_thread
from twin import (
    Command,
    ConflictError,
    Event,
    Reset,
    RigInfo,
    SampleBlock,
    SetGains,
    SetMode,
    SetParams,
    Simulator,
    TwinError,
    ValidationError,
    make_rig,
)
from twin.catalog import SettingSpec
from twin.external import EXTERNAL_MODE, LOST, REALTIME
from twin.history import HistoryLimits
from twin.values import check_value, finite_number, whole_number

log = logging.getLogger(__name__)

SPEED = SettingSpec("speed", "1", 0.1, 100.0, 1.0, "simulated seconds per wall-clock second")
"""The speed factor; its maximum is the current rig's ``max_speed`` (see ``speed_spec``)."""
STEP_TICKS = SettingSpec("ticks", "1", 1, 100_000, 1, "ticks to advance while paused")
MAX_HISTORY_SAMPLES_S = 60.0
"""Longest span ``history_samples`` rebuilds at once, simulated s (the dashboard's longest window;
the Angstrom replays a minute in about 0.6 s)."""
STEP_CHUNK_TICKS = 1000
"""A step runs in chunks of at most this many ticks (and ``step_chunk_s`` of CPU), releasing the
runtime lock between them: a 100000-tick step of a heavy rig must not block REST for seconds."""


def speed_spec(info: RigInfo) -> SettingSpec:
    """The speed range of a rig: 0.1 up to its ``max_speed`` (100 where it declares none)."""
    return replace(SPEED, maximum=float(getattr(info, "max_speed", SPEED.maximum)))


def _pending_params(settings: Any) -> dict[str, float]:
    """Params set since the last reset (they take effect at the next one), dotted names."""
    return {f"params.{k}": v for k, v in settings.params.items() if settings.active_params.get(k) != v}


class Runtime:
    """The live twin and its real-time loop.

    Args:
        rig: initial rig name.
        twin_id: name of this twin (zenoh keys ``maglev/<twin_id>/...``).
        seed: noise seed of each new simulator.
        frame_s: pacing frame, s (20 ms: 50 publications a second).
        speed: initial speed factor (up to the rig's ``max_speed``).
        buffer_s: seconds of samples kept in the ring buffer.
        max_catch_up_s: lag beyond which pacing is re-anchored instead of caught up, s.
        frame_budget_s: most computing time of one frame, s (default half a frame): the rest
            of the frame is for REST, the listeners and the dashboard.
        step_chunk_s: most computing time a step holds the lock for, s.
        external: mode external's port to a controller (its transport attached later, once
            zenoh is up); default: a port with the default timeout and no transport.
        history: how much of its past the twin keeps for rewinds and branches (``twin.history``).
        settings: dotted settings of ``rig`` at start, and at every switch back to it (``serve
            --params``: a rig as built, its calibrated params from ``maglev-twin fit``).

    Raises:
        ValidationError: unknown rig, speed out of the rig's range; ConflictError, ValidationError:
            ``settings`` the rig refuses (names the setting).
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
        frame_budget_s: float | None = None,
        step_chunk_s: float = 0.05,
        external: ExternalPort | None = None,
        history: HistoryLimits | None = None,
        settings: Mapping[str, Any] | None = None,
    ) -> None:
        self.twin_id = twin_id
        self.start_settings = {rig: dict(settings or {})}  # a rig as built (serve --params): again at each switch to it
        self.seed = seed
        self.frame_s = frame_s
        self.buffer_s = buffer_s
        self.max_catch_up_s = max_catch_up_s
        self.frame_budget_s = 0.5 * frame_s if frame_budget_s is None else frame_budget_s
        self.step_chunk_s = step_chunk_s
        self.run_id = secrets.token_hex(4)
        self.external = external or ExternalPort()
        self.timeline = Timeline(history or HistoryLimits())
        self._lock = YieldableLock()
        self.publisher = OrderedPublisher()
        self.pacer = Pacer(1.0, 1.0)
        self.health = LoopHealth()
        self._step_lock = threading.Lock()  # one step at a time: its chunks stay consecutive
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._running = True
        self._seq = 0  # runtime-wide sample counter
        self._pending_events: list[dict[str, Any]] = []
        self.failure = FailureLatch()
        self._warm = False
        self.warm_up_s = 0.0
        self._install(Simulator(make_rig(rig), seed=seed, settings=self.start_settings[rig]))
        self.pacer.speed = check_value("speed", speed, speed_spec(self._sim.info))
        # What a recording needs to simulate this run again (``maglev-twin replay --resimulate``, ``fit``).
        self._queue_event("start", {"rig": rig, "version": self._sim.info.version, "seed": seed, "settings": self.start_settings[rig]})

    # ------------------------------------------------------------------------------ lifecycle
    def _install(self, sim: Simulator) -> None:
        sim.external_timing = self.external.timing
        self._sim = sim
        self.timeline.start(sim.rig)
        self._design = DesignWatch(sim.rig)
        self._ring = SampleRing(max(1, int(self.buffer_s * sim.info.tick_rate_hz)), sim.info.channel_names)
        self._view = (self._ring, sim.info.tick_rate_hz)  # one attribute: read without the lock
        self.health.forget_cost()
        self.pacer.tick_rate_hz = sim.info.tick_rate_hz
        self._anchor(time.perf_counter())

    def _anchor(self, now: float) -> None:
        """The current tick is due at ``now``."""
        self.pacer.anchor(now, self._sim.tick)

    def start(self) -> None:
        """Compile the rig's kernels, then start the real-time loop on its own thread.

        Blocks for the warm-up (a JIT compile can take seconds): the first frames are then on
        time. A rig that fails to warm up is reported as a fault; the loop starts anyway.
        """
        if self._thread is not None:
            return
        started = time.perf_counter()
        try:
            warm_up(self._sim)
        except Exception as error:
            with self._lock:
                self._pending_events.extend(self._fail(error, "warm-up"))
        self.warm_up_s = time.perf_counter() - started
        self._warm = True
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

    @property
    def ready(self) -> bool:
        """The rig's kernels are warmed up and the loop runs (a fault is reported apart)."""
        return self._warm and self.alive

    def add_listener(self, listener: Listener) -> None:
        self.publisher.add(listener)

    def remove_listener(self, listener: Listener) -> None:
        self.publisher.remove(listener)

    # ------------------------------------------------------------------------------- commands
    def submit(self, command: Command) -> dict[str, Any]:
        """Validate and queue one command for the next tick boundary.

        Returns:
            ``{"tick": tick at which it applies, "t": its sim time in s, "settings": ...}``; a
            command that changes the design (gains, mode, params, reset) adds its ``stability``
            (``twin.analysis.design_stability``): an unstable design is accepted, and said so.

        Raises:
            TwinError: refused by the twin's validation; nothing changed.
        """
        with self._lock:
            self._sim.submit(command)
            if isinstance(command, Reset):
                self._recover()
            receipt, watch, pending = self._receipt(), self._design, self._sim.pending_settings
        self._wake.set()
        if isinstance(command, (SetGains, SetMode, SetParams, Reset)):
            receipt["stability"] = watch.of(pending, receipt["tick"])
        return receipt

    def submit_settings(self, settings: dict[str, Any]) -> dict[str, Any]:
        """Validate and queue dotted settings, all or nothing (see ``Simulator.submit_settings``);
        the receipt carries the design's ``stability`` as ``submit``'s does."""
        with self._lock:
            self._sim.submit_settings(settings)
            receipt, watch, pending = self._receipt(), self._design, self._sim.pending_settings
        self._wake.set()
        receipt["stability"] = watch.of(pending, receipt["tick"])
        return receipt

    def reset(self) -> dict[str, Any]:
        """Queue a reset; after a rig failure it also clears the failure and, if the failure
        paused the twin, resumes it."""
        return self.submit(Reset())

    def _recover(self) -> None:
        """Under the lock, a reset queued: the simulator clears its failure when it applies it."""
        if self.failure.clear():
            self._running = True
            self._anchor(time.perf_counter())
            self._queue_event("run", {"running": True, "reason": "reset after a fault"})

    def _receipt(self) -> dict[str, Any]:
        pending = self._sim.pending_settings
        return {"tick": self._sim.tick, "t": self._sim.t_s, "settings": pending.as_dict(), "pending_params": _pending_params(pending)}

    def set_run(self, running: bool | None = None, speed: float | None = None) -> dict[str, Any]:
        """Pause/resume and/or change the speed factor.

        Raises:
            ValidationError: speed not a number in [0.1, the rig's max_speed], running not a bool.
            ConflictError: resuming a twin whose rig failed (field ``running``): reset first.
        """
        if running is not None and not isinstance(running, bool):
            raise ValidationError("running", f"must be true or false, got {running!r}")
        with self._lock:
            new_speed = check_value("speed", speed, speed_spec(self._sim.info)) if speed is not None else None
            if running is True and self.failure:
                raise ConflictError("running", f"the rig failed ({self.failure.text}); reset first (POST /api/twin/reset)")
            if running is False:
                self.failure.paused = False  # the user owns this pause now: a reset keeps it
            now = time.perf_counter()
            changes: dict[str, Any] = {}
            if new_speed is not None and new_speed != self.pacer.speed:
                changes["speed"] = new_speed
            if running is not None and running != self._running:
                changes["running"] = running
            if changes:  # a request that changes nothing must not disturb the pacing
                if self._running:
                    self.pacer.rebase(now)
                self.pacer.speed = changes.get("speed", self.pacer.speed)
                if changes.get("running") is True:
                    self._anchor(now)
                self._running = changes.get("running", self._running)
                self._queue_event("run", changes)
        self._wake.set()
        return {"running": self._running, "speed": self.pacer.speed}

    def step(self, ticks: int = 1) -> dict[str, Any]:
        """Advance ``ticks`` ticks now; only while paused.

        Runs in chunks (``STEP_CHUNK_TICKS``, ``step_chunk_s``), releasing the lock between
        them, so that reads and commands answer during a long step; concurrent steps take turns.
        A step ends early if the twin is resumed meanwhile or the rig fails.

        Returns:
            ``{"tick", "t", "ticks": ticks advanced, "fault": the failure's text or ""}``.

        Raises:
            ValidationError: ticks not an integer in [1, 100000].
            ConflictError: the twin is running (field ``running``), or its rig failed and has
                not been reset (field ``fault``).
        """
        whole = whole_number(ticks)
        if whole is None:
            raise ValidationError("ticks", f"must be an integer, got {ticks!r}")
        ticks = whole
        check_value("ticks", ticks, STEP_TICKS)
        done = 0
        with self._step_lock:
            while done < ticks:
                with self._lock:
                    if self._running or self.failure:
                        if done:
                            break  # resumed or failed meanwhile: what was stepped stands
                        if self._running:
                            raise ConflictError("running", "the twin is running; pause it (PUT /api/twin/run) before stepping")
                        raise ConflictError("fault", f"the rig failed ({self.failure.text}); reset first (POST /api/twin/reset)")
                    n = min(ticks - done, self.health.chunk_ticks(self.step_chunk_s, STEP_CHUNK_TICKS))
                    rows = batch_rows(len(self._sim.info.channel_names))
                    n -= n % rows if n > rows else 0  # whole pieces: no ragged message per chunk
                    try:
                        batch, events = self._advance(n, time.perf_counter())
                    except Exception as error:  # not the rig's (that is caught in _advance): still no 500
                        batch, events = None, self._fail(error, "step")
                    done += len(batch.block) if batch is not None else 0
                    self._anchor(time.perf_counter())
                    ticket = self.publisher.take_ticket()
                self.publisher.publish(ticket, batch, events)
                if batch is None:
                    break
        with self._lock:
            return {"tick": self._sim.tick, "t": self._sim.t_s, "ticks": done, "fault": self.failure.text}

    def switch_rig(self, name: str) -> dict[str, Any]:
        """Replace the live twin by a new one of rig ``name``, from its initial state.

        The new rig is built and warmed up outside the lock (the old one runs meanwhile). A
        failure of the old rig does not carry over. A speed above the new rig's ``max_speed``
        is lowered to it, and a ``run`` event says so.

        Raises:
            ValidationError: unknown rig.
            ConflictError: the new rig failed to warm up (field ``rig``); nothing changed.
        """
        sim = Simulator(make_rig(name), seed=self.seed, settings=self.start_settings.get(name))
        try:
            warm_up(sim)
        except Exception as error:
            log.exception("rig %r failed to warm up", name)
            raise ConflictError("rig", f"rig {name!r} failed to warm up: {type(error).__name__}: {error}") from error
        with self._lock:
            old = self._sim.info.name
            self._install(sim)
            self._queue_event("rig", {"from": old, "to": name, "version": sim.info.version, "seed": self.seed,
                                      "settings": self.start_settings.get(name, {})})
            if self.failure.clear():
                self._running = True
                self._queue_event("run", {"running": True, "reason": "rig switched after a fault"})
            limit = speed_spec(sim.info).maximum
            if self.pacer.speed > limit:
                self._queue_event("run", {"speed": limit, "reason": f"rig {name!r} runs at most {limit:g}x (was {self.pacer.speed:g}x)"})
                self.pacer.speed = limit
            self._anchor(time.perf_counter())
        self._wake.set()
        return {"rig": name, "speed": self.pacer.speed}

    # ------------------------------------------------------------------------------ time travel
    def rewind(self, t_s: Any = None, seconds_back: Any = None) -> dict[str, Any]:
        """Put the twin back at a past tick of its history (``t_s``, simulated s, or
        ``seconds_back`` from now), paused; the timeline that went on from there is kept as a
        branch (``Timeline.branches``).

        The twin is rebuilt exactly (``twin.history``): resumed with nothing changed, it runs
        the same samples again. Its samples from that tick on leave the ring, and a new run
        segment starts (a new ``run`` id; ``seq`` keeps counting up), announced by a ``rewind``
        event naming both runs, both ticks and the branch: every subscriber can tell that
        simulated time went back. A latched fault or rig failure of the later timeline is gone.

        Returns:
            ``{"tick", "t", "run", "previous_run", "running": False, "branch": its summary}``.

        Raises:
            ValidationError: neither or both of t_s and seconds_back, not a finite number.
            ConflictError: outside the history window, across mode external (naming the span).
        """
        with self._step_lock, self._lock:
            sim = self._sim
            tick, field = self.timeline.target(sim, t_s, seconds_back)
            rebuilt, left = self.timeline.rewind(sim, tick, field, self.run_id)
            rebuilt.external_timing = self.external.timing
            self._sim = rebuilt
            self._ring.drop_from(tick * sim.info.dt_s)
            previous, self.run_id = self.run_id, secrets.token_hex(4)
            self.failure.clear()
            self._running = False
            self._anchor(time.perf_counter())
            self._queue_event("rewind", {"from_tick": left.to_tick, "from_t_s": left.to_tick * sim.info.dt_s, "to_tick": tick,
                                         "to_t_s": tick * sim.info.dt_s, "branch": left.id, "previous_run": previous})
        self._wake.set()
        return {"tick": tick, "t": tick * sim.info.dt_s, "run": self.run_id, "previous_run": previous, "running": False,
                "branch": left.summary()}

    def left_branch(self, branch_id: str) -> LeftBranch | None:
        """A timeline a rewind left, by id."""
        with self._lock:
            return self.timeline.branches.get(branch_id)

    def branch_start(self, t_s: Any = None, seconds_back: Any = None, settings: Any = None) -> tuple[Simulator, int]:
        """The twin rebuilt at a past tick (as ``rewind`` names it, fields ``from_t_s`` /
        ``from_seconds_back``) with ``settings`` (dotted, validated there: all or nothing)
        queued for that tick; the live twin is not touched. Returns it and the tick.

        Raises:
            ValidationError, ConflictError: as ``rewind``, and a refused setting (its name).
        """
        with self._lock:
            sim = self._sim
            tick, field = self.timeline.target(sim, t_s, seconds_back, field_prefix="from_")
            history = self.timeline.history.snapshot()  # rebuilt outside the lock: the loop runs on
        rebuilt = Timeline.rebuild_from(history, tick, field)
        if settings is not None:
            if not isinstance(settings, dict):
                raise ValidationError("settings", "expected an object of dotted settings")
            rebuilt.submit_settings(settings)
        return rebuilt, tick

    def history_samples(self, from_t_s: Any, to_t_s: Any) -> SampleBlock:
        """The twin's samples of simulated times ``from_t_s`` .. ``to_t_s`` (s, at most
        ``MAX_HISTORY_SAMPLES_S`` apart), rebuilt from its history (outside the lock) where its
        ring no longer holds them, bit for bit as it produced them.

        Raises:
            ValidationError: not finite numbers, to before from, more than the span allowed.
            ConflictError: outside the history window, or across mode external.
        """
        from_t_s, to_t_s = finite_number("from_t_s", from_t_s), finite_number("to_t_s", to_t_s)
        for name, value in (("from_t_s", from_t_s), ("to_t_s", to_t_s)):
            if value < 0:
                raise ValidationError(name, f"expected seconds >= 0, got {value!r}")
        if not 0 < to_t_s - from_t_s <= MAX_HISTORY_SAMPLES_S:
            raise ValidationError("to_t_s", f"expected after from_t_s by at most {MAX_HISTORY_SAMPLES_S:g} s, got {to_t_s - from_t_s:g} s")
        with self._lock:
            rate, channels = self._sim.info.tick_rate_hz, self._sim.info.channel_names
            first, last = round(min(from_t_s * rate, FAR_TICKS)), round(min(to_t_s * rate, FAR_TICKS))
            history = self.timeline.history.snapshot()
            held = self.samples_between(first, last)  # the ring of this very rig
        if held is not None:
            return SampleBlock(first, held[0], held[1], channels)
        history.check(last, "to_t_s")
        with rig_failure_as_conflict("from_t_s"):
            return history.replay(first, last)[0]

    def history_status(self) -> dict[str, Any]:
        """The history window, its checkpoints and memory, and the branches rewinds left."""
        with self._lock:
            return self.timeline.describe()

    def samples_between(self, from_tick: int, to_tick: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The live run's samples of ticks ``from_tick`` .. ``to_tick - 1`` (t in s, data) while
        the ring holds all of them in this run segment, else None."""
        ring, rate = self._view
        _, t, data = ring.latest(max(1, len(ring)))
        ticks = np.rint(t * rate).astype(np.int64)
        inside = (ticks >= from_tick) & (ticks < to_tick)
        if inside.sum() != to_tick - from_tick:
            return None
        return t[inside], data[inside]

    def _queue_event(self, kind: str, data: dict[str, Any]) -> None:
        self._pending_events.append(self._event_dict(kind, self._sim.tick, self._sim.t_s, data))

    def _event_dict(self, kind: str, tick: int, t: float, data: dict[str, Any]) -> dict[str, Any]:
        return event_message(twin=self.twin_id, rig=self._sim.info.name, run=self.run_id, kind=kind, tick=tick, t_s=t,
                             seq=self._seq + (tick - self._sim.tick), data=data, wall_time=time.time())

    # ---------------------------------------------------------------------------------- reads
    @property
    def info(self) -> RigInfo:
        return self._sim.info

    @property
    def running(self) -> bool:
        return self._running

    @property
    def speed(self) -> float:
        return self.pacer.speed

    @property
    def fault(self) -> str:
        """The rig's failure or its latched fault, as text; '' when none."""
        return self.failure.fault_text(self._sim)

    def latest(self) -> dict[str, Any]:
        """The latest sample with its context: ``{twin, rig, run, seq, t, channels, units,
        settings, pending_params, fault, faults, alarms}``; before the first tick, ``seq`` is -1
        and channels are empty."""
        with self._lock:
            seq, t, data = self._ring.latest(1)
            sim = self._sim
            channels = dict(zip(sim.info.channel_names, data[0].tolist())) if len(seq) else {}
            return {
                "twin": self.twin_id, "rig": sim.info.name, "run": self.run_id,
                "seq": int(seq[0]) if len(seq) else -1, "t": float(t[0]) if len(seq) else 0.0,
                "channels": channels, "units": sim.info.units,
                "settings": sim.settings.as_dict(), "pending_params": _pending_params(sim.pending_settings), **self.failure.flags(sim),
            }

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
        """Samples of the last ``seconds`` of simulated time: (seq, t in s, data, channels).

        Takes no runtime lock: the ring copies consistently on its own (a 60 s history of a
        wide rig is tens of MB, not to be copied while REST and the loop wait).
        """
        ring, rate = self._view
        seq, t, data = ring.latest(max(int(seconds * rate), 1))
        return seq, t, data, ring.channels

    def status(self) -> dict[str, Any]:
        """Sim time, run state, faults and the loop's health (real-time factor, lag, overruns,
        CPU, the frame budget and the cost per tick it is planned with), and the current
        design's ``stability`` (see ``DesignWatch.current``; analysed outside the lock)."""
        with self._lock:
            sim = self._sim
            status = {
                "twin_id": self.twin_id, "run": self.run_id, "rig": sim.info.name, "rig_version": sim.info.version,
                "mode": sim.settings.mode, "sim_time_s": sim.t_s, "tick": sim.tick, "seq": self._seq, "running": self._running,
                "speed": self.pacer.speed, "max_speed": speed_spec(sim.info).maximum, **self.failure.flags(sim),
                "frame_s": self.frame_s, "frame_budget_s": self.frame_budget_s, **self.health.report(),
                "alive": self.alive, "ready": self.ready, "external": self.external_status(), "io_dropped": self.external.dropped(),
            }
            watch, settings = self._design, sim.settings
        status["stability"] = watch.current(settings, status["tick"])
        return status

    # ----------------------------------------------------------------------------------- loop
    def _advance(self, n: int, now: float) -> tuple[Batch | None, list[dict[str, Any]]]:
        """Run n ticks under the lock; return the batch (None if the rig failed) and the events
        to publish."""
        sim, history = self._sim, self.timeline.history
        first_tick = sim.tick
        cpu0 = time.thread_time()
        history.before_run(sim)
        try:
            block = sim.run(n, self._exchange)
        except Exception as error:  # RigFailure, or whatever a rig's kernel raised
            if self._sim is sim and self.timeline.history is history:
                history.after_run(sim, first_tick)
            return None, self._fail(error, "run")
        if self._sim is sim and self.timeline.history is history:  # not rewound or switched while an external controller was awaited
            history.after_run(sim, first_tick)
        if self._sim is not sim:  # switched to another rig while an external controller was awaited
            return None, []
        ran = len(block)  # fewer than n: the rig failed part-way, the simulator kept the rows before
        self.health.add_cost((time.thread_time() - cpu0) / ran)
        seq0 = self._seq
        self._ring.append(seq0, block)
        self._seq += ran
        events, recorded = self._drain_events()
        if ran < n:
            text = next((e.data.get("fault", "") for e in recorded if is_internal(e)), "") or sim.fault
            log.error("twin %s: %s; paused until a reset", self.twin_id, text)
            self._latch(text, events, recorded)
        wall_t0 = time.time() - (now - self.pacer.due(first_tick)) if self._running else time.time()
        speed = self.pacer.speed if self._running else 0.0
        return Batch(self.twin_id, sim.info.name, self.run_id, seq0, block, sim.info.units, wall_t0, speed, sim.info.version), events

    def _exchange(self, tick: int, t: float, sensors: np.ndarray) -> Any:
        """Mode external: tick ``tick``'s reading out, its reply back (``twin.simulator.Exchange``).

        Real time: the reading goes out when the tick falls due (the frame runs the next
        frame's ticks, each paced to the wall clock) and the reply has its deadline. The lock is
        released while waiting: reads and commands go on (a command applies at the next tick).
        """
        io, sim = self.external.io, self._sim
        if io is None:
            return None
        io.deadline_s = self.external.deadline_s(sim.info.dt_s, self.pacer.speed)
        with self._lock.released():  # every level this thread holds
            if self._running and io.timing == REALTIME:
                wait = self.pacer.due(tick) - time.perf_counter()
                if wait > 0.0:
                    time.sleep(wait)
            return io.exchange(tick, t, sensors) if self._sim is sim else LOST

    def external_status(self) -> dict[str, Any] | None:
        """Who controls the twin in mode external, the replies counted and the round trip; None
        outside it."""
        with self._lock:
            loop = self._sim.external  # kept after a fallback, until the next switch to external or a reset
            if loop is None and self._sim.settings.mode != EXTERNAL_MODE:
                return None
            stats = loop.stats() if loop is not None else {}
        return self.external.status(stats)

    def external_spec(self) -> dict[str, Any]:
        """The ``io/spec`` answer for the rig running now."""
        with self._lock:
            if self._sim.rig.external is None:
                raise ConflictError("mode", f"rig {self._sim.info.name} has no mode external")
            return spec_of(self._sim)

    def _fail(self, error: BaseException, where: str) -> list[dict[str, Any]]:
        """Under the lock: latch a failure, pause the twin; return the events to publish (what
        was pending, the simulator's own, a ``fault`` event and the pause)."""
        sim = self._sim
        if isinstance(error, TwinError):
            text = error.message
        else:
            text = f"internal error in rig {sim.info.name!r} at tick {sim.tick} ({where}): {type(error).__name__}: {error}"
        log.error("twin %s: %s; paused until a reset", self.twin_id, text, exc_info=error)
        events, recorded = self._drain_events()
        return self._latch(text, events, recorded)

    def _drain_events(self) -> tuple[list[dict[str, Any]], list[Event]]:
        """Under the lock: the runtime's pending events and the simulator's, as published."""
        events, self._pending_events = self._pending_events, []
        recorded = self._sim.pop_events()
        events.extend(self._event_dict(e.kind, e.tick, e.t_s, e.data) for e in recorded)
        return events, recorded

    def _latch(self, text: str, events: list[dict[str, Any]], recorded: list[Event]) -> list[dict[str, Any]]:
        """Under the lock: hold the failure until a reset, pause, and add to ``events`` a
        ``fault`` event (unless the simulator recorded one) and the pause."""
        sim = self._sim
        self.failure.text = text
        if not any(is_internal(e) for e in recorded):
            events.append(self._event_dict("fault", sim.tick, sim.t_s, {"fault": text, "raised": ["internal"], "flags": ["internal"]}))
        if self._running:
            self._running = False
            self.failure.paused = True
            events.append(self._event_dict("run", sim.tick, sim.t_s, {"running": False, "reason": "fault"}))
        return events

    def _loop(self) -> None:
        name_os_thread()
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            self._wake.wait(max(0.0, next_frame - time.perf_counter()))
            self._wake.clear()
            if self._stop.is_set():
                break
            try:
                capped = self._frame()
            except Exception as error:  # last line of defence: the loop outlives any bug
                with self._lock:
                    self._pending_events.extend(self._fail(error, "frame"))
                capped = False
            now = time.perf_counter()
            late = False
            if now >= next_frame:
                next_frame += self.frame_s
                if now - next_frame > self.frame_s:  # more than a frame late: re-phase
                    late = True
                    next_frame = now + self.frame_s
            if capped or late:  # a frame that could not run all its due ticks, or ran late
                self.health.overruns += 1

    def _frame(self) -> bool:
        """One frame: run the due ticks within the budget and publish; True if the budget cut it."""
        cpu0 = time.thread_time()
        batch: Batch | None = None
        capped = False
        with self._lock:
            now = time.perf_counter()
            events: list[dict[str, Any]] = []
            rate = self._sim.info.tick_rate_hz
            if self._running:
                ahead = self.frame_s if self.external.paced(self._sim.settings.mode) else 0.0  # those ticks wait for their time in _exchange
                target = math.floor(self.pacer.position(now + ahead) + 1e-9)
                due = target - self._sim.tick
                # Within the budget: a rig too heavy for the speed falls behind instead of
                # taking the machine (first frame of a rig: one frame's worth, to measure it).
                unmeasured = max(1, math.ceil(self.frame_s * self.pacer.speed * rate))
                cap = self.health.chunk_ticks(self.frame_budget_s, due if self.health.cost_per_tick is not None else unmeasured)
                capped = due > cap
                run = min(due, cap)
                limit = max(1, int(self.max_catch_up_s * self.pacer.speed * rate))
                if due > limit:  # hopelessly behind: run what we can, re-anchor, report
                    self.health.slips += 1
                    run = min(limit, cap)
                    self.pacer.anchor(now, self._sim.tick + run)
                if run > 0:
                    batch, events = self._advance(run, now)
                    if batch is not None:
                        self.health.sim_total_s += len(batch.block) / rate
                        self.health.lags.append(max(0.0, time.perf_counter() - self.pacer.due(self._sim.tick - 1)))
            if self._pending_events and batch is None:
                events, self._pending_events = events + self._pending_events, []
            self.health.frame(now)
            ticket = self.publisher.take_ticket()
        self.publisher.publish(ticket, batch, events)
        self.health.cpu.append(time.thread_time() - cpu0)
        return capped
