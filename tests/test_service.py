"""The service as users touch it: real uvicorn on a free port, real zenoh on loopback."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import orjson
import pytest
import zenoh

from server.wire.session import zenoh_config
from tests.service import START_S, ServiceProcess, StateRecorder, TwinClock, assert_kept_time, free_port, last_csv_seq, port_is_free, wait_until


@pytest.fixture(scope="module")
def svc():
    with ServiceProcess(twin_id="svc") as service:
        yield service


@pytest.fixture
def recorder(svc):
    rec = StateRecorder(svc.zenoh_endpoint, svc.twin_id)
    wait_until(lambda: rec.messages)  # subscribed: the twin's frames arrive
    yield rec
    rec.close()


@pytest.fixture
def defaults_after(svc):
    """The shared twin back to its defaults after the test, even when it failed: no cascade."""
    yield
    assert svc.request("PUT", "/twin/run", {"running": True, "speed": 1})[0] == 200
    assert svc.request("PATCH", "/twin/settings", {"mode": "single", "setpoint.z1": 0.01761, "gains.k1": 125})[0] == 200


def test_rest_commands_reach_the_twin_at_the_next_tick_and_the_zenoh_stream(svc, recorder, defaults_after):
    status, receipt = svc.request("PUT", "/twin/setpoint", {"z1": 0.0175})
    assert status == 200 and receipt["settings"]["setpoint.z1"] == 0.0175
    tick = receipt["tick"]
    wait_until(lambda: svc.get("/twin/state")["seq"] > tick)
    assert svc.get("/twin/state")["channels"]["setpoint/z1"] == 0.0175
    setpoints = wait_until(lambda: (s := recorder.samples("setpoint/z1")) and max(s) > tick and s)
    # The live runtime's seq equals the simulator tick until a rig switch.
    assert setpoints[tick] == 0.0175 and setpoints.get(tick - 1, 0.01761) == 0.01761
    event = wait_until(lambda: [e for e in recorder.events if e["kind"] == "setpoint"])[-1]
    assert event["tick"] == tick and event["data"] == {"z1": 0.0175}

    status, receipt = svc.request("PATCH", "/twin/gains", {"k1": 110})
    assert status == 200
    wait_until(lambda: svc.get("/twin/state")["settings"]["gains.k1"] == 110.0)
    status, _ = svc.request("PUT", "/twin/mode", {"mode": "indirect"})
    assert status == 200
    wait_until(lambda: svc.get("/twin/state")["channels"]["mode"] == 1.0)
    modes = wait_until(lambda: [e for e in recorder.events if e["kind"] == "mode"])
    assert modes[-1]["data"] == {"value": "indirect"}


BAD_REQUESTS = [
    ("PUT", "/twin/setpoint", b'{"z1": NaN}', 422, "setpoint.z1", "finite"),
    ("PUT", "/twin/setpoint", b'{"z1": Infinity}', 422, "setpoint.z1", "finite"),
    ("PUT", "/twin/setpoint", b'{"z1": 0.5}', 422, "setpoint.z1", "outside"),
    ("PUT", "/twin/setpoint", b'{"z1": "0.017"}', 422, "setpoint.z1", "number"),
    ("PUT", "/twin/setpoint", b'{"z1": true}', 422, "setpoint.z1", "number"),
    ("PUT", "/twin/setpoint", b'{"zz": 0.017}', 422, "setpoint.zz", "unknown"),
    ("PUT", "/twin/setpoint", b'[0.017]', 422, "setpoint", "object"),
    ("PUT", "/twin/setpoint", b'{"z2": 0.035}', 409, "setpoint.z2", "indirect"),
    ("PUT", "/twin/setpoint", b'{not json', 422, "", ""),
    ("PATCH", "/twin/gains", b'{"k9": 1}', 422, "gains.k9", "unknown"),
    ("PATCH", "/twin/gains", b'{"k1": -5}', 422, "gains.k1", "outside"),
    ("PATCH", "/twin/gains", b'{"k1": null}', 422, "gains.k1", "number"),
    ("PATCH", "/twin/gains", b'{"k3": 0.1}', 409, "gains.k3", "indirect"),
    ("PUT", "/twin/mode", b'{"mode": "levitate"}', 422, "mode", "unknown mode"),
    ("PUT", "/twin/mode", b'{"mode": 1}', 422, "mode", "string"),
    ("PATCH", "/twin/params", b'{"sensor_noise_std_m": -1}', 422, "params.sensor_noise_std_m", "outside"),
    ("PATCH", "/twin/settings", b'{"gains.k1": 100, "gain.k2": 1}', 422, "gain.k2", "unknown setting"),
    ("POST", "/twin/disturbance", b'{"force/pm": 0.01, "duration_s": 5}', 422, "disturbance.duration_s", "outside"),
    ("POST", "/twin/disturbance", b'{"force/x": 0.01, "duration_s": 0.1}', 409, "disturbance.force/x", "rig 'lamstf' and 'angstrom'"),
    ("POST", "/twin/disturbance", b'{"force/q": 0.01, "duration_s": 0.1}', 422, "disturbance.force/q", "unknown"),
    ("PUT", "/twin/run", b'{"speed": 1000}', 422, "speed", "outside"),
    ("PUT", "/twin/run", b'{"speed": NaN}', 422, "speed", "finite"),
    ("PUT", "/twin/run", b'{"running": "yes"}', 422, "running", "boolean"),
    ("POST", "/twin/step", b'{"ticks": 5}', 409, "running", "pause"),
    ("POST", "/twin/step", b'{"ticks": 1' + b"0" * 400 + b"}", 422, "ticks", ""),
    ("PUT", "/twin/rig", b'{"rig": "hoverboard"}', 422, "rig", "unknown rig"),
    ("POST", "/experiments", b'{"duration_s": -1}', 422, "duration_s", ""),
    ("POST", "/experiments", b'{"duration_s": 1, "commands": [{"t": 0.5, "gains": {"k1": NaN}}]}', 422, "commands[0].gains.k1", "finite"),
    ("PUT", "/twin/setpoint", b'{"z1": 1' + b"0" * 400 + b"}", 422, "setpoint.z1", "too large"),
    ("PUT", "/twin/run", b'{"speed": 1' + b"0" * 400 + b"}", 422, "speed", "too large"),
    ("POST", "/twin/disturbance", b'{"force/pm": 0.01, "duration_s": 1' + b"0" * 400 + b"}", 422, "disturbance.duration_s", "too large"),
    ("POST", "/experiments", b'{"duration_s": 1' + b"0" * 400 + b"}", 422, "duration_s", "too large"),
    ("POST", "/experiments", b'{"duration_s": 1, "commands": [{"t": 1' + b"0" * 400 + b', "reset": true}]}', 422, "commands[0].t", "too large"),
    ("POST", "/experiments", b'{"rig": ["balls"], "duration_s": 1}', 422, "rig", "unknown rig"),
    ("POST", "/experiments", b'{"rig": "balls", "duration_s": 1, "seed": 1' + b"0" * 400 + b"}", 422, "seed", "integer"),
    ("GET", "/experiments/nope", None, 404, "experiment_id", "no experiment"),
    ("GET", "/experiments/nope/data", None, 404, "experiment_id", "no experiment"),
]


@pytest.mark.parametrize("method,path,raw,code,field,text", BAD_REQUESTS, ids=[f"{r[0]} {r[1]} {r[2]!r:.60}" for r in BAD_REQUESTS])
def test_each_error_returns_its_code_and_names_the_field(svc, method, path, raw, code, field, text):
    before = svc.get("/twin/state")["settings"]
    status, body = svc.request(method, path, raw=raw)
    assert status == code, body
    if field:
        assert body["field"] == field and field in body["detail"]
    assert text.lower() in json.dumps(body).lower()
    assert svc.get("/twin/state")["settings"] == before


def test_a_barrage_of_bad_requests_changes_nothing_and_the_twin_keeps_running(svc):
    before = svc.get("/twin")
    settings = svc.get("/twin/state")["settings"]
    codes = [svc.request(m, p, raw=r)[0] for _ in range(12) for m, p, r, *_ in BAD_REQUESTS]
    assert len(codes) > 300 and 500 not in codes
    after = svc.get("/twin")
    assert after["alive"] and after["running"] and after["sim_time_s"] > before["sim_time_s"]
    assert after["fault"] == ""
    assert svc.get("/twin/state")["settings"] == settings


def test_the_model_version_is_in_the_catalog_the_status_the_announcement_and_each_frame(svc, recorder):
    """A log says which physics produced it: the rig's model version (RigInfo.version) is served
    with its catalog, in GET /api/twin, in the twin's announcement and in every state message."""
    versions = {r["name"]: r["version"] for r in svc.get("/rigs")}
    assert set(versions) == {"balls", "lamstf", "angstrom"} and all(v for v in versions.values())
    status = svc.get("/twin")
    assert status["rig_version"] == versions[status["rig"]]
    announced = {t["twin_id"]: t for t in svc.get("/network")["twins"]}
    assert announced[status["twin_id"]]["rig_version"] == status["rig_version"]
    wait_until(lambda: len(recorder.messages) >= 2)
    with recorder.lock:
        assert {m["version"] for m in recorder.messages} == {status["rig_version"]}


JSON_TYPES = {"string": str, "integer": int, "number": (int, float), "boolean": bool, "array": list, "object": dict, "null": type(None)}


def schema_errors(value, schema, where="$"):
    """Where ``value`` breaks ``schema`` (the JSON Schema subset server.wire.schemas uses)."""
    types = schema.get("type", [])
    types = [types] if isinstance(types, str) else types
    if types and not any(isinstance(value, JSON_TYPES[t]) and not (t in ("integer", "number") and isinstance(value, bool))
                         for t in types):
        return [f"{where}: {value!r} is not {' or '.join(types)}"]
    errors = []
    if isinstance(value, dict):
        errors += [f"{where}: no {name}" for name in schema.get("required", []) if name not in value]
        for name, item in value.items():
            sub = schema.get("properties", {}).get(name, schema.get("additionalProperties"))
            if isinstance(sub, dict):
                errors += schema_errors(item, sub, f"{where}.{name}")
    if isinstance(value, list) and "items" in schema:
        errors += [e for i, item in enumerate(value) for e in schema_errors(item, schema["items"], f"{where}[{i}]")]
    if isinstance(value, int | float) and "minimum" in schema and value < schema["minimum"]:
        errors.append(f"{where}: {value} < {schema['minimum']}")
    return errors


def test_every_message_on_the_wire_matches_the_schema_io_spec_serves(svc, recorder):
    """state, events and info as a twin publishes them, against the JSON Schemas declared once in
    server.wire.schemas, which io/spec hands to a client in any language."""
    k1 = svc.get("/twin/state")["settings"]["gains.k1"]
    assert svc.request("PATCH", "/twin/gains", {"k1": k1})[0] == 200  # an event, and the twin as it was
    wait_until(lambda: recorder.messages and any(e["kind"] == "gains" for e in recorder.events))
    session = zenoh.open(zenoh_config(mode="client", connect=[svc.zenoh_endpoint]))
    try:
        spec = orjson.loads(next(iter(session.get("maglev/svc/io/spec", timeout=5))).ok.payload.to_bytes())
        info = orjson.loads(next(iter(session.get("maglev/svc/info", timeout=5))).ok.payload.to_bytes())
    finally:
        session.close()
    schemas = spec["schemas"]
    assert set(schemas) == {"state", "events", "info", "sensors", "actuators"}
    with recorder.lock:
        messages, events = list(recorder.messages), list(recorder.events)
    assert [e for m in messages for e in schema_errors(m, schemas["state"])] == []
    assert [e for m in events for e in schema_errors(m, schemas["events"])] == []
    assert schema_errors(info, schemas["info"]) == []
    assert schema_errors({"twin": 3}, schemas["events"])  # the checker does refuse what breaks a schema


def test_rigs_catalog_lists_channels_modes_gains_and_travel(svc):
    rigs = {r["name"]: r for r in svc.get("/rigs")}
    assert set(rigs) == {"balls", "lamstf", "angstrom"}
    balls = rigs["balls"]
    assert balls["tick_rate_hz"] == 1000.0
    assert {"name": "current/coil", "unit": "A"}.items() <= {**balls["channels"][12]}.items()
    single = balls["modes"][0]
    assert single["name"] == "single" and single["setpoints"][0]["min"] == pytest.approx(0.012)
    assert [g["name"] for g in single["gains"]] == ["i0", "k1", "k2"]
    lamstf = rigs["lamstf"]
    assert [m["name"] for m in lamstf["modes"]] == ["digital", "analog", "off", "external"] and lamstf["modes"][0]["shares"] == "analog"
    assert {"omega_z", "zeta_z", "p_z", "r_z", "roll_off"} <= {g["name"] for g in lamstf["modes"][0]["gains"]}


def test_zenoh_subscriber_receives_every_sample_for_10_s_snapshot_and_liveliness(svc):
    session = zenoh.open(zenoh_config(mode="client", connect=[svc.zenoh_endpoint]))
    try:
        seqs: list[tuple[int, int]] = []
        alive: list[str] = []
        sub = session.declare_subscriber("maglev/svc/state", lambda s: seqs.append(_span(s)))
        token_sub = session.liveliness().declare_subscriber("maglev/*", lambda s: alive.append(f"{s.kind}:{s.key_expr}"), history=True)
        wait_until(lambda: sum(b - a for a, b in list(seqs)) >= 10_000, timeout=60)  # 10 s at 1 kHz (longer on a loaded machine)
        sub.undeclare()
        spans = sorted(seqs)
        first, last = spans[0][0], spans[-1][1]
        received = sum(b - a for a, b in spans)
        assert received == last - first  # contiguous: no gap in seq
        assert all(spans[i][1] == spans[i + 1][0] for i in range(len(spans) - 1))
        replies = list(session.get("maglev/svc/snapshot", timeout=2.0))
        snapshot = orjson.loads(replies[0].ok.payload.to_bytes())
        assert snapshot["twin"] == "svc" and snapshot["seq"] >= last - 1 and "position/z1" in snapshot["channels"]
        assert any(a.endswith("maglev/svc") and "PUT" in a for a in alive)
        assert token_sub is not None
    finally:
        session.close()


def _span(sample: zenoh.Sample) -> tuple[int, int]:
    message = orjson.loads(sample.payload.to_bytes())
    return message["seq"], message["seq"] + len(message["t"])


def test_experiment_equals_simulate_sample_for_sample_while_the_live_twin_keeps_real_time(svc, tmp_path):
    schedule = {
        "rig": "balls", "duration_s": 20.0, "seed": 4,
        "settings": {"mode": "indirect"},
        "commands": [{"t": 3.0, "setpoint": {"z2": 0.0356}}, {"t": 6.0, "disturbance": {"force/target": 0.002, "duration_s": 0.05}},
                     {"t": 9.0, "gains": {"k1": 80}}, {"t": 12.0, "reset": True}],
    }
    start = TwinClock(svc.get)
    ids = []
    while time.monotonic() - start.answered < 4.0:  # keep the worker busy for a few seconds
        status, body = svc.request("POST", "/experiments", schedule)
        assert status == 202, body
        ids.append(body["id"])
        wait_until(lambda: svc.get(f"/experiments/{ids[-1]}")["status"] == "done")
    assert_kept_time(start, TwinClock(svc.get))  # the experiments ran in their own process
    summary = svc.get(f"/experiments/{ids[-1]}")
    assert summary["metrics"]["samples"] == 20000
    commands = [e["kind"] for e in summary["events"] if e["kind"] not in ("alarm", "fault")]
    assert commands == ["setpoint", "disturbance", "gains", "reset"]
    assert any(e["kind"] == "alarm" and "target_on_stand" in e["data"]["raised"] for e in summary["events"])
    status, csv_text = svc.request("GET", f"/experiments/{ids[-1]}/data")
    assert status == 200
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(schedule))
    out = tmp_path / "sim.csv"
    subprocess.run([sys.executable, "-m", "server", "simulate", "--schedule", str(path), "--out", str(out), "--quiet"], check=True)
    assert csv_text == out.read_text()  # sample for sample, bit for bit


def test_pause_step_and_speed_behave_as_documented(svc, defaults_after):
    assert svc.request("PUT", "/twin/run", {"running": False})[0] == 200
    time.sleep(0.1)
    paused = svc.get("/twin")
    time.sleep(0.3)
    assert svc.get("/twin")["tick"] == paused["tick"] and not paused["running"]
    status, stepped = svc.request("POST", "/twin/step", {"ticks": 25})
    assert status == 200 and stepped["tick"] == paused["tick"] + 25
    assert svc.get("/twin/state")["seq"] == paused["tick"] + 24
    assert svc.request("PUT", "/twin/run", {"running": True, "speed": 2.0})[0] == 200
    start = TwinClock(svc.get)
    time.sleep(3.0)  # long enough that speed 2 within the lag bound is more than speed 1 could make
    assert assert_kept_time(start, TwinClock(svc.get), speed=2.0) > 3.5
    assert svc.request("PUT", "/twin/run", {"speed": 1})[0] == 200


def test_a_token_guards_write_endpoints():
    with ServiceProcess("--token", "s3cret", "--no-zenoh", twin_id="tok") as service:
        status, body = service.request("PUT", "/twin/setpoint", {"z1": 0.0175})
        assert status == 401 and body["field"] == "authorization"
        assert service.request("GET", "/twin")[0] == 200  # reads stay open
        status, _ = service.request("PUT", "/twin/setpoint", {"z1": 0.0175}, headers={"Authorization": "Bearer s3cret"})
        assert status == 200


def test_non_loopback_host_requires_a_token():
    from server.settings import ServiceSettings

    assert ServiceSettings(host="127.0.0.1").resolved_token() is None
    # Loopback is 127.0.0.0/8, ::1 and localhost, as the README says: reachable from this machine only.
    assert all(ServiceSettings(host=h).resolved_token() is None for h in ("127.0.0.2", "::1", "localhost"))
    assert len(ServiceSettings(host="0.0.0.0").resolved_token()) > 16
    assert len(ServiceSettings(host="192.168.1.20").resolved_token()) > 16
    assert ServiceSettings(host="0.0.0.0", token="abc").resolved_token() == "abc"
    # Off loopback the dashboard stays on loopback unless asked (and then needs the token too).
    assert ServiceSettings(host="0.0.0.0").effective_dashboard_host == "127.0.0.1"
    assert ServiceSettings(host="0.0.0.0", dashboard_host="0.0.0.0").effective_dashboard_host == "0.0.0.0"
    assert ServiceSettings(host="127.0.0.1").effective_dashboard_host == "127.0.0.1"


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    if int(stat.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _gone(pid: int) -> bool:
    """Exited (a zombie waiting for init to reap it counts as exited)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _semaphores(pids: list[int]) -> set[str]:
    """The POSIX semaphores (``sem.mp-*`` in /dev/shm) that processes ``pids`` have mapped: theirs,
    not those of another process on the machine (another test's pool, another worker's)."""
    found = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/maps") as maps:
                found.update(line.rsplit("/", 1)[1].strip() for line in maps if "/dev/shm/sem.mp-" in line)
        except OSError:  # exited meanwhile
            pass
    return found


ORPHANS_GONE_S = 5.0
"""How soon the children of a killed service must be gone (issue 25: "no orphan after 5 s"). They
look for their parent every 0.5 s (``server.tools.pool_worker_init``)."""


def test_a_service_killed_with_sigkill_leaves_no_child_running():
    """``kill -9`` of serve runs no cleanup: its experiment worker, validator and the pool's
    resource tracker ran on under PID 1 (450-760 MB). Now the workers see that their parent is
    gone and exit, and the tracker follows once their ends of its pipe are closed."""
    service = ServiceProcess("--no-zenoh", twin_id="killed")
    with service:
        experiment = service.request("POST", "/experiments", {"rig": "balls", "duration_s": 0.5})[1]["id"]
        wait_until(lambda: service.get(f"/experiments/{experiment}")["status"] == "done")
        children = _children(service.process.pid)
        assert len(children) >= 2, children  # the worker and the validator, and the tracker
        service.process.kill()
        service.process.wait()
        killed = time.monotonic()
        wait_until(lambda: all(_gone(c) for c in children), START_S, lambda: f"children {[c for c in children if not _gone(c)]} to exit")
        gone_s = time.monotonic() - killed
    print(f"\n{len(children)} children gone {gone_s:.2f} s after the SIGKILL")
    assert gone_s < ORPHANS_GONE_S, gone_s


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_shuts_everything_down_and_leaves_nothing_behind(sig: int):
    """Ctrl-C, and SIGTERM as ``docker stop``, systemd and supervisors send it: exit code 0, no
    traceback, the ports free, every child process gone, none of its semaphores left in /dev/shm. How long it
    takes (the goal: within a second) is measured by ``tests/bench/bench_service.py``, not
    asserted here: on a loaded machine a clean exit may take longer, and is still clean."""
    service = ServiceProcess(twin_id="bye")
    with service:
        observer = zenoh.open(zenoh_config(mode="client", connect=[service.zenoh_endpoint]))
        try:
            tokens: list[str] = []
            observer.liveliness().declare_subscriber("maglev/bye", lambda s: tokens.append(str(s.kind)), history=True)
            wait_until(lambda: service.get("/twin")["tick"] > 100)
            # An experiment has run: its worker and the pool's resource tracker are there to stop.
            experiment = service.request("POST", "/experiments", {"rig": "balls", "duration_s": 0.5})[1]["id"]
            wait_until(lambda: service.get(f"/experiments/{experiment}")["status"] == "done")
            children = _children(service.process.pid)
            assert children
            semaphores = _semaphores([service.process.pid, *children])
            elapsed = service.stop(sig=sig)
            assert service.process.returncode == 0, service.stderr
            assert "Traceback" not in service.stderr
            for port in (service.api_port, service.zenoh_port):
                assert port_is_free(port)
            # Everything, its child processes too (issue 12: the pool's resource tracker used to
            # outlive it), and without the tracker's warnings about semaphores the fast exit left
            # behind (its stderr is the service's: read once the service has exited).
            wait_until(lambda: all(_gone(c) for c in children))
            # Nothing left in /dev/shm, and no "leaked semaphore" warning from the resource tracker:
            # it warned in 2 stops of 6 (issue 25, item 7) when a pool's dying thread ran a
            # semaphore's finalizer as the process exited (ExperimentManager's _release_semaphores).
            assert semaphores and not semaphores & set(os.listdir("/dev/shm"))
            assert "resource_tracker" not in service.stderr, service.stderr
            wait_until(lambda: any("DELETE" in t for t in tokens))
        finally:
            observer.close()
    assert math.isfinite(elapsed)


STALLED_SUBSCRIBER = r"""
import sys, time, zenoh
sys.path.insert(0, sys.argv[2])
from server.wire.session import zenoh_config
session = zenoh.open(zenoh_config(mode="client", connect=[sys.argv[1]]))
sub = session.declare_subscriber("maglev/svc/state", zenoh.handlers.FifoChannel(4))
print("ready", flush=True)
time.sleep(60)
"""


def test_a_stalled_subscriber_never_stalls_the_twin_nor_the_others(svc, recorder):
    import signal
    from pathlib import Path

    root = str(Path(__file__).resolve().parent.parent)
    stalled = subprocess.Popen([sys.executable, "-c", STALLED_SUBSCRIBER, svc.zenoh_endpoint, root], stdout=subprocess.PIPE, text=True)
    try:
        assert stalled.stdout.readline().strip() == "ready"
        stalled.send_signal(signal.SIGSTOP)  # frozen: its socket fills up
        start = TwinClock(svc.get)
        time.sleep(4.0)
        assert_kept_time(start, TwinClock(svc.get))
        spans = sorted((m["seq"], m["seq"] + len(m["t"])) for m in list(recorder.messages))
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))  # the healthy subscriber lost nothing
        assert spans[-1][1] - spans[0][0] >= 3500
    finally:
        stalled.kill()
        stalled.wait()


@pytest.mark.parametrize("args, flag", [
    (["--api-port", "70000"], "--api-port"),
    (["--viser-port", "0"], "--viser-port"),
    (["--api-port", "{busy}"], "--api-port"),
    (["--viser-port", "{busy}", "--no-zenoh"], "--viser-port"),  # viser itself would move to the next port, silently
    (["--zenoh-listen", "nonsense"], "--zenoh-listen"),
    (["--zenoh-listen", "tcp/127.0.0.1:{busy}"], "--zenoh-listen"),
    (["--zenoh-connect", "udp"], "--zenoh-connect"),
    (["--zenoh-config", "/nonexistent/zenoh.json5"], "--zenoh-config"),
    (["--twin-id", "lab/rig1"], "--twin-id"),
    (["--twin-id", "*"], "--twin-id"),
    (["--twin-id", "**"], "--twin-id"),
    (["--twin-id", ""], "--twin-id"),
    (["--host", "10.255.255.254"], "--host"),
])
def test_a_start_up_error_is_one_line_naming_the_flag_and_exit_code_2(args, flag):
    import socket

    with socket.socket() as busy:  # a port somebody else listens on
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        args = [a.replace("{busy}", str(port)) for a in args]
        if "--api-port" not in args:
            args += ["--api-port", str(free_port())]
        dashboard = [] if args[:2] == ["--viser-port", str(port)] else ["--no-dashboard"]
        done = subprocess.run([sys.executable, "-m", "server", "serve", *dashboard, *args], capture_output=True, text=True, timeout=START_S)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"maglev-twin: error: {flag}: "), done.stderr
    assert " at /" not in lines[0]  # zenoh's Rust source locations are not the user's business


def test_a_logger_frozen_then_thawed_reports_what_it_missed_as_gaps_while_the_twin_kept_time(svc, tmp_path):
    """A remote logger that stops reading (SIGSTOP) never slows the twin; thawed, it records what
    zenoh kept for it and reports anything it missed as seq gaps (a restarted one: test_logger)."""
    import signal

    out = tmp_path / "run.csv"
    logger = subprocess.Popen([sys.executable, "-m", "server", "log", "--connect", svc.zenoh_endpoint, "--key", "maglev/svc/**", "--out", str(out)],
                              stderr=subprocess.PIPE, text=True)
    try:
        first_row = wait_until(lambda: out.exists() and last_csv_seq(out) + 1) - 1
        wait_until(lambda: last_csv_seq(out) >= first_row + 1000)  # a second recorded before the freeze
        logger.send_signal(signal.SIGSTOP)
        start = TwinClock(svc.get)
        time.sleep(6.0)
        assert_kept_time(start, TwinClock(svc.get))
        logger.send_signal(signal.SIGCONT)
        thawed = svc.get("/twin/state")["seq"]
        wait_until(lambda: last_csv_seq(out) >= thawed + 2000, timeout=60)  # 2 s past the thaw written
        logger.send_signal(signal.SIGINT)
        _, stderr = logger.communicate(timeout=20)
    finally:
        if logger.poll() is None:
            logger.send_signal(signal.SIGCONT)
            logger.kill()
            logger.wait()
    # Whatever zenoh could not buffer for it (6 s fit in its queues here: nothing is lost) is
    # reported: the samples recorded and those reported missing add up to the seq span.
    summary = re.search(r"(\d+) samples in \d+ messages, \d+ events, (\d+) gap\(s\), (\d+) sample\(s\) missing", stderr)
    span = re.search(r"seq (\d+)-(\d+), \d+ samples", stderr)
    assert summary and span, stderr
    samples, gaps, missing = (int(g) for g in summary.groups())
    first, last = int(span.group(1)), int(span.group(2))
    assert samples + missing == last - first + 1, stderr
    assert samples >= 8_000, stderr  # the frozen 6 s and the 3 s around them (at 1 kHz)
    assert (gaps == 0) == (missing == 0) and stderr.count("gap: ") == gaps




def test_the_api_socket_is_tcp_so_that_each_connection_gets_tcp_nodelay():
    # asyncio sets TCP_NODELAY only on sockets whose proto is IPPROTO_TCP; without it a keep-alive
    # client waited ~40 ms per request (Nagle's algorithm against the delayed ACK; make bench).
    import socket

    from server.service import bind_api_socket

    sock = bind_api_socket("127.0.0.1", free_port())
    try:
        assert sock.proto == socket.IPPROTO_TCP and sock.type == socket.SOCK_STREAM
    finally:
        sock.close()
