"""The REST API's request and response models, its error shape and its request-body examples,
declared once for every router.

Response models are open (``extra="allow"``): later versions may add fields, and clients ignore
what they do not know. Catalog-driven request schemas (which names exist on which rig and mode)
are generated in ``server.live.api.schemas``.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Body
from fastapi.responses import PlainTextResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from server.live.api.schemas import mode_schema
from twin.rigs import RIGS

# ------------------------------------------------------------------------------ request bodies


class RigBody(BaseModel):
    rig: StrictStr = Field(description="rig registry name", json_schema_extra={"enum": list(RIGS)})


class ModeBody(BaseModel):
    mode: StrictStr = Field(description="controller mode of the current rig (another rig's: 409)",
                            json_schema_extra={"enum": mode_schema()["enum"]})


class RunBody(BaseModel):
    running: StrictBool | None = Field(None, description="false pauses, true resumes")
    speed: StrictFloat | StrictInt | None = Field(None, description="simulated s per wall-clock s, 0.1 up to the rig's max_speed (GET /api/rigs)")


class StepBody(BaseModel):
    ticks: Any = Field(1, json_schema_extra={"type": "integer", "minimum": 1, "maximum": 100_000},
                       description="controller ticks to advance while paused (the runtime checks it: 422 naming ticks)")


SETPOINT_EXAMPLE = {"z1": 0.0175}
GAINS_EXAMPLE = {"k1": 125.0}
DISTURBANCE_EXAMPLE = {"force/pm": 0.005, "duration_s": 0.02}
SCHEDULE_EXAMPLE = {
    "rig": "balls", "duration_s": 2.0, "settings": {"params.sensor_noise": False},
    "commands": [{"t": 0.5, "setpoint": {"z1": 0.0175}}],
}
SWEEP_EXAMPLE = {"rig": "balls", "duration_s": 2.0, "grid": {"gains.k1": "20:150:14", "setpoint.z1": "0.016:0.019:7"}}

# Bodies the twin validates itself against the catalogs (their OpenAPI schema comes from
# ``schemas``): FastAPI passes them through as parsed JSON.
SetpointValues = Annotated[Any, Body(examples=[SETPOINT_EXAMPLE], description="axis: setpoint (axis unit)")]
GainValues = Annotated[Any, Body(examples=[GAINS_EXAMPLE], description="gain: value (gain unit)")]
ParamValues = Annotated[Any, Body(examples=[{"sensor_noise": False}], description="param: value; applies at the next reset")]
InjectionValues = Annotated[Any, Body(examples=[{"coil_open": True}], description="injection: on/off, from the next tick; a reset clears them")]
DottedSettings = Annotated[Any, Body(examples=[{"mode": "indirect", "gains.k1": 70.0}], description="dotted settings, all or nothing")]
DisturbanceValues = Annotated[Any, Body(examples=[DISTURBANCE_EXAMPLE], description="input: force (N), duration_s (s)")]
SweepSpec = Annotated[Any, Body(examples=[SWEEP_EXAMPLE], description="sweep spec (twin/sweep.py format)")]
RewindValues = Annotated[Any, Body(examples=[{"seconds_back": 2.0}], description="t_s or seconds_back (simulated s)")]
BranchValues = Annotated[Any, Body(examples=[{"from_seconds_back": 2.0, "settings": {"gains.k1": 90.0}, "duration_s": 3.0}],
                                   description="from_t_s or from_seconds_back, settings, duration_s")]

# ------------------------------------------------------------------------------ responses


class Stability(BaseModel):
    stable: bool | None = Field(description="whether the twin's own controller holds the plant at this design's operating point; "
                                            "null: not analysed (text says why: mode external or off, no equilibrium)")
    largest_real_part_1_s: float | None = Field(description="largest real part of the closed loop's poles, 1/s: above 0 the design is unstable")
    loop: str | None = Field(description="sampled: the loop as the twin runs it, at the tick with its delay; continuous: as the paper analyses it")
    text: str = Field(description="the verdict in words")
    tick: int = Field(description="tick at which this design was analysed")


class Receipt(BaseModel):
    tick: int = Field(description="tick at which the command takes effect")
    t: float = Field(description="simulated time at which it takes effect, s")
    settings: dict[str, Any] = Field(description="settings once applied (dotted names)")
    pending_params: dict[str, Any] = Field(default_factory=dict, description="params that take effect at the next reset")
    stability: Stability | None = Field(None, description="a command that changes the design (gains, mode, params, settings, reset): "
                                                          "its stability; an unstable design is accepted, and said so")


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")  # later versions may add fields: clients ignore what they do not know


class Health(_Open):
    status: str = Field(description="ok: the loop runs; stopped: it does not")
    ready: bool = Field(description="kernels compiled and the loop running")
    rig: str
    sim_time_s: float = Field(description="simulated time, s")
    fault: str = Field(description="the rig's failure or latched fault, '' when none")


class TwinStatus(_Open):
    twin_id: str
    run: str = Field(description="random id of this service's life; a new one means it restarted")
    rig: str
    rig_version: str = Field(description="the rig's model version (RigInfo.version): which physics produced the samples")
    mode: str
    sim_time_s: float = Field(description="simulated time, s")
    tick: int
    seq: int = Field(description="sequence number of the next sample published")
    running: bool
    speed: float = Field(description="simulated s per wall-clock s")
    max_speed: float
    realtime_factor: float
    fault: str
    faults: list[str]
    alarms: list[str]
    lag_p99_s: float = Field(description="99th percentile of the loop's lag behind the wall clock, s")
    io_dropped: int = Field(0, description="messages on io/actuators dropped unread, in any mode: over 16 kB, beyond the 64 waiting, "
                                           "or while no controller was engaged")
    stability: Stability | None = Field(None, description="the current design's stability (recomputed at most once a second "
                                                          "while setpoints alone change: its tick says when)")


class NetworkTwin(_Open):
    twin_id: str
    answered: bool = Field(description="false: its liveliness token is seen but its announcement did not come in time")
    rig: str | None = None
    rig_version: str | None = None
    mode: str | None = None
    sim_time_s: float | None = Field(None, description="simulated time, s")
    realtime_factor: float | None = None
    running: bool | None = None
    fault: str | None = None
    api_url: str | None = Field(None, description="base URL of its REST API (…/api)")
    dashboard_url: str | None = Field(None, description="its dashboard; null without one")
    token_required: bool | None = Field(None, description="its writes and dashboard need its bearer token (never announced)")
    duplicate: bool | None = Field(None, description="true: another twin runs under the same id")


class Network(_Open):
    twin_id: str = Field(description="this twin's id")
    zenoh: str = Field(description="connected, connecting (a client whose router is not up yet) or off (--no-zenoh)")
    twins: list[NetworkTwin] = Field(description="every twin reachable over zenoh, this one included, by twin id")


class TwinState(_Open):
    twin: str
    rig: str
    run: str
    seq: int = Field(description="sequence number of this sample; -1 before the first tick")
    t: float = Field(description="its simulated time, s")
    channels: dict[str, float | None] = Field(description="channel: value in its SI unit; null where the mode has no such body")
    units: dict[str, str]
    settings: dict[str, Any] = Field(description="dotted settings in force")
    pending_params: dict[str, Any] = Field(description="params that take effect at the next reset")
    fault: str
    faults: list[str]
    alarms: list[str]


class RigCatalog(_Open):
    name: str
    title: str
    description: str
    source: str = Field(description="the paper it reproduces")
    version: str = Field(description="the rig's model version (RigInfo.version): which physics produced the samples")
    tick_rate_hz: float
    channels: list[dict[str, Any]]
    modes: list[dict[str, Any]]
    params: list[dict[str, Any]]
    disturbances: list[dict[str, Any]]


class RunState(_Open):
    running: bool
    speed: float


class RigSwitched(_Open):
    rig: str
    speed: float


class Stepped(_Open):
    tick: int
    t: float = Field(description="simulated time after the steps, s")
    ticks: int = Field(description="ticks advanced")
    fault: str


class Submitted(_Open):
    id: str
    status: str = Field(description="queued, running, done or failed")


class ExperimentItem(Submitted):
    submitted_at: float = Field(description="Unix time, s")


class ExperimentSummary(ExperimentItem):
    schedule: dict[str, Any]
    error: str | None = None
    metrics: dict[str, Any] | None = Field(None, description="once done: final values, RMS and peak errors per axis, speed")
    events: list[dict[str, Any]] | None = Field(None, description="once done: the events the run recorded")


class Rewound(_Open):
    tick: int
    t: float = Field(description="simulated time the twin is back at, s")
    run: str = Field(description="the new run segment's id")
    previous_run: str
    running: bool = Field(description="false: a rewind pauses the twin")
    branch: dict[str, Any] = Field(description="the timeline that went on from there, kept (GET /api/twin/branches/{id})")


class BranchSummary(Submitted):
    kind: str = Field(description="branch: a what-if run from a past tick; rewound: the timeline a rewind left, replayed")
    branch: dict[str, Any] = Field(description="where it starts (from_tick, from_t_s), how long, with which settings")
    error: str | None = None
    metrics: dict[str, Any] | None = Field(None, description="once done: final values, RMS and peak errors per axis")
    live: dict[str, Any] | None = Field(None, description="the live run's metrics over the same ticks, while its ring holds them")
    events: list[dict[str, Any]] | None = None


class HistoryWindow(_Open):
    from_t_s: float = Field(description="oldest simulated time a rewind or a branch can start from, s")
    to_t_s: float = Field(description="the twin's simulated time, s")
    window_s: float
    checkpoint_s: float = Field(description="simulated s between checkpoints: the most a rebuild replays")
    bytes: int = Field(description="memory held by checkpoints and journal")
    max_bytes: int
    unrebuildable: list[dict[str, Any]] = Field(description="spans that cannot be rebuilt, with the reason (mode external)")
    branches: list[dict[str, Any]] = Field(description="timelines rewinds left")


class SweepItem(Submitted):
    total: int = Field(description="points in the sweep")


class SweepSummary(SweepItem):
    error: str | None = None
    progress: float = Field(description="fraction done, 0..1")
    rows: list[dict[str, float | int | str | bool | None]] | None = Field(None, description="once done: one row of metrics per point, in sweep order")


class CsvResponse(PlainTextResponse):
    media_type = "text/csv"


# ------------------------------------------------------------------------------ errors


class ErrorBody(BaseModel):
    detail: str
    field: str
    message: str


ERRORS = {422: {"model": ErrorBody}, 409: {"model": ErrorBody}}
"""A body the twin refuses (422: names the field) or a command that does not fit (409)."""
BUSY = {503: {"model": ErrorBody, "description": "others of its kind are being taken in: retry after the Retry-After header's seconds"}}
WRITE_ERRORS = {
    **ERRORS,
    400: {"model": ErrorBody, "description": "a Host header that is not this service's (DNS rebinding)"},
    401: {"model": ErrorBody, "description": "the bearer token is missing or wrong (when the service has one)"},
    403: {"model": ErrorBody, "description": "a browser page of a foreign origin (CSRF)"},
    413: {"model": ErrorBody, "description": "a body over 1 MiB"},
    415: {"model": ErrorBody, "description": "a body or content type that is not application/json"},
}
"""Every write route's refusals: the twin's and the guard's (``server.live.http_guard``)."""
NOT_FOUND = {404: {"model": ErrorBody}}
JSON_ERROR = {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}}
"""An ``ErrorBody`` response of a route whose own response class is not JSON (the CSV)."""
