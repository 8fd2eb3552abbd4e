"""Base placement as a service: the inverse reachability map (Algorithm 1, Eqs. 3-8, 13)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, READ, READ_ERRORS, Svc, errors

router = APIRouter(prefix="/api/irm", tags=["irm"])


@router.post("/compute", response_model=s.IrmOut, dependencies=COMMAND, responses={**COMMAND_ERRORS, **errors(503)})
def post_compute(body: s.IrmComputeRequest, svc: Svc) -> s.IrmOut:
    """Score every base pose of the grid for the target (Eq. 7) and choose b_opt (Eq. 13,
    robust to the navigation's error): b_opt in C (and p* in W after PERCEIVE), the attach
    configurations there and the score statistics. The defaults are the paper's and the
    task's own search, answered from the cache; others take seconds of CPU. 422 for a grid
    out of range or without any feasible pose."""
    return svc.irm_compute(body.target_c, body.grid, body.margin_m)


@router.get("/map", response_model=s.IrmMap, dependencies=READ, responses={**READ_ERRORS, **errors(404, 503)})
def get_map(svc: Svc) -> s.IrmMap:
    """The heat map of the last search (PLAN_BASE's or ``POST /api/irm/compute``'s), cell by
    cell: the data of the 3D view's IRM layer. 404 before any search."""
    return svc.irm_map()


@router.get("/map.png", response_class=Response, dependencies=READ,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}},
                       **READ_ERRORS, **errors(404, 503)})
def get_map_png(svc: Svc) -> Response:
    """The heat map of the last search drawn like the paper's Fig. 5a (PNG). 404 before any search."""
    return Response(svc.irm_map_png(), media_type="image/png", headers={"Cache-Control": "no-store"})
