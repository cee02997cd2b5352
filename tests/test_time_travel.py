"""Time travel on the live twin, as a script and a zenoh logger meet it: ``serve`` over real
HTTP and zenoh; rewind, resume, the branch a rewind leaves, a what-if branch, and the refusals."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tests.browser import restore_defaults
from tests.service import ServiceProcess, StateRecorder, wait_until
from twin import ConflictError, ValidationError

RATE_HZ = 1000.0  # balls


@pytest.fixture(scope="module")
def svc():
    with ServiceProcess(twin_id="travel") as service:
        yield service.wait_ready()


@pytest.fixture
def twin(svc):
    restore_defaults(svc)
    yield svc
    restore_defaults(svc)


def rows_by_tick(csv_text: str) -> dict[int, dict[str, str]]:
    """A CSV's rows, each {channel: text as written} (``t``, ``seq`` and the channels, their unit
    taken off the header), by tick."""
    reader = csv.reader(line for line in io.StringIO(csv_text) if not line.startswith("#"))
    names = [column.split(" [")[0] for column in next(reader)]
    rows = [dict(zip(names, row)) for row in reader]
    return {round(float(row["t"]) * RATE_HZ): row for row in rows}


def as_number(text: str) -> float | None:
    """A CSV value as JSON carries it (NaN as null)."""
    value = float(text)
    return None if math.isnan(value) else value


def same(a: float | None, b: float | None) -> bool:
    """Equal, bit for bit as JSON carries them (NaN as null)."""
    return a == b or (a is None and b is None) or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def test_a_rewind_refuses_what_it_cannot_do_and_changes_nothing_then(twin):
    before = twin.get("/twin")
    window = twin.get("/twin/history")
    assert window["from_t_s"] == 0.0 and window["to_t_s"] > 0 and window["window_s"] == 600.0
    for body, status, field in [({"t_s": 1e6}, 409, "t_s"), ({"seconds_back": 1e6}, 409, "seconds_back"), ({}, 422, "t_s"),
                                ({"t_s": None}, 422, "t_s"), ({"t_s": 0.1, "seconds_back": 0.1}, 422, "t_s"),
                                ({"seconds_back": -1}, 422, "seconds_back"), ({"t_s": -5e-324}, 422, "t_s"), ({"t_s": 1e308}, 409, "t_s"),
                                ({"seconds_back": 1e308}, 409, "seconds_back"), ({"t_s": "1"}, 422, "t_s"), ({"when": 1}, 422, "when"),
                                ([1], 422, "body")]:
        code, answer = twin.request("POST", "/twin/rewind", body)
        assert (code, answer.get("field")) == (status, field), (body, answer)
    code, answer = twin.request("POST", "/twin/rewind", {"t_s": 1e6})
    assert "outside the history window 0 .. " in answer["message"]
    after = twin.get("/twin")
    assert after["run"] == before["run"] and after["running"] and after["tick"] >= before["tick"]


def test_rewind_and_resume_replays_the_same_samples_and_every_subscriber_sees_time_go_back(twin):
    recorder = StateRecorder(twin.zenoh_endpoint, twin.twin_id)
    try:
        assert twin.request("PUT", "/twin/run", {"speed": 10.0})[0] == 200
        status, receipt = twin.request("PUT", "/twin/setpoint", {"z1": 0.0172})
        assert status == 200
        wait_until(lambda: twin.get("/twin")["sim_time_s"] > receipt["t"] + 3.0)
        assert twin.request("PUT", "/twin/run", {"running": False})[0] == 200
        first_run, end_tick = twin.get("/twin")["run"], twin.get("/twin")["tick"]
        wait_until(lambda: max(recorder.by_tick(first_run, RATE_HZ), default=-1) == end_tick - 1, what="the last sample over zenoh")

        status, rewound = twin.request("POST", "/twin/rewind", {"seconds_back": 2.0})
        assert status == 200, rewound
        back = end_tick - 2000
        assert rewound["tick"] == back and rewound["running"] is False and rewound["previous_run"] == first_run != rewound["run"]
        assert rewound["branch"]["kind"] == "rewound" and (rewound["branch"]["from_tick"], rewound["branch"]["to_tick"]) == (back, end_tick)
        status_now = twin.get("/twin")
        assert (status_now["tick"], status_now["run"], status_now["running"]) == (back, rewound["run"], False)
        event = wait_until(lambda: next((e for e in recorder.events if e["kind"] == "rewind"), None), what="the rewind event")
        assert event["run"] == rewound["run"] and event["data"]["previous_run"] == first_run
        assert (event["data"]["from_tick"], event["data"]["to_tick"], event["data"]["branch"]) == (end_tick, back, rewound["branch"]["id"])

        assert twin.request("PUT", "/twin/run", {"running": True})[0] == 200
        wait_until(lambda: twin.get("/twin")["tick"] > end_tick + 100)
        assert twin.request("PUT", "/twin/run", {"running": False})[0] == 200
        wait_until(lambda: set(range(back, end_tick)) <= set(recorder.by_tick(rewound["run"], RATE_HZ)), what="the new run's samples")
        old, new = recorder.by_tick(first_run, RATE_HZ), recorder.by_tick(rewound["run"], RATE_HZ)
        assert min(new) == back  # the new segment starts at the branch point: no line drawn back in time
        differing = [(tick, name) for tick in range(back, end_tick) for name in old[tick] if not same(old[tick][name], new[tick][name])]
        assert not differing, differing[:5]

        # The timeline the rewind left, replayed on the worker: the samples the twin published then.
        branch_id = rewound["branch"]["id"]
        wait_until(lambda: twin.get(f"/twin/branches/{branch_id}")["status"] == "done", what="the left branch's replay")
        status, text = twin.request("GET", f"/twin/branches/{branch_id}/data")
        replayed = rows_by_tick(text)
        assert sorted(replayed) == list(range(back, end_tick))
        assert float(replayed[back + 500]["position/z1"]) == old[back + 500]["position/z1"]
        assert float(replayed[end_tick - 1]["current/coil"]) == old[end_tick - 1]["current/coil"]
    finally:
        recorder.close()


def test_a_what_if_branch_runs_beside_the_live_twin_and_equals_a_batch_simulate(tmp_path):
    """A twin of its own: from its start, its commands are the ones a schedule can give again
    (the shared one's earlier tests reset it, and its noise generator ran on meanwhile)."""
    with ServiceProcess(twin_id="what-if") as twin:
        twin.wait_ready()
        check_what_if(twin, tmp_path)


def check_what_if(twin: ServiceProcess, tmp_path) -> None:
    recorder = StateRecorder(twin.zenoh_endpoint, twin.twin_id)
    try:
        check_branch_and_live(twin, tmp_path, recorder)
    finally:
        recorder.close()


def simulate(tmp_path, name: str, schedule: dict) -> dict[int, dict[str, str]]:
    """``maglev-twin simulate --schedule``: its rows by tick."""
    (tmp_path / f"{name}.json").write_text(json.dumps(schedule))
    out = tmp_path / f"{name}.csv"
    subprocess.run([sys.executable, "-m", "server", "simulate", "--schedule", str(tmp_path / f"{name}.json"), "--out", str(out), "--quiet"],
                   check=True)
    return rows_by_tick(out.read_text())


def check_branch_and_live(twin: ServiceProcess, tmp_path, recorder: StateRecorder) -> None:
    wait_until(lambda: recorder.messages, what="the twin's frames over zenoh")
    status, receipt = twin.request("PUT", "/twin/setpoint", {"z1": 0.0173})
    assert status == 200
    setpoint_tick = receipt["tick"]
    wait_until(lambda: twin.get("/twin")["sim_time_s"] > receipt["t"] + 1.5)
    status, submitted = twin.request("POST", "/twin/branches", {"from_seconds_back": 1.0, "settings": {"gains.k1": 90.0}, "duration_s": 1.0})
    assert status == 202, submitted
    branch = wait_until(lambda: (b := twin.get(f"/twin/branches/{submitted['id']}"))["status"] == "done" and b, what="the branch")
    start = branch["branch"]["from_tick"]
    assert branch["kind"] == "branch" and branch["branch"]["settings"] == {"gains.k1": 90.0} and branch["metrics"]["samples"] == 1000
    assert twin.get("/twin")["running"] and twin.get("/twin/state")["settings"]["gains.k1"] == 125.0  # the live twin untouched
    wait_until(lambda: twin.get(f"/twin/branches/{submitted['id']}").get("live"), what="the live run's metrics over the branch's span")
    compared = twin.get(f"/twin/branches/{submitted['id']}")
    assert compared["live"]["samples"] == 1000 and compared["live"]["errors"]["error/z1"] != compared["metrics"]["errors"]["error/z1"]
    for run in (compared["live"], compared["metrics"]):  # the step response of each beside the other
        assert set(run["response"]["z1"]) == {"steady_error", "overshoot", "settling_s"} and run["peak_current_a"] > 0
    status, text = twin.request("GET", f"/twin/branches/{submitted['id']}/data")
    branch_rows = rows_by_tick(text)

    # The same seconds from a batch run of the same commands at the same ticks: bit for bit.
    setpoint = {"t": setpoint_tick / RATE_HZ, "setpoint": {"z1": 0.0173}}
    duration = (start + 1000) / RATE_HZ
    batch = simulate(tmp_path, "branch", {"rig": "balls", "seed": 0, "duration_s": duration,
                                          "commands": [setpoint, {"t": start / RATE_HZ, "gains": {"k1": 90.0}}]})
    assert sorted(branch_rows) == list(range(start, start + 1000))
    differing = [(t, k, v, batch[t][k]) for t in range(start, start + 1000) for k, v in branch_rows[t].items() if batch[t][k] != v]
    assert not differing, differing[:5]
    # And the live run went on as if there were no branch: its samples of those ticks are the batch run without the change.
    unchanged = simulate(tmp_path, "live", {"rig": "balls", "seed": 0, "duration_s": duration, "commands": [setpoint]})
    run = twin.get("/twin")["run"]
    live = wait_until(lambda: (by := recorder.by_tick(run, RATE_HZ)) and set(range(start, start + 1000)) <= set(by) and by,
                      what="the live samples of the branch's ticks over zenoh")
    differing = [(t, k) for t in range(start, start + 1000) for k, v in live[t].items() if not same(v, as_number(unchanged[t][k]))]
    assert not differing, differing[:5]

    listed = twin.get("/twin/branches")
    assert submitted["id"] in [b["id"] for b in listed]
    assert twin.request("GET", "/twin/branches/nope")[0] == 404
    for body, field in [({"from_t_s": 1e6, "duration_s": 1}, "from_t_s"), ({"from_seconds_back": 0.5, "duration_s": 0}, "duration_s"),
                        ({"from_seconds_back": 0.5, "duration_s": 1, "settings": {"gains.k9": 1}}, "gains.k9"),
                        ({"from_seconds_back": 0.5}, "duration_s"), ({"duration_s": 1}, "from_t_s")]:
        code, answer = twin.request("POST", "/twin/branches", body)
        assert code in (409, 422) and answer["field"] == field, (body, answer)


@pytest.mark.parametrize("rig", ["balls", "lamstf", "angstrom"])
def test_a_past_span_the_ring_no_longer_holds_is_rebuilt_as_the_twin_published_it(rig):
    """The runtime with a 1 s ring, stepped with a command between the steps: 2 s of samples from
    long before the ring's start, rebuilt from the history (``GET /api/twin/history/samples``,
    the dashboard's timeline), are the samples the listeners got then, bit for bit."""
    from server.live.runtime import Runtime
    from tests.test_conformance import _Samples
    from tests.test_history import commands_of

    runtime = Runtime(rig, twin_id="past", buffer_s=1.0)
    samples = _Samples()
    runtime.add_listener(samples)
    runtime.set_run(running=False)
    rate = runtime.info.tick_rate_hz
    runtime.step(round(1.2 * rate))
    runtime.submit(commands_of(rig)[0])
    for _ in range(6):
        runtime.step(round(0.5 * rate))
    block = runtime.history_samples(1.0, 3.0)
    ticks = np.rint(block.t_s * rate).astype(int)
    assert ticks[0] == round(1.0 * rate) and len(ticks) == ticks[-1] - ticks[0] + 1 and ticks[-1] < round(3.0 * rate)
    np.testing.assert_array_equal(block.data, np.array([samples.rows[k] for k in ticks]))
    with pytest.raises(ValidationError, match="at most 60 s"):
        runtime.history_samples(0.0, 61.0)
    with pytest.raises(ConflictError, match="outside the history window"):
        runtime.history_samples(10.0, 11.0)


def test_the_history_samples_route_answers_csv_and_refuses_naming_the_field(twin):
    wait_until(lambda: twin.get("/twin")["sim_time_s"] > 2.5)
    status, text = twin.request("GET", "/twin/history/samples?from_t_s=1.0&to_t_s=2.0")
    assert status == 200 and text.startswith("# rig balls")
    rows = rows_by_tick(text)
    assert sorted(rows) == list(range(1000, 2000))
    for query, code, field in [("from_t_s=2&to_t_s=1", 422, "to_t_s"), ("from_t_s=0&to_t_s=61", 422, "to_t_s"),
                               ("from_t_s=1e9&to_t_s=1000000001", 409, "to_t_s"), ("from_t_s=nan&to_t_s=1", 422, "query.from_t_s"),
                               ("from_t_s=1", 422, "query.to_t_s")]:
        status, answer = twin.request("GET", f"/twin/history/samples?{query}")
        assert (status, answer.get("field")) == (code, field), (query, answer)
