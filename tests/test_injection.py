"""Physical faults on every rig (issue 12): injected failures (``inject.<name>``), gains that
destabilize the loop and disturbances beyond what the controller holds each end in a fault or
alarm of the rig's catalog, with every published channel finite, and a reset recovers."""

from __future__ import annotations

import numpy as np
import pytest

from twin import Reset, SetGains, SetInjections, Simulator, ValidationError, make_rig
from twin.analysis import linearize, sampled_poles
from twin.commands import command_from_dict
from twin.rigs import RIGS
from twin.schedule import Schedule, run_schedule

QUIET = {"params.sensor_noise": False}
INJECTIONS = [(rig, spec.name) for rig in sorted(RIGS) for spec in make_rig(rig).info.injections]
SETTLE_S = {"balls": 0.5, "lamstf": 0.3, "angstrom": 0.05}
"""Long enough for each rig's default loop to hold its body at the setpoint from a reset."""
RECOVER_S = 1.0


def flags_raised(sim: Simulator, events=None) -> dict[str, int]:
    """Fault and alarm names raised in ``events`` (default: the simulator's), with the first tick."""
    first: dict[str, int] = {}
    for event in sim.events if events is None else events:
        if event.kind in ("fault", "alarm"):
            for name in event.data["raised"]:
                first.setdefault(name, event.tick)
    return first


def assert_published_finite(sim: Simulator, data: np.ndarray) -> None:
    """Every channel of every row finite, but those of a body the mode does not have (NaN by
    design, published as null); the full state finite too (clamped, never a NaN)."""
    absent = {sim.info.channel_index(n) for n in sim.info.mode(sim.settings.mode).absent}
    present = [i for i in range(len(sim.info.channels)) if i not in absent]
    assert np.all(np.isfinite(data[:, present])), [sim.info.channel_names[i] for i in present if not np.all(np.isfinite(data[:, i]))]
    assert np.all(np.isnan(data[:, sorted(absent)]))
    assert np.all(np.isfinite(sim.state))


def assert_clamped(rig_name: str, sim: Simulator, data: np.ndarray) -> None:
    """The bodies stay within their stops and the field model's reach, and no row with a body
    pinned on a stop or an amplifier at its limit says 'no fault, no alarm'."""
    named = {name: data[:, i] for i, name in enumerate(sim.info.channel_names)}
    silent = (named["fault"] == 0) & (named["alarm"] == 0)
    limit = sim.settings.active_params["current_limit_a"]
    currents = np.column_stack([named[n] for n in sim.info.channel_names if n.startswith("current/")])
    assert not np.any(silent & np.any(np.abs(currents) >= limit, axis=1)), "an amplifier at its limit, unreported"
    if rig_name == "balls":
        from twin.rigs.balls import BallsParams

        p = BallsParams()
        assert np.all(named["position/z1"] >= p.r1_m) and np.all(named["position/z1"] <= p.tray_z_m)
        assert not np.any(silent & (named["position/z1"] <= p.r1_m + 1e-9)), "the PM pinned to the face, unreported"
        if sim.settings.mode == "indirect":
            assert np.all(named["position/z2"] <= p.tray_z_m)
            assert np.all(named["gap/pm_target"] >= -1e-12)
            stand = sim.settings.active_params["target_stand_z_m"]
            assert np.all(named["position/z2"][named["fault"] == 0] <= stand)  # through its stand only when dropped
            resting = (named["position/z2"] >= stand - 1e-9) | (named["gap/pm_target"] <= 1e-9)
            assert not np.any(silent & resting), "the target on its stand or on the PM, unreported"
    elif rig_name == "lamstf":
        from twin.rigs.lamstf import LOST_ANGLE_RAD, LOST_DISTANCE_M, SUPPORT_Z_M

        for axis in ("x", "y", "z"):
            assert np.all(np.abs(named[f"position/{axis}"]) <= LOST_DISTANCE_M)
        assert np.all(named["position/z"] >= SUPPORT_Z_M)
        controlled = named["mode"] != sim.info.mode_names.index("off")
        assert not np.any(silent & controlled & (named["position/z"] <= SUPPORT_Z_M + 1e-9)), "on the support, unreported"
        for axis in ("theta_y", "theta_z"):
            assert np.all(np.abs(named[f"angle/{axis}"]) <= LOST_ANGLE_RAD)
    else:
        from twin.rigs.angstrom import model

        null = sim.rig.true_null_gaps(sim.settings.active_params)
        for row in data[:: max(1, len(data) // 50)]:  # every film open (a touchdown rests at its 5 um)
            assert model.gaps(row[:6], null).min() > 0.0


def assert_held(rig_name: str, sim: Simulator) -> None:
    """At rest at the setpoint with no fault and no alarm: the loop holds the body again."""
    assert sim.faults == [] and sim.alarms == [], (sim.faults, sim.alarms)
    sample = sim.latest_sample()
    axes = [s.name for s in sim.info.mode(sim.settings.mode).setpoints]
    tolerance = {"balls": 20e-6, "lamstf": 20e-6, "angstrom": 5e-9}[rig_name]  # m (rad for angles)
    for axis in axes:
        assert abs(sample[f"error/{axis}"]) < tolerance, (axis, sample[f"error/{axis}"])


def recovers(rig_name: str, sim: Simulator, restore: dict | None = None) -> None:
    """``restore`` (dotted settings back to the catalog's), then a reset: the body is held again."""
    if restore:
        sim.submit_settings(restore)
    sim.submit(Reset())
    block = sim.run_for(RECOVER_S)
    assert_published_finite(sim, block.data)
    assert all(not on for on in sim.settings.inject.values())
    assert_held(rig_name, sim)


# ------------------------------------------------------------------------------- injections
@pytest.mark.parametrize("rig_name,name", INJECTIONS, ids=[f"{r}-{n}" for r, n in INJECTIONS])
def test_every_injection_is_reported_at_the_next_tick_stays_finite_and_a_reset_recovers(rig_name, name):
    rig = make_rig(rig_name)
    spec = next(s for s in rig.info.injections if s.name == name)
    # The target's sensor is only read with the target on the rig (balls' indirect mode).
    mode = {"mode": "indirect"} if rig_name == "balls" and "z2" in name else {}
    sim = Simulator(rig, settings={**QUIET, **mode})
    sim.run_for(SETTLE_S[rig_name])
    assert sim.faults == [] and sim.alarms == []  # held before the injection
    sim.pop_events()
    tick = sim.tick
    sim.submit_settings({f"inject.{name}": True})
    assert sim.pending_settings.injected(name) and not sim.settings.injected(name)  # at the next tick
    block = sim.run_for(0.3)
    assert sim.settings.injected(name)
    assert [(e.kind, e.tick, e.data) for e in sim.events if e.kind == "inject"] == [("inject", tick, {name: True})]
    raised = flags_raised(sim)
    catalog = {f.name for f in (*rig.info.faults, *rig.info.alarms)}
    assert raised.keys() <= catalog
    reported = [r for r in spec.reports if r in raised]
    assert reported, (name, spec.reports, raised)
    assert min(raised[r] for r in reported) == tick  # reported at the tick it took effect
    assert_published_finite(sim, block.data)
    assert_clamped(rig_name, sim, block.data)
    recovers(rig_name, sim)


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_injections_run_from_a_schedule_and_from_the_initial_settings(rig_name):
    rig = make_rig(rig_name)
    first, second = rig.info.injections[0].name, rig.info.injections[-1].name
    schedule = Schedule.from_dict({
        "rig": rig_name, "duration_s": 0.6, "settings": {**QUIET, f"inject.{second}": True},
        "commands": [{"t": 0.2, "inject": {first: True}}, {"t": 0.4, "reset": True}],
    })
    block, events, sim = run_schedule(schedule)
    ticks = {e.kind: e.tick for e in events if e.kind in ("inject", "reset")}
    rate = rig.info.tick_rate_hz
    assert set(ticks) == {"inject", "reset"}
    assert abs(ticks["inject"] / rate - 0.2) <= 1 / rate and abs(ticks["reset"] / rate - 0.4) <= 1 / rate
    raised = flags_raised(sim, events)
    second_spec = rig.info.injections[-1]
    assert any(r in raised and raised[r] == 0 for r in second_spec.reports)  # on from t = 0
    assert sim.settings.inject == {s.name: False for s in rig.info.injections}  # the reset cleared both
    assert not np.any(np.isinf(block.data))


def test_a_reset_switches_every_injection_off_and_settings_show_them():
    sim = Simulator(make_rig("balls"), settings=QUIET)
    sim.submit(SetInjections({"coil_open": True, "sensor_z1_dropout": 1}))
    sim.run(1)
    assert sim.settings.as_dict()["inject.coil_open"] is True and sim.settings.as_dict()["inject.sensor_z1_dropout"] is True
    assert sim.settings.as_dict()["inject.coil_stuck_at_limit"] is False
    sim.submit(Reset())
    sim.run(1)
    assert not any(sim.settings.inject.values()) and len(sim.settings.inject) == len(sim.info.injections)
    sim.submit(SetInjections({"coil_open": True}))
    sim.submit(SetInjections({"coil_open": False}))  # switched off again before it took effect
    sim.run(1)
    assert not sim.settings.injected("coil_open") and sim.alarms == []


@pytest.mark.parametrize(
    "payload,field",
    [
        ({"inject.coil_9_open": True}, "inject.coil_9_open"),
        ({"inject.coil_open": "yes"}, "inject.coil_open"),
        ({"inject.coil_open": 2}, "inject.coil_open"),
        ({"inject.coil_open": 0.5}, "inject.coil_open"),
        ({"inject.coil_open": None}, "inject.coil_open"),
        ({"gains.k1": 100.0, "inject.nope": True}, "inject.nope"),  # all or nothing
        ({"inject": True}, "inject"),
    ],
)
def test_unknown_and_non_boolean_injections_are_refused_naming_the_field(payload, field):
    sim = Simulator(make_rig("balls"), settings=QUIET)
    before = sim.pending_settings
    with pytest.raises(ValidationError) as caught:
        sim.submit_settings(payload)
    assert caught.value.field == field
    assert sim.pending_settings == before and sim._pending == []


def test_refusals_name_the_field_in_commands_and_schedules():
    sim = Simulator(make_rig("lamstf"), settings=QUIET)
    with pytest.raises(ValidationError) as caught:
        sim.submit(command_from_dict({"inject": {"coil_9_open": True}}))
    assert caught.value.field == "inject.coil_9_open" and "coil_1_open" in caught.value.message
    with pytest.raises(ValidationError) as caught:
        sim.submit(command_from_dict({"inject": "coil_1_open"}))
    assert caught.value.field == "inject"
    with pytest.raises(ValidationError) as caught:
        Schedule.from_dict({"rig": "angstrom", "duration_s": 1.0, "commands": [{"t": 0.5, "inject": {"probe_7_dropout": True}}]})
    assert caught.value.field == "commands[0].inject.probe_7_dropout"
    assert sim._pending == []


# ----------------------------------------------------------------------- destabilizing gains
def test_balls_destabilizing_gains_end_in_alarms_and_a_reset_with_the_gains_back_recovers():
    # K1 = 30 A/m, K2 = 20 A s/m: the 1 kHz loop's sampled pole at +569 rad/s (README, Figs. 5-7).
    sim = Simulator(make_rig("balls"), seed=3)  # the sensor noise starts the divergence
    sim.run_for(0.5)
    sim.submit(SetGains({"k1": 30.0, "k2": 20.0}))
    block = sim.run_for(0.5)
    lin = linearize(sim.rig, sim.settings)
    assert max(sampled_poles(lin.sampled_closed_loop_matrix, lin.dt_s).real) > 100.0
    raised = flags_raised(sim)
    assert "coil_saturated" in raised or "pm_at_face" in raised or "pm_dropped" in raised, raised
    assert_published_finite(sim, block.data)
    assert_clamped("balls", sim, block.data)
    sim.submit(SetGains({"k1": 125.0, "k2": 3.0}))
    sim.submit(Reset())
    sim.run_for(RECOVER_S)
    assert sim.faults == [] and sim.alarms == []
    assert abs(sim.latest_sample()["error/z1"]) < 100e-6  # held, within the noise


def test_lamstf_destabilizing_gains_end_in_faults_and_a_reset_recovers():
    # omega_z = 300 rad/s with zeta 0.05: the digital loop with its 0.43 ms delay diverges.
    sim = Simulator(make_rig("lamstf"), settings=QUIET)
    sim.run_for(0.3)
    sim.submit_settings({"gains.omega_z": 300.0, "gains.zeta_z": 0.05})
    block = sim.run_for(1.0)
    raised = flags_raised(sim)
    assert "element_lost" in raised and "coil_saturated" in raised, raised
    assert_published_finite(sim, block.data)
    assert_clamped("lamstf", sim, block.data)
    recovers("lamstf", sim, {"gains.omega_z": 75.0, "gains.zeta_z": 0.707})


def test_angstrom_gains_in_the_catalog_cannot_destabilize_its_loop():
    """The Angstrom's catalog stops at 50 Hz of bandwidth and a 5 Hz integral corner: at every
    corner of that range its sampled loop (FIR, latency, 743 Hz) is stable, so no gain change
    can make it diverge; at the fastest the platen is held with no alarm."""
    rig = make_rig("angstrom")
    axes = ("x", "y", "z", "theta_x", "theta_y", "theta_z")
    for bandwidth, integral in ((50.0, 0.0), (50.0, 5.0), (0.1, 5.0)):
        settings = {**{f"gains.bandwidth_{a}": bandwidth for a in axes}, **{f"gains.integral_{a}": integral for a in axes}}
        sim = Simulator(rig, settings={**QUIET, **settings})
        lin = linearize(rig, sim.settings)
        assert max(sampled_poles(lin.sampled_closed_loop_matrix, lin.dt_s, deflate=True).real) < 0, (bandwidth, integral)
    sim = Simulator(rig, settings=QUIET)
    sim.run_for(0.05)
    sim.submit_settings({f"gains.bandwidth_{a}": 50.0 for a in axes})
    sim.submit_settings({"setpoint.x": 1e-6})
    block = sim.run_for(0.5)
    assert flags_raised(sim) == {}
    assert_published_finite(sim, block.data)


# ------------------------------------------------------------------------- large disturbances
DISTURBANCES = {
    # rig: (the pulse, its duration in s, a flag it must raise)
    "balls": ({"force/pm": 0.05}, 0.2, "pm_dropped"),  # twice the PM's weight, downward
    "lamstf": ({"force/y": 0.5}, 0.3, "element_lost"),
    "angstrom": ({"force/x": 50.0}, 1.0, "probe_at_range"),  # beyond the V_d-capped loop's ~13 N
}


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_a_disturbance_beyond_what_the_loop_holds_is_reported_and_a_reset_recovers(rig_name):
    values, duration, flag = DISTURBANCES[rig_name]
    sim = Simulator(make_rig(rig_name), settings=QUIET)
    sim.run_for(SETTLE_S[rig_name])
    sim.submit(command_from_dict({"disturbance": {**values, "duration_s": duration}}))
    block = sim.run_for(duration + 0.3)
    assert flag in flags_raised(sim)
    assert_published_finite(sim, block.data)
    assert_clamped(rig_name, sim, block.data)
    recovers(rig_name, sim)


def test_balls_an_upward_pull_beyond_the_loop_pins_the_pm_with_an_alarm():
    sim = Simulator(make_rig("balls"), settings=QUIET)
    sim.run_for(0.5)
    sim.submit(command_from_dict({"disturbance": {"force/pm": -0.05, "duration_s": 0.3}}))
    block = sim.run_for(0.2)
    assert "pm_at_face" in sim.alarms
    assert_published_finite(sim, block.data)
    assert_clamped("balls", sim, block.data)
    recovers("balls", sim)


# ---------------------------------------------------------------------- every mode, the extremes
RIG_MODES = [(rig, mode.name) for rig in sorted(RIGS) for mode in make_rig(rig).info.modes]


@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=[f"{r}-{m}" for r, m in RIG_MODES])
def test_in_every_mode_every_injection_and_the_largest_disturbances_stay_finite_and_reported(rig_name, mode):
    rig = make_rig(rig_name)
    amplifiers_on = not (rig_name == "lamstf" and mode == "off")
    for spec in rig.info.injections:
        sim = Simulator(rig, settings={**QUIET, "mode": mode})
        sim.run_for(SETTLE_S[rig_name])
        sim.pop_events()
        sim.submit_settings({f"inject.{spec.name}": True})
        block = sim.run_for(0.3)
        assert_published_finite(sim, block.data)
        if amplifiers_on or not spec.name.startswith("coil"):  # amplifiers off: no current to fail
            assert set(spec.reports) & flags_raised(sim).keys(), (spec.name, flags_raised(sim))
    for disturbance in rig.info.disturbances:
        if disturbance.name in rig.info.mode(mode).absent_inputs:
            continue  # a force on a body the mode does not have is refused (test_balls)
        for value in (disturbance.minimum, disturbance.maximum):
            sim = Simulator(rig, settings={**QUIET, "mode": mode})
            sim.run_for(SETTLE_S[rig_name])
            sim.submit(command_from_dict({"disturbance": {disturbance.name: value, "duration_s": rig.info.max_disturbance_s}}))
            block = sim.run_for(rig.info.max_disturbance_s + 0.2)
            assert_published_finite(sim, block.data)
            assert_clamped(rig_name, sim, block.data)
