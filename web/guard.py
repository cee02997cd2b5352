"""The dashboard's websocket guard: which browsers may drive the twin through viser.

viser serves its page and its websocket on one port, and its websocket accepts any ``Origin``:
without this guard any web page open in the user's browser could connect to
``ws://127.0.0.1:8080`` and change gains or pause the twin. ``serve_viser`` starts the viser
server with a check in front of every HTTP request and websocket upgrade:

- **Origin.** An upgrade carrying an ``Origin`` is accepted when that origin is the dashboard's
  own: ``Origin`` equals ``http(s)://<Host header>`` and the Host names an IP address,
  ``localhost``, the host the dashboard is bound to, or (bound to a wildcard) this machine's
  name; a DNS name anybody else controls could be rebound to us, an IP literal cannot. Any port
  counts, so an ``ssh -L`` forward works. Other origins need ``allowed_origins``
  (``--dashboard-origin``); everything else gets HTTP 403.
- **No Origin.** Browsers always send one on websockets; a client without it is a script. It
  is accepted like the REST API's loopback writes are: freely when there is no token, and
  with a token only when it presents the token (``?token=`` on the websocket URL or
  ``Authorization: Bearer``).
- **Token.** With a token (``Service.token``: off loopback, or ``--token``), the viser client
  cannot carry it to its websocket: it builds the websocket URL from the page URL without its
  query string (``getDefaultServerFromUrl`` in viser's ``client/src/App.tsx``). So the page
  URL ``/?token=...`` answers with a redirect to ``/`` (the token leaves the address bar) that
  sets an HttpOnly session cookie holding an HMAC of the token (not the token: the cookie
  also reaches other ports of the host); the page and the upgrade need that cookie or the
  token itself, compared with ``hmac.compare_digest``. Without it the page is a short 401
  text saying where the token is printed, and an upgrade gets HTTP 401. The cookie is
  SameSite=Lax, not Strict, so that the printed URL also works when clicked in another web
  page; what keeps other pages off the websocket is the Origin check, cookie or not.

How it is hooked in: viser 1.1.1 calls ``websockets.asyncio.server.serve(...,
process_request=viser_http_server)`` from ``WebsockServer._background_worker`` (in
``viser/infra/_infra.py``) and offers no public hook to vet a connection. A checking proxy in
front of viser would add a hop, a thread and a second port (and ``ViserServer.get_port`` would
report the wrong one); instead, only while ``viser.ViserServer(...)`` is being constructed
(its server thread calls ``serve`` before the constructor returns) and under a lock,
``websockets.asyncio.server.serve`` is replaced by a function that wraps the
``process_request`` it is given, when that is viser's ``viser_http_server``, with the check;
any other call passes through untouched. If viser stops calling ``serve`` that way, the wrap
never happens and ``serve_viser`` stops the server and raises: the dashboard fails closed, never
silently unguarded. ``tests/test_dashboard_security.py`` pins the viser versions this was
checked against and tests the refusals themselves.
"""

from __future__ import annotations

import contextlib
import errno
import hmac
import http
import io
import logging
import threading
from collections.abc import Callable, Sequence
from hashlib import sha256
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qsl, quote, urlencode, urlsplit

from server.wire.origins import WILDCARDS, OriginPolicy

if TYPE_CHECKING:  # viser is imported when a server starts: the CLI parses --dashboard-origin without it
    import viser

log = logging.getLogger(__name__)
VISER_PROCESS_REQUEST = "viser_http_server"
"""The name of the ``process_request`` viser passes to ``websockets.asyncio.server.serve``."""
_PATCH_LOCK = threading.Lock()


def dashboard_url(host: str, port: int, token: str | None = None) -> str:
    """The address a browser opens: a wildcard bind shown as 127.0.0.1, the token in the query."""
    host = "127.0.0.1" if host in WILDCARDS else host
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{port}/" + (f"?token={quote(token, safe='')}" if token else "")


class Guard:
    """The check ``serve_viser`` puts in front of viser's ``process_request``.

    Args:
        host: the dashboard's bind address (its names count as its own origin).
        allowed_origins: other origins that may connect (normalized by ``normalize_origin``).
        token: when set, the page and the websocket need it (see the module docstring).
    """

    def __init__(self, host: str, allowed_origins: Sequence[str] = (), token: str | None = None) -> None:
        self.policy = OriginPolicy(host, allowed_origins)
        self.token = token or None
        secret = (token or "").encode()
        self.cookie_name = "maglev_twin_dashboard_" + hmac.new(secret, b"maglev-twin dashboard cookie name", sha256).hexdigest()[:12]
        self.cookie_value = hmac.new(secret, b"maglev-twin dashboard session", sha256).hexdigest()
        self.installed = False  # set when viser's process_request was wrapped
        self._logged: set[str] = set()

    # ---------------------------------------------------------------------------- decisions
    def origin_allowed(self, origin: str, host_header: str | None) -> bool:
        return self.policy.origin_allowed(origin, host_header)

    def _token_matches(self, presented: str) -> bool:
        assert self.token is not None
        return hmac.compare_digest(presented.encode(), self.token.encode())

    def _cookie_matches(self, request: Any) -> bool:
        for header in request.headers.get_all("Cookie"):
            for pair in header.split(";"):
                name, _, value = pair.strip().partition("=")
                if name == self.cookie_name and hmac.compare_digest(value.strip().encode(), self.cookie_value.encode()):
                    return True
        return False

    def _query_tokens(self, request: Any) -> list[str]:
        return [v for k, v in parse_qsl(urlsplit(request.path).query, keep_blank_values=True) if k == "token"]

    def _presents_token(self, request: Any) -> bool:
        if self._cookie_matches(request) or any(self._token_matches(t) for t in self._query_tokens(request)):
            return True
        for header in request.headers.get_all("Authorization"):
            scheme, _, value = header.strip().partition(" ")
            if scheme.lower() == "bearer" and self._token_matches(value.strip()):
                return True
        return False

    def check(self, connection: Any, request: Any) -> Any:
        """A refusal (a websockets ``Response``), or None to let viser handle the request."""
        if request.headers.get_all("Upgrade"):  # any upgrade attempt, however spelled
            origins = request.headers.get_all("Origin")
            if len(origins) > 1 or (origins and not self.origin_allowed(origins[0], self._host(request))):
                self._log_refusal(origins)
                return connection.respond(http.HTTPStatus.FORBIDDEN,
                                          "This origin may not connect to the maglev-twin dashboard (--dashboard-origin allows one).\n")
            if self.token is not None and not self._presents_token(request):
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "The maglev-twin dashboard needs its token.\n")
            return None
        if self.token is None:
            return None
        query_tokens = self._query_tokens(request)
        if query_tokens and all(self._token_matches(t) for t in query_tokens):
            return self._redirect_with_cookie(connection, request)
        if not query_tokens and self._cookie_matches(request):
            return None
        response = connection.respond(
            http.HTTPStatus.UNAUTHORIZED,
            "This maglev-twin dashboard needs its token: open the URL that `maglev-twin serve` (or `dashboard`) printed,\n"
            "http://<host>:<port>/?token=...  (the token is also the one write endpoints of the REST API need).\n",
        )
        response.headers["Cache-Control"] = "no-store"
        return response

    def _host(self, request: Any) -> str | None:
        hosts = request.headers.get_all("Host")
        return hosts[0] if len(hosts) == 1 else None

    def _redirect_with_cookie(self, connection: Any, request: Any) -> Any:
        # Always to "/" (viser serves one page): the path is never echoed into Location.
        rest = urlencode([(k, v) for k, v in parse_qsl(urlsplit(request.path).query, keep_blank_values=True) if k != "token"])
        response = connection.respond(http.HTTPStatus.SEE_OTHER, "See /\n")
        response.headers["Location"] = "/" + (f"?{rest}" if rest else "")
        response.headers["Set-Cookie"] = f"{self.cookie_name}={self.cookie_value}; Path=/; HttpOnly; SameSite=Lax"
        response.headers["Cache-Control"] = "no-store"
        return response

    def _log_refusal(self, origins: list[str]) -> None:
        shown = ", ".join(origins)
        if shown not in self._logged and len(self._logged) < 100:
            self._logged.add(shown)
            log.warning("dashboard: refused a websocket from origin %s (not the dashboard's own; --dashboard-origin allows one)", shown)

    def wrap(self, process_request: Callable[..., Any]) -> Callable[..., Any]:
        def guarded(connection: Any, request: Any) -> Any:
            refusal = self.check(connection, request)
            return refusal if refusal is not None else process_request(connection, request)

        self.installed = True
        return guarded


def serve_viser(host: str, port: int, *, allowed_origins: Sequence[str] = (), token: str | None = None) -> viser.ViserServer:
    """A started viser server on ``host:port`` whose page and websocket ``Guard`` checks.

    Raises:
        RuntimeError: viser no longer starts its server the way the guard hooks into (it is
            stopped again: the dashboard never runs unguarded).
        OSError: ``EADDRINUSE``, ``port`` is taken (viser would silently take the next free one:
            the dashboard would not be where its URL says).
    """
    import viser
    import websockets.asyncio.server as ws_server

    guard = Guard(host, allowed_origins, token)
    with _PATCH_LOCK:
        real_serve = ws_server.serve

        def guarded_serve(*args: Any, **kwargs: Any) -> Any:
            inner = kwargs.get("process_request")
            if getattr(inner, "__name__", None) == VISER_PROCESS_REQUEST:
                kwargs["process_request"] = guard.wrap(inner)
            return real_serve(*args, **kwargs)

        ws_server.serve = guarded_serve
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # viser prints its own URL box; serve prints ours
                server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = real_serve
    if port and server.get_port() != port:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        raise OSError(errno.EADDRINUSE, f"{host}:{port} is in use (viser offered {server.get_port()} instead)")
    if not guard.installed:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        raise RuntimeError(
            f"viser {viser.__version__} no longer passes {VISER_PROCESS_REQUEST} to websockets.asyncio.server.serve: "
            "the dashboard's Origin/token guard (web/guard.py) cannot be installed, so the dashboard is not started"
        )
    return server
