"""``/api/health``: is the console up (open to everyone, for load balancers and Docker)."""

from __future__ import annotations

from fastapi import APIRouter

from server.api import schemas as s
from server.api.deps import COMMAND, Svc

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=s.Health)
async def get_health(svc: Svc) -> dict:  # on the loop, no lock: never queued behind busy workers
    return {"status": "ok", "sim_running": svc.sim.running, "task_state": svc.machine.state.value}


@router.post("/auth", response_model=s.AuthOut, dependencies=COMMAND, responses={401: {"model": s.ErrorOut}})
def post_auth() -> dict:
    """Whether the bearer token given is the console's (200), else 401: what the page
    checks before it calls itself ready for commands."""
    return {"token_ok": True}
