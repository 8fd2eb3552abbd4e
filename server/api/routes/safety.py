"""The protective stop and the reset that releases it (never resuming motion)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, TOKEN, Svc

router = APIRouter(prefix="/api", tags=["safety"])


@router.post("/estop", response_model=s.EStopOut, dependencies=TOKEN, responses=COMMAND_ERRORS)
async def post_estop(svc: Svc, request: Request) -> dict:
    """Protective stop from any state: zero-velocity commands to the joints and the base
    now, then ESTOP; motion is refused until ``POST /api/reset``. Repeating it is harmless.
    Any station may stop (it needs no command; the stop line needs not even the token)."""
    # the stop on the event loop at once, never behind busy workers; its record off the loop
    return await svc.estop_async(request.state.t_received)


@router.post("/reset", response_model=s.TaskStatus, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_reset(svc: Svc) -> s.TaskStatus:
    """Back to IDLE from any state but a running phase (409): releases the e-stop latch and
    ends the run, without moving anything. Only the station in command may (409 naming it)."""
    return svc.reset()
