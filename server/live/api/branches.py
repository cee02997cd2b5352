"""``/twin/history`` and ``/twin/branches``: the live twin's past (``twin.history``) and its
branches (``server.live.branching``, which the dashboard inside ``serve`` calls too)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from server.live import branching
from server.live.api import schemas
from server.live.api.context import Context
from server.live.api.errors import error_response
from server.live.api.models import JSON_ERROR, NOT_FOUND, WRITE_ERRORS, BranchSummary, BranchValues, CsvResponse, HistoryWindow, Submitted
from server.wire.records import csv_comment, csv_text
from twin import ConflictError

router = APIRouter()


@router.get("/twin/history", response_model=HistoryWindow)
def history(ctx: Context) -> dict[str, Any]:
    return ctx.runtime.history_status()


@router.get("/twin/history/samples", response_class=CsvResponse,
            responses={200: {"description": "one column per channel, SI units in the header"},
                       409: {**JSON_ERROR, "description": "outside the history window, or across mode external"},
                       422: {**JSON_ERROR, "description": "not a number, to_t_s not after from_t_s by at most 60 s"}})
def history_samples(ctx: Context, from_t_s: float = Query(ge=0.0, description="simulated s, inside the history window"),
                    to_t_s: float = Query(ge=0.0, description="simulated s, after from_t_s by at most 60 s")) -> Any:
    block = ctx.runtime.history_samples(from_t_s, to_t_s)
    info = ctx.runtime.info
    return CsvResponse(csv_text(block, info.units, csv_comment(info.name, info.version)))


@router.post("/twin/branches", responses=WRITE_ERRORS, status_code=202, response_model=Submitted,
             openapi_extra=schemas.body(schemas.branch_schema(schemas.BRANCH_MAX_S)))
def post_branch(ctx: Context, body: BranchValues) -> dict[str, Any]:
    return branching.start_what_if(ctx.runtime, ctx.experiments, body)


@router.get("/twin/branches", response_model=list[BranchSummary])
def list_branches(ctx: Context) -> list[dict[str, Any]]:
    return branching.branches(ctx.runtime, ctx.experiments)


@router.get("/twin/branches/{branch_id}", responses=NOT_FOUND, response_model=BranchSummary)
def get_branch(ctx: Context, branch_id: str) -> Any:
    job = ctx.experiments.get(branch_id, branching.KINDS)
    if job is None:
        return error_response(404, "branch_id", f"no branch {branch_id!r}")
    return branching.summary(ctx.runtime, job)


@router.get("/twin/branches/{branch_id}/data", response_class=CsvResponse,
            responses={200: {"description": "one column per channel, SI units in the header"},
                       404: {**JSON_ERROR, "description": "no such branch"}, 409: {**JSON_ERROR, "description": "not done yet"}})
def get_branch_data(ctx: Context, branch_id: str) -> Any:
    try:
        return CsvResponse(branching.branch_csv(ctx.experiments, branch_id))
    except KeyError:
        return error_response(404, "branch_id", f"no branch {branch_id!r}")
    except ConflictError as error:
        return error_response(409, error.field, error.message)
