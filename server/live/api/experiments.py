"""``/experiments``: timed command schedules run faster than real time on their own twin, beside
the live one (``server.tools.experiments``); their summary and, once done, their samples as CSV."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from server.live.api import schemas
from server.live.api.context import Context
from server.live.api.errors import error_response, json_body
from server.live.api.models import (
    BUSY,
    JSON_ERROR,
    NOT_FOUND,
    SCHEDULE_EXAMPLE,
    WRITE_ERRORS,
    CsvResponse,
    ExperimentItem,
    ExperimentSummary,
    Submitted,
)
from server.tools.experiments import MAX_COMMANDS, MAX_EXPERIMENT_S

router = APIRouter()


@router.post("/experiments", responses={**WRITE_ERRORS, **BUSY}, status_code=202, response_model=Submitted,
             openapi_extra=schemas.body(schemas.schedule_schema(MAX_EXPERIMENT_S, MAX_COMMANDS), SCHEDULE_EXAMPLE))
async def post_experiment(ctx: Context, request: Request) -> dict[str, Any]:
    """The guard (``server.live.http_guard``) holds this submission's admission
    (``ExperimentManager.admission``) before the body is read: one refused because others are
    being validated (503) is never parsed, and one admitted awaits the validator without a thread."""
    experiment = await ctx.experiments.submit_async(await json_body(request))
    return {"id": experiment.id, "status": experiment.status}


@router.get("/experiments", response_model=list[ExperimentItem])
def list_experiments(ctx: Context) -> list[dict[str, Any]]:
    return ctx.experiments.list()


@router.get("/experiments/{experiment_id}", responses=NOT_FOUND, response_model=ExperimentSummary)
def get_experiment(ctx: Context, experiment_id: str) -> Any:
    experiment = ctx.experiments.get(experiment_id)
    if experiment is None:
        return error_response(404, "experiment_id", f"no experiment {experiment_id!r}")
    return experiment.summary()


@router.get("/experiments/{experiment_id}/data", response_class=CsvResponse,
            responses={200: {"description": "one column per channel, SI units in the header"},
                       404: {**JSON_ERROR, "description": "no such experiment"}, 409: {**JSON_ERROR, "description": "not done yet"}})
def get_experiment_data(ctx: Context, experiment_id: str) -> Any:
    experiment = ctx.experiments.get(experiment_id)
    if experiment is None:
        return error_response(404, "experiment_id", f"no experiment {experiment_id!r}")
    if experiment.result is None:
        return error_response(409, "status", f"experiment is {experiment.status}; data once done")
    return CsvResponse(experiment.csv())
