"""OpenAPI request-body schemas generated from the rig catalogs (``GET /api/rigs``).

The twin validates every body itself against the same catalogs (``twin.commands``), with
messages that name the field; these schemas tell clients (Swagger UI, generated clients, API
fuzzers) what it accepts: which names exist on which rig and mode, their types, SI units and
ranges. A name belongs to the active rig's current mode or the request gets 409; a value
outside that mode's range (narrower than the union a schema can state) gets 422.
"""

from __future__ import annotations

import copy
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
    if all(s.kind == "bool" for s in specs):  # 1 and 0 too: the settings the twin reports give switches so
        return {"enum": [False, True, 0, 1], "description": description}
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


Rigs = tuple[RigInfo, ...]
"""The rigs a schema describes: one live twin's rig (``rig_openapi``), or all of them."""


def group_items(group: str, rigs: Rigs | None = None) -> list[tuple[str, SettingSpec]]:
    """(rig/mode, spec) of every setting of ``group`` (setpoint, gains, params, inject, disturbance)
    of ``rigs`` (default: every rig)."""
    out = []
    for info in rigs or catalogs():
        if group in ("setpoint", "gains"):
            for mode in info.modes:
                for spec in mode.setpoints if group == "setpoint" else mode.gains:
                    out.append((f"{info.name}/{mode.name}", spec))
        else:
            specs = {"params": info.params, "inject": info.injections, "disturbance": info.disturbances}[group]
            out += [(info.name, spec) for spec in specs]
    return out


def setpoint_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    return _object(_collect(group_items("setpoint", rigs)), "axis: setpoint, SI (m, rad); the axes of the current rig and mode")


def gains_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    return _object(_collect(group_items("gains", rigs)), "gain: value, in its unit; the gains of the current rig and mode")


def params_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    return _object(_collect(group_items("params", rigs)), "param: value; applies at the next reset")


def injections_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    return _object(_collect(group_items("inject", rigs)), "injection: true (the part fails from the next tick) or false (repaired)")


def disturbance_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    longest = max(info.max_disturbance_s for info in rigs or catalogs())
    duration = {"duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": longest, "description": "how long the forces act, s"}}
    schema = _object(_collect(group_items("disturbance", rigs)), "input: force (N) or torque (N m) of the current rig, for duration_s", duration)
    schema["required"] = ["duration_s"]
    schema["minProperties"] = 2
    return schema


def mode_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    """A controller mode's name: one of ``rigs``'."""
    return {"type": "string", "enum": sorted({m.name for info in rigs or catalogs() for m in info.modes}),
            "description": "controller mode of the current rig"}


def dotted_settings_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    """``PATCH /twin/settings``: ``mode`` and ``<group>.<name>`` keys, all or nothing."""
    named: dict[str, list[tuple[str, SettingSpec]]] = {}
    for group, prefix in (("setpoint", "setpoint"), ("gains", "gains"), ("params", "params"), ("inject", "inject")):
        for name, entries in _collect(group_items(group, rigs)).items():
            named[f"{prefix}.{name}"] = entries
    return _object(named, "dotted settings applied together, or none of them", {"mode": mode_schema(rigs)})


def command_schema(rigs: Rigs | None = None) -> dict[str, Any]:
    """One timed command of a schedule: ``t`` (s) and exactly one command."""
    one_of = [
        {"properties": {"setpoint": setpoint_schema(rigs)}, "required": ["setpoint"]},
        {"properties": {"mode": mode_schema(rigs)}, "required": ["mode"]},
        {"properties": {"gains": gains_schema(rigs)}, "required": ["gains"]},
        {"properties": {"params": params_schema(rigs)}, "required": ["params"]},
        {"properties": {"inject": injections_schema(rigs)}, "required": ["inject"]},
        {"properties": {"disturbance": disturbance_schema(rigs)}, "required": ["disturbance"]},
        {"properties": {"reset": {"type": "boolean", "enum": [True]}}, "required": ["reset"]},
    ]
    return {"type": "object", "properties": {"t": {"type": "number", "minimum": 0, "description": "when, s from the start"}},
            "required": ["t"], "oneOf": one_of, "minProperties": 2, "maxProperties": 2}


def _dotted_values(rigs: Rigs) -> dict[str, dict[str, Any]]:
    """Each dotted setting of ``rigs`` (``mode``, ``gains.k1``, ...): the schema of its value."""
    return dict(dotted_settings_schema(rigs)["properties"])


def schedule_schema(max_duration_s: float, max_commands: int) -> dict[str, Any]:
    """A schedule (``twin/schedule.py``): ``POST /experiments``. Any twin runs a schedule of any
    rig, so this is one branch per rig, each with that rig's names and ranges."""
    return {"oneOf": [_schedule_of(info, max_duration_s, max_commands) for info in catalogs()],
            "description": "a timed command schedule, run faster than real time on its own twin"}


def _schedule_of(info: RigInfo, max_duration_s: float, max_commands: int) -> dict[str, Any]:
    rigs = (info,)
    return {
        "type": "object", "additionalProperties": False, "required": ["rig", "duration_s"],
        "properties": {
            "rig": {"type": "string", "enum": [info.name]},
            "seed": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1, "description": "noise seed"},
            "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": max_duration_s, "description": "simulated length, s"},
            "settings": dotted_settings_schema(rigs) | {"minProperties": 0},
            "commands": {"type": "array", "items": command_schema(rigs), "maxItems": max_commands},
            "controller": {
                "type": "object", "additionalProperties": False, "required": ["connect"],
                "description": "mode external: run in lock-step with an external controller (server/tools/controller.py) reached at this zenoh endpoint",
                "properties": {
                    "connect": {"type": "string", "pattern": r"^[^/\s]+/\S+$",
                                "description": "zenoh endpoint of the controller or a router, e.g. tcp/127.0.0.1:7450"},
                    "twin_id": {"type": "string", "pattern": r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
                                "description": "the io keys' twin id: maglev/<twin_id>/io/..."},
                    "timeout_s": {"type": "number", "minimum": 0.01, "maximum": 60, "description": "no reply for this long: the controller is lost, s"},
                    "wait_s": {"type": "number", "minimum": 0, "maximum": 60, "description": "how long to wait for the controller to subscribe, s"},
                },
            },
        },
    }


NUMBER = r"-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][-+]?[0-9]+)?"
"""A JSON number, as a grid axis's ``lo:hi:n`` writes its ends."""


def sweep_schema(max_points: int) -> dict[str, Any]:
    """A sweep spec (``twin/sweep.py``): ``POST /sweeps``, one branch per rig as for schedules.
    What a schema cannot say: the grid's axes multiply to at most ``max_points``, and the ends of
    a ``lo:hi:n`` axis lie inside the setting's range (the twin checks both: 422 naming the axis)."""
    return {"oneOf": [_sweep_of(info, max_points) for info in catalogs()],
            "description": "a grid, list or random samples of settings; one batch run and one row of metrics per point"}


def _sweep_of(info: RigInfo, max_points: int) -> dict[str, Any]:
    rigs = (info,)
    values = _dotted_values(rigs)
    numeric = {name: v for name, v in values.items() if v.get("type") == "number"}

    def axis(value: dict[str, Any]) -> dict[str, Any]:  # a grid's axes are numbers
        return {"oneOf": [{"type": "string", "pattern": f"^{NUMBER}:{NUMBER}:[1-9][0-9]*$", "description": "lo:hi:n, the ends inside the range"},
                          {"type": "array", "items": value, "minItems": 1}]}

    def each(schema_of: Any, names: dict[str, dict[str, Any]], **extra: Any) -> dict[str, Any]:
        return {"type": "object", "properties": {n: schema_of(v) for n, v in names.items()}, "additionalProperties": False, **extra}

    pair = lambda v: {"type": "array", "items": v, "minItems": 2, "maxItems": 2}  # noqa: E731
    return {
        "type": "object", "additionalProperties": False, "required": ["rig", "duration_s"],
        "properties": {
            "rig": {"type": "string", "enum": [info.name]},
            "seed": {"type": "integer", "minimum": 0, "maximum": 2**32 - 1},
            "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": 3600},
            "settings": dotted_settings_schema(rigs) | {"minProperties": 0},
            "commands": {"type": "array", "items": command_schema(rigs)},
            "grid": each(axis, numeric, minProperties=1, description=f"dotted setting: axis; at most {max_points:,} points in all"),
            "points": {"type": "array", "items": each(lambda v: v, values, minProperties=1), "minItems": 1},
            "random": {"type": "object", "required": ["n", "ranges"], "additionalProperties": False, "properties": {
                "n": {"type": "integer", "minimum": 1, "maximum": max_points}, "seed": {"type": "integer", "minimum": 0},
                "ranges": each(pair, numeric, minProperties=1)}},
            "analyze": {"type": "boolean"},
        },
        "anyOf": [{"required": ["grid"]}, {"required": ["points"]}, {"required": ["random"]}],
    }


def _settable(specs: Iterable[SettingSpec]) -> SettingSpec | None:
    return next((s for s in specs if not s.derived and s.kind == "float"), None)


def examples(info: RigInfo) -> dict[str, Any]:
    """A request body that ``info``'s twin accepts, per body kind: its defaults, so that
    ``/docs`` shows the rig's own names (an Angstrom twin used to show balls' examples, and
    refuse them)."""
    mode = info.modes[0]
    setpoint, gain = _settable(mode.setpoints), _settable(mode.gains)
    param = _settable(info.params) or info.params[0]
    force = info.disturbances[0]
    duration = min(0.02, info.max_disturbance_s)
    setpoints = {setpoint.name: setpoint.default} if setpoint else {}
    out: dict[str, Any] = {
        "setpoint": setpoints,
        "gains": {gain.name: gain.default} if gain else {},
        "params": {param.name: param.default if param.kind == "float" else bool(param.default)},
        "inject": {info.injections[0].name: False} if info.injections else {},
        "settings": {"mode": mode.name, **({f"gains.{gain.name}": gain.default} if gain else {})},
        "disturbance": {force.name: round(0.1 * force.maximum, 12), "duration_s": duration},
        "mode": {"mode": mode.name},
        "run": {"running": True, "speed": 1.0},
        "rewind": {"seconds_back": 0.0},  # accepted however young the twin is (a docs example is tried as is)
        "branch": {"from_seconds_back": 0.0, "duration_s": 1.0, "settings": {f"gains.{gain.name}": gain.default} if gain else {}},
        "schedule": {"rig": info.name, "duration_s": 2.0, "commands": [{"t": 0.5, "setpoint": setpoints}] if setpoints else []},
    }
    if gain:
        low, high = gain.default * 0.5 or gain.minimum, gain.default or gain.maximum
        lo, hi = max(gain.minimum, min(low, high)), min(gain.maximum, max(low, high))
        out["sweep"] = {"rig": info.name, "duration_s": 2.0, "grid": {f"gains.{gain.name}": f"{lo:g}:{hi:g}:5"}}
    return {kind: example for kind, example in out.items() if example}


def _run_schema(info: RigInfo) -> dict[str, Any]:
    return {"type": "object", "properties": {
        "running": {"anyOf": [{"type": "boolean"}, {"type": "null"}], "description": "false pauses, true resumes"},
        "speed": {"anyOf": [{"type": "number", "minimum": 0.1, "maximum": info.max_speed}, {"type": "null"}],
                  "description": f"simulated s per wall-clock s, 0.1..{info.max_speed:g} on this rig"}}}


RIG_BODIES: dict[tuple[str, str], tuple[str, Any]] = {
    ("put", "/api/twin/setpoint"): ("setpoint", setpoint_schema),
    ("patch", "/api/twin/gains"): ("gains", gains_schema),
    ("patch", "/api/twin/params"): ("params", params_schema),
    ("patch", "/api/twin/inject"): ("inject", injections_schema),
    ("patch", "/api/twin/settings"): ("settings", dotted_settings_schema),
    ("post", "/api/twin/disturbance"): ("disturbance", disturbance_schema),
    ("put", "/api/twin/mode"): ("mode", lambda rigs: {"type": "object", "required": ["mode"], "properties": {"mode": mode_schema(rigs)}}),
    ("put", "/api/twin/run"): ("run", lambda rigs: _run_schema(rigs[0])),
    ("post", "/api/experiments"): ("schedule", None),
    ("post", "/api/sweeps"): ("sweep", None),
    ("post", "/api/twin/rewind"): ("rewind", None),
    ("post", "/api/twin/branches"): ("branch", lambda rigs: branch_schema(BRANCH_MAX_S, rigs)),
}
"""(method, path) -> (the kind of ``examples`` it shows, its body's schema for given rigs; None:
the same on every twin, as a schedule or a sweep names its own rig)."""


def rig_openapi(document: dict[str, Any], info: RigInfo) -> dict[str, Any]:
    """The OpenAPI ``document`` of every rig narrowed to a twin of ``info``'s rig: its names, its
    ranges, its modes and speeds, its examples. Another rig's name or mode still gets 409, as
    does a value outside the current mode's range that another mode takes: each fits after a
    switch. (A rig switch, PUT /api/twin/rig, changes the document: a client, or a fuzzer, reads
    it again.)"""
    narrowed = copy.deepcopy(document)
    bodies = examples(info)
    for (method, path), (kind, schema_of) in RIG_BODIES.items():
        content = narrowed["paths"][path][method]["requestBody"]["content"]["application/json"]
        if schema_of is not None:
            content["schema"] = schema_of((info,))
        content.pop("example", None)
        content.get("schema", {}).pop("examples", None)
        if kind in bodies:
            content["example"] = bodies[kind]
    narrowed["info"]["description"] += (f" This twin's rig: {info.name} ({info.title}); another rig's names get 409 "
                                        "(PUT /api/twin/rig switches, and this document with it).")
    return narrowed


BRANCH_MAX_S = 120.0
"""Longest what-if branch, simulated s (``server.tools.experiments.MAX_EXPERIMENT_S``)."""


def _seconds(description: str, **bounds: float) -> dict[str, Any]:
    return {"type": "number", "minimum": 0, **bounds, "description": description}


def rewind_schema() -> dict[str, Any]:
    """``POST /twin/rewind``: exactly one of ``t_s`` (simulated time) and ``seconds_back``."""
    return {"type": "object", "additionalProperties": False,
            "properties": {"t_s": _seconds("simulated time to go back to, s (inside GET /api/twin/history's window)"),
                           "seconds_back": _seconds("or: how far back from now, simulated s")},
            "oneOf": [{"required": ["t_s"]}, {"required": ["seconds_back"]}]}


def branch_schema(max_duration_s: float, rigs: Rigs | None = None) -> dict[str, Any]:
    """``POST /twin/branches``: where from (exactly one of ``from_t_s``, ``from_seconds_back``),
    the dotted settings applied there, and ``duration_s``."""
    return {"type": "object", "additionalProperties": False, "required": ["duration_s"],
            "properties": {"from_t_s": _seconds("simulated time the what-if starts from, s (inside the history window)"),
                           "from_seconds_back": _seconds("or: how far back from now, simulated s"),
                           "settings": {**dotted_settings_schema(rigs), "minProperties": 0},
                           "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": max_duration_s,
                                          "description": "simulated seconds to run from there, faster than real time"}},
            "oneOf": [{"required": ["from_t_s"]}, {"required": ["from_seconds_back"]}]}


def body(schema: dict[str, Any], example: Any = None) -> dict[str, Any]:
    """``openapi_extra`` that declares ``schema`` (and an example) as a route's JSON request body."""
    content: dict[str, Any] = {"schema": schema, **({"example": example} if example is not None else {})}
    return {"requestBody": {"required": True, "content": {"application/json": content}}}


__all__ = ["body", "rewind_schema", "branch_schema", "rig_openapi", "examples", "mode_schema",
           "schedule_schema", "sweep_schema", "command_schema", "setpoint_schema", "injections_schema", "gains_schema", "params_schema",
           "disturbance_schema", "dotted_settings_schema", "catalogs"]
