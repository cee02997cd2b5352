"""The dashboard's parts without a browser: plot layout, display units, the no-clamping number
fields, the fault-injection checkboxes, the status line and the event list."""

from __future__ import annotations

import numpy as np
import pytest

from twin import ValidationError, make_rig
from web.controls import HOLD_S, Controls, injection_groups
from web.fields import NumberEntry, decimals_for, display_text, range_error
from web.plots import coinciding, decimate, display_unit_for, format_value, plot_specs, shown, y_range_for
from web.status import EventList, describe_event, status_html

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

    def on_submit(self, callback):
        self.submit_callback = callback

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
        handle.disabled = bool(kwargs.get("disabled", False))
        handle.label = args[0] if args and isinstance(args[0], str) else ""
        handle.hint = kwargs.get("hint") or ""
        return handle


def keystrokes(controls, entry, *values):
    """Typing: each value lands in the field as the browser sends it (a keystroke's parse)."""
    for value in values:
        entry.handle.value = value
        controls.typed(entry)


def test_a_number_field_sends_only_on_enter_and_refuses_out_of_travel_in_the_field():
    sent = []

    def command(kind, payload):
        if kind == "gains" and payload.get("k1", 0) > 300:
            raise ValidationError("gains.k1", "the twin says no")
        sent.append((kind, payload))

    controls = Controls(FakeGui(), command, ("balls",), "balls")
    controls.build(BALLS)
    controls.show_mode("single")
    controls.sync({"setpoint.z1": 0.01761, "gains.k1": 125.0, "mode": "single"}, "single", 1.0)
    entry = controls.entry("setpoint.z1", "single")
    assert isinstance(entry, NumberEntry) and entry.box.visible and entry.handle.value == 17.61
    assert controls.entry("setpoint.z2", "single") is None and controls.entry("setpoint.z2", "indirect").box.visible is False
    # Keystrokes 1, 17, 17.4, 17.45 (mm): nothing is sent, however long the typing pauses; the
    # field is pending, says so, and the twin's value does not overwrite it.
    keystrokes(controls, entry, 1.0, 17.0, 17.4, 17.45)
    controls.sync({"setpoint.z1": 0.01761, "mode": "single"}, "single", 1.0, now=1e9)
    assert sent == [] and entry.pending and entry.handle.value == 17.45
    assert "pending" in entry.note.content and "Enter" in entry.note.content and "17.610 mm" in entry.note.content and entry.note.visible
    # Enter: one command, 17.45 mm; the note goes.
    assert controls.submit(entry)
    assert sent == [("setpoint", {"z1": pytest.approx(0.01745)})] and not entry.pending and entry.note.content == ""
    keystrokes(controls, entry, 17.45)  # a keystroke's callback that ran after Enter's: nothing pending
    assert not entry.pending and entry.note.content == ""
    # 50 mm is outside the travel: refused in the field, with the range; nothing is sent; the
    # field keeps what was typed, and the twin's value does not overwrite it.
    keystrokes(controls, entry, 5.0, 50.0)
    assert not controls.submit(entry)
    assert len(sent) == 1 and "refused" in entry.note.content and "50.000 mm is outside [12.000 mm, 22.000 mm]" in entry.note.content
    controls.sync({"setpoint.z1": 0.01745, "mode": "single"}, "single", 1.0, now=1e9)
    assert entry.handle.value == 50.0 and "refused" in entry.note.content
    # Typing again clears the refusal; Enter sends the new value.
    keystrokes(controls, entry, 1.0, 17.0, 17.5)
    assert "refused" not in entry.note.content and "pending" in entry.note.content
    assert controls.submit(entry) and sent[-1] == ("setpoint", {"z1": pytest.approx(0.0175)})
    # Enter without a change sends nothing.
    assert controls.submit(entry) and len(sent) == 2
    # The twin's own refusal is shown in the field the same way.
    k1 = controls.entry("gains.k1", "single")
    keystrokes(controls, k1, 3.0, 35.0, 350.0)
    assert not controls.submit(k1)
    assert "refused" in k1.note.content and "the twin says no" in k1.note.content and len(sent) == 2
    # A field nobody typed in follows the twin (REST, another browser).
    controls.sync({"setpoint.z1": 0.0176, "gains.k1": 125.0, "mode": "single"}, "single", 1.0, now=1e9)
    assert entry.handle.value == 17.6


def test_derived_settings_are_shown_disabled_with_the_twins_value():
    controls = Controls(FakeGui(), lambda kind, payload: None, ("balls",), "balls")
    controls.build(BALLS)
    controls.show_mode("indirect")
    z1 = controls.entry("setpoint.z1", "indirect")
    controls.sync({"setpoint.z1": 0.0174103, "setpoint.z2": 0.03589, "mode": "indirect"}, "indirect", 1.0)
    assert z1.handle.value == 17.41 and controls.entry("setpoint.z2", "indirect").handle.value == 35.89


def test_free_references_make_the_derived_fields_editable_and_off_again_read_only():
    sent = []
    controls = Controls(FakeGui(), lambda kind, payload: sent.append((kind, payload)), ("balls",), "balls")
    controls.build(BALLS)
    controls.show_mode("indirect")
    z1, i0 = controls.entry("setpoint.z1", "indirect"), controls.entry("gains.i0", "indirect")
    assert z1.handle.disabled and i0.handle.disabled and "gains.free_references" in z1.handle.hint
    derived = {"setpoint.z1": 0.0174103, "setpoint.z2": 0.03589, "gains.i0": 0.39987, "gains.free_references": 0.0, "mode": "indirect"}
    controls.sync(derived, "indirect", 1.0, now=1e9)
    assert z1.handle.disabled and i0.handle.disabled
    controls.sync({**derived, "gains.free_references": 1.0}, "indirect", 1.0, now=2e9)
    assert not z1.handle.disabled and not i0.handle.disabled
    keystrokes(controls, z1, 17.44)
    assert controls.submit(z1) and sent[-1] == ("setpoint", {"z1": pytest.approx(0.01744)})
    controls.sync(derived, "indirect", 1.0, now=3e9)
    assert z1.handle.disabled and i0.handle.disabled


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
    # Free references off the equilibrium: said on the status line, with why (not a fault).
    line = status_html({**status, "mode": "indirect", "alarms": ["references_not_equilibrium"]}, BALLS)
    assert "ALARM: references_not_equilibrium: free references" in line and "not a fault" in line and "fault: none" in line


def test_status_line_says_when_the_design_cannot_hold_the_plant():
    status = {"rig": "lamstf", "mode": "digital", "running": True, "speed": 1.0, "sim_time_s": 1.0, "tick": 1000,
              "realtime_factor": 1.0, "fault": "", "alarms": []}
    unstable = {"stable": False, "largest_real_part_1_s": 16.84, "loop": "sampled", "text": "", "tick": 0}
    line = status_html({**status, "stability": unstable}, {})
    assert "DESIGN UNSTABLE: largest real part +16.8 1/s" in line and "#c92a2a" in line
    stable = {**unstable, "stable": True, "largest_real_part_1_s": -51.42}
    assert "design: stable (largest real part -51.4 1/s" in status_html({**status, "stability": stable}, {})
    not_analysed = {"stable": None, "largest_real_part_1_s": None, "loop": None, "text": "not analysed: mode off", "tick": 0}
    assert "design" not in status_html({**status, "stability": not_analysed}, {}) and "design" not in status_html(status, {})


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
    keystrokes(controls, entry, 5.0, 50.0)
    assert not controls.submit(entry)
    assert sent == [] and "outside" in entry.note.content and "20" in entry.note.content
    keystrokes(controls, entry, 5.0)
    assert controls.submit(entry) and sent == [("run", {"speed": 5.0})]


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
    assert notes == []  # cleared by the end: no notification left over it (the list has it)
    chatter.append({"kind": "alarm", "t": 0.2, "tick": 200, "data": {"raised": ["coil_saturated"], "cleared": [], "text": "limit"}})
    panel.add_events(chatter[-3:])  # ... and raised again, still on: one notification
    assert notes == [("Alarm: coil_saturated", "orange")]
    rows = panel.events.newest()
    assert len(rows) == 1 and rows[0].count == 202 and not rows[0].cleared  # one entry, counted, first and last time
    assert "0.000-0.200 s" in panel.event_list.content and "(x202)" in panel.event_list.content
    for tick in range(201, 400):  # chattering on: no further notification
        panel.add_events([{"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": ["coil_saturated"], "cleared": [], "text": "limit"}},
                          {"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": [], "cleared": ["coil_saturated"], "text": ""}}])
        panel.add_events([{"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": ["coil_saturated"], "cleared": [], "text": "limit"}}])
    assert notes == [("Alarm: coil_saturated", "orange")] and len(panel.events.newest()) == 1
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
    assert coil.handle.value is False and coil.handle.label == "EM coil open" and "Raises coil_failed" in coil.handle.hint
    assert "(inject.coil_open)" in coil.handle.hint  # the human label in the panel, the name in its tooltip
    click(coil, True)
    assert sent == [("inject", {"coil_open": True})] and controls.message.content == ""
    # Paused at tick 100: the twin's settings in force still say off; the box stays ticked.
    controls.sync({"mode": "single", **off}, "single", 1.0, now=coil.applied_at + 10 * HOLD_S, tick=100)
    assert coil.handle.value is True and "injected: none" in controls.injected.content
    controls.sync({"mode": "single", **off, "inject.coil_open": True}, "single", 1.0, now=coil.applied_at + 10 * HOLD_S, tick=101)
    assert coil.handle.value is True and "EM coil open" in controls.injected.content
    # Changed elsewhere (REST, a schedule): the box follows.
    controls.sync({"mode": "single", **off, "inject.coil_open": True, "inject.sensor_z1_dropout": True}, "single", 1.0, tick=200)
    assert boxes["sensor_z1_dropout"].handle.value is True
    assert "EM coil open, PM sensor (z1) dropout" in controls.injected.content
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


def test_events_are_listed_by_tick_and_chattering_alarms_coalesce():
    events = EventList(shown=5)
    events.add({"kind": "setpoint", "t": 0.2, "tick": 200}, "setpoint b")
    events.add({"kind": "setpoint", "t": 0.1, "tick": 100}, "setpoint a")  # arrived late: still listed in tick order
    for tick in (300, 301, 305):
        events.add({"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"raised": ["target_on_stand"], "text": "on its stand"}}, "")
        events.add({"kind": "alarm", "t": tick / 1000, "tick": tick, "data": {"cleared": ["target_on_stand"]}}, "")
    assert [r.text for r in events.newest()] == ["alarm target_on_stand: on its stand", "setpoint b", "setpoint a"]
    alarm = events.newest()[0]
    assert (alarm.count, alarm.t_first, alarm.t_last, alarm.cleared) == (3, 0.3, 0.305, True)
    # Raised again long after (more than COALESCE_S of simulated time): a new entry.
    events.add({"kind": "alarm", "t": 20.0, "tick": 20_000, "data": {"raised": ["target_on_stand"], "text": "on its stand"}}, "")
    assert [r.count for r in events.newest()[:2]] == [1, 3] and not events.newest()[0].cleared


def test_a_cleared_alarm_takes_its_notification_with_it_and_at_most_two_show():
    from web.status import StatusPanel

    shown_now: dict[int, FakeHandle] = {}

    class Client:
        def add_notification(self, title, body, **kwargs):
            handle = FakeHandle()
            handle.title, handle.body, handle.color = title, body, kwargs.get("color")
            handle.remove = lambda: shown_now.pop(id(handle), None)
            shown_now[id(handle)] = handle
            return handle

    class Server:
        gui = FakeGui()

        def on_client_connect(self, callback):
            pass

        def get_clients(self):
            return {0: Client()}

    panel = StatusPanel(Server(), lambda kind, payload: True)
    panel.set_info(BALLS)
    panel.build_events()
    status = {"rig": "balls", "mode": "single", "running": True, "fault": "", "alarms": []}
    names = ["coil_saturated", "target_on_stand", "pm_on_stop"]
    panel.add_events([{"kind": "alarm", "t": 0.1 * k, "tick": 100 * k, "data": {"raised": [n], "text": ""}} for k, n in enumerate(names)])
    panel.add_events([{"kind": "fault", "t": 1.0, "tick": 1000, "data": {"raised": ["pm_dropped"], "text": "PM fell"}}])
    panel.add_events([{"kind": "fault", "t": 1.1, "tick": 1100, "data": {"raised": ["target_dropped"], "text": "fell"}}])
    assert len(shown_now) == 2  # one stack: the fault's and the alarms'
    alarm = next(h for h in shown_now.values() if h.color == "orange")
    assert alarm.title == "Alarm: coil_saturated, target_on_stand and 1 more"
    assert next(h for h in shown_now.values() if h.color == "red").title == "Fault: target_dropped"
    panel.update({**status, "fault": "target_dropped", "alarms": ["pm_on_stop"]})
    assert alarm.title == "Alarm: pm_on_stop"
    panel.update({**status, "fault": "target_dropped", "alarms": []})  # cleared: its notification goes
    assert [h.color for h in shown_now.values()] == ["red"]
    panel.update(status)  # the fault reset
    assert shown_now == {}


def test_a_plots_unit_and_range_follow_its_values_and_coinciding_traces_are_found():
    mm, nm = ("mm", 1e3), ("nm", 1e9)
    assert display_unit_for("m", 0.0176, mm) == mm
    assert display_unit_for("m", 5.1214e-11, mm) == nm  # lamstf's 51 pm off zero: not 0.000051 mm
    assert display_unit_for("m", 2e-6, mm) == ("µm", 1e6)
    assert display_unit_for("m", 1.2e-6, ("µm", 1e6)) == ("µm", 1e6) and display_unit_for("m", 0.8e-6, ("µm", 1e6)) == ("µm", 1e6)  # hysteresis
    assert display_unit_for("1", 5.0, ("1", 1.0)) == ("1", 1.0)
    lo, hi = y_range_for(17.598, 17.621, None)
    assert lo <= 17.598 and hi >= 17.621 and hi - lo < 0.1
    assert y_range_for(17.600, 17.620, (lo, hi)) == (lo, hi)  # held while it holds the data
    assert y_range_for(17.0, 17.7, (lo, hi)) != (lo, hi)
    low, high = y_range_for(0.0, 0.0, None)
    assert low < 0.0 < high
    t = np.linspace(0, 1, 200)
    a, b = np.sin(t), np.cos(t)
    assert coinciding(np.column_stack([a, b, a + 1e-6, b]), 2.0) == [(2, 0), (3, 1)]
    assert coinciding(np.column_stack([a, np.full_like(a, np.nan)]), 2.0) == []


def test_the_timelines_parts_parse_settings_align_a_branch_and_describe_a_rewind():
    from twin import TwinError
    from web.plots import Overlay
    from web.timeline import label_of, parse_settings

    assert parse_settings("gains.k1=90, setpoint.z1 = 0.0172; inject.coil_open=true, mode=indirect") == {
        "gains.k1": 90.0, "setpoint.z1": 0.0172, "inject.coil_open": True, "mode": "indirect"}
    assert parse_settings("  ") == {}
    with pytest.raises(TwinError, match="is not name=value"):
        parse_settings("gains.k1")
    dt = 1e-3
    overlay = Overlay("gains.k1=90", np.arange(100, 110) * dt, np.arange(20.0).reshape(10, 2), ("position/z1", "current/coil"))
    aligned = overlay.aligned(np.arange(95, 105) * dt, ["current/coil"])  # the live window's times: the same products
    assert np.isnan(aligned[:5, 0]).all() and aligned[5:, 0].tolist() == [1.0, 3.0, 5.0, 7.0, 9.0]
    assert label_of({"kind": "branch", "branch": {"settings": {"gains.k1": 90.0}}}) == "gains.k1=90"
    rewind = {"kind": "rewind", "data": {"from_t_s": 14.2, "to_t_s": 12.2, "branch": "b-1"}}
    assert describe_event(rewind, BALLS) == "rewound from 14.200 s to 12.200 s (the later timeline kept as branch b-1)"
