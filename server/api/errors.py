"""The one mapping from the project's error tree (``twin/errors.py``) to HTTP status codes.

| error | status | meaning for the client |
|---|---|---|
| InvalidInputError, LimitError | 422 | the command is malformed or outside the robot's limits; fix it |
| VerificationError, PlanningError | 422 | the command, as given, cannot be executed safely (its path
  collides, no plan exists); change it |
| StateError | 409 | not now: the current state does not allow it (e-stopped, busy, wrong phase); nothing changed |
| NotFoundError, UnknownNameError | 404 | no such record, phase or object |
| UnavailableError | 503 | the component it needs is not installed or not loaded |
| any other ManwayError | 500 | a bug; the message says where |

The body is always ``{"detail": "<message>"}``; a request that fails its pydantic model gets 422
with FastAPI's list form ``{"detail": [{"loc", "msg", "type"}]}`` (the input is not echoed).
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from twin.errors import (
    InvalidInputError,
    ManwayError,
    NotFoundError,
    PlanningError,
    StateError,
    UnavailableError,
    UnknownNameError,
    VerificationError,
)

STATUS: tuple[tuple[type[ManwayError], int], ...] = (
    (InvalidInputError, 422),  # LimitError is an InvalidInputError
    (VerificationError, 422),
    (PlanningError, 422),
    (StateError, 409),
    (NotFoundError, 404),
    (UnknownNameError, 404),
    (UnavailableError, 503),
)


def status_for(exc: ManwayError) -> int:
    for cls, code in STATUS:
        if isinstance(exc, cls):
            return code
    return 500


def install(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own list form, without echoing the input (NaN and inf are not JSON)
        detail = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(ManwayError)
    async def _manway_error(request: Request, exc: ManwayError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status_for(exc))
