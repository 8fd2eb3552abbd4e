"""The scene: a new randomised (or the nominal) layout of the compartment and the robot."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, Svc

router = APIRouter(prefix="/api", tags=["scene"])


@router.post("/scene/reset", response_model=s.SceneOut, dependencies=COMMAND, responses=COMMAND_ERRORS)
def post_scene_reset(body: s.SceneReset, svc: Svc) -> dict:
    """Reset the twin to a layout drawn from ``seed`` (the same seed, the same layout) or
    the nominal one, and the task to IDLE; not while busy or e-stopped (409)."""
    return svc.reset_scene(body.seed)
