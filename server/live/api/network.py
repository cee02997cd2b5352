"""``GET /network``: the twins this twin sees over zenoh (``server.wire.discovery``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.live.api.context import Context
from server.live.api.errors import error_response
from server.live.api.models import ErrorBody, Network

router = APIRouter()


@router.get("/network", response_model=Network, responses={409: {"model": ErrorBody, "description": "no zenoh network here"}})
def get_network(ctx: Context) -> Any:
    """The twins reachable on this twin's zenoh network, with their rig, sim time, real-time
    factor and URLs (``server.wire.discovery``; about a millisecond, at most 1 s when a twin does
    not answer)."""
    if ctx.network is None:
        return error_response(409, "network", "this twin has no zenoh network (an embedded app)")
    return ctx.network()
