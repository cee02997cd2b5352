"""``maglev-twin fit`` and the calibrated params (issue 27): a mis-built rig (a twin with some
calibrated params moved, ``serve --params``) logged over zenoh is fitted back; what a recording
cannot tell apart is said, not estimated; recordings that cannot be used are refused; a fit
starts a twin as built."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.service import LoggerProcess, ServiceProcess, free_port, wait_until

# (rig, the stand-in's params: moved by a few percent or a micrometre, the params fitted (the
# ones moved and one left at the paper's value), the run's mode, its commands as
# (sim time s, REST method, path, body): setpoint steps back and forth on a few axes and force
# pulses, its length in simulated s, the speed it runs at)
CASES = {
    "balls": (
        {"params.m4_wb": -6.9e-6, "params.m5_wb": -3.4e-6}, ("m4_wb", "m5_wb", "p0_wb_a"), "indirect",
        [(t, "PUT", "/twin/setpoint", {"z2": z}) for t, z in zip(range(2, 40, 4), [0.0355, 0.0360, 0.0350, 0.0358, 0.0352] * 2)]
        + [(t + 2, "POST", "/twin/disturbance", {"force/pm": 0.003, "duration_s": 0.03}) for t in range(2, 40, 4)], 40.0, 10.0,
    ),
    "lamstf": (
        {"params.mass_kg": 0.0232, "params.magnetization_a_m": 7.6e5, "params.table_scale_xz": 1.03}, ("mass_kg", "magnetization_a_m", "table_scale_xz"),
        "digital",
        [(1 + k, "PUT", "/twin/setpoint", {axis: value * (-1) ** (k // 3)})
         for k, (axis, value) in enumerate([("z", 2e-4), ("x", 2e-4), ("theta_y", 4e-3)] * 6)]
        + [(1.5 + k, "POST", "/twin/disturbance", {name: value, "duration_s": 0.05})
           for k, (name, value) in enumerate([("force/z", 0.02), ("torque/theta_y", 1e-4)] * 9)], 20.0, 10.0,
    ),
    "angstrom": (
        {"params.buoyancy_fraction": 0.978, "params.force_constant_n_m2_a2": 2.55e-6, "params.actuator_null_gap_error_m": 1e-6},
        ("buoyancy_fraction", "force_constant_n_m2_a2", "actuator_null_gap_error_m"), "position",
        [(1 + 2 * k, "PUT", "/twin/setpoint", {axis: value * (-1) ** (k // 3)})
         for k, (axis, value) in enumerate([("z", 2e-5), ("x", 2e-5), ("theta_x", 1e-4)] * 9)]
        + [(2 + 2 * k, "POST", "/twin/disturbance", {name: value, "duration_s": 0.05})
           for k, (name, value) in enumerate([("force/z", 0.5), ("torque/theta_x", 0.02)] * 14)], 60.0, 10.0,
    ),
}
"""What ``test_a_misbuilt_rig_logged_over_zenoh_is_fitted_back`` runs. The uncertainties it
reached (two runs; relative to the values): balls 0.06-0.13 % on the three charges in 40 s of
indirect suspension; LAMSTF 0.4-0.55 % on the mass and the magnetization (correlated +0.997:
their ratio is known far better), 0.07-0.08 % on a gradient row, in 20 s; the Angstrom
0.0002-0.0006 % on the buoyancy, 0.0003-0.003 % on C and 1-10 nm on the actuators' 1 um null-gap
error, in 60 s."""


USEFUL = {"actuator_null_gap_error_m": 20e-9, "buoyancy_fraction": 1e-4, "force_constant_n_m2_a2": 1e-3 * 2.5e-6,
          "mass_kg": 0.01 * 0.0232, "magnetization_a_m": 0.01 * 7.6e5}
"""The largest uncertainty that still makes a fit useful, SI, where 0.5 % of the value is not
the measure: a null gap to 20 nm (the paper's nanometre steps ride on it; the error itself is
~1 um), the buoyancy to 1e-4 (0.5 % of the 2 % the actuators carry), C to 0.1 %; LAMSTF's mass
and magnetization to 1 % each (20 s tell them apart to 0.4-0.55 %, correlated +0.997)."""


def fit_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "server", "fit", *args], capture_output=True, text=True, timeout=600)


def drive(svc: ServiceProcess, commands: list[tuple[float, str, str, dict]], until_s: float) -> None:
    """Send each command once the live twin's simulated time has reached its time, then pause
    the twin at ``until_s`` (the commands land at whatever tick they reach it: their events say)."""
    for t, method, path, body in sorted(commands, key=lambda c: c[0]):
        wait_until(lambda t=t: svc.get("/twin")["sim_time_s"] >= t, 120, f"sim time {t} s")
        status, answer = svc.request(method, path, body)
        assert status == 200, (path, body, answer)
    wait_until(lambda: svc.get("/twin")["sim_time_s"] >= until_s, 120, f"sim time {until_s} s")
    assert svc.request("PUT", "/twin/run", {"running": False})[0] == 200


def logged(mcap: Path, seq: int) -> bool:
    from server.tools.recording import load
    from twin import ValidationError

    try:
        return max(int(s.seq[-1]) for s in load(mcap).segments) >= seq
    except (ValidationError, ValueError):
        return False


@pytest.mark.parametrize("rig", sorted(CASES))
def test_a_misbuilt_rig_logged_over_zenoh_is_fitted_back(tmp_path, rig):
    """A stand-in for a real rig: a twin started as built with a few calibrated params moved
    (``serve --params``), its mode and commands sent over REST as a user's script would, logged
    over zenoh by ``maglev-twin log``. ``maglev-twin fit`` of that MCAP gives every param back
    within three of its uncertainties (its standard error and a replicate's shift, ``twin.fit``),
    the one left at the paper's value too, and those uncertainties are small (``CASES``' doc)."""
    truth, names, mode, commands, duration_s, speed = CASES[rig]
    built = tmp_path / "built.json"
    built.write_text(json.dumps({"rig": rig, "params": truth}))
    mcap, out = tmp_path / "run.mcap", tmp_path / "fit.json"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LoggerProcess(tmp_path, "--listen", endpoint, "--out", str(mcap), name="mcap") as logger:
        logger.wait_for("recording")
        with ServiceProcess("--zenoh-connect", endpoint, "--rig", rig, "--params", str(built), "--speed", str(speed), twin_id="standin") as svc:
            svc.wait_ready()
            logger.wait_for("twin standin: run ")
            settings = svc.get("/twin/state")["settings"]
            assert all(settings[name] == value for name, value in truth.items()), settings  # started as built
            if svc.get("/twin")["mode"] != mode:
                assert svc.request("PUT", "/twin/mode", {"mode": mode})[0] == 200
            drive(svc, [(t + 0.5, *rest) for t, *rest in commands], duration_s)
            last = svc.get("/twin/state")["seq"]
            wait_until(lambda: logged(mcap, last), 60, f"seq {last} in the MCAP")
        code, _ = logger.stop()
        assert code == 0, logger.stderr
    done = fit_cli(str(mcap), "--rig", rig, "--params", ",".join(names), "--out", str(out))
    print(done.stdout)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    fitted = result["fit"]
    assert result["rig"] == rig and fitted["rank"] == len(names) and not fitted["unidentified"], done.stdout
    from twin.fit import calibrated_params

    specs = calibrated_params(rig)
    for name in names:
        dotted = f"params.{name}"
        true = truth.get(dotted, specs[dotted].default)
        estimate, uncertainty = result["params"][dotted], fitted["uncertainty"][dotted]
        assert abs(estimate - true) <= 3 * uncertainty, (name, estimate, true, uncertainty, done.stdout)
        assert uncertainty <= USEFUL.get(name, 0.005 * abs(true)), (name, uncertainty, done.stdout)
    assert "residual RMS" in done.stdout and "+-" in done.stdout


def simulate_csv(tmp_path: Path, schedule: dict, name: str = "run.csv") -> Path:
    path = tmp_path / name
    (tmp_path / "schedule.json").write_text(json.dumps(schedule))
    done = subprocess.run([sys.executable, "-m", "server", "simulate", "--schedule", str(tmp_path / "schedule.json"), "--out", str(path),
                           "--overwrite", "--quiet"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return path


EXAMPLES = Path(__file__).resolve().parents[1] / "server" / "tools" / "examples"
SINGLE_RUN = {**json.loads((EXAMPLES / "fit_balls_single.json").read_text()), "settings": {"mode": "single", "params.m4_wb": -6.9e-6}}
"""The README's worked case: setpoint steps of the PM alone (mode single), where eq. (1) holds p0
and m4 only as their product; the rig built with m4 = -6.9e-6 Wb."""


def test_a_recording_that_cannot_tell_two_params_apart_says_so_and_what_would(tmp_path):
    """In mode single the PM's force is m4 p0 I / (4 pi mu0 d^2): a recording of it fixes the
    product, never p0 and m4 apart. The fit says so (rank 1 of 2, no number for either), names
    the product, writes no value for them to the JSON, and says what would separate them (the
    target: mode indirect brings m4 m5 and p0 m5 in). The product it fixes is the true one."""
    csv = simulate_csv(tmp_path, SINGLE_RUN)
    out = tmp_path / "fit.json"
    done = fit_cli(str(csv), "--rig", "balls", "--params", "p0_wb_a,m4_wb", "--out", str(out))
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert result["params"] == {} and result["fit"]["rank"] == 1, done.stdout
    for name in ("params.p0_wb_a", "params.m4_wb"):
        assert "only the product p0_wb_a x m4_wb" in result["fit"]["unidentified"][name]
    assert "p0_wb_a: not identified: only the product" in done.stdout
    assert any("mode indirect" in line for line in result["fit"]["advice"]), result["fit"]["advice"]
    # fitting one of them, the other held at the paper's value, gives the product back
    done = fit_cli(str(csv), "--rig", "balls", "--params", "m4_wb", "--out", str(out), "--overwrite")
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert result["params"]["params.m4_wb"] == pytest.approx(-6.9e-6, abs=3 * result["fit"]["uncertainty"]["params.m4_wb"])


def test_an_experiments_data_is_fitted_too(tmp_path):
    """A script's experiment (``POST /api/experiments``, the stand-in's params in its settings)
    downloaded as CSV (its ``# schedule`` line says what ran) is a recording ``fit`` takes."""
    schedule = {**SINGLE_RUN, "settings": {**SINGLE_RUN["settings"], "params.m1_kg": 0.0027}}
    with ServiceProcess("--no-zenoh", twin_id="lab") as svc:
        svc.wait_ready()
        status, submitted = svc.request("POST", "/experiments", schedule)
        assert status == 202, submitted
        wait_until(lambda: svc.get(f"/experiments/{submitted['id']}")["status"] in ("done", "failed"), 120, "the experiment")
        status, data = svc.request("GET", f"/experiments/{submitted['id']}/data")
        assert status == 200 and data.splitlines()[1].startswith("# schedule "), data[:300]
    csv, out = tmp_path / "experiment.csv", tmp_path / "fit.json"
    csv.write_text(data)
    done = fit_cli(str(csv), "--rig", "balls", "--params", "m1_kg", "--out", str(out))
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert result["params"]["params.m1_kg"] == pytest.approx(0.0027, abs=3 * result["fit"]["uncertainty"]["params.m1_kg"]), done.stdout


def test_recordings_that_cannot_be_used_are_refused_naming_why(tmp_path):
    """Another rig, another model version, a gap longer than a second, a CSV that does not say
    what it ran, a param that is not calibrated: exit 2 and one line naming the field."""
    csv = simulate_csv(tmp_path, SINGLE_RUN)
    lines = csv.read_text().splitlines()
    cases = {
        "rig": ([*lines], ("--rig", "lamstf", "--params", "mass_kg"), "error: --rig: ", "a recording of rig balls, not lamstf"),
        "version": (["# rig balls, model 0", *lines[1:]], ("--rig", "balls", "--params", "m4_wb"), "error: recording: ", "model 0 of rig balls"),
        "gap": ([*lines[:500], *lines[2500:]], ("--rig", "balls", "--params", "m4_wb"), "error: recording: ", "gap of 2.00 s"),
        "schedule": ([lines[0], *lines[2:]], ("--rig", "balls", "--params", "m4_wb"), "error: recording: ", "no '# schedule' line"),
        "param": ([*lines], ("--rig", "balls", "--params", "sensor_noise_std_m"), "error: --params: ", "not a calibrated param of rig balls"),
    }
    for case, (text, flags, field, reason) in cases.items():
        path = tmp_path / f"{case}.csv"
        path.write_text("\n".join(text) + "\n")
        done = fit_cli(str(path), *flags, "--out", str(tmp_path / f"{case}.fit.json"))
        assert done.returncode == 2 and field in done.stderr and reason in done.stderr, (case, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / f"{case}.fit.json").exists(), (case, done.stderr)


def test_a_recording_under_an_external_controller_is_refused(tmp_path):
    """The fit runs the twin's own controller: a run in mode external (whose controller's answers
    are not in the recording) is refused, naming shadow mode."""
    csv = simulate_csv(tmp_path, SINGLE_RUN)
    lines = csv.read_text().splitlines()
    schedule = json.loads(lines[1].removeprefix("# schedule "))
    schedule["commands"].append({"t": 7.5, "mode": "external"})
    path = tmp_path / "external.csv"
    path.write_text("\n".join([lines[0], "# schedule " + json.dumps(schedule), *lines[2:]]) + "\n")
    done = fit_cli(str(path), "--rig", "balls", "--params", "m4_wb", "--out", str(tmp_path / "x.json"))
    assert done.returncode == 2 and "mode external" in done.stderr and "--shadow" in done.stderr, done.stderr


def test_serve_params_starts_the_twin_as_built_and_refuses_a_fit_of_another_rig(tmp_path):
    """``serve --params`` with a fit's JSON: the twin's params are the fit's from the first tick
    (GET /twin/state), its start event carries them (a recording of it can be fitted and run
    again), and a reset keeps them. A fit of another rig, an unknown param or a value out of
    range: exit 2, one line naming --params, before anything starts."""
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"rig": "balls", "params": {"params.m1_kg": 0.0027, "params.m4_wb": -6.8e-6}}))
    with ServiceProcess("--no-zenoh", "--params", str(fit), twin_id="built") as svc:
        svc.wait_ready()
        assert svc.get("/twin/state")["settings"]["params.m1_kg"] == 0.0027
        assert svc.request("POST", "/twin/reset", {})[0] == 200
        wait_until(lambda: svc.get("/twin")["tick"] > 10)
        settings = svc.get("/twin/state")["settings"]
        assert settings["params.m1_kg"] == 0.0027 and settings["params.m4_wb"] == -6.8e-6
    for body, reason in (({"rig": "lamstf", "params": {"mass_kg": 0.023}}, "calibrates rig lamstf, not --rig balls"),
                         ({"params": {"nope": 1.0}}, "params.nope"), ({"m1_kg": 0.5}, "params.m1_kg")):
        fit.write_text(json.dumps(body))
        done = subprocess.run([sys.executable, "-m", "server", "serve", "--no-zenoh", "--no-dashboard", "--api-port", str(free_port()),
                               "--params", str(fit)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "error: --params: " in done.stderr and reason in done.stderr, (body, done.stderr)


def test_every_rig_declares_calibrated_params_that_change_its_plant_and_not_its_controller():
    """Each rig's calibrated params (GET /rigs: ``calibrated``) default to the paper's values and
    move the plant: a 5 % heavier body sags (its PD has no integral) or draws more current."""
    from twin import Simulator
    from twin.fit import calibrated_params
    from twin.rigs import make_rig

    expected = {"balls": {"p0_wb_a", "m4_wb", "m5_wb", "m1_kg", "m2_kg"},
                "lamstf": {"mass_kg", "magnetization_a_m", "table_scale_xz"},
                "angstrom": {"actuator_null_gap_error_m", "probe_null_gap_error_m", "buoyancy_fraction", "force_constant_n_m2_a2"}}
    for rig, names in expected.items():
        assert names <= {n.removeprefix("params.") for n in calibrated_params(rig)}, rig
        assert all(p["calibrated"] in (True, False) for p in make_rig(rig).info.as_dict()["params"])
    heavier = {"balls": ("params.m1_kg", "position/z1"), "lamstf": ("params.mass_kg", "position/z")}
    for rig, (name, channel) in heavier.items():
        default = calibrated_params(rig)[name].default
        paper = Simulator(make_rig(rig), settings={"params.sensor_noise": 0}).run_for(1.0).column(channel)[-1]
        built = Simulator(make_rig(rig), settings={"params.sensor_noise": 0, name: 1.05 * default}).run_for(1.0).column(channel)[-1]
        assert abs(built - paper) > 2e-6, (rig, paper, built)  # the body sits elsewhere: the plant changed
    exact = {"params.sensor_noise": 0, "params.dac_quantization": 0}
    lighter = Simulator(make_rig("angstrom"), settings={**exact, "params.buoyancy_fraction": 0.975}).run_for(2.0)
    paper = Simulator(make_rig("angstrom"), settings=exact).run_for(2.0)
    currents = [np.array([block.column(f"current/a{k}")[-1] for k in range(1, 13)]) for block in (lighter, paper)]
    assert np.max(np.abs(currents[0] - currents[1])) > 1e-4, currents  # less buoyancy: the actuators carry 25 % more
