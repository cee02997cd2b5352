"""OpenAPI request-body schemas generated from the rig catalogs (``GET /api/rigs``).

The twin validates every body itself against the same catalogs (``twin.commands``), with
messages that name the field; these schemas tell clients (Swagger UI, generated clients, API
fuzzers) what it accepts: which names exist on which rig and mode, their types, SI units and
ranges. A name belongs to the active rig's current mode or the request gets 409; a value
outside that mode's range (narrower than the union a schema can state) gets 422.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache
from typing import Any

from twin.catalog import RigInfo, SettingSpec
from twin.rigs import RIGS, make_rig


@cache
def catalogs() -> tuple[RigInfo, ...]:
    """Every rig's catalog, in registry order; built once: every schema below reads them all, and
    an app builds a dozen schemas."""
    return tuple(make_rig(name).info for name in RIGS)


def _union(entries: list[tuple[str, SettingSpec]]) -> dict[str, Any]:
    """One property for a name that several rigs or modes define (``where``: rig/mode)."""
    specs = [s for _, s in entries]
    def derived(s: SettingSpec) -> str:
        return (f" (derived, read-only unless {s.freed_by} is on)" if s.freed_by else " (derived, read-only)") if s.derived else ""

    where = "; ".join(f"{w}: {s.minimum:g}..{s.maximum:g} {s.unit}{derived(s)}" for w, s in entries)
    description = f"{specs[0].description}. Where: {where}"
    if all(s.kind == "bool" for s in specs):
        return {"type": "boolean", "description": description}
    return {"type": "number", "minimum": min(s.minimum for s in specs), "maximum": max(s.maximum for s in specs), "description": description}


def _object(named: dict[str, list[tuple[str, SettingSpec]]], description: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    properties = {name: _union(entries) for name, entries in sorted(named.items())}
    return {"type": "object", "properties": {**properties, **(extra or {})}, "additionalProperties": False, "minProperties": 1,
            "description": description}


def _collect(items: Iterable[tuple[str, SettingSpec]]) -> dict[str, list[tuple[str, SettingSpec]]]:
    named: dict[str, list[tuple[str, SettingSpec]]] = {}
    for where, spec in items:
        named.setdefault(spec.name, []).append((where, spec))
    return named


def group_items(group: str) -> list[tuple[str, SettingSpec]]:
    """(rig/mode, spec) of every setting of ``group`` (setpoint, gains, params, inject, disturbance)."""
    out = []
    for info in catalogs():
        if group in ("setpoint", "gains"):
            for mode in info.modes:
                for spec in mode.setpoints if group == "setpoint" else mode.gains:
                    out.append((f"{info.name}/{mode.name}", spec))
        else:
            specs = {"params": info.params, "inject": info.injections, "disturbance": info.disturbances}[group]
            out += [(info.name, spec) for spec in specs]
    return out


def setpoint_schema() -> dict[str, Any]:
    return _object(_collect(group_items("setpoint")), "axis: setpoint, SI (m, rad); the axes of the current rig and mode")


def gains_schema() -> dict[str, Any]:
    return _object(_collect(group_items("gains")), "gain: value, in its unit; the gains of the current rig and mode")


def params_schema() -> dict[str, Any]:
    return _object(_collect(group_items("params")), "param: value; applies at the next reset")


def injections_schema() -> dict[str, Any]:
    return _object(_collect(group_items("inject")), "injection: true (the part fails from the next tick) or false (repaired)")


def disturbance_schema() -> dict[str, Any]:
    longest = max(info.max_disturbance_s for info in catalogs())
    duration = {"duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": longest, "description": "how long the forces act, s"}}
    schema = _object(_collect(group_items("disturbance")), "input: force (N) or torque (N m) of the current rig, for duration_s", duration)
    schema["required"] = ["duration_s"]
    schema["minProperties"] = 2
    return schema


def dotted_settings_schema() -> dict[str, Any]:
    """``PATCH /twin/settings``: ``mode`` and ``<group>.<name>`` keys, all or nothing."""
    named: dict[str, list[tuple[str, SettingSpec]]] = {}
    for group, prefix in (("setpoint", "setpoint"), ("gains", "gains"), ("params", "params"), ("inject", "inject")):
        for name, entries in _collect(group_items(group)).items():
            named[f"{prefix}.{name}"] = entries
    modes = sorted({m.name for info in catalogs() for m in info.modes})
    mode = {"mode": {"type": "string", "enum": modes, "description": "controller mode of the current rig"}}
    return _object(named, "dotted settings applied together, or none of them", mode)


def command_schema() -> dict[str, Any]:
    """One timed command of a schedule: ``t`` (s) and exactly one command."""
    one_of = [
        {"properties": {"setpoint": setpoint_schema()}, "required": ["setpoint"]},
        {"properties": {"mode": {"type": "string", "enum": sorted({m.name for i in catalogs() for m in i.modes})}}, "required": ["mode"]},
        {"properties": {"gains": gains_schema()}, "required": ["gains"]},
        {"properties": {"params": params_schema()}, "required": ["params"]},
        {"properties": {"inject": injections_schema()}, "required": ["inject"]},
        {"properties": {"disturbance": disturbance_schema()}, "required": ["disturbance"]},
        {"properties": {"reset": {"type": "boolean", "enum": [True]}}, "required": ["reset"]},
    ]
    return {"type": "object", "properties": {"t": {"type": "number", "minimum": 0, "description": "when, s from the start"}},
            "required": ["t"], "oneOf": one_of, "minProperties": 2, "maxProperties": 2}


def schedule_schema(max_duration_s: float, max_commands: int) -> dict[str, Any]:
    """A schedule (``twin/schedule.py``): ``POST /experiments``."""
    return {
        "type": "object", "additionalProperties": False, "required": ["rig"],
        "properties": {
            "rig": {"type": "string", "enum": list(RIGS)},
            "seed": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1, "description": "noise seed"},
            "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": max_duration_s, "description": "simulated length, s"},
            "settings": dotted_settings_schema() | {"minProperties": 0},
            "commands": {"type": "array", "items": command_schema(), "maxItems": max_commands},
            "controller": {
                "type": "object", "additionalProperties": False, "required": ["connect"],
                "description": "mode external: run in lock-step with an external controller (server/tools/controller.py) reached at this zenoh endpoint",
                "properties": {
                    "connect": {"type": "string", "description": "zenoh endpoint of the controller or a router, e.g. tcp/127.0.0.1:7450"},
                    "twin_id": {"type": "string", "pattern": r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
                                "description": "the io keys' twin id: maglev/<twin_id>/io/..."},
                    "timeout_s": {"type": "number", "minimum": 0.01, "maximum": 60, "description": "no reply for this long: the controller is lost, s"},
                    "wait_s": {"type": "number", "minimum": 0, "maximum": 60, "description": "how long to wait for the controller to subscribe, s"},
                },
            },
        },
        "description": "a timed command schedule, run faster than real time on its own twin",
    }


def sweep_schema(max_points: int) -> dict[str, Any]:
    """A sweep spec (``twin/sweep.py``): ``POST /sweeps``."""
    axis = {"oneOf": [{"type": "string", "pattern": r"^[^:]+:[^:]+:\d+$", "description": "lo:hi:n"},
                      {"type": "array", "items": {"type": "number"}, "minItems": 1}]}
    dotted = {"type": "object", "additionalProperties": {"type": ["number", "boolean", "string"]}}
    return {
        "type": "object", "additionalProperties": False, "required": ["rig"],
        "properties": {
            "rig": {"type": "string", "enum": list(RIGS)},
            "seed": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
            "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": 3600},
            "settings": dotted_settings_schema() | {"minProperties": 0},
            "commands": {"type": "array", "items": command_schema()},
            "grid": {"type": "object", "additionalProperties": axis, "description": f"dotted setting: axis; at most {max_points:,} points in all"},
            "points": {"type": "array", "items": dotted},
            "random": {"type": "object", "required": ["n", "ranges"], "properties": {
                "n": {"type": "integer", "minimum": 1}, "seed": {"type": "integer", "minimum": 0},
                "ranges": {"type": "object", "additionalProperties": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}}},
            "analyze": {"type": "boolean"},
        },
        "description": "a grid, list or random samples of settings; one batch run and one row of metrics per point",
    }


def body(schema: dict[str, Any], example: Any = None) -> dict[str, Any]:
    """``openapi_extra`` that declares ``schema`` (and an example) as a route's JSON request body."""
    content: dict[str, Any] = {"schema": schema, **({"example": example} if example is not None else {})}
    return {"requestBody": {"required": True, "content": {"application/json": content}}}


__all__ = ["body", "schedule_schema", "sweep_schema", "command_schema", "setpoint_schema", "injections_schema", "gains_schema", "params_schema",
           "disturbance_schema", "dotted_settings_schema", "catalogs"]
