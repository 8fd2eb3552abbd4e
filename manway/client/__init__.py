"""A typed client of the console's REST API, sync and async, that needs only httpx and
pydantic (no torch, MuJoCo, numpy or FastAPI).

    from manway.client import Client, StateConflict

    with Client("http://127.0.0.1:8000", token=TOKEN) as api:
        api.reset_scene(seed=3)
        status = api.task_run(wait=True)   # a TaskStatus
        print(status.state, list(status.results))

The records (:mod:`manway.client.models`) are generated from the console's OpenAPI
document (:mod:`manway.client.codegen`); every error answer raises a subclass of
:class:`ApiError` with the server's ``status``, ``error``, ``detail`` and ``errors``.
"""

from manway.client import models
from manway.client.aio import AsyncClient
from manway.client.errors import (
    ApiError,
    LimitExceeded,
    NotFound,
    PlanningFailed,
    RateLimited,
    RequestError,
    ServerError,
    StateConflict,
    Unauthorized,
    Unavailable,
    VerificationFailed,
)
from manway.client.sync import Client

__all__ = ["ApiError", "AsyncClient", "Client", "LimitExceeded", "NotFound", "PlanningFailed", "RateLimited",
           "RequestError", "ServerError", "StateConflict", "Unauthorized", "Unavailable", "VerificationFailed",
           "models"]
