"""The Runtime in-process: pacing, the command path, the ring buffer, listeners, clean stop."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from server.live.runtime import Runtime
from server.wire.messages import batch_rows
from server.wire.ring import SampleRing
from tests.service import TwinClock, assert_kept_time
from twin import ConflictError, SampleBlock, SetSetpoint, Simulator, ValidationError, make_rig


class Collector:
    def __init__(self) -> None:
        self.batches = []
        self.events = []

    def on_samples(self, batch) -> None:
        self.batches.append(batch)

    def on_event(self, event) -> None:
        self.events.append(event)


class Broken:
    def on_samples(self, batch) -> None:
        raise RuntimeError("listener bug")

    def on_event(self, event) -> None:
        raise RuntimeError("listener bug")


@pytest.fixture
def runtime():
    before = set(threading.enumerate())
    rt = Runtime(twin_id="unit")
    yield rt
    rt.stop()
    time.sleep(0.05)
    assert set(threading.enumerate()) <= before  # no thread left behind


def test_runtime_keeps_real_time_and_numbers_samples_without_gaps(runtime):
    collector = Collector()
    runtime.add_listener(Broken())  # a failing listener must not stop the twin or the others
    runtime.add_listener(collector)
    runtime.start()
    start = TwinClock(lambda _: runtime.status())
    time.sleep(1.5)
    assert_kept_time(start, TwinClock(lambda _: runtime.status()))
    assert runtime.status()["alive"]
    # (lag and overrun targets are measured by tests/bench/bench_service.py, not asserted here)
    batches = list(collector.batches)  # one snapshot: the twin keeps running
    seqs = [(b.seq, len(b.block)) for b in batches]
    assert all(a + n == b for (a, n), (b, _) in zip(seqs, seqs[1:]))
    # With no command sent, the live trace is the batch trace.
    total = sum(n for _, n in seqs)
    offline = Simulator(make_rig("balls")).run(total)
    live = SampleBlock.concatenate([b.block for b in batches])
    np.testing.assert_array_equal(live.data, offline.data)


def test_commands_are_validated_and_apply_at_the_next_tick(runtime):
    collector = Collector()
    runtime.add_listener(collector)
    runtime.start()
    time.sleep(0.2)
    with pytest.raises(ValidationError):
        runtime.submit(SetSetpoint({"z1": float("nan")}))
    receipt = runtime.submit(SetSetpoint({"z1": 0.0175}))
    time.sleep(0.2)
    live = SampleBlock.concatenate([b.block for b in collector.batches])
    column = live.column("setpoint/z1")
    first = int(np.flatnonzero(column == 0.0175)[0])
    assert live.seq + first == receipt["tick"]
    # the run's start (what a recording needs to simulate it again), then the one command accepted
    assert [e["kind"] for e in collector.events] == ["start", "setpoint"] and collector.events[1]["tick"] == receipt["tick"]
    assert collector.events[0]["data"] == {"rig": "balls", "version": runtime.info.version, "seed": 0, "settings": {}}


def test_pause_step_speed_and_rig_switch(runtime):
    runtime.start()
    time.sleep(0.1)
    with pytest.raises(ConflictError):
        runtime.step(3)
    runtime.set_run(running=False)
    tick = runtime.status()["tick"]
    time.sleep(0.2)
    assert runtime.status()["tick"] == tick
    runtime.step(7)
    assert runtime.status()["tick"] == tick + 7
    with pytest.raises(ValidationError):
        runtime.step(0)
    with pytest.raises(ValidationError):
        runtime.set_run(speed=0.0)
    runtime.set_run(running=True, speed=3.0)
    start = TwinClock(lambda _: runtime.status())
    time.sleep(1.0)
    assert assert_kept_time(start, TwinClock(lambda _: runtime.status()), speed=3.0) > 1.5  # more than speed 1 could make
    seq = runtime.status()["seq"]
    runtime.switch_rig("balls")
    time.sleep(0.1)
    status = runtime.status()
    assert status["seq"] > seq and status["sim_time_s"] < 0.5  # new twin from t = 0, seq goes on


def test_ring_buffer_is_bounded_and_returns_the_latest_samples():
    ring = SampleRing(100, ("a", "b"))
    for k in range(7):
        n = 40
        t = np.arange(k * n, (k + 1) * n) / 1000.0
        ring.append(k * n, SampleBlock(k * n, t, np.column_stack([t, -t]), ("a", "b")))
    seq, t, data = ring.latest(1000)
    assert len(seq) == 100 and seq[-1] == 279 and seq[0] == 180
    np.testing.assert_array_equal(data[:, 0], t)


def test_a_rewind_drops_the_rings_samples_from_the_branch_point_and_the_next_follow_the_last_kept():
    """After a rewind to t, the samples from t on leave the ring (the plots go on from there);
    those appended next carry on the seq and follow the last sample kept, wrapped or not."""
    ring = SampleRing(100, ("a",))
    dt = 1e-3
    for start in range(0, 150, 30):  # wrapped: holds ticks 50..149
        ring.append(start, SampleBlock(start, np.arange(start, start + 30) * dt, np.arange(start, start + 30.0)[:, None], ("a",)))
    assert ring.drop_from(120 * dt) == 30
    seq, t, _ = ring.latest(1000)
    assert len(seq) == 70 and t[-1] == 119 * dt and seq[-1] == 119 and seq[0] == 50  # none of the dropped ones come back as the oldest
    ring.append(150, SampleBlock(120, np.arange(120, 140) * dt, np.zeros((20, 1)), ("a",)))  # the new run segment, seq counting on
    seq, t, _ = ring.latest(1000)
    assert np.all(np.diff(t) > 0) and t[-1] == 139 * dt and seq[-1] == 169 and len(seq) == 90
    assert ring.drop_from(0.0) == 90 and len(ring) == 0  # a rewind to the start: nothing before it
    assert ring.drop_from(1.0) == 0


def test_a_long_step_reaches_listeners_in_bounded_batches(runtime):
    collector = Collector()
    runtime.add_listener(collector)
    runtime.set_run(running=False)
    runtime.start()
    runtime.step(2500)
    rows = batch_rows(len(runtime.info.channel_names))  # 15 channels: 520 samples, ~200 kB of JSON
    sizes = [len(b.block) for b in collector.batches]
    assert sum(sizes) == 2500 and max(sizes) <= rows and len(sizes) == -(-2500 // rows)
    assert [b.seq for b in collector.batches] == list(np.cumsum([0, *sizes[:-1]]))
    assert collector.batches[1].block.t_s[0] == pytest.approx(sizes[0] / 1000.0)


def test_run_requests_that_change_nothing_do_not_disturb_the_pacing(runtime):
    runtime.start()
    time.sleep(0.1)
    anchor = (runtime.pacer.anchor_wall, runtime.pacer.anchor_tick)
    hammered = time.perf_counter()
    while time.perf_counter() - hammered < 1.0:
        runtime.set_run(running=True)  # already running: a no-op, hammered
        runtime.set_run(speed=1.0)
    assert (runtime.pacer.anchor_wall, runtime.pacer.anchor_tick) == anchor  # never re-anchored: no time lost
    assert [e for e in runtime._pending_events if e["kind"] == "run"] == []


def test_concurrent_steps_reach_listeners_in_seq_order(runtime):
    class Slow(Collector):
        def on_samples(self, batch) -> None:
            time.sleep(0.0005)  # like a zenoh put: releases the GIL
            super().on_samples(batch)

    slow = Slow()
    runtime.add_listener(slow)
    runtime.set_run(running=False)
    runtime.start()
    workers = [threading.Thread(target=lambda: [runtime.step(300) for _ in range(20)]) for _ in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    seqs = [b.seq for b in slow.batches]
    assert seqs == sorted(seqs) and len(seqs) == 80
    assert all(b.seq + len(b.block) == c.seq for b, c in zip(slow.batches, slow.batches[1:]))


def test_a_slow_listener_never_blocks_commands_or_reads(runtime):
    class SlowReader(Collector):
        def on_samples(self, batch) -> None:
            time.sleep(0.3)
            super().on_samples(batch)

    runtime.add_listener(SlowReader())
    runtime.set_run(running=False)
    runtime.start()
    stepper = threading.Thread(target=lambda: [runtime.step(10) for _ in range(3)])
    stepper.start()
    time.sleep(0.1)
    started = time.perf_counter()
    runtime.status()
    runtime.submit(SetSetpoint({"z1": 0.0175}))
    assert time.perf_counter() - started < 0.1  # not waiting for the listener
    stepper.join()


def test_stored_experiment_results_are_bounded_by_bytes_oldest_first():
    from server.tools.experiments import ExperimentManager

    manager = ExperimentManager(max_stored_bytes=1)  # every result is bigger: only the newest stays
    try:
        ids = []
        for _ in range(3):
            experiment = manager.submit({"rig": "balls", "duration_s": 0.2})
            manager.wait(experiment.id, timeout=60)
            assert experiment.status == "done" and experiment.csv().split(b"\n", 2)[2].startswith(b"seq,t [s],")
            ids.append(experiment.id)
        assert [e["id"] for e in manager.list()] == ids[-1:]
        assert manager.get(ids[-1]).metrics["samples"] == 200
    finally:
        manager.stop()
