"""``/api/health``: is the console up (open to everyone, for load balancers and Docker)."""

from __future__ import annotations

from fastapi import APIRouter

from server.api import schemas as s
from server.api.deps import Svc

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=s.Health)
def get_health(svc: Svc) -> dict:
    """Whether the service and its simulation loop run, and the task's state. No token needed."""
    return {"status": "ok", "sim_running": svc.sim.running, "task_state": svc.machine.state}
