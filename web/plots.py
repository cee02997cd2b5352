"""Live plots: which channels go in which plot, in which tab, in which display unit; min/max
downsampling; and the viser panel that draws them.

Everything is generated from a rig's channel catalog (``RigInfo.as_dict()["channels"]``), so a
new rig needs no plot code. Rules, for a lab's eyes:

- one plot per quantity and display unit; a quantity read as an absolute value (a position, a
  gap, a sensor reading) gets one plot per axis, so that µm motion of a body 17 mm away is not
  flattened by another body 36 mm away; deviations (errors) and actuator currents share one plot;
- a position plot carries its setpoint, drawn last (on top), dashed and in black;
- units are the catalog's display units, fixed per plot (they never flip between mA and A);
- the x axis is simulated time relative to the newest sample, a fixed [-window, 0] s, so the
  view never depends on the browser keeping up with a moving range.

Plot components are created once per rig and never removed on a mode switch: a plot whose
channels are all absent in the mode is hidden. Creating and removing components while a page
replays the GUI state was the race behind plots that stayed empty on a busy machine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

PALETTE = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
SETPOINT_COLOR = "#111111"
ABSOLUTE = ("position", "gap", "measured")
"""Quantities read as absolute values: one plot per axis."""
TABS = (("position", "Positions"), ("error", "Errors"), ("current", "Currents"), ("gap", "Gaps"))
"""Channel group -> tab, in tab order; other groups get a tab of their own after these."""
GROUPS_PLOTTED = ("position", "error", "current", "gap", "force", "torque", "angle", "attitude")
MAX_PLOT_POINTS = 1000
"""Points per series sent to the browser: min/max pairs over 500 buckets (a plot is ~500 px wide)."""
PLOT_HEIGHT_PX = 230


@dataclass(frozen=True)
class PlotSpec:
    """One live plot.

    Attributes:
        key: stable identifier (``"position/z1"``, ``"current"``).
        tab: the tab it is drawn in (``"Positions"``).
        title: plot title without the unit.
        unit: SI unit of every series in it.
        display_unit: the unit it is drawn in (``"mm"``).
        scale: display value per SI value (1000 for mm).
        channels: channel names, in legend order (setpoints last).
        dashed: channels drawn dashed (setpoints).
    """

    key: str
    tab: str
    title: str
    unit: str
    display_unit: str
    scale: float
    channels: tuple[str, ...]
    dashed: tuple[str, ...] = ()


def _group(name: str) -> str:
    return name.split("/", 1)[0]


def _axis(name: str) -> str:
    return name.split("/", 1)[1] if "/" in name else name


def plot_specs(channels: Sequence[dict[str, Any]]) -> list[PlotSpec]:
    """The plots for a channel catalog, in tab order (see the module docstring for the rules)."""
    by_name = {c["name"]: c for c in channels}
    tab_of = dict(TABS)
    specs: list[PlotSpec] = []

    def spec(key: str, title: str, names: tuple[str, ...], dashed: tuple[str, ...] = ()) -> PlotSpec:
        first = by_name[names[0]]
        group = _group(names[0])
        return PlotSpec(
            key, tab_of.get(group, group.capitalize() + "s"), title, first["unit"],
            first.get("display_unit", first["unit"]), float(first.get("display_scale", 1.0)), names, dashed,
        )

    groups: dict[tuple[str, str], list[str]] = {}
    for c in channels:
        group = _group(c["name"])
        if group in GROUPS_PLOTTED and "/" in c["name"]:
            groups.setdefault((group, c.get("display_unit", c["unit"])), []).append(c["name"])
    order = {group: k for k, (group, _) in enumerate(TABS)}
    for (group, _unit), names in sorted(groups.items(), key=lambda item: order.get(item[0][0], len(order))):
        if group in ABSOLUTE:
            for name in names:
                setpoint = f"setpoint/{_axis(name)}"
                extra = (setpoint,) if group == "position" and setpoint in by_name else ()
                title = f"{_axis(name)} position and setpoint" if extra else f"{group} {_axis(name)}"
                specs.append(spec(name, title, (name, *extra), extra))
        else:
            specs.append(spec(f"{group}/{_unit}", f"{group}s", tuple(names)))
    return specs


def shown(spec: PlotSpec, absent: Sequence[str]) -> tuple[str, ...]:
    """The channels of ``spec`` that have values in a mode whose ``absent`` channels are NaN."""
    return tuple(name for name in spec.channels if name not in absent)


def decimate(t: np.ndarray, data: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation to at most ``max_points`` rows: each bucket keeps its minimum and its
    maximum per column, so that peaks survive and a 60 s window costs what a 1 s one does."""
    n = len(t)
    if n <= max_points:
        return t, data
    buckets = max(1, max_points // 2)
    size = int(np.ceil(n / buckets))
    usable = (n // size) * size
    tb = t[n - usable:].reshape(-1, size)
    db = data[n - usable:].reshape(-1, size, data.shape[1])
    lo = np.fmin.reduce(db, axis=1)  # fmin/fmax skip NaN; a bucket of NaN stays NaN
    hi = np.fmax.reduce(db, axis=1)
    t_out = np.column_stack([tb[:, 0], tb[:, -1]]).reshape(-1)
    d_out = np.stack([lo, hi], axis=1).reshape(-1, data.shape[1])
    return t_out, d_out


def format_value(value: float, unit: str, digits: int = 5) -> str:
    """``17.610 mm``: a value in its display unit with ``digits`` significant digits (fixed
    decimals for its magnitude, so a readout does not jitter in width)."""
    if not np.isfinite(value):
        return "-"
    magnitude = abs(value)
    decimals = max(0, digits - 1 - int(np.floor(np.log10(magnitude)))) if magnitude > 0 else digits - 1
    return f"{value:.{decimals}f} {unit}".rstrip()


def latest_values(spec: PlotSpec, row: np.ndarray, index: Mapping[str, int]) -> list[tuple[str, float]]:
    """(channel, value in the plot's display unit) for every channel of ``spec`` in one sample
    ``row`` whose columns are ``index`` (channel -> column)."""
    return [(name, float(row[index[name]]) * spec.scale if name in index else float("nan")) for name in spec.channels]


def _scales(window_s: float) -> dict[str, Any]:
    """uPlot scales: x fixed at [-window, 0] s (never auto: see the module docstring), y auto."""
    from viser import uplot

    return {"x": uplot.Scale(time=False, auto=False, range=(-window_s, 0.0)), "y": uplot.Scale(auto=True)}


class PlotPanel:
    """A dockable viser panel with one tab per channel group and one uPlot per ``PlotSpec``.

    The dashboard thread owns it: ``build`` for a rig, ``show_mode`` on a mode switch (hides
    plots, never removes them), ``update`` with the newest samples at the plot rate.
    """

    def __init__(self, gui: Any, *, width_px: float = 540.0) -> None:
        self.gui = gui
        self.width_px = width_px
        self.panel: Any = None
        self.specs: list[PlotSpec] = []
        self.handles: list[Any] = []
        self.readouts: list[Any] = []
        self._window_s = 5.0
        self._visible: list[bool] = []

    def build(self, channels: Sequence[dict[str, Any]], window_s: float) -> None:
        """Create the panel, its tabs and its plots for a rig's channel catalog."""
        from viser import uplot

        self.remove()
        self._window_s = window_s
        self.specs = plot_specs(channels)
        self.panel = self.gui.add_panel()
        tabs: dict[str, Any] = {}
        for spec in self.specs:
            if spec.tab not in tabs:
                tabs[spec.tab] = self.panel.add_tab(spec.tab)
            with tabs[spec.tab]:
                series = [uplot.Series(label="t - now [s]")]
                for i, name in enumerate(spec.channels):
                    if name in spec.dashed:
                        series.append(uplot.Series(label=name, stroke=SETPOINT_COLOR, width=1.5, dash=[6, 4]))
                    else:
                        series.append(uplot.Series(label=name, stroke=PALETTE[i % len(PALETTE)], width=1.5))
                empty = (np.array([-window_s, 0.0]), *[np.full(2, np.nan) for _ in spec.channels])
                self.handles.append(self.gui.add_uplot(
                    data=empty, series=tuple(series), title=f"{spec.title} [{spec.display_unit}]",
                    scales=_scales(window_s),
                    axes=(uplot.Axis(label="simulated time relative to now [s]"), uplot.Axis(size=64, label=spec.display_unit)),
                    legend=uplot.Legend(show=True), height=PLOT_HEIGHT_PX, padding=(14, 24, 0, 0),  # top: room for the highest tick label
                ))
                self.readouts.append(self.gui.add_markdown(""))
        self._visible = [True] * len(self.specs)
        self.panel.dock_right()
        self.panel.set_width(self.width_px)

    def remove(self) -> None:
        if self.panel is not None:
            self.panel.remove()
        self.panel, self.specs, self.handles, self.readouts, self._visible = None, [], [], [], []

    def show_mode(self, absent: Sequence[str]) -> None:
        """Hide the plots that have no channel with values in this mode."""
        for k, spec in enumerate(self.specs):
            visible = bool(shown(spec, absent))
            if visible != self._visible[k]:
                self.handles[k].visible = visible
                self.readouts[k].visible = visible
                self._visible[k] = visible

    def set_window(self, window_s: float) -> None:
        """A new time window, s: the x range is fixed at [-window, 0]."""
        if window_s == self._window_s:
            return
        self._window_s = window_s
        for handle in self.handles:
            handle.scales = _scales(window_s)

    def update(self, t: np.ndarray, data: np.ndarray, channels: Sequence[str], *, readouts: bool = True) -> None:
        """Draw the samples (SI, columns ``channels``); ``t`` in s. Call inside ``server.atomic()``."""
        if len(t) < 2 or not self.specs:
            return
        index = {name: i for i, name in enumerate(channels)}
        now = float(t[-1])
        td, dd = decimate(t, data, MAX_PLOT_POINTS)
        x = td - now
        for k, spec in enumerate(self.specs):
            if not self._visible[k] or not all(name in index for name in spec.channels):
                continue
            columns = dd[:, [index[name] for name in spec.channels]] * spec.scale
            self.handles[k].data = (x, *[np.ascontiguousarray(columns[:, i]) for i in range(columns.shape[1])])
            if readouts:
                values = latest_values(spec, data[-1], index)
                self.readouts[k].content = " · ".join(
                    f"`{name}` **{format_value(v, spec.display_unit)}**" for name, v in values if np.isfinite(v)
                )
