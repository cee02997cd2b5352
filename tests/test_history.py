"""``twin.history``: every rig's past rebuilt bit for bit at any tick of the window, from
checkpoints and the journal; mode external's spans refused; the window and the budget kept."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from twin import ConflictError, Disturb, Reset, SetGains, SetMode, SetSetpoint, Simulator, make_rig
from twin.history import History, HistoryLimits

RIGS = ("balls", "lamstf", "angstrom")


def commands_of(rig: str) -> list:
    """Commands a user sends: a setpoint step, a gain change, a disturbance pulse and a reset."""
    info = make_rig(rig).info.as_dict()
    mode = next(m for m in info["modes"] if m["name"] == info["default_mode"])
    setpoint, gain, push = mode["setpoints"][0], mode["gains"][0], info["disturbances"][0]
    target = setpoint["default"] + 0.1 * (setpoint["max"] - setpoint["default"])
    return [SetSetpoint({setpoint["name"]: target}), SetGains({gain["name"]: gain["default"] * 1.2}),
            Disturb({push["name"]: push["default"]}, 0.05), Reset()]


def live_run(rig: str, seconds: float, limits: HistoryLimits | None = None) -> tuple[History, np.ndarray, Simulator]:
    """A run cut into frames of uneven length, as the live loop cuts it, with commands between
    some of them; its History recorded as the runtime records it. Returns the history, every
    sample and the simulator at the end."""
    sim = Simulator(make_rig(rig), seed=3)
    history = History(sim.rig, limits or HistoryLimits(checkpoint_s=0.25))
    frames = np.random.default_rng(1).integers(1, 40, size=100_000)
    commands = commands_of(rig)
    ticks = round(seconds * sim.info.tick_rate_hz)
    rows = []
    k = 0
    while sim.tick < ticks:
        if k % 25 == 7 and commands:
            sim.submit(commands.pop(0))
        history.before_run(sim)
        first = sim.tick
        rows.append(sim.run(int(min(frames[k], ticks - sim.tick))).data)
        history.after_run(sim, first)
        k += 1
    history.before_run(sim)
    return history, np.concatenate(rows), sim


@pytest.mark.parametrize("rig", RIGS)
def test_any_tick_of_the_window_rebuilds_bit_for_bit_and_runs_on_as_the_twin_did(rig):
    history, rows, sim = live_run(rig, 3.0)
    end = sim.tick
    for tick in (0, 1, end // 3, end // 2 + 7, end - 1, end):
        samples, at_end = history.replay(tick, end) if tick < end else (None, history.rebuild(tick))
        if samples is not None:
            np.testing.assert_array_equal(samples.data, rows[tick:end], err_msg=f"{rig}: replay from tick {tick}")
        np.testing.assert_array_equal(at_end.state, sim.state)
        assert at_end.tick == sim.tick and at_end.settings == sim.settings
    last_command = history.describe()["journal_entries"] and max(tick for tick, _, _ in history._journal)
    after = (last_command + end) // 2  # no command after it: the rebuilt twin alone runs on as the twin did
    np.testing.assert_array_equal(history.rebuild(after).run(end - after).data, rows[after:end])


def test_a_rebuild_replays_at_most_one_checkpoint_interval():
    history, _, sim = live_run("balls", 5.0, HistoryLimits(checkpoint_s=0.5))
    assert history.describe()["checkpoints"] >= 9
    start = history.check(sim.tick - 3)
    assert sim.tick - 3 - start.tick <= 500


def test_the_window_and_the_budget_drop_the_oldest_checkpoints():
    history, _, sim = live_run("balls", 6.0, HistoryLimits(window_s=2.0, checkpoint_s=0.5))
    assert history.start_tick == sim.tick - 2000
    with pytest.raises(ConflictError, match="outside the history window") as refused:
        history.rebuild(sim.tick - 2500)
    assert refused.value.field == "t_s"
    tight, _, _ = live_run("balls", 6.0, HistoryLimits(max_bytes=20_000, checkpoint_s=0.5))
    assert tight.bytes <= 20_000 + tight.describe()["bytes"] // max(1, tight.describe()["checkpoints"])
    assert tight.start_tick > 0


def test_mode_external_spans_are_refused_and_the_time_after_a_reset_rebuilds():
    sim = Simulator(make_rig("balls"), seed=0)
    history = History(sim.rig, HistoryLimits(checkpoint_s=0.2))

    def run(n):
        history.before_run(sim)
        first = sim.tick
        block = sim.run(n)
        history.after_run(sim, first)
        return block

    run(500)
    sim.submit(SetMode("external"))
    run(500)  # nobody answers: the fallback holds the plant, the span is opaque
    sim.submit(SetMode("single"))
    run(300)
    with pytest.raises(ConflictError, match="mode external"):
        history.rebuild(1100)
    sim.submit(Reset())
    run(300)
    later = run(400)
    np.testing.assert_array_equal(history.replay(1700, 2000)[0].data, later.data[100:])
    assert history.rebuild(400).tick == 400  # before the external span: rebuilt


def test_a_cut_keeps_the_timeline_that_went_on_and_a_history_pickles_for_a_worker():
    history, rows, sim = live_run("lamstf", 2.0)
    later = history.cut(800)
    assert history.end_tick == 800 and later.end_tick == sim.tick
    np.testing.assert_array_equal(later.replay(800, sim.tick)[0].data, rows[800:])
    copy = pickle.loads(pickle.dumps(later))
    np.testing.assert_array_equal(copy.replay(1000, 1200)[0].data, rows[1000:1200])
    with pytest.raises(ConflictError):
        history.rebuild(900)


def test_commands_applied_inside_a_run_in_mode_external_leave_that_run_opaque():
    """In mode external the runtime releases its lock while the controller's reply is awaited,
    so commands apply inside the run, where no journal sees them: a reset and a mode switch
    landing there leave the whole run refused, not rebuilt wrong (a review found it rebuilt)."""
    sim = Simulator(make_rig("balls"), seed=0)
    history = History(sim.rig, HistoryLimits(checkpoint_s=0.2))
    history.before_run(sim)
    sim.run(1000)
    history.after_run(sim, 0)
    sim.submit(SetMode("external"))

    def exchange(tick, _t, _sensors):
        if tick == 1200:  # a user's reset and mode switch, while the reply is awaited
            sim.submit(Reset())
            sim.submit(SetMode("single"))
        return None

    history.before_run(sim)
    sim.run(500, exchange)
    history.after_run(sim, 1000)
    assert sim.external is None and sim.settings.mode == "single"
    with pytest.raises(ConflictError, match="mode external"):
        history.rebuild(1400)
    assert history.rebuild(1000).tick == 1000
    later = history.cut(1000)  # the timeline left keeps only from the last checkpoint at or before the cut on
    assert [c.tick for c in later._checkpoints][:1] == [1000]
