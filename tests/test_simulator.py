"""The simulator core and the commands, parametrized over the rig registry."""

import math

import numpy as np
import pytest

from twin import (
    ConflictError,
    Disturb,
    Reset,
    SetGains,
    SetMode,
    SetParams,
    SetSetpoint,
    Simulator,
    ValidationError,
    make_rig,
)
from twin.rigs import RIGS
from twin.schedule import Schedule, run_schedule

RIG_NAMES = sorted(RIGS)


def first(rig_name):
    sim = Simulator(make_rig(rig_name))
    mode = sim.info.modes[0]
    return sim, mode, mode.setpoints[0], mode.gains[0]


@pytest.mark.parametrize("rig_name", RIG_NAMES)
def test_same_seed_same_trace_however_the_run_is_cut(rig_name):
    sim_a, mode, axis, gain = first(rig_name)
    sim_b = Simulator(make_rig(rig_name))
    whole = sim_a.run(1000)
    parts = [sim_b.run(n) for n in (1, 99, 300, 600)]
    np.testing.assert_array_equal(whole.data, np.concatenate([p.data for p in parts]))
    other = Simulator(make_rig(rig_name), seed=1).run(1000)
    assert not np.array_equal(whole.data, other.data)


@pytest.mark.parametrize("rig_name", RIG_NAMES)
def test_commands_apply_at_the_next_tick_and_are_recorded(rig_name):
    sim, mode, axis, gain = first(rig_name)
    sim.run(10)
    target = (axis.minimum + axis.maximum) / 2
    sim.submit(SetSetpoint({axis.name: target}))
    assert sim.settings.setpoint[axis.name] == axis.default  # queued, not yet applied
    block = sim.run(5)
    assert block.column(f"setpoint/{axis.name}")[0] == target
    event = sim.events[-1]
    assert (event.kind, event.tick, event.t_s, event.data) == ("setpoint", 10, 10 * sim.info.dt_s, {axis.name: target})
    assert block.seq == 10 and block.t_s[0] == pytest.approx(10 * sim.info.dt_s)


BAD_VALUES = [math.nan, math.inf, -math.inf, "1.0", None, True, [1.0], {"v": 1}]


@pytest.mark.parametrize("rig_name", RIG_NAMES)
@pytest.mark.parametrize("value", BAD_VALUES, ids=repr)
def test_bad_values_are_refused_naming_the_field_and_change_nothing(rig_name, value):
    sim, mode, axis, gain = first(rig_name)
    sim.run(3)
    before_state, before_settings = sim.state, sim.pending_settings
    for command, field in [
        (SetSetpoint({axis.name: value}), f"setpoint.{axis.name}"),
        (SetGains({gain.name: value}), f"gains.{gain.name}"),
        (Disturb({sim.info.disturbances[0].name: value}, 0.01), f"disturbance.{sim.info.disturbances[0].name}"),
        (SetParams({sim.info.params[-1].name: value}), f"params.{sim.info.params[-1].name}"),
    ]:
        with pytest.raises(ValidationError) as caught:
            sim.submit(command)
        assert caught.value.field == field
        assert field in str(caught.value)
    assert sim.pending_settings == before_settings
    np.testing.assert_array_equal(sim.state, before_state)
    sim.run(1)
    assert [e for e in sim.events if e.kind not in ("alarm", "fault")] == []  # no command was recorded


@pytest.mark.parametrize("rig_name", RIG_NAMES)
def test_out_of_travel_unknown_names_and_wrong_modes_are_refused(rig_name):
    sim, mode, axis, gain = first(rig_name)
    before = sim.pending_settings
    cases = [
        (SetSetpoint({axis.name: axis.maximum + 1e-3}), ValidationError, f"setpoint.{axis.name}", "outside"),
        (SetSetpoint({axis.name: axis.minimum - 1e-3}), ValidationError, f"setpoint.{axis.name}", "outside"),
        (SetGains({gain.name: gain.maximum * 2 + 1}), ValidationError, f"gains.{gain.name}", "outside"),
        (SetGains({"no_such_gain": 1.0}), ValidationError, "gains.no_such_gain", "unknown"),
        (SetSetpoint({"no_such_axis": 1.0}), ValidationError, "setpoint.no_such_axis", "unknown"),
        (SetSetpoint({}), ValidationError, "setpoint", "non-empty"),
        (SetMode("no_such_mode"), ValidationError, "mode", "unknown mode"),
        (SetMode(3), ValidationError, "mode", "unknown mode"),
        (Disturb({sim.info.disturbances[0].name: 0.0}, -1.0), ValidationError, "disturbance.duration_s", "outside"),
        (Disturb({sim.info.disturbances[0].name: 0.0}, math.nan), ValidationError, "disturbance.duration_s", "finite"),
    ]
    for command, error, field, text in cases:
        with pytest.raises(error) as caught:
            sim.submit(command)
        assert caught.value.field == field and text in caught.value.message
    assert sim.pending_settings == before


def test_a_setting_of_another_rig_is_a_conflict_naming_that_rig_and_one_no_rig_has_is_invalid():
    """A name of another rig is in the API's schema (the union over rigs) and fits the twin once
    it runs that rig: 409 naming the rig, as for another mode (issue 25: the README said 409 and
    the twin answered 422). A name no rig has stays 422."""
    sim = Simulator(make_rig("balls"))
    before = sim.pending_settings
    for command, field, rigs in [(SetSetpoint({"theta_y": 0.0}), "setpoint.theta_y", "'lamstf' and 'angstrom'"),
                                 (SetGains({"omega_x": 50.0}), "gains.omega_x", "'lamstf'")]:
        with pytest.raises(ConflictError) as caught:
            sim.submit(command)
        assert caught.value.field == field and f"rig {rigs}" in caught.value.message, caught.value
    with pytest.raises(ValidationError) as caught:
        sim.submit(SetSetpoint({"theta_q": 0.0}))
    assert caught.value.field == "setpoint.theta_q" and "unknown" in caught.value.message
    assert sim.pending_settings == before


def test_a_setpoint_of_another_mode_is_a_conflict():
    sim = Simulator(make_rig("balls"))
    with pytest.raises(ConflictError) as caught:
        sim.submit(SetSetpoint({"z2": 0.035}))
    assert caught.value.field == "setpoint.z2" and "indirect" in caught.value.message
    sim.submit(SetMode("indirect"))  # validation follows the queue: z2 exists after the switch
    sim.submit(SetSetpoint({"z2": 0.035}))
    sim.run(1)
    assert sim.settings.mode == "indirect" and sim.settings.setpoint["z2"] == 0.035


def test_submit_settings_is_all_or_nothing():
    sim = Simulator(make_rig("balls"))
    with pytest.raises(ValidationError) as caught:
        sim.submit_settings({"gains.k1": 100.0, "gains.k2": math.nan})
    assert caught.value.field == "gains.k2"
    sim.run(1)
    assert sim.settings.gain["k1"] == 125.0


def test_disturbance_lasts_its_duration_and_reset_restores_the_initial_state():
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False})
    sim.run(500)
    sim.submit(Disturb({"force/pm": 0.01}, 0.010))
    block = sim.run(100)
    moved = block.column("position/z1")
    assert moved[15] > moved[0]  # pushed down
    assert [e.kind for e in sim.events] == ["disturbance"]
    sim.submit(Reset())
    block = sim.run(1)
    np.testing.assert_array_equal(block.data, Simulator(make_rig("balls"), settings={"params.sensor_noise": False}).run(1).data)


def test_schedule_errors_name_the_command_and_the_field():
    base = {"rig": "balls", "duration_s": 1.0}
    with pytest.raises(ValidationError) as caught:
        Schedule.from_dict({**base, "commands": [{"t": 0.1, "gains": {"k1": 1.0}}, {"t": 0.2, "gains": {"k1": math.nan}}]})
    assert caught.value.field == "commands[1].gains.k1"
    with pytest.raises(ValidationError) as caught:
        Schedule.from_dict({**base, "commands": [{"t": 2.0, "reset": True}]})
    assert caught.value.field == "commands[0].t"
    with pytest.raises(ConflictError) as caught:
        Schedule.from_dict({**base, "commands": [{"t": 0.1, "setpoint": {"z2": 0.035}}]})
    assert caught.value.field == "commands[0].setpoint.z2"
    with pytest.raises(ValidationError) as caught:
        Schedule.from_dict({**base, "duration_s": "long"})
    assert caught.value.field == "duration_s"
    with pytest.raises(ValidationError) as caught:
        Schedule.from_dict({**base, "rig": "nope"})
    assert caught.value.field == "rig"


def test_schedule_applies_each_command_at_its_tick():
    schedule = Schedule.from_dict(
        {
            "rig": "balls",
            "duration_s": 0.5,
            "settings": {"params.sensor_noise": False},
            "commands": [{"t": 0.2, "setpoint": {"z1": 0.0175}}, {"t": 0.3, "reset": True}],
        }
    )
    block, events, sim = run_schedule(schedule, chunk_s=0.07)
    assert len(block) == 500 and block.seq == 0
    assert [(e.kind, e.tick) for e in events] == [("setpoint", 200), ("reset", 300)]
    sp = block.column("setpoint/z1")
    assert sp[199] == 0.01761 and sp[200] == 0.0175
    # a reset restarts the bodies from rest and keeps the settings
    assert sp[300] == 0.0175 and block.column("position/z1")[300] == 0.017


def test_an_enumerated_channel_emits_an_event_at_the_tick_it_changes():
    from dataclasses import replace

    from twin.rigs.balls import BallsRig

    class Levelled(BallsRig):  # the mode channel declared as enumerated: a sub-mode stand-in
        info = replace(BallsRig.info, channels=tuple(
            replace(c, levels=("single", "indirect")) if c.name == "mode" else c for c in BallsRig.info.channels
        ))

    sim = Simulator(Levelled(), settings={"params.sensor_noise": False})
    sim.run(10)
    assert [e.kind for e in sim.events if e.kind == "level"] == []  # the first value is no change
    sim.submit(SetMode("indirect"))
    sim.run(5)
    level = [e for e in sim.events if e.kind == "level"]
    assert [(e.tick, e.data) for e in level] == [(10, {"channel": "mode", "value": "indirect", "from": "single"})]
    assert Levelled.info.as_dict()["channels"][Levelled.info.channel_index("mode")]["levels"] == ["single", "indirect"]


def test_a_disturbance_on_one_input_leaves_a_pulse_running_on_another():
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, "mode": "indirect"})
    sim.run(2000)
    sim.submit(Disturb({"force/pm": 0.002}, 0.050))  # 50 ticks
    sim.run(10)
    sim.submit(Disturb({"force/target": 0.001}, 0.010))  # 10 ticks, must not cancel the PM's pulse
    sim.run(5)
    assert list(sim._disturbance) == [0.002, 0.001]
    sim.run(15)  # the target's pulse is over, the PM's runs on to tick 2050
    assert list(sim._disturbance) == [0.002, 0.0]
    sim.run(19)  # tick 2049: the PM's last
    assert list(sim._disturbance) == [0.002, 0.0]
    sim.run(1)
    assert list(sim._disturbance) == [0.0, 0.0]
