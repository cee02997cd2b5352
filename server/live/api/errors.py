"""The API's one error shape, ``{"detail", "field", "message"}``, for the twin's refusals,
Starlette's own (a body that is not JSON, an unknown route or method) and FastAPI's body
validation alike."""

from __future__ import annotations

import json
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from twin import ConflictError, TwinError, ValidationError
from twin.errors import BusyError


def error_response(status: int, field: str, message: str) -> JSONResponse:
    """An ``ErrorBody`` response; ``detail`` repeats field and message for clients that show one string."""
    return JSONResponse({"detail": f"{field}: {message}", "field": field, "message": message}, status_code=status)


async def _twin_error(_request: Request, error: TwinError) -> JSONResponse:
    if isinstance(error, BusyError):
        response = error_response(503, error.field, error.message)
        response.headers["Retry-After"] = error.retry_after_header
        return response
    return error_response(409 if isinstance(error, ConflictError) else 422, error.field, error.message)


async def _http_error(request: Request, error: StarletteHTTPException) -> JSONResponse:
    field = {400: "body", 404: "path", 405: "method"}.get(error.status_code, "request")
    response = error_response(error.status_code, field, str(error.detail))
    for name, value in (error.headers or {}).items():
        response.headers[name] = value
    if error.status_code == 405:
        response.headers["Allow"] = allowed_methods(request)
    return response


HTTP_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")


def allowed_methods(request: Request) -> str:
    """Every method some route answers at the request's path: Starlette's 405 names only the
    first route that matched the path (``Allow: POST`` at ``/api/experiments``, which GET reads
    too). Each method is tried against the app's routes (included routers among them)."""
    routes = [route for route in request.app.routes if hasattr(route, "matches")]
    allowed = [method for method in HTTP_METHODS
               if any(route.matches({**request.scope, "method": method})[0] == Match.FULL for route in routes)]
    return ", ".join(allowed)


async def _body_error(_request: Request, error: RequestValidationError) -> JSONResponse:
    first = error.errors()[0] if error.errors() else {"loc": ("body",), "msg": "invalid body"}
    loc = [str(p) for p in first.get("loc", ()) if p != "body"] or ["body"]
    return error_response(422, ".".join(loc), str(first.get("msg", "invalid")))


async def json_body(request: Request) -> Any:
    """The request's JSON body, for a route that reads it itself (after its own admission check)."""
    raw = await request.body()
    try:
        return json.loads(raw)
    except ValueError as error:  # not JSON, or not UTF-8
        raise ValidationError("body", f"not a JSON body: {str(error)[:200]}") from None


def add_error_handlers(app: FastAPI) -> None:
    """Answer every refusal in the one error shape: 409 for a command that does not fit the rig or
    state, 422 for an invalid value or body (naming the field), 503 with ``Retry-After`` when the
    service takes no more of a kind of request for now, Starlette's status otherwise."""
    app.add_exception_handler(TwinError, _twin_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _body_error)
