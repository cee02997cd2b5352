"""Live plots: which channels go in which plot, in which tab, in which display unit; min/max
downsampling; and the viser panel that draws them.

Everything is generated from a rig's channel catalog (``RigInfo.as_dict()["channels"]``), so a
new rig needs no plot code. Rules, for a lab's eyes:

- one plot per quantity and display unit; a quantity read as an absolute value (a position, a
  gap, a sensor reading) gets one plot per axis, so that µm motion of a body 17 mm away is not
  flattened by another body 36 mm away; deviations (errors) and actuator currents share one plot;
- a position (or angle) plot carries its setpoint, drawn last (on top), dashed and in black;
- a series with no finite value in the window (a body absent in the mode, a setpoint the mode
  does not use) is dropped from its plot: uPlot's auto range turns one all-NaN series into a NaN
  range and a blank plot. A plot with nothing left says so in its readout line instead;
- the y range is computed here from the finite values, rounded to a tick and held until the
  data leaves it or fills less than a quarter of it (a new range, unit or series set rebuilds
  the chart in the browser, so it changes rarely);
- the display unit follows the values: the catalog's unit family (m: mm, µm, nm; rad: mrad,
  µrad; A: mA, µA; N: mN, µN), chosen so that the largest value reads between 1 and 1000 (with
  hysteresis: it never flips frame by frame), so that a lamstf position 51 pm off zero reads in nm, not as 0.000051 mm;
- traces that coincide on screen (within 0.2 % of the plotted range, lamstf's coils 2 and 5)
  are said to in the readout and the later one is drawn dashed over the earlier;
- the x axis is simulated time relative to the newest sample, a fixed [-window, 0] s, so the
  view never depends on the browser keeping up with a moving range.

Plot components are created once per rig and never removed: a plot whose channels are all
absent in the mode is hidden, and so is the panel of a rig not shown. Creating and removing components while a page
replays the GUI state was the race behind plots that stayed empty on a busy machine.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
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
UNIT_LADDERS: dict[str, tuple[tuple[str, float], ...]] = {
    "m": (("m", 1.0), ("mm", 1e3), ("µm", 1e6), ("nm", 1e9)),
    "rad": (("rad", 1.0), ("mrad", 1e3), ("µrad", 1e6), ("nrad", 1e9)),
    "A": (("A", 1.0), ("mA", 1e3), ("µA", 1e6)),
    "N": (("N", 1.0), ("mN", 1e3), ("µN", 1e6)),
    "N m": (("N m", 1.0), ("mN m", 1e3), ("µN m", 1e6)),
    "m/s": (("m/s", 1.0), ("mm/s", 1e3), ("µm/s", 1e6), ("nm/s", 1e9)),
    "rad/s": (("rad/s", 1.0), ("mrad/s", 1e3), ("µrad/s", 1e6)),
}
"""Display units per SI unit, largest first (a plot's unit moves along its ladder)."""
COINCIDE_ON, COINCIDE_OFF = 0.002, 0.01
"""Two traces coincide when they differ by at most this share of the plotted range (no longer
once they differ by more than ``COINCIDE_OFF``): at 230 px, under half a pixel."""
MAX_PLOT_POINTS = 1000
"""Points per series sent to the browser: min/max pairs over 500 buckets (a plot is ~500 px wide)."""
PLOT_HEIGHT_PX = 230
OVERLAY_MARK = " \u2387 "
"""Joins a channel and the overlay's label in a series name (``position/z1 ⎇ gains.k1=90``)."""


@dataclass(frozen=True)
class Overlay:
    """Another run of the same ticks drawn over the live plots, dashed in each channel's colour:
    a what-if branch (``/api/twin/branches``), named in the legend by ``label``.

    Attributes:
        label: what the branch changed (``gains.k1=90``).
        t_s: its samples' simulated times, s (the live run's tick times: compared exactly).
        data: its samples, SI (rows: ``t_s``; columns: ``channels``).
        channels: its column names.
    """

    label: str
    t_s: np.ndarray
    data: np.ndarray
    channels: tuple[str, ...]

    def aligned(self, t_s: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """Its values of ``names`` at the times ``t_s`` (NaN where it has no sample)."""
        out = np.full((len(t_s), len(names)), np.nan)
        if not len(self.t_s):
            return out
        where = np.clip(np.searchsorted(self.t_s, t_s), 0, len(self.t_s) - 1)
        hit = self.t_s[where] == t_s
        columns = [self.channels.index(name) for name in names]
        out[hit] = self.data[where[hit]][:, columns]
        return out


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


def display_unit_for(unit_si: str, magnitude_si: float, current: tuple[str, float]) -> tuple[str, float]:
    """The (display unit, display per SI) a plot of ``unit_si`` values up to ``magnitude_si`` in
    size is drawn in: ``current`` while the largest value reads between 0.5 and 5000 in it,
    else the largest unit of the ladder in which it reads at least 1 (the smallest, below)."""
    ladder = UNIT_LADDERS.get(unit_si)
    if ladder is None or not np.isfinite(magnitude_si) or magnitude_si <= 0.0:
        return current
    if current in ladder and 0.5 <= magnitude_si * current[1] < 5000.0:
        return current
    return next((step for step in ladder if magnitude_si * step[1] >= 1.0), ladder[-1])


def nice_step(raw: float) -> float:
    """The 1, 2, 5 x 10^n at or above ``raw`` (> 0)."""
    power = 10.0 ** np.floor(np.log10(raw))
    return float(next(m for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw * (1 - 1e-12)) * power)


def y_range_for(lo: float, hi: float, current: tuple[float, float] | None) -> tuple[float, float]:
    """The y range to draw values in [lo, hi] (display units): ``current`` while it holds them
    and they fill at least a quarter of it, else [lo, hi] widened to the ticks around it (about
    four) with a margin, and by a quarter of the span on each side when the data has just left
    ``current`` (a drifting trace), so that a trace does not rebuild its chart every frame."""
    if current is not None and current[0] <= lo and hi <= current[1] and (hi - lo) >= 0.25 * (current[1] - current[0]):
        return current
    span = hi - lo
    if span <= 0.0:  # a constant: 1 (in the display unit) around zero, 0.1 % around another value
        span = 2.0 if hi == 0.0 else abs(hi) * 2e-3
    if current is not None and (lo < current[0] or hi > current[1]):  # the data left the range: room to move on
        lo, hi = lo - 0.25 * span, hi + 0.25 * span
        span *= 1.5
    step = nice_step(span * 1.1 / 4.0)
    low, high = np.floor(lo / step - 0.05) * step, np.ceil(hi / step + 0.05) * step
    return float(low), float(high)


def coinciding(columns: np.ndarray, plotted_span: float, before: Sequence[tuple[int, int]] = ()) -> list[tuple[int, int]]:
    """Pairs (later, earlier) of columns whose traces coincide on screen (see ``COINCIDE_ON``;
    a pair in ``before`` stays until ``COINCIDE_OFF``); each later column pairs once."""
    pairs: list[tuple[int, int]] = []
    if plotted_span <= 0.0 or columns.shape[1] < 2:
        return pairs
    paired: set[int] = set()
    for later in range(1, columns.shape[1]):
        for earlier in range(later):
            if earlier in paired:
                continue
            with np.errstate(invalid="ignore"):
                diff = np.nanmax(np.abs(columns[:, later] - columns[:, earlier])) if np.isfinite(columns[:, [later, earlier]]).all(axis=1).any() else np.inf
            limit = (COINCIDE_OFF if (later, earlier) in before else COINCIDE_ON) * plotted_span
            if diff <= limit:
                pairs.append((later, earlier))
                paired.add(later)
                break
    return pairs


def _scales(window_s: float, y_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """uPlot scales: x fixed at [-window, 0] s (never auto: see the module docstring), y the range
    computed here (auto only before any data: uPlot's auto range is NaN with a NaN series)."""
    from viser import uplot

    y = uplot.Scale(auto=False, range=y_range) if y_range is not None else uplot.Scale(auto=True)
    return {"x": uplot.Scale(time=False, auto=False, range=(-window_s, 0.0)), "y": y}


@dataclass
class _Drawn:
    """What a plot's chart was last built with (a change rebuilds it in the browser)."""

    present: tuple[str, ...] = ()
    coincide: tuple[tuple[int, int], ...] = ()
    unit: tuple[str, float] = ("", 1.0)
    y_range: tuple[float, float] | None = None
    empty: bool = False


@dataclass
class _RigPlots:
    """One rig's panel and its plots (kept, hidden, while another rig is shown)."""

    panel: Any
    specs: list[PlotSpec]
    handles: list[Any]
    readouts: list[Any]
    visible: list[bool]
    window_s: float
    drawn: list[_Drawn] = field(default_factory=list)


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
                unit = (spec.display_unit, spec.scale)
                empty = (np.array([-window_s, 0.0]), *[np.zeros(2) for _ in spec.channels])
                plots.handles.append(self.gui.add_uplot(
                    data=empty, series=_series(spec, spec.channels, ()), title=f"{spec.title} [{spec.display_unit}]",
                    scales=_scales(window_s, (-1.0, 1.0)), axes=_axes(spec.display_unit),
                    legend=uplot.Legend(show=True, live=True), height=PLOT_HEIGHT_PX, padding=(14, 24, 0, 0),  # top: room for the highest tick label
                    visible=False,  # until it has data
                ))
                plots.readouts.append(self.gui.add_markdown(f"*{spec.title}: waiting for data*"))
                plots.drawn.append(_Drawn(present=spec.channels, unit=unit, y_range=(-1.0, 1.0), empty=True))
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
                plots.handles[k].visible = visible and not plots.drawn[k].empty
                plots.readouts[k].visible = visible
                plots.visible[k] = visible

    def set_window(self, window_s: float) -> None:
        """A new time window, s: the x range is fixed at [-window, 0]."""
        self._window_s = window_s
        plots = self._current
        if plots is None or window_s == plots.window_s:
            return
        plots.window_s = window_s
        for handle, drawn in zip(plots.handles, plots.drawn):
            handle.scales = _scales(window_s, drawn.y_range)

    def update(self, t: np.ndarray, data: np.ndarray, channels: Sequence[str], *, readouts: bool = True,
               overlay: Overlay | None = None) -> None:
        """Draw the samples (SI, columns ``channels``); ``t`` in s; ``overlay``: a branch drawn
        over them where it has samples at the same times. Call inside ``server.atomic()``."""
        plots = self._current
        if len(t) < 2 or plots is None:
            return
        names = list(channels)
        if overlay is not None:
            over = [name for name in channels if name in overlay.channels]
            data = np.hstack([data, overlay.aligned(t, over)])
            names += [f"{name}{OVERLAY_MARK}{overlay.label}" for name in over]
        index = {name: i for i, name in enumerate(names)}
        now = float(t[-1])
        td, dd = decimate(t, data, MAX_PLOT_POINTS)
        x = td - now
        for k, spec in enumerate(plots.specs):
            if not plots.visible[k] or not all(name in index for name in spec.channels):
                continue
            extra = tuple(f"{name}{OVERLAY_MARK}{overlay.label}" for name in spec.channels if name not in spec.dashed) if overlay else ()
            columns = (*spec.channels, *(name for name in extra if name in index))
            self._draw(plots, k, columns, x, dd[:, [index[name] for name in columns]], data[-1, [index[name] for name in spec.channels]], readouts)

    def _draw(self, plots: _RigPlots, k: int, names: Sequence[str], x: np.ndarray, columns_si: np.ndarray, latest_si: np.ndarray,
              readouts: bool) -> None:
        """One plot: its present series (``names``: the spec's channels, then an overlay's) in the
        unit and range they call for (the chart rebuilt only when those change), and its readout
        line (``latest_si``: the spec's channels)."""
        spec, handle, drawn = plots.specs[k], plots.handles[k], plots.drawn[k]
        finite = np.isfinite(columns_si)
        keep = [i for i in range(len(names)) if finite[:, i].any()]
        if not keep:
            if not drawn.empty:
                drawn.empty = True
                handle.visible = False
            content = f"*{spec.title}: no data in the last {plots.window_s:g} s*"
            if plots.readouts[k].content != content:
                plots.readouts[k].content = content
            return
        present = tuple(names[i] for i in keep)
        values_si = columns_si[:, keep]
        magnitude = float(np.nanmax(np.abs(values_si)))
        unit = display_unit_for(spec.unit, magnitude, drawn.unit if drawn.unit[0] else (spec.display_unit, spec.scale))
        columns = values_si * unit[1]
        lo, hi = float(np.nanmin(columns)), float(np.nanmax(columns))
        scale_changed = unit != drawn.unit or present != drawn.present
        y_range = y_range_for(lo, hi, None if scale_changed else drawn.y_range)
        solid = [i for i, name in enumerate(present) if name not in spec.dashed and OVERLAY_MARK not in name]
        before = () if present != drawn.present else drawn.coincide
        coincide = tuple((solid[a], solid[b]) for a, b in coinciding(columns[:, solid], y_range[1] - y_range[0],
                                                                   [(solid.index(a), solid.index(b)) for a, b in before if a in solid and b in solid]))
        if scale_changed or y_range != drawn.y_range or coincide != drawn.coincide or drawn.empty:
            handle.series = _series(spec, present, coincide)
            handle.title = f"{spec.title} [{unit[0]}]"
            handle.axes = _axes(unit[0])
            handle.scales = _scales(plots.window_s, y_range)
            plots.drawn[k] = drawn = _Drawn(present, coincide, unit, y_range)
        handle.data = (x, *[np.ascontiguousarray(columns[:, i]) for i in range(columns.shape[1])])
        if not handle.visible:
            handle.visible = True
        if readouts:
            parts = [f"`{name}` **{format_value(float(latest_si[spec.channels.index(name)]) * unit[1], unit[0])}**" for name in present
                     if name in spec.channels]
            notes = [f"`{present[a]}` coincides with `{present[b]}` (drawn dashed over it)" for a, b in coincide]
            content = " · ".join(parts) + ("<br>" + "; ".join(notes) if notes else "")
            if plots.readouts[k].content != content:
                plots.readouts[k].content = content


COINCIDE_DASH = (3.0, 3.0)


def _series(spec: PlotSpec, present: Sequence[str], coincide: Sequence[tuple[int, int]]) -> tuple[Any, ...]:
    """uPlot series for the channels ``present`` of ``spec``: each keeps its colour (its place in
    the spec), setpoints dashed in black, a trace that coincides with an earlier one dashed."""
    from viser import uplot

    later = {a for a, _ in coincide}
    series = [uplot.Series(label="t - now [s]")]
    for i, name in enumerate(present):
        if OVERLAY_MARK in name:  # a branch: its channel's colour, dashed, wider
            base = name.split(OVERLAY_MARK, 1)[0]
            series.append(uplot.Series(label=name, stroke=PALETTE[spec.channels.index(base) % len(PALETTE)], width=2.0, dash=(8.0, 5.0)))
        elif name in spec.dashed:
            series.append(uplot.Series(label=name, stroke=SETPOINT_COLOR, width=1.5, dash=(6.0, 4.0)))
        else:
            color = PALETTE[spec.channels.index(name) % len(PALETTE)]
            series.append(uplot.Series(label=name, stroke=color, width=2.0 if i in later else 1.5, **({"dash": COINCIDE_DASH} if i in later else {})))
    return tuple(series)


def _axes(unit: str) -> tuple[Any, Any]:
    from viser import uplot

    return (uplot.Axis(label="simulated time relative to now [s]"), uplot.Axis(size=64, label=unit))
