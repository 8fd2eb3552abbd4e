"""What the routes share: the console and idempotency store of the app, the access levels,
the Idempotency-Key header and the error responses of command routes
(``Annotated[..., Depends(...)]``, as in the FastAPI template's ``api/deps.py``).

Every route is either a read (``READ``: open to loopback clients by the settings, else the
bearer token) or a command (``COMMAND``: always the bearer token); ``/api/health`` alone is
open. Motion commands also take an ``Idempotency-Key`` header and run once per key.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Header, Query, Request
from fastapi.responses import JSONResponse

from server.api import schemas as s
from server.api.idempotency import Idempotency
from server.api.security import require_read, require_token
from server.task.console import Console

READ = [Depends(require_read)]
COMMAND = [Depends(require_token)]
COMMAND_ERRORS = {401: {"model": s.ErrorOut}, 409: {"model": s.ErrorOut}, 422: {"model": s.ErrorOut}}
IdemKey = Annotated[str, Header(alias="Idempotency-Key", description="one key per command; a retry runs once")]
Wait = Annotated[bool, Query(description="answer when the phases have finished")]


async def get_console(request: Request) -> Console:
    return request.app.state.console


async def get_idempotency(request: Request) -> Idempotency:
    return request.app.state.idempotency


Svc = Annotated[Console, Depends(get_console)]
Idem = Annotated[Idempotency, Depends(get_idempotency)]


def idempotent(idem: Idempotency, key: str, scope: str, payload, fn: Callable[[], dict]) -> JSONResponse:
    """Run ``fn`` once per ``key`` and answer its stored outcome, saying whether it was replayed."""
    status, body, replayed = idem.execute(key, scope, payload, fn)
    return JSONResponse(body, status_code=status, headers={"Idempotency-Replayed": str(replayed).lower()})
