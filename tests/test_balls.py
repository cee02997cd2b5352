"""The balls rig reproduces Yamamoto, Kimura & Hikihara: numbers from the paper."""

import math

import numpy as np
import pytest

from twin import Disturb, Simulator, make_rig
from twin.analysis import linearize
from twin.rigs.balls import BallsParams, pm_target_force, single_equilibria

MM = 1e-3
P = BallsParams()


def run(settings, seconds):
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, **settings})
    return sim, sim.run_for(seconds)


def test_masses_come_from_the_papers_equilibria():
    # Hand calculation: F = m4 p0 I / (4 pi mu0 d^2) with d = 17.61 - 5 mm, I = 0.30 A.
    pull = 6.72e-6 * 3.20e-5 * 0.30 / (4 * math.pi * 4e-7 * math.pi * (12.61e-3) ** 2)
    assert P.m1_kg == pytest.approx(pull / 9.80665, rel=1e-12)
    assert P.m1_kg == pytest.approx(2.6198e-3, rel=1e-4)
    assert P.m2_kg == pytest.approx(1.2673e-3, rel=1e-4)
    # With M1 from Sec. III-B, the PM's row of eq. (4) at Table 2 alpha balances to < 0.1 % of its weight.
    z1, z2, current = 17.41 * MM, 35.89 * MM, 0.40
    f = pm_target_force(z1, z2, P.r1_m, P.r2_m, P.pm_target_coefficient_n_m2, 0.0)
    residual = P.m1_kg * P.g_m_s2 + P.pm_em_coefficient_n_m2_a * current / (z1 - P.r1_m) ** 2 - f
    assert abs(residual) < 1e-3 * P.m1_kg * P.g_m_s2


def test_single_settles_at_17_61_mm_within_0_1_s_like_fig3():
    sim, block = run({"mode": "single"}, 1.0)  # K1 125 A/m, K2 3 As/m, I0 0.30 A, ref 17.61 mm
    assert sim.settings.gain == {"i0": 0.30, "k1": 125.0, "k2": 3.0}
    t, z = block.t_s, block.column("position/z1")
    assert z[0] == pytest.approx(17.0 * MM)  # released near the magnet
    after = t >= 0.1
    # From 0.1 s on the PM stays within the paper's sensor detection error (+-30 um) of 17.61 mm.
    assert np.all(np.abs(z[after] - 17.61 * MM) < 30e-6)
    assert z[-1] == pytest.approx(17.61 * MM, abs=0.2e-6)
    assert block.column("current/coil")[-1] == pytest.approx(0.30, abs=1e-4)


def test_single_with_sensor_error_jitters_by_about_10_um():
    sim = Simulator(make_rig("balls"), seed=3)
    block = sim.run_for(2.0)
    late = block.t_s > 0.5
    measured, true = block.column("measured/z1")[late], block.column("position/z1")[late]
    assert np.std(measured - true) == pytest.approx(10e-6, rel=0.1)  # 3 sigma = +-30 um
    assert np.max(np.abs(true - 17.61 * MM)) < 10e-6  # the PM itself moves less than the sensor says
    assert abs(np.mean(true) - 17.61 * MM) < 1e-6


def test_single_open_loop_has_one_unstable_pole_closed_loop_none():
    sim = Simulator(make_rig("balls"))
    lin = linearize(sim.rig, sim.settings)
    assert sum(p.real > 0 for p in lin.open_loop_poles) == 1
    assert all(p.real < 0 for p in lin.closed_loop_poles)
    assert all(p.real < 0 for p in lin.sampled_closed_loop_poles)
    assert lin.jacobian_error < 1e-6


@pytest.mark.parametrize("reference_mm", [16.0, 16.5, 17.0, 17.61, 18.0, 18.5, 19.0])
def test_steady_state_matches_eq3_over_fig5_reference_range(reference_mm):
    stable, unstable = single_equilibria(P, reference_mm * MM, 125.0, 0.30)
    assert stable < unstable
    sim, block = run({"setpoint.z1": reference_mm * MM, "params.initial_z1_m": stable - 0.3 * MM}, 2.0)
    assert block.column("position/z1")[-1] == pytest.approx(stable, abs=0.1e-6)


@pytest.mark.parametrize("k1", [33.0, 40.0, 60.0, 80.0, 100.0, 125.0, 150.0])
def test_steady_state_matches_eq3_over_fig6_gain_range(k1):
    stable, _ = single_equilibria(P, 17.35 * MM, k1, 0.30)
    sim, block = run(
        {"setpoint.z1": 17.35 * MM, "gains.k1": k1, "params.initial_z1_m": stable + 0.3 * MM}, 3.0
    )
    assert sim.fault == ""
    assert block.column("position/z1")[-1] == pytest.approx(stable, abs=0.1e-6)


def test_fig6_pm_moves_toward_the_em_as_k1_falls():
    stables = [single_equilibria(P, 17.35 * MM, k1, 0.30)[0] for k1 in (150, 100, 60, 40, 33)]
    assert stables == sorted(stables, reverse=True)
    # "The change in the range K1 >= 60 A/m is much smaller than that in K1 < 60 A/m."
    assert stables[0] - stables[2] < 0.25 * (stables[2] - stables[4])


@pytest.mark.parametrize("k1", [40.0, 50.0, 60.0])
def test_fig7_no_suspension_between_31_and_67_a_per_m_at_18_1_mm(k1):
    with pytest.raises(ValueError):
        single_equilibria(P, 18.1 * MM, k1, 0.30)
    sim, block = run({"setpoint.z1": 18.1 * MM, "gains.k1": k1, "params.initial_z1_m": 18.1 * MM}, 2.0)
    z = block.column("position/z1")
    stuck_to_em = z[-1] <= P.r1_m + 1e-9
    assert stuck_to_em or sim.fault.startswith("dropped")
    # Held at a limit is never "fault: none" without a word: the PM at the face is an alarm.
    assert sim.faults or "pm_at_face" in sim.alarms


def test_the_models_own_no_equilibrium_band_at_18_1_mm_lies_inside_the_papers():
    def has_root(k1):
        try:
            single_equilibria(P, 18.1 * MM, k1, 0.30)
            return True
        except ValueError:
            return False

    band = [k1 for k1 in np.arange(30.0, 70.0, 0.01) if not has_root(k1)]
    # Fig. 7's experiment failed for 31 < K1 < 67 A/m; eq. (3) with the paper's charges has no
    # root only for 36.0 < K1 < 62.8 A/m: the paper's band is its measurement, not its model's.
    assert min(band) == pytest.approx(36.04, abs=0.02) and max(band) == pytest.approx(62.82, abs=0.02)


def test_indirect_alpha_reaches_references_and_current_returns_to_i0():
    sim, block = run({"mode": "indirect"}, 3.0)
    gains, setpoint = dict(sim.settings.gain), dict(sim.settings.setpoint)
    # The user commands the target at Table 2 alpha's 35.89 mm; the PM reference and I0 are the
    # equilibrium of eq. (4) there: Table 2's 17.41 mm and 0.40 A to the digits printed.
    assert {k: v for k, v in gains.items() if k != "i0"} == {"k1": 70.0, "k2": 6.5, "k3": 0.13, "k4": -2.5, "free_references": 0.0}
    assert gains["i0"] == pytest.approx(0.40, abs=0.5e-3) and setpoint["z2"] == 35.89 * MM
    assert setpoint["z1"] == pytest.approx(17.41 * MM, abs=0.005 * MM)
    z1, z2, current = (block.column(n) for n in ("position/z1", "position/z2", "current/coil"))
    # Derived references are an exact equilibrium: both bodies settle on them.
    assert z1[-1] == pytest.approx(setpoint["z1"], abs=1e-6)
    assert z2[-1] == pytest.approx(35.89 * MM, abs=1e-6)
    assert current[-1] == pytest.approx(gains["i0"], abs=1e-5)
    # Figs. 8-9: the PM approaches the target first, then the target is levitated.
    lift = np.flatnonzero(z2 < z2[0] - 1e-6)[0]
    assert np.max(z1[:lift]) > z1[0] + 0.5 * MM
    assert sim.fault == ""


def test_indirect_open_loop_has_two_unstable_poles():
    sim = Simulator(make_rig("balls"), settings={"mode": "indirect"})
    lin = linearize(sim.rig, sim.settings)
    assert sum(p.real > 0 for p in lin.open_loop_poles) == 2
    assert all(p.real < 0 for p in lin.closed_loop_poles)
    assert all(p.real < 0 for p in lin.sampled_closed_loop_poles)
    assert lin.jacobian_error < 1e-6


def test_table3_units_only_the_dimensionally_consistent_reading_stabilizes():
    sim = Simulator(make_rig("balls"), settings={"mode": "indirect"})
    lin = linearize(sim.rig, sim.settings)
    k1, k2, k3, k4 = 70.0, 6.50, 0.13, -2.5
    # Eq. (6) as written: z* is a length, K2 dimensionless, K3 in s.
    consistent = np.array([[k1 * (1 + k2), -k1 * k2, k4 + k1 * k3, -k1 * k3]])
    # Table 3's units taken literally: K2 in A/m and K3 in As/m act on the current directly.
    literal = np.array([[k1 + k2, -k2, k4 + k3, -k3]])
    np.testing.assert_allclose(lin.k, consistent)
    assert np.max(np.linalg.eigvals(lin.a + lin.b @ consistent).real) < 0
    assert np.max(np.linalg.eigvals(lin.a + lin.b @ literal).real) > 0


def test_a_dropped_pm_is_a_fault_not_a_crash_and_reset_recovers():
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False})
    sim.run_for(0.5)
    from twin import Disturb, Reset

    sim.submit(Disturb({"force/pm": 0.05}, 0.2))  # twice the PM's weight, downward
    block = sim.run_for(1.0)
    assert sim.fault.startswith("dropped") and sim.faults == ["pm_dropped"]
    faults = [e for e in sim.events if e.kind == "fault"]
    assert [e.data["raised"] for e in faults] == [["pm_dropped"]]
    present = [n for n in sim.info.channel_names if not n.endswith("z2") and n != "gap/pm_target"]
    assert all(np.all(np.isfinite(block.column(n))) for n in present)
    assert block.column("current/coil")[-1] == 0.0
    sim.submit(Reset())
    block = sim.run_for(1.0)
    assert sim.fault == ""
    assert block.column("position/z1")[-1] == pytest.approx(17.61 * MM, abs=1e-6)


def test_contacts_keep_bodies_apart_and_finite():
    # A constant 1 A without feedback slams the PM into the EM face.
    sim, block = run({"gains.i0": 1.0, "gains.k1": 0.0, "gains.k2": 0.0}, 0.5)
    z1 = block.column("position/z1")
    assert np.all(z1 >= P.r1_m - 1e-12) and z1[-1] == pytest.approx(P.r1_m)
    assert np.all(np.isfinite(block.data[:, [0, 2, 4, 12]]))
    # Indirect with the PM pushed down onto the target: the target never enters the PM.
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, "mode": "indirect"})
    sim.submit(Disturb({"force/pm": 0.05}, 0.5))
    block = sim.run_for(1.0)
    assert np.all(block.column("gap/pm_target") >= -1e-12)
    assert np.all(np.isfinite(block.data))


def test_noise_switch_and_level_are_params_applied_at_reset():
    from twin import Reset, SetParams

    sim = Simulator(make_rig("balls"), seed=1)
    sim.submit(SetParams({"sensor_noise": False}))
    block = sim.run(10)
    assert np.any(block.column("measured/z1") != block.column("position/z1"))  # not yet: at reset
    sim.submit(Reset())
    block = sim.run(10)
    np.testing.assert_array_equal(block.column("measured/z1"), block.column("position/z1"))


def test_a_pm_pressed_by_the_target_against_the_em_face_stays_out_of_it():
    from twin.rigs.balls.kernel import _resolve_contacts

    rig = make_rig("balls")
    k, _ = rig.prepared(Simulator(rig, settings={"mode": "indirect"}).settings)
    x, v = np.array([5.01 * MM, 13.51 * MM]), np.array([-0.1, -0.5])  # target overlapping a PM at the face
    _resolve_contacts(x, v, True, k)
    assert x[0] >= P.r1_m and x[1] - x[0] >= P.r1_m + P.r2_m - 1e-15
    assert v[0] == 0.0 and v[1] == 0.0


def test_a_pm_released_below_the_targets_top_starts_resting_on_it_and_falls_onto_it():
    sim, block = run({"mode": "indirect", "setpoint.z2": 31 * MM, "params.initial_z1_m": 25 * MM, "params.target_stand_z_m": 32 * MM}, 0.01)
    assert np.all(block.column("gap/pm_target") >= -1e-12)
    # A PM that drops in indirect mode comes to rest on the target, not through it.
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, "mode": "indirect", "params.target_stand_z_m": 40 * MM})
    sim.submit(Disturb({"force/pm": 0.05}, 0.5))
    block = sim.run_for(1.0)
    assert sim.fault.startswith("dropped")
    assert np.all(block.column("gap/pm_target") >= -1e-12)


def test_a_target_falling_beyond_its_sensor_window_is_dropped():
    sim, block = run({"mode": "indirect", "params.target_stand_z_m": 48 * MM}, 1.0)
    assert sim.fault == "dropped: target left its sensor window"
    assert np.all(np.isfinite(block.data))


def test_switching_to_the_current_mode_changes_nothing():
    from twin import SetMode

    sim, _ = run({}, 0.5)
    before = sim.state
    sim.submit(SetMode("single"))
    sim.run(1)
    assert sim.events == [] and abs(sim.state[0] - before[0]) < 1e-6


# ------------------------------------------------ what a new user hit: never held at a limit in silence
def test_indirect_references_of_the_pm_and_i0_are_derived_and_refused_as_input():
    from twin import ConflictError, SetGains, SetSetpoint

    sim, _ = run({"mode": "indirect"}, 0.01)
    for command, field in [(SetSetpoint({"z1": 18 * MM}), "setpoint.z1"), (SetSetpoint({"z1": 17.5 * MM}), "setpoint.z1"), (SetGains({"i0": 0.0}), "gains.i0")]:
        with pytest.raises(ConflictError) as caught:
            sim.submit(command)
        assert caught.value.field == field and "derived" in caught.value.message
    # The pair follows the target: a new z2 moves the PM reference and I0 to its equilibrium.
    sim.submit(SetSetpoint({"z2": 33 * MM}))
    block = sim.run_for(3.0)
    from twin.rigs.balls import indirect_equilibrium

    z1, current = indirect_equilibrium(P, 33 * MM)
    assert sim.settings.setpoint["z1"] == pytest.approx(z1) and sim.settings.gain["i0"] == pytest.approx(current)
    assert [e.data.get("derived") for e in sim.events if e.kind == "setpoint"][-1] == {"setpoint.z1": z1, "gains.i0": current}
    assert block.column("position/z2")[-1] == pytest.approx(33 * MM, abs=1e-6)
    assert block.column("position/z1")[-1] == pytest.approx(z1, abs=1e-6)


@pytest.mark.parametrize("z2_mm", [30.5, 31.5, 33.0, 34.5, 35.89, 36.5, 36.8])
def test_every_target_setpoint_in_the_travel_is_reached_without_an_alarm(z2_mm):
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, "mode": "indirect", "setpoint.z2": z2_mm * MM})
    block = sim.run_for(4.0)
    assert block.column("position/z2")[-1] == pytest.approx(z2_mm * MM, abs=2e-6)
    assert block.column("position/z1")[-1] == pytest.approx(sim.settings.setpoint["z1"], abs=2e-6)
    assert sim.faults == [] and sim.alarms == []
    # The target starts on its stand (an alarm) and is lifted off it (the alarm clears).
    stand = [e for e in sim.events if e.kind == "alarm" and "target_on_stand" in e.data["raised"] + e.data["cleared"]]
    assert "target_on_stand" in stand[0].data["raised"] and "target_on_stand" in stand[-1].data["cleared"]


def test_params_that_leave_the_target_no_equilibrium_are_refused_naming_them():
    from twin import ConflictError, SetParams

    sim, _ = run({"mode": "indirect"}, 0.01)
    before = sim.pending_settings
    for values, field, text in [
        ({"current_limit_a": 0.3}, "params.current_limit_a", "0.3999 A"),
        ({"target_stand_z_m": 30 * MM}, "params.target_stand_z_m", "stand"),
    ]:
        with pytest.raises(ConflictError) as caught:
            sim.submit(SetParams(values))
        assert caught.value.field == field and text in caught.value.message
    assert sim.pending_settings == before
    # The same params are fine where the setpoint moves with them, in one unit, in any order.
    sim.submit_settings({"params.target_stand_z_m": 32 * MM, "setpoint.z2": 31 * MM})
    sim.submit_settings({"setpoint.z2": 31.5 * MM, "params.target_stand_z_m": 33 * MM})


def test_a_saturated_coil_and_a_pinned_or_resting_pm_are_alarms():
    # single, amplifier limited below the current the PM's weight needs: saturation, then a drop.
    sim, _ = run({"params.current_limit_a": 0.25}, 1.0)
    alarms = [e.data["raised"] for e in sim.events if e.kind == "alarm"]
    assert ["coil_saturated"] in alarms and sim.faults == ["pm_dropped"]
    # 1 A with no feedback holds the PM against the face: an alarm for as long as it lasts.
    sim, _ = run({"gains.i0": 1.0, "gains.k1": 0.0, "gains.k2": 0.0}, 0.3)
    assert "pm_at_face" in sim.alarms and sim.faults == []
    # indirect, the PM pushed down onto the target: they touch, and the alarm says so.
    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False, "mode": "indirect"})
    sim.run_for(2.0)
    sim.submit(Disturb({"force/pm": 0.05}, 0.5))
    block = sim.run_for(0.6)
    touching = np.flatnonzero(block.column("gap/pm_target") <= 1e-9)
    raised = [e for e in sim.events if e.kind == "alarm" and "pm_on_target" in e.data["raised"]]
    assert len(touching) and raised and raised[0].tick == block.seq + touching[0]


def test_a_force_on_the_target_in_single_mode_is_refused_as_setpoints_of_another_mode_are():
    from twin import ConflictError, Disturb

    sim = Simulator(make_rig("balls"), settings={"params.sensor_noise": False})
    with pytest.raises(ConflictError) as caught:
        sim.submit(Disturb({"force/target": 0.001}, 0.01))
    assert caught.value.field == "disturbance.force/target" and "single" in caught.value.message
    sim.submit(Disturb({"force/pm": 0.001}, 0.01))  # the PM is there
    assert make_rig("balls").info.mode("single").as_dict()["absent_inputs"] == ["force/target"]


# ------------------------------------------ free references: Table 2 rows beta and gamma, runnable by a user
GAMMA = {"mode": "indirect", "gains.free_references": True, "setpoint.z1": 17.44 * MM, "gains.i0": 0.40, "setpoint.z2": 35.80 * MM,
         "gains.k1": 53.0, "gains.k2": 5.30, "gains.k3": 0.13, "gains.k4": -3.3, "params.sensor_noise": False}
"""Table 2-3 row gamma, as a user sets it (dotted settings, SI)."""


def test_by_default_the_references_are_derived_and_the_refusal_names_the_switch():
    from twin import ConflictError, SetSetpoint

    sim = Simulator(make_rig("balls"), settings={"mode": "indirect"})
    assert sim.settings.gain["free_references"] == 0.0
    spec = sim.info.setting_spec("indirect", "setpoint", "z1")
    assert spec.as_dict()["derived"] is True and spec.as_dict()["freed_by"] == "gains.free_references"
    assert sim.info.setting_spec("indirect", "gains", "i0").as_dict()["freed_by"] == "gains.free_references"
    with pytest.raises(ConflictError) as caught:
        sim.submit(SetSetpoint({"z1": 17.44 * MM}))
    assert caught.value.field == "setpoint.z1" and "gains.free_references" in caught.value.message
    # A unit that sets the switch and the references is accepted whatever the order of its fields.
    for settings in (GAMMA, dict(reversed(list(GAMMA.items())))):
        free = Simulator(make_rig("balls"), settings=settings).settings
        assert free.setpoint["z1"] == 17.44 * MM and free.gain["i0"] == 0.40 and free.gain["free_references"] == 1.0


def test_free_references_are_kept_as_set_and_say_they_are_not_an_equilibrium():
    from twin import SetGains, SetSetpoint
    from twin.rigs.balls import indirect_equilibrium

    sim = Simulator(make_rig("balls"), settings=GAMMA)
    block = sim.run_for(1.0)
    alarm = block.column("alarm").astype(int)
    assert np.all(alarm & 256) and "references_not_equilibrium" in sim.alarms
    sim.submit(SetSetpoint({"z2": 35.5 * MM}))  # a new target reference moves neither Z~10 nor I0
    sim.run(1)
    assert sim.settings.setpoint["z1"] == 17.44 * MM and sim.settings.gain["i0"] == 0.40
    # Switched off, both are derived again and the alarm clears.
    sim.submit(SetGains({"free_references": False}))
    sim.run(1)
    z1, current = indirect_equilibrium(P, 35.5 * MM)
    assert sim.settings.setpoint["z1"] == z1 and sim.settings.gain["i0"] == current
    assert "references_not_equilibrium" not in sim.alarms


@pytest.mark.parametrize(("settings", "raised"), [
    ({"mode": "indirect"}, False),  # derived: the equilibrium itself
    ({"mode": "indirect", "gains.free_references": True}, False),  # switched on, the derived values kept
    ({"mode": "indirect", "gains.free_references": True, "setpoint.z1": 17.41 * MM, "gains.i0": 0.40}, False),  # alpha as printed
    ({"mode": "indirect", "gains.free_references": True, "setpoint.z1": 17.41 * MM, "gains.i0": 0.40, "setpoint.z2": 36.37 * MM}, True),  # beta
    (GAMMA, True),
])
def test_the_alarm_is_raised_only_while_free_references_are_off_the_equilibrium(settings, raised):
    sim = Simulator(make_rig("balls"), settings=settings)
    alarm = sim.run_for(0.05).column("alarm").astype(int)
    assert bool(np.any(alarm & 256)) is raised and bool(np.all(alarm & 256)) is raised


@pytest.mark.parametrize(("settings", "field"), [
    ({"gains.free_references": 2}, "gains.free_references"),
    ({"gains.free_references": "yes"}, "gains.free_references"),
    ({"gains.free_references": float("nan")}, "gains.free_references"),
    ({"gains.free_references": True, "setpoint.z1": float("nan")}, "setpoint.z1"),
    ({"gains.free_references": True, "setpoint.z1": 0.05}, "setpoint.z1"),
    ({"gains.free_references": True, "setpoint.z1": "17.44 mm"}, "setpoint.z1"),
    ({"gains.free_references": True, "gains.i0": -0.1}, "gains.i0"),
    ({"gains.free_references": True, "gains.i0": float("inf")}, "gains.i0"),
])
def test_bad_values_with_free_references_are_refused_naming_the_field_and_change_nothing(settings, field):
    from twin import ValidationError

    sim = Simulator(make_rig("balls"), settings={"mode": "indirect"})
    before = sim.settings
    with pytest.raises(ValidationError) as caught:
        sim.submit_settings(settings)
    assert caught.value.field == field
    assert sim.settings == before


def test_a_sweep_may_set_the_references_only_with_the_switch_on():
    from twin import ValidationError
    from twin.sweep import SweepSpec

    base = {"rig": "balls", "duration_s": 0.1, "settings": {"mode": "indirect"}, "grid": {"setpoint.z1": "0.0172:0.0176:3"}}
    with pytest.raises(ValidationError) as caught:
        SweepSpec.from_dict(base)
    assert caught.value.field == "grid.setpoint.z1" and "gains.free_references" in caught.value.message
    free = {**base, "settings": {"mode": "indirect", "gains.free_references": True}}
    assert SweepSpec.from_dict(free).count == 3
    assert SweepSpec.from_dict({**base, "settings": {"mode": "indirect"}, "grid": {}, "points": [{"gains.free_references": True, "gains.i0": 0.38}]}).count == 1
    with pytest.raises(ValidationError) as caught:  # swept on an axis, the switch must be on at every point
        SweepSpec.from_dict({**base, "grid": {"gains.free_references": [0, 1], "gains.i0": [0.38, 0.42]}})
    assert caught.value.field == "grid.gains.i0"


def test_gamma_from_simulate_set_ends_where_reproduce_puts_row_gamma(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from server.tools.reproduce.balls import _rest_point, _run_row

    repo = Path(__file__).resolve().parents[1]
    sets = [f"--set={name}={str(value).lower() if isinstance(value, (bool, str)) else repr(value)}" for name, value in GAMMA.items()]
    out = tmp_path / "gamma.csv"
    done = subprocess.run([sys.executable, "-m", "server.cli", "simulate", "--rig", "balls", "--duration", "3", *sets, "--out", str(out)],
                          cwd=repo, capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(repo)})
    assert done.returncode == 0, done.stderr
    assert "alarms: references_not_equilibrium" in done.stderr
    header = next(line for line in out.read_text().splitlines() if line.startswith("seq,"))
    names = [column.split(" [")[0] for column in header.split(",")]
    last = dict(zip(names, (float(v) for v in out.read_text().splitlines()[-1].split(","))))
    _, reproduced = _run_row("gamma")  # the rows Figs. 13-14 of `maglev-twin reproduce` are read from
    for channel in ("position/z1", "position/z2", "error/z1", "error/z2", "current/coil"):
        assert last[channel] == pytest.approx(reproduced.column(channel)[-1], rel=1e-12, abs=1e-15), channel
    rest = _rest_point("gamma", P)  # eqs. (4)-(6) at rest with gamma's references: the run has settled there
    assert last["position/z1"] == pytest.approx(rest[0], abs=1e-6) and last["position/z2"] == pytest.approx(rest[1], abs=1e-6)
    assert last["error/z1"] == pytest.approx(-1.143e-3, abs=1e-6) and last["error/z2"] == pytest.approx(-1.124e-3, abs=1e-6)
    assert int(last["alarm"]) & 256
