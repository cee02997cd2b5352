"""The REST API (FastAPI, prefix ``/api``, OpenAPI at ``/docs``): one router per resource
(``health``, ``rigs``, ``network``, ``twin``, ``experiments``, ``sweeps``), its models in
``models`` and its catalog-driven request schemas in ``schemas``. Routes are thin: each hands its
body to the runtime, whose twin validates it.

Errors: 422 names the offending field (``{"detail", "field", "message"}``), 409 for a command
that does not fit the rig or state, 404 for unknown ids, 401 for a missing token when one is
required. A rejected command changes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from server.live.api import schemas
from server.live.api.branches import router as branches_router
from server.live.api.context import ApiContext
from server.live.api.errors import add_error_handlers
from server.live.api.experiments import router as experiments_router
from server.live.api.health import router as health_router
from server.live.api.network import router as network_router
from server.live.api.rigs import router as rigs_router
from server.live.api.sweeps import router as sweeps_router
from server.live.api.twin import router as twin_router
from server.live.http_guard import RestGuard
from server.live.runtime import Runtime
from server.tools.experiments import ExperimentManager
from server.tools.sweeps import SweepManager
from server.wire.origins import OriginPolicy

ROUTERS = (health_router, rigs_router, network_router, twin_router, branches_router, experiments_router, sweeps_router)
"""Every resource's router, all under ``/api``."""


def create_app(runtime: Runtime, experiments: ExperimentManager, *, token: str | None = None,
               sweeps: SweepManager | None = None, host: str = "127.0.0.1", allowed_origins: Sequence[str] = (),
               network: Callable[[], dict[str, Any]] | None = None) -> FastAPI:
    """The FastAPI app over a runtime and an experiment manager.

    Args:
        runtime: the live twin.
        experiments: where ``POST /experiments`` runs.
        sweeps: where ``POST /sweeps`` runs (default: a new manager).
        token: if set, every write endpoint requires ``Authorization: Bearer <token>``.
        host: the address the API is bound to (the Host headers it answers, ``server.wire.origins``).
        allowed_origins: web origins besides its own allowed to write (``--dashboard-origin``).
        network: answers ``GET /network`` (``Service.network``); none: 409.
    """
    app = FastAPIOffline(
        title="maglev-twin",
        description="Digital twin of magnetic-levitation rigs. Units are SI (m, A, N, s, rad).",
    )
    app.state.api = ApiContext(runtime, experiments, sweeps or SweepManager(), network)
    # Host, Origin, token, admission, content type, size, nesting and duplicate keys: before any
    # route (server.live.http_guard).
    app.add_middleware(RestGuard, policy=OriginPolicy(host, allowed_origins), token=token,
                       admissions={("POST", "/api/experiments"): experiments.admission})
    add_error_handlers(app)
    for router in ROUTERS:
        app.include_router(router, prefix="/api")
    app.openapi = _rig_openapi(app, runtime)  # type: ignore[method-assign]
    return app


def _rig_openapi(app: FastAPI, runtime: Runtime) -> Callable[[], dict[str, Any]]:
    """``GET /openapi.json`` (and ``/docs``) describes the twin as it is: its rig's names, ranges
    and examples (``schemas.rig_openapi``), built once per rig and again after a rig switch."""
    documents: dict[str, dict[str, Any]] = {}

    def openapi() -> dict[str, Any]:
        info = runtime.info
        if info.name not in documents:
            documents[info.name] = schemas.rig_openapi(FastAPI.openapi(app), info)
        return documents[info.name]

    return openapi


__all__ = ["ApiContext", "create_app"]
