"""The dashboard's status line, its alarms and faults, and the list of events.

A fault (latched: a body dropped) or an alarm (a body on a stop, an amplifier at its limit)
shows in the status line in colour and as a notification in every browser, with its text and
tick; the Reset button sits right under the status line. Notifications are one stack of at most
two per browser: the fault's (until a reset clears it) and the alarms' (those active now, with a
count of the rest, gone as soon as the twin clears them). Events (commands applied, mode
switches, fault injections, resets, faults) are listed newest first by tick, with their
simulated time and tick, values in the catalog's display units. An alarm that chatters (raised
and cleared tick by tick) is one entry with a count and its first and last time: the twin's
alarm channel and event stream stay exact, the coalescing is only here.
"""

from __future__ import annotations

import html
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from web.plots import format_value

EVENTS_SHOWN = 12
ALARM_RENOTIFY_S = 10.0
"""An alarm that chatters (raised and cleared tick by tick) is notified once per this long."""
COALESCE_S = 10.0
"""An alarm raised again within this much simulated time of its last raise is the same entry."""
ALARM_TOAST_S = 8.0
"""An alarm notification closes itself after this long (the status line keeps the alarm)."""
ALARMS_NAMED = 2
"""An alarm notification names this many alarms and counts the rest."""
RED, ORANGE, GREEN = "#c92a2a", "#e8590c", "#2b8a3e"


def setting_specs(info: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Every setting of a catalog by dotted name: ``"setpoint.z1"`` -> its spec (any mode),
    ``"disturbance.force/pm"`` -> the disturbance input's."""
    out: dict[str, dict[str, Any]] = {}
    for mode in info.get("modes", ()):
        for group, specs in (("setpoint", mode["setpoints"]), ("gains", mode["gains"])):
            for spec in specs:
                out.setdefault(f"{group}.{spec['name']}", spec)
    for spec in info.get("params", ()):
        out[f"params.{spec['name']}"] = spec
    for spec in info.get("disturbances", ()):
        out[f"disturbance.{spec['name']}"] = spec
    return out


def _value(spec: Mapping[str, Any] | None, value: Any) -> str:
    if spec is None or not isinstance(value, (int, float)):
        return html.escape(str(value))
    unit = spec.get("display_unit", spec.get("unit", ""))
    return format_value(float(value) * float(spec.get("display_scale", 1.0)), "" if unit == "1" else unit)


def describe_event(event: Mapping[str, Any], info: Mapping[str, Any], specs: Mapping[str, dict[str, Any]] | None = None) -> str:
    """One line of plain text for an event (values in display units); ``specs``: the catalog's
    ``setting_specs(info)`` when the caller already has them."""
    kind, data = event.get("kind", "?"), event.get("data") or {}
    specs = setting_specs(info) if specs is None else specs
    if kind in ("setpoint", "gains", "params", "disturbance"):
        parts = []
        for name, value in data.items():
            if name == "derived":
                continue
            if name == "duration_s":
                parts.append(f"for {float(value) * 1e3:g} ms")
                continue
            parts.append(f"{name} = {_value(specs.get(f'{kind}.{name}'), value)}")
        derived = data.get("derived") or {}
        if derived:
            parts.append("(derived: " + ", ".join(f"{k} = {_value(specs.get(k), v)}" for k, v in derived.items()) + ")")
        return f"{kind} " + ", ".join(parts)
    if kind == "inject":
        on = [name for name, value in data.items() if name != "derived" and value]
        off = [name for name, value in data.items() if name != "derived" and not value]
        return "; ".join(([f"injected {', '.join(on)}"] if on else []) + ([f"repaired {', '.join(off)}"] if off else [])) or "inject"
    if kind == "mode":
        return f"mode switched to {data.get('value', '?')}"
    if kind == "reset":
        return "reset"
    if kind == "fault":
        return f"FAULT {', '.join(data.get('raised', []))}: {data.get('text') or data.get('fault', '')}"
    if kind == "alarm":
        text = []
        if data.get("raised"):
            text.append(f"alarm {', '.join(data['raised'])}: {data.get('text', '')}")
        if data.get("cleared"):
            text.append(f"cleared {', '.join(data['cleared'])}")
        return "; ".join(text) or "alarm"
    if kind == "level":
        return f"{data.get('channel')} {data.get('from')} -> {data.get('value')}"
    if kind == "run":
        parts = [f"{k} = {v}" for k, v in data.items() if k != "reason"]
        return "run " + ", ".join(parts) + (f" ({data['reason']})" if data.get("reason") else "")
    if kind == "rig":
        return f"rig {data.get('from')} -> {data.get('to')}"
    if kind == "rewind":
        return (f"rewound from {float(data.get('from_t_s', 0.0)):.3f} s to {float(data.get('to_t_s', 0.0)):.3f} s "
                f"(the later timeline kept as branch {html.escape(str(data.get('branch')))})")
    return f"{kind} {html.escape(str(data))}"


def status_html(status: Mapping[str, Any], info: Mapping[str, Any]) -> str:
    """The status line: twin id, rig, mode, run state, time, real-time factor; fault and alarms in colour."""
    state = "running" if status.get("running") else "paused"
    twin = f" &middot; twin id <code>{html.escape(str(status['twin_id']))}</code>" if status.get("twin_id") else ""
    lines = [
        f"rig <b>{html.escape(str(status.get('rig', '?')))}</b>, mode <b>{html.escape(str(status.get('mode', '?')))}</b>{twin}",
        f"{state} at {float(status.get('speed', 0.0)):g}x",
    ]
    lines[1] += (f" &middot; sim time {float(status.get('sim_time_s', 0.0)):.3f} s &middot; tick {int(status.get('tick', 0))}"
                 f" &middot; real-time factor {float(status.get('realtime_factor', 0.0)):.3f}")
    texts = {f["name"]: f["text"] for f in (*info.get("faults", ()), *info.get("alarms", ()))}
    fault, alarms = status.get("fault") or "", status.get("alarms") or []
    if fault:
        lines.append(f"<span style='color:{RED};font-weight:700'>FAULT: {html.escape(fault)}</span> (Reset clears it)")
    else:
        lines.append(f"<span style='color:{GREEN}'>fault: none</span>")
    if alarms:
        described = "; ".join(f"{a}: {texts.get(a, '')}" for a in alarms)
        lines.append(f"<span style='color:{ORANGE};font-weight:700'>ALARM: {html.escape(described)}</span>")
    else:
        lines.append("alarms: none")
    design = stability_line(status.get("stability"))
    if design:
        lines.append(design)
    external = status.get("external")
    if external:
        lines.append(external_line(external))
    if not status.get("ready", True):
        lines.append(f"<span style='color:{ORANGE}'>warming up...</span>")
    return "<div style='font-size:0.85em;line-height:1.45'>" + "".join(f"<div>{line}</div>" for line in lines) + "</div>"


def stability_line(stability: Mapping[str, Any] | None) -> str:
    """Whether the design holds the plant (``GET /api/twin``'s ``stability``): red when it cannot,
    nothing where there is no design of the twin's to analyse (mode external, off)."""
    if not stability or stability.get("stable") is None:
        return ""
    real = float(stability["largest_real_part_1_s"])
    if stability["stable"]:
        return f"design: stable (largest real part {real:+.3g} 1/s, {html.escape(str(stability.get('loop')))} loop)"
    return (f"<span style='color:{RED};font-weight:700'>DESIGN UNSTABLE: largest real part {real:+.3g} 1/s</span> "
            f"({html.escape(str(stability.get('loop')))} loop: the controller cannot hold the plant at this operating point)")


def external_line(external: Mapping[str, Any]) -> str:
    """Mode external: who controls the rig, the round trip and the misses (``GET /api/twin``'s
    ``external``)."""
    def us(value: Any) -> str:
        return f"{float(value) * 1e6:.0f} us" if isinstance(value, int | float) and value == value else "-"

    who = html.escape(str(external.get("controller") or "a controller"))
    if external.get("lost"):
        return f"<span style='color:{RED}'>external controller {who} lost: the rig's own controller holds it</span>"
    if not external.get("engaged"):
        return (f"<span style='color:{ORANGE}'>external: waiting for a controller ({html.escape(str(external.get('timing', '')))}); "
                "the rig's own holds it</span>")
    refused = sum((external.get("refused") or {}).values())
    color = ORANGE if external.get("late") else GREEN
    return (f"<span style='color:{color}'>controlled by <b>{who}</b></span> ({html.escape(str(external.get('timing', '')))}) &middot; "
            f"round trip p50 {us(external.get('rtt_p50_s'))}, p99 {us(external.get('rtt_p99_s'))} &middot; "
            f"missed {int(external.get('missed', 0))}, refused {refused}")


@dataclass
class EventRow:
    """One line of the event list: an event, or an alarm's raises coalesced (``count`` > 1)."""

    kind: str
    text: str
    t_first: float
    tick_first: int
    t_last: float
    tick_last: int
    key: str = ""  # "alarm:<name>" for an alarm's row (the one its next raises join)
    count: int = 1
    cleared: bool = False

    def html(self) -> str:
        colour = RED if self.kind == "fault" else ORANGE if self.kind == "alarm" and not self.cleared else "inherit"
        when = f"{self.t_first:.3f} s" if self.count == 1 else f"{self.t_first:.3f}-{self.t_last:.3f} s"
        text = self.text + (f" (x{self.count})" if self.count > 1 else "") + ("; cleared" if self.cleared and self.key else "")
        return (f"<tr style='color:{colour}'><td style='padding-right:6px;white-space:nowrap'>{when}</td>"
                f"<td>{html.escape(text)}</td></tr>")


class EventList:
    """The events, newest tick first, an alarm's chatter coalesced into one row (pure: no GUI)."""

    def __init__(self, shown: int = EVENTS_SHOWN) -> None:
        self.shown = shown
        self.rows: list[EventRow] = []
        self._alarm_rows: dict[str, EventRow] = {}

    def clear(self) -> None:
        self.rows.clear()
        self._alarm_rows.clear()

    def add(self, event: Mapping[str, Any], text: str) -> None:
        kind, data = str(event.get("kind", "?")), event.get("data") or {}
        t, tick = float(event.get("t", 0.0)), int(event.get("tick", -1) if isinstance(event.get("tick"), int) else -1)
        if kind != "alarm":
            self.rows.append(EventRow(kind, text, t, tick, t, tick))
        else:
            for name in data.get("raised", ()):
                row = self._alarm_rows.get(name)
                if row is not None and t - row.t_last <= COALESCE_S:
                    row.count, row.t_last, row.tick_last, row.cleared = row.count + 1, t, tick, False
                else:
                    row = self._alarm_rows[name] = EventRow(kind, f"alarm {name}: {data.get('text', '')}".rstrip(": "), t, tick, t, tick, key=f"alarm:{name}")
                    self.rows.append(row)
            for name in data.get("cleared", ()):
                row = self._alarm_rows.get(name)
                if row is not None and t - row.t_last <= COALESCE_S:
                    row.cleared = True
                else:
                    self.rows.append(EventRow(kind, f"cleared {name}", t, tick, t, tick, key=""))
                    self.rows[-1].cleared = True
        self.rows.sort(key=lambda r: (r.tick_last, r.t_last))  # stable: same tick, arrival order
        if len(self.rows) > 4 * self.shown:  # the alarms' rows that fell off the list start afresh
            dropped, self.rows = self.rows[:-4 * self.shown], self.rows[-4 * self.shown:]
            for row in dropped:
                if row.key and self._alarm_rows.get(row.key.split(":", 1)[1]) is row:
                    del self._alarm_rows[row.key.split(":", 1)[1]]

    def newest(self) -> list[EventRow]:
        """The rows shown, newest first."""
        return self.rows[::-1][: self.shown]

    def html(self) -> str:
        rows = self.newest()
        return "<table style='font-size:0.8em'>" + "".join(r.html() for r in rows) + "</table>" if rows else "<i>none yet</i>"


class StatusPanel:
    """Status line, Reset button, notifications for faults and alarms, the event list."""

    def __init__(self, server: Any, send: Callable[[str, Any], bool]) -> None:
        gui = server.gui
        self.server = server
        self.line = gui.add_html("connecting...")
        self.reset_button = gui.add_button("Reset twin", hint="reset the twin to its initial state: clears faults")
        self.reset_button.on_click(lambda _e: send("reset", None))
        self.event_list: Any = None
        self.events = EventList()
        self.notifications: list[Any] = []  # the fault's notifications (one per browser), removed by a reset
        self._alarm_toasts: dict[Any, tuple[Any, float]] = {}  # browser -> (its alarm notification, when shown, monotonic s)
        self._fault = ""
        self._fault_text = ""
        self._alarms: list[str] = []  # active now (the twin's status)
        self._alarm_notified: dict[str, float] = {}  # alarm -> when it was last notified (monotonic s)
        self._info: Mapping[str, Any] = {}
        self._specs: dict[str, dict[str, Any]] = {}
        self._status: Mapping[str, Any] | None = None
        self._notice = ""
        server.on_client_connect(self._greet)

    def build_events(self) -> None:
        """The event list, in a folder of its own (called where it should appear in the panel)."""
        with self.server.gui.add_folder("Events"):
            self.event_list = self.server.gui.add_html("<i>none yet</i>")

    def _greet(self, client: Any) -> None:
        """A browser that opens while a fault is latched is told at once."""
        if self._fault:
            self.notifications.append(client.add_notification("Fault", f"{self._fault}. Reset clears it.", color="red", with_close_button=True))

    def set_info(self, info: Mapping[str, Any]) -> None:
        self._info = info
        self._specs = setting_specs(info)

    def update(self, status: Mapping[str, Any]) -> None:
        self._status = status
        self._render()
        fault = status.get("fault") or ""
        if fault != self._fault:
            self.reset_button.color = "red" if fault else None
            if not fault:
                self.clear_notifications()
            self._fault = fault
        alarms = list(status.get("alarms") or [])
        if alarms != self._alarms:
            self._alarms = alarms
            self._refresh_alarm_toasts()

    def set_notice(self, text: str) -> None:
        """A line in orange above the status (the twin shown has left the network, does not
        answer, none was found); ``""`` removes it. The last status stays under it."""
        if text != self._notice:
            self._notice = text
            self._render()

    def _render(self) -> None:
        notice = f"<div style='color:{ORANGE};font-weight:700;font-size:0.85em'>{html.escape(self._notice)}</div>" if self._notice else ""
        content = notice + (status_html(self._status, self._info) if self._status is not None else "") or "connecting..."
        if self.line.content != content:
            self.line.content = content

    def forget(self) -> None:
        """Another twin is shown: its events, faults and status start afresh."""
        self.events.clear()
        self._status = None
        self._alarm_notified.clear()
        self._fault = ""
        self._alarms = []
        self.reset_button.color = None
        self.clear_notifications()
        if self.event_list is not None:
            self.event_list.content = "<i>none yet</i>"
        self._render()

    def clear_notifications(self) -> None:
        """Remove every notification this panel put up (the fault's and the alarms')."""
        for handle in [*self.notifications, *(handle for handle, _ in self._alarm_toasts.values())]:
            _remove(handle)
        self.notifications = []
        self._alarm_toasts = {}

    def add_events(self, events: list[dict[str, Any]]) -> None:
        """New events from the twin: listed, and faults and alarms notified to every browser."""
        if not events:
            return
        fresh_alarms: list[str] = []
        for event in events:
            self.events.add(event, describe_event(event, self._info, self._specs))
            kind, data = event.get("kind"), event.get("data") or {}
            where = f"at t = {float(event.get('t', 0.0)):.3f} s (tick {event.get('tick', '?')})"
            if kind == "fault" and data.get("raised"):
                self._notify_fault("Fault: " + ", ".join(data["raised"]), f"{data.get('text') or data.get('fault', '')} {where}. Reset clears it.")
            elif kind == "alarm":  # raised since the last status: active until the status says otherwise
                raised = data.get("raised", ())
                fresh_alarms.extend(name for name in raised if name not in fresh_alarms)
                self._alarms.extend(name for name in raised if name not in self._alarms)
                self._alarms = [a for a in self._alarms if a not in data.get("cleared", ())]
            elif kind == "reset":
                self.clear_notifications()
        # Notified: an alarm raised in this batch and still on at its end, unless it was notified
        # less than ALARM_RENOTIFY_S ago (one that chatters is not notified again and again).
        now = time.monotonic()
        fresh = [a for a in fresh_alarms if a in self._alarms and now - self._alarm_notified.get(a, -math.inf) >= ALARM_RENOTIFY_S]
        self._alarm_notified.update(dict.fromkeys(fresh, now))
        self._refresh_alarm_toasts(show=bool(fresh))
        if self.event_list is not None:
            content = self.events.html()
            if self.event_list.content != content:
                self.event_list.content = content

    def _notify_fault(self, title: str, body: str) -> None:
        """The fault's notification: one per browser, its text replaced by a later fault's."""
        if self.notifications:
            for handle in self.notifications:
                handle.title, handle.body = title, body
            return
        for client in self.server.get_clients().values():
            try:
                self.notifications.append(client.add_notification(title, body, color="red", with_close_button=True, auto_close_seconds=None))
            except Exception:  # a browser that is just leaving
                continue

    def alarm_toast_text(self) -> tuple[str, str]:
        """(title, body) of the alarms' notification: the first ``ALARMS_NAMED`` active alarms
        with their text, the rest counted."""
        texts = {f["name"]: f["text"] for f in self._info.get("alarms", ())}
        named, rest = self._alarms[:ALARMS_NAMED], len(self._alarms) - ALARMS_NAMED
        title = "Alarm: " + ", ".join(named) + (f" and {rest} more" if rest > 0 else "")
        body = "; ".join(f"{a}: {texts.get(a, '')}".rstrip(": ") for a in named) + (" (all in the status line and Events)" if rest > 0 else "")
        return title, body

    def _refresh_alarm_toasts(self, show: bool = False) -> None:
        """Bring the alarms' notifications in line with the alarms active: gone when none is,
        their text updated in place, a new one (``show``) when an alarm has just been raised."""
        now = time.monotonic()
        self._alarm_toasts = {c: (h, at) for c, (h, at) in self._alarm_toasts.items() if now - at < ALARM_TOAST_S or _remove(h)}
        if not self._alarms:
            for handle, _ in self._alarm_toasts.values():
                _remove(handle)
            self._alarm_toasts = {}
            return
        title, body = self.alarm_toast_text()
        for handle, _ in self._alarm_toasts.values():
            if (handle.title, handle.body) != (title, body):
                handle.title, handle.body = title, body
        if not show:
            return
        for client_id, client in self.server.get_clients().items():
            if client_id in self._alarm_toasts:
                continue
            try:
                handle = client.add_notification(title, body, color="orange", with_close_button=True, auto_close_seconds=ALARM_TOAST_S)
            except Exception:  # a browser that is just leaving
                continue
            self._alarm_toasts[client_id] = (handle, now)


def _remove(handle: Any) -> bool:
    """Remove a notification (False: for use in a filter)."""
    try:
        handle.remove()
    except Exception:  # the browser it was on has gone, or it closed itself
        pass
    return False
