"""``maglev-twin replay``: a logger's MCAP across a rewind replays as the twin ran it, run segment
by run segment; a ``simulate`` CSV plays in the dashboard in chromium; the replay is read-only."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from server.tools.recording import load
from server.tools.replay import ReplayLink
from tests.browser import WAIT_S, dashboard_page, plots_filled
from tests.service import CliProcess, LoggerProcess, ServiceProcess, free_port, wait_until
from twin import ConflictError, ValidationError


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "run.csv"
    subprocess.run([sys.executable, "-m", "server", "simulate", "--rig", "balls", "--duration", "4", "--out", str(out), "--quiet"], check=True)
    return out


def test_a_csv_replays_paused_at_its_start_plays_seeks_and_refuses_every_other_command(simulated):
    link = ReplayLink(load(simulated))
    status = link.status()
    assert (status["rig"], status["running"], status["tick"], status["sim_time_s"]) == ("balls", False, 0, 0.0)
    assert link.command("run", {"running": True, "speed": 100.0}) == {"running": True, "speed": 100.0}
    assert wait_until(lambda: link.status()["sim_time_s"] > 1.0, 30)
    block = link.samples(0.5)
    assert 400 <= len(block) <= 501 and np.all(np.diff(block.t_s) > 0) and block.channels == link.channels
    moved = link.command("rewind", {"t_s": 0.25})
    assert moved["t"] == pytest.approx(0.25) and link.status()["running"] is False
    assert link.samples(10.0).t_s[-1] == pytest.approx(0.25)
    with pytest.raises(ConflictError, match="read-only") as refused:
        link.command("setpoint", {"z1": 0.0175})
    assert refused.value.field == "setpoint"
    with pytest.raises(ConflictError):
        link.branch({"from_t_s": 0.1, "duration_s": 1})
    assert wait_until(lambda: link.command("run", {"running": True, "speed": 100.0}) and not link.status()["running"], 30)  # the end: paused
    assert link.status()["sim_time_s"] == pytest.approx(3.999)


def test_unreadable_recordings_are_refused_naming_what(tmp_path):
    with pytest.raises(ValidationError, match="no such file"):
        load(tmp_path / "nope.mcap")
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValidationError, match="not a maglev-twin CSV"):
        load(tmp_path / "bad.csv")
    code = subprocess.run([sys.executable, "-m", "server", "replay", str(tmp_path / "nope.mcap")], capture_output=True, text=True)
    assert code.returncode == 2 and "error: recording:" in code.stderr


def test_a_logger_across_a_rewind_writes_a_file_that_replays_and_resimulates_bit_for_bit(tmp_path):
    """The logger listening before the twin starts (it has the twin's start event and every
    command): commands before and after a rewind; the MCAP replays segment by segment, and
    simulated again every sample of both segments is the recorded one, bit for bit."""
    from server.tools.resimulate import resimulate

    mcap = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LoggerProcess(tmp_path, "--listen", endpoint, "--out", str(mcap), name="mcap") as logger:
        logger.wait_for("recording")
        with ServiceProcess("--zenoh-connect", endpoint, twin_id="tt") as svc:
            svc.wait_ready()
            logger.wait_for("twin tt: run ")
            assert svc.request("PUT", "/twin/setpoint", {"z1": 0.0172})[0] == 200
            wait_until(lambda: svc.get("/twin")["sim_time_s"] > 1.5)
            assert svc.request("PATCH", "/twin/gains", {"k1": 100})[0] == 200
            wait_until(lambda: svc.get("/twin")["sim_time_s"] > 3.0)
            status, rewound = svc.request("POST", "/twin/rewind", {"seconds_back": 1.0})
            assert status == 200, rewound
            logger.wait_for("rewound at seq")
            assert svc.request("PUT", "/twin/setpoint", {"z1": 0.0178})[0] == 200  # applies at the branch point, on resume
            assert svc.request("PUT", "/twin/run", {"running": True})[0] == 200
            wait_until(lambda: svc.get("/twin")["tick"] > rewound["tick"] + 1500)
            assert svc.request("POST", "/twin/disturbance", {"force/pm": 0.004, "duration_s": 0.05})[0] == 200
            wait_until(lambda: svc.get("/twin")["tick"] > rewound["tick"] + 2000)
            assert svc.request("PUT", "/twin/run", {"running": False})[0] == 200
            last = svc.get("/twin/state")["seq"]
            wait_until(lambda: logger_holds(mcap, last), 30, f"seq {last} in the MCAP")
        code, _ = logger.stop()
        assert code == 0, logger.stderr
    recording = load(mcap)
    assert recording.twin == "tt" and recording.rig == "balls" and len(recording.segments) == 2
    first, second = recording.segments
    assert first.seq[0] == 0 and second.run == rewound["run"] and first.run == rewound["previous_run"]
    assert second.t_s[0] == pytest.approx(rewound["t"]) and second.t_s[0] < first.t_s[-1]  # time went back: a new segment
    assert np.all(np.diff(second.seq) == 1) and second.seq[0] == first.seq[-1] + 1  # seq counts on
    assert any(e["kind"] == "rewind" for e in recording.events) and any(e["kind"] == "start" for e in recording.events)
    again = resimulate(recording)
    assert again.differing == [0, 0], again.differing  # every recorded sample, bit for bit
    assert [len(s.t_s) for s in again.segments] == [len(first.t_s), len(second.t_s)]

    link = ReplayLink(recording, again)
    link.command("run", {"running": True, "speed": 100.0})
    assert wait_until(lambda: link.status()["run"] == second.run, 30)
    assert link.samples(60.0).t_s[0] == pytest.approx(second.t_s[0])  # the plots start again at the branch point
    link.command("run", {"running": False})
    answer = link.branch({"from_t_s": float(second.t_s[500]), "settings": {"gains.k1": 80.0}, "duration_s": 0.5})
    (branch,) = link.branches()
    assert branch["id"] == answer["id"] and branch["metrics"]["samples"] == 500 and branch["live"]["samples"] == 500
    assert branch["metrics"]["errors"]["error/z1"] != branch["live"]["errors"]["error/z1"]
    assert link.branch_csv(answer["id"]).startswith("# rig balls")
    with pytest.raises(ConflictError, match="--resimulate"):
        ReplayLink(recording).branch({"from_t_s": 1.0, "duration_s": 0.5})


def test_a_recording_without_the_twins_start_is_not_resimulated(simulated):
    from server.tools.resimulate import resimulate

    with pytest.raises(ValidationError, match="no start event") as refused:
        resimulate(load(simulated))
    assert refused.value.field == "--resimulate"


def logger_holds(path: Path, seq: int) -> bool:
    try:
        return any(s.seq[-1] >= seq for s in load(path).segments)
    except ValidationError:
        return False


class ReplayProcess(CliProcess):
    command = "replay"


def test_a_replay_plays_in_the_dashboard_when_resumed(browser, simulated, tmp_path):
    from playwright.sync_api import expect

    port = free_port()
    errors: list[str] = []
    with ReplayProcess(tmp_path, str(simulated), "--viser-port", str(port), name="replay") as replay:
        replay.wait_for("Resume plays it")
        with dashboard_page(browser, f"http://127.0.0.1:{port}/", errors=errors) as page:
            expect(page.get_by_text(f"replay of {simulated.name}", exact=True)).to_be_visible(timeout=WAIT_S * 1000)
            page.get_by_role("button", name="Resume").click()
            assert wait_until(lambda: plots_filled(page), WAIT_S)
            page.get_by_label("z1 [mm]", exact=True).fill("17.5")
            page.get_by_label("z1 [mm]", exact=True).press("Enter")
            expect(page.get_by_text("read-only", exact=False).first).to_be_visible(timeout=WAIT_S * 1000)
            time.sleep(0.2)
    assert not errors, errors
