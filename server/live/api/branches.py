"""``/twin/history`` and ``/twin/branches``: the live twin's past (``twin.history``) and its
branches. A rewind (``POST /twin/rewind``, in ``server.live.api.twin``) leaves the timeline that
went on as a branch of kind ``rewound``, replayed on the experiment worker; ``POST
/twin/branches`` runs a what-if (kind ``branch``) from a rebuilt past tick with other settings,
on the same worker, beside the live run, which it does not touch."""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter

from server.live.api import schemas
from server.live.api.context import ApiContext, Context
from server.live.api.errors import error_response
from server.live.api.models import JSON_ERROR, NOT_FOUND, WRITE_ERRORS, BranchSummary, BranchValues, CsvResponse, HistoryWindow, Submitted
from server.tools.branches import replay_left, run_what_if
from server.tools.experiments import MAX_EXPERIMENT_S, Experiment, metrics
from twin import ConflictError, SampleBlock, ValidationError

router = APIRouter()
KINDS = ("branch", "rewound")


@router.get("/twin/history", response_model=HistoryWindow)
def history(ctx: Context) -> dict[str, Any]:
    return ctx.runtime.history_status()


def fields_of(body: Any, names: tuple[str, ...], required: tuple[str, ...] = ()) -> dict[str, Any]:
    """A JSON object body's fields, each named in ``names`` and none null (an absent field is
    left out); the twin checks the values.

    Raises:
        ValidationError: not an object, an unknown or null field, a required one missing.
    """
    if not isinstance(body, dict):
        raise ValidationError("body", f"expected a JSON object of {', '.join(names)}")
    for name, value in body.items():
        if name not in names:
            raise ValidationError(name, f"unknown field; expected {', '.join(names)}")
        if value is None:
            raise ValidationError(name, "must not be null (leave it out)")
    for name in required:
        if name not in body:
            raise ValidationError(name, "required")
    return dict(body)


@router.post("/twin/branches", responses=WRITE_ERRORS, status_code=202, response_model=Submitted,
             openapi_extra=schemas.body(schemas.branch_schema(schemas.BRANCH_MAX_S)))
def post_branch(ctx: Context, body: BranchValues) -> dict[str, Any]:
    given = fields_of(body, ("from_t_s", "from_seconds_back", "settings", "duration_s"), required=("duration_s",))
    duration = given["duration_s"]
    if isinstance(duration, bool) or not isinstance(duration, int | float) or not math.isfinite(duration) or not 0 < duration <= MAX_EXPERIMENT_S:
        raise ValidationError("duration_s", f"expected simulated seconds in (0, {MAX_EXPERIMENT_S:g}], got {duration!r}")
    sim, tick = ctx.runtime.branch_start(given.get("from_t_s"), given.get("from_seconds_back"), given.get("settings"))
    ticks = max(1, round(duration * sim.info.tick_rate_hz))
    described = {"rig": sim.info.name, "from_tick": tick, "from_t_s": tick * sim.info.dt_s, "to_tick": tick + ticks,
                 "duration_s": ticks * sim.info.dt_s, "settings": given.get("settings", {})}
    job = ctx.experiments.submit_job("branch", described, run_what_if, sim.info.name, sim.checkpoint(), sim.queued, ticks)
    return {"id": job.id, "status": job.status}


def replay_rewound(ctx: ApiContext, answer: dict[str, Any]) -> None:
    """After a rewind: replay the timeline it left (its first ``MAX_EXPERIMENT_S`` at most) on the
    worker, stored under the branch's id. A store full of running jobs leaves it unreplayed (the
    branch's history is kept all the same)."""
    left = ctx.runtime.left_branch(answer["branch"]["id"])
    if left is None or left.to_tick <= left.from_tick:
        return
    to_tick = min(left.to_tick, left.from_tick + round(MAX_EXPERIMENT_S / left.dt_s))
    described = {**left.summary(), "replayed_to_tick": to_tick, "replayed_to_t_s": to_tick * left.dt_s}
    try:
        ctx.experiments.submit_job("rewound", described, replay_left, left.history, left.from_tick, to_tick, job_id=left.id)
    except ConflictError as error:  # the store is full of running jobs
        answer["branch"]["replay"] = f"not replayed: {error.message}"


def _summary(ctx: ApiContext, job: Experiment) -> dict[str, Any]:
    out = {"id": job.id, "status": job.status, "kind": job.kind, "branch": job.schedule, "error": job.error, "metrics": job.metrics}
    if job.result is not None:
        out["events"] = job.result["events"]
        described = job.schedule
        live = ctx.runtime.samples_between(described["from_tick"], described.get("replayed_to_tick", described["to_tick"]))
        if live is not None:
            t, data = live
            out["live"] = metrics(SampleBlock(0, t, data, ctx.runtime.info.channel_names), ctx.runtime.info.units, 0.0, "")
    return out


@router.get("/twin/branches", response_model=list[BranchSummary])
def list_branches(ctx: Context) -> list[dict[str, Any]]:
    return [_summary(ctx, job) for job in ctx.experiments.jobs(KINDS)]


@router.get("/twin/branches/{branch_id}", responses=NOT_FOUND, response_model=BranchSummary)
def get_branch(ctx: Context, branch_id: str) -> Any:
    job = ctx.experiments.get(branch_id, KINDS)
    if job is None:
        return error_response(404, "branch_id", f"no branch {branch_id!r}")
    return _summary(ctx, job)


@router.get("/twin/branches/{branch_id}/data", response_class=CsvResponse,
            responses={200: {"description": "one column per channel, SI units in the header"},
                       404: {**JSON_ERROR, "description": "no such branch"}, 409: {**JSON_ERROR, "description": "not done yet"}})
def get_branch_data(ctx: Context, branch_id: str) -> Any:
    job = ctx.experiments.get(branch_id, KINDS)
    if job is None:
        return error_response(404, "branch_id", f"no branch {branch_id!r}")
    if job.result is None:
        return error_response(409, "status", f"branch is {job.status}; data once done")
    return CsvResponse(job.csv())
