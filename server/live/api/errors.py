"""The API's one error shape, ``{"detail", "field", "message"}``, for the twin's refusals,
Starlette's own (a body that is not JSON, an unknown route or method) and FastAPI's body
validation alike."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from twin import ConflictError, TwinError


def error_response(status: int, field: str, message: str) -> JSONResponse:
    """An ``ErrorBody`` response; ``detail`` repeats field and message for clients that show one string."""
    return JSONResponse({"detail": f"{field}: {message}", "field": field, "message": message}, status_code=status)


async def _twin_error(_request: Request, error: TwinError) -> JSONResponse:
    return error_response(409 if isinstance(error, ConflictError) else 422, error.field, error.message)


async def _http_error(_request: Request, error: StarletteHTTPException) -> JSONResponse:
    field = {400: "body", 404: "path", 405: "method"}.get(error.status_code, "request")
    response = error_response(error.status_code, field, str(error.detail))
    for name, value in (error.headers or {}).items():
        response.headers[name] = value
    return response


async def _body_error(_request: Request, error: RequestValidationError) -> JSONResponse:
    first = error.errors()[0] if error.errors() else {"loc": ("body",), "msg": "invalid body"}
    loc = [str(p) for p in first.get("loc", ()) if p != "body"] or ["body"]
    return error_response(422, ".".join(loc), str(first.get("msg", "invalid")))


def add_error_handlers(app: FastAPI) -> None:
    """Answer every refusal in the one error shape: 409 for a command that does not fit the rig or
    state, 422 for an invalid value or body (naming the field), Starlette's status otherwise."""
    app.add_exception_handler(TwinError, _twin_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _body_error)
