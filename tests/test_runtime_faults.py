"""A runtime that survives its rigs (issue 7, section 5): a rig that raises, the JIT warm-up, a
maximum speed per rig, the frame budget, bounded steps, the history read outside the lock and
batches split by bytes. Real threads and a real Runtime; the misbehaving rigs are test doubles
registered in ``twin.rigs.RIGS`` only for the duration of a test."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

import twin.errors
from server.live.api import create_app
from server.live.runtime import Runtime
from server.tools.experiments import ExperimentManager
from server.wire.messages import MAX_BATCH_BYTES, Batch, batch_rows, encode_state, split_batch
from server.wire.ring import SampleRing
from twin import ConflictError, RigInfo, SampleBlock, SetSetpoint, ValidationError, command_from_dict
from twin.rigs import RIGS
from twin.rigs.balls import BallsRig

BREAK = threading.Event()
"""Set by a test: the next ``FlakyRig.advance`` raises, until cleared."""


class FlakyRig(BallsRig):
    """The balls rig, except that ``advance`` raises LinAlgError while ``BREAK`` is set, or
    once ``fail_in`` more calls have passed."""

    info = dataclasses.replace(BallsRig.info, name="flaky")
    fail_in: int | None = None

    def advance(self, *args, **kwargs):
        if FlakyRig.fail_in is not None:
            FlakyRig.fail_in -= 1
            if FlakyRig.fail_in < 0:
                FlakyRig.fail_in = None
                BREAK.set()
        if BREAK.is_set():
            raise np.linalg.LinAlgError("Singular matrix")
        return super().advance(*args, **kwargs)


class BrokenRig(BallsRig):
    """Cannot even be warmed up."""

    info = dataclasses.replace(BallsRig.info, name="broken")

    def advance(self, *args, **kwargs):
        raise ZeroDivisionError("kernel bug")


class HeavyRig(BallsRig):
    """Burns 2 ms of CPU per 1 ms tick: cannot keep real time at any speed."""

    info = dataclasses.replace(BallsRig.info, name="heavy")
    cost_s = 0.002

    def advance(self, state, settings, disturbance, n_ticks, rng):
        start = time.thread_time()
        while time.thread_time() - start < n_ticks * self.cost_s:
            pass
        return super().advance(state, settings, disturbance, n_ticks, rng)


TEST_RIGS = {name: f"tests.test_runtime_faults:{cls}" for name, cls in (("flaky", "FlakyRig"), ("broken", "BrokenRig"), ("heavy", "HeavyRig"))}
HAS_MAX_SPEED = "max_speed" in {f.name for f in dataclasses.fields(RigInfo)}
if HAS_MAX_SPEED:

    class SlowRig(BallsRig):
        """The balls rig with a maximum speed of 5x."""

        info = dataclasses.replace(BallsRig.info, name="slow", max_speed=5.0)

    TEST_RIGS["slow"] = "tests.test_runtime_faults:SlowRig"


class Collector:
    def __init__(self) -> None:
        self.batches: list[Batch] = []
        self.events: list[dict] = []

    def on_samples(self, batch: Batch) -> None:
        self.batches.append(batch)

    def on_event(self, event: dict) -> None:
        self.events.append(event)


@pytest.fixture(autouse=True)
def test_rigs():
    RIGS.update(TEST_RIGS)
    BREAK.clear()
    FlakyRig.fail_in = None
    yield
    BREAK.clear()
    FlakyRig.fail_in = None
    for name in TEST_RIGS:
        RIGS.pop(name, None)


@pytest.fixture
def runtimes():
    """Factory of runtimes, each stopped at the end; no thread is left behind."""
    before = set(threading.enumerate())
    made: list[Runtime] = []

    def make(rig: str = "flaky", **kwargs) -> Runtime:
        made.append(Runtime(rig, twin_id="faults", **kwargs))
        return made[-1]

    yield make
    for runtime in made:
        runtime.stop()
    time.sleep(0.05)
    assert set(threading.enumerate()) <= before


def wait_for(condition, timeout: float = 10.0) -> None:
    """Poll ``condition`` (a busy 2-core machine may take a while; the order is what counts)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def contiguous(batches: list[Batch]) -> bool:
    return all(a.seq + len(a.block) == b.seq for a, b in zip(batches, batches[1:]))


# ----------------------------------------------------------------------------- rig failures
def test_a_rig_that_raises_pauses_the_twin_with_a_fault_event_and_reset_recovers(runtimes):
    runtime = runtimes()
    collector = Collector()
    runtime.add_listener(collector)
    runtime.start()
    wait_for(lambda: runtime.status()["tick"] > 50)
    BREAK.set()
    wait_for(lambda: runtime.status()["fault"] != "")

    status = runtime.status()
    assert status["alive"] and status["ready"] and not status["running"]
    assert "LinAlgError" in status["fault"] and "flaky" in status["fault"] and "internal" in status["faults"]
    assert "alarms" in status and "LinAlgError" in runtime.latest()["fault"]
    faults = [e for e in collector.events if e["kind"] == "fault"]
    assert len(faults) == 1 and "LinAlgError" in faults[0]["data"]["fault"]
    assert {"running": False, "reason": "fault"} in [e["data"] for e in collector.events if e["kind"] == "run"]
    # The twin keeps answering: reads and commands work, it does not advance, resuming is refused.
    runtime.submit(SetSetpoint({"z1": 0.0175}))
    tick = status["tick"]
    with pytest.raises(ConflictError) as refused:
        runtime.set_run(running=True)
    assert refused.value.field == "running" and "reset" in refused.value.message
    with pytest.raises(ConflictError) as refused:
        runtime.step(5)
    assert refused.value.field == "fault"
    time.sleep(0.1)
    assert runtime.status()["tick"] == tick and runtime.status()["fault"]

    BREAK.clear()
    runtime.reset()
    assert runtime.status()["running"]  # the fault paused it: the reset resumes it
    wait_for(lambda: runtime.status()["tick"] > tick + 50)
    status = runtime.status()
    assert status["fault"] == "" and "internal" not in status["faults"] and runtime.latest()["settings"]["setpoint.z1"] == 0.0175
    assert contiguous(collector.batches)  # seq numbers have no gap across the failure


def test_a_fault_while_the_user_paused_stays_paused_after_the_reset(runtimes):
    runtime = runtimes()
    runtime.start()
    runtime.set_run(running=False)
    BREAK.set()
    reply = runtime.step(10)
    assert reply["ticks"] == 0 and "LinAlgError" in reply["fault"]
    BREAK.clear()
    runtime.reset()
    assert not runtime.status()["running"]
    tick = runtime.status()["tick"]
    reply = runtime.step(10)
    assert reply["ticks"] == 10 and reply["fault"] == "" and reply["tick"] == tick + 10


@pytest.mark.skipif(not hasattr(twin.errors, "RigFailure"), reason="the simulator does not keep rows before a failure yet")
def test_samples_computed_before_a_failure_part_way_through_a_run_are_published(runtimes):
    runtime = runtimes()
    collector = Collector()
    runtime.add_listener(collector)
    runtime.set_run(running=False)
    runtime.start()
    runtime.submit(command_from_dict({"disturbance": {"force/pm": 0.001, "duration_s": 0.005}}))
    FlakyRig.fail_in = 1  # the run is cut at the pulse's end: 5 ticks pass, the next chunk raises
    reply = runtime.step(20)
    assert reply["ticks"] == 5 and "LinAlgError" in reply["fault"]
    assert [len(b.block) for b in collector.batches] == [5] and runtime.status()["seq"] == 5
    assert [e["kind"] for e in collector.events] == ["start", "run", "disturbance", "fault"]  # the run's start, the user's pause, then the run
    with pytest.raises(ConflictError):
        runtime.step(1)


def test_a_rig_that_fails_to_warm_up_is_refused_by_a_switch_and_nothing_changes(runtimes):
    runtime = runtimes("balls")
    runtime.start()
    with pytest.raises(ConflictError) as refused:
        runtime.switch_rig("broken")
    assert refused.value.field == "rig" and "kernel bug" in refused.value.message
    status = runtime.status()
    assert status["rig"] == "balls" and status["running"] and status["fault"] == ""


def test_ready_once_warmed_up_and_running(runtimes):
    runtime = runtimes("balls")
    assert not runtime.ready and not runtime.status()["ready"]
    runtime.start()  # returns once compiled
    assert runtime.ready and runtime.status()["ready"]
    runtime.stop()
    assert not runtime.ready


def test_rest_answers_through_a_rig_failure(runtimes):
    runtime = runtimes()
    runtime.start()
    with TestClient(create_app(runtime, ExperimentManager()), base_url="http://127.0.0.1") as client:
        health = client.get("/api/health").json()
        assert health["status"] == "ok" and health["ready"] is True and health["fault"] == ""
        BREAK.set()
        wait_for(lambda: client.get("/api/twin").json()["fault"] != "")
        assert "LinAlgError" in client.get("/api/health").json()["fault"]
        state = client.get("/api/twin/state")
        assert state.status_code == 200 and "internal" in state.json()["faults"]
        resumed = client.put("/api/twin/run", json={"running": True})
        assert resumed.status_code == 409 and resumed.json()["field"] == "running"
        stepped = client.post("/api/twin/step", json={"ticks": 3})
        assert stepped.status_code == 409 and stepped.json()["field"] == "fault"
        assert client.put("/api/twin/setpoint", json={"z1": 0.0175}).status_code == 200
        BREAK.clear()
        assert client.post("/api/twin/reset").status_code == 200
        tick = client.get("/api/twin").json()["tick"]
        wait_for(lambda: client.get("/api/twin").json()["tick"] > tick)
        assert client.get("/api/twin").json()["fault"] == ""


# ------------------------------------------------------------------------------------ speed
def test_a_speed_above_the_rigs_maximum_is_refused_naming_speed(runtimes):
    runtime = runtimes("balls")
    with pytest.raises(ValidationError) as refused:
        runtime.set_run(speed=150.0)
    assert refused.value.field == "speed" and "100" in refused.value.message
    assert runtime.set_run(speed=100.0)["speed"] == 100.0
    assert runtime.status()["max_speed"] == 100.0


@pytest.mark.skipif(not HAS_MAX_SPEED, reason="RigInfo.max_speed not there yet")
def test_a_rig_switch_clamps_the_speed_to_the_new_rigs_maximum(runtimes):
    with pytest.raises(ValidationError) as refused:
        runtimes("slow", speed=20.0)
    assert refused.value.field == "speed" and "[0.1, 5]" in refused.value.message
    runtime = runtimes("balls", speed=20.0)
    collector = Collector()
    runtime.add_listener(collector)
    runtime.start()
    assert runtime.switch_rig("slow")["speed"] == 5.0
    assert runtime.status()["speed"] == 5.0 and runtime.status()["max_speed"] == 5.0
    wait_for(lambda: any(e["kind"] == "run" for e in collector.events))
    (event,) = [e for e in collector.events if e["kind"] == "run"]
    assert event["data"]["speed"] == 5.0 and "at most 5x" in event["data"]["reason"]
    with pytest.raises(ValidationError):
        runtime.set_run(speed=6.0)


# --------------------------------------------------------------------------- frame budget
def test_a_rig_too_heavy_for_real_time_falls_behind_honestly_within_the_frame_budget(runtimes):
    runtime = runtimes("heavy", max_catch_up_s=0.2)
    collector = Collector()
    runtime.add_listener(collector)
    runtime.start()
    time.sleep(1.5)
    started = time.perf_counter()
    status = runtime.status()  # REST keeps its share of the machine
    answered = time.perf_counter() - started
    # 2 ms per 1 ms tick: at most RTF 0.5 for 100 % CPU; with half a frame of budget ~0.25.
    assert 0.0 < status["realtime_factor"] < 0.6
    assert status["overruns"] > 0 and status["slips"] > 0  # reported, and re-anchored past 0.2 s
    # CPU time per frame (not wall time: robust on a busy machine) stays near the budget,
    # instead of growing towards max_catch_up_s of ticks per frame.
    assert status["cpu_per_frame_s"] < 2 * status["frame_budget_s"]
    assert status["cost_per_tick_s"] == pytest.approx(HeavyRig.cost_s, rel=0.5)
    assert contiguous(collector.batches)
    print(f"heavy rig: RTF {status['realtime_factor']:.2f}, status answered in {answered * 1e3:.1f} ms")


# ---------------------------------------------------------------------------- bounded step
def test_a_long_step_releases_the_lock_between_chunks(runtimes):
    runtime = runtimes("balls")
    runtime.set_run(running=False)
    runtime.start()
    first_batch, status_taken = threading.Event(), threading.Event()

    class Gate(Collector):
        def on_samples(self, batch: Batch) -> None:  # runs outside the lock, between chunks
            super().on_samples(batch)
            if not first_batch.is_set():
                first_batch.set()
                status_taken.wait(10)

    gate = Gate()
    runtime.add_listener(gate)
    tick0 = runtime.status()["tick"]
    stepper = threading.Thread(target=lambda: runtime.step(100_000))
    stepper.start()
    assert first_batch.wait(10)
    during = runtime.status()  # answers while the step is still under way
    sent = runtime.submit(SetSetpoint({"z1": 0.0175}))
    status_taken.set()
    stepper.join(30)
    assert not stepper.is_alive()
    assert tick0 < during["tick"] < tick0 + 100_000 and tick0 < sent["tick"] < tick0 + 100_000
    assert runtime.status()["tick"] == tick0 + 100_000
    assert contiguous(gate.batches) and sum(len(b.block) for b in gate.batches) == 100_000
    # The setpoint sent mid-step took effect mid-step, at the tick its receipt named.
    live = SampleBlock.concatenate([b.block for b in gate.batches])
    column = live.column("setpoint/z1")
    assert live.seq + int(np.flatnonzero(column == 0.0175)[0]) == sent["tick"]


# ------------------------------------------------------------------------ history outside
def test_recent_answers_while_another_thread_holds_the_runtime_lock(runtimes):
    runtime = runtimes("balls")
    runtime.set_run(running=False)
    runtime.start()
    runtime.step(3000)
    held, release = threading.Event(), threading.Event()
    released = []

    def holder() -> None:
        with runtime._lock:
            held.set()
            release.wait(10)
        released.append(True)

    thread = threading.Thread(target=holder)
    thread.start()
    assert held.wait(10)
    seq, t, data, channels = runtime.recent(2.0)
    still_held = not released
    release.set()
    thread.join()
    assert still_held and len(seq) == 2000 and seq[-1] == 2999 and data.shape == (2000, len(channels))


def test_the_ring_reads_consecutive_samples_while_it_is_written():
    capacity = 3 * SampleRing.PIECE + 100  # a full read takes several pieces
    ring = SampleRing(capacity, ("seq", "neg"))
    stop = threading.Event()

    def writer() -> None:
        seq = 0
        while not stop.is_set():
            n = 700
            values = np.arange(seq, seq + n, dtype=float)
            ring.append(seq, SampleBlock(seq, values / 1000.0, np.column_stack([values, -values]), ("seq", "neg")))
            seq += n

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        reads = 0
        while reads < 200:
            seq, t, data = ring.latest(capacity)
            if len(seq):
                assert np.all(np.diff(seq) == 1)
                np.testing.assert_array_equal(data[:, 0], seq)
                np.testing.assert_array_equal(data[:, 1], -seq)
                reads += 1
    finally:
        stop.set()
        thread.join()


# ------------------------------------------------------------------------- split by bytes
def test_a_wide_batch_is_split_by_bytes():
    channels = tuple(f"ch/{k}" for k in range(65))
    rows = batch_rows(len(channels))
    assert rows == MAX_BATCH_BYTES // (24 * 66) and batch_rows(3) == 1000 and batch_rows(10**6) == 1
    rng = np.random.default_rng(0)
    block = SampleBlock(0, np.arange(1000) / 1000.0, rng.normal(size=(1000, 65)) * 1e-3, channels)
    batch = Batch("wide", "wide", "run", 0, block, dict.fromkeys(channels, "m"), 1000.0, 1.0)
    assert len(encode_state(batch)) > 1_000_000  # 1.5 MB in one message before
    pieces = split_batch(batch, rows)
    assert len(pieces) == -(-1000 // rows) and all(len(p.block) <= rows for p in pieces)
    assert all(len(encode_state(p)) < MAX_BATCH_BYTES for p in pieces)
    assert contiguous(pieces) and pieces[1].wall_t0 == pytest.approx(1000.0 + rows / 1000.0)
