"""``GET /rigs``: every rig's catalog (channels, modes, settings with their SI units and ranges),
which clients such as the dashboard's remote link read to command a twin."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.live.api.models import RigCatalog
from server.live.api.schemas import catalogs

router = APIRouter()


@router.get("/rigs", response_model=list[RigCatalog])
def rigs() -> list[dict[str, Any]]:
    return [info.as_dict() for info in catalogs()]
