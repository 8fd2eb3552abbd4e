"""Perception as a service: the compartment's pose from the camera, without running a phase."""

from __future__ import annotations

from fastapi import APIRouter

from manway.server.api import schemas as s
from manway.server.api.deps import COMMAND, COMMAND_ERRORS, Svc, errors

router = APIRouter(prefix="/api/perception", tags=["perception"])


@router.post("/estimate", response_model=s.PerceptionEstimate, dependencies=COMMAND,
             responses={**COMMAND_ERRORS, **errors(503)})
def post_estimate(body: s.PerceptionEstimateRequest, svc: Svc) -> s.PerceptionEstimate:
    """Estimate the compartment's pose from the D435i as it looks now (move the arm to the
    ``perceive`` keyframe first for the task's view): the pose and its confidence, each
    stage's time, or why nothing trustworthy was found (``found`` false, 200). Nothing
    moves and the run is not changed. 503 when the method needs the network and it is not
    trained."""
    return svc.perception_estimate(body.method, body.frames)
