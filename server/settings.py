"""The settings of ``serve``: one object, the single source of every default (the CLI reads its
defaults from it), validated before anything starts."""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from server.wire.keys import TWIN_ID
from twin.errors import ValidationError
from twin.rigs import DEFAULT_RIG

TOKEN_ENV = "MAGLEV_TWIN_TOKEN"
DEFAULT_ZENOH_LISTEN = "tcp/127.0.0.1:7447"


@dataclass
class ServiceSettings:
    """Everything ``serve`` is configured with (one object, passed in; no globals)."""

    rig: str = DEFAULT_RIG
    host: str = "127.0.0.1"
    api_port: int = 8000
    viser_port: int = 8080
    twin_id: str = "twin"
    zenoh_listen: list[str] = field(default_factory=list)
    zenoh_connect: list[str] = field(default_factory=list)
    zenoh_config_file: str | None = None
    zenoh_mode: str | None = None  # peer or client; None: client when it only connects, else the file's or peer
    zenoh: bool = True
    dashboard: bool = True
    speed: float = 1.0
    seed: int = 0
    frame_s: float = 0.02
    token: str | None = None
    dashboard_host: str | None = None
    dashboard_origins: list[str] = field(default_factory=list)
    light_scene: bool = False  # the dashboard's 3D scene lit plainly: no shadows, no environment map (software WebGL)
    external_timing: str = "realtime"  # mode external: realtime (a deadline per tick) or lockstep
    external_deadline: float = 0.8  # realtime: the reply's deadline, a fraction of the tick period
    external_timeout_s: float | None = None  # no accepted reply for this long (simulated s): lost; None: the rig's
    history_s: float = 600.0  # simulated seconds of the past kept for rewinds and branches (twin.history)
    history_mb: float = 200.0  # most memory for that past, MB (the window shrinks first)
    params_file: str | None = None  # a rig as built: its calibrated params (maglev-twin fit's JSON), rig_settings()
    api_url: str | None = None  # announced on the network instead of http://<host>:<api-port>/api
    dashboard_url: str | None = None  # likewise for the dashboard

    @property
    def effective_zenoh_mode(self) -> str | None:
        """``--zenoh-mode``; else client when the twin joins routers without listening itself
        (a star around routers: no peer-to-peer links, nothing to gossip); else the config
        file's mode (None), else peer."""
        if self.zenoh_mode:
            return self.zenoh_mode
        if self.zenoh_connect and not self.zenoh_listen:
            return "client"
        return None if self.zenoh_config_file else "peer"

    def validate(self) -> None:
        """Refuse, naming the flag, what would fail later or do harm: a port outside 1..65535, a
        twin id that is not one zenoh key segment (``/`` would publish under another twin's
        keys, ``*``/``**`` on a wildcard key every subscriber of ``maglev/**`` matches).

        Raises:
            ValidationError: the field is the command-line flag.
        """
        for flag, port in (("--api-port", self.api_port), ("--viser-port", self.viser_port)):
            if not 1 <= port <= 65535:
                raise ValidationError(flag, f"{port} is not a TCP port (1..65535)")
        if not TWIN_ID.fullmatch(self.twin_id):
            raise ValidationError("--twin-id", f"{self.twin_id!r} is not one key segment: use letters, digits, '_', '-' or '.' "
                                               "(no '/', '*', '$', '?', '#'), at most 64 characters, starting with a letter or digit")
        if self.zenoh_mode == "client" and self.zenoh_listen:
            raise ValidationError("--zenoh-listen", "a zenoh client does not listen: give --zenoh-mode peer, or connect only")
        if self.effective_zenoh_mode == "client" and not self.zenoh_connect and not self.zenoh_config_file:
            raise ValidationError("--zenoh-connect", "a zenoh client needs a router to connect to (--zenoh-connect tcp/HOST:7447)")
        if not 0.05 <= self.external_deadline <= 1.0:
            raise ValidationError("--external-deadline", f"{self.external_deadline:g} is not a fraction of the tick period in 0.05..1")
        if self.external_timeout_s is not None and not 0.001 <= self.external_timeout_s <= 60.0:
            raise ValidationError("--external-timeout", f"{self.external_timeout_s:g} s is outside 0.001..60 s")
        if not 0.0 <= self.history_s <= 86_400.0:
            raise ValidationError("--history", f"{self.history_s:g} s is outside 0..86400 s (0: no rewinds)")
        if not 1.0 <= self.history_mb <= 65_536.0:
            raise ValidationError("--history-mb", f"{self.history_mb:g} MB is outside 1..65536 MB")
        for flag, url in (("--api-url", self.api_url), ("--dashboard-url", self.dashboard_url)):
            if url is not None and not re.fullmatch(r"https?://[^\s/]+(/\S*)?", url):
                raise ValidationError(flag, f"{url!r} is not an http(s) URL")
        self.rig_settings()

    def rig_settings(self) -> dict[str, Any]:
        """The dotted settings the twin starts with: ``--params``' file, a ``maglev-twin fit``
        result (its ``params``, for its ``rig``) or a plain object of params (``{"m4_wb": ...}``
        or ``{"params.m4_wb": ...}``), checked against the rig as any setting is.

        Raises:
            ValidationError: field ``--params``: unreadable, of another rig, or a value the rig refuses (named).
        """
        if self.params_file is None:
            return {}
        from twin.commands import apply_commands, commands_from_settings, default_settings
        from twin.errors import TwinError
        from twin.rigs import make_rig

        try:
            data = json.loads(Path(self.params_file).read_text())
        except (OSError, ValueError) as error:
            raise ValidationError("--params", f"{self.params_file}: {error}") from None
        if not isinstance(data, dict):
            raise ValidationError("--params", f"{self.params_file}: expected a JSON object")
        if data.get("rig", self.rig) != self.rig:
            raise ValidationError("--params", f"{self.params_file} calibrates rig {data['rig']}, not --rig {self.rig}")
        values = data.get("params", data)
        if not isinstance(values, dict):
            raise ValidationError("--params", f"{self.params_file}: 'params' is not an object")
        settings = {name if name.startswith("params.") else f"params.{name}": value for name, value in values.items()}
        rig = make_rig(self.rig)
        try:
            apply_commands(rig, default_settings(rig), commands_from_settings(settings))
        except TwinError as error:
            raise ValidationError("--params", f"{self.params_file}: {error.field}: {error.message}") from None
        return settings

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
