"""JSON Schemas (draft 2020-12) of every zenoh message, declared once: ``state`` (a frame),
``events``, ``info`` (the announcement) and mode external's ``io/sensors`` and ``io/actuators``.
A client in any language gets them all from ``io/spec`` (``schemas``); the tests check real
messages against them."""

from __future__ import annotations

from typing import Any

from server.wire.messages import ANNOUNCED

DRAFT = "https://json-schema.org/draft/2020-12/schema"
_NUMBER_OR_NULL = {"type": ["number", "null"]}

STATE: dict[str, Any] = {
    "$schema": DRAFT, "title": "maglev state", "type": "object",
    "required": ["twin", "rig", "run", "seq", "t", "channels", "units", "wall_t0", "speed", "version"],
    "properties": {
        "twin": {"type": "string"}, "rig": {"type": "string"},
        "run": {"type": "string", "description": "random id of a run segment of the twin: a new one means it restarted, or was "
                                                 "rewound (an event of kind rewind says so, and t goes back while seq counts on)"},
        "seq": {"type": "integer", "minimum": 0, "description": "number of the first sample; no gaps across frames"},
        "t": {"type": "array", "items": {"type": "number"}, "description": "simulated time of each sample, s"},
        "channels": {"type": "object", "additionalProperties": {"type": "array", "items": _NUMBER_OR_NULL},
                     "description": "channel -> one value per sample in its SI unit; null where the mode has no such body"},
        "units": {"type": "object", "additionalProperties": {"type": "string"}},
        "wall_t0": {"type": "number", "description": "Unix time the first sample was due, s"},
        "speed": {"type": "number", "minimum": 0, "description": "simulated s per wall-clock s; 0: stepped while paused"},
        "version": {"type": "string", "description": "the rig's model version (RigInfo.version)"},
    },
}
EVENT: dict[str, Any] = {
    "$schema": DRAFT, "title": "maglev events", "type": "object",
    "required": ["twin", "rig", "run", "kind", "tick", "t", "seq", "data", "wall_time"],
    "properties": {
        "twin": {"type": "string"}, "rig": {"type": "string"}, "run": {"type": "string"},
        "kind": {"type": "string", "description": "setpoint, mode, gains, params, inject, disturbance, reset, fault, alarm, rig, run, rewind, ..."},
        "tick": {"type": "integer"}, "t": {"type": "number", "description": "simulated time it applies at, s"},
        "seq": {"type": "integer", "description": "the sample it applies at"},
        "data": {"type": "object", "description": "the kind's fields; a rewind's: from_tick, from_t_s (where the twin was), to_tick, "
                                                  "to_t_s (where it is back at), branch (the later timeline's id), previous_run"},
        "wall_time": {"type": "number", "description": "Unix time it was published, s"},
    },
}
_ANNOUNCED_TYPES = {
    "twin_id": "string", "run": "string", "rig": "string", "rig_version": "string", "mode": "string",
    "sim_time_s": "number", "running": "boolean", "speed": "number", "realtime_factor": "number", "fault": "string",
    "faults": "array", "alarms": "array",
}
INFO: dict[str, Any] = {
    "$schema": DRAFT, "title": "maglev info (a twin's announcement)", "type": "object",
    "required": [*ANNOUNCED, "api_url", "dashboard_url", "token_required", "hostname", "pid"],
    "properties": {
        **{name: {"type": _ANNOUNCED_TYPES[name]} for name in ANNOUNCED},
        "api_url": {"type": "string"}, "dashboard_url": {"type": ["string", "null"]},
        "token_required": {"type": "boolean"}, "hostname": {"type": "string"}, "pid": {"type": "integer"},
        "zenoh": {"type": "string", "description": "connected or connecting"},
    },
}


def io_schemas(n_sensors: int, n_actuators: int) -> dict[str, Any]:
    """JSON Schemas (draft 2020-12) of the two io messages, for a client in any language."""
    number = {"type": "number"}
    return {
        "sensors": {
            "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "maglev io/sensors", "type": "object",
            "required": ["twin", "tick", "t", "sensors"],
            "properties": {
                "twin": {"type": "string"}, "tick": {"type": "integer", "minimum": 0, "description": "controller tick, answer it"},
                "t": {**number, "description": "simulated time of the reading, s"},
                "sensors": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n_sensors, "maxItems": n_sensors,
                            "description": "in io/spec's order and SI units; null: a body the mode does not have"},
            },
        },
        "actuators": {
            "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "maglev io/actuators", "type": "object",
            "required": ["tick", "actuators"],
            "properties": {
                "tick": {"type": "integer", "description": "the tick answered"},
                "actuators": {"type": "array", "items": number, "minItems": n_actuators, "maxItems": n_actuators,
                              "description": "finite, each inside its io/spec range, SI units"},
                "controller": {"type": "string", "maxLength": 64, "description": "a name shown as who controls the twin"},
            },
        },
    }


def wire_schemas(n_sensors: int, n_actuators: int) -> dict[str, Any]:
    """Every message's schema, by key leaf (``state``, ``events``, ``info``, ``sensors``,
    ``actuators``), for a rig with these many external sensors and actuators."""
    return {"state": STATE, "events": EVENT, "info": INFO, **io_schemas(n_sensors, n_actuators)}
