"""Mode external (issue 14) on each rig that has it: the sensor reading handed out does not depend
on the tick's command, a command reaches the coils through the rig's own limits (and delay), a
silent controller is lost and the rig's own controller takes over, and the switches between
external and its fallback are bumpless. balls is here for comparison (it was first)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from twin import Reset, SetMode, Simulator, make_rig
from twin.external import EXTERNAL_MODE

QUIET = {"params.sensor_noise": False}


@dataclass(frozen=True)
class Case:
    rig: str
    positions: tuple[str, ...]  # position channels (their row value is the state at the tick's start)
    errors: dict[str, float]  # error channels the fallback keeps small: the bound after 1 s of it
    saturation: str  # the rig's alarm for a clamped current
    settle_s: float  # the fallback brings the body to its setpoint in this long from the start


CASES = {
    "balls": Case("balls", ("position/z1",), {"error/z1": 0.2e-3}, "coil_saturated", 1.0),
    "lamstf": Case(
        "lamstf", ("angle/theta_y", "angle/theta_z", "position/x", "position/y", "position/z"),
        {"error/theta_y": 0.5e-3, "error/theta_z": 0.5e-3, "error/x": 20e-6, "error/y": 20e-6, "error/z": 20e-6},
        "coil_saturated", 1.0,
    ),
    "angstrom": Case(
        "angstrom", ("position/x", "position/y", "position/z", "angle/theta_x", "angle/theta_y", "angle/theta_z"),
        {"error/x": 5e-9, "error/y": 5e-9, "error/z": 5e-9, "error/theta_x": 1e-6, "error/theta_y": 1e-6, "error/theta_z": 1e-6},
        "current_limited", 0.5,
    ),
}
RIGS = sorted(CASES)


def columns(sim: Simulator, names) -> list[int]:
    return [sim.info.channel_index(n) for n in names]


def settled(rig_name: str, **settings) -> Simulator:
    """A twin held by its own (fallback) controller for a while, so that the body is levitated
    and the controller's memory is not at its start."""
    rig = make_rig(rig_name)
    sim = Simulator(rig, settings={"mode": rig.external.fallback_mode, **settings})
    sim.run_for(CASES[rig_name].settle_s)
    return sim


def external_settings(sim: Simulator):
    """``sim``'s settings switched to mode external (the rig's own mode-change hook applied)."""
    sim.submit(SetMode(EXTERNAL_MODE))
    return sim._next_settings


def rest_command(rig) -> np.ndarray:
    return np.array([a.default for a in rig.external.actuators])


def in_range_command(rig, last_row: np.ndarray, sim: Simulator) -> np.ndarray:
    """The fallback's last output: inside the actuators' range and near what holds the body."""
    return last_row[columns(sim, rig.external.actuator_names)].copy()


@pytest.mark.parametrize("rig_name", RIGS)
def test_the_external_spec_names_channels_and_the_catalog_has_the_mode(rig_name):
    rig = make_rig(rig_name)
    spec = rig.external
    names = rig.info.channel_names
    assert set(spec.sensors) <= set(names) and set(spec.actuator_names) <= set(names)
    assert spec.fallback_mode in rig.info.mode_names and EXTERNAL_MODE in rig.info.mode_names
    assert "controller_lost" in [f.name for f in rig.info.faults]
    assert "controller_late" in [f.name for f in rig.info.alarms]
    for a in spec.actuators:
        assert a.unit == "A" and a.minimum <= a.default <= a.maximum


# ------------------------------------------------------------------------------ the sensors
@pytest.mark.parametrize("rig_name", RIGS)
def test_a_ticks_sensor_reading_does_not_depend_on_its_command(rig_name):
    sim = settled(rig_name)
    rig, spec = sim.rig, sim.rig.external
    settings = external_settings(sim)
    state = sim.state
    disturbance = np.zeros(len(sim.info.disturbances))
    lo, hi = np.array([a.minimum for a in spec.actuators]), np.array([a.maximum for a in spec.actuators])
    sensors = columns(sim, spec.sensors)
    rows = []
    for command in (lo, hi, 0.5 * (lo + hi)):
        rng = np.random.default_rng(7)  # the same draws for each
        end, out = rig.advance(state, settings, disturbance, 3, rng, command=command)
        rows.append((end, out))
        np.testing.assert_array_equal(state, sim.state)  # advance leaves its input alone
    for end, out in rows[1:]:
        np.testing.assert_array_equal(out[0, sensors], rows[0][1][0, sensors])
        assert not np.array_equal(end, rows[0][0])  # the commands did act (on the next ticks' readings)
    assert np.isfinite(rows[0][1][0, sensors[0]])  # (balls: measured/z2 is NaN, no target in external)


# ---------------------------------------------------------------------------- the actuators
@pytest.mark.parametrize("rig_name", RIGS)
def test_a_command_reaches_the_current_channels_and_beyond_range_it_is_clamped_with_the_alarm(rig_name):
    sim = settled(rig_name, **QUIET)
    rig, spec, case = sim.rig, sim.rig.external, CASES[rig_name]
    settings = external_settings(sim)
    disturbance = np.zeros(len(sim.info.disturbances))
    currents, alarm = columns(sim, spec.actuator_names), sim.info.channel_index("alarm")
    saturated = 1 << [a.name for a in sim.info.alarms].index(case.saturation)
    limit = settings.active_params["current_limit_a"]
    # the DAC's step where there is one (angstrom: 12 bits over +-limit), else exact
    step = 2 * limit / 2**12 if rig_name == "angstrom" else 0.0

    held = sim.run(1).data[-1]
    command = in_range_command(rig, held, sim)
    state, out = rig.advance(sim.state, settings, disturbance, 5, np.random.default_rng(1), command=command)
    assert np.all(np.abs(out[:, currents] - command) <= 0.5 * step + 1e-12)
    assert not np.any(out[:, alarm].astype(np.int64) & saturated)
    if rig_name == "lamstf":  # the command is what the coils hold over the next tick's 0.43 ms delay
        np.testing.assert_array_equal(state[rig.state_names.index("held_i1"):][:5], command)

    beyond = command.copy()
    beyond[0] = spec.actuators[0].maximum + 0.5 * limit
    _, out = rig.advance(sim.state, settings, disturbance, 1, np.random.default_rng(1), command=beyond)
    assert out[0, currents[0]] == limit
    assert out[0, alarm].astype(np.int64) & saturated
    np.testing.assert_allclose(out[0, currents[1:]], command[1:], atol=0.5 * step + 1e-12)

    below = command.copy()
    below[0] = -limit - 1.0 if spec.actuators[0].minimum < 0 else -0.1
    _, out = rig.advance(sim.state, settings, disturbance, 1, np.random.default_rng(1), command=below)
    assert out[0, currents[0]] == max(spec.actuators[0].minimum, -limit)
    assert out[0, alarm].astype(np.int64) & saturated


def test_lamstf_the_computational_delay_applies_to_the_external_command():
    """A step of the command acts 0.43 ms after the sample, as digital's output does: over the
    tick it moves the element by about (1 - 0.43) of what it does without the delay."""
    effect = {}
    for delay in (0.0, 0.43e-3):
        sim = settled("lamstf", **QUIET, **{"params.computational_delay_s": delay})
        settings = external_settings(sim)
        command = in_range_command(sim.rig, sim.run(1).data[-1], sim)
        ends = [sim.rig.advance(sim.state, settings, np.zeros(5), 1, np.random.default_rng(1), command=command + step)[0][5:10]
                for step in (0.0, 0.5)]  # the velocities after the tick, without and with a 0.5 A step
        effect[delay] = ends[1] - ends[0]
    np.testing.assert_allclose(effect[0.43e-3], (1.0 - 0.43) * effect[0.0], atol=0.02 * np.max(np.abs(effect[0.0])))


# ---------------------------------------------------------------------------- a lost controller
def assert_held(sim: Simulator, block, case: Case) -> None:
    """The rig's own controller holds the body: no fault but controller_lost, small errors."""
    assert set(sim.faults) <= {"controller_lost"}
    tail = block.data[len(block) // 2:]
    for name, bound in case.errors.items():
        assert np.max(np.abs(tail[:, sim.info.channel_index(name)])) < bound, name


@pytest.mark.parametrize("rig_name", RIGS)
def test_before_its_first_reply_a_silent_controller_is_not_lost_and_the_own_controller_holds(rig_name):
    """Nothing ever answers: the readings go out every tick, the rig's own controller holds the
    body (twin.external: not engaged), mode stays external, nothing is missed or lost."""
    rig = make_rig(rig_name)
    case, spec = CASES[rig_name], rig.external
    sim = settled(rig_name)
    sim.submit(SetMode(EXTERNAL_MODE))
    asked = []

    def nobody(tick, t, sensors):
        asked.append((tick, sensors.copy()))
        return None

    block = sim.run_external(round((spec.timeout_s + 1.0) * sim.info.tick_rate_hz), nobody)
    assert len(asked) == len(block) and all(len(s) == len(spec.sensors) and np.isfinite(s[0]) for _, s in asked)
    assert sim.settings.mode == EXTERNAL_MODE and np.all(block.column("mode") == sim.info.mode_names.index(EXTERNAL_MODE))
    assert sim.faults == [] and not sim.external.lost and sim.external.missed == 0
    assert_held(sim, block, case)


@pytest.mark.parametrize("rig_name", RIGS)
def test_a_controller_that_goes_silent_is_lost_within_the_timeout_and_the_fallback_holds_the_body(rig_name):
    """It answers (the fallback's last output, held) for 10 ticks, then nothing: lost the rig's
    timeout (ExternalSpec.timeout_s) after its last reply, the fallback mode from the next tick,
    which holds the body; a reset clears controller_lost."""
    rig = make_rig(rig_name)
    case, spec = CASES[rig_name], rig.external
    sim = settled(rig_name)
    timeout = spec.timeout_s
    command = in_range_command(rig, sim.run(1).data[-1], sim)
    sim.submit(SetMode(EXTERNAL_MODE))
    asked = []

    def then_silent(tick, t, sensors):
        asked.append(t)
        return {"tick": tick, "actuators": command.tolist()} if len(asked) <= 10 else None

    block = sim.run_external(10 + round((timeout + 0.05) * sim.info.tick_rate_hz), then_silent)
    assert sim.faults == ["controller_lost"] and sim.settings.mode == spec.fallback_mode
    lost = [e for e in sim.events if e.kind == "fault" and "controller_lost" in e.data["raised"]]
    assert len(lost) == 1
    assert lost[0].t_s - asked[9] <= timeout + 2 * sim.info.dt_s
    assert len(asked) == 10 + math.ceil(timeout * sim.info.tick_rate_hz - 1e-9)  # asked every tick until lost, then no more
    fallback = sim.info.mode_names.index(spec.fallback_mode)
    assert np.all(block.column("mode")[len(asked):] == fallback)

    block = sim.run_for(1.0)  # the rig's own controller holds the body
    assert sim.faults == ["controller_lost"] and np.all(block.column("mode") == fallback)
    assert_held(sim, block, case)

    sim.submit(Reset())
    sim.run_for(0.2)
    assert sim.faults == [] and sim.fault == ""


# --------------------------------------------------------------------------- bumpless switches
@pytest.mark.parametrize("rig_name", RIGS)
def test_switching_to_external_and_back_keeps_the_state(rig_name):
    sim = settled(rig_name, **QUIET)
    rig, case, spec = sim.rig, CASES[rig_name], sim.rig.external
    positions = columns(sim, case.positions)
    last = sim.run(1).data[-1]
    command = in_range_command(rig, last, sim)  # the fallback's last output, held from outside

    before = sim.state
    ext_state, _ = rig.on_mode_change(before, external_settings(sim))
    np.testing.assert_array_equal(ext_state, before)  # the whole state: plant and controller memory

    def holding(tick, t, sensors):
        return {"tick": tick, "actuators": command.tolist()}

    block = sim.run_external(20, holding)
    assert sim.settings.mode == EXTERNAL_MODE and sim.external.accepted == 20
    start = block.data[0, positions]
    assert np.all(np.abs(start - last[positions]) <= np.abs(block.data[1, positions] - start) + 1e-15)
    np.testing.assert_allclose(block.data[:, columns(sim, spec.actuator_names)], np.broadcast_to(command, (20, len(command))), atol=1e-9)

    in_external = sim.state
    sim.submit(SetMode(spec.fallback_mode))
    np.testing.assert_array_equal(rig.on_mode_change(in_external, sim._next_settings)[0], in_external)
    back = sim.run(1)
    np.testing.assert_array_equal(back.data[0, positions], in_external[[rig.state_names.index(n) for n in _state_names(rig_name)]])
    held = sim.run_for(0.5)
    assert sim.faults == []
    for name, bound in case.errors.items():
        assert np.max(np.abs(held.data[:, sim.info.channel_index(name)])) < 10 * bound, name


def _state_names(rig_name: str) -> tuple[str, ...]:
    """The state entries the position channels report."""
    return {
        "balls": ("z1",),
        "lamstf": ("theta_y", "theta_z", "x", "y", "z"),
        "angstrom": ("x", "y", "z", "theta_x", "theta_y", "theta_z"),
    }[rig_name]


def test_angstrom_from_velocity_into_external_the_targets_become_the_pose_as_for_position():
    sim = Simulator(make_rig("angstrom"), settings={"mode": "velocity", "setpoint.v_z": 20e-6, **QUIET})
    sim.run_for(0.2)
    sim.submit(SetMode(EXTERNAL_MODE))
    sim.run(1)
    target = sim.settings.setpoint
    assert target == sim.settings.setpoints["position"] == sim.settings.setpoints["auto"]
    assert target["z"] > 3e-6  # 0.2 s at 20 um/s


def test_lamstf_the_analysed_controller_reads_the_sensors_external_hands_out():
    """analyze --json's linearization names its outputs by the external sensors: for lamstf its C
    is the shadow sensors' geometry (not the pose the lead networks act on), and the loop is the
    same as from the pose."""
    from twin.analysis import analyze, linearize
    from twin.rigs.lamstf import sensor_readings
    from twin.rigs.lamstf.model import lead_controller

    sim = Simulator(make_rig("lamstf"), settings={"setpoint.theta_y": 5e-3, "setpoint.x": 0.2e-3})
    report = analyze(sim.rig, sim.settings)["linearization"]
    assert report["output_names"] == list(sim.rig.external.sensors)
    pose = np.array(report["x_op"][:5])

    def readings(q):
        out = np.empty(5)
        sensor_readings(q, out)
        return out

    numeric = np.column_stack([(readings(pose + 1e-7 * e) - readings(pose - 1e-7 * e)) / 2e-7 for e in np.eye(5)])
    np.testing.assert_allclose(np.array(report["c"])[:, :5], numeric, atol=1e-9)
    pose_in = lead_controller(sim.rig.params, *sim.rig._gains(sim.settings))  # the design, pose in
    model = linearize(sim.rig, sim.settings).controller
    np.testing.assert_allclose(model.d @ model.measured, pose_in.d @ pose_in.measured, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(model.b @ model.measured, pose_in.b @ pose_in.measured, rtol=1e-9, atol=1e-9)
