"""The protective stop and the reset that releases it (never resuming motion)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from server.api import schemas as s
from server.api.deps import COMMAND, COMMAND_ERRORS, Svc

router = APIRouter(prefix="/api", tags=["safety"])


@router.post("/estop", response_model=s.EStopOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
async def post_estop(svc: Svc, request: Request) -> dict:
    # on the event loop, not the thread pool: a stop never queues behind busy workers
    return svc.estop(request.state.t_received)


@router.post("/reset", response_model=s.TaskOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_reset(svc: Svc) -> dict:
    return svc.reset()
