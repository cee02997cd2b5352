"""Which ``Host`` headers and ``Origin`` s are the service's own: one policy for the REST API
(``server.live.http_guard``) and the dashboard's websocket (``web.guard``).

- **Host** (DNS rebinding): a page on ``evil.example`` whose DNS is rebound to 127.0.0.1 reaches
  us with ``Host: evil.example``. The names we answer to are the ones we are bound to,
  ``localhost``, this machine's name when bound to a wildcard, and IP literals (an IP literal
  cannot be rebound).
- **Origin** (CSRF): a browser names the page that sent a request. Ours is
  ``http(s)://<Host>`` where the Host passes the check above; any other needs to be allowed
  explicitly (``--dashboard-origin``).
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Sequence
from urllib.parse import urlsplit

WILDCARDS = ("0.0.0.0", "::", "")


def normalize_origin(text: str) -> str:
    """``"HTTP://Host.Example:80/"`` -> ``"http://host.example"``: an origin as browsers send it.

    Raises:
        ValueError: not ``http(s)://host[:port]``.
    """
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError as error:
        raise ValueError(f"not an origin: {text!r} ({error})") from None
    if parts.scheme.lower() not in ("http", "https") or not parts.hostname or parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"not an origin: {text!r} (expected http://host[:port] or https://host[:port])")
    scheme, name = parts.scheme.lower(), parts.hostname.lower()
    name = f"[{name}]" if ":" in name else name
    default = {"http": 80, "https": 443}[scheme]
    return f"{scheme}://{name}" if port in (None, default) else f"{scheme}://{name}:{port}"


def is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


def host_name(host_header: str) -> str | None:
    """The name part of a ``Host`` header (``"[::1]:8000"`` -> ``"::1"``), None if malformed."""
    try:
        parts = urlsplit("//" + host_header.strip())
        parts.port  # noqa: B018 - raises on a malformed port
    except ValueError:
        return None
    return (parts.hostname or "").lower() or None


class OriginPolicy:
    """The names and origins that count as the service's own.

    Args:
        host: the bind address (its name counts as ours; a wildcard adds this machine's name).
        allowed_origins: other origins allowed to write (normalized by ``normalize_origin``).
    """

    def __init__(self, host: str, allowed_origins: Sequence[str] = ()) -> None:
        self.allowed = frozenset(normalize_origin(o) for o in allowed_origins)
        names = {"localhost"}
        if host not in WILDCARDS:
            names.add(host.lower().strip("[]"))
        else:
            names.add(socket.gethostname().lower())
        self.names = frozenset(names)

    def host_allowed(self, host_header: str | None) -> bool:
        """A ``Host`` header naming us (see the module docstring)."""
        if not host_header:
            return False
        name = host_name(host_header)
        return name is not None and (name in self.names or is_ip(name))

    def origin_allowed(self, origin: str, host_header: str | None) -> bool:
        """``origin`` is allowed explicitly, or is ``http(s)://<Host>`` for a Host naming us."""
        origin = origin.strip().lower()
        if origin in self.allowed:
            return True
        if not host_header:
            return False
        host_header = host_header.strip().lower()
        return origin in (f"http://{host_header}", f"https://{host_header}") and self.host_allowed(host_header)


__all__ = ["OriginPolicy", "normalize_origin", "is_ip", "host_name", "WILDCARDS"]
