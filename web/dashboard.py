"""The browser dashboard: a viser 3D view of the rig, live plots, controls, status and alarms.

Its parts, one module each: ``web.scenes`` (each rig's 3D scene, a registry), ``web.plots``
(plot specs from the channel catalog and the dockable plot panel), ``web.controls`` (rig,
mode, run, setpoints, gains, disturbances in display units, fault injections), ``web.status`` (status line,
faults and alarms as notifications, the event list), ``web.link`` (how it reaches a twin) and
``web.guard`` (who may connect) and ``web.picker`` (the Twin picker of a remote dashboard:
the twins on the zenoh network, one of them shown). This module lays them out and runs one thread that drives
them: the status and controls follow the twin at ``sync_hz``,
the scene at ``pose_hz`` and the plots at ``plot_hz``, every update inside
``server.atomic()``.

GUI handles are shared by all browsers, so several browsers stay in step, and changes made
over REST show up at the next sync.

A remote dashboard with a picker (``maglev-twin dashboard --connect EP``) retargets its link
to the twin picked (``_retarget``): the scene, plots, controls and events are rebuilt as on a
rig switch and start empty, nothing of the previous twin is carried over. A twin that leaves the
network or stops answering is said so in the status line, its last data kept on screen.
"""

from __future__ import annotations

import contextlib
import html
import io
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.wire.records import csv_comment, csv_text
from server.wire.threads import name_os_thread
from twin import SampleBlock, TwinError
from twin.rigs import RIGS
from web.controls import WINDOWS_S, Controls
from web.guard import dashboard_url, serve_viser
from web.link import TwinLink, api_base
from web.picker import TwinPicker
from web.plots import PlotPanel
from web.scenes import scene_for
from web.status import StatusPanel
from web.timeline import Timeline

log = logging.getLogger(__name__)
MAIN_PANEL_WIDTH_PX = 330.0
PLOT_PANEL_WIDTH_PX = 540.0


class Dashboard:
    """A viser server showing one twin at a time (with ``picker``, any twin of the network).

    Args:
        link: how to reach the twin: a ``TwinLink`` (``server.live.link.LocalLink`` in ``serve``,
            ``RemoteLink`` for a twin elsewhere), handed over by the composition root.
        host: bind address of the viser server.
        port: its port (0: any free one; see ``port``).
        pose_hz: scene update rate, Hz.
        plot_hz: plot update rate, Hz.
        sync_hz: status line and control sync rate, Hz.
        allowed_origins: browser origins besides the dashboard's own that may connect.
        token: when set, a browser must present it (``?token=...`` in the URL) to connect.
        picker: a Twin picker at the top of the panel, discovering on the link's zenoh session
            (a ``RemoteLink``; it may follow no twin yet: the first one seen is then shown).
        want: with ``picker``, the twin to show first (None: the first answering one by id).
        light_scene: light the 3D scene plainly (viser's lights without shadows, a hemisphere
            light instead of the environment map). Where the browser renders WebGL in software
            (no GPU: a VM, a remote desktop, headless CI) a frame of the default lighting costs
            120-500 ms of CPU at 1440x900 (balls to lamstf; three shadow cascades and the
            environment map), the plain one 40-95 ms: the page stays responsive.
    """

    def __init__(
        self, link: TwinLink, *, host: str = "127.0.0.1", port: int = 8080, pose_hz: float = 30.0, plot_hz: float = 10.0, sync_hz: float = 5.0,
        allowed_origins: Sequence[str] = (), token: str | None = None, picker: bool = False, want: str | None = None,
        light_scene: bool = False,
    ) -> None:
        self.link = link
        self.token = token
        self.server = serve_viser(host, port, allowed_origins=allowed_origins, token=token)
        self.pose_hz, self.plot_hz, self.sync_hz = pose_hz, plot_hz, sync_hz
        self.light_scene = light_scene
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._rig = ""
        self._mode = ""
        self._info: dict[str, Any] = {}
        self._params: dict[str, float] = {}
        self._scene: Any = None
        self._handles: dict[str, Any] = {}
        self._events_seen = 0
        self._past: SampleBlock | None = None  # the past span the timeline shows, and its (time, span)
        self._past_key: tuple[float, float] | None = None
        self._history_at, self._history_window = 0.0, None
        self._blank = False  # plots to clear until the twin now shown has sent samples
        self._problem = ""  # why no twin could be shown (the first one seen did not answer)
        self._unreachable = ""  # why the twin shown does not answer (its REST API), if it does not
        self._retry_at: dict[str, float] = {}  # twin id -> when a failed retarget may be tried again
        self.picker: TwinPicker | None = None
        self.updates = 0
        if picker:
            self.picker = TwinPicker(self.server.gui, self.link.session, want=want)  # type: ignore[attr-defined]
        self._build_static()
        self._sync(force=True)
        self._thread = threading.Thread(target=self._loop, name="maglev-dashboard", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The address to open, with ``?token=`` when the dashboard needs one (``web.guard``)."""
        return dashboard_url(self.server.get_host(), self.port, self.token)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        if self.picker is not None:
            self.picker.close()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
        self.link.close()

    # --------------------------------------------------------------------------------- layout
    def _build_static(self) -> None:
        gui = self.server.gui
        main = gui.main_panel
        main.dock_left()
        main.set_width(MAIN_PANEL_WIDTH_PX)
        self.status = StatusPanel(self.server, lambda kind, payload: self.controls.send(kind, payload))
        rig = self.link.status()["rig"] if self._targeted() else next(iter(RIGS))
        self.controls = Controls(gui, self.link.command, tuple(RIGS), rig)
        with gui.add_folder("View"):
            self._window = gui.add_dropdown("Plot window [s]", options=WINDOWS_S, initial_value="5")
            self._window.on_update(lambda _e: self.plots.set_window(float(self._window.value)))
            self._magnification = gui.add_dropdown("Displacement x", options=("1",), initial_value="1",
                                                   hint="displacements (and rotations) from the setpoint, magnified in the 3D view")
            self._cameras = gui.add_button_group("Camera", options=("-",))
            self._cameras.on_click(lambda event: self._camera_preset(event.client, event.target.value))
            self._caption = gui.add_markdown("")
            self._download = gui.add_button("Download plotted window (CSV)", hint="every channel of the samples the plots show, SI units in the header")
            self._download.on_click(lambda event: self._download_csv(event.client))
        self.timeline = Timeline(gui, self.link, self._say)
        self.status.build_events()
        self.plots = PlotPanel(gui, width_px=PLOT_PANEL_WIDTH_PX)

    def _build_rig(self, info: dict[str, Any]) -> None:
        """Scene, controls and plots for a rig (once per rig: a mode switch only shows/hides)."""
        self._info = info
        self.status.set_info(info)
        self.controls.build(info)
        self.plots.build(info["channels"], float(self._window.value), rig=info["name"])
        self.server.scene.reset()
        if self.light_scene:
            self.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
            self.server.scene.configure_environment_map(None)
            self.server.scene.add_light_hemisphere("/plain_light", sky_color=(255, 255, 255), ground_color=(150, 150, 150), intensity=1.5)
        self._scene = scene_for(info["name"])
        self._handles = self._scene.build(self.server.scene) if self._scene is not None else {}
        cameras = self._scene.cameras() if self._scene is not None else {}
        self._cameras.options = tuple(cameras) or ("-",)
        magnifications = getattr(self._scene, "magnifications", (1.0,))
        self._magnification.options = tuple(f"{m:g}" for m in magnifications)
        self._magnification.value = f"{magnifications[0]:g}"
        if cameras:
            position, look_at = next(iter(cameras.values()))
            self.server.initial_camera.position = position
            self.server.initial_camera.look_at = look_at
            for client in self.server.get_clients().values():
                client.camera.position, client.camera.look_at = position, look_at
        self._caption.content = "" if self._scene is not None else f"*No 3D scene for rig `{info['name']}`: plots and controls only.*"
        self._rig, self._mode = info["name"], ""
        self._past, self._past_key = None, None  # a past span held was the previous rig's
        self.timeline.show(None)

    def _show_mode(self, mode: str) -> None:
        spec = next((m for m in self._info["modes"] if m["name"] == mode), None)
        if spec is None:
            return
        self.controls.show_mode(mode)
        self.plots.show_mode(spec.get("absent", ()))
        self._mode = mode

    def _say(self, content: str) -> None:
        """A message under the controls (a refusal, a rewind done, a branch started)."""
        self.controls.message.content = content

    def _camera_preset(self, client: Any, name: str) -> None:
        cameras = self._scene.cameras() if self._scene is not None else {}
        if client is not None and name in cameras:
            client.camera.position, client.camera.look_at = cameras[name]

    def _download_csv(self, client: Any) -> None:
        if client is None:
            return
        t, data, channels = self._shown(float(self._window.value))  # the window the plots show, looked back or not
        if not len(t):
            self.controls.refuse("download", "no samples yet")
            return
        block = SampleBlock(0, t, data, channels)
        units = {c["name"]: c["unit"] for c in self._info.get("channels", ())}
        name = f"{self._rig}-t{block.t_s[0]:.3f}-{block.t_s[-1]:.3f}s.csv"
        comment = csv_comment(self._rig, str(self._info.get("version", "")))
        client.send_file_download(name, csv_text(block, units, comment).encode(), save_immediately=True)

    # -------------------------------------------------------------------------------- network
    def _targeted(self) -> bool:
        return bool(getattr(self.link, "targeted", True))

    def _network(self) -> None:
        """The picker's part of a pass: carry out a pick (or show the first twin seen when none
        is shown), bring the dropdown in line, and say in the status line what is wrong."""
        picker = self.picker
        if picker is None:
            return
        fresh = picker.refresh()
        entry = picker.take_pick()
        if entry is None and not self._targeted():
            entry = picker.first_choice()
        elif entry is None and self._unreachable:  # the twin shown restarted elsewhere (another API port)
            again = picker.twins.get(self.link.twin_id)  # type: ignore[attr-defined]
            if again is not None and again.get("answered") and again.get("api_url") and api_base(again["api_url"]) != self.link.api:  # type: ignore[attr-defined]
                entry = again
        if entry is not None and time.monotonic() >= self._retry_at.get(entry["twin_id"], 0.0):
            self._retarget(entry)
        if fresh or entry is not None:
            with self.server.atomic():
                picker.sync(self.link.twin_id if self._targeted() else None)  # type: ignore[attr-defined]
        self.status.set_notice(self._notice())

    def _retarget(self, entry: dict[str, Any]) -> None:
        """Show the twin of ``entry`` (an announcement) from now on; on failure say why and
        keep the twin shown."""
        with self._lock:
            try:
                self.link.target(entry["api_url"], token_required=entry.get("token_required"))  # type: ignore[attr-defined]
            except Exception as error:  # shown where a refused command is, or in the status line while none is shown
                self._retry_at[entry["twin_id"]] = time.monotonic() + 2.0
                problem = f"twin {entry['twin_id']!r} cannot be shown: its API {entry['api_url']} does not answer ({_reason(error)})"
                if self._targeted():
                    self.controls.message.content = f"<div style='color:#c92a2a;font-size:0.85em'><b>Error</b>: {html.escape(problem)}</div>"
                else:
                    self._problem = problem
                log.warning("%s", problem)
                return
            self._problem = self._unreachable = ""
            self._events_seen, self._blank = 0, True
            with self.server.atomic():
                self.status.forget()
                self.controls.forget()
            self._sync(force=True)

    def _notice(self) -> str:
        """The status line's warning: no twin, the twin shown gone or not answering, a token missing."""
        picker = self.picker
        if not self._targeted():
            if self._problem:
                return self._problem
            if picker is not None and picker.want is not None:
                return f"twin {picker.want!r} not found on the network (the Twin picker lists the twins seen)"
            return "no twin found on the network: the Twin picker lists one as soon as it appears"
        twin = getattr(self.link, "twin_id", None)
        lost = picker.lost(twin) if picker is not None else None
        if lost is not None:
            return f"twin {twin!r} has left the network (last seen {time.strftime('%H:%M:%S', time.localtime(lost))}): its last data shown"
        if self._unreachable:
            return self._unreachable
        entry = picker.twins.get(twin) if picker is not None else None
        if entry is not None and entry.get("token_required") and not getattr(self.link, "token", None):
            return f"twin {twin!r} requires a token: start the dashboard with --token to control it"
        return ""

    # ----------------------------------------------------------------------------------- loop
    def _sync(self, force: bool = False) -> None:
        """Status line, events, and controls brought back in line with the twin's settings."""
        if not self._targeted():
            return
        if self.picker is not None and self.picker.lost(self.link.twin_id) is not None:  # type: ignore[attr-defined]
            return  # gone from the network: no REST request to wait for (the status line says so)
        with self._lock:
            try:
                status = self.link.status()
            except OSError as error:  # the remote twin has stopped, or its host is gone: keep its last data
                unreachable = f"twin {getattr(self.link, 'twin_id', '')!r} does not answer ({_reason(error)}): its last data shown"
                if unreachable != self._unreachable:
                    log.warning("%s", unreachable)
                self._unreachable = unreachable
                self.status.set_notice(self._notice())
                return
            if self._unreachable:
                self._unreachable = ""
                self.status.set_notice(self._notice())
            if force or status["rig"] != self._rig:
                info = self.link.rig_info()
                if info["name"] != status["rig"]:
                    return  # the twin is switching rigs: the next sync builds
                with self.server.atomic():
                    self._build_rig(info)
            latest = self.link.latest()
            settings = latest.get("settings", {})
            mode = settings.get("mode") or status["mode"]
            with self.server.atomic():
                if mode != self._mode:
                    self._show_mode(mode)
                # the params fields show what a reset will make active (the pending values), the scene what is active now
                self.controls.sync({**settings, **latest.get("pending_params", {})}, mode, float(status["speed"]),
                                   max_speed=status.get("max_speed"), tick=status.get("tick"))
                self._params = {k.split(".", 1)[1]: v for k, v in settings.items() if k.startswith("params.")}
                self._events_seen, events = self.link.events_since(self._events_seen)
                self.status.add_events(events)
                self.status.update(status)
                self.timeline.sync(self._info.get("units") or {c["name"]: c["unit"] for c in self._info.get("channels", ())})
                self.timeline.follow(self._history(), status.get("run"))

    def _shown(self, seconds: float) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """The last ``seconds`` of samples up to the time the timeline shows: now, or the past
        time it holds (one span fetched per time and window, for the scene and the plots both)."""
        shown = self.timeline.shown_t_s
        if shown is None:
            block = self.link.samples(seconds)
            return block.t_s, block.data, block.channels
        span = max(seconds, float(self._window.value))
        if self._past_key != (shown, span):
            rate = float(self._info.get("tick_rate_hz", 1000.0))
            try:
                # ``span`` s of ticks up to the one shown (the 60 s window too), away from the half-tick where rounding would flip
                self._past = self.link.samples_between(max(0.0, shown - span + 0.75 / rate), shown + 0.75 / rate)
            except TwinError as error:  # gone from the window meanwhile (a rig switch, the window moved on): live again
                self.timeline.show(None)
                self._say(f"<div style='color:#c92a2a;font-size:0.85em'><b>Timeline</b>: {html.escape(error.message)}</div>")
                block = self.link.samples(seconds)
                return block.t_s, block.data, block.channels
            self._past_key = (shown, span)
        past = self._past
        first = int(np.searchsorted(past.t_s, past.t_s[-1] - seconds, side="left")) if len(past) else 0
        return past.t_s[first:], past.data[first:], past.channels

    def _history(self) -> dict[str, Any] | None:
        """The twin's history window (``GET /api/twin/history``), once a second; None if it has none."""
        now = time.monotonic()
        if now >= self._history_at:
            self._history_at = now + 1.0
            try:
                self._history_window = self.link.history()
            except Exception:  # a twin without a history (an older one, a replay): the slider keeps its reach
                self._history_window = None
        return self._history_window

    def _update_scene(self) -> None:
        t, data, channels = self._shown(0.0)
        if not len(t) or self._scene is None:
            return
        sample = dict(zip(channels, data[-1].tolist()))
        magnification = float(self._magnification.value)
        with self.server.atomic():
            self._scene.apply(self._handles, sample, self._params, magnification)
            caption = self._scene.caption(sample, magnification) if hasattr(self._scene, "caption") else ""
            if self._caption.content != caption:
                self._caption.content = caption

    def _update_plots(self, readouts: bool) -> None:
        window = float(self._window.value)
        t, data, channels = self._shown(window)
        if self._blank:  # another twin shown: its plots start empty, not with the last twin's samples
            if len(t) >= 2:
                self._blank = False
            else:
                names = [c["name"] for c in self._info.get("channels", ())]
                with self.server.atomic():
                    self.plots.update(np.array([-window, 0.0]), np.full((2, len(names)), np.nan), names, readouts=True)
                return
        with self.server.atomic():
            self.plots.update(t, data, channels, readouts=readouts, overlay=self.timeline.overlay)
            self.timeline.caption()

    def _loop(self) -> None:
        name_os_thread()
        next_pose = next_plot = next_sync = time.perf_counter()
        plot_passes = 0
        while not self._stop.is_set():
            now = time.perf_counter()
            try:
                if now >= next_sync:
                    next_sync = now + 1.0 / self.sync_hz
                    self._network()
                    self._sync()
                if not self.server.get_clients():  # nobody watching: nothing to draw
                    self._stop.wait(0.05)
                    continue
                with self._lock:
                    if now >= next_pose:
                        next_pose = now + 1.0 / self.pose_hz
                        self._update_scene()
                    if now >= next_plot:
                        next_plot = now + 1.0 / self.plot_hz
                        plot_passes += 1
                        self._update_plots(readouts=plot_passes % 2 == 0)  # readouts at half the plot rate
                self.updates += 1
            except Exception:  # a transient error (remote twin restarting) must not kill the view
                log.exception("dashboard update failed")
                time.sleep(0.5)
            self._stop.wait(max(0.0, min(next_pose, next_plot, next_sync, now + 0.05) - time.perf_counter()))


def _reason(error: BaseException) -> str:
    """``connection refused``: why a request to a twin failed, short."""
    reason = getattr(error, "reason", None) or error
    return str(getattr(reason, "strerror", None) or reason).lower() or type(error).__name__
