"""A zenoh network of twins on loopback, as a lab runs it across machines: a router
(``maglev-twin router``), twins on the three rigs joining it as clients, a logger elsewhere on
the network, ``maglev-twin ls`` and ``GET /api/network``; then the router killed and started
again while everything keeps running."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from server.wire.session import zenoh_config
from tests.service import REPO, START_S, LoggerProcess, RouterProcess, ServiceProcess, TwinClock, assert_kept_time, free_port, wait_until

RIGS = ("angstrom", "balls", "lamstf")
RESUME_WITHIN_S = 3.0
"""The issue's bound: telemetry back this soon after the router is. Wall time is the point here:
a client retries its connection on zenoh's own timers (``server.wire.session.RECONNECT``, at
most 1 s apart), not on the twin's clock."""


def ls(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "server", "ls", *args], capture_output=True, text=True, cwd=REPO, timeout=START_S)


def status(twin: ServiceProcess) -> dict[str, Any]:
    return twin.get("/twin")


class FirstSamples:
    """A fresh client of the router that notes when each twin's first state message arrives."""

    def __init__(self, endpoint: str) -> None:
        self.first: dict[str, float] = {}
        self._lock = threading.Lock()
        deadline = time.monotonic() + 10
        while True:  # the router may still be starting
            try:
                self.session = zenoh.open(zenoh_config(mode="client", connect=[endpoint]))
                break
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._sub = self.session.declare_subscriber("maglev/*/state", self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        twin = str(sample.key_expr).split("/")[1]
        with self._lock:
            self.first.setdefault(twin, time.monotonic())

    def wait_all(self, twins: tuple[str, ...], timeout: float) -> dict[str, float]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not set(twins) <= set(self.first):
            time.sleep(0.01)
        with self._lock:
            return dict(self.first)

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


def logger_summary(stderr: str) -> dict[str, dict[str, Any]]:
    """Per twin from the logger's summary: samples, gaps and the missing seq ranges."""
    twins: dict[str, dict[str, Any]] = defaultdict(lambda: {"ranges": []})
    for line in stderr.splitlines():
        if m := re.match(r"\s+twin (\S+): (\d+) samples in \d+ messages, \d+ events, (\d+) gap\(s\), (\d+) sample\(s\) missing", line):
            twins[m[1]].update(samples=int(m[2]), gaps=int(m[3]), missing=int(m[4]))
        elif m := re.match(r"\s+gap: twin (\S+) missing seq (\d+)(?:-(\d+))? \((\d+) samples?\)", line):
            twins[m[1]]["ranges"].append((int(m[2]), int(m[3] or m[2])))
    return dict(twins)


def test_twins_on_a_router_are_logged_listed_and_survive_a_router_restart(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "lab.csv"
    with LoggerProcess(tmp_path, "--connect", endpoint, "--out", str(out)) as logger:
        logger.wait_for("waiting for")  # a logger started before the network waits for it
        # One twin starts before the router: it runs, and publishes once the router is up.
        with ServiceProcess("--rig", "angstrom", twin_id="angstrom", connect=endpoint) as early:
            assert early.get("/network")["zenoh"] == "connecting"
            router = RouterProcess(tmp_path, "--listen", endpoint).__enter__()
            try:
                router.wait_for("listening on")
                with ServiceProcess("--rig", "balls", twin_id="balls", connect=endpoint, dashboard=True) as balls, \
                        ServiceProcess("--rig", "lamstf", twin_id="lamstf", connect=endpoint) as lamstf:
                    twins = {"angstrom": early, "balls": balls, "lamstf": lamstf}
                    for twin in twins.values():
                        twin.wait_ready()
                    _check_discovery(endpoint, twins)
                    router.wait_for("twin lamstf joined")
                    for name in twins:  # the logger records each twin through the router
                        logger.wait_for(f"twin {name}: run ")

                    # The router dies: every twin keeps its time, nothing stalls.
                    clocks = {name: TwinClock(t.get) for name, t in twins.items()}
                    before = {name: clock.status for name, clock in clocks.items()}
                    router.process.kill()
                    router.process.wait()
                    killed = time.monotonic()
                    time.sleep(2.0)
                    for name, twin in twins.items():
                        assert_kept_time(clocks[name], TwinClock(twin.get))  # no stall waiting on the router
                        # Its own network is now just itself.
                        assert [t["twin_id"] for t in twins[name].get("/network")["twins"]] == [name]

                    router = RouterProcess(tmp_path, "--listen", endpoint, name="router2").__enter__()
                    started = time.monotonic()
                    router.wait_for("listening on")
                    restarted = time.monotonic()  # the router is back (its process took restarted - started to start)
                    watcher = FirstSamples(endpoint)
                    try:
                        first = watcher.wait_all(tuple(twins), timeout=10)
                    finally:
                        watcher.close()
                    resumed = {name: first.get(name, float("inf")) - restarted for name in twins}
                    print(f"telemetry back after the router restart (s): {resumed}; outage {restarted - killed:.2f} s, "
                          f"of which {restarted - started:.2f} s the router's start-up")
                    assert all(delay < RESUME_WITHIN_S for delay in resumed.values()), resumed
                    wait_until(lambda: (r := ls("--connect", endpoint, "--json")).returncode == 0 and len(json.loads(r.stdout)) == 3,
                               60, "ls to list the three twins again", poll_s=0.2)
                    after = {name: status(t) for name, t in twins.items()}
            finally:
                router.__exit__()
        code, _ = logger.stop()
    assert code == 0
    summary = logger_summary(logger.stderr)
    files = {"angstrom": out, "balls": tmp_path / "lab.balls.csv", "lamstf": tmp_path / "lab.lamstf.csv"}
    for name in twins:
        assert after[name]["run"] == before[name]["run"], "the twin was not restarted"
        entry = summary[name]
        assert entry["gaps"] == len(entry["ranges"]), (name, logger.stderr)
        # Every gap reported is missing from the file, and nothing else is.
        recorded = np.array([int(line.split(",", 1)[0]) for line in files[name].read_text().splitlines() if line[:1].isdigit()])
        expected = np.arange(recorded[0], recorded[-1] + 1)
        for first, last in entry["ranges"]:
            expected = expected[(expected < first) | (expected > last)]
        assert np.array_equal(recorded, expected), (name, entry)
        # One gap is the outage: from about the kill (what the twin had computed but not yet
        # delivered through the router when it died is missing too: a frame on a quiet machine, 21
        # samples beside two hogs) to before the twin's seq once the network was back. Any other
        # is a loss the logger saw and reported: the twins publish with zenoh's DROP congestion
        # control, and a router or logger starved of CPU (load above 10 on 2 cores) lost 24-142
        # samples so; on a quiet machine there are none.
        in_flight = 0.5 * before[name]["seq"] / before[name]["sim_time_s"]  # samples in 0.5 s
        # (the longest gap around the kill: a loss just before it may lie in the same window)
        around = [r for r in entry["ranges"] if r[1] >= before[name]["seq"] - in_flight and r[0] < after[name]["seq"]]
        assert around, (name, entry, before[name], after[name])
        first_missing, last_missing = outage = max(around, key=lambda r: r[1] - r[0])
        if len(entry["ranges"]) > 1:
            print(f"{name}: samples lost under load besides the outage (reported as gaps): {sorted(set(entry['ranges']) - {outage})}, "
                  f"load {os.getloadavg()[0]:.1f}")
        assert before[name]["seq"] - in_flight <= first_missing <= last_missing < after[name]["seq"], (name, entry, before[name], after[name])
        rate = (after[name]["seq"] - before[name]["seq"]) / (after[name]["sim_time_s"] - before[name]["sim_time_s"])
        outage_s = (last_missing - first_missing + 1) / rate
        assert 1.5 < outage_s < (restarted - killed) + RESUME_WITHIN_S + 0.5, (name, outage_s)


def _check_discovery(endpoint: str, twins: dict[str, ServiceProcess]) -> None:
    """``ls`` (table and JSON) and ``GET /api/network`` on each twin list all three, with URLs."""
    listed = ls("--connect", endpoint, "--json")
    assert listed.returncode == 0, listed.stderr
    found = {t["twin_id"]: t for t in json.loads(listed.stdout)}
    assert set(found) == set(twins)
    for name, twin in twins.items():
        info = found[name]
        assert info["answered"] and info["rig"] == name and info["api_url"] == twin.api, info
        assert info["sim_time_s"] > 0 and info["realtime_factor"] > 0 and info["running"] is True, info
        assert info["dashboard_url"] == (twin.viser_url if name == "balls" else None), info
        assert info["token_required"] is False and info["zenoh"] == "connected"
        network = twin.get("/network")
        assert network["twin_id"] == name and network["zenoh"] == "connected"
        assert [t["twin_id"] for t in network["twins"]] == sorted(twins)
    table = ls("--connect", endpoint).stdout
    for name, twin in twins.items():
        assert re.search(rf"^{name}\s+{name}\s+\S+\s+[\d.]+ s\s+[\d.]+\s+running\s+{re.escape(twin.api)}", table, re.M), table


def test_ls_and_router_refuse_clearly(tmp_path: Path) -> None:
    nobody = f"tcp/127.0.0.1:{free_port()}"
    result = ls("--connect", nobody)
    assert result.returncode == 2 and "--connect: cannot reach" in result.stderr and "Traceback" not in result.stderr, result.stderr
    with RouterProcess(tmp_path, "--listen", nobody) as router:
        router.wait_for("listening on")
        assert ls("--connect", nobody).stdout.strip() == "no twins found"
        taken = subprocess.run([sys.executable, "-m", "server", "router", "--listen", nobody],
                               capture_output=True, text=True, cwd=REPO, timeout=START_S)
        assert taken.returncode == 2 and "--listen" in taken.stderr and "Traceback" not in taken.stderr, taken.stderr


def test_network_without_zenoh_is_the_twin_alone() -> None:
    with ServiceProcess("--no-zenoh", twin_id="solo") as twin:
        network = twin.get("/network")
    assert network["zenoh"] == "off"
    assert [(t["twin_id"], t["answered"], t["api_url"]) for t in network["twins"]] == [("solo", True, twin.api)]


def test_discover_lists_silent_and_duplicate_twins() -> None:
    """A token without an announcement is listed as not answering; one id used by two twins is
    flagged on both; the table says so."""
    from server.live.telemetry import Announcer
    from server.wire.discovery import discover, table
    from server.wire.keys import liveliness_key

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sessions = [zenoh.open(zenoh_config(listen=[endpoint])), zenoh.open(zenoh_config(connect=[endpoint]))]
    try:
        held = [
            Announcer(sessions[0], "twin-a", lambda: {"twin_id": "twin-a", "run": "r1", "rig": "balls", "running": True}),
            Announcer(sessions[1], "twin-a", lambda: {"twin_id": "twin-a", "run": "r2", "rig": "lamstf", "running": False}),
            sessions[0].liveliness().declare_token(liveliness_key("twin-a")),
            sessions[1].liveliness().declare_token(liveliness_key("silent")),
        ]
        time.sleep(0.2)
        started = time.perf_counter()
        found = discover(sessions[1], timeout_s=20.0)
        elapsed = time.perf_counter() - started
        assert [(t["twin_id"], t.get("run"), t["answered"], t.get("duplicate", False)) for t in found] == [
            ("silent", None, False, False), ("twin-a", "r1", True, True), ("twin-a", "r2", True, True)]
        assert elapsed < 10.0, elapsed  # the queries end when every twin has answered, not at the 20 s timeout
        text = table(found)
        assert "not answering" in text and text.count("(id used twice!)") == 2, text
        del held
    finally:
        for session in sessions:
            session.close()



def test_our_sessions_keep_zenohs_shared_memory_transport_for_large_frames(tmp_path: Path):
    """Between processes on one host, zenoh carries messages over 3 kB (a LAMSTF or Angstrom
    frame) through shared memory. Turning the transport off (tried this round, because its pool's
    segment outlives the process in /dev/shm) made test_load's subscribers lose samples under 50
    clients, in 2 of 2 full runs: it stays on, in our sessions and with a config file."""
    for config in (zenoh_config(listen=[f"tcp/127.0.0.1:{free_port()}"]), zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447"])):
        shared = json.loads(config.get_json("transport/shared_memory"))
        assert shared["enabled"] and shared["transport_optimization"]["enabled"], shared
    chosen = tmp_path / "client.json5"
    chosen.write_text('{ mode: "client" }')
    assert json.loads(zenoh_config(config_file=str(chosen)).get_json("transport/shared_memory"))["enabled"]
