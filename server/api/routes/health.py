"""``/api/health``: is the console up (open to everyone, for load balancers and Docker)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from manway.server.actor import Actor
from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND_ERRORS, TOKEN, Svc, use_actor

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=s.Health)
async def get_health(svc: Svc) -> dict:
    """Whether the service and its simulation loop run, the task's state, and the alarms:
    the run log failing to be written (the e-stop still works; other commands get 503 until
    it is writable again, by itself) or failing its proof at start (a cut tail, a chain
    downgraded to unkeyed hashes: the first bad row named) or the stop line down or
    stalled; the stop line's state (its port: the page sends its stops there too); and the
    site the twin was built from (its name heads the page).
    No token needed. (On the
    event loop, taking no lock: it never queues behind busy workers.)"""
    return {"status": "ok", "sim_running": svc.sim.running, "task_state": svc.machine.state,
            "alarms": svc.log_alarms(), "stop_line": svc.stop_line_status(), "site": svc.site_info()}


@router.post("/auth", response_model=s.AuthOut, dependencies=TOKEN, responses=COMMAND_ERRORS)
def post_auth(who: Annotated[Actor, Depends(use_actor)]) -> dict:
    """Whether the bearer token given is the console's (200), else 401: what the page
    checks before it calls itself ready for commands; and the station the request named."""
    return {"token_ok": True, "station": who.to_dict()}
