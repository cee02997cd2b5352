"""``GET /rigs``: every rig's catalog (channels, modes, settings with their SI units and ranges),
which clients such as the dashboard's remote link read to command a twin."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.live.api.models import RigCatalog
from twin.rigs import RIGS, make_rig

router = APIRouter()


@router.get("/rigs", response_model=list[RigCatalog])
def rigs() -> list[dict[str, Any]]:
    return [make_rig(name).info.as_dict() for name in RIGS]
