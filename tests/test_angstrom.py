"""The Angstrom Stage rig against its paper (Ludwick, Trumper, Holmes): Figs. 7-9, the
decoupling, the auto mode, the integrator, the analysis. The dampers and the geometry alone are
tested in tests/test_angstrom_model.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twin import Simulator, ValidationError, make_rig
from twin.analysis import analyze, complex_step_jacobian, linearize
from twin.commands import command_from_dict
from twin.rigs.angstrom import AXES, PROBE_RANGE_M, TICK_RATE_HZ, model, plant_rhs
from twin.rigs.angstrom import through_1_hz as one_hz

QUIET = {"params.sensor_noise": False}
ARM_M = 0.085  # a rotation's displacement at the platen's edge, for comparing it with a translation


def twin(mode: str = "position", seed: int = 0, **settings) -> Simulator:
    return Simulator(make_rig("angstrom"), seed=seed, settings={"mode": mode, **settings})


# ----------------------------------------------------------------------------------- Fig. 7, 8
def scan(seed: int = 0, **params) -> tuple[np.ndarray, np.ndarray, Simulator]:
    """Fig. 7: from x = +25 um at -2 um/s (open-loop velocity mode) to x = -20 um."""
    sim = twin("position", seed, **{"setpoint.x": 25e-6, **{f"params.{k}": v for k, v in params.items()}})
    sim.run_for(3.0)
    sim.submit_settings({"mode": "velocity", "setpoint.v_x": -2e-6})
    block = sim.run_for(22.5)
    return block.t_s, block.column("position/x"), sim


def test_fig_7_a_constant_velocity_scan_with_the_exact_model():
    t, x, sim = scan()
    slope, offset = np.polyfit(t, x, 1)
    deviation = x - (slope * t + offset)
    pose = np.zeros(6)
    damping = []
    for position in (x[0], x[-1]):
        pose[0] = position
        damping.append(model.damping_matrix(pose)[0, 0])
    print(f"b_xx along the scan: {damping[0]:,.0f} -> {damping[1]:,.0f} N s/m (x{damping[1] / damping[0]:.2f}); "
          f"the paper: 135,300 -> 369,200 (x2.73); velocity error {100 * (slope + 2e-6) / 2e-6:+.3f} %, "
          f"largest deviation from the best-fit line {np.abs(deviation).max() * 1e9:.1f} nm")
    assert x[0] == pytest.approx(25e-6, abs=10e-9) and x[-1] == pytest.approx(-20e-6, abs=0.2e-6)
    assert abs(slope + 2e-6) < 0.01 * 2e-6  # velocity error below 1 %
    assert np.abs(deviation).max() < 20e-9  # Fig. 8's bound, with a model that is exact
    assert damping[1] / damping[0] > 2.3  # while the damping changes by a large factor
    assert not sim.faults


def test_fig_8_mismatched_null_gaps_give_a_repeatable_deviation_pattern():
    """The paper's manufacturing errors: the true null gaps differ from the model's 300 and 100 um.
    The scan's deviation from its line then follows a pattern, the same run after run (different
    sensor noise), and larger than the exact model's."""
    mismatch = {"actuator_null_gap_error_m": 1e-6, "probe_null_gap_error_m": 0.5e-6}
    deviations = []
    for seed in (0, 1):
        t, x, _ = scan(seed, **mismatch)
        deviations.append(x - np.polyval(np.polyfit(t, x, 1), t))
    exact_t, exact_x, _ = scan()
    exact = np.abs(exact_x - np.polyval(np.polyfit(exact_t, exact_x, 1), exact_t)).max()
    print(f"deviation with 1 um / 0.5 um null-gap errors: {np.abs(deviations[0]).max() * 1e9:.1f} nm (exact model {exact * 1e9:.1f} nm)")
    assert np.corrcoef(deviations[0], deviations[1])[0, 1] > 0.99  # repeatable
    assert np.abs(deviations[0]).max() > 2 * exact


# -------------------------------------------------------------------------------------- Fig. 9
def test_fig_9_half_nanometre_steps_and_the_noise_through_a_1_hz_filter():
    """Position mode at 5 Hz with the documented probe noise (4.2 nm rms per sample, a 16-bit
    code of 1.53 nm): 0.5 nm steps are resolved, and the platen's position through the paper's
    1 Hz filter has a standard deviation of the order of its 0.05 nm. The ADC's 1.53 nm code is
    resolved because the noise dithers it and the FIR, the loop and the 1 Hz filter average it."""
    sim = twin("position", seed=3)
    sim.run_for(1.0)
    quiet = sim.run_for(60.0)
    # Expected for y, read by one probe (c1): the noise's density, sqrt(2 / 22.3 kHz) x 4.2 nm =
    # 0.040 nm/sqrt(Hz), through the 1 Hz filter and the 5 Hz loop (noise bandwidth (pi/2) 5/6 Hz):
    # 0.046 nm. x is read by two probes (c2, c3), so its noise is 1/sqrt(2) of that.
    sigma = one_hz(quiet.column("position/y"))[3 * 743:].std()
    sigma_x = one_hz(quiet.column("position/x"))[3 * 743:].std()
    levels = []
    for k in range(1, 5):
        sim.submit_settings({"setpoint.x": 0.5e-9 * k})
        x = one_hz(sim.run_for(2.0).column("position/x"))
        levels.append(x[-370:].mean())
    steps = np.diff(levels)
    print(f"noise through 1 Hz: y {sigma * 1e9:.3f} nm, x {sigma_x * 1e9:.3f} nm (paper: about 0.05 nm); "
          f"steps {np.round(steps * 1e9, 3)} nm; ADC code {2 * PROBE_RANGE_M / 65536 * 1e9:.2f} nm")
    assert 0.035e-9 < sigma < 0.06e-9 and 0.6 < sigma_x / sigma < 0.85
    assert np.all(np.abs(steps - 0.5e-9) < 0.2e-9)


# ---------------------------------------------------------------------------------- decoupling
@pytest.mark.parametrize("axis,step", [("x", 1e-6), ("z", 1e-6), ("theta_x", 10e-6), ("theta_z", 10e-6)])
def test_a_step_in_one_axis_moves_every_other_axis_by_less_than_1_percent(axis, step):
    sim = twin("position", **QUIET)
    sim.run_for(0.5)
    sim.submit_settings({f"setpoint.{axis}": step})
    block = sim.run_for(1.5)
    k = AXES.index(axis)
    arm = lambda j: ARM_M if j >= 3 else 1.0  # noqa: E731 - a rotation's displacement at the edge
    moved = block.data[:, k][-1]
    assert moved == pytest.approx(step, rel=1e-3)
    for j in range(6):
        if j != k:
            assert np.abs(block.data[:, j]).max() * arm(j) < 0.01 * step * arm(k), AXES[j]


# --------------------------------------------------------------------------------------- auto
def test_auto_scans_then_switches_each_axis_at_100_nm_with_events():
    sim = twin("auto", **QUIET)
    sim.run_for(0.2)
    sim.submit_settings({"setpoint.x": 2e-6})
    block = sim.run_for(2.0)
    levels = [e for e in sim.events if e.kind == "level" and e.data["channel"] == "submode/x"]
    assert [e.data["value"] for e in levels] == ["velocity", "position"]
    to_position = levels[1].tick - block.seq
    error = block.column("error/x")
    assert abs(error[to_position - 1]) == pytest.approx(100e-9, abs=5e-9)  # the last tick above 100 nm
    velocity = block.column("velocity/x")[levels[0].tick - block.seq + 20:to_position - 5]
    assert velocity == pytest.approx(2e-6, rel=0.01)  # the scan speed, constant
    assert block.column("position/x")[-1] == pytest.approx(2e-6, abs=2e-9)
    assert all(e.data["channel"] == "submode/x" for e in sim.events if e.kind == "level")  # the other axes stayed


def test_entering_position_from_velocity_holds_where_the_platen_is():
    sim = twin("velocity", **QUIET, **{"setpoint.v_y": 5e-6})
    sim.run_for(1.0)
    sim.submit_settings({"mode": "position"})
    block = sim.run_for(0.5)
    assert sim.settings.setpoint["y"] == pytest.approx(5e-6, rel=0.02)  # the target became the pose
    assert np.abs(np.diff(block.column("position/y"))).max() < 10e-9  # no jump


# ----------------------------------------------------------------------------------- integrator
def test_the_tick_integration_matches_a_fine_radau_reference():
    """The kernel freezes B and the forces per tick and integrates the 30 sensor periods exactly;
    a Radau reference with continuous B(q) and forces, the twin's own currents held per tick."""
    sim = twin("position", **QUIET)
    sim.run_for(0.2)
    sim.submit_settings({"setpoint.x": 5e-6, "setpoint.theta_z": 20e-6})
    start = sim.state[:12].copy()
    block = sim.run(12)
    rig = sim.rig
    null = rig.true_null_gaps(sim.settings.active_params)
    mass = np.diag(model.mass_matrix())
    currents = block.data[:, [sim.info.channel_index(f"current/a{k}") for k in range(1, 13)]]
    x, dt = start, 1.0 / TICK_RATE_HZ
    worst = 0.0
    def rhs(s: np.ndarray, held: np.ndarray) -> np.ndarray:
        return plant_rhs(s, held, null, mass)

    for k in range(len(block) - 1):
        held = currents[k]
        sol = solve_ivp(lambda _t, s, i=held: rhs(s, i), (0, dt), x, method="Radau", rtol=1e-9, atol=1e-15,
                        jac=lambda _t, s, i=held: complex_step_jacobian(rhs, s, i)[0])
        x = sol.y[:, -1]
        worst = max(worst, np.abs(x[:3] - block.data[k + 1, :3]).max())
    moved = np.abs(block.data[-1, :3] - block.data[0, :3]).max()
    print(f"12 ticks at the controller's largest speed: moved {moved * 1e9:.1f} nm, largest difference {worst * 1e12:.2f} pm")
    assert moved > 1e-6 and worst < 1e-5 * moved


# ------------------------------------------------------------------------------------ analysis
def test_the_analysis_the_damping_matrix_and_the_loops_poles():
    """Position mode, ideal (noise and quantization off): the damping matrix at the operating point,
    open-loop poles (the damped masses, ~16 us, and near-zero integrators), and closed loop at
    -2 pi 5 Hz per axis (the feedback linearization makes each axis 1/s)."""
    rig = make_rig("angstrom")
    settings = twin().settings
    report = analyze(rig, settings)
    b = np.array(report["damping_matrix"])
    assert b == pytest.approx(model.damping_matrix(np.zeros(6)), rel=1e-9)
    lin = linearize(rig, settings)
    slow = sorted(p.real for p in lin.closed_loop_poles if abs(p) < 1e3)
    assert slow == pytest.approx([-2 * np.pi * 5.0] * 6, rel=2e-3)
    fast = [p.real for p in lin.open_loop_poles if abs(p) > 1e3]
    assert len(fast) == 6 and max(fast) < -3e4  # the mass on its films: tau < 40 us
    sampled = [p for p in lin.sampled_closed_loop_poles]
    assert max(p.real for p in sampled) < 0 and report["sensor_oversample"] == 30


def test_bad_input_is_refused_and_changes_nothing():
    sim = twin()
    before = sim.settings
    for command, field in (
        ({"setpoint": {"x": 60e-6}}, "setpoint.x"),
        ({"setpoint": {"theta_z": float("nan")}}, "setpoint.theta_z"),
        ({"gains": {"bandwidth_x": 0.0}}, "gains.bandwidth_x"),
        ({"gains": {"bw": 5}}, "gains.bw"),
    ):
        with pytest.raises(ValidationError) as caught:
            sim.submit(command_from_dict(command))
        assert caught.value.field == field
    sim.run(1)
    assert sim.settings == before


def test_analyze_on_the_command_line_prints_the_damping_matrix():
    import subprocess
    import sys

    text = subprocess.run([sys.executable, "-m", "server.cli", "analyze", "--rig", "angstrom"], capture_output=True, text=True, check=True).stdout
    assert "damping matrix at the operating point" in text and "1.925e+05" in text  # b_xx at the nominal gaps
    assert "sampled closed loop poles" in text


def test_dac_quantization_is_a_validated_param_and_off_leaves_the_currents_exact():
    """params.dac_quantization (default on: the paper's 12-bit DAC) switches the DAC's rounding
    of the currents off at the next reset; a bad value is refused naming the field."""
    sim = twin()
    before = sim.settings
    for value in (2, 0.5, "maybe", float("nan")):
        with pytest.raises(ValidationError) as caught:
            sim.submit(command_from_dict({"params": {"dac_quantization": value}}))
        assert caught.value.field == "params.dac_quantization"
    assert sim.settings == before
    lsb = 2 * 1.0 / 2**12  # A: +-current_limit_a over 4096 codes
    for on in (True, False):
        run = Simulator(make_rig("angstrom"), settings={"mode": "velocity", "setpoint.v_x": -2e-6, "params.dac_quantization": on})
        currents = np.concatenate([run.run_for(0.2).column(f"current/a{k}") for k in range(1, 13)])
        codes = currents / lsb
        on_codes = np.allclose(codes, np.round(codes), atol=1e-6)
        assert on_codes == on, on  # on: every current a whole number of codes; off: not


def test_a_design_without_an_equilibrium_is_said_so_not_a_server_error():
    """Found by the API fuzzer (issue 25): a probe null-gap error at its 20 um limit leaves no
    equilibrium the controller can reach (the Newton step's Jacobian is singular), and GET
    /api/twin answered 500 with numpy's LinAlgError. The stability now says so."""
    from twin.analysis import design_stability

    sim = Simulator(make_rig("angstrom"), settings={"params.probe_null_gap_error_m": 2e-5 - 1e-12})
    stability = design_stability(sim.rig, sim.settings)
    assert stability["stable"] is None and "no equilibrium the controller can hold" in stability["text"]
