"""The dashboard's controls: rig, mode, run, setpoints, gains, disturbances (in display units)
and fault injections.

Every control goes through the twin's command path (``TwinLink.command``) and its validation.
Number fields are shown and typed in the catalog's display unit (mm, µm, mA, mN) and sent in SI.
A number field sends its value on Enter only, never while it is being typed: each field sits in
a form of its own (viser's form: Enter submits it), and its keystrokes only mark it *pending*,
said in orange under the field with the twin's value beside it. viser sends no focus events, so
a value left typed without Enter stays pending (and says so) instead of being applied when the
field loses focus. On Enter the value is checked against the setting's range here, then by the
twin; a refused value stays in the field, with why and the range in display units under it in
red, and nothing is sent. A pending or refused field is never overwritten by the twin's value;
the others follow the twin. Values are never clamped in the browser (viser's number input would
silently clamp a value outside its min/max and send it).

Inputs are created once per rig for the settings of every mode and shown or hidden on a mode
switch (creating and removing components while a browser replays them raced; see web.plots).

Fault injections (``inject.<name>``, the catalog's ``injections``) are one checkbox each in the
folder *Faults*: a checkbox shows at a glance whether that part has failed, which a dropdown of
names with Inject/Repair buttons would hide, and one click switches it. The folder is collapsed
by default and starts with the list of what is injected now and a *Repair all* button; a rig
with many (the Angstrom has 36) has its checkboxes in a folder per kind of part (actuator,
probe). A checkbox follows the settings in force; one just clicked keeps the value clicked until
the twin has run the tick the command applies at (a paused twin applies it at the next Step), so
it does not flick back while the command waits.
"""

from __future__ import annotations

import contextlib
import html
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from twin import TwinError
from web.fields import NumberEntry, decimals_for, derived_now, display_text, range_error, range_text

HOLD_S = 0.6
"""After a value is applied, the sync leaves the field alone this long (the twin applies it at
its next tick; the state read back may still be the old one)."""
WINDOWS_S = ("2", "5", "10", "30", "60")
FLAT_INJECTIONS = 8
"""A rig with more fault injections than this gets them in a folder per kind of part."""


@dataclass
class InjectionEntry:
    """The checkbox of one fault injection (``inject.<name>``)."""

    spec: dict[str, Any]
    handle: Any
    applied_at: float = -math.inf  # when it was last clicked (monotonic s)
    applies_at_tick: int | None = None  # the tick the twin applies that click at (its receipt)

    @property
    def dotted(self) -> str:
        return f"inject.{self.spec['name']}"


@dataclass
class _RigInjections:
    """A rig's fault-injection checkboxes, in a container of their own (hidden with the rig)."""

    box: Any
    entries: dict[str, InjectionEntry]


def injection_groups(specs: Sequence[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    """The checkboxes as they are laid out: in one list (group ``""``) up to ``FLAT_INJECTIONS``,
    beyond that in a folder per kind of part, the name's first word (``actuator``, ``probe``)."""
    kinds: dict[str, list[dict[str, Any]]] = {}
    for spec in specs:
        kinds.setdefault(spec["name"].split("_", 1)[0], []).append(spec)
    if len(specs) <= FLAT_INJECTIONS or len(kinds) < 2:
        return [("", list(specs))] if specs else []
    return list(kinds.items())


def injection_hint(spec: dict[str, Any]) -> str:
    """``the EM coil open: .... Raises coil_failed.``: what a checkbox does, for its tooltip."""
    reports = ", ".join(spec.get("reports", ()))
    return (f"{spec['description']} (inject.{spec['name']})." + (f" Raises {reports}." if reports else "")
            + " Untick to repair; a reset repairs every part.")


def injected_html(labels: list[str]) -> str:
    """The line above the checkboxes: which parts are failed now (their labels)."""
    if not labels:
        return "<div style='font-size:0.85em'>injected: none</div>"
    return f"<div style='font-size:0.85em;color:#c92a2a'><b>injected</b>: {html.escape(', '.join(labels))}</div>"


class Controls:
    """The control folders of the main panel, for one rig at a time."""

    def __init__(self, gui: Any, command: Callable[[str, Any], Any], rigs: tuple[str, ...], rig: str) -> None:
        self.gui = gui
        self._command = command
        self._entry_lock = threading.Lock()  # keystrokes and Enter arrive on viser's threads, the sync on the dashboard's
        self.entries: dict[str, NumberEntry] = {}
        self._entries_by_rig: dict[str, dict[str, NumberEntry]] = {}
        self.message = gui.add_html("")
        with gui.add_folder("Twin"):
            self.rig = gui.add_dropdown("Rig", options=rigs, initial_value=rig)
            self._on_user(self.rig, lambda v: self.send("rig", v))
            self.mode = gui.add_dropdown("Mode", options=("-",), initial_value="-")
            self._on_user(self.mode, lambda v: self.send("mode", v))
            self.run_buttons = gui.add_button_group("Run", options=("Pause", "Resume", "Step", "Reset"))
            self.run_buttons.on_click(lambda event: self._run_action(event.target.value))
            speed_spec = {"name": "speed", "unit": "1", "min": 0.1, "max": 100.0, "step": 0.1, "default": 1.0,
                          "description": "real-time factor the twin is driven at"}
            self._speed_entry = self._add_field("speed", "run", speed_spec, "Speed [x]", "real-time factor the twin is driven at; Enter applies")
            self._speed_entry.shown = 1.0
            self.speed = self._speed_entry.handle
        self.setpoint_folder = gui.add_folder("Setpoints")
        self.gain_folder = gui.add_folder("Gains")
        self.plant_folder = gui.add_folder("Plant as built", expand_by_default=False)  # the calibrated params
        with gui.add_folder("Disturbance", expand_by_default=False):
            self.disturb_input = gui.add_dropdown("Input", options=("-",))
            self.disturb_value = gui.add_number("Value", initial_value=0.0, hint="size of the pulse, in the unit shown")
            self.disturb_duration = gui.add_number("Duration [ms]", initial_value=20.0, step=1.0, hint="length of the pulse")
            self.disturb_button = gui.add_button("Apply disturbance")
            self.disturb_button.on_click(lambda _e: self.apply_disturbance())
            self.disturb_input.on_update(lambda _e: self._show_disturbance_unit())
        self._disturbances: dict[str, dict[str, Any]] = {}
        self._max_disturbance_s = 1.0
        self.fault_folder = gui.add_folder("Faults", expand_by_default=False)
        with self.fault_folder:
            self.injected = gui.add_html(injected_html([]))
            self.repair_button = gui.add_button("Repair all", hint="switch every fault injection of this rig off (the bodies are not reset)")
            self.repair_button.on_click(lambda _e: self.repair_all())
        self._injections_by_rig: dict[str, _RigInjections] = {}
        self._injections: _RigInjections | None = None
        self._injected_now: list[str] = []
        self._injection_lock = threading.Lock()

    # ---------------------------------------------------------------------------- commands
    def send(self, kind: str, payload: Any = None) -> bool:
        """Send a command; show the twin's refusal (naming the field) if it refuses."""
        return self._send(kind, payload)[0]

    def _send(self, kind: str, payload: Any = None) -> tuple[bool, Any]:
        """``send``, and the twin's receipt (None when refused)."""
        try:
            receipt = self._command(kind, payload)
        except TwinError as error:
            self.refuse(error.field, error.message)
            return False, None
        except Exception as error:  # e.g. the remote twin is unreachable
            self.message.content = f"<div style='color:#c92a2a;font-size:0.85em'><b>Error</b>: {html.escape(str(error))}</div>"
            return False, None
        self.message.content = ""
        return True, receipt

    def refuse(self, field_name: str, message: str) -> None:
        self.message.content = (
            f"<div style='color:#c92a2a;font-size:0.85em'><b>Refused</b> <code>{html.escape(field_name)}</code>: "
            f"{html.escape(message)}. Nothing was changed.</div>"
        )

    def _on_user(self, handle: Any, action: Callable[[Any], Any]) -> None:
        """Register ``action(value)`` for changes made in a browser (not by our own sync)."""

        def callback(event: Any) -> None:
            if event.client_id is not None:
                action(event.target.value)

        handle.on_update(callback)

    def _run_action(self, action: str) -> None:
        if action == "Pause":
            self.send("run", {"running": False})
        elif action == "Resume":
            self.send("run", {"running": True})
        elif action == "Step":
            self.send("step", 1)
        elif action == "Reset":
            self.send("reset")

    def typed(self, entry: NumberEntry) -> None:
        """A keystroke in a field (its value already in ``entry.handle``): pending, never sent."""
        with self._entry_lock:
            if entry.refused and entry.typed != entry.refused_value:
                entry.refused = ""
            self._show_note(entry)

    def submit(self, entry: NumberEntry) -> bool:
        """Enter in a field: check its value, send it, say what became of it under the field.
        Return whether the twin took it."""
        with self._entry_lock:
            value = entry.typed
            if value == entry.shown and not entry.refused:
                return True  # nothing typed: nothing to send
            value_si = value / entry.scale
            problem = range_error(value_si, entry.spec)
            if problem is None:
                ok, problem = self._send_field(entry, value_si)
            else:
                ok = False
            if ok:
                entry.refused, entry.shown, entry.applied_at = "", value, time.monotonic()
            else:
                entry.refused, entry.refused_value = problem or "refused", value
            self._show_note(entry)
            return ok

    def _send_field(self, entry: NumberEntry, value_si: float) -> tuple[bool, str]:
        """Send one field's value; (taken, why not)."""
        payload = {"speed": value_si} if entry.group == "run" else {entry.spec["name"]: value_si}
        try:
            self._command(entry.group, payload)
        except TwinError as error:
            return False, error.message
        except Exception as error:  # e.g. the remote twin is unreachable
            return False, str(error)
        self.message.content = f"*{entry.spec['name']} takes effect at the next Reset.*" if entry.group == "params" else ""
        return True, ""

    @staticmethod
    def _show_note(entry: NumberEntry) -> None:
        content = entry.note_html()
        if entry.note is not None and entry.note.content != content:
            entry.note.content = content
            entry.note.visible = bool(content)

    def forget(self) -> None:
        """Another twin is shown: a value still being typed or just applied belonged to the
        previous one (never sent to the new twin), the fields take the new twin's values at the
        next sync, and the message line is cleared."""
        with self._entry_lock:
            for entry in (*(e for entries in self._entries_by_rig.values() for e in entries.values()), self._speed_entry):
                entry.refused, entry.applied_at, entry.shown = "", 0.0, math.nan
                self._show_note(entry)
        self.message.content = ""

    # ------------------------------------------------------------------------------ layout
    def build(self, info: dict[str, Any]) -> None:
        """Inputs for every setpoint and gain of every mode of a rig (shown per mode).

        A rig's inputs are created on its first build and hidden, never removed, while another
        rig is shown (see ``web.plots.PlotPanel`` for the client race that removal runs into)."""
        for entry in self.entries.values():
            if entry.box.visible:
                entry.box.visible = False
        self.mode.options = tuple(m["name"] for m in info["modes"])
        self.rig.value = info["name"]
        if info["name"] not in self._entries_by_rig:
            self._entries_by_rig[info["name"]] = self._add_entries(info)
        self.entries = self._entries_by_rig[info["name"]]
        self._disturbances = {d["name"]: d for d in info["disturbances"]}
        self._max_disturbance_s = float(info.get("max_disturbance_s", 1.0))
        self.disturb_input.options = tuple(self._disturbances) or ("-",)
        self._show_disturbance_unit()
        self._build_injections(info)

    def _add_entries(self, info: dict[str, Any]) -> dict[str, NumberEntry]:
        """One hidden field per setting; modes that share a design share its fields."""
        entries: dict[str, NumberEntry] = {}
        for mode in info["modes"]:
            key = mode.get("shares") or mode["name"]
            for group, folder, specs in (("setpoint", self.setpoint_folder, mode["setpoints"]), ("gains", self.gain_folder, mode["gains"])):
                for spec in specs:
                    entry_key = f"{key}:{group}.{spec['name']}"
                    if entry_key not in entries:
                        with folder:
                            entries[entry_key] = self._add_entry(f"{group}.{spec['name']}", group, spec)
                    entries[entry_key].modes.add(mode["name"])
        for spec in (p for p in info.get("params", ()) if p.get("calibrated")):  # every mode's: the plant's own constants
            with self.plant_folder:
                entry = entries[f"params.{spec['name']}"] = self._add_entry(f"params.{spec['name']}", "params", spec)
            entry.modes.update(m["name"] for m in info["modes"])
        return entries

    def _add_entry(self, dotted: str, group: str, spec: dict[str, Any]) -> NumberEntry:
        unit = spec.get("display_unit", spec["unit"])
        label = f"{spec['name']} [{unit}]" if unit not in ("1", "") else spec["name"]
        hint = f"{spec['description']}. Range {range_text(spec)}. Enter applies a value typed."
        if group == "params":
            hint = (f"{spec['description']}: the plant as built (the controller keeps the paper's design). Range {range_text(spec)}. "
                    "Enter sets it; it takes effect at the next Reset.")
        if spec.get("derived"):
            freed = f" (settable while {spec['freed_by']} is on)" if spec.get("freed_by") else ""
            hint = f"{spec['description']}. Derived by the twin: shown, not set{freed}. Range {range_text(spec)}."
        return self._add_field(dotted, group, spec, label, hint, visible=False)

    def _add_field(self, dotted: str, group: str, spec: dict[str, Any], label: str, hint: str, *, visible: bool = True) -> NumberEntry:
        """A number field in a form of its own (Enter submits it), with its note line under it."""
        scale = float(spec.get("display_scale", 1.0))
        step = float(spec.get("step", (spec["max"] - spec["min"]) / 1e4)) * scale
        with self.gui.add_form(None, visible=visible) as box:
            handle = self.gui.add_number(label, initial_value=round(spec["default"] * scale, decimals_for(step)), step=step, hint=hint,
                                         disabled=bool(spec.get("derived")))
            note = self.gui.add_html("", visible=False)
        entry = NumberEntry(dotted, group, spec, handle, note=note, box=box)
        self._on_user(handle, lambda _v: self.typed(entry))
        box.on_submit(lambda _event: self.submit(entry))
        return entry

    def show_mode(self, mode: str) -> None:
        self.mode.value = mode
        for entry in self.entries.values():
            visible = mode in entry.modes
            if entry.box.visible != visible:
                entry.box.visible = visible

    def sync(
        self, settings: dict[str, Any], mode: str, speed: float, now: float | None = None, max_speed: float | None = None, tick: int | None = None,
    ) -> None:
        """Bring the fields back to the twin's values, except those being typed or just applied;
        ``max_speed``: the largest speed factor the twin's rig accepts; ``tick``: the twin's next
        tick (``status()["tick"]``), which tells when a clicked injection has been applied."""
        now = time.monotonic() if now is None else now
        if max_speed is not None:
            self._speed_entry.spec["max"] = float(max_speed)
        self._sync_injections(settings, now, tick)
        with self._entry_lock:
            for entry in (*self.entries.values(), self._speed_entry):
                if entry is not self._speed_entry and mode not in entry.modes:
                    continue
                if entry.spec.get("freed_by"):  # derived or set, as the twin's settings say now
                    derived = derived_now(entry.spec, settings)
                    if entry.handle.disabled != derived:
                        entry.handle.disabled = derived
                value_si = speed if entry is self._speed_entry else settings.get(entry.dotted)
                if value_si is None or now - entry.applied_at < HOLD_S:
                    continue
                twin_value = entry.shown_value(float(value_si))
                if not math.isfinite(entry.shown):  # a new twin or rig: the field takes its value
                    entry.shown, entry.refused = twin_value, ""
                    if entry.typed != twin_value:
                        entry.handle.value = twin_value
                    self._show_note(entry)
                elif entry.pending or entry.refused:  # typed: never overwritten; its note names the twin's value
                    if entry.shown != twin_value:
                        entry.shown = twin_value
                        self._show_note(entry)
                elif entry.shown != twin_value or entry.typed != twin_value:
                    entry.shown = twin_value
                    entry.handle.value = twin_value

    def entry(self, dotted: str, mode: str) -> NumberEntry | None:
        """The field of ``dotted`` (``setpoint.z1``) shown in ``mode``."""
        return next((e for e in self.entries.values() if e.dotted == dotted and mode in e.modes), None)

    # ---------------------------------------------------------------------- fault injection
    def _build_injections(self, info: dict[str, Any]) -> None:
        """Show the rig's checkboxes (created on its first build) and hide the previous rig's."""
        previous = self._injections
        current = self._injections_by_rig.get(info["name"])
        if current is None:
            current = self._injections_by_rig[info["name"]] = self._add_injections(info)
        elif current is not previous and not current.box.visible:
            current.box.visible = True
        if previous is not None and previous is not current and previous.box.visible:
            previous.box.visible = False
        for entry in current.entries.values():  # a new twin's ticks start again: no click is waiting
            entry.applied_at, entry.applies_at_tick = -math.inf, None
        self._injections = current
        self._injected_now = []
        self.injected.content = injected_html([])

    def _add_injections(self, info: dict[str, Any]) -> _RigInjections:
        entries: dict[str, InjectionEntry] = {}
        with self.fault_folder:
            box = self.gui.add_folder(None)  # no header: a container to hide with the rig
            with box:
                if not info.get("injections"):
                    self.gui.add_markdown("*This rig has no fault injections.*")
                for kind, specs in injection_groups(info.get("injections", ())):
                    with self.gui.add_folder(f"{kind} ({len(specs)})", expand_by_default=False) if kind else contextlib.nullcontext():
                        for spec in specs:
                            handle = self.gui.add_checkbox(spec.get("label") or spec["name"], initial_value=bool(spec.get("default", False)),
                                                           hint=injection_hint(spec))
                            entry = entries[spec["name"]] = InjectionEntry(spec, handle)
                            self._on_user(handle, lambda v, entry=entry: self.set_injection(entry, bool(v)))
        return _RigInjections(box, entries)

    @property
    def injection_entries(self) -> dict[str, InjectionEntry]:
        """The checkboxes of the rig shown, by injection name."""
        return self._injections.entries if self._injections is not None else {}

    def set_injection(self, entry: InjectionEntry, on: bool) -> bool:
        """A checkbox clicked: switch that injection on or off through the twin's command path."""
        return self._inject({entry.spec["name"]: on})

    def repair_all(self) -> bool:
        """Switch off every injection the twin has on (nothing is sent when none is)."""
        return self._inject(dict.fromkeys(self._injected_now, False)) if self._injected_now else True

    def _inject(self, values: dict[str, bool]) -> bool:
        """Send ``SetInjections(values)``; the checkboxes show ``values`` until the twin applies
        them, or the twin's values again at the next sync if it refuses."""
        with self._injection_lock:  # (the click arrives on viser's thread, the sync on the dashboard's)
            entries = [self.injection_entries[name] for name in values if name in self.injection_entries]
            for entry in entries:
                entry.applied_at, entry.applies_at_tick = time.monotonic(), None
        ok, receipt = self._send("inject", values)
        tick = receipt.get("tick") if isinstance(receipt, dict) else None
        with self._injection_lock:
            for entry in entries:
                if not ok:
                    entry.applied_at = -math.inf  # the next sync puts the twin's value back
                    continue
                entry.applies_at_tick = int(tick) if isinstance(tick, int) else None
                if bool(entry.handle.value) != values[entry.spec["name"]]:  # a sync that ran before the click was seen
                    entry.handle.value = values[entry.spec["name"]]
        return ok

    def _sync_injections(self, settings: dict[str, Any], now: float, tick: int | None) -> None:
        with self._injection_lock:
            self._sync_injections_locked(settings, now, tick)

    def _sync_injections_locked(self, settings: dict[str, Any], now: float, tick: int | None) -> None:
        entries = self.injection_entries
        injected = [name for name in entries if settings.get(f"inject.{name}") is True]
        if injected != self._injected_now:
            self._injected_now = injected
            self.injected.content = injected_html([entries[name].spec.get("label") or name for name in injected])
        for entry in entries.values():
            value = settings.get(entry.dotted)
            if value is None:
                continue
            if now - entry.applied_at < HOLD_S:
                continue
            if entry.applies_at_tick is not None:
                if tick is not None and tick <= entry.applies_at_tick:
                    continue  # the twin has not run the tick it applies the click at (paused)
                entry.applies_at_tick = None
            if bool(entry.handle.value) != bool(value):
                entry.handle.value = bool(value)

    # ------------------------------------------------------------------------ disturbance
    def _show_disturbance_unit(self) -> None:
        spec = self._disturbances.get(self.disturb_input.value)
        if spec is None:
            self.disturb_value.label = "Value"
            return
        scale = float(spec.get("display_scale", 1.0))
        self.disturb_value.label = f"Value [{spec.get('display_unit', spec['unit'])}]"
        step = float(spec.get("step", 1e-4)) * scale
        self.disturb_value.step = step
        self.disturb_value.precision = decimals_for(step)
        self.disturb_value.value = round(float(spec["default"]) * scale, 6)
        self.disturb_value.hint = f"{spec['description']}. Range {display_text(spec['min'], spec)} to {display_text(spec['max'], spec)}."

    def apply_disturbance(self) -> bool:
        spec = self._disturbances.get(self.disturb_input.value)
        if spec is None:
            self.refuse("disturbance", "this rig has no disturbance inputs")
            return False
        value_si = float(self.disturb_value.value) / float(spec.get("display_scale", 1.0))
        duration_s = float(self.disturb_duration.value) * 1e-3
        problem = range_error(value_si, spec)
        if problem is not None:
            self.refuse(f"disturbance.{spec['name']}", problem)
            return False
        if value_si == 0.0:
            self.refuse(f"disturbance.{spec['name']}", "a pulse of 0 changes nothing; enter its size")
            return False
        if not 0.0 < duration_s <= self._max_disturbance_s:
            self.refuse("disturbance.duration_s", f"{duration_s * 1e3:g} ms is outside (0, {self._max_disturbance_s * 1e3:g}] ms")
            return False
        return self.send("disturbance", {spec["name"]: value_si, "duration_s": duration_s})
