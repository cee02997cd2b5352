"""``maglev-twin serve``: one runtime, the REST API, the zenoh publisher (and the dashboard).
Nothing starts at import; ``serve`` checks the settings, binds the API port, starts everything
(so a bad flag, a port in use or a zenoh endpoint that cannot open is one line and exit code 2,
before anything runs), then hands the bound socket to uvicorn, and stops everything at
shutdown."""

from __future__ import annotations

import errno
import logging
import os
import signal
import socket
import sys
import threading
from typing import Any
from urllib.parse import quote

import uvicorn
from fastapi import FastAPI

from server.live.api import create_app
from server.live.external_io import ZenohIO
from server.live.external_port import ExternalPort
from server.live.runtime import Runtime
from server.live.telemetry import ZenohTelemetry
from server.settings import DEFAULT_ZENOH_LISTEN, ServiceSettings
from server.tools.experiments import ExperimentManager
from server.wire.discovery import api_base, discover
from server.wire.messages import announcement
from server.wire.session import config_mode, open_session, unreachable, zenoh_config, zenoh_message
from server.wire.threads import exit_now
from twin.errors import ValidationError
from twin.external import ExternalTiming
from twin.history import HistoryLimits

log = logging.getLogger(__name__)
class Service:
    """The long-lived parts of ``serve``."""

    def __init__(self, settings: ServiceSettings) -> None:
        self.settings = settings
        self.token = settings.resolved_token()
        external = ExternalPort(ExternalTiming(timeout_s=settings.external_timeout_s), settings.external_deadline)
        history = HistoryLimits(window_s=settings.history_s, max_bytes=int(settings.history_mb * 1e6))
        self.runtime = Runtime(settings.rig, twin_id=settings.twin_id, seed=settings.seed, frame_s=settings.frame_s, speed=settings.speed,
                               external=external, history=history, settings=settings.rig_settings())
        self.experiments = ExperimentManager()
        self.telemetry: ZenohTelemetry | None = None
        self.dashboard: Any = None
        self._stopping = threading.Event()
        self._connector: threading.Thread | None = None
        self.app: FastAPI = create_app(self.runtime, self.experiments, token=self.token, host=settings.host,
                                       allowed_origins=settings.dashboard_origins, network=self.network)

    @property
    def zenoh_listen(self) -> list[str]:
        """Where the embedded peer listens: as given, else 127.0.0.1:7447 unless the twin joins
        routers or brings its own config."""
        s = self.settings
        return s.zenoh_listen or ([] if s.zenoh_connect or s.zenoh_config_file else [DEFAULT_ZENOH_LISTEN])

    @property
    def zenoh_state(self) -> str:
        """``off`` (--no-zenoh), ``connecting`` (a client whose router is not up yet) or ``connected``."""
        if self.telemetry is not None:
            return "connected"
        return "connecting" if self._connector is not None and self._connector.is_alive() else "off"

    def announcement(self) -> dict[str, Any]:
        """What this twin announces on ``maglev/<twin-id>/info`` (``server.wire.discovery``)."""
        s = self.settings
        api = api_base(s.api_url) if s.api_url else f"http://{advertised_host(s.host)}:{s.api_port}/api"
        dashboard = None
        if self.dashboard is not None:
            dashboard = s.dashboard_url or f"http://{advertised_host(s.effective_dashboard_host)}:{self.dashboard.port}/"
        urls = {"api_url": api, "dashboard_url": dashboard, "token_required": bool(self.token), "hostname": socket.gethostname(),
                "pid": os.getpid(), "zenoh": self.zenoh_state}
        return announcement(self.runtime.status(), urls)

    def network(self) -> dict[str, Any]:
        """``GET /api/network``: the twins this one's zenoh session reaches (itself included)."""
        telemetry = self.telemetry
        if telemetry is None:
            twins = [{**self.announcement(), "answered": True}]
        else:
            twins = discover(telemetry.session)
        return {"twin_id": self.settings.twin_id, "zenoh": self.zenoh_state, "twins": twins}

    def start(self) -> None:
        """Start zenoh, the dashboard, the experiment worker and the live loop.

        Raises:
            ValidationError: zenoh cannot open as configured, or the dashboard's port is taken
                (the field names the flag).
        """
        s = self.settings
        if s.zenoh:
            self.open_telemetry(self._zenoh_config())
        if s.dashboard:
            from server.live.link import LocalLink
            from web.dashboard import Dashboard

            try:
                self.dashboard = Dashboard(
                    LocalLink(self.runtime, self.experiments), host=s.effective_dashboard_host, port=s.viser_port, allowed_origins=s.dashboard_origins,
                    token=self.token, light_scene=s.light_scene,
                )
            except OSError as error:
                if error.errno == errno.EADDRINUSE:
                    raise ValidationError("--viser-port", f"{s.effective_dashboard_host}:{s.viser_port} is in use "
                                                          "(another maglev-twin? pick another --viser-port)") from None
                raise ValidationError("--dashboard-host", f"cannot serve the dashboard: {error.strerror or error}") from None
        self.experiments.start()
        self.runtime.start()  # last: the first samples already reach the publisher

    def _zenoh_config(self) -> Any:
        """The zenoh config, each endpoint and the file checked alone first, so that a bad one is
        named (zenoh's own errors name neither the flag nor, for a file, the path)."""
        import zenoh

        s = self.settings
        if s.zenoh_config_file:
            try:
                zenoh_config(config_file=s.zenoh_config_file)
            except zenoh.ZError as error:
                raise ValidationError("--zenoh-config", f"{s.zenoh_config_file}: {zenoh_message(error)}") from None
        for flag, endpoints in (("--zenoh-listen", self.zenoh_listen), ("--zenoh-connect", s.zenoh_connect)):
            for endpoint in endpoints:
                try:
                    zenoh_config(**{"listen" if flag == "--zenoh-listen" else "connect": [endpoint]})
                except zenoh.ZError as error:
                    raise ValidationError(flag, f"{endpoint}: {zenoh_message(error)}") from None
        return zenoh_config(mode=s.effective_zenoh_mode, listen=self.zenoh_listen, connect=s.zenoh_connect, config_file=s.zenoh_config_file)

    def open_telemetry(self, config: Any) -> None:
        """Open zenoh and start publishing; a client whose router is not up yet keeps trying
        in the background (the twin runs meanwhile; ``zenoh_state`` says so).

        Raises:
            ValidationError: zenoh refused the config (a port in use, a bad address).
        """
        import zenoh

        try:
            session = zenoh.open(config)
        except zenoh.ZError as error:
            if unreachable(error) and config_mode(config) == "client":
                self._connector = threading.Thread(target=self._connect_later, args=(config,), name="maglev-zenoh-connect", daemon=True)
                self._connector.start()
                return
            field = "--zenoh-listen" if self.zenoh_listen else ("--zenoh-connect" if self.settings.zenoh_connect else "--zenoh-config")
            raise ValidationError(field, f"zenoh could not open: {zenoh_message(error)}") from None
        self._publish_on(session)

    def _publish_on(self, session: Any) -> None:
        """Telemetry, the announcement and mode external's io keys on an open session."""
        s = self.settings
        self.runtime.external.attach(ZenohIO(session, s.twin_id, self.runtime.external_spec, timing=s.external_timing,
                                             lost_after_s=max(s.external_timeout_s or 0.0, 0.5)))
        self.telemetry = ZenohTelemetry(self.runtime, session, describe=self.announcement)

    def _connect_later(self, config: Any) -> None:
        import zenoh

        try:
            session = open_session(config, self._stopping)
        except zenoh.ZError as error:
            log.error("zenoh could not open: %s", zenoh_message(error))
            return
        if session is None:  # stopped first
            return
        self._publish_on(session)
        print(f"maglev-twin: zenoh connected to {', '.join(self.settings.zenoh_connect)}: publishing", file=sys.stderr, flush=True)

    def stop(self) -> None:
        self._stopping.set()
        if self._connector is not None:
            self._connector.join(timeout=2)
        if self.dashboard is not None:
            self.dashboard.close()
            self.dashboard = None
        self.runtime.external.detach()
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
            url = dashboard_url(shown, self.dashboard.port, self.token)
            if s.dashboard_url:  # what others reach (a container's published port, a proxy)
                url = s.dashboard_url + (f"?token={quote(self.token, safe='')}" if self.token else "") + f"   (here {url})"
            lines.append(f"  dashboard   {url}")
            if not s.loopback_only and not s.dashboard_host:
                lines.append("              (loopback only; --dashboard-host exposes it, behind the same token)")
        api = api_base(s.api_url) if s.api_url else f"http://{host}:{s.api_port}/api"
        here = f", here http://{host}:{s.api_port}/api" if s.api_url else ""
        lines.append(f"  REST API    {api}   (docs {api.removesuffix('/api').rstrip('/')}/docs{here})")
        if s.zenoh:
            where = self.zenoh_listen or s.zenoh_connect or [f"as configured in {s.zenoh_config_file}"]
            mode = f"{s.effective_zenoh_mode} " if s.effective_zenoh_mode else ""
            waiting = "   (no router yet: publishing once it is up)" if self.zenoh_state == "connecting" else ""
            lines.append(f"  zenoh       {mode}{', '.join(where)}   keys maglev/{s.twin_id}/state|events|snapshot|info{waiting}")
        if self.token:
            lines.append(f"  write endpoints need 'Authorization: Bearer {self.token}'")
        lines.append("  Ctrl-C stops")
        return "\n".join(lines)



def advertised_host(host: str) -> str:
    """The host name a URL to this machine is announced with: a wildcard bind announces the
    machine's name (``--api-url`` overrides it where that is not what others reach)."""
    if host in ("0.0.0.0", "::", ""):
        return socket.getfqdn()
    return f"[{host}]" if ":" in host else host


def bind_api_socket(host: str, port: int) -> socket.socket:
    """The API's listening socket, bound before anything starts (uvicorn is handed it).

    Raises:
        ValidationError: the address cannot be bound (``--api-port`` in use, ``--host`` unknown).
    """
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)  # proto set: asyncio then sets TCP_NODELAY on each connection
    except OSError as error:
        raise ValidationError("--host", f"{host}: {error.strerror or error}") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as error:
        sock.close()
        if error.errno == 98:  # EADDRINUSE
            raise ValidationError("--api-port", f"{host}:{port} is in use (another maglev-twin? pick another --api-port)") from None
        raise ValidationError("--host", f"cannot listen on {host}:{port}: {error.strerror or error}") from None
    sock.set_inheritable(True)
    return sock


def serve(settings: ServiceSettings) -> int:
    """Run the service until Ctrl-C (uvicorn handles the signal; ``finally`` cleans up).

    Raises:
        ValidationError: a setting, the API port or zenoh's config is refused (names the flag),
            before anything keeps running.
    """
    settings.validate()
    sock = bind_api_socket(settings.host, settings.api_port)
    service = Service(settings)
    try:
        service.start()
    except BaseException as error:  # a refused zenoh endpoint, or Ctrl-C while the kernels compile
        service.stop()
        sock.close()
        if isinstance(error, KeyboardInterrupt):
            exit_now(0)
        raise
    print(service.banner(), file=sys.stderr, flush=True)
    config = uvicorn.Config(service.app, log_level="warning", timeout_graceful_shutdown=1, lifespan="off", workers=1)
    server = uvicorn.Server(config)
    # uvicorn shuts down on SIGINT and SIGTERM, then raises the signal again for the handler it
    # found: SIGTERM's default would end the process before the ``finally`` below stops the
    # experiment workers (orphans of 210 MB each), and as a container's PID 1 it would be
    # ignored, so that ``docker stop`` waits for its SIGKILL. SIGTERM is Ctrl-C here.
    previous_term = signal.signal(signal.SIGTERM, _interrupt)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # uvicorn re-raises the signal once it has shut down cleanly
        pass
    finally:
        service.stop()
        signal.signal(signal.SIGTERM, previous_term)
    exit_now(0)  # everything we own is closed


def _interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt
