"""What every REST request passes before a route sees it (a pure ASGI middleware).

A web page the user happens to open can send requests to ``127.0.0.1:8000`` from their browser:
a "simple" cross-origin request (``POST`` with ``Content-Type: text/plain``, no preflight)
reaches the route, and a DNS name rebound to 127.0.0.1 even makes the page same-origin with us.
So, in this order (each refusal is ``{"detail", "field", "message"}`` like every other error):

1. **Host** (every request): one ``Host`` header naming us (``server.wire.origins``), else 400 ``host``.
2. **Writes** (POST, PUT, PATCH, DELETE):
   - **Origin**: absent (a script) or the service's own / allowed (``--dashboard-origin``), else
     403 ``origin``.
   - **Token**, when there is one: ``Authorization: Bearer <token>`` (the scheme in any case, as
     HTTP allows), else 401 ``authorization``. Checked before the body, so a request without
     the token learns nothing about what a valid body looks like.
   - **Content-Type**: ``application/json`` whenever there is a body or a content type, else
     415 ``content-type``. A form or text body is never a command.
   - **Admission**, on the routes that have one (``POST /api/experiments``): a place among the
     few requests of that kind taken in at once, held until the route answers, else 503 with
     ``Retry-After``. Before the body is read, so a refused request costs no parse: 50
     concurrent bodies of 419 kB, each parsed here, held the event loop for 2 s.
   - **Size**: at most ``max_body_bytes``, else 413 ``body`` (refused from ``Content-Length``
     before reading, or as soon as the stream passes the limit).
   - **Nesting**: at most ``MAX_JSON_DEPTH`` arrays and objects deep, else 422 ``body``. The
     deepest body the API takes is 4 levels; about 1000 levels took Python's JSON parser past
     its recursion limit, and the ``RecursionError`` answered 500.
   - **Duplicate keys**: ``{"z1": 0.5, "z1": 0.0176}`` means two things; JSON parsers keep one
     silently. Refused with 422 naming the key.

The body is read once here and handed on to the route unchanged.
"""

from __future__ import annotations

import contextlib
import hmac
import json
import re
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from typing import Any

import anyio.to_thread
import numpy as np

from server.wire.origins import OriginPolicy
from twin.errors import BusyError

MAX_BODY_BYTES = 1 << 20
"""1 MiB: a schedule of ~20,000 commands; the largest body the API takes."""
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
MAX_JSON_DEPTH = 32
"""Arrays and objects nested in a body, at most (the API's deepest takes 4)."""
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')


def json_depth(body: bytes) -> int:
    """How deeply arrays and objects nest in ``body`` (strings skipped), without parsing it:
    linear, in C (the event loop runs it: 1 MiB of commands takes a few ms), and no recursion
    however deep (1 MiB of ``[`` is 1,048,576 levels)."""
    text = np.frombuffer(_STRING.sub(b'""', body) if b"\\" in body else body, dtype=np.uint8)
    outside = (np.cumsum(text == ord('"')) & 1) == 0  # an even number of quotes before: not in a string
    steps = (((text == ord("[")) | (text == ord("{"))) & outside).astype(np.int32) - (((text == ord("]")) | (text == ord("}"))) & outside)
    return int(np.cumsum(steps).max(initial=0))


class DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKey(key)
        out[key] = value
    return out


OFF_LOOP_BYTES = 64 << 10
"""Bodies larger than this are checked off the event loop."""


def _body_findings(body: bytes) -> tuple[int, str | None]:
    """(nesting depth, first duplicate key) of a body; the key is only looked for within the depth."""
    if not body:
        return 0, None
    depth = json_depth(body)
    return depth, (duplicate_key(body) if depth <= MAX_JSON_DEPTH else None)


def duplicate_key(body: bytes) -> str | None:
    """The first key that occurs twice in one object of the JSON ``body``, None if none (or if
    the body is not JSON at all: the route's own validation says so)."""
    try:
        json.loads(body, object_pairs_hook=_no_duplicates)
    except DuplicateKey as error:
        return error.key
    except ValueError:
        return None
    return None


class RestGuard:
    """ASGI middleware applying the checks of the module docstring.

    Args:
        app: the ASGI app behind it.
        policy: which Host headers and origins are ours.
        token: the bearer token writes need, or None.
        max_body_bytes: the largest request body accepted.
        admissions: ``{(method, path): admission}``, where ``admission()`` is a context manager
            holding a place for the request, or raising ``BusyError`` when there is none.
    """

    def __init__(self, app: Any, *, policy: OriginPolicy, token: str | None = None, max_body_bytes: int = MAX_BODY_BYTES,
                 admissions: Mapping[tuple[str, str], Callable[[], AbstractContextManager[Any]]] | None = None) -> None:
        self.app = app
        self.policy = policy
        self.token = token or None
        self.max_body_bytes = max_body_bytes
        self.admissions = dict(admissions or {})

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers: dict[str, list[str]] = {}
        for name, value in scope.get("headers", ()):
            headers.setdefault(name.decode("latin-1").lower(), []).append(value.decode("latin-1"))
        hosts = headers.get("host", [])
        if len(hosts) != 1 or not self.policy.host_allowed(hosts[0]):
            shown = hosts[0] if len(hosts) == 1 else f"{len(hosts)} Host headers"
            await _refuse(send, 400, "host", f"this service does not answer to {shown[:100]!r}: use the address it is bound to "
                                             "(an IP address or localhost)")
            return
        if scope["method"] not in WRITE_METHODS:
            await self.app(scope, receive, send)
            return
        refusal = self._refusal(headers, hosts[0])
        if refusal is not None:
            await _refuse(send, *refusal)
            return
        admission = self.admissions.get((scope["method"], scope["path"].rstrip("/")))
        try:
            with admission() if admission else contextlib.nullcontext():
                await self._checked(scope, headers, receive, send)
        except BusyError as busy:
            await _refuse(send, 503, busy.field, busy.message, {"retry-after": busy.retry_after_header})

    async def _checked(self, scope: dict[str, Any], headers: dict[str, list[str]], receive: Any, send: Any) -> None:
        """A write's body checks, then the app."""
        body, refusal = await self._read_body(headers, receive)
        if refusal is not None:
            await _refuse(send, *refusal)
            return
        if body and not _is_json(headers):
            await _refuse(send, 415, "content-type", "a body must be JSON: send Content-Type: application/json")
            return
        # A large body's checks (25-40 ms for 400 kB, mostly Python callbacks per object) run in a
        # worker thread, where the GIL still switches to the event loop between callbacks.
        depth, key = (await anyio.to_thread.run_sync(_body_findings, body)) if len(body) > OFF_LOOP_BYTES else _body_findings(body)
        if depth > MAX_JSON_DEPTH:
            await _refuse(send, 422, "body", f"arrays and objects nest {depth} deep in the body: at most {MAX_JSON_DEPTH} are accepted")
            return
        if key is not None:
            await _refuse(send, 422, key[:100], f"the key {key[:100]!r} occurs twice in one object: send it once")
            return
        await self.app(scope, _replay(body, receive), send)

    def _refusal(self, headers: dict[str, list[str]], host: str) -> tuple[int, str, str] | None:
        origins = headers.get("origin", [])
        if len(origins) > 1 or (origins and not self.policy.origin_allowed(origins[0], host)):
            return 403, "origin", (f"writes from the page at {origins[0][:100]!r} are refused: only this service's own pages, "
                                   "scripts (no Origin) and origins given with --dashboard-origin may write")
        if self.token is not None and not self._authorized(headers.get("authorization", [])):
            return 401, "authorization", "missing or wrong bearer token: send Authorization: Bearer <token>"
        if headers.get("content-type") and not _is_json(headers):
            return 415, "content-type", f"expected application/json, got {headers['content-type'][0][:100]!r}"
        return None

    def _authorized(self, values: list[str]) -> bool:
        assert self.token is not None
        if len(values) != 1:
            return False
        scheme, _, credentials = values[0].strip().partition(" ")
        return scheme.lower() == "bearer" and hmac.compare_digest(credentials.strip().encode(), self.token.encode())

    async def _read_body(self, headers: dict[str, list[str]], receive: Any) -> tuple[bytes, tuple[int, str, str] | None]:
        too_big = (413, "body", f"the body exceeds {self.max_body_bytes:,} bytes")
        for length in headers.get("content-length", []):
            if not length.strip().isdigit() or int(length) > self.max_body_bytes:
                return b"", too_big
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                return b"", too_big
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        return b"".join(chunks), None


def _is_json(headers: dict[str, list[str]]) -> bool:
    values = headers.get("content-type", [])
    return len(values) == 1 and values[0].split(";", 1)[0].strip().lower() == "application/json"


def _replay(body: bytes, receive: Any) -> Any:
    sent = False

    async def replay() -> dict[str, Any]:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()  # then whatever comes next (a disconnect)

    return replay


async def _refuse(send: Any, status: int, field: str, message: str, extra: Mapping[str, str] | None = None) -> None:
    payload = json.dumps({"detail": f"{field}: {message}", "field": field, "message": message}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode())]
    headers += [(name.encode(), value.encode()) for name, value in (extra or {}).items()]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": payload})


__all__ = ["RestGuard", "MAX_BODY_BYTES", "MAX_JSON_DEPTH", "duplicate_key", "json_depth"]
