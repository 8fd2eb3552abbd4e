"""What the routes share: the console and idempotency store of the app, the access levels,
the Idempotency-Key header and the error responses (``Annotated[..., Depends(...)]``, as
in the FastAPI template's ``api/deps.py``).

Every route is either a read (``READ``: open to loopback clients by the settings, else the
bearer token) or a command (``COMMAND``: always the bearer token); ``/api/health`` alone is
open. A command also needs the station to hold command (``require_command``,
:mod:`server.task.command_seat`); the stop and the command routes themselves need the token
only (``TOKEN``). Idempotency keys, per route (the README's table): required where a blind retry would
move the robot twice (``IdemKey``: arm and base moves, the policy, navigation, ``/task/step``), optional
where the state machine already refuses a duplicate or a repeat changes nothing
(``OptionalIdemKey``: the gripper, ``/task/run``, ``/task/phases/{name}``). A retry with the same key runs once
and gets the stored answer (``Idempotency-Replayed: true``), even after a restart.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Header, Query, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel

from manway.server import actor
from manway.server.actor import Actor
from manway.server.api import schemas as s
from manway.server.api.idempotency import Idempotency
from manway.server.api.security import require_read, require_token
from manway.server.task.console import Console


async def use_actor(request: Request) -> Actor:
    """The station and client the request declares (``X-Manway-Station``, ``X-Manway-Client``),
    made current: the log rows it causes name it (:mod:`server.actor`). 422 when malformed."""
    who = actor.parse(request.headers.get("x-manway-station"), request.headers.get("x-manway-client"),
                      request.client.host if request.client else None)
    actor.use(who)
    return who


async def require_command(request: Request, who: Annotated[Actor, Depends(use_actor)]) -> None:
    """The station must hold command (taking it when nobody does): 409 saying who holds it."""
    request.app.state.console.seat.check(who, f"{request.method} {request.url.path}")


READ = [Depends(require_read)]
TOKEN = [Depends(require_token), Depends(use_actor)]  # the stop, and asking for command: never need command
COMMAND = [Depends(require_token), Depends(require_command)]


def errors(*codes: int) -> dict:
    """OpenAPI ``responses`` for these error statuses, all with the one error model."""
    return {code: {"model": s.ErrorOut} for code in codes}


READ_ERRORS = errors(401, 422)
COMMAND_ERRORS = errors(401, 409, 413, 422)
KEY_PATTERN = r"^[A-Za-z0-9._:-]{1,128}$"
IdemKey = Annotated[str, Header(alias="Idempotency-Key", pattern=KEY_PATTERN,
                                description="required: 1-128 of A-Z a-z 0-9 . _ : -, one per command; a retry with "
                                            "the same key runs once and gets the stored answer")]
OptionalIdemKey = Annotated[str | None, Header(alias="Idempotency-Key", pattern=KEY_PATTERN,
                                               description="optional: with a key a retry runs once and gets the "
                                                           "stored answer; without, every request runs")]
Wait = Annotated[bool, Query(description="answer when the phases started have finished, or when the run stops at "
                                         "a hold (the answer then carries the hold), at most 600 s")]


async def get_console(request: Request) -> Console:
    return request.app.state.console


async def get_idempotency(request: Request) -> Idempotency:
    return request.app.state.idempotency


Svc = Annotated[Console, Depends(get_console)]
Idem = Annotated[Idempotency, Depends(get_idempotency)]


def idempotent(idem: Idempotency, key: str | None, scope: str, payload, fn: Callable[[], BaseModel | dict]):
    """Run ``fn`` once per ``key`` and answer its stored outcome, saying whether it was
    replayed; without a key, run it and answer its result."""
    if key is None:
        return fn()
    status, body, replayed = idem.execute(key, scope, payload, fn)
    if status == 409 and idem.context is not None:  # the state and who commands now
        body = idem.context(body)
    return JSONResponse(body, status_code=status, headers={"Idempotency-Replayed": str(replayed).lower()})
