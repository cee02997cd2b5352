"""Live plots: which channels go in which plot, in which tab, in which display unit; min/max
downsampling; and the viser panel that draws them.

Everything is generated from a rig's channel catalog (``RigInfo.as_dict()["channels"]``), so a
new rig needs no plot code. Rules, for a lab's eyes:

- one plot per quantity and display unit; a quantity read as an absolute value (a position, a
  gap, a sensor reading) gets one plot per axis, so that µm motion of a body 17 mm away is not
  flattened by another body 36 mm away; deviations (errors) and actuator currents share one plot;
- a position (or angle) plot carries its setpoint, drawn last (on top), dashed and in black;
- units are the catalog's display units, fixed per plot (they never flip between mA and A);
- the x axis is simulated time relative to the newest sample, a fixed [-window, 0] s, so the
  view never depends on the browser keeping up with a moving range.

Plot components are created once per rig and never removed: a plot whose channels are all
absent in the mode is hidden, and so is the panel of a rig not shown. Creating and removing components while a page
replays the GUI state was the race behind plots that stayed empty on a busy machine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

PALETTE = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
SETPOINT_COLOR = "#111111"
ABSOLUTE = ("position", "angle", "gap", "measured")
"""Quantities read as absolute values: one plot per axis."""
WITH_SETPOINT = ("position", "angle")
"""Quantities plotted with their axis's setpoint (``setpoint/<axis>``)."""
TABS = (("position", "Positions"), ("angle", "Positions"), ("error", "Errors"), ("current", "Currents"), ("gap", "Gaps"))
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
                extra = (setpoint,) if group in WITH_SETPOINT and setpoint in by_name else ()
                title = f"{_axis(name)} {group} and setpoint" if extra else f"{group} {_axis(name)}"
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


@dataclass
class _RigPlots:
    """One rig's panel and its plots (kept, hidden, while another rig is shown)."""

    panel: Any
    specs: list[PlotSpec]
    handles: list[Any]
    readouts: list[Any]
    visible: list[bool]
    window_s: float


class PlotPanel:
    """A dockable viser panel per rig with one tab per channel group and one uPlot per ``PlotSpec``.

    The dashboard thread owns it: ``build`` for a rig, ``show_mode`` on a mode switch (hides
    plots, never removes them), ``update`` with the newest samples at the plot rate. A rig switch
    hides the previous rig's panel instead of removing it: viser's client applies the GUI updates
    of a message batch after that batch's removals, so an update still in flight to a removed plot
    is logged as an error ("Tried to update non-existent component") on a slow browser.
    """

    def __init__(self, gui: Any, *, width_px: float = 540.0) -> None:
        self.gui = gui
        self.width_px = width_px
        self._rigs: dict[str, _RigPlots] = {}
        self._current: _RigPlots | None = None
        self._window_s = 5.0

    @property
    def specs(self) -> list[PlotSpec]:
        return self._current.specs if self._current is not None else []

    @property
    def handles(self) -> list[Any]:
        return self._current.handles if self._current is not None else []

    def build(self, channels: Sequence[dict[str, Any]], window_s: float, rig: str = "") -> None:
        """Show the panel of ``rig`` (created, with its tabs and plots, from the rig's channel
        catalog on first use) and hide the one shown before."""
        self._window_s = window_s
        previous, current = self._current, self._rigs.get(rig)
        if current is None:
            current = self._rigs[rig] = self._create(channels, window_s)
        elif current is not previous:
            current.panel.visible = True
        if previous is not None and previous is not current:
            previous.panel.visible = False
        self._current = current
        self.set_window(window_s)

    def _create(self, channels: Sequence[dict[str, Any]], window_s: float) -> _RigPlots:
        from viser import uplot

        specs = plot_specs(channels)
        panel = self.gui.add_panel()
        plots = _RigPlots(panel, specs, [], [], [True] * len(specs), window_s)
        tabs: dict[str, Any] = {}
        for spec in specs:
            if spec.tab not in tabs:
                tabs[spec.tab] = panel.add_tab(spec.tab)
            with tabs[spec.tab]:
                series = [uplot.Series(label="t - now [s]")]
                for i, name in enumerate(spec.channels):
                    if name in spec.dashed:
                        series.append(uplot.Series(label=name, stroke=SETPOINT_COLOR, width=1.5, dash=[6, 4]))
                    else:
                        series.append(uplot.Series(label=name, stroke=PALETTE[i % len(PALETTE)], width=1.5))
                empty = (np.array([-window_s, 0.0]), *[np.full(2, np.nan) for _ in spec.channels])
                plots.handles.append(self.gui.add_uplot(
                    data=empty, series=tuple(series), title=f"{spec.title} [{spec.display_unit}]",
                    scales=_scales(window_s),
                    axes=(uplot.Axis(label="simulated time relative to now [s]"), uplot.Axis(size=64, label=spec.display_unit)),
                    legend=uplot.Legend(show=True), height=PLOT_HEIGHT_PX, padding=(14, 24, 0, 0),  # top: room for the highest tick label
                ))
                plots.readouts.append(self.gui.add_markdown(""))
        panel.dock_right()
        panel.set_width(self.width_px)
        return plots

    def show_mode(self, absent: Sequence[str]) -> None:
        """Hide the plots that have no channel with values in this mode."""
        plots = self._current
        if plots is None:
            return
        for k, spec in enumerate(plots.specs):
            visible = bool(shown(spec, absent))
            if visible != plots.visible[k]:
                plots.handles[k].visible = visible
                plots.readouts[k].visible = visible
                plots.visible[k] = visible

    def set_window(self, window_s: float) -> None:
        """A new time window, s: the x range is fixed at [-window, 0]."""
        self._window_s = window_s
        plots = self._current
        if plots is None or window_s == plots.window_s:
            return
        plots.window_s = window_s
        for handle in plots.handles:
            handle.scales = _scales(window_s)

    def update(self, t: np.ndarray, data: np.ndarray, channels: Sequence[str], *, readouts: bool = True) -> None:
        """Draw the samples (SI, columns ``channels``); ``t`` in s. Call inside ``server.atomic()``."""
        plots = self._current
        if len(t) < 2 or plots is None:
            return
        index = {name: i for i, name in enumerate(channels)}
        now = float(t[-1])
        td, dd = decimate(t, data, MAX_PLOT_POINTS)
        x = td - now
        for k, spec in enumerate(plots.specs):
            if not plots.visible[k] or not all(name in index for name in spec.channels):
                continue
            columns = dd[:, [index[name] for name in spec.channels]] * spec.scale
            plots.handles[k].data = (x, *[np.ascontiguousarray(columns[:, i]) for i in range(columns.shape[1])])
            if readouts:
                values = latest_values(spec, data[-1], index)
                plots.readouts[k].content = " · ".join(
                    f"`{name}` **{format_value(v, spec.display_unit)}**" for name, v in values if np.isfinite(v)
                )
