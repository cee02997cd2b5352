"""Scripted experiments: a timed command schedule run faster than real time on its own twin.

Each experiment runs in a worker process, which also writes its CSV and metrics, so the live
twin's thread keeps real time however long the experiment is and whatever is fetched. At most
``max_stored`` results and ``max_stored_bytes`` of data are kept (the oldest finished ones are
dropped first), each capped in duration and in commands, so memory stays bounded.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.tools import pool_worker_init
from twin import ConflictError, SampleBlock, TwinError, ValidationError
from twin.errors import BusyError
from twin.schedule import Schedule, run_schedule
from twin.sweep import axis_responses

MAX_EXPERIMENT_S = 120.0
"""Longest accepted experiment, simulated s (at 1 kHz: 120k samples, ~15 MB); a what-if branch's
too (``server.live.api.schemas.BRANCH_MAX_S``, which tests/test_api_fuzz.py checks equal)."""
VALIDATE_TIMEOUT_S = 60.0
"""How long a submit waits for the validator process (it answers in ~0.3 s for 10,000 commands;
the first call after start-up may wait for its imports)."""
MAX_STORED_BYTES = 256 << 20
"""Results kept, as CSV bytes: the oldest finished ones go first beyond it (three 120 s Angstrom
runs, or dozens of typical ones)."""
MAX_PENDING_SUBMISSIONS = 4
"""Submissions validated or waiting for the validator at once; more are refused at once (503,
``Retry-After``) instead of queueing: 50 concurrent ones of 10,000 commands each held every API
thread for 11-22 s and 240 MB."""
VALIDATE_ESTIMATE_S = 0.3
"""About how long the validator takes for one submission of ``MAX_COMMANDS``: the retry hint."""
MAX_COMMANDS = 10_000
"""Most commands in one experiment's schedule: validating them takes ~0.3 s in the validator
process (250k took 7 s); a longer study is a sweep or several runs."""


def _run(schedule_data: dict[str, Any]) -> dict[str, Any]:
    """Worker-process body: run the schedule; return its CSV (bytes), metrics and events.

    Everything that costs CPU happens here, not on the service's threads: the CSV of a 120 s
    Angstrom run is 73 MB and took 2.5 s of the live loop's GIL when it was made per request.
    """
    controller = _controller_of(schedule_data)
    schedule = Schedule.from_dict(schedule_data, max_duration_s=MAX_EXPERIMENT_S)
    link = None
    if controller is not None:  # lock-step with an external controller (mode external, server.live.external_io)
        from server.tools.lockstep import LockstepLink

        link = LockstepLink(controller["connect"], controller["twin_id"], lost_after_s=controller["timeout_s"],
                            wait_s=controller["wait_s"], field="controller")
    started = time.perf_counter()
    try:
        block, events, sim = run_schedule(schedule, exchange_for=link.attach if link is not None else None)
    finally:
        if link is not None:
            link.close()
    result = run_result(block, events, sim, time.perf_counter() - started, schedule_data)
    if link is not None and sim.external is not None and link.io is not None:
        result["metrics"]["external"] = {**sim.external.stats(), **link.io.latency(), "controller": link.io.controller}
    return result


def run_result(block: SampleBlock, events: list[Any], sim: Any, wall_s: float, schedule: dict[str, Any] | None = None) -> dict[str, Any]:
    """A finished run's result as the store keeps it: its CSV (bytes, with ``schedule``'s line:
    ``server.wire.records.csv_comment``), metrics, events, fault and rig version (``sim``: the
    ``twin.Simulator`` that ran it)."""
    from server.wire.records import csv_comment, csv_text

    return {
        "csv": csv_text(block, sim.info.units, csv_comment(sim.info.name, sim.info.version, schedule)).encode(),
        "metrics": metrics(block, sim.info.units, wall_s, sim.fault), "rig_version": sim.info.version,
        "units": sim.info.units, "events": [e.as_dict() for e in events], "fault": sim.fault,
    }


CONTROLLER_WAIT_S = 10.0
"""How long an experiment waits for its controller to subscribe, by default (at most 60 s)."""


def check_controller(data: Any) -> dict[str, Any]:
    """An experiment's ``controller``: ``{"connect": EP, "twin_id": ID, "timeout_s", "wait_s"}``
    (a zenoh endpoint where the controller, or a router, is reached; the io keys' twin id), when
    the schedule has one (null is refused). Requires mode external in the schedule's settings.

    Raises:
        ValidationError: naming the field.
    """
    from server.wire.keys import TWIN_ID
    from server.wire.session import zenoh_config, zenoh_message

    if not isinstance(data, dict):
        raise ValidationError("controller", "expected an object {connect, twin_id}")
    unknown = set(data) - {"connect", "twin_id", "timeout_s", "wait_s"}
    if unknown:
        raise ValidationError(f"controller.{sorted(unknown)[0]}", "unknown field")
    connect, twin_id = data.get("connect"), data.get("twin_id", "experiment")
    if not isinstance(connect, str):
        raise ValidationError("controller.connect", "expected a zenoh endpoint, e.g. tcp/127.0.0.1:7450")
    try:
        zenoh_config(mode="client", connect=[connect])
    except Exception as error:
        raise ValidationError("controller.connect", f"{connect!r}: {zenoh_message(error)}") from None
    if not isinstance(twin_id, str) or not TWIN_ID.fullmatch(twin_id):
        raise ValidationError("controller.twin_id", "one key segment: letters, digits, '_', '-', '.'")
    out = {"connect": connect, "twin_id": twin_id}
    for name, default, low, high in (("timeout_s", 2.0, 0.01, 60.0), ("wait_s", CONTROLLER_WAIT_S, 0.0, 60.0)):
        value = data.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
            raise ValidationError(f"controller.{name}", f"expected a number of seconds in {low:g}..{high:g}")
        out[name] = float(value)
    return out


def _controller_of(schedule_data: Any) -> dict[str, Any] | None:
    """A schedule's checked ``controller``, or None where it has none (a null one is refused)."""
    given = isinstance(schedule_data, dict) and "controller" in schedule_data
    return check_controller(schedule_data["controller"]) if given else None


def _validate(schedule_data: dict[str, Any]) -> tuple[str, str, bool] | None:
    """Validator-process body: None if the schedule is valid, else (field, message, is a
    conflict). Validating 10,000 commands takes ~0.3 s of CPU: not on the service's threads."""
    try:
        controller = _controller_of(schedule_data)
        schedule = Schedule.from_dict(schedule_data, max_duration_s=MAX_EXPERIMENT_S)
        if controller is not None and schedule.settings.get("mode") != "external":
            raise ValidationError("controller", "an external controller needs mode external in the settings")
    except TwinError as error:
        return error.field, error.message, isinstance(error, ConflictError)
    return None


def _warm_up() -> None:
    from twin import Simulator, make_rig

    Simulator(make_rig("balls")).run(1)  # loads the compiled tick loop from numba's cache


def metrics(block: SampleBlock, units: dict[str, str], wall_s: float, fault: str) -> dict[str, Any]:
    """Summary numbers of a finished run: final values, RMS and peak errors per axis."""
    final = {name: float(block.data[-1, i]) for i, name in enumerate(block.channels)}
    errors = {}
    for i, name in enumerate(block.channels):
        if name.startswith("error/"):
            column = block.data[:, i]
            column = column[np.isfinite(column)]
            if len(column):
                errors[name] = {"rms": float(np.sqrt(np.mean(column**2))), "max_abs": float(np.max(np.abs(column))), "unit": units[name]}
    duration = float(block.t_s[-1] - block.t_s[0]) + (float(block.t_s[1] - block.t_s[0]) if len(block) > 1 else 0.0)
    currents = [i for i, name in enumerate(block.channels) if name.startswith("current/")]
    peak = np.abs(block.data[:, currents]) if currents else np.zeros((0, 0))
    faulted = int(np.count_nonzero(block.data[:, block.channels.index("fault")])) if "fault" in block.channels else 0
    return {
        "samples": len(block), "duration_s": duration, "wall_s": wall_s,
        "speed_vs_real_time": duration / wall_s if wall_s > 0 else None,
        "final": {k: (v if np.isfinite(v) else None) for k, v in final.items()}, "errors": errors, "fault": fault,
        "peak_current_a": float(np.nanmax(peak)) if peak.size and np.isfinite(peak).any() else None,
        "fault_ticks": faulted,
        "response": {axis: {k: (v if np.isfinite(v) else None) for k, v in r.items()} for axis, r in axis_responses(block).items()},
    }


@dataclass
class Experiment:
    """One submitted experiment and, once done, its result."""

    id: str
    schedule: dict[str, Any]
    status: str = "queued"  # queued, running, done, failed
    kind: str = "experiment"  # or a job of the live twin's history: "branch" (a what-if), "rewound" (a replay)
    submitted_at: float = field(default_factory=time.time)
    error: str | None = None
    result: dict[str, Any] | None = None
    metrics: dict[str, Any] | None = None
    future: Future | None = None

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "status": self.status, "schedule": self.schedule, "submitted_at": self.submitted_at}
        if self.error:
            out["error"] = self.error
        if self.result is not None:
            out["rig_version"] = self.result["rig_version"]
            out["metrics"] = self.metrics
            out["events"] = self.result["events"]
        return out

    @property
    def stored_bytes(self) -> int:
        return len(self.result["csv"]) if self.result is not None else 0

    def csv(self) -> bytes:
        """The run's samples as CSV (one column per channel, SI units in the header)."""
        assert self.result is not None
        return self.result["csv"]


class ExperimentManager:
    """Accepts, runs (in one worker process) and stores experiments."""

    def __init__(self, max_stored: int = 8, workers: int = 1, max_stored_bytes: int = MAX_STORED_BYTES) -> None:
        self.max_stored = max_stored
        self.max_stored_bytes = max_stored_bytes
        self._workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._validator: ProcessPoolExecutor | None = None  # its own process: never queued behind a run
        self._lock = threading.Lock()
        self._items: OrderedDict[str, Experiment] = OrderedDict()
        self._pending = 0  # submissions inside admission()

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = _spawn_pool(self._workers)
        return self._pool

    def _validator_pool(self) -> ProcessPoolExecutor:
        if self._validator is None:
            self._validator = _spawn_pool(1)
        return self._validator

    def start(self) -> None:
        """Start the worker and validator processes and load the rigs there now, without
        waiting for them."""
        self._executor().submit(_warm_up)
        self._validator_pool().submit(_warm_up)

    @contextlib.contextmanager
    def admission(self) -> Iterator[None]:
        """Hold one of ``MAX_PENDING_SUBMISSIONS`` places while a submission is validated.

        Raises:
            BusyError: every place is taken (retry after about the time to validate them).
        """
        with self._lock:
            if self._pending >= MAX_PENDING_SUBMISSIONS:
                raise BusyError("experiments", f"{self._pending} submissions are being validated; retry shortly",
                                retry_after_s=self._pending * VALIDATE_ESTIMATE_S)
            self._pending += 1
        try:
            yield
        finally:
            with self._lock:
                self._pending -= 1

    def submit(self, schedule_data: dict[str, Any]) -> Experiment:
        """Validate (here, so errors come back at once) and queue an experiment.

        Raises:
            ValidationError, ConflictError: the schedule is invalid (names the field).
            ConflictError: all stored slots hold unfinished experiments.
            BusyError: ``MAX_PENDING_SUBMISSIONS`` others are being validated.
        """
        with self.admission():
            self._check_shape(schedule_data)
            refusal = self._validator_pool().submit(_validate, schedule_data).result(timeout=VALIDATE_TIMEOUT_S)
            return self._accept(schedule_data, refusal)

    async def submit_async(self, schedule_data: dict[str, Any]) -> Experiment:
        """``submit`` for the event loop: the validation is awaited, so a submission holds no
        thread while it waits (the API's threads serve its other routes). Call it inside
        ``admission()``, taken before the body is parsed (the REST guard does)."""
        self._check_shape(schedule_data)
        validated = asyncio.wrap_future(self._validator_pool().submit(_validate, schedule_data))
        return self._accept(schedule_data, await asyncio.wait_for(validated, VALIDATE_TIMEOUT_S))

    @staticmethod
    def _check_shape(schedule_data: Any) -> None:
        if not isinstance(schedule_data, dict):
            raise ValidationError("schedule", "expected a JSON object (twin/schedule.py)")
        commands = schedule_data.get("commands")
        if isinstance(commands, list) and len(commands) > MAX_COMMANDS:
            raise ValidationError("commands", f"{len(commands):,} commands; at most {MAX_COMMANDS:,} in one experiment")

    def _accept(self, schedule_data: dict[str, Any], refusal: tuple[str, str, bool] | None) -> Experiment:
        """Queue a validated experiment, or raise its refusal."""
        if refusal is not None:
            field, message, conflict = refusal
            raise (ConflictError if conflict else ValidationError)(field, message)
        return self.submit_job("experiment", dict(schedule_data), _run, schedule_data)

    def submit_job(self, kind: str, description: dict[str, Any], job: Callable[..., dict[str, Any]], *args: Any,
                   job_id: str | None = None) -> Experiment:
        """Queue ``job(*args)`` (checked already; it returns ``run_result``'s dict) on the worker,
        stored as an experiment of ``kind`` described by ``description``.

        Raises:
            ConflictError: all stored slots hold unfinished jobs (field ``kind``'s plural).
        """
        with self._lock:
            self._evict()
            if len(self._items) >= self.max_stored:
                raise ConflictError(f"{kind}s" if kind == "experiment" else "branches",
                                    f"{self.max_stored} experiments and branches are still queued or running; retry later")
            experiment = Experiment(job_id or secrets.token_hex(6), description, kind=kind)
            self._items[experiment.id] = experiment
        experiment.future = self._executor().submit(job, *args)
        experiment.status = "running"
        experiment.future.add_done_callback(lambda future: self._finish(experiment, future))
        return experiment

    def _finish(self, experiment: Experiment, future: Future) -> None:
        try:
            result = future.result()
            experiment.metrics = result["metrics"]
            experiment.result = result
            experiment.status = "done"
            with self._lock:
                self._evict()
        except TwinError as error:  # cannot happen after validation, but never a 500
            experiment.status, experiment.error = "failed", f"{error.field}: {error.message}"
        except Exception as error:
            experiment.status, experiment.error = "failed", repr(error)

    def _evict(self) -> None:
        """Drop the oldest finished experiments while the slots are full or the stored data
        exceed ``max_stored_bytes`` (the newest result is kept whatever its size)."""
        finished = [k for k, e in self._items.items() if e.status in ("done", "failed")]

        def stored() -> int:
            return sum(e.stored_bytes for e in self._items.values())

        while finished and (len(self._items) >= self.max_stored or (stored() > self.max_stored_bytes and len(finished) > 1)):
            del self._items[finished.pop(0)]

    def get(self, experiment_id: str, kind: str | tuple[str, ...] = "experiment") -> Experiment | None:
        """The stored job ``experiment_id`` if it is of ``kind`` (one or several)."""
        found = self._items.get(experiment_id)
        return found if found is not None and found.kind in ((kind,) if isinstance(kind, str) else kind) else None

    def list(self, kind: str = "experiment") -> list[dict[str, Any]]:
        return [{"id": e.id, "status": e.status, "submitted_at": e.submitted_at} for e in self._items.values() if e.kind == kind]

    def jobs(self, kinds: tuple[str, ...]) -> list[Experiment]:
        """The stored jobs of these kinds, oldest first."""
        return [e for e in self._items.values() if e.kind in kinds]

    def wait(self, experiment_id: str, timeout: float | None = None) -> Experiment:
        experiment = self._items[experiment_id]
        if experiment.future is not None:
            try:
                experiment.future.result(timeout)
            except Exception:
                pass
        # the done-callback may still be running
        deadline = time.time() + 1.0
        while experiment.status == "running" and time.time() < deadline:
            time.sleep(0.001)
        return experiment

    def stop(self) -> None:
        """Stop the worker and the validator at once: they are terminated, not asked
        (experiments live only in memory; an idle worker took 0.2-0.5 s to see the pool's
        sentinel, of a Ctrl-C that must end within a second). ``server.wire.threads.exit_now`` then
        unlinks the pools' semaphores."""
        pools = [p for p in (self._pool, self._validator) if p is not None]
        self._pool = self._validator = None
        for pool in pools:
            _stop_pool(pool)


def _spawn_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=pool_worker_init)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate ``pool``'s processes and collect it (see ``ExperimentManager.stop``)."""
    queues = [getattr(pool, name, None) for name in ("_call_queue", "_result_queue")]
    if hasattr(pool, "terminate_workers"):  # Python 3.14+: the public way
        pool.terminate_workers()
        pool.shutdown(wait=True, cancel_futures=True)
    else:  # before 3.14 the executor offers no way to stop a worker mid-task but its private list
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(0.3)
            if process.is_alive():
                process.kill()
                process.join(0.2)
        manager = getattr(pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(0.5)
    _release_semaphores(queues)


def _release_semaphores(queues: list[Any]) -> None:
    """Unlink the named semaphores of a stopped pool's queues now, on this thread.

    Left to their finalizers, the last reference often went with the pool's manager or feeder
    thread as it ended, after ``join`` had returned: a finalizer then ran on that dying thread,
    and a fast exit (``os._exit``) between its unlink and its message to the resource tracker
    left the tracker warning of a "leaked semaphore" that was gone (2 stops in 6)."""
    from multiprocessing import synchronize, util

    locks = [getattr(q, attr, None) for q in queues if q is not None for attr in ("_rlock", "_wlock", "_sem")]
    names = {getattr(getattr(lock, "_semlock", None), "name", None) for lock in locks} - {None}
    for finalizer in list(getattr(util, "_finalizer_registry", {}).values()):
        if getattr(finalizer, "_callback", None) is synchronize.SemLock._cleanup and (getattr(finalizer, "_args", None) or (None,))[0] in names:
            finalizer()  # unlinks, tells the tracker, and unregisters itself: the dying thread's call is then a no-op


__all__ = ["ExperimentManager", "Experiment", "MAX_EXPERIMENT_S", "MAX_COMMANDS"]
