"""A class hammering one twin (issue 12), bounded: per rig, a real ``maglev-twin serve`` with its
dashboard, 50 concurrent REST clients on keep-alive connections (reads and gain writes) for
``LOAD_S`` seconds while three zenoh subscribers and two dashboard websockets are connected. Every
request is answered (no 5xx, no refusal of a valid request), and no subscriber misses a sample
(``seq`` contiguous); the real-time factor through the load is reported, not asserted. ``make bench`` measures the same for longer and
reports the latencies (tests/bench/bench_live.py)."""

from __future__ import annotations

import http.client
import json
import threading
import time

import orjson
import pytest
import zenoh

from server.wire.session import zenoh_config
from tests.service import ServiceProcess, TwinClock, assert_kept_time, wait_until

LOAD_S = {"angstrom": 30.0, "balls": 10.0, "lamstf": 10.0}
"""The issue's 30 s on the rig that costs the most per simulated second (the Angstrom, 744 Hz
with its 22.3 kHz sensor chain); 10 s on the others keeps CI within its 15 minutes."""
CLIENTS = 50


def writable_gain(svc: ServiceProcess) -> tuple[str, float, float]:
    """A gain of the current mode that may be written, its value and the top of its range."""
    twin = svc.get("/twin")
    catalog = next(r for r in svc.get("/rigs") if r["name"] == twin["rig"])
    mode = next(m for m in catalog["modes"] if m["name"] == twin["mode"])
    gain = next(g for g in mode["gains"] if not g.get("derived"))
    return gain["name"], float(svc.get("/twin/state")["settings"][f"gains.{gain['name']}"]), float(gain["max"])


def dashboard_client(url: str, stop: threading.Event, received: list[int]) -> None:
    """A browser-less dashboard: viser's websocket, read as fast as it comes (the server pushes
    the scene, the GUI and the plots to every connected client)."""
    import viser
    from websockets.sync.client import connect

    with connect(url.replace("http://", "ws://"), open_timeout=20, max_size=None, subprotocols=[f"viser-v{viser.__version__}"]) as socket:
        while not stop.is_set():
            try:
                message = socket.recv(timeout=0.5)
            except TimeoutError:
                continue
            received[0] += len(message)


@pytest.mark.parametrize("rig", ["balls", "lamstf", "angstrom"])
def test_fifty_clients_three_subscribers_two_dashboards_every_request_answered_and_no_sample_lost(rig):
    with ServiceProcess("--rig", rig, twin_id=f"load-{rig}", dashboard=True) as svc:
        svc.wait_ready()
        gain, value, top = writable_gain(svc)
        values = [value, min(value * 1.001, top)]
        sessions = [zenoh.open(zenoh_config(mode="client", connect=[svc.zenoh_endpoint])) for _ in range(3)]
        spans: list[list[tuple[int, int]]] = [[] for _ in sessions]
        stop = threading.Event()
        dashboards = [([0], None) for _ in range(2)]
        threads = [threading.Thread(target=dashboard_client, args=(svc.viser_url, stop, d[0]), daemon=True) for d in dashboards]
        try:
            for k, session in enumerate(sessions):
                def record(sample: zenoh.Sample, out: list = spans[k]) -> None:
                    message = orjson.loads(sample.payload.to_bytes())
                    out.append((message["seq"], message["seq"] + len(message["t"])))

                session.declare_subscriber(f"maglev/load-{rig}/state", record)
            for thread in threads:
                thread.start()
            # the dashboards have their first scene, every subscriber its first frame
            wait_until(lambda: all(d[0][0] > 10_000 for d in dashboards) and all(spans), 60, "the dashboards' scenes and the first frames")
            before = TwinClock(svc.get)
            answers: list[tuple[int, int, float]] = []  # (client, status, latency s)
            errors: list[str] = []
            lock = threading.Lock()

            def client(k: int) -> None:
                connection = http.client.HTTPConnection("127.0.0.1", svc.api_port, timeout=10)
                end = time.time() + LOAD_S[rig]
                i = 0
                while time.time() < end:
                    i += 1
                    if i % 5 == 0:  # a fifth of the requests write a gain (a real change each time)
                        body = json.dumps({gain: values[(i // 5 + k) % 2]}).encode()
                        method, path, headers = "PATCH", "/api/twin/gains", {"Content-Type": "application/json"}
                    else:
                        body, method, path, headers = None, "GET", "/api/twin/state", {}
                    started = time.perf_counter()
                    try:
                        connection.request(method, path, body=body, headers=headers)
                        response = connection.getresponse()
                        response.read()
                        with lock:
                            answers.append((k, response.status, time.perf_counter() - started))
                    except Exception as error:  # an unanswered request
                        with lock:
                            errors.append(repr(error))
                        connection.close()
                        connection = http.client.HTTPConnection("127.0.0.1", svc.api_port, timeout=10)
                    time.sleep(0.05)
                connection.close()

            clients = [threading.Thread(target=client, args=(k,)) for k in range(CLIENTS)]
            for thread in clients:
                thread.start()
            for thread in clients:
                thread.join()
            after = TwinClock(svc.get)
            # the last frames reach the subscribers
            wait_until(lambda: all(received and max(b for _, b in list(received)) >= after.status["seq"] for received in spans), 30,
                       "every subscriber to reach the twin's seq at the end")
        finally:
            stop.set()
            for session in sessions:
                session.close()
        # Every request answered, none refused.
        assert not errors, errors[:5]
        statuses = {s for _, s, _ in answers}
        assert statuses == {200}, statuses
        assert {k for k, _, _ in answers} == set(range(CLIENTS))  # every client was served (its rate: make bench)
        # Whether the twin keeps real time through this load is a question of CPU: beside two hogs
        # and the rest of the suite, lamstf slipped once (make test-busy). make bench measures it
        # (bench_live: real-time factor, slips, REST p99); here it is reported, not asserted.
        advanced = after.status["sim_time_s"] - before.status["sim_time_s"]
        print(f"\n{rig}: simulated {advanced:.2f} s in {after.answered - before.sent:.2f} s of wall time, "
              f"slips {after.status['slips'] - before.status['slips']}, {len(answers)} requests answered")
        assert after.status["running"] and after.status["fault"] == ""
        # No sample lost by any subscriber over the load (seq contiguous from before to after).
        for received in spans:
            covered = sorted(s for s in received if s[0] >= before.status["seq"] and s[1] <= after.status["seq"])
            assert covered, "a subscriber received nothing"
            assert all(covered[i][1] == covered[i + 1][0] for i in range(len(covered) - 1)), "a gap in seq"
            assert covered[-1][1] - covered[0][0] >= 0.95 * (after.status["seq"] - before.status["seq"])
        assert all(d[0][0] > 10_000 for d in dashboards)  # both dashboards kept receiving
        for thread in threads:
            thread.join(2.0)


def _rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmRSS:"))


def test_fifty_concurrent_experiment_submissions_are_admitted_or_told_to_retry_and_the_api_keeps_answering():
    """The probe's flood (issue 25): 50 concurrent ``POST /api/experiments`` of 10,000 commands
    (419 kB) each. Before, each held an API thread while it waited on the one validator process:
    ``GET /api/twin`` went unanswered for 11.5-21.6 s, the loop slipped, RSS grew 240 MB. Now a
    few are admitted and the rest answered 503 with ``Retry-After`` at once; the API keeps
    answering (its latency is printed; bench figures are bench_service's), and the twin keeps time."""
    commands = [{"t": round(0.001 * (k + 1), 6), "setpoint": {"z1": 0.0175 + 0.0001 * (k % 2)}} for k in range(10_000)]
    body = json.dumps({"rig": "balls", "duration_s": 10.5, "commands": commands}).encode()
    assert 400_000 < len(body) < 1 << 20
    with ServiceProcess("--no-zenoh", twin_id="flood") as svc:
        svc.wait_ready()
        assert svc.request("POST", "/experiments", {"rig": "balls", "duration_s": 0.2})[0] == 202  # the pools up
        rss_before = _rss_bytes(svc.process.pid)
        before = TwinClock(svc.get)
        answers: list[tuple[int, str | None, dict]] = []
        latencies: list[float] = []
        flooding = threading.Event()

        def submit() -> None:
            connection = http.client.HTTPConnection("127.0.0.1", svc.api_port, timeout=120)
            try:
                connection.request("POST", "/api/experiments", body=body, headers={"Content-Type": "application/json"})
                response = connection.getresponse()
                answers.append((response.status, response.getheader("Retry-After"), json.loads(response.read())))
            finally:
                connection.close()

        def poll() -> None:
            while flooding.is_set():
                sent = time.monotonic()
                assert svc.request("GET", "/twin")[0] == 200
                latencies.append(time.monotonic() - sent)
                time.sleep(0.02)

        flooding.set()
        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        clients = [threading.Thread(target=submit) for _ in range(50)]
        for client in clients:
            client.start()
        for client in clients:
            client.join(180)
        flooding.clear()
        poller.join(30)
        after = TwinClock(svc.get)
        rss_after = _rss_bytes(svc.process.pid)
    statuses = sorted(status for status, _, _ in answers)
    assert len(answers) == 50 and set(statuses) <= {202, 503} and 202 in statuses, statuses
    for status, retry_after, reply in answers:
        if status == 503:
            assert reply["field"] == "experiments" and retry_after is not None and int(retry_after) >= 1, (retry_after, reply)
    latencies.sort()
    p99 = latencies[int(0.99 * (len(latencies) - 1))]
    print(f"\n50 submissions: {statuses.count(202)} admitted, {statuses.count(503)} told to retry; GET /api/twin meanwhile "
          f"{len(latencies)} polls, p50 {latencies[len(latencies) // 2] * 1e3:.0f} ms, p99 {p99 * 1e3:.0f} ms, max {latencies[-1] * 1e3:.0f} ms; "
          f"RSS {rss_before / 1e6:.0f} -> {rss_after / 1e6:.0f} MB")
    assert latencies[-1] < 5.0, "the API went unanswered (a starvation bound, not a speed: it was 11.5-21.6 s)"
    assert rss_after - rss_before < 150e6, (rss_before, rss_after)
    assert_kept_time(before, after)
