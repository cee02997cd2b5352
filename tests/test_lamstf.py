"""The LAMSTF rig against its paper (Cox & Groom): the twin's own linearization, its
design, its digital and analog loops, its sensors, and its refusals. The magnetic model alone is
tested in tests/test_lamstf_model.py."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from twin import ConflictError, Reset, Simulator, ValidationError, make_rig
from twin.analysis import analyze, linearize
from twin.commands import command_from_dict
from twin.rigs.lamstf import AXES, GAIN_UNITS, SENSOR_RANGE_M, SUPPORT_Z_M, frequency_damping
from twin.rigs.lamstf.model import LamstfParams, b_tilde, bias_currents, fields_at

QUIET = {"params.sensor_noise": False}
TABLE_A2 = {"x": -8.1863e-03, "xz": 9.6504e-02, "xxx": 4.9139e-01, "xzx": -2.4689e-04, "xyy": 9.4051e-01, "xzz": -8.9865e-03}
TABLE_1 = [-58.7793, 58.7793, -57.8061, 57.8061, 9.7764, -9.7764, 7.9697j, -7.9697j, 0.9556j, -0.9556j]
TABLE_4 = [  # natural frequency (rad/s), damping: omega = 75 rad/s, zeta = 0.707, roll-off 750 rad/s
    (85.39, 0.648), (76.91, 0.730), (81.48, 0.703), (81.09, 0.669), (81.50, 0.703),
    (635.2, 1.0), (635.3, 1.0), (635.4, 1.0), (641.4, 1.0), (641.4, 1.0),
]


def twin(mode: str = "digital", **settings) -> Simulator:
    return Simulator(make_rig("lamstf"), settings={"mode": mode, **QUIET, **settings})


def levitated(mode: str = "digital", **settings) -> Simulator:
    """A twin resting at its operating point (controller memory settled)."""
    sim = twin(mode, **settings)
    sim._state = sim.rig.steady_state(sim.rig.operating_point(sim.settings), sim.settings)
    return sim


# ------------------------------------------------------------------------- the paper's numbers
def test_the_operating_point_is_the_bias_currents_and_they_make_table_a2():
    sim = twin("analog")
    point = sim.rig.operating_point(sim.settings)
    p = LamstfParams()
    assert point.state == pytest.approx(np.zeros(10), abs=1e-12)  # the setpoint is the suspension point
    assert point.inputs == pytest.approx(bias_currents(p), rel=1e-9)
    assert point.inputs == pytest.approx([-14.17, -4.38, 11.47, 11.47, -4.38], abs=0.01)
    wrench = b_tilde(p) @ point.inputs  # eq. (11): only the weight is carried
    assert wrench == pytest.approx([0, 0, 0, 0, p.mass_kg * p.g_m_s2], abs=1e-12)
    fields = fields_at(point.inputs)
    for name, printed in TABLE_A2.items():
        assert fields[name] == pytest.approx(printed, rel=1e-3), name


def test_table_1_from_the_twins_own_linearization():
    lin = linearize(make_rig("lamstf"), twin("analog").settings)
    eigenvalues = lin.open_loop_poles
    assert len(eigenvalues) == len(TABLE_1)
    for printed in TABLE_1:
        nearest = eigenvalues[np.argmin(np.abs(eigenvalues - printed))]
        assert abs(nearest - printed) <= 1e-3 * abs(printed), (printed, nearest)
    assert lin.jacobian_error < 1e-8  # complex-step against central differences


def test_table_4_closed_loop_poles_of_the_design_with_the_lead_networks():
    lin = linearize(make_rig("lamstf"), twin("analog").settings)
    assert lin.controller.order == 5  # one state per axis
    got = frequency_damping(lin.closed_loop_poles)
    assert len(got) == len(TABLE_4)
    unmatched = list(got)
    for printed in TABLE_4:
        nearest = min(unmatched, key=lambda fz: abs(fz[0] - printed[0]) / printed[0] + abs(fz[1] - printed[1]))
        assert nearest[0] == pytest.approx(printed[0], rel=5e-3) and nearest[1] == pytest.approx(printed[1], rel=5e-3), (printed, nearest)
        unmatched.remove(nearest)


def test_the_design_example_gains():
    """Table 3 is missing from the text; the twin's gains follow eqs. (30)-(34) at 75 rad/s, 0.707."""
    gains = twin().settings.gain
    p = LamstfParams()
    assert gains["p_z"] == pytest.approx(75.0**2 * p.mass_kg + p.vm_a_m2 * TABLE_A2["xzz"], rel=1e-3)
    assert gains["r_theta_y"] == pytest.approx(2 * 0.707 * 75.0 * p.inertia_kg_m2)
    assert gains["p_theta_y"] == pytest.approx(75.0**2 * p.inertia_kg_m2 - p.vm_a_m2 * TABLE_A2["x"], rel=1e-3)


SAMPLES = np.random.default_rng(9).uniform((10.0, 0.05), (300.0, 2.0), size=(40, 2))


@pytest.mark.parametrize("omega,zeta", [tuple(s) for s in SAMPLES], ids=[f"w{w:.0f}-z{z:.2f}" for w, z in SAMPLES])
def test_the_designed_gains_place_every_decoupled_axis_at_its_poles(omega, zeta):
    """Through the gains endpoint: set omega and zeta for every axis, read P and R back, and close
    each axis of the twin's own linearized plant alone (eqs. 25-29: the axis's diagonal stiffness,
    its inertia, its gains): its poles are the design. Yaw, y and z are uncoupled (eqs. 13, 15, 16),
    so in the full loop with pure PD they are exact too."""
    sim = twin("analog")
    sim.submit_settings({f"gains.{n}_{a}": v for a in AXES for n, v in (("omega", omega), ("zeta", zeta))})
    settings = sim.pending_settings
    g = settings.gain
    lin = linearize(sim.rig, settings)
    design = np.roots([1.0, 2 * zeta * omega, omega**2])
    to_accel = lin.b[5:] @ np.linalg.inv(b_tilde(LamstfParams()))  # wrench -> accelerations (diagonal)
    for k, axis in enumerate(AXES):
        inertia = 1.0 / to_accel[k, k]
        stiffness = lin.a[5 + k, k] * inertia  # the bias stiffness of the axis, N/m or N m/rad
        poles = np.roots([inertia, g[f"r_{axis}"], g[f"p_{axis}"] - stiffness])
        assert np.sort_complex(poles) == pytest.approx(np.sort_complex(design), rel=1e-9, abs=1e-9 * omega), axis
    assert sim.rig._design_range_problem("x", omega, zeta) is None


def test_table_2_coupled_pitch_and_x_poles_are_near_the_design_above_75_rad_s():
    """Table 2's trend from the twin's own coupled plant: the pitch/x pair departs from the design
    at low frequency and approaches it above 75 rad/s (its printed values follow from eq. 27 only
    without the core's moment in the coupling: tests/test_lamstf_model.py)."""
    errors = []
    for omega in (10.0, 30.0, 75.0, 150.0):
        sim = twin("analog", **{"gains.roll_off": 5000.0})
        sim.submit_settings({f"gains.{n}_{a}": v for a in AXES for n, v in (("omega", omega), ("zeta", 0.707))})
        lin = linearize(sim.rig, sim.pending_settings)
        slow = [f for f, _ in frequency_damping(lin.closed_loop_poles) if f < 1000.0]  # not the roll-off's
        errors.append(max(abs(f - omega) / omega for f in slow))
    assert errors[0] > 0.3 and errors[-1] < 0.1 and errors == sorted(errors, reverse=True)


# ----------------------------------------------------------------------------- digital, analog
def pulse_response(mode: str, name: str, value: float, channel: str) -> tuple[np.ndarray, float]:
    sim = levitated(mode)
    sim.run_for(0.2)
    sim.submit(command_from_dict({"disturbance": {name: value, "duration_s": 0.3}}))
    block = sim.run_for(1.0)
    return block.column(channel), float(sim.settings.setpoint[channel.split("/")[1]])


@pytest.mark.parametrize("name,value,channel", [
    ("torque/theta_y", 1e-4, "angle/theta_y"), ("torque/theta_z", 1e-4, "angle/theta_z"),
    ("force/x", 0.02, "position/x"), ("force/y", 0.02, "position/y"), ("force/z", 0.02, "position/z"),
])
def test_digital_is_stable_and_slower_than_analog_as_in_fig_5(name, value, channel):
    """Sec. 4, Fig. 5: the analog simulation 'predicts a faster rise time and more overshoot in each
    case' than the digital one (1 kHz, 0.43 ms delay). The position tracks the pulse (PD: a steady
    error) and returns to the setpoint when it ends."""
    shapes = {}
    for mode in ("digital", "analog"):
        y, setpoint = pulse_response(mode, name, value, channel)
        during = y[:300] - setpoint
        held = during[-1]  # the steady deflection under the pulse
        assert abs(held) > 0 and np.sign(held) == np.sign(value)
        rise_ms = int(np.argmax(np.abs(during) >= 0.9 * abs(held)))
        overshoot = float(np.max(np.abs(during)) / abs(held) - 1.0)
        assert abs(y[-1] - setpoint) < 1e-3 * abs(held)  # back at the setpoint 0.7 s after the pulse
        shapes[mode] = (rise_ms, overshoot)
    assert shapes["analog"][0] < shapes["digital"][0], shapes  # faster rise
    assert shapes["analog"][1] > shapes["digital"][1] + 0.02, shapes  # more overshoot


def test_the_digital_loop_is_stable_and_damper_than_the_analog_one_in_the_analysis():
    report = analyze(make_rig("lamstf"), twin("digital").settings)
    assert max(re for re, _ in report["sampled_closed_loop_poles"]) < 0
    assert report["computational_delay_s"] == pytest.approx(0.43e-3)
    slow_digital = [z for f, z in report["digital_frequency_damping"] if f < 200]
    slow_analog = [z for f, z in report["analog_frequency_damping"] if f < 200]
    assert min(slow_digital) > max(slow_analog)  # the delay and the hold damp the design's poles


def test_analog_and_digital_share_one_design():
    sim = twin("digital")
    sim.submit_settings({"gains.omega_z": 100.0})
    sim.run(1)
    p_z = sim.settings.gain["p_z"]
    sim.submit_settings({"mode": "analog"})
    sim.run(1)
    assert sim.settings.gain["omega_z"] == 100.0 and sim.settings.gain["p_z"] == p_z


def test_lift_off_from_the_support_and_levitation_in_both_modes():
    for mode in ("digital", "analog"):
        sim = twin(mode)
        block = sim.run_for(1.0)
        z = block.column("position/z")
        assert z[0] == pytest.approx(SUPPORT_Z_M)
        assert abs(z[-1]) < 1e-6 and not sim.faults
        assert "on_support" in sim.info.alarms[1].name and block.column("alarm")[0] == 2  # on its support at t = 0
        assert block.column("alarm")[-1] == 0


def test_off_rests_on_the_support_with_no_current():
    sim = twin("off")
    block = sim.run_for(0.5)
    assert np.all(block.column("position/z") == SUPPORT_Z_M)
    assert np.all(block.data[:, [sim.info.channel_index(f"current/coil{k}") for k in range(1, 6)]] == 0)


# --------------------------------------------------------------------------------- sensors
def test_a_sensor_out_of_range_is_lost_held_never_nan_and_reset_recovers():
    sim = levitated("digital", **{"params.sensor_noise": True})
    sim.run_for(0.2)
    sim.submit(command_from_dict({"disturbance": {"force/x": 0.5, "duration_s": 0.2}}))
    block = sim.run_for(1.0)
    assert "sensor_5_lost" in sim.faults
    assert np.all(np.isfinite(block.data))
    s5 = block.column("measured/s5")
    lost = int(np.argmax(block.column("fault").astype(int) & 16))
    assert np.all(np.abs(s5) <= SENSOR_RANGE_M)  # beyond the range the last valid reading is held
    assert np.all(s5[lost:] == s5[lost])
    assert any(e.kind == "fault" and "sensor_5_lost" in e.data["raised"] for e in sim.events)
    sim.submit(Reset())
    sim.run_for(1.0)
    assert sim.faults == [] and abs(sim.latest_sample()["position/x"]) < 20e-6


def test_noise_is_about_ten_microns_and_the_pose_is_held_to_it():
    sim = levitated("digital", **{"params.sensor_noise": True})
    block = sim.run_for(2.0)
    noise = block.column("measured/s1") - (block.column("position/z") - 0.02 * np.sin(block.column("angle/theta_y")))
    assert 3 * noise.std() == pytest.approx(10e-6, rel=0.1)  # 'accurate to about 10 microns'
    assert np.abs(block.column("position/z")).max() < 10e-6 and not sim.faults and not sim.alarms


# ------------------------------------------------------------------------------ bad gains
@pytest.mark.parametrize("gains,field,error", [
    ({"omega_z": float("nan")}, "gains.omega_z", ValidationError),
    ({"omega_z": 5.0}, "gains.omega_z", ValidationError),
    ({"zeta_y": 3.0}, "gains.zeta_y", ValidationError),
    ({"omega_x": "fast"}, "gains.omega_x", ValidationError),
    ({"p_theta_y": float("inf")}, "gains.p_theta_y", ValidationError),
    ({"p_theta_y": 0.0185}, "gains.p_theta_y", ValidationError),  # below the compass-needle stiffness plus 10 rad/s
    ({"kp": 1.0}, "gains.kp", ValidationError),
    # Each value in range, the design they make is not:
    ({"omega_z": 80.0, "p_z": 124.4}, "gains.p_z", ConflictError),  # both pairs, disagreeing
    ({"zeta_x": 0.5, "r_x": 2.3}, "gains.r_x", ConflictError),
    ({"p_y": GAIN_UNITS["p_y"].maximum, "r_y": GAIN_UNITS["r_y"].minimum}, "gains.r_y", ConflictError),  # zeta 0.0017
    ({"r_theta_z": GAIN_UNITS["r_theta_z"].maximum}, "gains.r_theta_z", ConflictError),  # with P of 75 rad/s: zeta 8
])
def test_bad_gains_are_refused_naming_the_field_and_change_nothing(gains, field, error):
    sim = twin()
    before = sim.settings
    with pytest.raises(error) as caught:
        sim.submit(command_from_dict({"gains": gains}))
    assert caught.value.field == field
    sim.run(1)
    assert sim.settings == before


def test_omega_zeta_and_p_r_always_agree():
    sim = twin()
    sim.submit_settings({"gains.p_y": 200.0, "gains.r_y": 3.0})
    g = sim.pending_settings.gain
    omega, zeta = g["omega_y"], g["zeta_y"]
    p = LamstfParams()
    stiffness = p.vm_a_m2 * TABLE_A2["xyy"]
    assert omega == pytest.approx(np.sqrt((200.0 - stiffness) / p.mass_kg), rel=1e-3)
    assert zeta == pytest.approx(3.0 / (2 * np.sqrt((200.0 - stiffness) * p.mass_kg)), rel=1e-3)
    sim.submit_settings({"gains.omega_y": omega, "gains.zeta_y": zeta, "gains.p_y": 200.0, "gains.r_y": 3.0})  # consistent: accepted
    sim.submit_settings({"gains.omega_y": 120.0})
    g = sim.pending_settings.gain
    assert g["p_y"] == pytest.approx(120.0**2 * p.mass_kg + stiffness, rel=1e-3) and g["r_y"] == pytest.approx(2 * zeta * 120.0 * p.mass_kg)


def test_a_setpoint_outside_the_travel_is_refused():
    sim = twin()
    with pytest.raises(ValidationError) as caught:
        sim.submit(command_from_dict({"setpoint": {"z": 2e-3}}))
    assert caught.value.field == "setpoint.z"


def test_a_pitch_setpoint_is_held_with_the_pd_s_offset():
    """No integral action: the compass-needle stiffness (K B_x < 0) pulls a commanded pitch
    further, to P sp / (P + K B_x) at equilibrium (the paper: 'a nonzero steady-state error')."""
    sim = levitated("digital", **{"setpoint.theta_y": 5e-3})
    sim.run_for(1.5)
    p = LamstfParams()
    position = sim.settings.gain["p_theta_y"]
    kb_x = p.vm_a_m2 * fields_at(bias_currents(p))["x"]
    assert sim.latest_sample()["angle/theta_y"] == pytest.approx(position * 5e-3 / (position + kb_x), rel=2e-2)


def test_analyze_on_the_command_line():
    out = subprocess.run([sys.executable, "-m", "server.cli", "analyze", "--rig", "lamstf", "--json"], capture_output=True, text=True, check=True)
    report = json.loads(out.stdout)
    assert report["rig"] == "lamstf" and report["mode"] == "digital" and report["controller_order"] == 5
    assert set(report["design"]) == set(AXES) and report["roll_off_rad_s"] == 750.0
    text = subprocess.run([sys.executable, "-m", "server.cli", "analyze", "--rig", "lamstf"], capture_output=True, text=True, check=True).stdout
    assert "analog frequency damping" in text and "85.39/0.649" in text and "theta_y = 0 rad" in text


# ------------------------------------------------------------------------------ over REST
def wait_for(condition, timeout=60.0):
    """``condition()``'s first true value, polled (generous: the machine may be busy)."""
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)
    return value


@pytest.fixture(scope="module")
def lamstf_service():
    """A real ``maglev-twin serve --rig lamstf``, shared by the REST tests below (each puts
    the design it changes back)."""
    from tests.service import ServiceProcess

    with ServiceProcess("--rig", "lamstf", twin_id="lamstf-rest") as svc:
        yield svc


def test_the_gains_endpoint_takes_either_pair_and_refuses_disagreement_over_http(lamstf_service):
    """omega/zeta or P/R per axis through PATCH /twin/gains, the other pair following; bad gains
    refused with the field named, nothing changed, the twin levitating throughout."""
    svc = lamstf_service
    assert svc.request("PATCH", "/twin/gains", {"omega_z": 100.0})[0] == 200
    settings = wait_for(lambda: (s := svc.get("/twin/state")["settings"])["gains.omega_z"] == 100.0 and s)
    p = LamstfParams()
    assert settings["gains.p_z"] == pytest.approx(100.0**2 * p.mass_kg + p.vm_a_m2 * TABLE_A2["xzz"], rel=1e-3)
    assert svc.request("PATCH", "/twin/gains", {"p_x": 200.0, "r_x": 3.0})[0] == 200
    settings = wait_for(lambda: (s := svc.get("/twin/state")["settings"])["gains.p_x"] == 200.0 and s)
    omega_x = settings["gains.omega_x"]
    for raw, code, field in (
        (b'{"omega_z": NaN}', 422, "gains.omega_z"),
        (b'{"zeta_y": 5}', 422, "gains.zeta_y"),
        (b'{"omega_z": 80, "p_z": 124.4}', 409, "gains.p_z"),
        (b'{"omega_q": 80}', 422, "gains.omega_q"),
    ):
        status, body = svc.request("PATCH", "/twin/gains", raw=raw)
        assert (status, body["field"]) == (code, field), body
    time.sleep(0.5)
    state = svc.get("/twin/state")
    assert state["settings"]["gains.omega_x"] == omega_x and state["settings"]["gains.omega_z"] == 100.0
    assert abs(state["channels"]["position/z"]) < 50e-6 and svc.get("/twin")["fault"] == ""


def test_an_unstable_design_is_accepted_and_said_to_be_unstable_over_http(lamstf_service):
    """Table 2 at 10 rad/s: the coupled pitch/x loop has a pole at about +16.8 1/s. PATCH
    answers 200 (a simulator may run it) with the analysis's largest real part, and GET /twin
    (the dashboard's status line) says so until the design is put back."""
    svc = lamstf_service
    design = {"gains.omega_theta_y": 75.0, "gains.omega_x": 75.0}
    try:
        status, receipt = svc.request("PATCH", "/twin/settings", {"gains.omega_theta_y": 10.0, "gains.omega_x": 10.0})
        assert status == 200, receipt
        stability = receipt["stability"]
        assert stability["stable"] is False and stability["largest_real_part_1_s"] == pytest.approx(16.8, abs=0.2)
        assert "UNSTABLE" in stability["text"] and stability["loop"] == "sampled"
        shown = wait_for(lambda: (s := svc.get("/twin")["stability"]) and s["stable"] is False and s)
        assert shown["largest_real_part_1_s"] == pytest.approx(stability["largest_real_part_1_s"])
        status, receipt = svc.request("PATCH", "/twin/gains", {"omega_theta_y": 30.0, "omega_x": 30.0})
        assert status == 200 and receipt["stability"]["stable"] is True and receipt["stability"]["largest_real_part_1_s"] < 0
    finally:
        assert svc.request("PATCH", "/twin/settings", design)[0] == 200
        assert svc.request("POST", "/twin/reset")[0] == 200
    assert wait_for(lambda: (s := svc.get("/twin")["stability"]) and s["stable"] is True)
