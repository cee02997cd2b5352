"""The dashboard's websocket guard (work in progress: the issue-8 security helper owns this
module). ``serve_viser`` starts the viser server the dashboard draws on."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence

import viser


def serve_viser(host: str, port: int, *, allowed_origins: Sequence[str] = (), token: str | None = None) -> viser.ViserServer:
    """A started viser server on ``host:port``."""
    del allowed_origins, token
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its own URL box; serve prints ours
        return viser.ViserServer(host=host, port=port, verbose=False)
