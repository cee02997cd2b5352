"""Commands to a twin and their validation at the twin's edge.

A command is a small frozen dataclass. ``apply_command`` checks it against the rig's catalog and
the current settings and returns the new settings, or raises a ``TwinError`` naming the field
and changes nothing. The simulator applies accepted commands at the next tick boundary.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from twin.catalog import RigInfo, SettingSpec
from twin.errors import ConflictError, TwinError, ValidationError
from twin.frozen import FrozenMap, freeze
from twin.values import check_value, in_range, short_repr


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
class SetInjections:
    """Switch fault injections on or off (``RigInfo.injections``, booleans); they take effect at
    the next tick and a reset switches them all off."""

    values: Mapping[str, bool]


@dataclass(frozen=True)
class Disturb:
    """Apply disturbance inputs (forces, N) for ``duration_s`` seconds from the next tick."""

    values: Mapping[str, float]
    duration_s: float


@dataclass(frozen=True)
class Reset:
    """Return the plant and controller to their initial state; pending params take effect and
    every fault injection is switched off."""


Command = SetSetpoint | SetMode | SetGains | SetParams | SetInjections | Disturb | Reset


@dataclass(frozen=True)
class Settings:
    """Everything adjustable about a twin, at one instant: immutable and hashable, so that a
    rig can prepare derived data once per change of settings (``Rig.prepared``).

    Attributes:
        mode: current controller mode.
        setpoints: per mode, axis name -> setpoint in the axis unit (modes that share their
            settings hold the same values).
        gains: per mode, gain name -> value in the gain unit.
        params: param name -> value as it will be after the next reset.
        active_params: param name -> value in effect since the last reset.
        inject: injection name -> on (True) or off, in effect now (``RigInfo.injections``; a
            name missing is off).
    """

    mode: str
    setpoints: Mapping[str, Mapping[str, float]]
    gains: Mapping[str, Mapping[str, float]]
    params: Mapping[str, float]
    active_params: Mapping[str, float] = field(default_factory=FrozenMap)
    inject: Mapping[str, bool] = field(default_factory=FrozenMap)

    def __post_init__(self) -> None:
        for name in ("setpoints", "gains", "params", "active_params", "inject"):
            object.__setattr__(self, name, freeze(getattr(self, name)))

    @property
    def setpoint(self) -> Mapping[str, float]:
        """Setpoints of the current mode."""
        return self.setpoints[self.mode]

    @property
    def gain(self) -> Mapping[str, float]:
        """Gains of the current mode."""
        return self.gains[self.mode]

    def as_dict(self) -> dict[str, Any]:
        """Current settings as dotted names (``setpoint.z1``, ``gains.k1``, ``params.m1_kg``, ``mode``)."""
        out: dict[str, Any] = {"mode": self.mode}
        out.update({f"setpoint.{k}": v for k, v in self.setpoint.items()})
        out.update({f"gains.{k}": v for k, v in self.gain.items()})
        out.update({f"params.{k}": v for k, v in self.active_params.items()})
        out.update({f"inject.{k}": v for k, v in self.inject.items()})
        return out

    def injected(self, name: str) -> bool:
        """Whether the fault injection ``name`` is on."""
        return bool(self.inject.get(name, False))


class SettingsRig(Protocol):
    """What command validation needs of a rig (``twin.rig.Rig`` provides it)."""

    info: RigInfo

    def complete_settings(self, settings: Settings, changed: frozenset[str], check: bool = True) -> Settings: ...


ALL_CHANGED = frozenset({"*"})
"""``changed`` for a rig's ``complete_settings`` when every setting is new (defaults, reset)."""


def no_injections(info: RigInfo) -> dict[str, bool]:
    """Every fault injection of the rig, off (the defaults, and what a reset leaves)."""
    return {i.name: False for i in info.injections}


def default_settings(rig: SettingsRig) -> Settings:
    """Settings of a freshly built twin: the paper's values from the catalog, with the
    rig's derived settings computed from them. Computed once per rig (both are immutable:
    the catalog and the rig's params), since every Simulator and Schedule starts from them."""
    cached = getattr(rig, "_default_settings", None)
    if cached is None:
        cached = _default_settings(rig)
        try:
            rig._default_settings = cached  # type: ignore[attr-defined]
        except AttributeError:  # a rig with __slots__: computed every time
            pass
    return cached


def _default_settings(rig: SettingsRig) -> Settings:
    info = rig.info
    params = {p.name: p.default for p in info.params}
    settings = Settings(
        mode=info.default_mode,
        setpoints={m.name: {s.name: s.default for s in m.setpoints} for m in info.modes},
        gains={m.name: {g.name: g.default for g in m.gains} for m in info.modes},
        params=params,
        active_params=dict(params),
        inject=no_injections(info),
    )
    for mode in info.modes:  # each mode's derived settings, whichever mode starts
        settings = rig.complete_settings(replace(settings, mode=mode.name), ALL_CHANGED)
    return replace(settings, mode=info.default_mode)


def _no_other_rigs(_group: str, _name: str) -> list[str]:
    return []


rigs_defining: Callable[[str, str], list[str]] = _no_other_rigs
"""``(group, name) -> the rigs whose catalog has it`` (group ``mode``: the rigs with a mode of that
name): set by the rig registry (``twin.rigs``), which imports this module, so that a name of
another rig is told from one no rig has: the first fits after a rig switch (409), the second is
invalid (422)."""


def _check_values(
    group: str,
    values: Any,
    specs: tuple[SettingSpec, ...],
    elsewhere: Mapping[str, list[tuple[str, SettingSpec]]] | None = None,
) -> dict[str, float]:
    """``values`` checked against ``specs``; ``elsewhere``: the other modes' specs by name. A name
    that another mode or rig has, or a value that only another mode takes, is a conflict, 409: it
    fits after a switch; any other is invalid, 422."""
    if not isinstance(values, Mapping) or not values:
        raise ValidationError(group, "expected a non-empty object of name: value")
    by_name = {s.name: s for s in specs}
    checked: dict[str, float] = {}
    for name, value in values.items():
        field_name = f"{group}.{name}"
        spec = by_name.get(name) if isinstance(name, str) else None
        if spec is None:
            if elsewhere and name in elsewhere:
                raise ConflictError(field_name, f"belongs to mode {elsewhere[name][0][0]!r}, not the current mode")
            if isinstance(name, str) and (rigs := rigs_defining(group, name)):
                raise _of_other_rigs(field_name, "a setting", rigs)
            known = ", ".join(sorted(by_name)) or "none"
            raise ValidationError(field_name, f"unknown name {short_repr(name)}; known: {known}")
        try:
            checked[name] = check_value(field_name, value, spec)
        except ValidationError as error:
            fits = [mode for mode, other in (elsewhere or {}).get(name, ()) if in_range(value, other)]
            if fits:
                raise ConflictError(field_name, f"{error.message} in the current mode; mode {fits[0]!r} allows it") from None
            raise
    return checked


def _of_other_rigs(field_name: str, what: str, rigs: list[str]) -> ConflictError:
    return ConflictError(field_name, f"{what} of rig {' and '.join(map(repr, rigs))}, not of this twin's rig (PUT /api/twin/rig switches)")


def refuse_derived(field_name: str, spec: SettingSpec, values: Mapping[str, Any], error: type[TwinError] = ConflictError) -> None:
    """Refuse setting ``spec`` if it is derived under the dotted settings ``values`` of its mode
    (``SettingSpec.derived_now``: the settings the command leads to, so that a switch set in the
    same command counts).

    Raises:
        ConflictError (or ``error``): naming ``field_name``, and the switch that frees it if any.
    """
    if spec.derived_now(values):
        freed = f"; settable while {spec.freed_by} is on" if spec.freed_by else ""
        raise error(field_name, f"is derived by the rig, not set: {spec.description}{freed}")


def _set_mode_group(rig: SettingsRig, settings: Settings, attribute: str, group: str, values: Any) -> tuple[Settings, dict[str, float]]:
    """``settings`` with the current mode's ``group`` (setpoint, gains) set to ``values``, checked
    field by field; a setting derived in the settings this leads to is refused."""
    info = rig.info
    mode = info.mode(settings.mode)
    specs = getattr(mode, attribute)
    checked = _check_values(group, values, specs, _other_modes(info, mode.name, attribute))
    table = settings.setpoints if attribute == "setpoints" else settings.gains
    new = replace(settings, **{attribute: _set_group(info, table, mode.name, checked)})
    after = new.as_dict()
    by_name = {s.name: s for s in specs}
    for name in checked:
        refuse_derived(f"{group}.{name}", by_name[name], after)
    return new, checked


def _other_modes(info: RigInfo, mode: str, attribute: str) -> dict[str, list[tuple[str, SettingSpec]]]:
    """The specs of ``attribute`` (setpoints, gains) of every mode but ``mode``, by name: (mode, spec)."""
    others: dict[str, list[tuple[str, SettingSpec]]] = {}
    for other in info.modes:
        if other.name != mode:
            for spec in getattr(other, attribute):
                others.setdefault(spec.name, []).append((other.name, spec))
    return others


def _set_group(info: RigInfo, table: Mapping[str, Mapping[str, float]], mode: str, values: Mapping[str, float]) -> dict:
    """``table`` with ``values`` merged into ``mode``'s entry and every mode sharing it."""
    key = info.mode(mode).settings_key
    merged = {**table[mode], **values}
    return {**table, **{m.name: merged for m in info.modes if m.settings_key == key}}


def apply_command(rig: SettingsRig, settings: Settings, command: Command, *, check: bool = True) -> Settings:
    """Validate ``command`` against the rig and return the settings it leads to.

    Each field is checked against the catalog, then the rig completes the result (derived
    settings, cross-field checks: ``Rig.complete_settings``; ``check=False`` derives without
    the cross-field checks, for a step inside ``apply_commands``). Reset and Disturb leave the
    settings as they are (the simulator acts on them) except that a reset makes the pending
    params active.

    Raises:
        ValidationError: the command is malformed (names the field).
        ConflictError: the command does not fit the current mode, sets a derived setting, or
            leads to settings the rig cannot hold (names the field).
    """
    info = rig.info
    mode = info.mode(settings.mode)
    if isinstance(command, (SetSetpoint, SetGains)):
        attribute, group = ("setpoints", "setpoint") if isinstance(command, SetSetpoint) else ("gains", "gains")
        new, values = _set_mode_group(rig, settings, attribute, group, command.values)
        return rig.complete_settings(new, frozenset(f"{group}.{k}" for k in values), check)
    if isinstance(command, SetMode):
        if not isinstance(command.mode, str) or command.mode not in info.mode_names:
            if isinstance(command.mode, str) and (rigs := rigs_defining("mode", command.mode)):
                raise _of_other_rigs("mode", "a mode", rigs)
            raise ValidationError("mode", f"unknown mode {short_repr(command.mode)}; known: {', '.join(info.mode_names)}")
        return rig.complete_settings(replace(settings, mode=command.mode), frozenset({"mode"}), check)
    if isinstance(command, SetParams):
        values = _check_values("params", command.values, info.params)
        new = replace(settings, params={**settings.params, **values})
        return rig.complete_settings(new, frozenset(f"params.{k}" for k in values), check)
    if isinstance(command, SetInjections):
        values = {k: bool(v) for k, v in _check_values("inject", command.values, info.injections).items()}
        new = replace(settings, inject={**settings.inject, **values})
        return rig.complete_settings(new, frozenset(f"inject.{k}" for k in values), check)
    if isinstance(command, Disturb):
        _check_values("disturbance", command.values, info.disturbances)
        for name in command.values:
            if name in mode.absent_inputs:
                raise ConflictError(f"disturbance.{name}", f"acts on a body mode {mode.name!r} does not have")
        duration = SettingSpec("duration_s", "s", 0.0, info.max_disturbance_s, 0.0, "")
        if check_value("disturbance.duration_s", command.duration_s, duration) <= 0.0:
            raise ValidationError("disturbance.duration_s", "must be positive")
        return settings
    if isinstance(command, Reset):  # derived settings may follow the params made active
        new = replace(settings, active_params=settings.params, inject=no_injections(info))
        return rig.complete_settings(new, frozenset({"reset"}))
    raise ValidationError("command", f"unknown command {command!r}")


def apply_commands(rig: SettingsRig, settings: Settings, commands: list[Command]) -> list[Settings]:
    """Apply ``commands`` as one unit (``PATCH /twin/settings``, ``--set``, a schedule's initial
    settings): each field is validated as it comes, the rig's cross-field checks run once on the
    result, so the order of the fields does not matter. Returns the settings after each command.

    Raises:
        ValidationError, ConflictError: as ``apply_command``; the unit is refused as a whole.
    """
    steps, changed = [], set()
    for command in commands:
        settings = apply_command(rig, settings, command, check=False)
        steps.append(settings)
        changed |= {f"{group}.{k}" if k else group for group, k in command_fields(command)}
    if steps:
        steps[-1] = rig.complete_settings(steps[-1], frozenset(changed), True)
    return steps


def command_fields(command: Command) -> list[tuple[str, str]]:
    """(group, name) of the settings a command sets (``("mode", "")`` for a mode switch)."""
    if isinstance(command, SetMode):
        return [("mode", "")]
    groups = {SetSetpoint: "setpoint", SetGains: "gains", SetParams: "params", SetInjections: "inject"}
    group = groups.get(type(command))
    return [(group, k) for k in command.values] if group and isinstance(command.values, Mapping) else []


def commands_from_settings(settings: Mapping[str, Any]) -> list[Command]:
    """Turn dotted settings (``{"gains.k1": 125, "mode": "indirect"}``) into commands.

    The order is params, mode, gains, setpoints, injections, so that ``mode`` applies before the
    setpoints and gains that belong to it, and a switch among the gains that frees a derived
    setpoint (``SettingSpec.freed_by``) applies before that setpoint.

    Raises:
        ValidationError: a name outside the vocabulary.
    """
    groups: dict[str, dict[str, Any]] = {"params": {}, "setpoint": {}, "gains": {}, "inject": {}}
    for name, value in settings.items():
        group, _, short = str(name).partition(".")
        if name == "mode":
            continue  # a command of its own, below
        if group in groups and short:
            groups[group][short] = value
        else:
            raise ValidationError(
                str(name), "unknown setting; expected mode, setpoint.<axis>, gains.<name>, params.<name> or inject.<name>"
            )
    commands: list[Command] = []
    if groups["params"]:
        commands.append(SetParams(groups["params"]))
    if "mode" in settings:  # {"mode": null} too: SetMode refuses it, naming the field
        commands.append(SetMode(settings["mode"]))
    if groups["gains"]:
        commands.append(SetGains(groups["gains"]))
    if groups["setpoint"]:
        commands.append(SetSetpoint(groups["setpoint"]))
    if groups["inject"]:
        commands.append(SetInjections(groups["inject"]))
    return commands


@dataclass(frozen=True)
class CommandKind:
    """One kind of command a user sends a live twin: how REST carries it and who checks it.

    Attributes:
        kind: the name (``command_from_dict``'s key, the dashboard's and ``LocalLink``'s kind).
        method: REST method of its route.
        path: REST path under ``/api``.
        body_key: the JSON body is ``{body_key: value}``; None: the value is the body itself
            (an object of names), or there is no body (``reset``).
        twin: checked and applied by the simulator (``command_from_dict``); False: a runtime
            command (run state, stepping, the rig).
    """

    kind: str
    method: str
    path: str
    body_key: str | None
    twin: bool = True


COMMAND_KINDS: dict[str, CommandKind] = {kind.kind: kind for kind in (
    CommandKind("setpoint", "PUT", "/twin/setpoint", None),
    CommandKind("mode", "PUT", "/twin/mode", "mode"),
    CommandKind("gains", "PATCH", "/twin/gains", None),
    CommandKind("params", "PATCH", "/twin/params", None),
    CommandKind("inject", "PATCH", "/twin/inject", None),
    CommandKind("disturbance", "POST", "/twin/disturbance", None),
    CommandKind("reset", "POST", "/twin/reset", None),
    CommandKind("run", "PUT", "/twin/run", None, twin=False),
    CommandKind("step", "POST", "/twin/step", "ticks", twin=False),
    CommandKind("rig", "PUT", "/twin/rig", "rig", twin=False),
    CommandKind("rewind", "POST", "/twin/rewind", None, twin=False),
)}
"""The one table of command kinds: the REST API's write routes, the dashboard's links and the
schedule parser (``command_from_dict``) all follow it."""
TWIN_COMMAND_KINDS = tuple(k for k, spec in COMMAND_KINDS.items() if spec.twin)
"""The kinds ``command_from_dict`` parses, in the table's order."""


def command_from_dict(data: Mapping[str, Any]) -> Command:
    """Parse one command of a schedule / API body: ``{"setpoint": {...}}``, ``{"mode": "x"}``,
    ``{"gains": {...}}``, ``{"params": {...}}``, ``{"inject": {"coil_open": true}}``,
    ``{"disturbance": {..., "duration_s": s}}``, ``{"reset": true}``.

    Raises:
        ValidationError: not exactly one known command key.
    """
    keys = [k for k in data if k != "t"]
    if len(keys) != 1:
        raise ValidationError("command", f"expected exactly one of {', '.join(TWIN_COMMAND_KINDS)}; got {keys}")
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
    if kind == "inject":
        return SetInjections(value)
    if kind == "disturbance":
        if not isinstance(value, Mapping):
            raise ValidationError("disturbance", "expected an object of input: value and duration_s")
        forces = {k: v for k, v in value.items() if k != "duration_s"}
        return Disturb(forces, value.get("duration_s", 0.0))
    if kind == "reset":
        return Reset()
    raise ValidationError(kind, f"unknown command; expected {', '.join(TWIN_COMMAND_KINDS[:-1])} or {TWIN_COMMAND_KINDS[-1]}")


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
    if isinstance(command, SetInjections):
        return {"inject": dict(command.values)}
    if isinstance(command, Disturb):
        return {"disturbance": {**command.values, "duration_s": command.duration_s}}
    return {"reset": True}
