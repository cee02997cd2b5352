"""The live twin's history (``twin.history``): what recording it costs, and what a rewind costs.

Per rig (default seed, default ``HistoryLimits``: 600 s window, 200 MB, a checkpoint every 1 s),
``BENCH_HISTORY_S`` (600 s) of simulated time run as the live runtime runs it (``_advance``):
frames of 20 ms of simulated time (the fraction of a tick carried to the next frame, as the
pacer does), ``History.before_run`` / ``after_run`` around each ``Simulator.run``, and a user's
setpoint step every 10 s (the default mode's first setpoint, 10 % of the way to its maximum and
back). Prints:

- the recording: wall time of the run, the time in ``before_run`` / ``after_run`` over the time
  in ``Simulator.run``, ``History.bytes`` against ``max_bytes``, the checkpoints, the process's
  peak RSS growth (``ru_maxrss``: a later rig shows only what it adds beyond an earlier one's
  peak) and resident growth, and whether the window reaches back the whole run (up to 600 s);
- a rewind: ``History.rebuild`` 5 min back, 1 s back, just after a checkpoint and just before
  the next one (the worst case: it replays a checkpoint interval and a frame), median and max of
  ``REPEATS`` (each rebuilt twin's tick checked, and one rebuilt at the end bit for bit against
  the live twin); ``Simulator.checkpoint``'s time and pickled size;
- the worst rebuild over the live frame (20 ms): above 1, one rewind takes longer than a frame
  of the loop (the runtime rebuilds from a snapshot outside its lock, so the loop keeps going).

``python tests/bench/bench_history.py [RIG ...]`` (angstrom balls lamstf by default).
"""

from __future__ import annotations

import os
import pickle
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from twin import SetSetpoint, Simulator, make_rig
from twin.history import History

RIGS = ("angstrom", "balls", "lamstf")
RUN_S = float(os.environ.get("BENCH_HISTORY_S", 600.0))
FRAME_S = 0.02  # the runtime's frame at speed 1
COMMAND_S = 10.0
REPEATS = 7
MB = 1e6  # as serve --history-mb counts them


def resident_bytes() -> int:
    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def record(sim: Simulator, history: History, seconds: float) -> dict:
    """Run ``seconds`` of ``sim`` in frames, recorded in ``history``; the wall time of each part."""
    mode = sim.info.as_dict()
    axis = next(m for m in mode["modes"] if m["name"] == mode["default_mode"])["setpoints"][0]
    values = (axis["default"] + 0.1 * (axis["max"] - axis["default"]), axis["default"])
    rate = sim.info.tick_rate_hz
    total, every = round(seconds * rate), round(COMMAND_S * rate)
    carry, commands, frames, recording, running = 0.0, 0, 0, 0.0, 0.0
    started = time.perf_counter()
    while sim.tick < total:
        carry += FRAME_S * rate
        n = min(int(carry), total - sim.tick)
        carry -= n
        if sim.tick >= (commands + 1) * every:  # between frames, as a REST request lands
            sim.submit(SetSetpoint({axis["name"]: values[commands % 2]}))
            commands += 1
        first = sim.tick
        t0 = time.perf_counter()
        history.before_run(sim)
        t1 = time.perf_counter()
        sim.run(n)
        t2 = time.perf_counter()
        history.after_run(sim, first)
        recording += t1 - t0 + time.perf_counter() - t2
        running += t2 - t1
        frames += 1
    return {"wall_s": time.perf_counter() - started, "record_s": recording, "run_s": running, "commands": commands, "frames": frames}


def timed_rebuild(history: History, tick: int) -> tuple[float, float]:
    """Median and max wall time of ``REPEATS`` rebuilds of ``tick``, s."""
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        sim = history.rebuild(tick)
        times.append(time.perf_counter() - t0)
        assert sim.tick == tick, (sim.tick, tick)
    return statistics.median(times), max(times)


def measure_rig(name: str, seconds: float = RUN_S) -> dict:
    """Prints one rig's numbers and returns them (see the module doc)."""
    rig = make_rig(name)
    Simulator(rig).run(1)  # numba compiled or loaded before anything is timed or its memory counted
    sim, history = Simulator(rig, seed=0), History(rig)
    limits, rate = history.limits, sim.info.tick_rate_hz
    peak0, resident0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resident_bytes()
    run = record(sim, history, seconds)
    peak_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak0) / 1024  # kB on Linux
    resident_mb = (resident_bytes() - resident0) / MB
    info = history.describe()
    span_s = (history.end_tick - history.start_tick) / rate
    full = history.end_tick - history.start_tick >= round(min(seconds, limits.window_s) * rate)
    print(f"[{name}] {sim.tick / rate:.0f} s simulated ({rate:.2f} Hz, {sim.tick} ticks, {run['commands']} setpoint commands) "
          f"in {run['wall_s']:.1f} s wall ({sim.tick / rate / run['wall_s']:,.0f}x real time); recording "
          f"{run['record_s']:.3f} s = {run['record_s'] / run['run_s']:.2%} of the simulation's {run['run_s']:.1f} s "
          f"({run['record_s'] / run['frames'] * 1e6:.1f} us per frame of {run['frames']})")
    print(f"[{name}] history {history.bytes / MB:.2f} MB of {limits.max_bytes / MB:.0f} MB ({history.bytes / limits.max_bytes:.2%}), "
          f"{info['checkpoints']} checkpoints, {info['journal_entries']} journal entries; peak RSS +{peak_mb:.1f} MB, "
          f"resident +{resident_mb:.1f} MB; window {history.start_tick / rate:.2f} .. {history.end_tick / rate:.2f} s "
          f"({span_s:.2f} s): {'reaches back the whole run' if full else 'does NOT reach back the whole run'}")

    ticks = [c.tick for c in history._checkpoints]  # private: where the worst case lies
    back = max(history.start_tick, history.end_tick - round(300 * rate))
    k = min(max(0, int(np.searchsorted(ticks, back, side="right")) - 1), len(ticks) - 2)
    cases = {f"{(history.end_tick - back) / rate:.0f} s back": back, "1 s back": history.end_tick - round(rate),
             "just after a checkpoint": ticks[k] + 1, "just before the next": ticks[k + 1] - 1}
    rebuilds = {}
    for label, tick in cases.items():
        median, worst = timed_rebuild(history, tick)
        rebuilds[label] = {"tick": tick, "replayed_s": (tick - history.check(tick).tick) / rate, "median_s": median, "max_s": worst}
        print(f"[{name}] rebuild {label:24s} (replays {rebuilds[label]['replayed_s']:.3f} s): "
              f"median {median * 1e3:.1f} ms, max {worst * 1e3:.1f} ms (x{REPEATS}, tick checked)")
    exact = np.array_equal(history.rebuild(history.end_tick).state, sim.state)

    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        state = sim.checkpoint()
        times.append(time.perf_counter() - t0)
    size = len(pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))
    counted = history._checkpoints[-1].bytes  # private: the size the history counts for the last checkpoint
    worst = max(r["max_s"] for r in rebuilds.values())
    print(f"[{name}] checkpoint {statistics.median(times) * 1e3:.3f} ms (median of 50), {size / 1024:.1f} kB pickled "
          f"(the history counts {counted / 1024:.1f} kB for its last); rebuilt at the end bit for bit as the live twin: {'yes' if exact else 'NO'}")
    print(f"[{name}] worst rebuild / live frame ({FRAME_S * 1e3:.0f} ms): {worst / FRAME_S:.2f}")
    return {"rig": name, "sim_s": sim.tick / rate, **run, "bytes": history.bytes, "max_bytes": limits.max_bytes,
            "checkpoints": info["checkpoints"], "peak_rss_mb": peak_mb, "resident_mb": resident_mb, "window_s": span_s,
            "full_window": full, "rebuild": rebuilds, "exact": exact, "checkpoint_s": statistics.median(times),
            "checkpoint_bytes": size, "counted_bytes": counted, "rebuild_over_frame": worst / FRAME_S}


def measure(rigs: tuple[str, ...] = RIGS) -> dict:
    """Prints and returns ``{rig: measure_rig's dict}``."""
    return {name: measure_rig(name) for name in rigs}


def main() -> None:
    measure(tuple(sys.argv[1:]) or RIGS)


if __name__ == "__main__":
    main()
