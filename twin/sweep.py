"""Parameter sweeps: a grid (or a list, or seeded random samples) of settings, each point a batch
twin run from one base schedule, each run summarized as one row of metrics.

The spec (JSON, or ``maglev-twin sweep`` flags)::

    {"rig": "balls", "duration_s": 2.0, "seed": 0, "settings": {"mode": "single"},
     "commands": [...],                                   # a schedule's, optional
     "grid": {"gains.k1": "20:150:131", "setpoint.z1": [0.016, 0.017, 0.018]},
     "points": [{"gains.k1": 100}],                       # or a list of points
     "random": {"n": 200, "seed": 1, "ranges": {"params.sensor_noise_std_m": [0, 3e-5]}},
     "analyze": true}

A grid axis is ``"lo:hi:n"`` (n values, ends included) or a list. The points are the grid's
product, then the list, then the random samples (uniform in each range, from their own seed).
Everything is validated against the rig's catalog before anything runs (errors name the field,
``grid.gains.k1``); a point the rig refuses at run time (no equilibrium) gives a row that says so.
This module is pure (no processes): ``server.tools.sweeps`` runs the points on a pool or a cluster.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.analysis import linearize
from twin.catalog import RigInfo
from twin.commands import refuse_derived
from twin.errors import TwinError, ValidationError
from twin.rigs import RIGS, make_rig
from twin.schedule import Schedule, run_schedule
from twin.simulator import Simulator
from twin.values import check_value, short_repr, whole_number

MAX_POINTS = 100_000
"""The largest sweep accepted (a 100 x 100 grid is 10,000 points)."""
SETTLE_FRACTION = 0.02
"""The settling band: 2 % of an axis's step (``run_metrics``)."""


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep.

    Attributes:
        base: the base schedule as JSON data (rig, duration_s, seed, settings, commands).
        axes: grid axes, dotted name -> values (their product is swept).
        points: explicit points (dotted settings), swept after the grid.
        random: Monte-Carlo samples, swept last.
        analyze: also run ``analyze`` at each point (poles, operating point).
    """

    base: Mapping[str, Any]
    axes: tuple[tuple[str, tuple[float, ...]], ...] = ()
    points: tuple[Mapping[str, Any], ...] = ()
    random: tuple[Mapping[str, float], ...] = ()
    analyze: bool = False

    @property
    def count(self) -> int:
        """Number of runs."""
        grid = math.prod(len(v) for _, v in self.axes) if self.axes else 0
        return grid + len(self.points) + len(self.random)

    def settings_points(self) -> list[dict[str, Any]]:
        """Every point's dotted settings, in sweep order."""
        out: list[dict[str, Any]] = []
        if self.axes:
            names = [n for n, _ in self.axes]
            for values in itertools.product(*(v for _, v in self.axes)):
                out.append(dict(zip(names, values)))
        out += [dict(p) for p in self.points]
        out += [dict(p) for p in self.random]
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any], *, max_points: int = MAX_POINTS) -> SweepSpec:
        """Parse and validate; errors name the field and nothing runs.

        Raises:
            ValidationError: a malformed spec, an unknown or unsettable name, an empty or
                non-finite axis, a value outside a setting's range, or more than ``max_points``.
        """
        if not isinstance(data, Mapping):
            raise ValidationError("sweep", "expected a JSON object")
        base = {k: data[k] for k in ("rig", "duration_s", "seed", "settings", "commands") if k in data}
        schedule = Schedule.from_dict(base)  # the base run itself must be valid
        rig = make_rig(schedule.rig)
        mode = schedule.settings.get("mode", rig.info.default_mode)
        base_values = {**_mode_defaults(rig.info, mode), **schedule.settings}
        axes = []
        grid = data.get("grid", {})  # null is not an object: refused, as the schema says
        if not isinstance(grid, Mapping):
            raise ValidationError("grid", "expected an object of dotted name: values")
        # Counted before any axis is built: a refused sweep of 100,000-value axes cost 0.4-0.8 s of CPU.
        grid_points = math.prod(_axis_size(raw) for raw in grid.values()) if grid else 0
        if grid_points > max_points:
            raise ValidationError("grid", f"{_count_text(grid_points)} points is more than the {max_points:,} a sweep may have")
        for name, raw in grid.items():
            axes.append((str(name), _axis_values(f"grid.{name}", raw)))
        # a switch swept on an axis counts as on only if it is on at every point of the axis
        grid_values = {**base_values, **{name: float(all(values)) for name, values in axes}}
        for name, values in axes:
            for value in (values[0], values[-1]) if values else ():
                _check(rig, mode, f"grid.{name}", name, value, grid_values)
        points = data.get("points", [])
        if not isinstance(points, list):
            raise ValidationError("points", "expected a list of objects of dotted settings")
        for i, point in enumerate(points):
            if not isinstance(point, Mapping) or not point:
                raise ValidationError(f"points[{i}]", "expected a non-empty object of dotted settings")
            for name, value in point.items():
                _check(rig, mode, f"points[{i}].{name}", name, value, {**base_values, **point})
        samples = _random_points(rig, mode, data["random"], base_values) if "random" in data else []
        analyze = data.get("analyze", False)
        if not isinstance(analyze, bool):
            raise ValidationError("analyze", f"must be true or false, got {short_repr(analyze)}")
        spec = SweepSpec(schedule_data(schedule), tuple(axes), tuple(points), tuple(samples), analyze)
        if spec.count == 0:
            raise ValidationError("grid", "the sweep has no points: give a grid, points or random samples")
        if spec.count > max_points:
            raise ValidationError("grid", f"{_count_text(spec.count)} points is more than the {max_points:,} a sweep may have")
        return spec


def schedule_data(schedule: Schedule) -> dict[str, Any]:
    """A schedule as the JSON data ``Schedule.from_dict`` reads."""
    from twin.commands import command_to_dict

    return {
        "rig": schedule.rig, "duration_s": schedule.duration_s, "seed": schedule.seed, "settings": dict(schedule.settings),
        "commands": [{"t": t, **command_to_dict(c)} for t, c in schedule.commands],
    }


def parse_axis(text: str) -> tuple[str, Any]:
    """``"gains.k1=20:150:131"`` or ``"gains.k1=1,2,5"`` -> (name, raw values) for ``grid``."""
    name, sep, values = text.partition("=")
    if not sep or not name.strip():
        raise ValidationError("grid", f"expected NAME=LO:HI:N or NAME=V1,V2,..., got {short_repr(text)}")
    if ":" in values:
        return name.strip(), values
    try:
        return name.strip(), [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise ValidationError(f"grid.{name.strip()}", f"expected numbers, got {short_repr(values)}") from None


def _axis_size(raw: Any) -> int:
    """How many values an axis will have, without building it (1 where it is malformed: its own
    parse then names what is wrong)."""
    if isinstance(raw, list):
        return max(1, len(raw))
    if isinstance(raw, str) and len(parts := raw.split(":")) == 3:
        try:
            n = float(parts[2])
        except ValueError:
            return 1
        return int(n) if math.isfinite(n) and n >= 1 and n == int(n) else 1
    return 1


def _count_text(count: int) -> str:
    """``20,000``, or ``about 1e+20`` for a count too long to read."""
    return f"{count:,}" if count < 10**12 else f"about {float(count):.0e}"


def _axis_values(field_name: str, raw: Any) -> tuple[float, ...]:
    if isinstance(raw, str):
        parts = raw.split(":")
        if len(parts) != 3:
            raise ValidationError(field_name, f"expected LO:HI:N, got {short_repr(raw)}")
        try:
            lo, hi, n = float(parts[0]), float(parts[1]), float(parts[2])
        except ValueError:
            raise ValidationError(field_name, f"expected LO:HI:N numbers, got {short_repr(raw)}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValidationError(field_name, f"bounds must be finite, got {lo:g} and {hi:g}")
        if n != int(n) or n < 1:
            raise ValidationError(field_name, f"the number of values must be a whole number >= 1, got {parts[2]}")
        if n > MAX_POINTS:
            raise ValidationError(field_name, f"{int(n):,} values is more than the {MAX_POINTS:,} a sweep may have")
        return tuple(float(v) for v in np.linspace(lo, hi, int(n)))
    if isinstance(raw, list):
        if not raw:
            raise ValidationError(field_name, "the axis has no values")
        values = []
        for k, v in enumerate(raw):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValidationError(f"{field_name}[{k}]", f"must be a finite number, got {short_repr(v)}")
            values.append(float(v))
        return tuple(values)
    raise ValidationError(field_name, f"expected LO:HI:N or a list of numbers, got {short_repr(raw)}")


def _mode_defaults(info: RigInfo, mode: str) -> dict[str, float]:
    """The catalog's defaults of ``mode``'s setpoints and gains, as dotted names."""
    if mode not in info.mode_names:
        return {}
    spec = info.mode(mode)
    return {**{f"setpoint.{s.name}": s.default for s in spec.setpoints}, **{f"gains.{g.name}": g.default for g in spec.gains}}


def _check(rig: Any, mode: str, field_name: str, name: Any, value: Any, values: Mapping[str, Any]) -> None:
    """``name`` is a setting the sweep may set and ``value`` is in its range; ``values``: the
    dotted settings the point runs with as far as known before it runs (a derived setting is
    refused unless its ``freed_by`` switch is on there, as ``twin.commands`` refuses it)."""
    group, _, short = str(name).partition(".")
    if name == "mode":
        if value not in rig.info.mode_names:
            raise ValidationError(field_name, f"unknown mode {short_repr(value)}; known: {', '.join(rig.info.mode_names)}")
        return
    if group == "params":
        spec = next((p for p in rig.info.params if p.name == short), None)
    elif group in ("setpoint", "gains"):
        spec = rig.info.setting_spec(mode, group, short)
    else:
        raise ValidationError(field_name, "unknown setting; expected mode, setpoint.<axis>, gains.<name> or params.<name>")
    if spec is None:
        raise ValidationError(field_name, f"{rig.info.name} in mode {mode} has no such setting")
    refuse_derived(field_name, spec, values, ValidationError)
    try:
        check_value(field_name, value, spec)
    except ValidationError as error:
        raise ValidationError(field_name, error.message) from None


def _random_points(rig: Any, mode: str, raw: Any, base_values: Mapping[str, Any]) -> list[dict[str, float]]:
    if not isinstance(raw, Mapping):
        raise ValidationError("random", "expected {n, seed, ranges}")
    n = whole_number(raw.get("n"))
    if n is None or not 1 <= n <= MAX_POINTS:
        raise ValidationError("random.n", f"must be a whole number in [1, {MAX_POINTS:,}], got {short_repr(raw.get('n'))}")
    seed = whole_number(raw.get("seed", 0))
    if seed is None or seed < 0:
        raise ValidationError("random.seed", f"must be a whole number >= 0, got {short_repr(raw.get('seed'))}")
    ranges = raw.get("ranges")
    if not isinstance(ranges, Mapping) or not ranges:
        raise ValidationError("random.ranges", "expected an object of dotted name: [lo, hi]")
    bounds = {}
    for name, pair in ranges.items():
        where = f"random.ranges.{name}"
        values = _axis_values(where, pair)
        if len(values) != 2:
            raise ValidationError(where, "expected [lo, hi]")
        for value in values:
            _check(rig, mode, where, name, value, {**base_values, **{n: float(all(v)) for n, v in bounds.items()}, name: float(all(values))})
        bounds[str(name)] = values
    rng = np.random.default_rng(seed)
    draws = rng.uniform(0.0, 1.0, size=(n, len(bounds)))
    return [{name: lo + (hi - lo) * float(u) for (name, (lo, hi)), u in zip(bounds.items(), row)} for row in draws]


# ------------------------------------------------------------------------------------- one run
_SHARED_RIGS: dict[str, Any] = {}


def _shared_rig(name: Any) -> Any:
    """One rig per name for this process's sweep points: its default settings and the data it
    derives per settings (c2d matrices, gains) are computed once, not at every point. An unknown
    name gets a new rig attempt, whose refusal ``Schedule.from_dict`` reports."""
    if not isinstance(name, str) or name not in RIGS:
        return None
    if name not in _SHARED_RIGS:
        _SHARED_RIGS[name] = make_rig(name)
    return _SHARED_RIGS[name]


def run_point(base: Mapping[str, Any], point: Mapping[str, Any], with_analysis: bool = False) -> dict[str, Any]:
    """One point of a sweep: the base schedule with the point's settings, run in batch; a row of
    its metrics (the point's settings first). Deterministic: the same point gives the same row
    wherever it runs."""
    row: dict[str, Any] = dict(point)
    data = {**base, "settings": {**(base.get("settings") or {}), **point}}
    rig = _shared_rig(data.get("rig", "balls"))
    try:
        schedule = Schedule.from_dict(data, rig=rig)
    except TwinError as error:  # the rig refuses this combination (no equilibrium, a conflict)
        row["refused"] = f"{error.field}: {error.message}"
        return row
    block, events, sim = run_schedule(schedule, rig=rig)
    row.update(run_metrics(block, events, sim))
    if with_analysis:  # analyze()'s numbers, without what the row does not keep (its Jacobian check, the report)
        try:
            lin = linearize(rig, Simulator(rig, settings=schedule.settings).settings, check=False)
            row["max_re_pole"] = float(max(np.real(lin.closed_loop_poles)))
            row["max_re_sampled_pole"] = float(max(np.real(lin.sampled_closed_loop_poles)))
            operating_point = dict(zip(lin.state_names, lin.x0.tolist()))
            operating_point.update(zip(lin.input_names, lin.u0.tolist()))
            for name, value in operating_point.items():
                row[f"equilibrium/{name}"] = value
        except TwinError as error:
            row["analysis"] = f"{error.field}: {error.message}"
    return row


def axis_responses(block: Any) -> dict[str, dict[str, float]]:
    """Per axis of ``block`` (its ``error/<axis>`` channels with values throughout): the
    steady-state error (mean over the last 10 %), the overshoot beyond it (a fraction of the step
    from the first error to it) and the settling time (s from the block's start; NaN while it
    drifts), as ``run_metrics`` defines them."""
    out: dict[str, dict[str, float]] = {}
    if len(block) < 4:
        return out
    t = block.t_s - block.t_s[0]
    tail = max(2, len(block) // 10)
    for i, name in enumerate(block.channels):
        if not name.startswith("error/"):
            continue
        e = block.data[:, i]
        if not np.all(np.isfinite(e)):
            continue  # an axis the mode does not have
        steady = float(np.mean(e[-tail:]))
        step = float(e[0]) - steady
        # Noise is what the tail does about its own straight line: a slow drift (a body creeping
        # past the ghost of a vanished equilibrium) is motion, not noise, and is not settled.
        slope, offset = np.polyfit(t[-tail:], e[-tail:], 1)
        noise = float(np.std(e[-tail:] - (slope * t[-tail:] + offset)))
        band = max(SETTLE_FRACTION * float(np.max(np.abs(e - steady))), 4.0 * noise, 1e-15)
        drifting = abs(slope) * float(t[-1] - t[-tail]) > band
        outside = np.flatnonzero(np.abs(e - steady) > band)
        settling = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else (0.0 if not len(outside) else math.nan)
        out[name.split("/", 1)[1]] = {
            "steady_error": steady, "settling_s": math.nan if drifting else settling,
            "overshoot": float(max(0.0, np.max(-np.sign(step) * (e - steady))) / abs(step)) if step != 0.0 else 0.0,
        }
    return out


def run_metrics(block: Any, events: list, sim: Any) -> dict[str, Any]:
    """Per run: settled or not, fault (and when), peak current; per axis (the ``error/<axis>``
    channels): the steady-state error e_ss (mean over the last 10 %), the overshoot beyond it (as a
    fraction of the step from the first error to e_ss) and the settling time (s): after it the
    error stays within a band of e_ss (2 % of the step, or 4 noise sigmas of the last 10 %,
    whichever is larger; the noise is taken about the last 10 %'s straight-line fit). An axis still
    drifting by more than the band over its last 10 % has not settled (settling time NaN).
    Settled: every axis settles before its last 10 %, no fault, and no alarm over the last 10 % (a
    body pinned to a stop is at rest, not settled)."""
    out: dict[str, Any] = {}
    t = block.t_s - block.t_s[0]
    tail = max(2, len(block) // 10)
    settled = True
    for axis, response in axis_responses(block).items():
        out[f"steady_error/{axis}"] = response["steady_error"]
        out[f"overshoot/{axis}"] = response["overshoot"]
        out[f"settling_s/{axis}"] = response["settling_s"]
        settled = settled and math.isfinite(response["settling_s"]) and response["settling_s"] <= t[-tail]
    currents = [i for i, name in enumerate(block.channels) if name.startswith("current/")]
    out["peak_current_a"] = float(np.max(np.abs(block.data[:, currents]))) if currents else math.nan
    faults = [e for e in events if e.kind == "fault" and e.data.get("raised")]
    out["fault"] = sim.fault
    out["fault_t_s"] = float(faults[0].t_s) if faults else math.nan
    # Alarms raised anywhere in the last 10 %: a body on a stop, or chattering against one with
    # the amplifier toggling at its limit, has not settled, whichever tick the run ends on.
    tail_alarms = 0
    if "alarm" in block.channels:
        for bits in np.unique(block.column("alarm")[-tail:]):
            tail_alarms |= int(bits) if math.isfinite(bits) else 0
    alarms = RigInfo.flag_names(sim.info.alarms, tail_alarms) if tail_alarms else list(sim.alarms)
    out["alarm"] = ", ".join(alarms)
    out["settled"] = bool(settled and not sim.fault and not alarms)
    return out
