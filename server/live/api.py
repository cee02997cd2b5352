"""The REST API (FastAPI, prefix ``/api``, OpenAPI at ``/docs``). Routes are thin: each hands its
body to the runtime, whose twin validates it.

Errors: 422 names the offending field (``{"detail", "field", "message"}``), 409 for a command
that does not fit the rig or state, 404 for unknown ids, 401 for a missing token when one is
required. A rejected command changes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Annotated, Any

from fastapi import APIRouter, Body, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from fastapi_offline import FastAPIOffline
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.live import schemas
from server.live.http_guard import RestGuard
from server.live.runtime import Runtime
from server.tools.experiments import MAX_COMMANDS, MAX_EXPERIMENT_S, ExperimentManager
from server.tools.sweeps import MAX_REST_POINTS, SweepManager
from server.wire.origins import OriginPolicy
from twin import (
    ConflictError,
    Reset,
    SetGains,
    SetInjections,
    SetMode,
    SetParams,
    SetSetpoint,
    TwinError,
    ValidationError,
    command_from_dict,
)
from twin.rigs import RIGS, make_rig


class RigBody(BaseModel):
    rig: StrictStr = Field(description="rig registry name", examples=["balls"])


class ModeBody(BaseModel):
    mode: StrictStr = Field(description="controller mode of the current rig", examples=["indirect"])


class RunBody(BaseModel):
    running: StrictBool | None = Field(None, description="false pauses, true resumes")
    speed: StrictFloat | StrictInt | None = Field(None, description="simulated s per wall-clock s, 0.1 up to the rig's max_speed (GET /api/rigs)")


class StepBody(BaseModel):
    ticks: StrictInt = Field(1, description="controller ticks to advance while paused, 1..100000")


class Receipt(BaseModel):
    tick: int = Field(description="tick at which the command takes effect")
    t: float = Field(description="simulated time at which it takes effect, s")
    settings: dict[str, Any] = Field(description="settings once applied (dotted names)")
    pending_params: dict[str, Any] = Field(default_factory=dict, description="params that take effect at the next reset")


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


class SweepItem(Submitted):
    total: int = Field(description="points in the sweep")


class SweepSummary(SweepItem):
    error: str | None = None
    progress: float = Field(description="fraction done, 0..1")
    rows: list[dict[str, float | int | str | bool | None]] | None = Field(None, description="once done: one row of metrics per point, in sweep order")


class ErrorBody(BaseModel):
    detail: str
    field: str
    message: str


ERRORS = {422: {"model": ErrorBody}, 409: {"model": ErrorBody}}
WRITE_ERRORS = {
    **ERRORS,
    400: {"model": ErrorBody, "description": "a Host header that is not this service's (DNS rebinding)"},
    401: {"model": ErrorBody, "description": "the bearer token is missing or wrong (when the service has one)"},
    403: {"model": ErrorBody, "description": "a browser page of a foreign origin (CSRF)"},
    413: {"model": ErrorBody, "description": "a body over 1 MiB"},
    415: {"model": ErrorBody, "description": "a body or content type that is not application/json"},
}
SETPOINT_EXAMPLE = {"z1": 0.0175}
GAINS_EXAMPLE = {"k1": 125.0}
DISTURBANCE_EXAMPLE = {"force/pm": 0.005, "duration_s": 0.02}
SCHEDULE_EXAMPLE = {
    "rig": "balls", "duration_s": 2.0, "settings": {"params.sensor_noise": False},
    "commands": [{"t": 0.5, "setpoint": {"z1": 0.0175}}],
}
SWEEP_EXAMPLE = {"rig": "balls", "duration_s": 2.0, "grid": {"gains.k1": "20:150:14", "setpoint.z1": "0.016:0.019:7"}}


class CsvResponse(PlainTextResponse):
    media_type = "text/csv"


def _error(status: int, field: str, message: str) -> JSONResponse:
    return JSONResponse({"detail": f"{field}: {message}", "field": field, "message": message}, status_code=status)


def create_app(runtime: Runtime, experiments: ExperimentManager, *, token: str | None = None, lifespan: Any = None,
               sweeps: SweepManager | None = None, host: str = "127.0.0.1", allowed_origins: Sequence[str] = (),
               network: Callable[[], dict[str, Any]] | None = None) -> FastAPI:
    """The FastAPI app over a runtime and an experiment manager.

    Args:
        runtime: the live twin.
        experiments: where ``POST /experiments`` runs.
        sweeps: where ``POST /sweeps`` runs (default: a new manager).
        token: if set, every write endpoint requires ``Authorization: Bearer <token>``.
        lifespan: the service's lifespan (owns everything long-lived).
        host: the address the API is bound to (the Host headers it answers, ``server.wire.origins``).
        allowed_origins: web origins besides its own allowed to write (``--dashboard-origin``).
        network: answers ``GET /network`` (``Service.network``); none: 409.
    """
    sweeps = sweeps or SweepManager()
    app = FastAPIOffline(
        title="maglev-twin",
        description="Digital twin of magnetic-levitation rigs. Units are SI (m, A, N, s, rad).",
        lifespan=lifespan,
    )
    # Host, Origin, token, content type, size and duplicate keys: before any route (server.live.http_guard).
    app.add_middleware(RestGuard, policy=OriginPolicy(host, allowed_origins), token=token)

    @app.exception_handler(TwinError)
    async def twin_error(_request: Request, error: TwinError) -> JSONResponse:
        return _error(409 if isinstance(error, ConflictError) else 422, error.field, error.message)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, error: StarletteHTTPException) -> JSONResponse:
        # Starlette's own refusals (a body that is not JSON, an unknown route or method) in the
        # API's one error shape.
        field = {400: "body", 404: "path", 405: "method"}.get(error.status_code, "request")
        response = _error(error.status_code, field, str(error.detail))
        for name, value in (error.headers or {}).items():
            response.headers[name] = value
        return response

    @app.exception_handler(RequestValidationError)
    async def body_error(_request: Request, error: RequestValidationError) -> JSONResponse:
        first = error.errors()[0] if error.errors() else {"loc": ("body",), "msg": "invalid body"}
        loc = [str(p) for p in first.get("loc", ()) if p != "body"] or ["body"]
        return _error(422, ".".join(loc), str(first.get("msg", "invalid")))

    api = APIRouter(prefix="/api")

    @api.get("/health", response_model=Health)
    def health() -> dict[str, Any]:
        """``status`` ok/stopped (the loop), ``ready`` (kernels compiled, loop running), ``fault``
        (the rig's failure or latched fault, '' when none): the service answers through a fault."""
        status = runtime.status()
        return {
            "status": "ok" if status["alive"] else "stopped", "ready": status["ready"], "rig": status["rig"],
            "sim_time_s": status["sim_time_s"], "fault": status["fault"],
        }

    @api.get("/rigs", response_model=list[RigCatalog])
    def rigs() -> list[dict[str, Any]]:
        return [make_rig(name).info.as_dict() for name in RIGS]

    @api.get("/network", response_model=Network, responses={409: {"model": ErrorBody, "description": "no zenoh network here"}})
    def get_network() -> Any:
        """The twins reachable on this twin's zenoh network, with their rig, sim time, real-time
        factor and URLs (``server.wire.discovery``; about a millisecond, at most 1 s when a twin does
        not answer)."""
        if network is None:
            return _error(409, "network", "this twin has no zenoh network (an embedded app)")
        return network()

    @api.get("/twin", response_model=TwinStatus)
    def twin() -> dict[str, Any]:
        return runtime.status()

    @api.put("/twin/rig", responses=WRITE_ERRORS, response_model=RigSwitched)
    def put_rig(body: RigBody) -> dict[str, Any]:
        return runtime.switch_rig(body.rig)

    @api.get("/twin/state", response_model=TwinState)
    def state() -> dict[str, Any]:
        return runtime.latest()

    @api.put("/twin/setpoint", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.setpoint_schema()))
    def put_setpoint(body: Annotated[Any, Body(examples=[SETPOINT_EXAMPLE], description="axis: setpoint (axis unit)")]) -> dict[str, Any]:
        return runtime.submit(SetSetpoint(body))

    @api.put("/twin/mode", responses=WRITE_ERRORS, response_model=Receipt)
    def put_mode(body: ModeBody) -> dict[str, Any]:
        return runtime.submit(SetMode(body.mode))

    @api.patch("/twin/gains", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.gains_schema()))
    def patch_gains(body: Annotated[Any, Body(examples=[GAINS_EXAMPLE], description="gain: value (gain unit)")]) -> dict[str, Any]:
        return runtime.submit(SetGains(body))

    @api.patch("/twin/params", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.params_schema()))
    def patch_params(body: Annotated[Any, Body(examples=[{"sensor_noise": False}], description="param: value; applies at the next reset")]) -> dict[str, Any]:
        return runtime.submit(SetParams(body))

    @api.patch("/twin/inject", responses=WRITE_ERRORS, response_model=Receipt,
               openapi_extra=schemas.body(schemas.injections_schema()))
    def patch_inject(body: Annotated[Any, Body(examples=[{"coil_open": True}], description="injection: on/off, from the next tick; a reset clears them")]) -> dict[str, Any]:
        return runtime.submit(SetInjections(body))

    @api.patch("/twin/settings", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.dotted_settings_schema()))
    def patch_settings(body: Annotated[Any, Body(examples=[{"mode": "indirect", "gains.k1": 70.0}], description="dotted settings, all or nothing")]) -> dict[str, Any]:
        if not isinstance(body, dict):
            raise ValidationError("settings", "expected an object of dotted settings")
        return runtime.submit_settings(body)

    @api.post("/twin/disturbance", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.disturbance_schema()))
    def post_disturbance(body: Annotated[Any, Body(examples=[DISTURBANCE_EXAMPLE], description="input: force (N), duration_s (s)")]) -> dict[str, Any]:
        return runtime.submit(command_from_dict({"disturbance": body}))

    @api.post("/twin/reset", responses=WRITE_ERRORS, response_model=Receipt)
    def post_reset() -> dict[str, Any]:
        return runtime.submit(Reset())

    @api.put("/twin/run", responses=WRITE_ERRORS, response_model=RunState)
    def put_run(body: RunBody) -> dict[str, Any]:
        return runtime.set_run(body.running, body.speed)

    @api.post("/twin/step", responses=WRITE_ERRORS, response_model=Stepped)
    def post_step(body: StepBody | None = None) -> dict[str, Any]:
        return runtime.step((body or StepBody()).ticks)

    @api.post("/experiments", responses=WRITE_ERRORS, status_code=202, response_model=Submitted, openapi_extra=schemas.body(schemas.schedule_schema(MAX_EXPERIMENT_S, MAX_COMMANDS)))
    def post_experiment(body: Annotated[Any, Body(examples=[SCHEDULE_EXAMPLE], description="schedule (twin/schedule.py format)")]) -> dict[str, Any]:
        experiment = experiments.submit(body)
        return {"id": experiment.id, "status": experiment.status}

    @api.get("/experiments", response_model=list[ExperimentItem])
    def list_experiments() -> list[dict[str, Any]]:
        return experiments.list()

    @api.get("/experiments/{experiment_id}", responses={404: {"model": ErrorBody}}, response_model=ExperimentSummary)
    def get_experiment(experiment_id: str) -> Any:
        experiment = experiments.get(experiment_id)
        if experiment is None:
            return _error(404, "experiment_id", f"no experiment {experiment_id!r}")
        return experiment.summary()

    @api.post("/sweeps", responses=WRITE_ERRORS, status_code=202, response_model=SweepSummary, openapi_extra=schemas.body(schemas.sweep_schema(MAX_REST_POINTS)))
    def post_sweep(body: Annotated[Any, Body(examples=[SWEEP_EXAMPLE], description="sweep spec (twin/sweep.py format)")]) -> Any:
        return sweeps.submit(body)

    @api.get("/sweeps", response_model=list[SweepItem])
    def list_sweeps() -> list[dict[str, Any]]:
        return sweeps.list()

    @api.get("/sweeps/{sweep_id}", responses={404: {"model": ErrorBody}}, response_model=SweepSummary)
    def get_sweep(sweep_id: str) -> Any:
        summary = sweeps.summary(sweep_id)
        if summary is None:
            return _error(404, "sweep_id", f"no sweep {sweep_id!r}")
        return summary

    json_error = {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}}

    @api.get("/experiments/{experiment_id}/data", response_class=CsvResponse,
             responses={200: {"description": "one column per channel, SI units in the header"},
                        404: {**json_error, "description": "no such experiment"}, 409: {**json_error, "description": "not done yet"}})
    def get_experiment_data(experiment_id: str) -> Any:
        experiment = experiments.get(experiment_id)
        if experiment is None:
            return _error(404, "experiment_id", f"no experiment {experiment_id!r}")
        if experiment.result is None:
            return _error(409, "status", f"experiment is {experiment.status}; data once done")
        return CsvResponse(experiment.csv())

    app.include_router(api)
    return app

