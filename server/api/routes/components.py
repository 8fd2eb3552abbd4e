"""Which trained models and planners are loaded, and why any is missing."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Svc

router = APIRouter(prefix="/api", tags=["components"], dependencies=READ, responses=READ_ERRORS)


@router.get("/components", response_model=dict[str, s.ComponentOut])
def get_components(svc: Svc) -> dict:
    """perception, base_placement, navigation, pick, policy: loaded, or why not."""
    return svc.components.status()
