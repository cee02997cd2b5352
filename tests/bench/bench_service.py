"""The live service under load, measured in one 60 s run at 1x.

- real-time factor and frame lag p50/p99 (the runtime's own measurement, GET /api/twin);
- CPU time of the service process per simulated second;
- REST command-to-effect latency p50/p99: PUT /api/twin/setpoint until a zenoh subscriber in
  this process receives the first sample carrying the new setpoint;
- zenoh end-to-end latency p50/p99 (oldest sample of each message: due time to receipt) and
  sample loss, for three subscriber processes at the full controller rate.

- time from spawning ``serve`` to a ready twin (kernels compiled before the loop starts);
- REST GET /api/twin latency while a 100000-tick step runs (the step releases the lock between
  chunks);
- Ctrl-C to exit, with an experiment's worker pool to stop (the suite checks that the exit is
  clean, this measures how long it takes).

Goals (issue 3): lag p99 < one frame, no sample lost, REST p99 < 30 ms, zenoh p99 < 25 ms.
Goals (issue 7): REST p99 during a long step < 50 ms. Goal (issue 12): Ctrl-C exits within 1 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import orjson
import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from server.wire.session import zenoh_config
from tests.service import LoggerProcess, ServiceProcess, last_csv_seq  # noqa: E402

WINDOW_S = float(os.environ.get("BENCH_WINDOW_S", 60.0))

SUBSCRIBER = r"""
import sys, time, json, orjson, zenoh
sys.path.insert(0, sys.argv[3])
from server.wire.session import zenoh_config
session = zenoh.open(zenoh_config(mode="client", connect=[sys.argv[1]]))
spans, lat, newest, sizes = [], [], [], []
def on(sample):
    now = time.time()
    m = orjson.loads(sample.payload.to_bytes())
    n = len(m["t"])
    spans.append((m["seq"], m["seq"] + n))
    lat.append(now - m["wall_t0"])
    newest.append(now - m["wall_t0"] - (n - 1) / 1000.0)
    sizes.append(n)
try:
    sub = session.declare_subscriber("maglev/bench/state", on)
    print("ready", flush=True)
    time.sleep(float(sys.argv[2]))
    sub.undeclare()
finally:
    session.close()
spans.sort()
lost = sum(b[0] - a[1] for a, b in zip(spans, spans[1:]))
print(json.dumps({"samples": sum(b - a for a, b in spans), "lost": lost, "messages": len(spans),
                  "p50": sorted(lat)[len(lat) // 2], "p99": sorted(lat)[int(len(lat) * 0.99)],
                  "newest_p50": sorted(newest)[len(newest) // 2], "newest_p99": sorted(newest)[int(len(newest) * 0.99)],
                  "size_p99": sorted(sizes)[int(len(sizes) * 0.99)], "size_max": max(sizes)}))
"""


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure() -> dict:
    """Prints what the benchmark measures and returns it: ``{"answered_s", "rtf", "runtime_rtf",
    "overruns", "slips", "lag_p50_s", "lag_p99_s", "frame_s", "cpu_per_sim_s", "cpu_per_frame_s",
    "command_to_effect": {"n", "p50_s", "p99_s"}, "subscribers": [each subscriber's result],
    "step": {"n", "step_s", "p50_s", "p99_s"}}``."""
    root = os.path.join(os.path.dirname(__file__), "..", "..")
    spawned = time.perf_counter()
    with ServiceProcess(twin_id="bench") as svc:
        health = svc.get("/health")
        answered_s = time.perf_counter() - spawned
        print(f"serve answered in {answered_s:.2f} s, ready {health['ready']}, sim time then {health['sim_time_s']:.3f} s")
        subs = [
            subprocess.Popen([sys.executable, "-c", SUBSCRIBER, svc.zenoh_endpoint, str(WINDOW_S), root], stdout=subprocess.PIPE, text=True)
            for _ in range(3)
        ]
        for sub in subs:
            assert sub.stdout.readline().strip() == "ready"
        session = zenoh.open(zenoh_config(mode="client", connect=[svc.zenoh_endpoint]))
        seen: dict[float, float] = {}
        lock = threading.Lock()

        def on_state(sample: zenoh.Sample) -> None:
            now = time.perf_counter()
            setpoints = orjson.loads(sample.payload.to_bytes())["channels"]["setpoint/z1"]
            with lock:
                for value in set(setpoints):
                    seen.setdefault(value, now)

        try:
            probe = session.declare_subscriber("maglev/bench/state", on_state)
            time.sleep(0.5)
            start_status, start_wall, start_cpu = svc.get("/twin"), time.time(), cpu_seconds(svc.process.pid)
            rest_latency = []
            i = 0
            while time.time() - start_wall < WINDOW_S - 2:
                value = round(0.0170 + 0.001 * (i % 10) / 10 + 1e-7 * i, 10)  # a fresh value each time
                sent = time.perf_counter()
                status, _ = svc.request("PUT", "/twin/setpoint", {"z1": value})
                assert status == 200
                deadline = time.perf_counter() + 1.0
                while time.perf_counter() < deadline:
                    with lock:
                        if value in seen:
                            rest_latency.append(seen[value] - sent)
                            break
                    time.sleep(0.0005)
                i += 1
                time.sleep(0.2)
            time.sleep(max(0.0, WINDOW_S - (time.time() - start_wall)))
            end_status, end_wall, end_cpu = svc.get("/twin"), time.time(), cpu_seconds(svc.process.pid)
            probe.undeclare()
        finally:
            session.close()
        results = [json.loads(sub.communicate(timeout=30)[0].strip().splitlines()[-1]) for sub in subs]
        step_latency, step_s = rest_during_step(svc)
        experiment = svc.request("POST", "/experiments", {"rig": "balls", "duration_s": 0.5})[1]["id"]
        while svc.get(f"/experiments/{experiment}")["status"] != "done":
            time.sleep(0.05)
        logger_stop_s = logger_ctrl_c(svc)
        shutdown_s = svc.stop()

    sim_s = end_status["sim_time_s"] - start_status["sim_time_s"]
    rtf = sim_s / (end_wall - start_wall)
    frame = end_status["frame_s"]
    print(f"real-time factor {rtf:.4f} over {end_wall - start_wall:.1f} s (runtime's own: {end_status['realtime_factor']:.4f}); "
          f"overruns {end_status['overruns'] - start_status['overruns']}, slips {end_status['slips'] - start_status['slips']}")
    print(f"frame lag p50 {end_status['lag_p50_s'] * 1e3:.2f} ms, p99 {end_status['lag_p99_s'] * 1e3:.2f} ms "
          f"(frame {frame * 1e3:.0f} ms: p99/frame = {end_status['lag_p99_s'] / frame:.2f}; goal < 1)")
    print(f"CPU per simulated second {(end_cpu - start_cpu) / sim_s * 1e3:.1f} ms (service process, all threads, "
          f"with 4 zenoh subscribers and REST traffic); CPU per frame on the runtime thread {end_status['cpu_per_frame_s'] * 1e3:.3f} ms")
    lat = np.array(rest_latency)
    print(f"REST command-to-effect over {len(lat)} commands: p50 {np.percentile(lat, 50) * 1e3:.1f} ms, "
          f"p99 {np.percentile(lat, 99) * 1e3:.1f} ms (goal p99 < 30 ms: ratio {np.percentile(lat, 99) / 0.030:.2f})")
    for k, r in enumerate(results):
        print(f"zenoh subscriber {k + 1}: {r['samples']} samples in {r['messages']} messages, lost {r['lost']}, "
              f"latency of the oldest sample p50 {r['p50'] * 1e3:.1f} ms, p99 {r['p99'] * 1e3:.1f} ms (goal p99 < 25 ms: ratio {r['p99'] / 0.025:.2f}); "
              f"of the newest p50 {r['newest_p50'] * 1e3:.1f} ms, p99 {r['newest_p99'] * 1e3:.1f} ms; "
              f"samples per message p99 {r['size_p99']}, max {r['size_max']}")
    p99 = np.percentile(step_latency, 99)
    print(f"REST GET /twin during a 100000-tick step ({step_s:.2f} s): {len(step_latency)} requests, p50 "
          f"{np.percentile(step_latency, 50) * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms (goal p99 < 50 ms: ratio {p99 / 0.050:.2f})")
    print(f"Ctrl-C to exit (an experiment pool to stop) {shutdown_s:.2f} s (goal < 1 s: ratio {shutdown_s / 1.0:.2f})")
    print(f"Ctrl-C of a recording logger to its exit, summary written {logger_stop_s:.2f} s (goal < 2 s: ratio {logger_stop_s / 2.0:.2f})")
    return {
        "shutdown_s": shutdown_s, "logger_stop_s": logger_stop_s,
        "answered_s": answered_s, "rtf": rtf, "runtime_rtf": end_status["realtime_factor"],
        "overruns": end_status["overruns"] - start_status["overruns"], "slips": end_status["slips"] - start_status["slips"],
        "lag_p50_s": end_status["lag_p50_s"], "lag_p99_s": end_status["lag_p99_s"], "frame_s": frame,
        "cpu_per_sim_s": (end_cpu - start_cpu) / sim_s, "cpu_per_frame_s": end_status["cpu_per_frame_s"],
        "command_to_effect": {"n": len(lat), "p50_s": float(np.percentile(lat, 50)), "p99_s": float(np.percentile(lat, 99))},
        "subscribers": results,
        "step": {"n": len(step_latency), "step_s": step_s, "p50_s": float(np.percentile(step_latency, 50)), "p99_s": float(p99)},
    }


def logger_ctrl_c(svc: ServiceProcess) -> float:
    """Seconds from Ctrl-C to the exit of a ``maglev-twin log`` that has recorded a second of the
    live twin to CSV (the suite checks that it exits cleanly; this measures how fast)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.csv"
        with LoggerProcess(Path(tmp), "--connect", svc.zenoh_endpoint, "--out", str(out)) as logger:
            logger.wait_for(" -> ")
            first = svc.get("/twin/state")["seq"]
            while last_csv_seq(out) < first + 1000:  # a second on disk
                time.sleep(0.05)
            code, elapsed = logger.stop()
            assert code == 0, logger.stderr
    return elapsed


def main() -> None:
    measure()


def rest_during_step(svc: ServiceProcess) -> tuple[np.ndarray, float]:
    """Latencies of GET /twin while POST /twin/step runs 100000 ticks on the paused twin."""
    svc.request("PUT", "/twin/run", {"running": False})
    latency: list[float] = []
    done = threading.Event()
    elapsed = [0.0]

    def step() -> None:
        started = time.perf_counter()
        svc.request("POST", "/twin/step", {"ticks": 100_000})
        elapsed[0] = time.perf_counter() - started
        done.set()

    thread = threading.Thread(target=step)
    thread.start()
    while not done.is_set():
        sent = time.perf_counter()
        svc.get("/twin")
        latency.append(time.perf_counter() - sent)
    thread.join()
    svc.request("PUT", "/twin/run", {"running": True})
    return np.array(latency), elapsed[0]


if __name__ == "__main__":
    main()
