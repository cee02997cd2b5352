"""The live service of each rig, from outside, as its users see it: ``maglev-twin serve --rig R``
(``tests/service.py``: 127.0.0.1, free ports, zenoh on a free tcp port, no dashboard) at 1x.

Per rig, one service, two phases after a 2 s settle:

1. ``quiet`` (``BENCH_QUIET_S``, 10 s): the twin and one zenoh subscriber only.
   - live loop lag p99: the runtime's own (``GET /api/twin`` ``lag_p99_s``: after each frame, how
     late its last tick was done against its due wall time; the runtime keeps the last 5000
     frames, 100 s, so this covers the service's life up to the end of the phase);
   - live loop CPU share: CPU time of the runtime thread (``maglev-runtime-*`` in
     /proc/<pid>/task/*/comm) over the phase's wall time, as a share of one core; also the
     whole service process's, and the runtime's own ``cpu_per_frame_s / frame_s``;
   - the real-time factor over the phase (simulated time / wall time, from ``GET /api/twin``).
2. ``load`` (``BENCH_LOAD_S``, 15 s): 50 REST clients (``BENCH_CLIENTS``) at once, each on its own
   keep-alive HTTP connection (threads in this process), each in a closed loop: a request, its
   answer, a think time drawn uniformly from 0..2x ``BENCH_THINK_S`` (0.1 s), next request. The
   mix: 70 % ``GET /api/twin/state``, 10 % ``GET /api/twin``, 20 % ``PATCH /api/twin/gains``
   (the first non-derived gain of the rig's current mode, alternating between its value and
   that value x 1.001, so that every write is a real change and none unsettles the rig).
   - REST latency p50/p99: request sent to answer read (all requests of the phase);
   - unanswered (a connection error or no answer within 5 s) and 5xx answers, counted; 4xx
     too (there should be none);
   - meanwhile the loop's lag and CPU and zenoh, as in the quiet phase.

zenoh: a subscriber in its own process (``client`` mode, connected to the service's loopback
endpoint, multicast scouting off: ``server.wire.session.zenoh_config``) on ``maglev/<id>/state``
records for each message its receipt time (``time.time()``), ``seq``, the number of samples,
``wall_t0`` (the Unix time the first sample was due), the span of ``t`` and ``speed``.
- latency of a message: receipt minus the due time of its oldest sample (``wall_t0``; the 20 ms
  framing is part of it), p50/p99 over the phase's messages; of its newest sample too;
- loss: the samples the service published during the phase (``seq`` in ``GET /api/twin`` at
  the phase's start and end) that never reached the subscriber (``seq`` numbers samples
  without gaps), as a count and a share.

Before the quiet phase (during the settle): ``GET /api/health`` ten times back to back on one
keep-alive connection, and ten times 0.15 s apart (medians): a server socket without TCP_NODELAY
shows as ~40 ms back to back (Nagle's algorithm waiting for the client's delayed ACK).

The load generator shares the machine's cores with the service: on 2 cores the REST numbers
include this process's own Python, as a client on the same machine would.
"""

from __future__ import annotations

import http.client
import json
import os
import random
import subprocess
import sys
import threading
import time
from collections import defaultdict

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from tests.service import ServiceProcess, thread_cpu  # noqa: E402

RIGS = ("balls", "lamstf", "angstrom")
SETTLE_S = 2.0
QUIET_S = float(os.environ.get("BENCH_QUIET_S", 10.0))
LOAD_S = float(os.environ.get("BENCH_LOAD_S", 15.0))
CLIENTS = int(os.environ.get("BENCH_CLIENTS", 50))
THINK_S = float(os.environ.get("BENCH_THINK_S", 0.1))
TIMEOUT_S = 5.0
TICK = os.sysconf("SC_CLK_TCK")

SUBSCRIBER = r"""
import json, sys, time, orjson, zenoh
sys.path.insert(0, sys.argv[3])
from server.wire.session import zenoh_config
session = zenoh.open(zenoh_config(mode="client", connect=[sys.argv[1]]))
rows = []
def on(sample):
    now = time.time()
    m = orjson.loads(sample.payload.to_bytes())
    t = m["t"]
    rows.append((now, m["seq"], len(t), m["wall_t0"], t[-1] - t[0], m["speed"]))
try:
    sub = session.declare_subscriber(sys.argv[2], on)
    print("ready", flush=True)
    sys.stdin.read()  # until the parent closes our stdin
    sub.undeclare()
finally:
    session.close()
print(json.dumps(rows))
"""


def process_cpu(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime, every thread


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


class Window:
    """The service's own status, its threads' CPU and the wall clock at a phase's start and end."""

    def __init__(self, svc: ServiceProcess) -> None:
        self.svc = svc
        self.start = self._snap()
        self.end: dict | None = None

    def _snap(self) -> dict:
        pid = self.svc.process.pid
        return {"wall": time.time(), "status": self.svc.get("/twin"), "threads": thread_cpu(pid), "cpu": process_cpu(pid)}

    def close(self) -> dict:
        self.end = self._snap()
        a, b = self.start, self.end
        wall = b["wall"] - a["wall"]

        def share(prefix: str) -> float:
            return sum(b["threads"].get(k, 0.0) - a["threads"].get(k, 0.0) for k in b["threads"] if k.startswith(prefix)) / wall

        s0, s1 = a["status"], b["status"]
        return {
            "wall_s": wall, "t0": a["wall"], "t1": b["wall"], "seq0": s0["seq"], "seq1": s1["seq"],
            "rtf": (s1["sim_time_s"] - s0["sim_time_s"]) / wall,
            "lag_p50_s": s1["lag_p50_s"], "lag_p99_s": s1["lag_p99_s"], "frame_s": s1["frame_s"],
            "loop_cpu_share": share("maglev-runti"), "process_cpu_share": (b["cpu"] - a["cpu"]) / wall,
            "runtime_cpu_per_frame_s": s1["cpu_per_frame_s"], "frame_budget_s": s1["frame_budget_s"],
            "overruns": s1["overruns"] - s0["overruns"], "slips": s1["slips"] - s0["slips"],
            "frames": s1["frames"] - s0["frames"], "fault": s1["fault"],
        }


def zenoh_stats(rows: list, window: dict) -> dict:
    """Latency and loss of the messages carrying the window's samples (seq in [seq0, seq1))."""
    seq0, seq1 = window["seq0"], window["seq1"]
    mine = [r for r in rows if r[1] < seq1 and r[1] + r[2] > seq0]
    oldest = [r[0] - r[3] for r in mine]
    newest = [r[0] - r[3] - (r[4] / r[5] if r[5] else 0.0) for r in mine]
    received = set()
    for r in mine:
        received.update(range(max(r[1], seq0), min(r[1] + r[2], seq1)))
    published = seq1 - seq0
    lost = published - len(received)
    return {
        "messages": len(mine), "published": published, "lost": lost, "loss": lost / published if published else float("nan"),
        "p50_s": percentile(oldest, 50), "p99_s": percentile(oldest, 99),
        "newest_p50_s": percentile(newest, 50), "newest_p99_s": percentile(newest, 99),
        "samples_per_message": published / len(mine) if mine else float("nan"),
    }


def keep_alive_latency(svc: ServiceProcess, n: int = 10, pause_s: float = 0.15) -> dict:
    """Median latency of ``GET /api/health`` on one keep-alive connection, the requests back to
    back and ``pause_s`` apart. Far apart, they differ by nothing; a server socket without
    TCP_NODELAY makes each back-to-back one wait for the client's delayed ACK (~40 ms on Linux)."""
    out = {}
    for label, pause in (("back_to_back_s", 0.0), ("paused_s", pause_s)):
        conn = http.client.HTTPConnection("127.0.0.1", svc.api_port, timeout=TIMEOUT_S)
        latency = []
        for _ in range(n + 1):
            sent = time.perf_counter()
            conn.request("GET", "/api/health")
            conn.getresponse().read()
            latency.append(time.perf_counter() - sent)
            time.sleep(pause)
        conn.close()
        out[label] = percentile(latency[1:], 50)  # the first one opens the connection
    return out


def writable_gain(svc: ServiceProcess, rig: str) -> tuple[str, float, float, float]:
    """(name, value now, min, max) of the first non-derived gain of the rig's current mode."""
    catalog = next(r for r in svc.get("/rigs") if r["name"] == rig)
    settings = svc.get("/twin/state")["settings"]
    mode = next(m for m in catalog["modes"] if m["name"] == settings["mode"])
    specs = {g["name"]: g for g in mode["gains"]}
    for dotted, value in settings.items():
        group, _, name = dotted.partition(".")
        if group == "gains" and name in specs and not specs[name].get("derived") and specs[name].get("kind", "float") == "float":
            spec = specs[name]
            return name, float(value), float(spec["min"]), float(spec["max"])
    raise RuntimeError(f"rig {rig}: no writable gain in {sorted(settings)}")


def rest_load(svc: ServiceProcess, rig: str, seconds: float, clients: int, think_s: float) -> dict:
    """``clients`` closed-loop clients for ``seconds``: latencies per request kind, failures."""
    gain, value, low, high = writable_gain(svc, rig)
    values = [value, min(high, max(low, value * 1.001 if value else (high - low) * 1e-3 + low))]
    port = svc.api_port
    stop = threading.Event()
    lock = threading.Lock()
    latency: dict[str, list[float]] = defaultdict(list)
    counts: dict[str, int] = defaultdict(int)
    codes: dict[int, int] = defaultdict(int)
    start_barrier = threading.Barrier(clients + 1)

    def client(k: int) -> None:
        rng = random.Random(k)
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=TIMEOUT_S)
        mine: dict[str, list[float]] = defaultdict(list)
        my_counts: dict[str, int] = defaultdict(int)
        my_codes: dict[int, int] = defaultdict(int)
        flip = k % 2
        start_barrier.wait()
        time.sleep(rng.uniform(0.0, 2 * think_s))  # spread the first requests
        while not stop.is_set():
            r = rng.random()
            if r < 0.7:
                kind, method, path, body = "GET /api/twin/state", "GET", "/api/twin/state", None
            elif r < 0.8:
                kind, method, path, body = "GET /api/twin", "GET", "/api/twin", None
            else:
                flip ^= 1
                kind, method, path, body = "PATCH /api/twin/gains", "PATCH", "/api/twin/gains", json.dumps({gain: values[flip]}).encode()
            sent = time.perf_counter()
            try:
                conn.request(method, path, body=body, headers={"Content-Type": "application/json"} if body else {})
                response = conn.getresponse()
                response.read()
                elapsed = time.perf_counter() - sent
                my_codes[response.status] += 1
                mine[kind].append(elapsed)
                if response.status >= 500:
                    my_counts["5xx"] += 1
                elif response.status >= 400:
                    my_counts["4xx"] += 1
            except (OSError, http.client.HTTPException):
                my_counts["unanswered"] += 1
                conn.close()
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=TIMEOUT_S)
            time.sleep(rng.uniform(0.0, 2 * think_s))
        conn.close()
        with lock:
            for key, items in mine.items():
                latency[key].extend(items)
            for key, n in my_counts.items():
                counts[key] += n
            for key, n in my_codes.items():
                codes[key] += n

    threads = [threading.Thread(target=client, args=(k,), daemon=True) for k in range(clients)]
    for thread in threads:
        thread.start()
    start_barrier.wait()
    started = time.perf_counter()
    time.sleep(seconds)
    stop.set()
    for thread in threads:
        thread.join(TIMEOUT_S + 2 * think_s + 1.0)
    wall = time.perf_counter() - started
    every = [x for items in latency.values() for x in items]
    answered = len(every)
    return {
        "clients": clients, "think_s": think_s, "gain": gain, "requests": answered + counts["unanswered"],
        "answered": answered, "unanswered": counts["unanswered"], "5xx": counts["5xx"], "4xx": counts["4xx"],
        "codes": dict(codes), "rate_per_s": answered / wall,
        "p50_s": percentile(every, 50), "p99_s": percentile(every, 99), "max_s": max(every, default=float("nan")),
        "by_kind": {k: {"n": len(v), "p50_s": percentile(v, 50), "p99_s": percentile(v, 99)} for k, v in sorted(latency.items())},
    }


def measure_rig(rig: str, quiet_s: float = QUIET_S, load_s: float = LOAD_S, clients: int = CLIENTS, think_s: float = THINK_S) -> dict:
    root = os.path.join(os.path.dirname(__file__), "..", "..")
    twin_id = f"live-{rig}"
    spawned = time.perf_counter()
    with ServiceProcess("--rig", rig, twin_id=twin_id) as svc:
        deadline = time.time() + 120
        while not svc.get("/health")["ready"]:
            if time.time() > deadline:
                raise RuntimeError(f"serve --rig {rig} not ready in 120 s")
            time.sleep(0.1)
        ready_s = time.perf_counter() - spawned
        sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, svc.zenoh_endpoint, f"maglev/{twin_id}/state", root],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            if sub.stdout.readline().strip() != "ready":
                raise RuntimeError("zenoh subscriber did not start")
            settle_end = time.time() + SETTLE_S
            keep_alive = keep_alive_latency(svc)
            time.sleep(max(0.0, settle_end - time.time()))
            quiet = Window(svc)
            time.sleep(quiet_s)
            quiet_w = quiet.close()
            load = Window(svc)
            rest = rest_load(svc, rig, load_s, clients, think_s)
            load_w = load.close()
            time.sleep(0.5)  # the last frames reach the subscriber
            out, _ = sub.communicate(input="", timeout=30)
        finally:
            if sub.poll() is None:
                sub.kill()
                sub.wait()
        rows = json.loads(out.strip().splitlines()[-1])
    return {
        "rig": rig, "ready_s": ready_s, "keep_alive": keep_alive,
        "quiet": {**quiet_w, "zenoh": zenoh_stats(rows, quiet_w)},
        "load": {**load_w, "zenoh": zenoh_stats(rows, load_w), "rest": rest},
    }


def ms(x: float) -> str:
    return f"{x * 1e3:.1f} ms"


def print_rig(r: dict) -> None:
    rig, q, lo = r["rig"], r["quiet"], r["load"]
    rest = lo["rest"]
    ka = r["keep_alive"]
    print(f"[{rig}] serve ready in {r['ready_s']:.1f} s; GET /api/health on one keep-alive connection: median "
          f"{ms(ka['back_to_back_s'])} back to back, {ms(ka['paused_s'])} 0.15 s apart")
    for name, w in (("quiet", q), ("load", lo)):
        z = w["zenoh"]
        print(f"[{rig}] {name} {w['wall_s']:.1f} s: RTF {w['rtf']:.4f}; loop lag p50 {ms(w['lag_p50_s'])}, p99 {ms(w['lag_p99_s'])} "
              f"(runtime's own, its last 5000 frames; frame {ms(w['frame_s'])}); loop thread CPU {w['loop_cpu_share']:.1%} of a core "
              f"(runtime's own per frame: {w['runtime_cpu_per_frame_s'] / w['frame_s']:.1%}), service process {w['process_cpu_share']:.1%}; "
              f"overruns {w['overruns']} in {w['frames']} frames, slips {w['slips']}" + (f"; FAULT {w['fault']}" if w["fault"] else ""))
        print(f"[{rig}] {name} zenoh: {z['messages']} messages, {z['published']} samples published, lost {z['lost']} ({z['loss']:.2%}); "
              f"oldest sample due -> received p50 {ms(z['p50_s'])}, p99 {ms(z['p99_s'])}; newest p50 {ms(z['newest_p50_s'])}, "
              f"p99 {ms(z['newest_p99_s'])}")
    print(f"[{rig}] REST, {rest['clients']} clients (think 0..{2 * rest['think_s']:g} s, gain {rest['gain']}): {rest['answered']} answered "
          f"({rest['rate_per_s']:.0f}/s), unanswered {rest['unanswered']}, 5xx {rest['5xx']}, 4xx {rest['4xx']}; "
          f"p50 {ms(rest['p50_s'])}, p99 {ms(rest['p99_s'])}, max {ms(rest['max_s'])}; "
          + ", ".join(f"{k} (n {v['n']}) p50 {ms(v['p50_s'])} p99 {ms(v['p99_s'])}" for k, v in rest["by_kind"].items()))


def measure(rigs: tuple[str, ...] = RIGS) -> dict:
    """Every rig in turn; prints each as it is measured. Returns ``{rig: measure_rig(rig)}``."""
    out = {}
    for rig in rigs:
        out[rig] = measure_rig(rig)
        print_rig(out[rig])
    return out


def main() -> None:
    measure(tuple(sys.argv[1:]) or RIGS)


if __name__ == "__main__":
    main()
