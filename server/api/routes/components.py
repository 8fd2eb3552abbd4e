"""Which trained models and planners are loaded, and why any is missing."""

from __future__ import annotations

from fastapi import APIRouter

from server.api import schemas as s
from server.api.deps import READ, Svc

router = APIRouter(prefix="/api", tags=["components"], dependencies=READ)


@router.get("/components", response_model=dict[str, s.ComponentOut])
def get_components(svc: Svc) -> dict:
    return svc.components.status()
