"""The console's one error body (``{status, error, detail, errors}``) as typed exceptions.

Every answer with a status of 400 or more raises a subclass of :class:`ApiError`, chosen
by the body's ``error`` kind (``KINDS``, one entry per kind the server declares); an
answer that is not the console's body (a proxy's page, say) raises :class:`ApiError`
with kind ``http`` and the start of the text. Network failures stay httpx's own.
"""

from __future__ import annotations

import httpx
from pydantic import ValidationError

from manway.client.models import ErrorOut, FieldError


class ApiError(Exception):
    """An error answer: ``status``, ``error`` (the kind, for programs), ``detail`` (one
    sentence, for people) and ``errors`` (each field's problem, for a validation error)."""

    def __init__(self, status: int, error: str, detail: str, errors: list[FieldError] | None = None):
        super().__init__(f"{status} {error}: {detail}")
        self.status, self.error, self.detail, self.errors = status, error, detail, list(errors or [])


class RequestError(ApiError):
    """The request is wrong as sent (422 validation, 400, 405, 408, 413): fix it."""


class LimitExceeded(RequestError):
    """Outside the robot's limits (422 ``limit``); the server never clips."""


class VerificationFailed(ApiError):
    """It cannot run safely as given, e.g. its path collides (422 ``verification``)."""


class PlanningFailed(ApiError):
    """No plan exists: unreachable, no free path (422 ``planning``)."""


class StateConflict(ApiError):
    """Not now: the state does not allow it, e.g. e-stopped or busy (409); nothing changed."""


class NotFound(ApiError):
    """No such record or name (404); an unknown name's message lists the valid ones."""


class Unauthorized(ApiError):
    """No token, or not the console's (401)."""


class Unavailable(ApiError):
    """The component it needs is not installed or not loaded (503)."""


class RateLimited(ApiError):
    """Too many messages (429); nothing was done."""


class ServerError(ApiError):
    """A fault in the console (500): the detail says where."""


KINDS: dict[str, type[ApiError]] = {
    "invalid_input": RequestError, "validation": RequestError, "bad_request": RequestError,
    "bad_host": RequestError, "too_large": RequestError, "timeout": RequestError, "not_allowed": RequestError,
    "limit": LimitExceeded, "verification": VerificationFailed, "planning": PlanningFailed, "state": StateConflict,
    "not_found": NotFound, "unknown_name": NotFound, "unauthorized": Unauthorized, "unavailable": Unavailable,
    "rate_limited": RateLimited, "internal": ServerError, "http": ApiError,
}


def error_for(response: httpx.Response) -> ApiError:
    """The exception an error answer stands for."""
    try:
        body = ErrorOut.model_validate_json(response.content)
    except ValidationError:
        text = " ".join(response.text.split())[:200] or response.reason_phrase
        return ApiError(response.status_code, "http", text)
    return KINDS.get(body.error, ApiError)(body.status, body.error, body.detail, body.errors)
