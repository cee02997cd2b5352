"""The dashboard's parts without a browser: plot layout, display units, the no-clamping number
fields, the fault-injection checkboxes, the status line and the event list."""

from __future__ import annotations

import numpy as np
import pytest

from twin import ValidationError, make_rig
from web.controls import (
    HOLD_S,
    SETTLE_S,
    Controls,
    NumberEntry,
    decimals_for,
    display_text,
    injection_groups,
    range_error,
)
from web.plots import decimate, format_value, plot_specs, shown
from web.status import describe_event, status_html

BALLS = make_rig("balls").info.as_dict()


def test_plots_are_one_per_quantity_and_display_unit_with_positions_per_axis():
    specs = {s.key: s for s in plot_specs(BALLS["channels"])}
    z1, z2 = specs["position/z1"], specs["position/z2"]
    # z1 (17 mm) and z2 (36 mm) never share an axis; each carries its own setpoint, dashed.
    assert z1.channels == ("position/z1", "setpoint/z1") and z1.dashed == ("setpoint/z1",)
    assert z2.channels == ("position/z2", "setpoint/z2")
    assert (z1.display_unit, z1.scale, z1.tab) == ("mm", 1000.0, "Positions")
    errors, currents = specs["error/µm"], specs["current/mA"]
    assert errors.channels == ("error/z1", "error/z2") and errors.display_unit == "µm" and errors.scale == pytest.approx(1e6)
    assert currents.channels == ("current/coil",) and currents.display_unit == "mA"
    assert specs["gap/em_pm"].channels == ("gap/em_pm",) and specs["gap/em_pm"].tab == "Gaps"
    tabs = [s.tab for s in plot_specs(BALLS["channels"])]
    assert tabs == sorted(tabs, key=["Positions", "Errors", "Currents", "Gaps"].index)
    # In single the target's plots are hidden, never removed.
    absent = next(m for m in BALLS["modes"] if m["name"] == "single")["absent"]
    assert shown(z2, absent) == () and shown(errors, absent) == ("error/z1",)


def test_plots_for_a_rig_with_many_axes_and_mixed_units():
    channels = [
        {"name": f"position/{a}", "unit": u, "display_unit": d, "display_scale": k}
        for a, u, d, k in (("x", "m", "µm", 1e6), ("y", "m", "µm", 1e6), ("rx", "rad", "µrad", 1e6))
    ] + [
        {"name": "error/x", "unit": "m", "display_unit": "nm", "display_scale": 1e9},
        {"name": "error/rx", "unit": "rad", "display_unit": "µrad", "display_scale": 1e6},
        *({"name": f"current/a{k}", "unit": "A", "display_unit": "A", "display_scale": 1.0} for k in range(12)),
    ]
    specs = plot_specs(channels)
    keys = [s.key for s in specs]
    assert keys[:3] == ["position/x", "position/y", "position/rx"]
    assert "error/nm" in keys and "error/µrad" in keys  # errors split by unit, never mixed
    assert len(next(s for s in specs if s.key == "current/A").channels) == 12


def test_lamstf_plots_each_axis_with_its_setpoint_angles_included():
    specs = {s.key: s for s in plot_specs(make_rig("lamstf").info.as_dict()["channels"])}
    for axis, unit in (("x", "mm"), ("y", "mm"), ("z", "mm")):
        assert specs[f"position/{axis}"].channels == (f"position/{axis}", f"setpoint/{axis}") and specs[f"position/{axis}"].display_unit == unit
    for axis in ("theta_y", "theta_z"):
        spec = specs[f"angle/{axis}"]
        assert spec.tab == "Positions" and spec.dashed == (f"setpoint/{axis}",) and spec.display_unit == "mrad"
    assert specs["error/µm"].channels == ("error/x", "error/y", "error/z") and specs["error/µrad"].channels == ("error/theta_y", "error/theta_z")
    assert len(specs["current/A"].channels) == 5


def test_decimation_bounds_the_points_and_keeps_the_peaks():
    t = np.arange(60_000) / 1000.0
    data = np.column_stack([np.sin(t), np.full_like(t, np.nan)])
    data[12_345, 0] = 5.0  # a one-sample spike
    td, dd = decimate(t, data, 1200)
    assert len(td) <= 1200 and dd.shape == (len(td), 2)
    assert dd[:, 0].max() == 5.0 and dd[:, 0].min() == pytest.approx(-1.0, abs=1e-3)
    assert np.all(np.isnan(dd[:, 1]))
    assert np.all(np.diff(td) >= 0)
    assert len(decimate(t[:500], data[:500], 1200)[0]) == 500


def test_readouts_keep_their_width():
    assert format_value(17.61, "mm") == "17.610 mm"
    assert format_value(-3.2, "µm") == "-3.2000 µm"
    assert format_value(399.87, "mA") == "399.87 mA"
    assert format_value(float("nan"), "mm") == "-"


def test_settings_are_typed_in_display_units_to_their_step():
    z1 = next(s for s in BALLS["modes"][0]["setpoints"] if s["name"] == "z1")
    assert (z1["display_unit"], z1["display_scale"]) == ("mm", 1000.0)
    assert decimals_for(z1["step"] * 1000.0) == 3  # 1 µm steps: 17.610 mm
    assert display_text(0.0175, z1) == "17.500 mm"
    assert range_error(0.0175, z1) is None
    assert range_error(0.05, z1) == "50.000 mm is outside [12.000 mm, 22.000 mm]"
    assert range_error(float("nan"), z1) == "must be a finite number"


class FakeHandle:
    def __init__(self, value=0.0):
        self.value, self.visible, self.content = value, True, ""
        self.label = self.hint = ""
        self.step = self.precision = None
        self.options: tuple = ()

    def on_update(self, callback):
        self.callback = callback

    def on_click(self, callback):
        self.callback = callback

    def remove(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class FakeGui:
    def __getattr__(self, name):
        if name.startswith("add_"):
            return self._add
        raise AttributeError(name)

    @staticmethod
    def _add(*args, **kwargs):
        handle = FakeHandle(kwargs.get("initial_value", 0.0))
        handle.label = args[0] if args and isinstance(args[0], str) else ""
        handle.hint = kwargs.get("hint") or ""
        return handle


def test_a_number_field_applies_only_when_settled_and_refuses_out_of_travel_visibly():
    sent = []

    def command(kind, payload):
        if kind == "gains" and payload.get("k1", 0) > 300:
            raise ValidationError("gains.k1", "the twin says no")
        sent.append((kind, payload))

    controls = Controls(FakeGui(), command, ("balls",), "balls")
    controls.build(BALLS)
    controls.show_mode("single")
    entry = controls.entry("setpoint.z1", "single")
    assert isinstance(entry, NumberEntry) and entry.handle.visible
    assert controls.entry("setpoint.z2", "single") is None and controls.entry("setpoint.z2", "indirect").handle.visible is False
    # Keystrokes 1, 17, 17.5 (mm): nothing is sent until the typing settles, then 0.0175 m.
    for k, typed in enumerate((1.0, 17.0, 17.5)):
        controls._typed(entry, typed)
        controls.apply_pending(now=entry.pending[1] + 0.1 * k)
    assert sent == []
    controls.apply_pending(now=entry.pending[1] + SETTLE_S + 0.01)
    assert sent == [("setpoint", {"z1": pytest.approx(0.0175)})]
    # 50 mm is outside the travel: refused here, visibly, and nothing is sent.
    controls._typed(entry, 50.0)
    controls.apply_pending(now=entry.pending[1] + SETTLE_S + 0.01)
    assert len(sent) == 1 and "Refused" in controls.message.content and "setpoint.z1" in controls.message.content
    # The field goes back to the twin's value at the next sync.
    controls.sync({"setpoint.z1": 0.0175, "mode": "single"}, "single", 1.0)
    assert entry.handle.value == 17.5
    # The twin's own refusal is shown the same way.
    k1 = controls.entry("gains.k1", "single")
    controls._typed(k1, 350.0)
    controls.apply_pending(now=k1.pending[1] + SETTLE_S + 0.01)
    assert "gains.k1" in controls.message.content and "the twin says no" in controls.message.content


def test_derived_settings_are_shown_disabled_with_the_twins_value():
    controls = Controls(FakeGui(), lambda kind, payload: None, ("balls",), "balls")
    controls.build(BALLS)
    controls.show_mode("indirect")
    z1 = controls.entry("setpoint.z1", "indirect")
    controls.sync({"setpoint.z1": 0.0174103, "setpoint.z2": 0.03589, "mode": "indirect"}, "indirect", 1.0)
    assert z1.handle.value == 17.41 and controls.entry("setpoint.z2", "indirect").handle.value == 35.89


def test_the_disturbance_panel_offers_a_pulse_in_its_unit():
    sent = []
    controls = Controls(FakeGui(), lambda kind, payload: sent.append((kind, payload)), ("balls",), "balls")
    controls.build(BALLS)
    controls.disturb_input.value = "force/pm"
    controls._show_disturbance_unit()
    assert controls.disturb_value.label == "Value [mN]" and controls.disturb_value.value == 5.0
    controls.disturb_duration.value = 20.0
    assert controls.apply_disturbance()
    assert sent == [("disturbance", {"force/pm": pytest.approx(0.005), "duration_s": pytest.approx(0.02)})]
    controls.disturb_value.value = 0.0
    assert not controls.apply_disturbance() and "changes nothing" in controls.message.content


def test_status_line_shows_faults_and_alarms_in_colour():
    status = {"rig": "balls", "mode": "single", "running": True, "speed": 1.0, "sim_time_s": 1.5, "tick": 1500,
              "realtime_factor": 1.0, "fault": "", "alarms": []}
    assert "fault: none" in status_html(status, BALLS)
    line = status_html({**status, "fault": "pm_dropped: the PM fell", "alarms": ["coil_saturated"]}, BALLS)
    assert "FAULT: pm_dropped" in line and "#c92a2a" in line and "ALARM: coil_saturated" in line and "fault: none" not in line


def test_events_read_in_display_units():
    setpoint = {"kind": "setpoint", "t": 1.0, "tick": 1000, "data": {"z2": 0.0355, "derived": {"setpoint.z1": 0.0174}}}
    assert describe_event(setpoint, BALLS) == "setpoint z2 = 35.500 mm, (derived: setpoint.z1 = 17.400 mm)"
    assert describe_event({"kind": "mode", "data": {"value": "indirect"}}, BALLS) == "mode switched to indirect"
    fault = {"kind": "fault", "data": {"raised": ["pm_dropped"], "text": "PM fell"}}
    assert describe_event(fault, BALLS) == "FAULT pm_dropped: PM fell"
    pulse = {"kind": "disturbance", "data": {"force/pm": 0.005, "duration_s": 0.02}}
    assert describe_event(pulse, BALLS) == "disturbance force/pm = 5.0000 mN, for 20 ms"
    assert describe_event({"kind": "inject", "data": {"coil_open": True}}, BALLS) == "injected coil_open"
    both = {"kind": "inject", "data": {"sensor_z1_dropout": False, "coil_open": True, "sensor_z2_dropout": False}}
    assert describe_event(both, BALLS) == "injected coil_open; repaired sensor_z1_dropout, sensor_z2_dropout"


def test_the_speed_field_follows_the_rigs_largest_speed():
    sent = []
    controls = Controls(FakeGui(), lambda kind, payload: sent.append((kind, payload)), ("balls",), "balls")
    controls.build(BALLS)
    controls.sync({}, "single", 1.0, max_speed=20.0)
    entry = controls._speed_entry
    controls._typed(entry, 50.0)
    controls.apply_pending(now=entry.pending[1] + SETTLE_S + 0.01)
    assert sent == [] and "speed" in controls.message.content and "outside" in controls.message.content
    controls._typed(entry, 5.0)
    controls.apply_pending(now=entry.pending[1] + SETTLE_S + 0.01)
    assert sent == [("run", {"speed": 5.0})]


def test_a_chattering_alarm_is_notified_once_and_a_fault_until_reset():
    from web.status import StatusPanel

    notes = []

    class Client:
        def add_notification(self, title, body, **kwargs):
            notes.append((title, kwargs.get("color")))
            return FakeHandle()

    class Server:
        gui = FakeGui()

        def on_client_connect(self, callback):
            self.greet = callback

        def get_clients(self):
            return {0: Client()}

    panel = StatusPanel(Server(), lambda kind, payload: True)
    panel.set_info(BALLS)
    panel.build_events()
    chatter = []
    for tick in range(200):  # raised and cleared tick by tick, as a saturating amplifier does
        chatter.append({"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": ["coil_saturated"], "cleared": [], "text": "limit"}})
        chatter.append({"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": [], "cleared": ["coil_saturated"], "text": ""}})
    panel.add_events(chatter)
    assert notes == [("Alarm: coil_saturated", "orange")]
    assert len(panel.events) == 12  # the list keeps the newest
    panel.add_events([{"kind": "fault", "t": 1.0, "tick": 1000, "data": {"raised": ["pm_dropped"], "text": "PM fell"}}])
    assert notes[-1] == ("Fault: pm_dropped", "red") and len(panel.notifications) == 1
    panel.add_events([{"kind": "reset", "t": 1.1, "tick": 1100, "data": {"value": True}}])
    assert panel.notifications == []


def test_fault_injections_are_checkboxes_per_rig_that_follow_the_twin_and_show_a_refusal():
    """One checkbox per injection of the rig, created once per rig and hidden with it; a click
    sends ``inject`` and the box keeps the click until the twin has run the tick it applies at
    (paused: the next Step); after a reset the twin's settings untick it; a refusal is shown and
    the box goes back to the twin's value."""
    from types import SimpleNamespace

    sent = []

    def command(kind, payload):
        if kind == "inject" and "coil_stuck_at_limit" in payload:
            raise ValidationError("inject.coil_stuck_at_limit", "the twin says no")
        sent.append((kind, payload))
        return {"tick": 100, "t": 0.1, "settings": {}}

    def click(entry, value):
        entry.handle.value = value
        entry.handle.callback(SimpleNamespace(client_id=1, target=entry.handle))

    off = {f"inject.{i['name']}": False for i in BALLS["injections"]}
    controls = Controls(FakeGui(), command, ("balls", "lamstf"), "balls")
    controls.build(BALLS)
    boxes = controls.injection_entries
    assert list(boxes) == [i["name"] for i in BALLS["injections"]] and len(boxes) == 6
    coil = boxes["coil_open"]
    assert coil.handle.value is False and coil.handle.label == "coil_open" and "Raises coil_failed" in coil.handle.hint
    click(coil, True)
    assert sent == [("inject", {"coil_open": True})] and controls.message.content == ""
    # Paused at tick 100: the twin's settings in force still say off; the box stays ticked.
    controls.sync({"mode": "single", **off}, "single", 1.0, now=coil.applied_at + 10 * HOLD_S, tick=100)
    assert coil.handle.value is True and "injected: none" in controls.injected.content
    controls.sync({"mode": "single", **off, "inject.coil_open": True}, "single", 1.0, now=coil.applied_at + 10 * HOLD_S, tick=101)
    assert coil.handle.value is True and "coil_open" in controls.injected.content
    # Changed elsewhere (REST, a schedule): the box follows.
    controls.sync({"mode": "single", **off, "inject.coil_open": True, "inject.sensor_z1_dropout": True}, "single", 1.0, tick=200)
    assert boxes["sensor_z1_dropout"].handle.value is True
    assert "coil_open, sensor_z1_dropout" in controls.injected.content
    # Repair all switches off what the twin has on, and nothing else.
    assert controls.repair_all()
    assert sent[-1] == ("inject", {"coil_open": False, "sensor_z1_dropout": False})
    assert coil.handle.value is False
    # A reset: the twin's settings say off, every box is unticked.
    controls.sync({"mode": "single", **off}, "single", 1.0, now=coil.applied_at + 10 * HOLD_S, tick=300)
    assert not any(e.handle.value for e in boxes.values()) and "injected: none" in controls.injected.content
    # A refusal shows the message and the box returns to the twin's value at the next sync.
    stuck = boxes["coil_stuck_at_limit"]
    count = len(sent)
    click(stuck, True)
    assert len(sent) == count and "Refused" in controls.message.content and "inject.coil_stuck_at_limit" in controls.message.content
    controls.sync({"mode": "single", **off}, "single", 1.0, tick=300)
    assert stuck.handle.value is False
    # Another rig: its own boxes, the balls' hidden (never removed), and the same ones back.
    balls_box = controls._injections.box
    controls.build(make_rig("lamstf").info.as_dict())
    assert len(controls.injection_entries) == 20 and balls_box.visible is False
    lamstf_box = controls._injections.box
    controls.build(BALLS)
    assert controls.injection_entries is boxes and balls_box.visible is True and lamstf_box.visible is False
    # Six in one list; the Angstrom's 36 in a folder per kind of part.
    assert [(kind, len(specs)) for kind, specs in injection_groups(BALLS["injections"])] == [("", 6)]
    angstrom = make_rig("angstrom").info.as_dict()["injections"]
    assert [(kind, len(specs)) for kind, specs in injection_groups(angstrom)] == [("actuator", 24), ("probe", 12)]
