"""The rig contract in executable form: every rig in the registry passes these, in every mode,
before its own paper tests. A new rig gets them for free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin import ConflictError, Reset, SetMode, SetParams, Simulator, make_rig
from twin.analysis import checked_operating_point, linearize, nonzero_eigenvalues, sampled_poles, tick_jacobian
from twin.commands import command_from_dict
from twin.external import CONTROLLER_LOST, EXTERNAL_MODE, ExternalTiming
from twin.rigs import RIGS
from twin.schedule import Schedule, run_schedule

RIG_MODES = [(rig, mode.name) for rig in sorted(RIGS) for mode in make_rig(rig).info.modes]
IDS = [f"{rig}-{mode}" for rig, mode in RIG_MODES]
QUIET = {"params.sensor_noise": False}


def in_mode(rig_name: str, mode: str, **settings) -> Simulator:
    """A twin in ``mode``; in ``external`` no controller answers, and it is never declared lost
    (the commands held are the actuators' rests: the mode's mechanics, not a controller's)."""
    sim = Simulator(make_rig(rig_name), settings={"mode": mode, **settings})
    if mode == EXTERNAL_MODE:
        sim.external_timing = ExternalTiming(timeout_s=math.inf)
    return sim


def analysable(rig_name: str, mode: str) -> Simulator:
    sim = in_mode(rig_name, mode)
    try:
        checked_operating_point(sim.rig, sim.settings)
    except ConflictError as error:
        pytest.skip(f"mode {mode} has no operating point to analyse: {error}")
    return sim


# ---------------------------------------------------------------------------------- catalog
@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_catalog_is_complete_and_its_defaults_are_in_range(rig_name):
    rig = make_rig(rig_name)
    info = rig.info
    names = info.channel_names
    assert len(set(names)) == len(names)
    for channel in info.channels:
        assert channel.unit, f"{channel.name} has no unit"
        assert channel.name == channel.name.lower() and " " not in channel.name
    for required in ("mode", "fault", "alarm"):
        assert required in names
    specs = [*info.params, *info.disturbances]
    for mode in info.modes:
        specs += [*mode.setpoints, *mode.gains]
        for axis in mode.setpoints:  # a commanded axis is published with its response
            assert f"setpoint/{axis.name}" in names and f"error/{axis.name}" in names
        assert set(mode.absent) <= set(names)
        if mode.shares:
            assert mode.shares in info.mode_names
    for spec in specs:
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        assert spec.unit, spec.name
        # People type it in its display unit: an input step that resolves the range in a few
        # decimals of that unit (viser's number input rounds to the step's decimals).
        assert 0 < spec.step <= max(spec.maximum - spec.minimum, spec.step), spec.name
        assert 1e-6 <= spec.step * spec.display_scale <= 1e6, (spec.name, spec.step, spec.display_unit)
    for channel in info.channels:  # what a plot shows: a unit in its name's quantity (twin.units)
        assert channel.as_dict()["display_scale"] == channel.display_scale > 0
    for disturbance in info.disturbances:
        assert disturbance.minimum <= 0.0 <= disturbance.maximum
    flags = [f.name for f in info.faults] + [f.name for f in info.alarms]
    assert len(set(flags)) == len(flags) and "internal" not in flags
    assert info.max_speed >= 1.0
    assert rig.state_names.count("fault") == 1


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_every_rig_lists_its_fault_injections_each_an_off_switch_reported_by_a_catalog_flag(rig_name):
    rig = make_rig(rig_name)
    info = rig.info
    names = [spec.name for spec in info.injections]
    assert len(set(names)) == len(names)
    for kind in ("_open", "_stuck_at_limit", "_dropout", "_saturated"):  # every kind of failure, on every rig
        assert any(n.endswith(kind) for n in names), kind
    flags = {f.name for f in (*info.faults, *info.alarms)}
    served = info.as_dict()["injections"]  # GET /rigs
    assert [s["name"] for s in served] == names
    for spec, entry in zip(info.injections, served):
        assert spec.kind == "bool" and spec.default == 0.0 and entry["default"] is False and spec.description
        assert spec.reports and set(spec.reports) <= flags and entry["reports"] == list(spec.reports)
    settings = Simulator(rig).settings
    assert dict(settings.inject) == dict.fromkeys(names, False)
    assert {k for k in settings.as_dict() if k.startswith("inject.")} == {f"inject.{n}" for n in names}


@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_settings_are_hashable_derived_ones_in_range_and_refused_as_input(rig_name, mode):
    sim = in_mode(rig_name, mode)
    settings = sim.settings
    assert hash(settings) == hash(Simulator(make_rig(rig_name), settings={"mode": mode}).settings)
    assert sim.rig.prepared(settings) is sim.rig.prepared(settings)  # prepared once per settings
    spec = sim.info.mode(mode)
    for group, specs, values in (("setpoint", spec.setpoints, settings.setpoint), ("gains", spec.gains, settings.gain)):
        for s in specs:
            assert s.minimum <= values[s.name] <= s.maximum, f"{group}.{s.name}"
            if s.derived:
                with pytest.raises(ConflictError) as caught:
                    sim.submit(command_from_dict({group: {s.name: s.default}}))
                assert caught.value.field == f"{group}.{s.name}"


# ----------------------------------------------------------------------------------- samples
@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_samples_are_one_column_per_channel_finite_but_for_absent_bodies(rig_name, mode):
    sim = in_mode(rig_name, mode)
    block = sim.run_for(1.0)
    assert block.data.shape == (len(block), len(sim.info.channels))
    absent = [sim.info.channel_index(n) for n in sim.info.mode(mode).absent]
    present = [i for i in range(len(sim.info.channels)) if i not in absent]
    assert np.all(np.isfinite(block.data[:, present]))
    assert np.all(np.isnan(block.data[:, absent]))
    assert np.all(block.column("mode") == sim.info.mode_names.index(mode))


@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_same_seed_same_trace_however_the_run_is_cut(rig_name, mode):
    whole = in_mode(rig_name, mode).run(1000)
    cut = in_mode(rig_name, mode)
    parts = [cut.run(n) for n in (1, 99, 300, 600)]
    np.testing.assert_array_equal(whole.data, np.concatenate([p.data for p in parts]))
    other = Simulator(make_rig(rig_name), seed=1, settings={"mode": mode}).run(1000)
    assert not np.array_equal(whole.data, other.data)


# ---------------------------------------------------------------------------------- analysis
@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_the_operating_point_is_an_equilibrium_and_the_jacobian_is_right(rig_name, mode):
    sim = analysable(rig_name, mode)
    lin = linearize(sim.rig, sim.settings)
    assert lin.residual <= sim.rig.equilibrium_tolerance
    assert lin.jacobian_error < 1e-5
    assert np.all(np.isfinite(lin.closed_loop_poles))
    assert max(p.real for p in lin.closed_loop_poles) < 0  # the default design holds the rig


@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_the_structural_sampled_loop_is_what_the_simulator_runs(rig_name, mode):
    sim = analysable(rig_name, mode)
    lin = linearize(sim.rig, sim.settings)
    if lin.sampled.oversampled:  # a sensor history: hundreds of exact zeros, deflated on both sides
        structural = nonzero_eigenvalues(lin.sampled_closed_loop_matrix)
        measured = nonzero_eigenvalues(tick_jacobian(sim.rig, sim.settings), rtol=1e-6)  # above the differences' noise
    else:
        structural = np.linalg.eigvals(lin.sampled_closed_loop_matrix)
        measured = np.linalg.eigvals(tick_jacobian(sim.rig, sim.settings))
    # Every structural z has its twin in the finite difference of the simulator's own tick; what
    # the finite difference adds beyond them is the controller's exact memory (z = 0) blurred.
    unmatched = list(measured)
    for z in structural:
        nearest = min(range(len(unmatched)), key=lambda i: abs(unmatched[i] - z))
        assert abs(unmatched[nearest] - z) < 1e-4 + 1e-4 * abs(z), (z, unmatched)
        unmatched.pop(nearest)
    assert all(abs(z) < 1e-3 for z in unmatched)
    poles = sampled_poles(lin.sampled_closed_loop_matrix, lin.dt_s, deflate=lin.sampled.oversampled)
    assert max(p.real for p in poles) < 0
    assert all(abs(p.imag) < math.pi / lin.dt_s + 1e-6 for p in poles)


# ------------------------------------------------------------------------------------ faults
FAULTS = [(rig, fault.name) for rig in sorted(RIGS) for fault in make_rig(rig).info.faults if fault != CONTROLLER_LOST]
"""The rigs' own faults; ``controller_lost`` is the twin's, raised by an external controller that
goes silent (tests/test_external.py)."""


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_every_fault_has_a_scenario(rig_name):
    rig = make_rig(rig_name)
    assert set(rig.fault_scenarios()) == {f.name for f in rig.info.faults if f != CONTROLLER_LOST}


@pytest.mark.parametrize("rig_name,fault", FAULTS, ids=[f"{r}-{f}" for r, f in FAULTS])
def test_every_fault_is_reachable_reported_and_recovered_by_reset(rig_name, fault):
    rig = make_rig(rig_name)
    scenario = rig.fault_scenarios()[fault]
    schedule = Schedule.from_dict({
        "rig": rig_name, "duration_s": scenario.duration_s, "settings": dict(scenario.settings),
        "commands": list(scenario.commands),
    })
    block, events, sim = run_schedule(schedule)
    assert fault in sim.faults and sim.fault
    raised = [e for e in events if e.kind == "fault" and fault in e.data["raised"]]
    assert len(raised) == 1 and raised[0].data["text"]
    assert np.all(~np.isinf(block.data))
    # Back to the catalog's params, then a reset: the fault clears and the rig runs again.
    defaults = {p.name: p.default for p in sim.info.params}
    changed = {k.split(".", 1)[1]: defaults[k.split(".", 1)[1]] for k in scenario.settings if k.startswith("params.")}
    if changed:
        sim.submit(SetParams(changed))
    sim.submit(Reset())
    sim.run_for(1.0)
    assert sim.faults == [] and sim.fault == ""


@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_alarm_bits_name_catalog_alarms_and_mode_switches_are_recorded(rig_name, mode):
    sim = Simulator(make_rig(rig_name), settings=QUIET)
    sim.run(10)
    sim.submit(SetMode(mode))
    block = sim.run_for(0.5)
    bits = np.unique(block.column("alarm").astype(np.int64))
    assert all(b < (1 << len(sim.info.alarms)) for b in bits)
    if mode != sim.info.default_mode:
        assert [e.kind for e in sim.events].count("mode") == 1
    assert set(sim.alarms) <= {a.name for a in sim.info.alarms}


# ------------------------------------------------------------------------------------- scene
@pytest.mark.parametrize("rig_name,mode", RIG_MODES, ids=IDS)
def test_a_scene_exists_and_draws_every_sample(rig_name, mode):
    from tests.scene_doubles import FakeSceneApi
    from web.scenes import SCENES, RigScene, scene_for

    assert rig_name in SCENES
    scene = scene_for(rig_name)
    assert isinstance(scene, RigScene) and scene.cameras() and scene.magnifications
    sim = in_mode(rig_name, mode)
    sample = dict(zip(sim.info.channel_names, sim.run(5).data[-1].tolist()))
    api = FakeSceneApi()
    handles = scene.build(api)
    for magnification in scene.magnifications:
        scene.apply(handles, sample, dict(sim.settings.active_params), magnification)
        assert isinstance(scene.caption(sample, magnification), str)
    poses = [v for h in api.nodes.values() for k, v in h.assigned.items() if k in ("position", "wxyz")]
    assert poses and all(np.all(np.isfinite(v)) for v in poses)


# ------------------------------------------------------------------------------ time travel
class _Samples:
    """A runtime listener keeping every sample row by tick, and the events."""

    def __init__(self) -> None:
        self.rows: dict[int, np.ndarray] = {}
        self.events: list[dict] = []

    def on_samples(self, batch) -> None:
        first = batch.block.seq
        for k, row in enumerate(batch.block.data):
            self.rows[first + k] = row

    def on_event(self, event) -> None:
        self.events.append(event)


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_a_rewind_then_resume_runs_the_same_samples_bit_for_bit(rig_name):
    """The live runtime, paused and stepped in uneven pieces with a user's commands between
    them; rewound to a tick after the last command; stepped again: every sample of the ticks
    run twice is the same, bit for bit, and the rewind is announced with both runs."""
    from server.live.runtime import Runtime
    from tests.test_history import commands_of
    from twin.history import HistoryLimits

    runtime = Runtime(rig_name, twin_id="conformance", history=HistoryLimits(checkpoint_s=0.3))
    samples = _Samples()
    runtime.add_listener(samples)
    runtime.set_run(running=False)
    rate = runtime.info.tick_rate_hz
    pieces = [int(n) for n in np.random.default_rng(5).integers(1, 300, size=40)]
    for k, command in enumerate(commands_of(rig_name)[:3]):  # no reset: what it resets is checked by test_history
        runtime.submit(command)
        runtime.step(pieces[k])
    rewind_tick = runtime.status()["tick"] + 7
    while runtime.status()["tick"] < rewind_tick + round(1.5 * rate):
        runtime.step(pieces[len(samples.rows) % len(pieces)])
    end = runtime.status()["tick"]
    first = {tick: samples.rows[tick] for tick in range(rewind_tick, end)}
    run_before = runtime.run_id
    answer = runtime.rewind(t_s=rewind_tick / rate)
    assert answer["tick"] == rewind_tick and answer["running"] is False and answer["previous_run"] == run_before != answer["run"]
    while runtime.status()["tick"] < end:
        runtime.step(min(end - runtime.status()["tick"], 113))
    again = {tick: samples.rows[tick] for tick in range(rewind_tick, end)}  # the ticks again (seq: tick here, one segment)
    (rewind,) = [e for e in samples.events if e["kind"] == "rewind"]
    assert rewind["run"] == answer["run"] and rewind["data"]["previous_run"] == run_before
    assert (rewind["data"]["from_tick"], rewind["data"]["to_tick"]) == (end, rewind_tick)
    for tick in range(rewind_tick, end):
        np.testing.assert_array_equal(again[tick], first[tick], err_msg=f"{rig_name}: tick {tick}")
