"""Mode external (issue 14): an external controller in the loop over zenoh on loopback, the
example PD of eq. (2) (``server.tools.examples.balls_pd``) in its own process.

- lock-step: ``maglev-twin simulate --set mode=external --controller EP`` for ``LOCKSTEP_S`` of
  balls: ticks per second of wall time, and the round trip (sensors out -> actuators in) p50/p99;
- real time: a live ``serve`` at 1 kHz, switched to external with the PD connected, for
  ``REALTIME_S``: the replies accepted and missed (deadline 0.8 ms), the round trip p50/p99/max.

Goal: p99 under 1 ms, no miss at 1 kHz with the Python example on a quiet machine. Prints the
numbers of this one run. These are the real-time figures: the suite (tests/test_external.py)
checks what a reply does (accepted, refused, missed and held, lost after the timeout), not how
many a loaded machine lets through in time (beside two CPU hogs a prompt controller missed 211
of 1000 ticks at 0.8 ms).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.service import ServiceProcess, free_port, interrupt  # noqa: E402

LOCKSTEP_S = float(os.environ.get("BENCH_LOCKSTEP_S", 10.0))
REALTIME_S = float(os.environ.get("BENCH_REALTIME_S", 20.0))


def lockstep() -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.balls_pd", "--listen", endpoint, "--twin-id", "bench"],
                                  cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            started = time.perf_counter()
            run = subprocess.run([sys.executable, "-m", "server", "simulate", "--rig", "balls", "--duration", str(LOCKSTEP_S),
                                  "--set", "mode=external", "--controller", endpoint, "--twin-id", "bench", "--out", str(Path(tmp) / "x.csv")],
                                 cwd=ROOT, capture_output=True, text=True, check=True)
            wall = time.perf_counter() - started
    finally:
        interrupt(controller)
    m = re.search(r"written in ([\d.]+) s.*?(\d+) replies accepted, (\d+) missed.*?p50 (\d+) us, p99 (\d+) us", run.stderr, re.S)
    assert m, run.stderr
    run_s, accepted, missed, p50, p99 = float(m[1]), int(m[2]), int(m[3]), int(m[4]) * 1e-6, int(m[5]) * 1e-6
    ticks = round(LOCKSTEP_S * 1000)
    print(f"lock-step: {ticks} ticks in {run_s:.2f} s ({ticks / run_s:.0f} ticks/s; {wall:.1f} s with start-up), "
          f"{accepted} accepted, {missed} missed; round trip p50 {p50 * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us")
    return {"ticks": ticks, "run_s": run_s, "ticks_per_s": ticks / run_s, "accepted": accepted, "missed": missed, "rtt_p50_s": p50, "rtt_p99_s": p99}


def realtime() -> dict:
    with ServiceProcess(twin_id="bench") as twin:
        twin.wait_ready()
        time.sleep(1.0)
        twin.request("PUT", "/twin/mode", {"mode": "external"})
        controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.balls_pd", "--connect", twin.zenoh_endpoint, "--twin-id", "bench"],
                                      cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while not twin.get("/twin")["external"]["engaged"]:
                time.sleep(0.05)
            before = twin.get("/twin")["external"]
            time.sleep(REALTIME_S)
            after = twin.get("/twin")
        finally:
            interrupt(controller)
    ext = after["external"]
    accepted, missed = ext["accepted"] - before["accepted"], ext["missed"] - before["missed"]
    print(f"real time (1 kHz, deadline 0.8 ms, {REALTIME_S:g} s): {accepted} accepted, {missed} missed ({missed / max(1, accepted + missed):.2%}); "
          f"round trip p50 {ext['rtt_p50_s'] * 1e6:.0f} us, p99 {ext['rtt_p99_s'] * 1e6:.0f} us, max {ext['rtt_max_s'] * 1e6:.0f} us "
          f"(last {ext['round_trips']}); lag p99 {after['lag_p99_s'] * 1e3:.2f} ms, real-time factor {after['realtime_factor']:.4f}")
    return {"accepted": accepted, "missed": missed, "rtt_p50_s": ext["rtt_p50_s"], "rtt_p99_s": ext["rtt_p99_s"], "rtt_max_s": ext["rtt_max_s"],
            "lag_p99_s": after["lag_p99_s"], "rtf": after["realtime_factor"]}


def measure() -> dict:
    """Prints and returns ``{"lockstep": {...}, "realtime": {...}}`` (see the module doc)."""
    return {"lockstep": lockstep(), "realtime": realtime()}


def main() -> None:
    measure()


if __name__ == "__main__":
    main()
