"""``GET /health``: whether the twin's loop runs, for probes and orchestrators."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.live.api.context import Context
from server.live.api.models import Health

router = APIRouter()


@router.get("/health", response_model=Health)
def health(ctx: Context) -> dict[str, Any]:
    """``status`` ok/stopped (the loop), ``ready`` (kernels compiled, loop running), ``fault``
    (the rig's failure or latched fault, '' when none): the service answers through a fault."""
    status = ctx.runtime.status()
    return {
        "status": "ok" if status["alive"] else "stopped", "ready": status["ready"], "rig": status["rig"],
        "sim_time_s": status["sim_time_s"], "fault": status["fault"],
    }
