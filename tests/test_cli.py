"""The CLI as a user runs it: real subprocesses."""

import csv
import json
import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "server"]


def run_cli(*args, check=True):
    result = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def test_simulate_writes_csv_with_units_and_events(tmp_path):
    schedule = tmp_path / "schedule.json"
    schedule.write_text(json.dumps({"duration_s": 0.3, "commands": [{"t": 0.1, "setpoint": {"z1": 0.0175}}]}))
    out, events = tmp_path / "run.csv", tmp_path / "events.json"
    result = run_cli("simulate", "--rig", "balls", "--schedule", str(schedule), "--set", "params.sensor_noise=false",
                     "--out", str(out), "--events", str(events))
    rows = list(csv.reader(out.open()))
    assert rows[0][:4] == ["seq", "t [s]", "position/z1 [m]", "position/z2 [m]"]
    assert "current/coil [A]" in rows[0]
    assert len(rows) == 1 + 300
    assert json.loads(events.read_text())[0]["kind"] == "setpoint"
    assert "real time" in result.stderr


def test_simulate_refuses_a_bad_setting_naming_it(tmp_path):
    result = run_cli("simulate", "--duration", "1", "--set", "gains.k1=nan", "--out", str(tmp_path / "x.csv"), check=False)
    assert result.returncode == 2 and "gains.k1" in result.stderr
    result = run_cli("simulate", "--duration", "1", "--set", "setpoint.z1=0.5", "--out", str(tmp_path / "x.csv"), check=False)
    assert result.returncode == 2 and "setpoint.z1" in result.stderr and "outside" in result.stderr


@pytest.mark.parametrize("mode", ["single", "indirect"])
def test_analyze_json(mode):
    report = json.loads(run_cli("analyze", "--rig", "balls", "--set", f"mode={mode}", "--json").stdout)
    assert set(report) >= {"rig", "operating_point", "gains", "open_loop_poles", "closed_loop_poles"}
    unstable = sum(re > 0 for re, _ in report["open_loop_poles"])
    assert unstable == (1 if mode == "single" else 2)
    assert all(re < 0 for re, _ in report["closed_loop_poles"])


def test_analyze_reports_eq3_and_says_when_there_is_no_equilibrium():
    report = json.loads(run_cli("analyze", "--set", "setpoint.z1=0.01735", "--set", "gains.k1=60", "--json").stdout)
    assert report["eq3"]["stable_z1_m"] == pytest.approx(report["operating_point"]["z1"])
    result = run_cli("analyze", "--set", "setpoint.z1=0.0181", "--set", "gains.k1=50", check=False)
    assert result.returncode == 2 and "no real root" in result.stderr  # Fig. 7: no suspension


def test_the_readme_schedule_runs_and_holds_the_target_where_it_says():
    from pathlib import Path

    from twin.schedule import Schedule, run_schedule

    text = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    start = text.index("```json", text.index("A schedule file")) + len("```json")
    schedule = Schedule.from_dict(json.loads(text[start:text.index("```", start)]))
    block, events, sim = run_schedule(schedule)
    assert sim.fault == "" and sim.alarms == []
    assert abs(block.column("position/z2")[-1] - 0.0345) < 5e-6
