"""The browser dashboard: a viser 3D view of the rig, live uPlot plots and the controls.

Plots and controls are generated from the rig's channel and settings catalog; a rig brings
only its scene (``web.scenes``). Every control goes through the twin's command path (a
``TwinLink``) and its validation: a refused value shows its error in the panel and the control
returns to the twin's value. GUI handles are shared by all browsers, so several browsers stay
in step, and changes made over REST show up at the next sync (5 Hz). Poses update at ~30 Hz,
plots at ~15 Hz, each inside ``server.atomic()``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import viser
from viser import uplot

from server.threads import name_os_thread
from twin import TwinError
from twin.rigs import RIGS
from web.guard import serve_viser
from web.link import LocalLink, TwinLink
from web.plots import PALETTE, PlotSpec, decimate, display_scale, plot_specs
from web.scenes import SCENES

log = logging.getLogger(__name__)
WINDOWS_S = ("2", "5", "10", "30", "60")
MAX_PLOT_POINTS = 800  # the panel's plots are ~300 px wide: min/max pairs over 400 buckets
EDIT_GRACE_S = 2.0
"""A control the user edited this recently is not overwritten by the sync."""


class Dashboard:
    """A viser server showing one twin.

    Args:
        twin: a ``Runtime`` (in-process) or any ``TwinLink`` (e.g. ``RemoteLink``).
        host: bind address of the viser server.
        port: its port (0: any free one; see ``port``).
        pose_hz: scene update rate, Hz.
        plot_hz: plot update rate, Hz.
        sync_hz: status line and control sync rate, Hz.
        allowed_origins: browser origins besides the dashboard's own that may connect.
        token: when set, a browser must present it (``?token=...`` in the URL) to connect.
    """

    def __init__(
        self, twin: Any, *, host: str = "127.0.0.1", port: int = 8080, pose_hz: float = 30.0, plot_hz: float = 15.0, sync_hz: float = 5.0,
        allowed_origins: Sequence[str] = (), token: str | None = None,
    ) -> None:
        self.link: TwinLink = twin if hasattr(twin, "command") else LocalLink(twin)
        self.token = token
        self.server = serve_viser(host, port, allowed_origins=allowed_origins, token=token)
        self.pose_hz, self.plot_hz, self.sync_hz = pose_hz, plot_hz, sync_hz
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._rig = ""
        self._mode = ""
        self._settings: dict[str, Any] = {}
        self._params: dict[str, float] = {}
        self._scene: Any = None
        self._handles: dict[str, Any] = {}
        self._controls: dict[str, Any] = {}  # dotted setting -> GUI handle
        self._rig_gui: list[Any] = []  # handles removed on a rig or mode change
        self._plots: list[tuple[PlotSpec, Any]] = []
        self._plot_units: dict[int, str] = {}
        self._touched: dict[int, float] = {}  # id(handle) -> when a user last edited it
        self.updates = 0
        self._build_static()
        self._sync(force=True)
        self._thread = threading.Thread(target=self._loop, name="maglev-dashboard", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
        self.link.close()

    # ------------------------------------------------------------------------------ commands
    def _send(self, kind: str, payload: Any = None) -> bool:
        try:
            self.link.command(kind, payload)
            self._error.content = ""
            return True
        except TwinError as error:
            # The control returns to the twin's value at the first sync after the user stops
            # editing it (see _on_user), so that a refused keystroke does not fight the typing.
            self._error.content = f"**Refused** `{error.field}`: {error.message}"
            return False
        except Exception as error:  # e.g. the remote twin is unreachable
            self._error.content = f"**Error**: {error}"
            return False

    def _on_user(self, handle: Any, action: Any) -> None:
        """Register ``action(value)`` for changes made by a user (not by our own sync)."""

        def callback(event: viser.GuiEvent) -> None:
            if event.client_id is None:  # our own sync setting the value
                return
            self._touched[id(handle)] = time.monotonic()
            action(event.target.value)

        handle.on_update(callback)

    # --------------------------------------------------------------------------------- layout
    def _build_static(self) -> None:
        gui = self.server.gui
        self._status = gui.add_markdown("connecting...")
        self._error = gui.add_markdown("")
        with gui.add_folder("Twin"):
            self._rig_select = gui.add_dropdown("Rig", options=tuple(RIGS), initial_value=self.link.status()["rig"])
            self._on_user(self._rig_select, lambda v: self._send("rig", v))
            self._mode_select = gui.add_dropdown("Mode", options=("-",), initial_value="-")
            self._on_user(self._mode_select, lambda v: self._send("mode", v))
            self._run_buttons = gui.add_button_group("Run", options=("Pause", "Resume", "Step", "Reset"))
            self._run_buttons.on_click(lambda event: self._run_action(event.target.value))
            self._speed = gui.add_number("Speed [x]", initial_value=1.0, min=0.1, max=100.0, step=0.1)
            self._on_user(self._speed, lambda v: self._send("run", {"speed": float(v)}))
        self._setpoint_folder = gui.add_folder("Setpoints")
        self._gain_folder = gui.add_folder("Gains")
        with gui.add_folder("Disturbance", expand_by_default=False):
            self._disturb_input = gui.add_dropdown("Input", options=("-",))
            self._disturb_value = gui.add_number("Value", initial_value=0.0, step=1e-4)
            self._disturb_duration = gui.add_number("Duration [s]", initial_value=0.02, min=0.001, max=1.0, step=0.001)
            self._disturb_button = gui.add_button("Apply disturbance")
            self._disturb_button.on_click(
                lambda _e: self._send("disturbance", {self._disturb_input.value: float(self._disturb_value.value), "duration_s": float(self._disturb_duration.value)})
            )
        with gui.add_folder("View"):
            self._window = gui.add_dropdown("Plot window [s]", options=WINDOWS_S, initial_value="5")
            self._magnification = gui.add_number("Displacement x", initial_value=1.0, min=1.0, max=1e6, step=1.0)
        self._plot_folder = gui.add_folder("Plots")

    def _run_action(self, action: str) -> None:
        if action == "Pause":
            self._send("run", {"running": False})
        elif action == "Resume":
            self._send("run", {"running": True})
        elif action == "Step":
            self._send("step", 1)
        elif action == "Reset":
            self._send("reset")

    def _build_rig(self, info: dict[str, Any], settings: dict[str, Any]) -> None:
        """(Re)build scene, mode controls and plots for the current rig and mode."""
        for handle in self._rig_gui:
            handle.remove()
        self._rig_gui, self._controls, self._plots, self._plot_units = [], {}, [], {}
        if info["name"] != self._rig:
            self.server.scene.reset()
            self._scene = SCENES[info["name"]]()
            self._handles = self._scene.build(self.server.scene)
            position, look_at = self._scene.camera()
            self.server.initial_camera.position = position
            self.server.initial_camera.look_at = look_at
            for client in self.server.get_clients().values():
                client.camera.position, client.camera.look_at = position, look_at
            self._rig_select.value = info["name"]
        mode = next(m for m in info["modes"] if m["name"] == settings["mode"])
        self._mode_select.options = tuple(m["name"] for m in info["modes"])
        self._mode_select.value = mode["name"]
        gui = self.server.gui
        with self._setpoint_folder:
            for axis in mode["setpoints"]:
                self._add_number(f"setpoint.{axis['name']}", axis, settings, "setpoint")
        with self._gain_folder:
            for gain in mode["gains"]:
                self._add_number(f"gains.{gain['name']}", gain, settings, "gains", slider=True)
        inputs = tuple(d["name"] for d in info["disturbances"]) or ("-",)
        self._disturb_input.options = inputs
        present = [c["name"] for c in info["channels"] if c["name"] not in mode.get("absent", ())]
        with self._plot_folder:
            for k, spec in enumerate(plot_specs(info["channels"], present or None)):
                series = [uplot.Series(label="t [s]")] + [
                    uplot.Series(label=name, stroke=PALETTE[i % len(PALETTE)], width=1.5, **({"dash": [6, 4]} if name in spec.dashed else {}))
                    for i, name in enumerate(spec.channels)
                ]
                empty = tuple(np.zeros(1) for _ in range(len(spec.channels) + 1))
                handle = gui.add_uplot(
                    data=empty, series=tuple(series), title=f"{spec.title} [{spec.unit}]",
                    scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                    axes=(uplot.Axis(label="simulated time [s]"), uplot.Axis()), legend=uplot.Legend(show=True), aspect=2.0,
                )
                self._plots.append((spec, handle))
                self._rig_gui.append(handle)
                self._plot_units[k] = spec.unit
        self._rig, self._mode = info["name"], mode["name"]

    def _add_number(self, dotted: str, spec: dict[str, Any], settings: dict[str, Any], kind: str, slider: bool = False) -> None:
        gui = self.server.gui
        label = f"{spec['name']} [{spec['unit']}]"
        step = (spec["max"] - spec["min"]) / 1000.0
        value = float(settings.get(dotted, spec["default"]))
        derived = bool(spec.get("derived"))  # computed by the rig from other settings: shown, not set
        if slider and not derived:
            handle = gui.add_slider(label, min=spec["min"], max=spec["max"], step=step, initial_value=value, hint=spec["description"])
        else:
            handle = gui.add_number(label, initial_value=value, min=spec["min"], max=spec["max"], step=step / 10, hint=spec["description"], disabled=derived)
        name = spec["name"]

        def send(value: float) -> None:
            # Number boxes report every keystroke (0, 0.0, 0.01, ...): values outside the range
            # are not sent until the user has finished typing a valid one.
            if not spec["min"] <= float(value) <= spec["max"]:
                self._error.content = f"**Not sent** `{dotted}`: {value:g} {spec['unit']} is outside [{spec['min']:g}, {spec['max']:g}] {spec['unit']}"
                return
            self._send(kind, {name: float(value)})

        self._on_user(handle, send)
        self._controls[dotted] = handle
        self._rig_gui.append(handle)

    # ----------------------------------------------------------------------------------- loop
    def _sync(self, force: bool = False) -> None:
        """Status line, and controls brought back in line with the twin's settings."""
        with self._lock:
            status = self.link.status()
            latest = self.link.latest()
            settings = latest.get("settings", {})
            if force or status["rig"] != self._rig or settings.get("mode") != self._mode:
                info = self.link.rig_info()
                if info["name"] == status["rig"] and settings:
                    self._build_rig(info, settings)
            editing = time.monotonic() - EDIT_GRACE_S
            for dotted, handle in self._controls.items():
                if self._touched.get(id(handle), 0.0) > editing:
                    continue
                if dotted in settings and abs(float(handle.value) - float(settings[dotted])) > 1e-12:
                    handle.value = settings[dotted]
            if self._touched.get(id(self._speed), 0.0) < editing and abs(float(self._speed.value) - status["speed"]) > 1e-9:
                self._speed.value = status["speed"]
            self._settings = settings
            self._params = {k.split(".", 1)[1]: v for k, v in settings.items() if k.startswith("params.")}
            state = "running" if status["running"] else "paused"
            fault = status.get("fault") or "none"
            alarms = ", ".join(status.get("alarms") or []) or "none"
            self._status.content = (
                f"**{status['rig']}** / {status['mode']} - {state} at {status['speed']:g}x  \n"
                f"sim time {status['sim_time_s']:.3f} s - real-time factor {status['realtime_factor']:.3f}  \n"
                f"fault: {fault} - alarms: {alarms}"
            )

    def _update_scene(self) -> None:
        t, data, channels = self.link.recent(0.0)
        if not len(t) or self._scene is None:
            return
        sample = dict(zip(channels, data[-1].tolist()))
        with self.server.atomic():
            self._scene.apply(self._handles, sample, self._params, float(self._magnification.value))

    def _update_plots(self) -> None:
        t, data, channels = self.link.recent(float(self._window.value))
        if len(t) < 2:
            return
        t, data = decimate(t, data, MAX_PLOT_POINTS)
        index = {name: i for i, name in enumerate(channels)}
        with self.server.atomic():
            for k, (spec, handle) in enumerate(self._plots):
                if not all(name in index for name in spec.channels):
                    continue
                columns = data[:, [index[name] for name in spec.channels]]
                scale, unit = display_scale(spec.unit, columns)
                if unit != self._plot_units.get(k):
                    handle.title = f"{spec.title} [{unit}]"
                    self._plot_units[k] = unit
                handle.data = (t, *[columns[:, i] * scale for i in range(columns.shape[1])])  # float64 already

    def _loop(self) -> None:
        name_os_thread()
        next_pose = next_plot = next_sync = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            try:
                if now >= next_sync:
                    next_sync = now + 1.0 / self.sync_hz
                    self._sync()
                if not self.server.get_clients():  # nobody watching: nothing to draw
                    self._stop.wait(0.1)
                    continue
                with self._lock:
                    if now >= next_pose:
                        next_pose = now + 1.0 / self.pose_hz
                        self._update_scene()
                    if now >= next_plot:
                        next_plot = now + 1.0 / self.plot_hz
                        self._update_plots()
                self.updates += 1
            except Exception:  # a transient error (remote twin restarting) must not kill the view
                log.exception("dashboard update failed")
                time.sleep(0.5)
            self._stop.wait(max(0.0, min(next_pose, next_plot, next_sync) - time.perf_counter()))
