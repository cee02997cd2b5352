"""The dashboard's timeline: look back over the samples it holds, rewind the twin there, or run a
what-if branch from there and see it over the live plots.

- *Look back [s]* moves the time shown back from now (0) over the twin's history window (ten
  minutes by default): the scene and the plots show that moment and the window before it, held
  there while the twin runs on (the caption says how far back it is by now). Samples the dashboard no longer
  holds are rebuilt by the twin (``TwinLink.samples_between``, ``GET /api/twin/history/samples``).
- *Rewind here* puts the twin back at the time shown, paused (``TwinLink.command("rewind")``);
  the twin keeps what came after as a branch. The plots go on from the branch point.
- *Branch from here* runs the settings typed (``gains.k1=90, setpoint.z1=0.0172``) from the time
  shown for the duration given, beside the live run (``TwinLink.branch``). Once done, a branch can
  be overlaid on the plots (dashed, each channel in its colour, the legend naming what it
  changed), with its metrics beside the live run's over the same ticks; picking one looks back
  to its end when the live window has already left it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from typing import Any

from server.wire.records import read_csv_text
from twin import TwinError
from web.plots import Overlay

NONE = "none"
REACH_STEP_S = 10.0
"""The slider's reach grows in these steps (not every second: each change is sent to every browser)."""
MIN_REACH_S = 60.0
"""The slider reaches back at least this far (s), and over the twin's whole history window once it is longer."""
BRANCHES_EVERY = 5
"""Sync passes between two looks at the twin's branches (every second at the default 5 Hz)."""


def parse_settings(text: str) -> dict[str, Any]:
    """``gains.k1=90, setpoint.z1=0.0172, mode=indirect`` as dotted settings (numbers as floats,
    true/false as booleans, anything else as text for the twin to check).

    Raises:
        TwinError: a part is not ``name=value``.
    """
    out: dict[str, Any] = {}
    for part in (p.strip() for p in text.replace(";", ",").split(",")):
        if not part:
            continue
        name, sep, value = (x.strip() for x in part.partition("="))
        if not sep or not name or not value:
            raise TwinError("branch settings", f"{part!r} is not name=value (e.g. gains.k1=90)")
        lowered = value.lower()
        if lowered in ("true", "false"):
            out[name] = lowered == "true"
            continue
        try:
            out[name] = float(value)
        except ValueError:
            out[name] = value
    return out


def overlay_from_csv(text: str, label: str) -> Overlay:
    """A branch's CSV (``GET /api/twin/branches/{id}/data``) as an overlay of its channels."""
    _, t, data, names = read_csv_text(text)
    return Overlay(label, t, data, names)


def label_of(branch: dict[str, Any]) -> str:
    """What a branch changed, for the legend: ``gains.k1=90`` (or ``rewound``)."""
    settings = branch.get("branch", {}).get("settings") or {}
    if branch.get("kind") == "rewound":
        return "rewound timeline"
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in settings.items()) or "no change"


class Timeline:
    """The *Timeline* folder of the dashboard (see the module)."""

    def __init__(self, gui: Any, link: Any, message: Callable[[str], None]) -> None:
        self.link = link
        self._message = message
        self.overlay: Overlay | None = None
        self._overlay_id = NONE
        self._passes = 0
        self._branches: dict[str, dict[str, Any]] = {}
        self.shown_t_s: float | None = None  # the simulated time the view shows, held while the twin runs on (None: live)
        self._last_value = 0.0  # the thumb's value last set, by a user or by us: the same again is no move
        self._run: str | None = None  # the twin's run segment the view belongs to
        with gui.add_folder("Timeline"):
            self.look_back = gui.add_slider("Look back [s]", min=-MIN_REACH_S, max=0.0, step=0.1, initial_value=0.0,
                                            hint="0: live; moved back, the scene and plots show that moment (held there) while the twin runs on")
            self.where = gui.add_markdown("*live*")
            self.rewind_button = gui.add_button("Rewind here", hint="the twin back at the time shown, paused; what came after is kept as a branch")
            self.settings = gui.add_text("Branch settings", initial_value="", hint="dotted settings of the what-if, e.g. gains.k1=90")
            self.duration = gui.add_number("Branch duration [s]", initial_value=3.0, min=0.1, max=120.0, step=0.1)
            self.branch_button = gui.add_button("Branch from here", hint="run those settings from the time shown, beside the live twin")
            self.overlay_choice = gui.add_dropdown("Overlay branch", options=(NONE,), initial_value=NONE)
            self.compare = gui.add_markdown("")
        self.look_back.on_update(self._on_look_back)
        self.rewind_button.on_click(lambda _e: self._rewind())
        self.branch_button.on_click(lambda _e: self._branch())

    def _newest(self) -> float | None:
        block = self.link.samples(0.0)
        return float(block.t_s[-1]) if len(block) else None

    def _on_look_back(self, event: Any) -> None:
        """A user moved the slider (or typed in its box): the view goes to that time and stays
        there (0: live again). The dashboard's own updates of the thumb, and a browser's echo of
        one, are not users'."""
        value = float(self.look_back.value)
        if event.client_id is None or value == self._last_value:  # not a move (a browser re-sends the value when the range changes)
            return
        self._last_value = value
        newest = self._newest()
        self.shown_t_s = None if value >= 0.0 or newest is None else max(0.0, newest + value)

    def show(self, t_s: float | None) -> None:
        """Hold the view at simulated time ``t_s`` (None: live), the thumb put there."""
        self.shown_t_s = t_s
        newest = self._newest()
        value = 0.0 if t_s is None or newest is None else max(float(self.look_back.min), math.floor((t_s - newest) * 10.0) / 10.0)
        self._last_value = value
        self.look_back.value = value

    def follow(self, window: dict[str, Any] | None, run: str | None = None) -> None:
        """Each pass: the slider reaches back over the twin's history window (``GET
        /api/twin/history``; the twin keeps ten minutes by default). The thumb stays where it
        was put (the caption says how far back the time held is now): moving it from here would
        race a user's hand on it. A new run segment (a rewind from anywhere, a restart) brings the
        view back to live: the time held belonged to the timeline left."""
        if run is not None and run != self._run:
            if self._run is not None and self.shown_t_s is not None:
                self.show(None)
            self._run = run
        if window is not None:
            reach = max(MIN_REACH_S, REACH_STEP_S * math.floor((float(window["to_t_s"]) - float(window["from_t_s"])) / REACH_STEP_S))
            if float(self.look_back.min) != -reach:
                self.look_back.min = -reach

    def caption(self) -> None:
        newest = self._newest()
        if self.shown_t_s is None or newest is None:
            text = "*live*"
        else:
            text = f"showing t = **{self.shown_t_s:.3f} s** ({self.shown_t_s - newest:+.1f} s; the twin runs on)"
        if self.where.content != text:
            self.where.content = text

    def _look_at(self, overlay: Overlay) -> None:
        """Look back to the end of a branch the live window has already left (the twin ran on
        while it was computed and picked), so that its span is on the plots beside the live run's."""
        newest = self._newest()
        if newest is not None and len(overlay.t_s) and float(overlay.t_s[-1]) < newest:
            self.show(float(overlay.t_s[-1]))

    def _time_shown(self) -> float:
        if self.shown_t_s is not None:
            return self.shown_t_s
        newest = self._newest()
        if newest is None:
            raise TwinError("t_s", "no samples yet")
        return newest

    def _rewind(self) -> None:
        try:
            answer = self.link.command("rewind", {"t_s": max(0.0, self._time_shown())})
        except TwinError as error:
            self._message(_refused(error))
            return
        self.show(None)
        self._message(f"<div style='font-size:0.85em'>Rewound to t = {answer['t']:.3f} s (paused); the timeline after it is "
                      f"branch <code>{html.escape(answer['branch']['id'])}</code>.</div>")

    def _branch(self) -> None:
        try:
            body = {"from_t_s": max(0.0, self._time_shown()), "settings": parse_settings(str(self.settings.value)),
                    "duration_s": float(self.duration.value)}
            answer = self.link.branch(body)
        except TwinError as error:
            self._message(_refused(error))
            return
        self._message(f"<div style='font-size:0.85em'>Branch <code>{html.escape(answer['id'])}</code> runs from t = "
                      f"{body['from_t_s']:.3f} s; it can be overlaid once done.</div>")

    def sync(self, units: dict[str, str]) -> None:
        """Every ``BRANCHES_EVERY`` passes: the twin's finished branches in the dropdown; the one
        chosen loaded as the overlay, its metrics beside the live run's."""
        self._passes += 1
        if self._passes % BRANCHES_EVERY:
            return
        try:
            self._branches = {b["id"]: b for b in self.link.branches() if b["status"] == "done"}
        except Exception:  # an older twin without branches, or unreachable: nothing to overlay
            self._branches = {}
        options = (NONE, *(f"{k}: {label_of(b)}" for k, b in self._branches.items()))
        if tuple(self.overlay_choice.options) != options:
            self.overlay_choice.options = options
        chosen = str(self.overlay_choice.value).split(":", 1)[0]
        if chosen != self._overlay_id:
            self._overlay_id = chosen
            self.overlay = None
            if chosen in self._branches:
                try:
                    self.overlay = overlay_from_csv(self.link.branch_csv(chosen), label_of(self._branches[chosen]))
                except TwinError as error:
                    self._message(_refused(error))
                else:
                    self._look_at(self.overlay)
        text = comparison(self._branches.get(chosen), units)
        if self.compare.content != text:
            self.compare.content = text


def comparison(branch: dict[str, Any] | None, units: dict[str, str]) -> str:
    """The branch's metrics beside the live run's over the same ticks (RMS and peak error,
    overshoot and settling time per axis, peak current, ticks with a fault), as a Markdown table."""
    if branch is None:
        return ""
    mine, live = branch.get("metrics") or {}, branch.get("live") or {}
    rows = ["| | branch | live |", "|---|---|---|"]
    for name, stats in sorted((mine.get("errors") or {}).items()):
        other = (live.get("errors") or {}).get(name, {})
        unit = stats.get("unit", units.get(name, ""))
        rows.append(f"| {name} RMS [{unit}] | {stats['rms']:.4g} | {_num(other.get('rms'))} |")
        rows.append(f"| {name} peak [{unit}] | {stats['max_abs']:.4g} | {_num(other.get('max_abs'))} |")
    for axis, response in sorted((mine.get("response") or {}).items()):
        other = (live.get("response") or {}).get(axis, {})
        rows.append(f"| {axis} overshoot | {_num(response.get('overshoot'))} | {_num(other.get('overshoot'))} |")
        rows.append(f"| {axis} settling [s] | {_num(response.get('settling_s'))} | {_num(other.get('settling_s'))} |")
    rows.append(f"| peak current [A] | {_num(mine.get('peak_current_a'))} | {_num(live.get('peak_current_a'))} |")
    rows.append(f"| ticks with a fault | {_num(mine.get('fault_ticks'))} | {_num(live.get('fault_ticks'))} |")
    if mine.get("fault"):
        rows.append(f"| fault at the end | {html.escape(mine['fault'])} | |")
    span = branch.get("branch", {})
    head = f"**{html.escape(label_of(branch))}** from t = {span.get('from_t_s', 0.0):.3f} s"
    if not live:
        head += " (the live run has not covered these ticks, or no longer holds them)"
    return head + "\n\n" + "\n".join(rows)


def _num(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, int | float) else "-"


def _refused(error: TwinError) -> str:
    return (f"<div style='color:#c92a2a;font-size:0.85em'><b>Refused</b> <code>{html.escape(error.field)}</code>: "
            f"{html.escape(error.message)}. Nothing was changed.</div>")
