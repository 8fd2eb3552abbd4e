"""The data behind the 3D view's layers, as plain reads."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from manway.server.api import schemas as s
from manway.server.api.deps import READ, READ_ERRORS, Svc

router = APIRouter(prefix="/api/layers", tags=["layers"], dependencies=READ, responses=READ_ERRORS)


@router.get("", response_model=list[s.Layer])
def get_layers(svc: Svc) -> list[s.Layer]:
    """The 3D view's overlay layers and where each one's data is read."""
    return svc.layers()


@router.get("/depth-cloud", response_model=s.PointCloud)
def get_depth_cloud(svc: Svc, stride: Annotated[int, Query(ge=2, le=32, description="every stride-th pixel")] = 8,
                    ) -> s.PointCloud:
    """The D435i depth cloud now, in W, downsampled (stride 8: about 14,000 points)."""
    return svc.depth_cloud(stride)


@router.get("/paths", response_model=s.Paths)
def get_paths(svc: Svc) -> s.Paths:
    """This run's INSERT TCP paths in W: planned (verified) and executed (sampled)."""
    return svc.paths()
