"""Commands to a twin and their validation at the twin's edge.

A command is a small frozen dataclass. ``apply_command`` checks it against the rig's catalog and
the current settings and returns the new settings, or raises a ``TwinError`` naming the field
and changes nothing. The simulator applies accepted commands at the next tick boundary.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from twin.catalog import RigInfo, SettingSpec
from twin.errors import ConflictError, ValidationError


@dataclass(frozen=True)
class SetSetpoint:
    """New setpoints for some axes of the current mode, in the axes' units (m, rad)."""

    values: Mapping[str, float]


@dataclass(frozen=True)
class SetMode:
    """Switch the controller mode (each mode keeps its own setpoints and gains)."""

    mode: str


@dataclass(frozen=True)
class SetGains:
    """New values for some gains of the current mode, in the gains' units."""

    values: Mapping[str, float]


@dataclass(frozen=True)
class SetParams:
    """New model settings; they take effect at the next reset."""

    values: Mapping[str, float]


@dataclass(frozen=True)
class Disturb:
    """Apply disturbance inputs (forces, N) for ``duration_s`` seconds from the next tick."""

    values: Mapping[str, float]
    duration_s: float


@dataclass(frozen=True)
class Reset:
    """Return the plant and controller to their initial state; pending params take effect."""


Command = SetSetpoint | SetMode | SetGains | SetParams | Disturb | Reset


@dataclass(frozen=True)
class Settings:
    """Everything adjustable about a twin, at one instant.

    Attributes:
        mode: current controller mode.
        setpoints: per mode, axis name -> setpoint in the axis unit.
        gains: per mode, gain name -> value in the gain unit.
        params: param name -> value as it will be after the next reset.
        active_params: param name -> value in effect since the last reset.
    """

    mode: str
    setpoints: Mapping[str, Mapping[str, float]]
    gains: Mapping[str, Mapping[str, float]]
    params: Mapping[str, float]
    active_params: Mapping[str, float] = field(default_factory=dict)

    @property
    def setpoint(self) -> Mapping[str, float]:
        """Setpoints of the current mode."""
        return self.setpoints[self.mode]

    @property
    def gain(self) -> Mapping[str, float]:
        """Gains of the current mode."""
        return self.gains[self.mode]

    def as_dict(self) -> dict[str, Any]:
        """Current settings in the dotted vocabulary of DESIGN.md."""
        out: dict[str, Any] = {"mode": self.mode}
        out.update({f"setpoint.{k}": v for k, v in self.setpoint.items()})
        out.update({f"gains.{k}": v for k, v in self.gain.items()})
        out.update({f"params.{k}": v for k, v in self.active_params.items()})
        return out


def default_settings(info: RigInfo) -> Settings:
    """Settings of a freshly built twin: the paper's values from the catalog."""
    params = {p.name: p.default for p in info.params}
    return Settings(
        mode=info.default_mode,
        setpoints={m.name: {s.name: s.default for s in m.setpoints} for m in info.modes},
        gains={m.name: {g.name: g.default for g in m.gains} for m in info.modes},
        params=params,
        active_params=dict(params),
    )


def finite_number(field_name: str, value: Any) -> float:
    """``value`` as a finite float.

    Raises:
        ValidationError: not a number (bools and strings are not numbers), not finite, or an
            integer too large for a float.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValidationError(field_name, f"must be a number, got {type(value).__name__} {short_repr(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ValidationError(field_name, "must be finite, got an integer too large for a float") from None
    if not math.isfinite(number):
        raise ValidationError(field_name, f"must be finite, got {number}")
    return number


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages about user input."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def check_value(field_name: str, value: Any, spec: SettingSpec) -> float:
    """Check one number against its spec; return it as float.

    Raises:
        ValidationError: wrong type, not finite or outside ``[minimum, maximum]``.
    """
    if spec.kind == "bool":
        if isinstance(value, bool) or value in (0, 1):
            return float(value)
        raise ValidationError(field_name, f"must be true/false (or 1/0), got {short_repr(value)}")
    number = finite_number(field_name, value)
    if not spec.minimum <= number <= spec.maximum:
        raise ValidationError(
            field_name,
            f"{number:g} {spec.unit} is outside [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}",
        )
    return number


def _check_values(
    group: str,
    values: Any,
    specs: tuple[SettingSpec, ...],
    elsewhere: Mapping[str, str] | None = None,
) -> dict[str, float]:
    if not isinstance(values, Mapping) or not values:
        raise ValidationError(group, "expected a non-empty object of name: value")
    by_name = {s.name: s for s in specs}
    checked: dict[str, float] = {}
    for name, value in values.items():
        field_name = f"{group}.{name}"
        spec = by_name.get(name) if isinstance(name, str) else None
        if spec is None:
            if elsewhere and name in elsewhere:
                raise ConflictError(field_name, f"belongs to mode {elsewhere[name]!r}, not the current mode")
            known = ", ".join(sorted(by_name)) or "none"
            raise ValidationError(field_name, f"unknown name {short_repr(name)}; known: {known}")
        checked[name] = check_value(field_name, value, spec)
    return checked


def _other_modes(info: RigInfo, mode: str, attribute: str) -> dict[str, str]:
    return {s.name: m.name for m in info.modes if m.name != mode for s in getattr(m, attribute)}


def apply_command(info: RigInfo, settings: Settings, command: Command) -> Settings:
    """Validate ``command`` against the rig and return the settings it leads to.

    Reset and Disturb leave the settings as they are (the simulator acts on them) except that a
    reset makes the pending params active.

    Raises:
        ValidationError: the command is malformed (names the field).
        ConflictError: the command does not fit the current mode.
    """
    mode = info.mode(settings.mode)
    if isinstance(command, SetSetpoint):
        values = _check_values("setpoint", command.values, mode.setpoints, _other_modes(info, mode.name, "setpoints"))
        setpoints = {**settings.setpoints, mode.name: {**settings.setpoint, **values}}
        return replace(settings, setpoints=setpoints)
    if isinstance(command, SetGains):
        values = _check_values("gains", command.values, mode.gains, _other_modes(info, mode.name, "gains"))
        gains = {**settings.gains, mode.name: {**settings.gain, **values}}
        return replace(settings, gains=gains)
    if isinstance(command, SetMode):
        if not isinstance(command.mode, str) or command.mode not in info.mode_names:
            raise ValidationError("mode", f"unknown mode {short_repr(command.mode)}; known: {', '.join(info.mode_names)}")
        return replace(settings, mode=command.mode)
    if isinstance(command, SetParams):
        values = _check_values("params", command.values, info.params)
        return replace(settings, params={**settings.params, **values})
    if isinstance(command, Disturb):
        _check_values("disturbance", command.values, info.disturbances)
        duration = SettingSpec("duration_s", "s", 0.0, info.max_disturbance_s, 0.0, "")
        if check_value("disturbance.duration_s", command.duration_s, duration) <= 0.0:
            raise ValidationError("disturbance.duration_s", "must be positive")
        return settings
    if isinstance(command, Reset):
        return replace(settings, active_params=dict(settings.params))
    raise ValidationError("command", f"unknown command {command!r}")


SETTING_GROUPS = ("mode", "setpoint", "gains", "params")


def commands_from_settings(settings: Mapping[str, Any]) -> list[Command]:
    """Turn dotted settings (``{"gains.k1": 125, "mode": "indirect"}``) into commands.

    The order is params, mode, setpoints, gains, so that ``mode`` applies before the setpoints
    and gains that belong to it.

    Raises:
        ValidationError: a name outside the vocabulary.
    """
    groups: dict[str, dict[str, Any]] = {"params": {}, "setpoint": {}, "gains": {}}
    mode: Any = None
    for name, value in settings.items():
        group, _, short = str(name).partition(".")
        if name == "mode":
            mode = value
        elif group in groups and short:
            groups[group][short] = value
        else:
            raise ValidationError(
                str(name), "unknown setting; expected mode, setpoint.<axis>, gains.<name> or params.<name>"
            )
    commands: list[Command] = []
    if groups["params"]:
        commands.append(SetParams(groups["params"]))
    if mode is not None:
        commands.append(SetMode(mode))
    if groups["setpoint"]:
        commands.append(SetSetpoint(groups["setpoint"]))
    if groups["gains"]:
        commands.append(SetGains(groups["gains"]))
    return commands


def command_from_dict(data: Mapping[str, Any]) -> Command:
    """Parse one command of a schedule / API body: ``{"setpoint": {...}}``, ``{"mode": "x"}``,
    ``{"gains": {...}}``, ``{"params": {...}}``, ``{"disturbance": {..., "duration_s": s}}``,
    ``{"reset": true}``.

    Raises:
        ValidationError: not exactly one known command key.
    """
    keys = [k for k in data if k != "t"]
    if len(keys) != 1:
        raise ValidationError("command", f"expected exactly one of setpoint, mode, gains, params, disturbance, reset; got {keys}")
    kind = keys[0]
    value = data[kind]
    if kind == "setpoint":
        return SetSetpoint(value)
    if kind == "mode":
        return SetMode(value)
    if kind == "gains":
        return SetGains(value)
    if kind == "params":
        return SetParams(value)
    if kind == "disturbance":
        if not isinstance(value, Mapping):
            raise ValidationError("disturbance", "expected an object of input: value and duration_s")
        forces = {k: v for k, v in value.items() if k != "duration_s"}
        return Disturb(forces, value.get("duration_s", 0.0))
    if kind == "reset":
        return Reset()
    raise ValidationError(kind, "unknown command; expected setpoint, mode, gains, params, disturbance or reset")


def command_to_dict(command: Command) -> dict[str, Any]:
    """The inverse of ``command_from_dict`` (for events and schedules)."""
    if isinstance(command, SetSetpoint):
        return {"setpoint": dict(command.values)}
    if isinstance(command, SetMode):
        return {"mode": command.mode}
    if isinstance(command, SetGains):
        return {"gains": dict(command.values)}
    if isinstance(command, SetParams):
        return {"params": dict(command.values)}
    if isinstance(command, Disturb):
        return {"disturbance": {**command.values, "duration_s": command.duration_s}}
    return {"reset": True}
