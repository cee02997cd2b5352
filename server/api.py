"""The REST API (FastAPI, prefix ``/api``, OpenAPI at ``/docs``). Routes are thin: each hands its
body to the runtime, whose twin validates it.

Errors: 422 names the offending field (``{"detail", "field", "message"}``), 409 for a command
that does not fit the rig or state, 404 for unknown ids, 401 for a missing token when one is
required. A rejected command changes nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any

from fastapi import APIRouter, Body, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import BaseModel, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from server.experiments import ExperimentManager
from server.http_guard import RestGuard
from server.origins import OriginPolicy
from server.records import csv_text
from server.runtime import Runtime
from server.sweeps import SweepManager
from twin import (
    ConflictError,
    Reset,
    SetGains,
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


def _error(status: int, field: str, message: str) -> JSONResponse:
    return JSONResponse({"detail": f"{field}: {message}", "field": field, "message": message}, status_code=status)


def create_app(runtime: Runtime, experiments: ExperimentManager, *, token: str | None = None, lifespan: Any = None,
               sweeps: SweepManager | None = None, host: str = "127.0.0.1", allowed_origins: Sequence[str] = ()) -> FastAPI:
    """The FastAPI app over a runtime and an experiment manager.

    Args:
        runtime: the live twin.
        experiments: where ``POST /experiments`` runs.
        sweeps: where ``POST /sweeps`` runs (default: a new manager).
        token: if set, every write endpoint requires ``Authorization: Bearer <token>``.
        lifespan: the service's lifespan (owns everything long-lived).
        host: the address the API is bound to (the Host headers it answers, ``server.origins``).
        allowed_origins: web origins besides its own allowed to write (``--dashboard-origin``).
    """
    sweeps = sweeps or SweepManager()
    app = FastAPI(
        title="maglev-twin",
        description="Digital twin of magnetic-levitation rigs. Units are SI (m, A, N, s, rad).",
        lifespan=lifespan,
    )
    # Host, Origin, token, content type, size and duplicate keys: before any route (server.http_guard).
    app.add_middleware(RestGuard, policy=OriginPolicy(host, allowed_origins), token=token)

    @app.exception_handler(TwinError)
    async def twin_error(_request: Request, error: TwinError) -> JSONResponse:
        return _error(409 if isinstance(error, ConflictError) else 422, error.field, error.message)

    @app.exception_handler(RequestValidationError)
    async def body_error(_request: Request, error: RequestValidationError) -> JSONResponse:
        first = error.errors()[0] if error.errors() else {"loc": ("body",), "msg": "invalid body"}
        loc = [str(p) for p in first.get("loc", ()) if p != "body"] or ["body"]
        return _error(422, ".".join(loc), str(first.get("msg", "invalid")))

    api = APIRouter(prefix="/api")

    @api.get("/health")
    def health() -> dict[str, Any]:
        """``status`` ok/stopped (the loop), ``ready`` (kernels compiled, loop running), ``fault``
        (the rig's failure or latched fault, '' when none): the service answers through a fault."""
        status = runtime.status()
        return {
            "status": "ok" if status["alive"] else "stopped", "ready": status["ready"], "rig": status["rig"],
            "sim_time_s": status["sim_time_s"], "fault": status["fault"],
        }

    @api.get("/rigs")
    def rigs() -> list[dict[str, Any]]:
        return [make_rig(name).info.as_dict() for name in RIGS]

    @api.get("/twin")
    def twin() -> dict[str, Any]:
        return runtime.status()

    @api.put("/twin/rig", responses=WRITE_ERRORS)
    def put_rig(body: RigBody) -> dict[str, Any]:
        return runtime.switch_rig(body.rig)

    @api.get("/twin/state")
    def state() -> dict[str, Any]:
        return runtime.latest()

    @api.put("/twin/setpoint", responses=WRITE_ERRORS, response_model=Receipt)
    def put_setpoint(body: Annotated[Any, Body(examples=[SETPOINT_EXAMPLE], description="axis: setpoint (axis unit)")]) -> dict[str, Any]:
        return runtime.submit(SetSetpoint(body))

    @api.put("/twin/mode", responses=WRITE_ERRORS, response_model=Receipt)
    def put_mode(body: ModeBody) -> dict[str, Any]:
        return runtime.submit(SetMode(body.mode))

    @api.patch("/twin/gains", responses=WRITE_ERRORS, response_model=Receipt)
    def patch_gains(body: Annotated[Any, Body(examples=[GAINS_EXAMPLE], description="gain: value (gain unit)")]) -> dict[str, Any]:
        return runtime.submit(SetGains(body))

    @api.patch("/twin/params", responses=WRITE_ERRORS, response_model=Receipt)
    def patch_params(body: Annotated[Any, Body(examples=[{"sensor_noise": False}], description="param: value; applies at the next reset")]) -> dict[str, Any]:
        return runtime.submit(SetParams(body))

    @api.patch("/twin/settings", responses=WRITE_ERRORS, response_model=Receipt)
    def patch_settings(body: Annotated[Any, Body(examples=[{"mode": "indirect", "gains.k1": 70.0}], description="dotted settings, all or nothing")]) -> dict[str, Any]:
        if not isinstance(body, dict):
            raise ValidationError("settings", "expected an object of dotted settings")
        return runtime.submit_settings(body)

    @api.post("/twin/disturbance", responses=WRITE_ERRORS, response_model=Receipt)
    def post_disturbance(body: Annotated[Any, Body(examples=[DISTURBANCE_EXAMPLE], description="input: force (N), duration_s (s)")]) -> dict[str, Any]:
        return runtime.submit(command_from_dict({"disturbance": body}))

    @api.post("/twin/reset", responses=WRITE_ERRORS, response_model=Receipt)
    def post_reset() -> dict[str, Any]:
        return runtime.submit(Reset())

    @api.put("/twin/run", responses=WRITE_ERRORS)
    def put_run(body: RunBody) -> dict[str, Any]:
        return runtime.set_run(body.running, body.speed)

    @api.post("/twin/step", responses=WRITE_ERRORS)
    def post_step(body: StepBody | None = None) -> dict[str, Any]:
        return runtime.step((body or StepBody()).ticks)

    @api.post("/experiments", responses=WRITE_ERRORS, status_code=202)
    def post_experiment(body: Annotated[Any, Body(examples=[SCHEDULE_EXAMPLE], description="schedule (twin/schedule.py format)")]) -> dict[str, Any]:
        experiment = experiments.submit(body)
        return {"id": experiment.id, "status": experiment.status}

    @api.get("/experiments")
    def list_experiments() -> list[dict[str, Any]]:
        return experiments.list()

    @api.get("/experiments/{experiment_id}", responses={404: {"model": ErrorBody}})
    def get_experiment(experiment_id: str) -> Any:
        experiment = experiments.get(experiment_id)
        if experiment is None:
            return _error(404, "experiment_id", f"no experiment {experiment_id!r}")
        return experiment.summary()

    @api.post("/sweeps", responses=WRITE_ERRORS, status_code=202)
    def post_sweep(body: Annotated[Any, Body(examples=[SWEEP_EXAMPLE], description="sweep spec (twin/sweep.py format)")]) -> Any:
        return sweeps.submit(body)

    @api.get("/sweeps")
    def list_sweeps() -> list[dict[str, Any]]:
        return sweeps.list()

    @api.get("/sweeps/{sweep_id}", responses={404: {"model": ErrorBody}})
    def get_sweep(sweep_id: str) -> Any:
        summary = sweeps.summary(sweep_id)
        if summary is None:
            return _error(404, "sweep_id", f"no sweep {sweep_id!r}")
        return summary

    @api.get("/experiments/{experiment_id}/data", response_class=PlainTextResponse, responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    def get_experiment_data(experiment_id: str) -> Any:
        experiment = experiments.get(experiment_id)
        if experiment is None:
            return _error(404, "experiment_id", f"no experiment {experiment_id!r}")
        if experiment.result is None:
            return _error(409, "status", f"experiment is {experiment.status}; data once done")
        return PlainTextResponse(csv_text(experiment.block(), experiment.result["units"]), media_type="text/csv")

    app.include_router(api)
    return app

