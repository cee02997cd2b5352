"""The CLI as a user runs it: real subprocesses."""

import csv
import json
import os
import subprocess
import sys
from typing import Any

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
    rows = [row for row in csv.reader(out.open()) if not row[0].startswith("#")]
    assert rows[0][:4] == ["seq", "t [s]", "position/z1 [m]", "position/z2 [m]"]
    assert "current/coil [A]" in rows[0]
    assert len(rows) == 1 + 300
    assert json.loads(events.read_text())[0]["kind"] == "setpoint"
    assert "real time" in result.stderr
    assert out.read_text().splitlines()[0] == "# rig balls, model 1"  # which physics produced it (RigInfo.version)


def test_simulate_and_sweep_refuse_to_overwrite_an_earlier_output_unless_told(tmp_path):
    """As ``log`` refuses an earlier recording (issue 25): the file is left as it was, exit 2."""
    out = tmp_path / "run.csv"
    out.write_text("an earlier run\n")
    for command in (["simulate", "--duration", "0.05"], ["sweep", "--duration", "0.05", "--grid", "gains.k1=40,60"]):
        result = run_cli(*command, "--out", str(out), check=False)
        assert result.returncode == 2 and f"--out: {out} exists" in result.stderr and "--overwrite" in result.stderr, result.stderr
        assert out.read_text() == "an earlier run\n"
    events = tmp_path / "events.json"
    events.write_text("[]")
    result = run_cli("simulate", "--duration", "0.05", "--out", str(tmp_path / "new.csv"), "--events", str(events), check=False)
    assert result.returncode == 2 and "--events" in result.stderr and not (tmp_path / "new.csv").exists()
    run_cli("simulate", "--duration", "0.05", "--quiet", "--out", str(out), "--overwrite")
    assert out.read_text().startswith("# rig balls")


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


def test_flags_of_the_long_running_commands_come_from_the_environment_too():
    from server.cli import build_parser
    from server.envflags import apply_environment

    def parse(argv: list[str], env: dict[str, str]) -> Any:
        args = build_parser().parse_args(argv)
        apply_environment(args, argv, env)
        return args

    env = {"MAGLEV_TWIN_RIG": "lamstf", "MAGLEV_TWIN_API_PORT": "8123", "MAGLEV_TWIN_NO_DASHBOARD": "true",
           "MAGLEV_TWIN_ZENOH_CONNECT": "tcp/a:7447, tcp/b:7447", "MAGLEV_TWIN_TWIN_ID": "lab-3"}
    args = parse(["serve"], env)
    assert (args.rig, args.api_port, args.no_dashboard, args.zenoh_connect, args.twin_id) == (
        "lamstf", 8123, True, ["tcp/a:7447", "tcp/b:7447"], "lab-3")
    # the command line wins, a list included (not appended to the environment's)
    args = parse(["serve", "--rig", "balls", "--api-port=9000", "--zenoh-connect", "tcp/c:7447"], env)
    assert (args.rig, args.api_port, args.zenoh_connect) == ("balls", 9000, ["tcp/c:7447"])
    assert parse(["serve"], {"MAGLEV_TWIN_NO_DASHBOARD": "0"}).no_dashboard is False
    # a required flag may come from the environment; other commands than these ignore it
    assert parse(["log"], {"MAGLEV_TWIN_OUT": "lab.mcap"}).out == "lab.mcap"
    assert parse(["simulate", "--out", "x.csv"], {"MAGLEV_TWIN_RIG": "lamstf"}).rig is None


@pytest.mark.parametrize("env, message", [
    ({"MAGLEV_TWIN_API_PORT": "eighty"}, "MAGLEV_TWIN_API_PORT='eighty': invalid int value"),
    ({"MAGLEV_TWIN_RIG": "maglev"}, "MAGLEV_TWIN_RIG='maglev': must be one of angstrom, balls, lamstf"),
    ({"MAGLEV_TWIN_NO_ZENOH": "perhaps"}, "MAGLEV_TWIN_NO_ZENOH='perhaps': expected one of 1, true"),
])
def test_a_bad_environment_value_is_refused_naming_the_variable(env: dict[str, str], message: str):
    result = subprocess.run([sys.executable, "-m", "server", "serve"], capture_output=True, text=True,
                            env={**os.environ, **env}, timeout=60)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_a_required_flag_missing_from_both_names_both():
    log = run_cli("log", check=False)
    assert log.returncode == 2 and "--out (or MAGLEV_TWIN_OUT)" in log.stderr, log.stderr
