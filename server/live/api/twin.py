"""``/twin``: the live twin's status and latest state, and its write routes.

Each write route is declared by its command kind: its method and path come from the one table of
command kinds (``twin.commands.COMMAND_KINDS``) that the dashboard's links (``web.link``,
``server.live.link``) follow too, and this module refuses to import if the table has a kind
without a route or a body key its route's body does not carry. Routes are thin: each hands its
body to the runtime, whose twin validates it; a rejected command changes nothing.
"""

from __future__ import annotations

import typing
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter
from fastapi.routing import APIRoute
from pydantic import BaseModel

from server.live import branching
from server.live.api import schemas
from server.live.api.context import Context
from server.live.api.models import (
    WRITE_ERRORS,
    DisturbanceValues,
    DottedSettings,
    GainValues,
    InjectionValues,
    ModeBody,
    ParamValues,
    Receipt,
    RewindValues,
    Rewound,
    RigBody,
    RigSwitched,
    RunBody,
    RunState,
    SetpointValues,
    StepBody,
    Stepped,
    TwinState,
    TwinStatus,
)
from twin import Reset, SetGains, SetInjections, SetMode, SetParams, SetSetpoint, ValidationError, command_from_dict
from twin.commands import COMMAND_KINDS, CommandKind

Endpoint = TypeVar("Endpoint", bound=Callable[..., Any])

router = APIRouter()


def _body_model(endpoint: Callable[..., Any]) -> type[BaseModel] | None:
    """The pydantic model of an endpoint's ``body`` parameter (``Model`` or ``Model | None``)."""
    hint = typing.get_type_hints(endpoint).get("body")
    for candidate in (hint, *typing.get_args(hint)):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            return candidate
    return None


def command_route(kind: str, **route: Any) -> Callable[[Endpoint], Endpoint]:
    """Declare the write route of command ``kind`` at its table method and path.

    Raises:
        KeyError: ``kind`` is not in ``COMMAND_KINDS``.
        TypeError: the table says the body is ``{body_key: value}`` and the endpoint's body
            model has no such field.
    """
    spec: CommandKind = COMMAND_KINDS[kind]
    add = router.api_route(spec.path, methods=[spec.method], responses=WRITE_ERRORS, **route)

    def declare(endpoint: Endpoint) -> Endpoint:
        model = _body_model(endpoint)
        if spec.body_key is not None and (model is None or spec.body_key not in model.model_fields):
            raise TypeError(f"{endpoint.__name__}: COMMAND_KINDS[{kind!r}] carries its value as {spec.body_key!r}; its body does not")
        return add(endpoint)

    return declare


# Declared in the order the OpenAPI document (and so /docs) lists them.


@router.get("/twin", response_model=TwinStatus)
def twin(ctx: Context) -> dict[str, Any]:
    return ctx.runtime.status()


@command_route("rig", response_model=RigSwitched)
def put_rig(ctx: Context, body: RigBody) -> dict[str, Any]:
    return ctx.runtime.switch_rig(body.rig)


@router.get("/twin/state", response_model=TwinState)
def state(ctx: Context) -> dict[str, Any]:
    return ctx.runtime.latest()


@command_route("setpoint", response_model=Receipt, openapi_extra=schemas.body(schemas.setpoint_schema()))
def put_setpoint(ctx: Context, body: SetpointValues) -> dict[str, Any]:
    return ctx.runtime.submit(SetSetpoint(body))


@command_route("mode", response_model=Receipt)
def put_mode(ctx: Context, body: ModeBody) -> dict[str, Any]:
    return ctx.runtime.submit(SetMode(body.mode))


@command_route("gains", response_model=Receipt, openapi_extra=schemas.body(schemas.gains_schema()))
def patch_gains(ctx: Context, body: GainValues) -> dict[str, Any]:
    return ctx.runtime.submit(SetGains(body))


@command_route("params", response_model=Receipt, openapi_extra=schemas.body(schemas.params_schema()))
def patch_params(ctx: Context, body: ParamValues) -> dict[str, Any]:
    return ctx.runtime.submit(SetParams(body))


@command_route("inject", response_model=Receipt, openapi_extra=schemas.body(schemas.injections_schema()))
def patch_inject(ctx: Context, body: InjectionValues) -> dict[str, Any]:
    return ctx.runtime.submit(SetInjections(body))


# Not a command kind: dotted settings of several kinds at once (twin.commands.commands_from_settings),
# all or none. (No docstrings on endpoints: one would become the operation's OpenAPI description.)
@router.patch("/twin/settings", responses=WRITE_ERRORS, response_model=Receipt, openapi_extra=schemas.body(schemas.dotted_settings_schema()))
def patch_settings(ctx: Context, body: DottedSettings) -> dict[str, Any]:
    if not isinstance(body, dict) or not body:
        raise ValidationError("settings", "expected a non-empty object of dotted settings")
    return ctx.runtime.submit_settings(body)


@command_route("disturbance", response_model=Receipt, openapi_extra=schemas.body(schemas.disturbance_schema()))
def post_disturbance(ctx: Context, body: DisturbanceValues) -> dict[str, Any]:
    return ctx.runtime.submit(command_from_dict({"disturbance": body}))


@command_route("reset", response_model=Receipt)
def post_reset(ctx: Context) -> dict[str, Any]:
    return ctx.runtime.submit(Reset())


@command_route("run", response_model=RunState)
def put_run(ctx: Context, body: RunBody) -> dict[str, Any]:
    return ctx.runtime.set_run(body.running, body.speed)


@command_route("rewind", response_model=Rewound, openapi_extra=schemas.body(schemas.rewind_schema()))
def post_rewind(ctx: Context, body: RewindValues) -> dict[str, Any]:
    return branching.rewind(ctx.runtime, ctx.experiments, body)


@command_route("step", response_model=Stepped)
def post_step(ctx: Context, body: StepBody | None = None) -> dict[str, Any]:
    return ctx.runtime.step((body or StepBody()).ticks)


def _check_every_kind_routed() -> None:
    """Every kind of the table has its route: a kind added there without one fails at import."""
    routed = {(method, route.path) for route in router.routes if isinstance(route, APIRoute) for method in route.methods}
    missing = [kind for kind, spec in COMMAND_KINDS.items() if (spec.method, spec.path) not in routed]
    if missing:
        raise RuntimeError(f"COMMAND_KINDS without a REST route in {__name__}: {', '.join(missing)}")


_check_every_kind_routed()
