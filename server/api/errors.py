"""The one mapping from the project's error tree (``twin/errors.py``) to HTTP, and the one
error body every status answers with (:class:`server.api.schemas.ErrorOut`).

| error | status | ``error`` | meaning for the client |
|---|---|---|---|
| LimitError | 422 | ``limit`` | outside the robot's limits (never clipped); fix the command |
| InvalidInputError | 422 | ``invalid_input`` | malformed; fix it |
| request validation | 422 | ``validation`` | the request fails its model; ``errors`` lists each field |
| VerificationError | 422 | ``verification`` | it cannot run safely as given (its path collides) |
| PlanningError | 422 | ``planning`` | no plan exists (unreachable, no free path); change it |
| StateError | 409 | ``state`` | not now: the state does not allow it (e-stopped, busy, wrong phase); nothing changed |
| NotFoundError | 404 | ``not_found`` | no such record (run), or nothing was found |
| UnknownNameError | 404 | ``unknown_name`` | no such name; the message lists the valid ones |
| UnavailableError | 503 | ``unavailable`` | the component it needs is not installed or not loaded |
| no or a wrong token | 401 | ``unauthorized`` | send ``Authorization: Bearer <token>`` |
| body too large | 413 | ``too_large`` | the body is over ``MANWAY_MAX_BODY_BYTES`` |
| body too slow | 408 | ``timeout`` | the body did not arrive within ``MANWAY_BODY_TIMEOUT_S`` |
| a body that is not JSON text | 400 | ``bad_request`` | (e.g. not UTF-8) |
| unknown Host | 400 | ``bad_host`` | the ``Host`` is not one of the console's names (``MANWAY_ALLOWED_HOSTS``) |
| too many messages | 429 | ``rate_limited`` | (command WebSocket) over ``MANWAY_WS_MAX_MSGS_PER_S``; nothing was done |
| unknown route, method | 404, 405 | ``not_found``, ``not_allowed`` | |
| any other ManwayError | 500 | ``internal`` | a bug; the message says where |

The body is always ``{"status", "error", "detail", "errors"}``: ``detail`` one sentence,
``errors`` the per-field list of a validation error (the input is not echoed: NaN and inf
are not JSON).
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from manway.twin.errors import (
    InvalidInputError,
    LimitError,
    ManwayError,
    NotFoundError,
    PlanningError,
    StateError,
    UnavailableError,
    UnknownNameError,
    VerificationError,
)

STATUS: tuple[tuple[type[ManwayError], int, str], ...] = (
    (LimitError, 422, "limit"),  # before InvalidInputError, its base
    (InvalidInputError, 422, "invalid_input"),
    (VerificationError, 422, "verification"),
    (PlanningError, 422, "planning"),
    (StateError, 409, "state"),
    (NotFoundError, 404, "not_found"),
    (UnknownNameError, 404, "unknown_name"),
    (UnavailableError, 503, "unavailable"),
)
HTTP_KINDS = {400: "bad_request", 401: "unauthorized", 404: "not_found", 405: "not_allowed", 408: "timeout",
              409: "state", 413: "too_large", 422: "validation", 429: "rate_limited", 503: "unavailable"}


def kind_for(exc: ManwayError) -> tuple[int, str]:
    """(HTTP status, error kind) of a project error."""
    for cls, code, kind in STATUS:
        if isinstance(exc, cls):
            return code, kind
    return 500, "internal"


def error_body(status: int, kind: str, detail: str, errors: list | None = None) -> dict:
    """The one error body (:class:`server.api.schemas.ErrorOut`)."""
    return {"status": status, "error": kind, "detail": detail, "errors": errors or []}


def body_for(exc: ManwayError) -> tuple[int, dict]:
    """(status, body) of a project error, as answered and as the idempotency store keeps it."""
    status, kind = kind_for(exc)
    return status, error_body(status, kind, str(exc))


def with_context(body: dict, console) -> dict:
    """A 409's body with the task's state and who holds command (``task_state``, ``in_command``)."""
    if console is None:
        return body
    return {**body, "task_state": console.machine.state.value, "in_command": console.seat.status()["holder"]}


def _where(loc) -> str:
    return ".".join(str(p) for p in loc)


def validation_body(errors) -> dict:
    """The body of a 422 for pydantic ``errors`` (REST requests and command WebSocket
    messages alike): each field's location, message and type, the input not echoed."""
    errors = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in errors]
    detail = "; ".join(f"{_where(e['loc'])}: {e['msg']}" for e in errors) or "the request is invalid"
    return error_body(422, "validation", detail, errors)


def install(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(validation_body(exc.errors()), status_code=422)

    @app.exception_handler(ManwayError)
    async def _manway_error(request: Request, exc: ManwayError) -> JSONResponse:
        status, body = body_for(exc)
        if status == 409:
            body = with_context(body, getattr(request.app.state, "console", None))
        return JSONResponse(body, status_code=status)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        kind = HTTP_KINDS.get(exc.status_code, "http")
        return JSONResponse(error_body(exc.status_code, kind, str(exc.detail)), status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))
