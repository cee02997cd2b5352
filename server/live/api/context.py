"""What the routers work on, handed to them as a FastAPI dependency: one ``ApiContext`` per app,
on ``app.state.api``, so that the routers are plain module-level ``APIRouter`` objects that
close over nothing and several apps (tests) can share them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Request

from server.live.runtime import Runtime
from server.tools.experiments import ExperimentManager
from server.tools.sweeps import SweepManager


@dataclass(frozen=True)
class ApiContext:
    """The collaborators of one app's routes.

    Attributes:
        runtime: the live twin.
        experiments: where ``POST /experiments`` runs.
        sweeps: where ``POST /sweeps`` runs.
        network: answers ``GET /network`` (``Service.network``); None: the twin has no zenoh
            network (an embedded app) and the route answers 409.
    """

    runtime: Runtime
    experiments: ExperimentManager
    sweeps: SweepManager
    network: Callable[[], dict[str, Any]] | None = None


async def api_context(request: Request) -> ApiContext:
    """The context of the app serving ``request`` (async: no thread-pool hop per request)."""
    return request.app.state.api


Context = Annotated[ApiContext, Depends(api_context)]
"""A route parameter of this type receives its app's ``ApiContext``."""
