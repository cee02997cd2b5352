"""What a rig declares about itself: channels, modes, gains, setpoint axes, params, disturbances.

This catalog is the single source for ``GET /rigs``, the CLI's ``--set`` vocabulary and the
dashboard's plots and controls. Dotted setting names:
``mode``, ``setpoint.<axis>``, ``gains.<name>``, ``params.<name>``, ``inject.<name>``,
``disturbance.<input>``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from twin.units import display_scale

SettingKind = Literal["float", "bool"]


class _Displayed:
    """A quantity with an SI ``unit`` and an optional ``display`` unit for people."""

    unit: str
    display: str

    @property
    def display_unit(self) -> str:
        return self.display or self.unit

    @property
    def display_scale(self) -> float:
        """Display value per SI value (1000 for m shown in mm)."""
        return display_scale(self.unit, self.display_unit)

    def __post_init__(self) -> None:
        display_scale(self.unit, self.display_unit)  # refuses a display unit of another quantity


@dataclass(frozen=True)
class ChannelSpec(_Displayed):
    """One published signal, sampled once per controller tick.

    Attributes:
        name: stable lowercase name with ``/`` separators, e.g. ``"gap/em_pm"``.
        unit: SI unit (``"m"``, ``"A"``, ``"m/s"``; ``"1"`` for codes and counts).
        description: what it measures, for humans.
        levels: for an enumerated channel (a sub-mode per axis), the name of each value 0, 1,
            ...; the simulator records an event ``level`` whenever such a channel changes.
        display: the unit people read it in (``"mm"``, ``"µm"``, ``"mA"``; ``twin.units``);
            empty: ``unit``. Plots and labels use it; every API stays SI.
    """

    name: str
    unit: str
    description: str
    levels: tuple[str, ...] = ()
    display: str = ""

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name, "unit": self.unit, "description": self.description,
            "display_unit": self.display_unit, "display_scale": self.display_scale,
        }
        if self.levels:
            out["levels"] = list(self.levels)
        return out


@dataclass(frozen=True)
class SettingSpec(_Displayed):
    """One adjustable number: a setpoint axis, a gain, a param or a disturbance input.

    Attributes:
        name: short name inside its group (``"z1"``, ``"k1"``).
        unit: SI unit of the value.
        minimum: smallest accepted value, in ``unit``.
        maximum: largest accepted value, in ``unit``.
        default: value at start and after a reset, in ``unit``.
        description: meaning and source (paper equation, table).
        kind: ``"float"``, or ``"bool"`` for switches stored as 0.0/1.0.
        display: the unit people type it in (``"mm"``); empty: ``unit``. The REST API stays SI.
        resolution: smallest meaningful increment, in ``unit`` (an input's step); 0: about
            1/10000 of the range.
    """

    name: str
    unit: str
    minimum: float
    maximum: float
    default: float
    description: str
    kind: SettingKind = "float"
    derived: bool = False
    """Computed by the rig from other settings (``Rig.complete_settings``): shown, never set,
    unless ``freed_by`` is on."""
    freed_by: str = ""
    """For a derived setting: the dotted name of a boolean setting of the same mode
    (``gains.free_references``) that, while on, makes it settable instead (the rig then keeps
    the value set); empty: always derived. ``derived_now`` applies the rule."""
    display: str = ""
    resolution: float = 0.0
    calibrated: bool = False
    """A param that is a physical constant of the plant as built (a mass, a charge, a null gap):
    the paper's value by default, the rig's own where a lab calibrated it (``maglev-twin fit``).
    It changes the plant only: the controller keeps the paper's design values, as the rig's own
    controller does."""

    @property
    def step(self) -> float:
        """Input step, in ``unit``: the resolution, else a power of ten near 1/10000 of the range."""
        if self.resolution > 0:
            return self.resolution
        span = self.maximum - self.minimum
        return 10.0 ** math.floor(math.log10(span / 1e4)) if span > 0 else 1.0

    def derived_now(self, values: Mapping[str, Any]) -> bool:
        """Whether this setting is derived (shown, refused as input) under the dotted settings
        ``values`` of its mode (``Settings.as_dict()``): ``derived`` unless ``freed_by`` is on there."""
        return self.derived and not (self.freed_by and bool(values.get(self.freed_by, False)))

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "unit": self.unit,
            "min": self.minimum,
            "max": self.maximum,
            "default": self.default,
            "description": self.description,
            "kind": self.kind,
            "derived": self.derived,
            "freed_by": self.freed_by,
            "display_unit": self.display_unit,
            "display_scale": self.display_scale,
            "step": self.step,
            "calibrated": self.calibrated,
        }


@dataclass(frozen=True)
class InjectionSpec(SettingSpec):
    """A fault injection: the switch ``inject.<name>`` (off by default) that makes a part of the
    rig fail (a coil open, a sensor dropped out) from the next tick until it is switched off or
    the twin is reset (``injection`` builds one).

    Attributes:
        reports: the fault or alarm names (``RigInfo.faults``, ``RigInfo.alarms``) of which the
            rig raises one at least, at the tick the injection takes effect (while its controller
            runs: a rig already tripped by a fault, or with its amplifiers off, reports that).
        label: what the part and its failure are called by people (``"EM coil open"``), for a
            checkbox or a list; the name stays the key everywhere else.
    """

    reports: tuple[str, ...] = ()
    label: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {**super().as_dict(), "default": bool(self.default), "reports": list(self.reports), "label": self.label or self.name}


def injection(name: str, label: str, description: str, *reports: str) -> InjectionSpec:
    """The switch ``inject.<name>`` (``label`` for people): a boolean, off by default, raising ``reports``."""
    return InjectionSpec(name, "1", 0.0, 1.0, 0.0, description, kind="bool", resolution=1.0, reports=reports, label=label)


@dataclass(frozen=True)
class FlagSpec:
    """One named fault or alarm: a bit of the ``fault`` or ``alarm`` channel.

    Faults latch until a reset (the amplifier trips); alarms are raised and cleared by the rig
    tick by tick (a saturated amplifier, a body resting on a stop). Bit ``k`` of the channel is
    the k-th flag of its tuple in ``RigInfo``.

    Attributes:
        name: short machine name (``"pm_dropped"``).
        text: what it means, for humans.
    """

    name: str
    text: str


@dataclass(frozen=True)
class ModeSpec:
    """A controller mode with its own setpoint axes and gains.

    Attributes:
        name: mode name used by ``PUT /twin/mode`` and ``--set mode=...``.
        description: what the mode does.
        setpoints: the setpoint axes commanded in this mode, with travel limits.
        gains: the controller gains of this mode, with their ranges.
        shares: name of another mode whose setpoints and gains this mode uses (LAMSTF's
            ``digital`` designs from the same omega/zeta as ``analog``); empty: its own.
        absent: channels that have no value in this mode (a body not on the rig): NaN.
        absent_inputs: disturbance inputs that act on a body this mode does not have: a
            disturbance naming one is refused (409), as a setpoint of another mode is.
    """

    name: str
    description: str
    setpoints: tuple[SettingSpec, ...]
    gains: tuple[SettingSpec, ...]
    shares: str = ""
    absent: tuple[str, ...] = ()
    absent_inputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        named = {**{f"setpoint.{s.name}": s for s in self.setpoints}, **{f"gains.{g.name}": g for g in self.gains}}
        for dotted, spec in named.items():
            switch = named.get(spec.freed_by) if spec.freed_by else None
            if spec.freed_by and not (spec.derived and switch is not None and switch.kind == "bool"):
                raise ValueError(f"{self.name}: {dotted} is freed by {spec.freed_by!r}: it must be derived and that a boolean of the mode")

    @property
    def settings_key(self) -> str:
        """Key of this mode's setpoints and gains in ``Settings`` (shared modes share one)."""
        return self.shares or self.name

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "setpoints": [s.as_dict() for s in self.setpoints],
            "gains": [g.as_dict() for g in self.gains],
            "shares": self.shares,
            "absent": list(self.absent),
            "absent_inputs": list(self.absent_inputs),
        }


@dataclass(frozen=True)
class RigInfo:
    """Everything a client needs to know about a rig to plot it and command it.

    Attributes:
        name: registry key (``"balls"``).
        title: human title.
        description: one paragraph on the rig and its paper.
        source: the paper it reproduces.
        tick_rate_hz: controller rate, Hz; one sample of every channel per tick.
        channels: published signals, in column order.
        modes: controller modes; the first is the default.
        params: model settings, applied at the next reset.
        disturbances: inputs a disturbance command may set (forces, N), for a duration.
        max_disturbance_s: longest accepted disturbance, s.
        injections: physical faults a command may inject (``inject.<name>``, booleans,
            ``InjectionSpec``): each makes a part fail from the next tick until it is switched
            off or the twin is reset, and is reported by one of ``faults`` or ``alarms``.
        faults: latching faults, bit k of the ``fault`` channel is ``faults[k]``.
        alarms: non-latching alarms, bit k of the ``alarm`` channel is ``alarms[k]``.
        max_speed: largest real-time speed factor the live twin accepts for this rig.
        version: the rig's model version: raised whenever a change to its physics, its
            controller or a default would change its samples. Recorded in every batch result,
            CSV header, MCAP file, state message and announcement, so that a log says which
            physics produced it.
    """

    name: str
    title: str
    description: str
    source: str
    tick_rate_hz: float
    channels: tuple[ChannelSpec, ...]
    modes: tuple[ModeSpec, ...]
    params: tuple[SettingSpec, ...]
    disturbances: tuple[SettingSpec, ...] = ()
    max_disturbance_s: float = 1.0
    injections: tuple[InjectionSpec, ...] = ()
    faults: tuple[FlagSpec, ...] = ()
    alarms: tuple[FlagSpec, ...] = ()
    max_speed: float = 100.0
    version: str = "1"
    _index: dict[str, int] = field(default_factory=dict, init=False, repr=False, compare=False)
    _units: dict[str, str] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._index.update({c.name: i for i, c in enumerate(self.channels)})
        self._units.update({c.name: c.unit for c in self.channels})
        for kind, flags in (("fault", self.faults), ("alarm", self.alarms)):
            if len(flags) > 52:  # a float64 channel holds 53 exact bits
                raise ValueError(f"{self.name}: at most 52 {kind} flags")

    @staticmethod
    def flag_names(flags: tuple[FlagSpec, ...], bits: float | int) -> list[str]:
        """Names of the flags set in ``bits`` (a ``fault`` or ``alarm`` channel value)."""
        value = int(bits)
        return [f.name for k, f in enumerate(flags) if value >> k & 1]

    @staticmethod
    def flag_bit(flags: tuple[FlagSpec, ...], name: str) -> int:
        """The bit value (1 << k) of flag ``name``."""
        return 1 << [f.name for f in flags].index(name)

    @property
    def dt_s(self) -> float:
        """Controller period, s."""
        return 1.0 / self.tick_rate_hz

    @property
    def default_mode(self) -> str:
        return self.modes[0].name

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    @property
    def units(self) -> dict[str, str]:
        """Channel name -> SI unit (one shared dict: do not modify)."""
        return self._units

    def channel_index(self, name: str) -> int:
        """Column of channel ``name`` in a sample block."""
        return self._index[name]

    def setting_spec(self, mode: str, group: str, name: str) -> SettingSpec | None:
        """The spec of ``setpoint.<name>`` or ``gains.<name>`` in ``mode`` (None if absent)."""
        specs = self.mode(mode).setpoints if group == "setpoint" else self.mode(mode).gains
        return next((s for s in specs if s.name == name), None)

    def mode(self, name: str) -> ModeSpec:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(name)

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modes)

    def as_dict(self) -> dict[str, Any]:
        """The catalog as plain JSON-able data (``GET /rigs``)."""
        return {
            "name": self.name,
            "title": self.title,
            "description": self.description,
            "source": self.source,
            "version": self.version,
            "tick_rate_hz": self.tick_rate_hz,
            "channels": [c.as_dict() for c in self.channels],
            "modes": [m.as_dict() for m in self.modes],
            "default_mode": self.default_mode,
            "params": [p.as_dict() for p in self.params],
            "disturbances": [d.as_dict() for d in self.disturbances],
            "max_disturbance_s": self.max_disturbance_s,
            "injections": [i.as_dict() for i in self.injections],
            "faults": [{"name": f.name, "text": f.text} for f in self.faults],
            "alarms": [{"name": f.name, "text": f.text} for f in self.alarms],
            "max_speed": self.max_speed,
        }
