"""``maglev-twin log``: real zenoh on loopback, the twin as a ``serve`` subprocess, the logger as
a ``python -m server log`` subprocess, its files read back and compared with the twin."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from server.cli import build_parser
from server.tools.logger import (
    CsvSink,
    Frame,
    GapTracker,
    Logger,
    McapSink,
    RecorderSettings,
    mcap_parts,
    record,
    scan_csv,
    scan_mcap,
)
from server.wire.messages import parse_frame
from server.wire.records import csv_header
from server.wire.session import zenoh_config
from tests.service import LoggerProcess, ServiceProcess, TwinClock, assert_kept_time, free_port, last_csv_seq, wait_until
from twin import Simulator, make_rig

REPO = Path(__file__).resolve().parents[1]
RECORD_S = 10.0


def read_csv(path: Path) -> tuple[str, np.ndarray]:
    """(header, rows) of a logger's CSV, past its ``#`` comment line (rig, model version)."""
    header, rows = csv_text(path).split("\n", 1)
    return header, np.loadtxt(rows.splitlines(), delimiter=",", ndmin=2)


def csv_text(path: Path) -> str:
    """A logger's CSV without its ``#`` lines."""
    return "".join(line for line in path.read_text().splitlines(keepends=True) if not line.startswith("#"))


def read_mcap(path: Path) -> tuple[Any, list[tuple[str, dict[str, Any], Any, Any]]]:
    """(summary, [(topic, decoded message, channel, mcap message)]) in file order."""
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        messages = [
            (channel.topic, orjson.loads(message.data), channel, message)
            for _schema, channel, message in reader.iter_messages(log_time_order=False)
        ]
    return summary, messages


def stream_mcap(path: Path, topic: str = "/maglev/test/state") -> list[dict[str, Any]]:
    """The messages on ``topic`` of an MCAP that may have no summary and a torn end (a killed
    logger's), read with the streaming reader up to where it breaks."""
    channels: dict[int, str] = {}
    out: list[dict[str, Any]] = []
    with open(path, "rb") as handle:
        try:
            for item in StreamReader(handle).records:
                if isinstance(item, Channel):
                    channels[item.id] = item.topic
                elif isinstance(item, Message) and channels.get(item.channel_id) == topic:
                    out.append(orjson.loads(item.data))
        except (McapError, struct.error, ValueError):  # torn: EndOfFile, a short record, a short chunk
            pass
    return out


def gap_lines(stderr: str) -> list[str]:
    """The live gap reports (under a heavily loaded machine the twin's DROP publisher may really lose some)."""
    return [line for line in stderr.splitlines() if line.startswith("log: gap:")]


def nan_list(values: list[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


# ------------------------------------------------------------------------- against the twin
def test_logs_every_sample_of_a_live_run_to_csv_and_mcap(tmp_path: Path) -> None:
    """Two loggers started before the twin: CSV as a listening peer that the twin joins, MCAP as
    a client of the twin. ~10 s recorded; the files hold every sample, contiguous, equal to the
    twin's latest sample and bit-identical to an offline replay."""
    csv_endpoint = f"tcp/127.0.0.1:{free_port()}"
    svc = ServiceProcess("--zenoh-connect", csv_endpoint)
    csv_path, mcap_path = tmp_path / "run.csv", tmp_path / "run.mcap"
    with (
        LoggerProcess(tmp_path, "--listen", csv_endpoint, "--out", str(csv_path), name="csv") as csv_log,
        LoggerProcess(tmp_path, "--connect", svc.zenoh_endpoint, "--out", str(mcap_path), name="mcap") as mcap_log,
    ):
        csv_log.wait_for("recording")  # listening before the twin starts: it may see seq 0
        with svc:
            for logger in (csv_log, mcap_log):
                logger.wait_for("twin test: run ")
            _wait_until_on_disk(csv_path, mcap_path, "run.mcap", RECORD_S)  # ~RECORD_S recorded by each
            status, body = svc.request("PUT", "/twin/run", {"running": False})
            assert status == 200 and body["running"] is False
            latest = svc.get("/twin/state")  # paused once the answer came: no tick after this sample
            # both files hold the last sample (flushed while running: the CSV every frame, the MCAP every 0.1 s)
            wait_until(lambda: _on_disk(csv_path)[-1:] == [latest["seq"]], 30, lambda: f"the CSV to reach seq {latest['seq']}")
            wait_until(lambda: [m["seq"] for m in stream_mcap(mcap_path)[-1:]] == [latest["seq"]], 30, lambda: f"the MCAP to reach seq {latest['seq']}")
            results = [logger.stop() for logger in (csv_log, mcap_log)]
    for (code, _elapsed), logger in zip(results, (csv_log, mcap_log)):
        assert code == 0, logger.stderr
        assert not gap_lines(logger.stderr), (gap_lines(logger.stderr), os.getloadavg())
        assert "summary:" in logger.stderr and "0 gap(s), 0 sample(s) missing" in logger.stderr

    sim = Simulator(make_rig("balls"), seed=0)  # no command changed the trace: the replay is exact
    replay = sim.run(latest["seq"] + 1)
    names = sim.info.channel_names

    header, rows = read_csv(csv_path)
    assert header == csv_header(names, sim.info.units)
    seq = rows[:, 0].astype(int)
    first, last = int(seq[0]), int(seq[-1])
    np.testing.assert_array_equal(seq, np.arange(first, last + 1))
    assert last == latest["seq"]
    # at least what was waited for; how much more depends on how long the slower file took to
    # get there (beside two CPU hogs the CSV held 13.2 s): every sample is there, contiguous, above
    assert len(rows) >= RECORD_S * 1000, len(rows)
    np.testing.assert_array_equal(rows[-1, 2:], nan_list([latest["channels"][n] for n in names]))
    np.testing.assert_array_equal(rows[:, 1], replay.t_s[first:])
    np.testing.assert_array_equal(rows[:, 2:], replay.data[first:])

    summary, messages = read_mcap(mcap_path)  # the seeking reader needs the summary: finished properly
    states = [m for topic, m, _, _ in messages if topic == "/maglev/test/state"]
    events = [m for topic, m, _, _ in messages if topic == "/maglev/test/events"]
    mseq = np.array([m["seq"] for m in states])
    np.testing.assert_array_equal(mseq, np.arange(mseq[0], mseq[-1] + 1))
    assert mseq[-1] == latest["seq"] and len(states) > RECORD_S * 1000 * 0.9
    m0 = int(mseq[0])
    np.testing.assert_array_equal([m["t"] for m in states], replay.t_s[m0:])
    for j, name in enumerate(names):
        np.testing.assert_array_equal(nan_list([m[name] for m in states]), replay.data[m0:, j], err_msg=name)
    assert {m["run"] for m in states} == {latest["run"]}
    assert any(e["kind"] == "run" and e["data"] == {"running": False} for e in events), events
    (channel,) = [c for c in summary.channels.values() if c.topic == "/maglev/test/state"]
    assert channel.message_encoding == "json" and summary.schemas[channel.schema_id].encoding == "jsonschema"
    assert summary.statistics.message_count == len(messages)
    print(f"\nlive run: CSV {len(rows)} samples seq {first}-{last}, MCAP {len(states)} samples seq {m0}-{mseq[-1]}, "
          f"{len(events)} events; Ctrl-C exit {results[0][1]:.2f} s / {results[1][1]:.2f} s")


def test_survives_rig_switch_and_restart_without_false_gaps(tmp_path: Path) -> None:
    """A rig switch keeps the stream (same column set, seq goes on); a twin restart is a new
    run, written to a new file, and neither is reported as a gap."""
    svc = ServiceProcess()
    csv_path, mcap_path = tmp_path / "run.csv", tmp_path / "run.mcap"
    with (
        LoggerProcess(tmp_path, "--connect", svc.zenoh_endpoint, "--out", str(csv_path), name="csv") as csv_log,
        LoggerProcess(tmp_path, "--connect", svc.zenoh_endpoint, "--out", str(mcap_path), name="mcap") as mcap_log,
    ):
        with svc:
            for logger in (csv_log, mcap_log):
                logger.wait_for("twin test: run ")
            _wait_until_on_disk(csv_path, mcap_path, "run.mcap", 0.5)
            status, _ = svc.request("PUT", "/twin/rig", {"rig": "balls"})
            assert status == 200
            csv_log.wait_for("event rig")
            switched = int(re.search(r"event rig at seq (\d+)", csv_log.stderr)[1])
            _wait_until_on_disk(csv_path, mcap_path, "run.mcap", 0.5, after=switched)  # samples of the new rig in both
            first_run = svc.get("/twin")["run"]
            svc.stop()
            restarted = time.monotonic()
            svc.__enter__()  # the same ports again: the logger reconnects on its own
            try:
                for logger in (csv_log, mcap_log):
                    logger.wait_for("twin test restarted", timeout=30)
                reconnect_s = time.monotonic() - restarted
                second_run = svc.get("/twin")["run"]
                wait_until(lambda: len(_on_disk(tmp_path / "run.test.2.csv")) >= 500
                           and sum(m["run"] == second_run for m in stream_mcap(mcap_path)) >= 500, 60, "500 samples of the new run in each file")
            finally:
                svc.stop()
        time.sleep(0.3)
        results = [logger.stop() for logger in (csv_log, mcap_log)]
    for (code, elapsed), logger in zip(results, (csv_log, mcap_log)):
        assert code == 0, (code, elapsed, logger.stderr)
        assert not gap_lines(logger.stderr), (gap_lines(logger.stderr), os.getloadavg())
        assert f"twin test restarted: run {first_run} -> {second_run}" in logger.stderr
        assert "1 twin(s)" in logger.stderr and "0 gap(s), 0 sample(s) missing" in logger.stderr
    assert first_run != second_run

    second_path = tmp_path / "run.test.2.csv"
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["run.csv", "run.test.2.csv"]
    header1, rows1 = read_csv(csv_path)
    header2, rows2 = read_csv(second_path)
    assert header1 == header2
    for rows in (rows1, rows2):
        seq = rows[:, 0].astype(int)
        np.testing.assert_array_equal(seq, np.arange(seq[0], seq[-1] + 1))
    # the rig switch is inside the first file: seq goes on, sim time starts again at 0
    assert np.count_nonzero(np.diff(rows1[:, 1]) < 0) == 1 and 0.0 in rows1[:, 1]

    _summary, messages = read_mcap(mcap_path)
    states = [m for topic, m, _, _ in messages if topic == "/maglev/test/state"]
    by_run = {run: [m["seq"] for m in states if m["run"] == run] for run in (first_run, second_run)}
    assert sum(map(len, by_run.values())) == len(states)
    for seqs in by_run.values():
        np.testing.assert_array_equal(seqs, np.arange(seqs[0], seqs[0] + len(seqs)))
    events = [m for topic, m, _, _ in messages if topic == "/maglev/test/events"]
    assert any(e["kind"] == "rig" for e in events)
    print(f"\nrestart: run {first_run} {len(rows1)} samples, run {second_run} {len(rows2)} samples, "
          f"logger saw the new run {reconnect_s:.1f} s after the restart began; Ctrl-C {results[0][1]:.2f} s")


# ------------------------------------------------------------------ against a scripted publisher
def _state(twin: str, run: str, seq: int, n: int, names: tuple[str, ...] = ("position/z1", "current/coil"), rig: str = "balls") -> bytes:
    units = {"position/z1": "m", "current/coil": "A", "extra/x": "N"}
    channels = {name: [float(seq + i) + k / 8 for i in range(n)] for k, name in enumerate(names)}
    channels[names[0]][0] = None  # a NaN on the wire
    return orjson.dumps({
        "twin": twin, "rig": rig, "run": run, "seq": seq, "t": [(seq + i) / 1000 for i in range(n)],
        "channels": channels, "units": {name: units[name] for name in names}, "wall_t0": time.time(),
    })


def test_reports_a_real_gap_and_splits_streams(tmp_path: Path) -> None:
    """Scripted messages: a real gap is reported once with its range; a column change, a restart
    and a second twin that is joined mid-run each start a new stream and are not gaps."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = zenoh.open(zenoh_config(mode="peer", listen=[endpoint]))
    try:
        block = zenoh.CongestionControl.BLOCK
        pubs = {
            key: session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=block)
            for key in ("maglev/a/state", "maglev/b/state", "maglev/a/events", "maglev/a/other")
        }
        csv_path, mcap_path = tmp_path / "run.csv", tmp_path / "run.mcap"
        with (
            LoggerProcess(tmp_path, "--connect", endpoint, "--out", str(csv_path), name="csv") as csv_log,
            LoggerProcess(tmp_path, "--connect", endpoint, "--out", str(mcap_path), name="mcap") as mcap_log,
        ):
            for logger in (csv_log, mcap_log):
                logger.wait_for("recording maglev/**")
            deadline = time.monotonic() + 10
            while not pubs["maglev/a/state"].matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.02)
            time.sleep(0.3)  # the second logger's declaration too
            a, b = pubs["maglev/a/state"], pubs["maglev/b/state"]
            for seq in range(0, 100, 20):
                a.put(_state("a", "r1", seq, 20))
            for seq in range(120, 200, 20):  # 100-119 never sent: a real gap
                a.put(_state("a", "r1", seq, 20))
            a.put(b"not json")
            a.put(_state("a", "r1", 200, 1).replace(b"[null]", b'["x"]', 1))  # not a number: refused, not a gap
            pubs["maglev/a/events"].put(orjson.dumps({"twin": "a", "kind": "rig", "seq": 200, "data": {"from": "balls", "to": "x"}}))
            a.put(_state("a", "r1", 200, 40, names=("position/z1", "current/coil", "extra/x"), rig="x"))  # new columns
            a.put(_state("a", "r2", 0, 40))  # restart: seq starts again
            b.put(_state("b", "q1", 500, 40))  # joined mid-run
            pubs["maglev/a/other"].put(b"{}")  # not state or events: ignored
            for logger in (csv_log, mcap_log):
                logger.wait_for("twin b run q1")
            time.sleep(0.3)
            results = [logger.stop() for logger in (csv_log, mcap_log)]
    finally:
        session.close()

    for (code, _elapsed), logger in zip(results, (csv_log, mcap_log)):
        err = logger.stderr
        assert code == 0, err
        assert gap_lines(err) == [
            "log: gap: twin a missing seq 100-119 (20 samples)"
        ], err
        assert "twin a: 260 samples in 11 messages, 1 events, 1 gap(s), 20 sample(s) missing" in err
        assert "twin b: 40 samples in 1 messages, 0 events, 0 gap(s), 0 sample(s) missing" in err
        assert "twin a restarted: run r1 -> r2" in err and "joined at seq 500" in err
        assert "2 malformed message(s) ignored" in err

    names = sorted(p.name for p in tmp_path.glob("run*"))
    assert names == ["run.a.2.csv", "run.a.3.csv", "run.b.csv", "run.csv", "run.events.jsonl", "run.mcap", "run.streams.jsonl"]
    index = [orjson.loads(line) for line in (tmp_path / "run.streams.jsonl").read_bytes().splitlines()]
    assert [(e["file"], e["twin"], e["run"], e["rig"]) for e in index] == [
        ("run.csv", "a", "r1", "balls"), ("run.a.2.csv", "a", "r1", "x"), ("run.a.3.csv", "a", "r2", "balls"), ("run.b.csv", "b", "q1", "balls"),
    ]
    assert index[1]["columns"][-1] == ["extra/x", "N"]
    header, rows = read_csv(csv_path)
    assert header == "seq,t [s],position/z1 [m],current/coil [A]"
    np.testing.assert_array_equal(rows[:, 0], [*range(100), *range(120, 200)])
    assert np.isnan(rows[0, 2]) and rows[1, 2] == 1.0 and rows[1, 3] == 1.125
    header, rows = read_csv(tmp_path / "run.a.2.csv")
    assert header.endswith(",extra/x [N]") and rows[0, 0] == 200 and len(rows) == 40
    assert read_csv(tmp_path / "run.a.3.csv")[1][0, 0] == 0
    assert read_csv(tmp_path / "run.b.csv")[1][0, 0] == 500
    assert orjson.loads((tmp_path / "run.events.jsonl").read_text())["kind"] == "rig"

    summary, messages = read_mcap(mcap_path)
    topics = sorted({c.topic for c in summary.channels.values()})
    assert topics == ["/maglev/a/events", "/maglev/a/state", "/maglev/b/state"]
    assert len([c for c in summary.channels.values() if c.topic == "/maglev/a/state"]) == 2  # two column sets
    a_states = [m for topic, m, _, _ in messages if topic == "/maglev/a/state"]
    assert len(a_states) == 260 and a_states[0]["position/z1"] is None and a_states[1]["current/coil"] == 1.125
    meta = next(iter(_mcap_metadata(mcap_path)))
    assert orjson.loads(meta["gaps"]) == [["a", "r1", 100, 119]]


def _mcap_metadata(path: Path) -> list[dict[str, str]]:
    with open(path, "rb") as handle:
        return [dict(m.metadata) for m in make_reader(handle).iter_metadata()]


def test_duration_and_ctrl_c_while_waiting(tmp_path: Path) -> None:
    """--duration stops on its own with a summary; Ctrl-C stops a client still waiting for its
    endpoint; both exit 0 quickly and leave a valid (empty) MCAP."""
    down = f"tcp/127.0.0.1:{free_port()}"
    with (
        LoggerProcess(tmp_path, "--out", str(tmp_path / "idle.mcap"), "--duration", "1", name="duration") as idle,
        LoggerProcess(tmp_path, "--connect", down, "--out", str(tmp_path / "never.csv"), name="waiting") as waiting,
    ):
        idle.wait_for("recording")
        started = time.monotonic()
        waiting.wait_for("waiting for")
        code, elapsed = waiting.stop()
        assert code == 0, (code, elapsed, waiting.stderr)
        assert idle.process is not None
        assert idle.process.wait(10) == 0, idle.stderr
        assert time.monotonic() - started < 2.5
    assert "no samples received" in idle.stderr and "idle.mcap" in idle.stderr
    assert read_mcap(tmp_path / "idle.mcap")[1] == []
    assert "summary:" in waiting.stderr and not (tmp_path / "never.csv").exists()


# ------------------------------------------------------------------------------ kill and resume
RESUME_RECORD_S, RESUME_DOWN_S = 2.0, 1.0
FRAME = 20  # samples per zenoh message (20 ms at 1 kHz)
SUBSCRIBE_SLACK = 500  # samples: a new subscription reaches the twin within 0.5 s even on a loaded machine


def _split_at_gap(seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The recorded seqs on each side of the one break; each side must be contiguous."""
    breaks = np.flatnonzero(np.diff(seq) != 1)
    assert len(breaks) == 1, f"expected one break in seq, got {[(int(seq[i]), int(seq[i + 1])) for i in breaks]}"
    before, after = seq[: breaks[0] + 1], seq[breaks[0] + 1:]
    for side in (before, after):
        np.testing.assert_array_equal(side, np.arange(side[0], side[-1] + 1))
    return before, after


def _wait_until_on_disk(csv_path: Path, mcap_path: Path, mcap_name: str, seconds: float, after: int = -1) -> None:
    """Wait until the CSV and the MCAP being written each hold ``seconds`` of samples (at 1 kHz)
    past seq ``after``."""
    def csv_new() -> int:
        return sum(1 for seq in _on_disk(csv_path) if seq > after)

    def mcap_new() -> int:
        return len([m for m in stream_mcap(mcap_path) if m["seq"] > after]) if mcap_path.exists() else 0

    wanted = seconds * 1000
    wait_until(lambda: csv_new() >= wanted and mcap_new() >= wanted, 60, lambda: f"{wanted:g} samples after seq {after} on disk: "
               f"CSV {csv_new()}, {mcap_name} {mcap_new()}", poll_s=0.1)


def test_a_killed_logger_resumes_and_reports_what_it_missed_as_a_gap(tmp_path: Path) -> None:
    """A CSV and an MCAP logger record ~2 s, are SIGKILLed, and ~1 s later started again with
    --resume on the same outputs. The twin keeps real time throughout; each restarted logger
    reports one gap, from the last sample on disk to the first new one, as large as what the
    twin published while no logger ran (within about one zenoh message); every other sample is
    recorded exactly once, contiguous on each side of the gap."""
    csv_path, mcap_path = tmp_path / "run.csv", tmp_path / "run.mcap"
    with ServiceProcess() as svc:
        polls: list[TwinClock] = []

        def status() -> dict[str, Any]:
            polls.append(TwinClock(svc.get))
            return polls[-1].status

        def loggers(name: str, *flags: str) -> tuple[LoggerProcess, LoggerProcess]:
            return tuple(  # type: ignore[return-value]
                LoggerProcess(tmp_path, "--connect", svc.zenoh_endpoint, "--out", str(path), *flags, name=f"{kind}-{name}")
                for kind, path in (("csv", csv_path), ("mcap", mcap_path))
            )

        status()
        first = loggers("first", "--resume")  # --resume without a recording yet: starts one
        with first[0], first[1]:
            # ~RESUME_RECORD_S of samples on disk, in each file: what the test needs, not a time
            # (a loaded machine may take longer to start a logger, or to write)
            _wait_until_on_disk(csv_path, mcap_path, "run.mcap", RESUME_RECORD_S)
            # on disk just before the kill: what a logger had received but not written yet is
            # lost with it (about a frame; more on a loaded machine) and counts in the gap
            on_disk = {"csv": last_csv_seq(csv_path), "mcap": stream_mcap(mcap_path)[-1]["seq"]}
            killed_lo = status()["seq"]
            for logger in first:
                assert logger.process is not None
                logger.process.kill()  # SIGKILL: no summary, the MCAP without its footer
            for logger in first:
                assert logger.process is not None and logger.process.wait(10) == -signal.SIGKILL
            killed_hi = status()["seq"]
        assert "starting one" in first[1].stderr and "summary:" not in first[0].stderr
        # no logger runs while the twin publishes ~RESUME_DOWN_S of samples (counted in its seq)
        wait_until(lambda: status()["seq"] >= killed_hi + RESUME_DOWN_S * 1000, 30, "the twin's seq to advance", poll_s=0.1)
        restarted = status()["seq"]  # the new loggers cannot have subscribed before they exist
        second = loggers("second", "--resume")
        subscribed: dict[str, tuple[int, int]] = {}  # the twin's seq before and after each logger subscribed again
        with second[0], second[1]:
            deadline, polled, seen = time.monotonic() + 60, [status()["seq"]], {}
            while len(subscribed) < 2:  # poll, look, poll: the line was written between two polls
                polled.append(status()["seq"])
                for logger, kind in zip(second, ("csv", "mcap")):
                    if kind in seen and kind not in subscribed:
                        subscribed[kind] = (seen[kind], polled[-1])
                    if kind not in seen and "recording maglev/**" in logger.stderr:
                        seen[kind] = polled[-2]
                assert time.monotonic() < deadline, [logger.stderr for logger in second]
            for logger in second:
                logger.wait_for("resumed")
            _wait_until_on_disk(csv_path, tmp_path / "run.1.mcap", "run.1.mcap", RESUME_RECORD_S, after=killed_hi)
            status()
            results = [logger.stop() for logger in second]
        status()
    run = polls[-1].status["run"]
    assert {p.status["run"] for p in polls} == {run}
    assert all(p.status["fault"] == "" and not p.status["faults"] and p.status["running"] for p in polls), [p.status for p in polls]
    rate = assert_kept_time(polls[0], polls[-1]) / (polls[-1].answered - polls[0].sent)  # for the printed report
    sides = {"csv": read_csv(csv_path)[1][:, 0].astype(int)}
    torn = stream_mcap(mcap_path)  # the killed logger's file: no summary, maybe a torn end
    _summary, messages = read_mcap(tmp_path / "run.1.mcap")  # the restarted one's: finished properly
    states = [*torn, *(m for topic, m, _, _ in messages if topic == "/maglev/test/state")]
    assert {m["run"] for m in states} == {run}
    sides["mcap"] = np.array([m["seq"] for m in states])
    report = []
    for (code, elapsed), logger, kind in zip(results, second, ("csv", "mcap")):
        err = logger.stderr
        assert code == 0, (code, elapsed, err)
        before, after = _split_at_gap(sides[kind])
        last, new = int(before[-1]), int(after[0])
        gap = new - last - 1
        assert f"--resume: read run.{'csv' if kind == 'csv' else 'mcap'} in " in err and f"twin test run {run} seq {int(before[0])}-{last}" in err, err
        assert f"twin test: run {run} resumed, rig balls, first seq {new} (seq {int(before[0])}-{last} recorded before" in err, err
        assert gap_lines(err) == [f"log: gap: twin test missing seq {last + 1}-{new - 1} ({gap} samples)"], (err, os.getloadavg())
        assert f"1 gap(s), {gap} sample(s) missing" in err and f"resumed after seq {last}" in err
        assert "joined at" not in err
        # The gap is what the twin published while no logger ran: from the last sample on disk
        # (at least what was there just before the kill, at most what the twin had computed)
        # to the first after the new subscription: not before the new logger was started (the
        # line saying it subscribed may come well after it did on a loaded machine: beside two
        # hogs the first new sample was 436 before the poll ahead of that line), at most the twin's
        # seq polled after the line, plus a frame of FRAME samples of slack for where the frames
        # fall, plus the moment the subscription takes to reach the twin (a frame on an idle
        # machine, SUBSCRIBE_SLACK on a loaded one).
        lo, hi = subscribed[kind]
        where = f"{kind}: last on disk {last} (before the kill {on_disk[kind]}, twin at {killed_lo}-{killed_hi}), first new {new} (twin at {lo}-{hi})"
        assert on_disk[kind] <= last <= killed_hi, where
        assert restarted - FRAME <= new <= hi + FRAME + SUBSCRIBE_SLACK, where
        down = (lo - killed_hi, hi - killed_lo)
        assert len(after) > RESUME_RECORD_S * 1000 * 0.8
        report.append(f"{kind} gap {last + 1}-{new - 1} ({gap}; the twin published {down[0]}-{down[1]} while no logger ran, "
                      f"{killed_lo - on_disk[kind]} were not on disk at the kill, the first new one came {new - hi} after the subscription), "
                      f"{len(before)} + {len(after)} samples")
    assert sorted(p.name for p in tmp_path.glob("run*")) == ["run.1.mcap", "run.csv", "run.mcap", "run.streams.jsonl"]
    meta = next(iter(_mcap_metadata(tmp_path / "run.1.mcap")))
    assert orjson.loads(meta["resumes"]) == ["run.mcap"] and len(orjson.loads(meta["gaps"])) == 1
    print(f"\nresume: {'; '.join(report)}; twin at {rate:.3f} x real time")


def test_the_logger_loads_nothing_heavy_before_or_at_its_first_sample() -> None:
    """The CSV writer is ready when the logger subscribes: it used to import ``twin`` (scipy,
    3.3 s on a loaded machine) at the first sample, and a logger killed in those seconds left no
    file at all, against "flushed every frame"."""
    import subprocess

    probe = "import sys, server.tools.logger, server.wire.records; print(sorted(m for m in ('scipy', 'twin', 'numba') if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == "[]"
    # and nothing at all is imported at the first sample (a lazy import there delays the file)
    loaded = subprocess.run([sys.executable, "-c", FIRST_SAMPLE_PROBE, str(REPO)], cwd=REPO, capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == "[]", loaded.stdout[:400]


FIRST_SAMPLE_PROBE = r"""
import sys, tempfile, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from server.tools.logger import CsvSink, Logger, McapSink
from server.tools.logger.inbox import dispatch
import orjson
tmp = Path(tempfile.mkdtemp())
loggers = [Logger(CsvSink(tmp / "run.csv"), say=lambda _: None), Logger(McapSink(tmp / "run.mcap"), say=lambda _: None)]
before = set(sys.modules)
state = {"twin": "a", "rig": "balls", "run": "r1", "seq": 0, "t": [0.0, 0.001], "channels": {"x": [1.0, None]}, "units": {"x": "m"},
         "wall_t0": time.time(), "version": "1"}
for logger in loggers:
    dispatch(logger, ("state", "maglev/a/state", orjson.loads(orjson.dumps(state)), time.time_ns()))
    dispatch(logger, ("events", "maglev/a/events", {"twin": "a", "kind": "run", "seq": 1, "data": {}}, time.time_ns()))
    logger.maybe_flush(force=True)
print(sorted(set(sys.modules) - before))
"""


class ScriptedTwin:
    """A zenoh peer on its own endpoint publishing ``maglev/a/state`` frames of ``FRAME`` samples,
    for one logger (its subscription is this publisher's only match)."""

    def __init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = zenoh.open(zenoh_config(mode="peer", listen=[self.endpoint]))
        self.publisher = self.session.declare_publisher("maglev/a/state", encoding=zenoh.Encoding.APPLICATION_JSON,
                                                        congestion_control=zenoh.CongestionControl.BLOCK)
        self.next_seq = 0

    def wait_for_subscriber(self) -> None:
        wait_until(lambda: self.publisher.matching_status.matching, 30, "the logger's subscription")

    def frame(self) -> int:
        """Publish the next frame; the seq of its last sample."""
        self.publisher.put(_state("a", "r1", self.next_seq, FRAME))
        self.next_seq += FRAME
        return self.next_seq - 1

    def close(self) -> None:
        self.session.close()


def _on_disk(path: Path) -> list[int]:
    """The seqs a (killed) logger left in ``path``: the CSV's rows after its comment line and
    header, or the MCAP's messages on ``/maglev/a/state`` up to a torn end."""
    if path.suffix == ".mcap":
        return [m["seq"] for m in stream_mcap(path, "/maglev/a/state")] if path.exists() else []
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]  # a torn last row has no newline yet
    return [int(line.split(",")[0]) for line in lines[2:]]


def _kill_once_on_disk(logger: LoggerProcess, path: Path, twin: ScriptedTwin, when: str) -> None:
    """SIGKILL ``logger`` as soon as it names ``path`` (``first``), or once the second of frames
    published after that is on disk (``second``); then the file must hold every sample sent."""
    logger.wait_for(f"-> {path}")
    if when == "second":  # a second more of frames, paced like the twin's
        started = time.monotonic()
        for k in range(1, 51):
            last = twin.frame()
            time.sleep(max(0.0, started + k * FRAME / 1000 - time.monotonic()))
        wait_until(lambda: _on_disk(path)[-1:] == [last], 30, lambda: f"{path.name} on disk up to seq {last}: {_on_disk(path)[-1:]}")
    assert logger.process is not None
    logger.process.kill()
    assert logger.process.wait(10) == -signal.SIGKILL
    assert _on_disk(path) == list(range(FRAME if when == "first" else twin.next_seq)), (path.name, logger.stderr)
    if path.suffix == ".csv":
        comment, header = path.read_text().splitlines()[:2]
        assert comment.startswith("# rig balls") and header == "seq,t [s],position/z1 [m],current/coil [A]"
        assert path.with_name(f"{when}.streams.jsonl").exists()


def test_a_killed_logger_keeps_its_first_frame_and_the_second_after_it_in_both_formats(tmp_path: Path) -> None:
    """Issue 25 (6): a logger names a new stream on stderr (``-> run.csv``) once its head and
    first rows are on disk, so one SIGKILLed at that line leaves them (the CSV logger used to load
    its writer at the first sample, 3.3 s on a loaded machine, and one killed meanwhile left no
    file). One killed after a further second of frames (paced as a twin's) keeps that second:
    the test waits until it is on disk (flushed while running, not on exit), then kills."""
    twins = {(fmt, when): ScriptedTwin() for fmt in ("csv", "mcap") for when in ("first", "second")}
    try:
        with contextlib.ExitStack() as stack:
            loggers = {key: stack.enter_context(LoggerProcess(tmp_path, "--connect", twin.endpoint, "--out", str(tmp_path / f"{key[1]}.{key[0]}"),
                                                              name=f"{key[0]}-{key[1]}")) for key, twin in twins.items()}
            for twin in twins.values():
                twin.wait_for_subscriber()
                twin.frame()
            for (fmt, when), logger in loggers.items():
                _kill_once_on_disk(logger, tmp_path / f"{when}.{fmt}", twins[fmt, when], when)
    finally:
        for twin in twins.values():
            twin.close()


def test_an_existing_out_is_refused_without_resume_or_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An --out holding a recording: refused with one line naming --out (exit 2, as the CLI
    prints an OSError), the files untouched; --resume with --overwrite is a usage error;
    --overwrite deletes the recording and starts again."""
    csv_path, mcap_path = tmp_path / "old.csv", tmp_path / "old.mcap"
    _scripted_csv(csv_path, seqs=range(0, 40, 20))
    mcap_path.write_bytes(b"not read before the flags are checked")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    parser = build_parser()
    for path in (csv_path, mcap_path):
        with pytest.raises(OSError) as refused:
            record(RecorderSettings.from_args(parser.parse_args(["log", "--out", str(path)])))
        assert str(refused.value) == f"--out: {path} exists (an earlier recording): give --resume to continue it or --overwrite to replace it"
    with pytest.raises(SystemExit) as usage:
        parser.parse_args(["log", "--out", str(csv_path), "--resume", "--overwrite"])
    assert usage.value.code == 2 and "--overwrite: not allowed with argument --resume" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before

    assert record(RecorderSettings.from_args(parser.parse_args(["log", "--out", str(csv_path), "--overwrite", "--duration", "0.2"]))) == 0
    assert "log: --overwrite: removed old.csv, old.streams.jsonl" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.glob("old*")) == ["old.mcap"]  # nothing recorded: no new CSV yet


def _scripted_csv(out: Path, seqs: Any, run: str = "r1", earlier: Any = None) -> list[str]:
    """Record scripted frames of twin ``a`` in-process; return what the logger said."""
    said: list[str] = []
    sink = CsvSink(out, earlier)
    logger = Logger(sink, say=said.append, earlier=earlier)
    for seq in seqs:
        logger.on_state(parse_frame(orjson.loads(_state("a", run, seq, 20)), "maglev/a/state", 0))
    sink.close()
    said.append(logger.summary())
    return said


def test_resume_cuts_a_torn_csv_row_and_counts_the_gap(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    _scripted_csv(out, seqs=range(0, 60, 20))
    with open(out, "ab") as handle:
        handle.write(b"60,0.06,nan,6")  # the killed logger's half row
    earlier = scan_csv(out)
    assert earlier.runs == {("a", "r1"): (0, 59)} and earlier.last_run == {"a": "r1"}
    assert earlier.notes == ["run.csv: cut a torn last row (13 bytes)"]
    said = _scripted_csv(out, seqs=[100, 120], earlier=earlier)
    assert said[0] == "twin a: run r1 resumed, rig balls, first seq 100 (seq 0-59 recorded before the logger restarted)"
    assert "gap: twin a missing seq 60-99 (40 samples)" in said
    assert "1 gap(s), 40 sample(s) missing" in said[-1] and "run r1: seq 100-139, 40 samples, resumed after seq 59" in said[-1]
    _header, rows = read_csv(out)
    np.testing.assert_array_equal(rows[:, 0], [*range(60), *range(100, 140)])

    said = _scripted_csv(out, seqs=[0], run="r2", earlier=scan_csv(out))  # the twin restarted meanwhile
    assert any(line.startswith("twin a restarted: run r1 -> r2") for line in said) and not any("gap:" in line for line in said)
    assert read_csv(tmp_path / "run.a.2.csv")[1][0, 0] == 0
    assert [orjson.loads(line)["file"] for line in (tmp_path / "run.streams.jsonl").read_bytes().splitlines()] == ["run.csv", "run.a.2.csv"]


def test_resume_reads_a_killed_mcap_to_its_last_complete_chunk(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    sink = McapSink(out)
    logger = Logger(sink, say=lambda _line: None)
    sizes = []
    for seq in range(0, 100, 20):
        logger.on_state(parse_frame(orjson.loads(_state("a", "r1", seq, 20)), "maglev/a/state", time.time_ns()))
        logger.maybe_flush(force=True)  # a chunk per frame, as FLUSH_S does
        sizes.append(out.stat().st_size)
    data = out.read_bytes()  # what a SIGKILL leaves: no summary, no footer
    sink.close()
    out.write_bytes(data[: sizes[-2] + 40])  # and the last chunk torn
    earlier = scan_mcap(mcap_parts(out))
    assert earlier.runs == {("a", "r1"): (0, 79)} and earlier.last_run == {"a": "r1"}
    assert len(earlier.notes) == 1 and earlier.notes[0].startswith("run.mcap: no footer (the logger was killed): 80 samples read"), earlier.notes
    out.write_bytes(data)  # ends after a complete chunk
    assert scan_mcap([out]).runs == {("a", "r1"): (0, 99)}

    part = McapSink(tmp_path / "run.1.mcap")  # a resumed logger's part, stopped properly
    resumed = Logger(part, say=lambda _line: None, earlier=earlier)
    resumed.on_state(parse_frame(orjson.loads(_state("a", "r1", 200, 20)), "maglev/a/state", time.time_ns()))
    part.close()
    assert [p.name for p in mcap_parts(out)] == ["run.mcap", "run.1.mcap"]
    both = scan_mcap(mcap_parts(out))  # the next resume reads both parts, the finished one without a note
    assert both.runs == {("a", "r1"): (0, 219)} and len(both.notes) == 1


# ------------------------------------------------------------------------------- unit level
def test_gap_tracker() -> None:
    tracker = GapTracker()
    obs = tracker.observe("a", "r1", 40, 10)
    assert obs.new_twin and obs.new_run and obs.gap is None  # joined late: not a gap
    assert tracker.observe("a", "r1", 50, 10).gap is None
    gap = tracker.observe("a", "r1", 65, 5).gap
    assert gap is not None and (gap.first, gap.last, gap.count) == (60, 64, 5)
    assert gap.describe() == "twin a missing seq 60-64 (5 samples)"
    assert tracker.observe("a", "r1", 68, 4).duplicates == 2  # 68, 69 again
    obs = tracker.observe("a", "r2", 0, 10)
    assert obs.restart_from == "r1" and obs.gap is None and not obs.new_twin
    assert tracker.observe("a", "r1", 72, 1).gap is None  # an old run interleaving is tracked on its own
    assert tracker.observe("b", "q", 7, 1).new_twin
    one = tracker.observe("b", "q", 9, 1).gap
    assert one is not None and one.describe() == "twin b missing seq 8 (1 sample)"
    assert [(g.twin, g.first, g.last) for g in tracker.gaps] == [("a", 60, 64), ("b", 8, 8)]


def test_csv_stream_names(tmp_path: Path) -> None:
    said: list[str] = []
    sink = CsvSink(tmp_path / "run.csv")
    logger = Logger(sink, say=said.append)

    def frame(twin: str, run: str, seq: int, names: tuple[str, ...] = ("x",)) -> Frame:
        data = np.array([[1.5] * len(names), [np.nan] * len(names)])
        return Frame(twin, run, "balls", seq, np.array([0.0, 0.001]), names, data, {n: "m" for n in names}, None, 0)

    for f in (frame("a", "1", 0), frame("b/c", "1", 0), frame("a", "1", 2, ("x", "y")), frame("a", "2", 0), frame("b/c", "1", 2)):
        logger.on_state(f)
    sink.close()
    assert [p.name for p in sink.files] == ["run.csv", "run.b_c.csv", "run.a.2.csv", "run.a.3.csv"]
    assert csv_text(tmp_path / "run.b_c.csv") == "seq,t [s],x [m]\n0,0,1.5\n1,0.001,nan\n2,0,1.5\n3,0.001,nan\n"
    assert not any(line.startswith("gap:") for line in said)


def test_each_file_says_which_model_version_produced_it_and_a_new_version_is_a_new_file(tmp_path: Path) -> None:
    """The state message's ``version`` (RigInfo.version) heads every CSV file and sits in the MCAP
    channel's metadata; a twin whose model changes mid-run starts another file and channel."""
    def frame(seq: int, version: str) -> Frame:
        return Frame("a", "1", "balls", seq, np.array([0.0, 0.001]), ("x",), np.array([[1.5], [2.5]]), {"x": "m"}, None, 0,
                     version=version)

    csv_sink = CsvSink(tmp_path / "run.csv")
    mcap_sink = McapSink(tmp_path / "run.mcap")
    for sink in (csv_sink, mcap_sink):
        logger = Logger(sink, say=lambda _: None)
        for f in (frame(0, "1"), frame(2, "1"), frame(4, "2")):
            logger.on_state(f)
        sink.close()
    assert [p.name for p in csv_sink.files] == ["run.csv", "run.a.2.csv"]
    assert (tmp_path / "run.csv").read_text().splitlines()[:2] == ["# rig balls, model 1", "seq,t [s],x [m]"]
    assert (tmp_path / "run.a.2.csv").read_text().splitlines()[0] == "# rig balls, model 2"
    with open(tmp_path / "run.mcap", "rb") as handle:
        channels = make_reader(handle).get_summary().channels.values()
    assert sorted(c.metadata["rig_version"] for c in channels if c.topic.endswith("/state")) == ["1", "2"]


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v", "-s"]))


def test_gap_tracker_late_samples_fill_their_gap_instead_of_counting_as_duplicates() -> None:
    tracker = GapTracker()
    tracker.observe("a", "r", 0, 10)
    assert tracker.observe("a", "r", 30, 10).gap is not None  # 10-29 missing for now
    obs = tracker.observe("a", "r", 15, 5)  # 15-19 arrive late
    assert obs.duplicates == 0
    assert [(g.first, g.last) for g in tracker.gaps] == [(10, 14), (20, 29)]
    assert tracker.observe("a", "r", 8, 4).duplicates == 2  # 8, 9 repeat; 10, 11 fill
    assert [(g.first, g.last) for g in tracker.gaps] == [(12, 14), (20, 29)]
