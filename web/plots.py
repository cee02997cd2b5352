"""Plot adapters: which channels go in which live plot, display units, and downsampling.

Everything here is generated from a rig's channel catalog, so a new rig needs no plot code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

PALETTE = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
PREFIXES = ((1.0, ""), (1e-3, "m"), (1e-6, "u"), (1e-9, "n"))


@dataclass(frozen=True)
class PlotSpec:
    """One live plot.

    Attributes:
        title: plot title without the unit (``"positions vs setpoints"``).
        unit: SI unit of every series in it.
        channels: channel names, in legend order.
        dashed: channels drawn dashed (setpoints).
    """

    title: str
    unit: str
    channels: tuple[str, ...]
    dashed: tuple[str, ...] = ()


def plot_specs(channels: Sequence[dict], present: Sequence[str] | None = None) -> list[PlotSpec]:
    """Plots for a channel catalog (``RigInfo.as_dict()["channels"]``): positions with their
    setpoints, gaps, currents, errors. ``present`` limits them to channels that have values."""
    units = {c["name"]: c["unit"] for c in channels}
    names = [c["name"] for c in channels if present is None or c["name"] in present]

    def group(prefix: str) -> tuple[str, ...]:
        return tuple(n for n in names if n.startswith(prefix + "/"))

    specs = []
    positions, setpoints = group("position"), group("setpoint")
    if positions:
        specs.append(PlotSpec("positions vs setpoints", units[positions[0]], positions + setpoints, setpoints))
    for prefix, title in (("gap", "gaps"), ("current", "currents"), ("error", "errors")):
        chosen = group(prefix)
        if chosen:
            specs.append(PlotSpec(title, units[chosen[0]], chosen))
    return specs


def display_scale(unit: str, values: np.ndarray) -> tuple[float, str]:
    """(factor, unit label) that shows ``values`` (in ``unit``) with a readable SI prefix:
    0.0176 m -> (1e3, 'mm')."""
    finite = np.abs(values[np.isfinite(values)]) if values.size else values
    peak = float(finite.max()) if finite.size else 0.0
    if unit in ("1", "") or peak == 0.0:
        return 1.0, unit
    for scale, prefix in PREFIXES:
        if peak >= scale:
            return 1.0 / scale, prefix + unit
    return 1e9, "n" + unit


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
