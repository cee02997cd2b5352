"""``maglev-twin serve``: one runtime, the REST API, the zenoh publisher (and the dashboard),
owned by the FastAPI lifespan: nothing starts at import, everything stops at shutdown."""

from __future__ import annotations

import ipaddress
import logging
import os
import secrets
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Any

import uvicorn
from fastapi import FastAPI

from server.api import create_app
from server.experiments import ExperimentManager
from server.runtime import Runtime
from server.telemetry import ZenohTelemetry, zenoh_config
from server.threads import exit_now

log = logging.getLogger(__name__)
TOKEN_ENV = "MAGLEV_TWIN_TOKEN"
DEFAULT_ZENOH_LISTEN = "tcp/127.0.0.1:7447"


@dataclass
class ServiceSettings:
    """Everything ``serve`` is configured with (one object, passed in; no globals)."""

    rig: str = "balls"
    host: str = "127.0.0.1"
    api_port: int = 8000
    viser_port: int = 8080
    twin_id: str = "twin"
    zenoh_listen: list[str] = field(default_factory=list)
    zenoh_connect: list[str] = field(default_factory=list)
    zenoh_config_file: str | None = None
    zenoh: bool = True
    dashboard: bool = True
    speed: float = 1.0
    seed: int = 0
    frame_s: float = 0.02
    token: str | None = None
    dashboard_host: str | None = None
    dashboard_origins: list[str] = field(default_factory=list)

    @property
    def effective_dashboard_host(self) -> str:
        """The dashboard follows ``host`` only on loopback, and is exposed elsewhere only when
        asked for explicitly (``--dashboard-host``; it then needs the token, see ``web.guard``)."""
        if self.dashboard_host:
            return self.dashboard_host
        return self.host if self.loopback_only else "127.0.0.1"

    @property
    def loopback_only(self) -> bool:
        return is_loopback(self.host)

    def resolved_token(self) -> str | None:
        """The token write endpoints and the dashboard require: --token or the environment,
        else none when everything is bound to loopback, else a fresh random one."""
        hosts = [self.host, self.effective_dashboard_host] if self.dashboard else [self.host]
        return resolve_token(self.token, hosts)


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def resolve_token(given: str | None, hosts: list[str]) -> str | None:
    """``given``, else ``$MAGLEV_TWIN_TOKEN``, else none if every host is loopback, else a
    fresh random token (the rule for ``serve`` and ``dashboard``)."""
    given = given or os.environ.get(TOKEN_ENV) or None
    return given if given or all(is_loopback(h) for h in hosts) else secrets.token_urlsafe(18)


class Service:
    """The long-lived parts of ``serve``."""

    def __init__(self, settings: ServiceSettings) -> None:
        self.settings = settings
        self.token = settings.resolved_token()
        self.runtime = Runtime(settings.rig, twin_id=settings.twin_id, seed=settings.seed, frame_s=settings.frame_s, speed=settings.speed)
        self.experiments = ExperimentManager()
        self.telemetry: ZenohTelemetry | None = None
        self.dashboard: Any = None
        self.app: FastAPI = create_app(self.runtime, self.experiments, token=self.token, lifespan=self.lifespan)

    @property
    def zenoh_listen(self) -> list[str]:
        """Where the embedded peer listens: as given, else 127.0.0.1:7447 unless the twin joins
        routers or brings its own config."""
        s = self.settings
        return s.zenoh_listen or ([] if s.zenoh_connect or s.zenoh_config_file else [DEFAULT_ZENOH_LISTEN])

    def start(self) -> None:
        s = self.settings
        if s.zenoh:
            config = zenoh_config(listen=self.zenoh_listen, connect=s.zenoh_connect, config_file=s.zenoh_config_file)
            self.telemetry = ZenohTelemetry(self.runtime, config)
        if s.dashboard:
            from web.dashboard import Dashboard

            self.dashboard = Dashboard(
                self.runtime, host=s.effective_dashboard_host, port=s.viser_port, allowed_origins=s.dashboard_origins, token=self.token,
            )
        self.experiments.start()
        self.runtime.start()  # last: the first samples already reach the publisher

    def stop(self) -> None:
        if self.dashboard is not None:
            self.dashboard.close()
            self.dashboard = None
        if self.telemetry is not None:
            self.telemetry.close()
            self.telemetry = None
        self.runtime.stop()
        self.experiments.stop()

    def banner(self) -> str:
        s = self.settings
        host = s.host if s.host not in ("0.0.0.0", "::") else "127.0.0.1"
        # Printed after Runtime.start(), which returns once the kernels are compiled: the URLs
        # appear when the twin is ready.
        ready = f"ready (warm-up {self.runtime.warm_up_s:.1f} s)" if self.runtime.ready else "NOT running"
        lines = [f"maglev-twin: rig {s.rig}, twin id {s.twin_id!r}, {ready}"]
        if self.runtime.fault:
            lines.append(f"  fault       {self.runtime.fault} (POST /api/twin/reset)")
        if self.dashboard is not None:
            from web.guard import dashboard_url

            shown = s.effective_dashboard_host if s.effective_dashboard_host not in ("0.0.0.0", "::") else host
            lines.append(f"  dashboard   {dashboard_url(shown, self.dashboard.port, self.token)}")
            if not s.loopback_only and not s.dashboard_host:
                lines.append("              (loopback only; --dashboard-host exposes it, behind the same token)")
        lines.append(f"  REST API    http://{host}:{s.api_port}/api   (docs http://{host}:{s.api_port}/docs)")
        if self.telemetry is not None:
            where = self.zenoh_listen or s.zenoh_connect or [f"as configured in {s.zenoh_config_file}"]
            lines.append(f"  zenoh       {', '.join(where)}   keys maglev/{s.twin_id}/state|events|snapshot")
        if self.token:
            lines.append(f"  write endpoints need 'Authorization: Bearer {self.token}'")
        lines.append("  Ctrl-C stops")
        return "\n".join(lines)

    @asynccontextmanager
    async def lifespan(self, _app: FastAPI) -> AsyncIterator[None]:
        self.start()
        print(self.banner(), file=sys.stderr, flush=True)
        try:
            yield
        finally:
            self.stop()


def serve(settings: ServiceSettings) -> int:
    """Run the service until Ctrl-C (uvicorn handles the signal; the lifespan cleans up)."""
    service = Service(settings)
    config = uvicorn.Config(
        service.app, host=settings.host, port=settings.api_port, log_level="warning",
        timeout_graceful_shutdown=1, lifespan="on", workers=1,
    )
    server = uvicorn.Server(config)
    try:
        server.run()
    except KeyboardInterrupt:  # uvicorn re-raises the signal once it has shut down cleanly
        pass
    exit_now(0)  # everything we own was closed by the lifespan
