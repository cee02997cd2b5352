"""Mode ``external``: the twin as the plant of a controller elsewhere (issue 14).

The example PD over real zenoh in lock-step against the built-in controller (bit for bit), the
reply rules of ``twin.external`` (refused replies never reach the plant), and the real-time
transport: a deadline held, misses counted with the output held, a lost controller's fallback."""

from __future__ import annotations

import csv
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import orjson
import pytest
import zenoh

from server.live.external_io import ZenohIO, spec_of
from server.tools.controller import Controller
from server.wire.session import zenoh_config
from tests.service import REPO, free_port, interrupt, port_is_free, wait_until
from twin import Reset, Simulator, make_rig
from twin.external import LOCKSTEP, LOST, REALTIME, ExternalLoop, ExternalTiming


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as handle:
        rows = [row for row in csv.reader(handle) if not row[0].startswith("#")]
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def test_lockstep_with_the_example_pd_reproduces_the_built_in_controller_bit_for_bit(tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    simulate = [sys.executable, "-m", "server", "simulate", "--rig", "balls", "--duration", "3", "--seed", "7",
                "--set", "setpoint.z1=0.0172", "--quiet"]
    subprocess.run([*simulate, "--out", str(tmp_path / "own.csv")], check=True, cwd=REPO, timeout=120)
    controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.balls_pd", "--listen", endpoint, "--twin-id", "pd"],
                                  cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: not port_is_free(port) or controller.poll() is not None, 60, "the PD to listen")
        run = subprocess.run([*simulate, "--set", "mode=external", "--controller", endpoint, "--twin-id", "pd",
                              "--out", str(tmp_path / "external.csv")], capture_output=True, text=True, cwd=REPO, timeout=120)
        assert run.returncode == 0, run.stderr
    finally:
        interrupt(controller)
    own, external = read_csv(tmp_path / "own.csv"), read_csv(tmp_path / "external.csv")
    assert own.keys() == external.keys() and len(own["t [s]"]) == 3000
    for name in own:
        if name.startswith("mode"):
            assert np.all(own[name] == 0) and np.all(external[name] == 2)  # single, external
        else:
            np.testing.assert_array_equal(own[name], external[name], err_msg=name)


# ------------------------------------------------------------------------------------- replies
def loop(timeout_s: float = 0.05) -> ExternalLoop:
    return ExternalLoop(make_rig("balls").external, 0.001, ExternalTiming(timeout_s=timeout_s))


@pytest.mark.parametrize("reply, reason", [
    ({"tick": 4, "actuators": [0.3]}, "tick"),
    ({"tick": 5, "actuators": [0.3, 0.1]}, "length"),
    ({"tick": 5, "actuators": [float("nan")]}, "value"),
    ({"tick": 5, "actuators": ["0.3"]}, "value"),
    ({"tick": 5, "actuators": [True]}, "value"),
    ({"tick": 5, "actuators": [1.5]}, "range"),
    ({"tick": 5, "actuators": [-0.1]}, "range"),
    ({"tick": True, "actuators": [0.3]}, "tick"),
    ("not an object", "format"),
])
def test_a_bad_reply_is_refused_counted_and_never_reaches_the_plant(reply: object, reason: str) -> None:
    external = loop()
    assert list(external.take(4, {"tick": 4, "actuators": [0.25]})) == [0.25]
    assert list(external.take(5, reply)) == [0.25]  # held
    assert external.refused == {reason: 1} and external.missed == 1 and external.accepted == 1
    assert reason in external.last_refusal


def test_misses_hold_raise_late_and_a_silence_past_the_timeout_is_lost() -> None:
    external = loop(timeout_s=0.05)
    external.take(0, {"tick": 0, "actuators": [0.3]})
    for tick in range(1, 20):
        assert list(external.take(tick, None)) == [0.3]
    assert external.late and not external.lost
    for tick in range(20, 60):
        external.take(tick, None)
    assert external.lost and 50 <= external.missed <= 51  # 50 ms of 1 ms ticks; none counted once lost
    assert loop().take(0, LOST) is not None and loop().lost is False


def test_a_lost_controller_hands_the_pm_to_the_built_in_pd_bumplessly_and_reset_recovers() -> None:
    sim = Simulator(make_rig("balls"), seed=1)
    sim.external_timing = ExternalTiming(timeout_s=0.05)
    sim.run_for(1.0)  # the PD holds the PM at its reference
    sim.submit_settings({"mode": "external"})
    pd = _pd_from(sim)
    sim.run(500, lambda tick, t, sensors: {"tick": tick, "actuators": pd(sensors)})
    assert sim.settings.mode == "external" and sim.faults == []
    block = sim.run(300)  # nobody answers: the last current held for the 50 ms timeout, then the PD again
    assert sim.settings.mode == "single" and "controller_lost" in sim.faults and "stopped answering" in sim.fault
    z1 = block.column("position/z1")
    # 50 ms of a held current let the unstable PM drift 2.6 mm; the PD catches it and holds it again
    assert sim.faults == ["controller_lost"] and abs(z1[-1] - 0.01761) < 1e-4, (sim.faults, z1[-1])
    assert "controller_late" not in sim.alarms  # the fallback holds the PM: nothing is late any more
    kinds = [(e.kind, e.data.get("raised")) for e in sim.pop_events()]
    assert ("fault", ["controller_lost"]) in kinds and ("mode", None) in kinds
    sim.submit(Reset())
    sim.run(10)
    assert sim.faults == [] and sim.external is None


def _pd_from(sim: Simulator):
    """The example PD fed from a running twin's settings and state (its filter memory)."""
    from server.tools.examples.balls_pd import BallsPD

    pd = BallsPD()
    pd.on_spec(spec_of(sim))
    state = dict(zip(sim.rig.state_names, sim.state))
    pd.previous, pd.velocity = state["zm1_prev"], state["v1_est"]
    return lambda sensors: list(pd.control(0.0, sensors))


# --------------------------------------------------------------------------------- real time
class Sleepy(Controller):
    """The example PD that sleeps ``sleep_s`` on every ``every``-th tick."""

    def __init__(self, sleep_s: float = 0.0, every: int = 0) -> None:
        from server.tools.examples.balls_pd import BallsPD

        self.pd = BallsPD()
        self.sleep_s, self.every, self.ticks = sleep_s, every, 0

    def on_spec(self, spec):
        self.pd.on_spec(spec)

    def control(self, t, sensors):
        self.ticks += 1
        if self.every and self.ticks % self.every == 0:
            time.sleep(self.sleep_s)
        return self.pd.control(t, sensors)


def realtime_run(controller: Controller, seconds: float, *, kill_after_s: float | None = None,
                 timeout_s: float | None = None, period_s: float = 0.001) -> tuple[Simulator, ZenohIO, list[float]]:
    """A twin in external mode against ``controller`` in a thread, one 1 ms tick every ``period_s``
    of wall time (1 ms: 1 kHz, speed 1; 10 ms: speed 0.1) with a deadline of 0.8 of it, the
    controller lost after ``timeout_s`` of simulated time without an accepted reply (None: the
    rig's, 20 ms). ``seconds`` and ``kill_after_s`` are simulated time."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    sim = Simulator(make_rig("balls"), seed=2, settings={"mode": "external"})
    sim.external_timing = ExternalTiming(timeout_s=timeout_s)
    io = ZenohIO(session, "rt", lambda: spec_of(sim), timing=REALTIME, deadline_s=0.8 * period_s)
    stop = threading.Event()
    thread = threading.Thread(target=controller.run, args=([endpoint], "rt"), kwargs={"stop": stop}, daemon=True)
    thread.start()
    late: list[float] = []
    try:
        assert io.wait_for_controller(10)
        start = time.perf_counter()
        for k in range(int(seconds * 1000)):
            due = start + k * period_s
            while time.perf_counter() < due:
                pass
            late.append(time.perf_counter() - due)
            sim.run(1, io.exchange)
            if kill_after_s is not None and k == int(kill_after_s * 1000):
                stop.set()
                thread.join(2)
    finally:
        stop.set()
        thread.join(2)
        io.close()
        session.close()
    return sim, io, late


def test_realtime_a_prompt_controller_drives_the_plant_a_sleepy_one_misses_and_is_held() -> None:
    """Real time (wall-clock deadlines are the point of this transport): a prompt controller's
    replies are accepted tick by tick and each round trip is measured; a sleepy one's late ticks
    are misses, its command held, its late replies counted as stale, and it is not lost.

    How many ticks a prompt controller misses at 1 kHz (none on a quiet machine) is a figure of
    the machine's load, measured by ``tests/bench/bench_external.py`` (goal: no miss, p99 < 1 ms),
    not asserted here: beside two CPU hogs it missed 211 of 1000, and in another run 619, after
    which the drifting PM made the PD ask for currents beyond the range (207 replies refused).
    At 1 kHz the sleepy one was even lost there (741 misses: no accepted reply for 0.5 s). So both
    run at speed 0.1 (8 ms deadlines, still wall-clock ones), as the live test does, and the sleepy
    one naps 30 ms every 25th tick. The timeouts are longer than the rig's (0.5-1 s of simulated
    time) so that a loaded machine's stall cannot lose the controller: losing it is the next
    test's."""
    sim, io, _ = realtime_run(Sleepy(), 0.5, timeout_s=1.0, period_s=0.01)
    stats = sim.external.stats()
    print(f"prompt: {stats}, {io.latency()}")
    # Refused replies, if any, only for range: after many misses on a loaded machine the PM drifts
    # and the PD asks for more current than the coil takes (58 of 500 beside two hogs and a
    # busy suite); a malformed or misnumbered reply would be a transport bug.
    assert stats["engaged"] and stats["accepted"] > 0 and set(stats["refused"]) <= {"range"} and not stats["lost"], stats
    assert sim.faults == [] and sim.settings.mode == "external"
    assert io.latency()["round_trips"] == stats["accepted"]  # every reply accepted had its round trip measured

    sim, io, _ = realtime_run(Sleepy(sleep_s=0.03, every=25), 0.5, timeout_s=0.5, period_s=0.01)
    stats = sim.external.stats()
    print(f"sleepy: {stats}, {io.latency()}")
    assert stats["missed"] >= 20 and not stats["lost"] and sim.faults == [] and sim.settings.mode == "external"
    assert io.stale >= 10  # its late replies came, after their ticks
    assert np.isfinite(sim.latest_sample()["position/z1"])


def test_realtime_a_killed_controller_is_lost_and_the_built_in_pd_takes_over() -> None:
    """Lost after the rig's timeout (20 ms of simulated time without an accepted reply), then the
    built-in PD holds the PM. With a 0.1 s timeout instead, 0.1 s of held current on a loaded
    machine ended with the PM at its stop (z1 = 0.06 m), beyond what the PD catches; the rig's
    own timeout is the one a user gets."""
    sim, io, _ = realtime_run(Sleepy(), 1.0, kill_after_s=0.4)
    assert "controller_lost" in sim.faults and sim.settings.mode == "single"
    last = sim.latest_sample()
    assert abs(last["position/z1"] - 0.01761) < 1e-3 and all(np.isfinite(v) for k, v in last.items() if "z2" not in k and "target" not in k)


def test_the_live_service_in_external_mode_a_controller_joins_leaves_and_the_pd_takes_over() -> None:
    """A real ``serve``: the switch to external before any controller drops nothing; the example
    PD joins (REST shows who controls, the replies, the round trip); killed, it is lost after the
    rig's 20 ms timeout (simulated time) and the built-in PD holds the PM; no NaN; a reset clears
    the fault.

    The twin runs at speed 0.1 while a controller is in the loop: real time still (each reply's
    deadline is wall time, 0.8 of a tick: 8 ms). At speed 1 (0.8 ms) with two CPU hogs beside it
    the PD's replies missed so many deadlines that 1500 were not accepted in 2 s, and 20 misses in
    a row (the rig's timeout) lose the controller before this test kills it. What a prompt
    controller achieves at speed 1 is ``bench_external``'s to measure."""
    from tests.service import ServiceProcess

    reference = 0.01761
    with ServiceProcess(twin_id="ext") as twin:  # the rig's timeout: 20 ms
        twin.wait_ready()

        def z1() -> float:
            return twin.get("/twin/state")["channels"]["position/z1"]

        def near_reference() -> bool:
            return abs(z1() - reference) < 2e-4

        wait_until(near_reference, 30, lambda: f"the PD to lift the PM to its reference: z1 {z1()}")
        assert twin.request("PUT", "/twin/run", {"speed": 0.1})[0] == 200
        assert twin.request("PUT", "/twin/mode", {"mode": "external"})[0] == 200
        time.sleep(0.5)  # 50 ms of simulated time with nobody answering: no miss, no loss before a controller engages
        status = twin.get("/twin")
        assert status["mode"] == "external" and status["faults"] == [] and status["external"]["engaged"] is False
        controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.balls_pd", "--connect", twin.zenoh_endpoint, "--twin-id", "ext"],
                                      cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: twin.get("/twin")["external"]["engaged"], 60, "the controller to engage")
            # 300 replies (3 s of wall time at speed 0.1): the PD holds the PM from outside
            external = wait_until(lambda: next((e for e in [twin.get("/twin")["external"]] if e["accepted"] >= 300 or e["lost"]), None),
                                  60, "300 replies")
            state = twin.get("/twin/state")
            print(f"live: {external}")
            assert external["controller"] == "balls-pd (eq. 2)" and not external["lost"], external
            assert external["missed"] >= 0 and 0 < external["rtt_p50_s"] <= external["rtt_p99_s"] and external["round_trips"] > 0
            assert abs(state["channels"]["position/z1"] - reference) < 2e-4 and twin.get("/twin")["faults"] == []
        finally:
            controller.kill()
            controller.wait()
        status = wait_until(lambda: (s := twin.get("/twin"))["mode"] == "single" and s, 30, "the fallback to the built-in PD")
        assert status["faults"] == ["controller_lost"] and status["external"]["lost"], status
        assert twin.request("PUT", "/twin/run", {"speed": 1.0})[0] == 200
        wait_until(near_reference, 30, lambda: f"the built-in PD to catch the PM: z1 {z1()}")
        state = twin.get("/twin/state")
        assert all(v is not None for k, v in state["channels"].items() if not k.endswith(("z2", "pm_target")))
        assert twin.request("POST", "/twin/reset")[0] == 200
        wait_until(lambda: twin.get("/twin")["faults"] == [], 10, "the reset to clear the fault")


def test_the_dashboard_says_who_controls_the_rig_the_round_trip_and_the_misses() -> None:
    from web.status import status_html

    base = {"twin_id": "x", "rig": "balls", "mode": "external"}
    line = status_html({**base, "external": {"controller": "my <pd>", "engaged": True, "timing": "realtime", "rtt_p50_s": 3e-4,
                                             "rtt_p99_s": 7e-4, "missed": 3, "refused": {"range": 1, "tick": 1}}}, {})
    assert "controlled by <b>my &lt;pd&gt;</b>" in line and "p50 300 us, p99 700 us" in line and "missed 3, refused 2" in line
    assert "waiting for a controller" in status_html({**base, "external": {"engaged": False, "timing": "lockstep"}}, {})
    assert "lost" in status_html({**base, "mode": "single", "external": {"controller": "pd", "lost": True}}, {})
    assert "controlled by" not in status_html({**base, "mode": "single", "external": None}, {})


def test_an_experiment_runs_in_lockstep_with_an_external_controller_and_equals_the_built_in_one() -> None:
    from tests.service import ServiceProcess

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    # the PD reads its reference once, from io/spec: a setpoint changed later is the twin's, not its own
    schedule = {"rig": "balls", "duration_s": 1.0, "seed": 3, "settings": {"setpoint.z1": 0.0172}}
    with ServiceProcess(twin_id="host") as twin:
        refused = twin.request("POST", "/experiments", {**schedule, "controller": {"connect": endpoint}})
        assert refused[0] == 422 and refused[1]["field"] == "controller", refused  # not in mode external
        bad = twin.request("POST", "/experiments", {**schedule, "settings": {"mode": "external", **schedule["settings"]}, "controller": {"connect": "nowhere"}})
        assert bad[0] == 422 and bad[1]["field"] == "controller.connect", bad
        controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.balls_pd", "--listen", endpoint, "--twin-id", "exp"],
                                      cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            # listening before the experiment dials it (the experiment gives a controller 10 s to be
            # reachable; under load the PD's own start took longer)
            wait_until(lambda: not port_is_free(port) or controller.poll() is not None, 60, "the PD to listen")
            ids = [twin.request("POST", "/experiments", body)[1]["id"] for body in (
                schedule, {**schedule, "settings": {"mode": "external", **schedule["settings"]}, "controller": {"connect": endpoint, "twin_id": "exp"}})]
            results = []
            for experiment in ids:
                deadline = time.time() + 60
                while (summary := twin.get(f"/experiments/{experiment}"))["status"] not in ("done", "failed"):
                    assert time.time() < deadline
                    time.sleep(0.1)
                assert summary["status"] == "done", summary.get("error")
                results.append((summary, twin.request("GET", f"/experiments/{experiment}/data")[1]))
        finally:
            interrupt(controller)
    (own, own_csv), (external, external_csv) = results
    assert external["metrics"]["external"]["accepted"] == 1000 and external["metrics"]["external"]["missed"] == 0
    own_rows, external_rows = ([line.split(",") for line in text.splitlines() if not line.startswith("#")] for text in (own_csv, external_csv))
    mode = own_rows[0].index(next(h for h in own_rows[0] if h.startswith("mode")))
    assert len(own_rows) == len(external_rows) == 1001
    for a, b in zip(own_rows[1:], external_rows[1:]):
        assert a[:mode] + a[mode + 1:] == b[:mode] + b[mode + 1:]


def test_bad_replies_over_zenoh_are_refused_counted_and_the_plant_never_sees_them() -> None:
    """A controller that answers wrong ticks, wrong lengths, NaN (as JSON null), out-of-range
    values and garbage: every one refused by reason, the twin holds its previous command; the
    messages follow the schemas io/spec publishes.

    Validation, not timing: in lock-step every tick waits for its reply (a refused one for up to
    ``lost_after_s``, 1 s, in case a good one follows: ~6 s here), so that a reply late on a
    loaded machine is still this tick's (in real time with a 5 ms deadline one came late there
    and was a miss, not the refusal under test)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    twin_session = zenoh.open(zenoh_config(listen=[endpoint]))
    sim = Simulator(make_rig("balls"), seed=4, settings={"mode": "external"})
    io = ZenohIO(twin_session, "bad", lambda: spec_of(sim), timing=LOCKSTEP, lost_after_s=1.0)
    rogue = zenoh.open(zenoh_config(mode="client", connect=[endpoint]))
    publisher = rogue.declare_publisher("maglev/bad/io/actuators")
    ticks: list[int] = []
    sent = iter([
        lambda k: {"tick": k, "actuators": [0.3], "controller": "rogue"},  # engaged: 0.3 A from now on
        lambda k: {"tick": k + 7, "actuators": [0.9]},
        lambda k: {"tick": k, "actuators": [0.9, 0.9]},
        lambda k: {"tick": k, "actuators": [None]},
        lambda k: {"tick": k, "actuators": [7.0]},
        lambda k: b"not json",
        lambda k: [k, 0.9],
    ])

    def on_sensors(sample: zenoh.Sample) -> None:
        message = orjson.loads(sample.payload.to_bytes())
        ticks.append(message["tick"])
        reply = next(sent, None)
        if reply is not None:
            body = reply(message["tick"])
            publisher.put(body if isinstance(body, bytes) else orjson.dumps(body))

    sub = rogue.declare_subscriber("maglev/bad/io/sensors", on_sensors)
    try:
        assert io.wait_for_controller(10)
        spec = spec_of(sim)
        block = sim.run(7, io.exchange)
    finally:
        sub.undeclare()
        publisher.undeclare()
        rogue.close()
        io.close()
        twin_session.close()
    stats = sim.external.stats()
    assert stats["accepted"] == 1 and stats["refused"] == {"tick": 1, "length": 1, "value": 1, "range": 1, "format": 2}, stats
    np.testing.assert_array_equal(block.column("current/coil")[1:], 0.3)  # held through every refusal
    assert io.controller == "rogue" and ticks == list(range(7))
    assert spec["schemas"]["actuators"]["properties"]["actuators"]["maxItems"] == 1 and len(spec["sensors"]) == 2


def test_a_flood_on_io_actuators_is_bounded_counted_and_leaves_the_twin_running():
    """The probe's three floods on ``io/actuators`` (issue 25): 200 x 1 MB, 100,000 x 31 B, 200 x
    1 MB, from a peer that is no controller, with the twin in its own mode. Before, every message
    was parsed and kept until a controller engaged: RSS 324 -> 827 MB, nothing counted. Now the
    large ones are dropped unparsed, at most 64 small ones wait, and ``external.dropped`` counts
    the rest (``io_dropped`` in ``GET /api/twin``, in any mode); the twin keeps time."""
    from tests.service import ServiceProcess, TwinClock, assert_kept_time
    from tests.test_load import _rss_bytes

    with ServiceProcess(twin_id="flooded") as svc:
        svc.wait_ready()
        rss_before = _rss_bytes(svc.process.pid)
        before = TwinClock(svc.get)
        session = zenoh.open(zenoh_config(mode="client", connect=[svc.zenoh_endpoint]))
        try:
            flood = session.declare_publisher("maglev/flooded/io/actuators", congestion_control=zenoh.CongestionControl.BLOCK)
            big, small = b"x" * (1 << 20), b'{"tick": 1, "actuators": [0.3]}'
            assert len(small) == 31
            for payload, count in ((big, 200), (small, 100_000), (big, 200)):
                for _ in range(count):
                    flood.put(payload)
            sent = 100_400
            dropped = wait_until(lambda: (d := svc.get("/twin")["io_dropped"]) >= sent - 64 and d, 120,
                                 lambda: f"the flood counted: {svc.get('/twin')['io_dropped']}")
        finally:
            session.close()
        after = TwinClock(svc.get)
        rss_after = _rss_bytes(svc.process.pid)
    print(f"\nio/actuators flood: {sent} sent, {dropped} counted as dropped; RSS {rss_before / 1e6:.0f} -> {rss_after / 1e6:.0f} MB")
    assert dropped <= sent
    assert rss_after - rss_before < 100e6, (rss_before, rss_after)
    assert after.status["mode"] == "single" and after.status["fault"] == ""
    assert_kept_time(before, after)
