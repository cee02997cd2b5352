"""``/sweeps``: a grid, list or random samples of settings, one batch run per point, one at a time
beside the live twin (``server.tools.sweeps``); their progress and, once done, one row per point."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.live.api import schemas
from server.live.api.context import Context
from server.live.api.errors import error_response
from server.live.api.models import NOT_FOUND, WRITE_ERRORS, SweepItem, SweepSpec, SweepSummary
from server.tools.sweeps import MAX_REST_POINTS

router = APIRouter()


@router.post("/sweeps", responses=WRITE_ERRORS, status_code=202, response_model=SweepSummary,
             openapi_extra=schemas.body(schemas.sweep_schema(MAX_REST_POINTS)))
def post_sweep(ctx: Context, body: SweepSpec) -> Any:
    return ctx.sweeps.submit(body)


@router.get("/sweeps", response_model=list[SweepItem])
def list_sweeps(ctx: Context) -> list[dict[str, Any]]:
    return ctx.sweeps.list()


@router.get("/sweeps/{sweep_id}", responses=NOT_FOUND, response_model=SweepSummary)
def get_sweep(ctx: Context, sweep_id: str) -> Any:
    summary = ctx.sweeps.summary(sweep_id)
    if summary is None:
        return error_response(404, "sweep_id", f"no sweep {sweep_id!r}")
    return summary

