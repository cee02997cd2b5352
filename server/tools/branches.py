"""Worker-process bodies of the live twin's history jobs (``server.live.timeline``), run and
stored by the experiment machinery (``server.tools.experiments``): a what-if branch from a
rebuilt state, and the replay of a timeline a rewind left."""

from __future__ import annotations

import time
from typing import Any

from server.tools.experiments import run_result
from twin import Simulator, make_rig
from twin.history import History, Queued


def run_what_if(rig: str, state: dict[str, Any], queued: Queued, n_ticks: int) -> dict[str, Any]:
    """Restore the checkpointed twin of ``rig``, queue its commands (the branch's settings among
    them, validated in the service) and run ``n_ticks`` ticks as fast as the machine allows."""
    started = time.perf_counter()
    sim = Simulator.restore(make_rig(rig), state)
    sim.requeue(queued)
    block = sim.run(n_ticks)
    return run_result(block, sim.pop_events(), sim, time.perf_counter() - started)


def replay_left(history: History, from_tick: int, to_tick: int) -> dict[str, Any]:
    """The samples of a timeline a rewind left, replayed from its history."""
    started = time.perf_counter()
    block, sim = history.replay(from_tick, to_tick)
    return run_result(block, sim.pop_events(), sim, time.perf_counter() - started)
